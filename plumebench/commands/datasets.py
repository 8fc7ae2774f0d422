"""CLI commands (datasets)."""

COMMANDS: list = []
