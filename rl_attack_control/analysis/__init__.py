"""Reading a run log as steps (alignment) and the metrics of SPEC §4 from it."""
