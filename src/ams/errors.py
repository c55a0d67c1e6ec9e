"""User-facing errors: the CLI prints their message as one line and exits non-zero."""


class AmsError(Exception):
    """A problem with the user's input or set-up, explained in one line."""


class ClipError(AmsError):
    """A motion file that cannot be read or is not a valid motion."""


def last_line(output: str) -> str:
    """The last non-blank line of a child process's output: the one that says why it failed,
    for a one-line error."""
    lines = [line for line in output.strip().splitlines() if line.strip()]
    return lines[-1] if lines else "no output"
