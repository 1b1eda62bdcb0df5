"""Standard streams a verb can rely on, whatever it was started with.

A verb started with a stream closed (`2>&-`, `>&-`) gets /dev/null in its place, at the file
descriptor too (C extensions write to fd 2), so its own work never fails for it. Writes to stdout
that fail (a full disk, an I/O error) carry the name "stdout", so the CLI's one error line can
say where the write went; after such a failure stdout is silenced, so that the interpreter's last
flush at exit adds no "Exception ignored" message.
"""

from __future__ import annotations

import io
import os
import sys


def _closed(fd: int) -> bool:
    try:
        os.fstat(fd)
        return False
    except OSError:
        return True


class NamedStream(io.TextIOBase):
    """A text stream that names itself in the OSError of a failed write or flush."""

    def __init__(self, stream, name: str):
        self._stream, self._name = stream, name

    def _named(self, call, *args):
        try:
            return call(*args)
        except OSError as e:
            if e.filename is None:
                e.filename = self._name
            raise

    def write(self, text: str) -> int:
        return self._named(self._stream.write, text)

    def flush(self) -> None:
        self._named(self._stream.flush)

    def fileno(self) -> int:
        return self._stream.fileno()

    def isatty(self) -> bool:
        try:
            return self._stream.isatty()
        except ValueError:                   # closed under it (a replaced stream: pytest's capture)
            return False

    @property
    def closed(self) -> bool:
        return self._stream.closed

    def __getattr__(self, name):             # encoding, buffer, ... as the stream's own
        return getattr(self._stream, name)


def guard_streams() -> None:
    """Closed stdout / stderr -> /dev/null (descriptor and Python stream); stdout named."""
    for fd, name in ((1, "stdout"), (2, "stderr")):
        if getattr(sys, name) is None or _closed(fd):
            null = os.open(os.devnull, os.O_WRONLY)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
            setattr(sys, name, open(fd, "w", closefd=False))
    if not isinstance(sys.stdout, NamedStream):
        sys.stdout = NamedStream(sys.stdout, "stdout")
    if torchrun_rank():                  # under torchrun rank 0 prints what every rank would
        silence_stdout()


def torchrun_rank() -> int:
    """This process's global rank as torchrun set it in RANK (0 outside torchrun)."""
    return int(os.environ.get("RANK", "0") or 0)


def silence_stdout() -> None:
    """After a failed write to stdout: what is still buffered there is dropped."""
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
    finally:
        os.close(null)
    sys.stdout = open(1, "w", closefd=False)
