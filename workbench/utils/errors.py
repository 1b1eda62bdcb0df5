"""The one exception type users see: its message is printed as a single line by the CLI."""


class WorkbenchError(Exception):
    """Bad input or an impossible request; the message names what was wrong and what was expected.
    It is one line from the start (a library's multi-line text folded), wherever it is shown: the
    CLI's error line, `info`'s reasons for leaving a bag out, a note in a results file."""

    def __init__(self, message: str = ""):
        super().__init__(one_line(message))


def one_line(message: str) -> str:
    """Messages reach the user as exactly one stderr line, whatever a library put in them."""
    return " ".join(str(message).split())
