"""The one exception type for bad input (the CLI prints its message and exits 2)."""


class UserError(Exception):
    """Bad input: one line naming the file, key or value and what was expected."""
