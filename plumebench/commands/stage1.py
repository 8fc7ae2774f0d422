"""CLI commands (stage1)."""

COMMANDS: list = []
