"""The one exception type users see: its message is printed as a single line by the CLI."""


class WorkbenchError(Exception):
    """Bad input or an impossible request; the message names what was wrong and what was expected."""
