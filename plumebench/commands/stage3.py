"""CLI commands (stage3)."""

COMMANDS: list = []
