"""Errors a user can cause. The CLI prints these as one line and exits with status 2."""


class UsageError(ValueError):
    """A bad input: unknown name, bad number, malformed file, missing folder, ..."""
