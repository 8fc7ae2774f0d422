"""CLI commands, one module per stage or topic, each exporting ``COMMANDS``."""
