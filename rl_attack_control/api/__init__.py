"""The logic behind the command-line verbs (ros2cli's split: api/ does the work, cli.py parses)."""
