"""Gas source localization algorithms behind a small robot interface.

This package imports nothing from the stages: an algorithm only sees the robot interface.
"""
