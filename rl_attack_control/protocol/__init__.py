"""What crosses the wire: topic names and types, message building and parsing, CDR bytes."""
