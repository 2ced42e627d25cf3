"""Errors that the CLI turns into a one-line message and exit code 2."""


class UsageError(Exception):
    """Bad input from the user (file, option, value). Message is one line, no traceback."""
