"""The one exception type users see: its message is printed as a single line by the CLI."""


class WorkbenchError(Exception):
    """Bad input or an impossible request; the message names what was wrong and what was expected."""


def one_line(message: str) -> str:
    """Messages reach the user as exactly one stderr line, whatever a library put in them."""
    return " ".join(str(message).split())
