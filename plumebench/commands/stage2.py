"""CLI commands (stage2)."""

COMMANDS: list = []
