"""User-facing errors: the CLI prints their message as one line and exits non-zero."""


class AmsError(Exception):
    """A problem with the user's input or set-up, explained in one line."""


class ClipError(AmsError):
    """A motion file that cannot be read or is not a valid motion."""
