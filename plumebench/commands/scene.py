"""CLI command: plumebench scene (procedural scene -> STL)."""

COMMANDS: list = []
