"""The one error type that reaches users as a single line (the CLI prints it and exits 2)."""


class UserError(Exception):
    """Bad input or an impossible request, described in one line for the person who asked."""
