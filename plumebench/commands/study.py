"""CLI commands (study)."""

COMMANDS: list = []
