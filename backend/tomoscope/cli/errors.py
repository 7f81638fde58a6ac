"""Errors of the command line."""


class CLIError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""
