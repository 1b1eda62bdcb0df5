"""Files in and out: atomic writes, checked reads of primary files, and folder write locks.

Writes: a file is written to a temporary sibling, flushed to disk and renamed over its
destination, so a reader (or a crash, Ctrl-C or a full disk) sees either the old whole file or
the new whole file, never half of one. Every verb writes its artifacts through these helpers.

Reads: a primary file (a run's config, normaliser or weights, a dataset's index) that is
damaged is one WorkbenchError line naming the file and what is wrong, never a traceback.

Locks: a folder being written (a dataset, a run) is locked by its writer; a second writer is
refused with the holder's pid. The lock is the kernel's (flock), so it is released however the
holder ends, kill -9 included.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
from pathlib import Path
from typing import Callable, Iterator

from .errors import WorkbenchError

LOCK_NAME = ".lock"


@contextlib.contextmanager
def naming(path: Path) -> Iterator[None]:
    """OSErrors raised inside that name no file (a full disk while a stream is written) name
    `path`, so the CLI can say which file could not be written."""
    try:
        yield
    except OSError as e:
        if e.filename is None:
            e.filename = str(path)
        raise


def folder_bytes(path: Path) -> int:
    """Bytes of every file below `path` (a dataset, a bag, an export)."""
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


def broken_link(path: Path) -> str | None:
    """Why `path`, a symbolic link, cannot be followed (a loop, a missing target); None if it is
    no link or a working one. (`Path.exists` says only False, and mkdir then says "File exists".)"""
    path = Path(path)
    if not path.is_symlink():
        return None
    try:
        os.stat(path)
    except OSError as e:
        if e.errno == errno.ELOOP:
            return f"{path} is a symbolic link loop"
        return f"{path} is a symbolic link to {os.readlink(path)}, which {e.strerror.lower()}"
    return None


_UMASK = os.umask(0o022)
os.umask(_UMASK)                # the process's umask, read once at import


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call `write(tmp)` to produce the file at a temporary path, then rename it to `path`.
    An OSError names `path` (not the temporary file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
            os.fchmod(f.fileno(), 0o666 & ~_UMASK)      # some writers (safetensors) create files 0600
        os.replace(tmp, path)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError) and e.filename in (None, str(tmp)):
            e.filename, e.filename2 = str(path), None
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: Path, data, indent: int | None = 1, sort_keys: bool = False) -> None:
    atomic_write_text(path, json.dumps(data, indent=indent, sort_keys=sort_keys))


def atomic_save_safetensors(path: Path, tensors: dict, metadata: dict[str, str] | None = None) -> None:
    from safetensors.torch import save_file
    atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata=metadata))


def atomic_savefig(path: Path, fig, **kwargs) -> None:
    """A matplotlib figure, atomically (the format follows `path`'s suffix)."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, **kwargs))


# --- checked reads -------------------------------------------------------------------------

NUMBER = (int, float)
KIND_NAMES = {dict: "an object", list: "a list", str: "a string", int: "an integer", float: "a number",
              bool: "true or false", type(None): "null"}


def _kind_of(value) -> str:
    return "a boolean" if isinstance(value, bool) else KIND_NAMES.get(type(value), type(value).__name__)


def _fits(value, spec) -> bool:
    kinds = spec if isinstance(spec, tuple) else (spec,)
    if isinstance(value, bool):                       # JSON true is no number
        return bool in kinds
    return isinstance(value, kinds)


def check_fields(data: dict, schema: dict, where: str, prefix: str = "") -> None:
    """Every key of `schema` is in `data` with a value of its kind: a type, a tuple of types, a
    nested schema (a dict: an object checked the same way) or a one-element list (a list whose
    items are of that kind); `(type(None), {...})` is an object or null. A key written "?name" may
    be missing. A WorkbenchError names the first field that does not fit."""
    for key, spec in schema.items():
        optional, key = key.startswith("?"), key.lstrip("?")
        name = f"{prefix}{key}"
        if key not in data:
            if optional:
                continue
            raise WorkbenchError(f"{where}: damaged, missing key {name!r}")
        value = data[key]
        if isinstance(spec, tuple) and any(isinstance(k, dict) for k in spec):
            if value is None and type(None) in spec:
                continue
            spec = next(k for k in spec if isinstance(k, dict))
        if isinstance(spec, dict):
            if not isinstance(value, dict):
                raise WorkbenchError(f"{where}: damaged, {name!r} is {_kind_of(value)}, expected an object")
            check_fields(value, spec, where, f"{name}.")
        elif isinstance(spec, list):
            if not isinstance(value, list):
                raise WorkbenchError(f"{where}: damaged, {name!r} is {_kind_of(value)}, expected a list")
            for i, item in enumerate(value):
                check_fields({f"[{i}]": item}, {f"[{i}]": spec[0]}, where, name)
        elif not _fits(value, spec):
            kinds = spec if isinstance(spec, tuple) else (spec,)
            kinds = [k for k in kinds if not (k is int and float in kinds)]       # a number includes integers
            expected = " or ".join(dict.fromkeys(KIND_NAMES[k] for k in kinds))
            shown = f" {_short(value)}" if isinstance(value, (str, int, float)) else ""     # not for lists, null
            raise WorkbenchError(f"{where}: damaged, {name!r} is {_kind_of(value)}{shown}, expected {expected}")


def read_json(path: Path, keys: tuple[str, ...] | dict = ()) -> dict:
    """A JSON object holding at least `keys` (a tuple: present; a dict: a schema, see
    `check_fields`). Anything else (truncated, not UTF-8, `{}`, a bare string, a list, a field of
    the wrong kind) is a WorkbenchError naming the file; a missing file is FileNotFoundError."""
    path = Path(path)
    raw = path.read_bytes()
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise WorkbenchError(f"{path}: damaged, not UTF-8 text (byte {e.start})") from None
    except json.JSONDecodeError as e:
        what = "empty" if not raw.strip() else f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})"
        raise WorkbenchError(f"{path}: damaged, {what}") from None
    if not isinstance(data, dict):
        raise WorkbenchError(f"{path}: damaged, expected a JSON object, got {type(data).__name__} {_short(data)}")
    if isinstance(keys, dict):
        check_fields(data, keys, str(path))
    else:
        missing = [k for k in keys if k not in data]
        if missing:
            raise WorkbenchError(f"{path}: damaged, missing key(s) {', '.join(map(repr, missing))}")
    return data


def read_safetensors(path: Path) -> dict:
    """The tensors of a safetensors file; a damaged one is a WorkbenchError naming the file."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file", str(path))
    try:
        return load_file(str(path))
    except (SafetensorError, ValueError, RuntimeError) as e:
        raise WorkbenchError(f"{path}: damaged, not a readable safetensors file ({_first_line(e)})") from None


def _short(value, limit: int = 40) -> str:
    text = json.dumps(value)
    return text if len(text) <= limit else text[:limit] + "..."


def _first_line(e: BaseException) -> str:
    lines = str(e).strip().splitlines()
    return lines[0] if lines else type(e).__name__


# --- folder locks --------------------------------------------------------------------------

class FolderLock:
    """An exclusive write lock on a folder, held from construction until `release()` (or the
    process' end). The folder is created if missing; the lock file `.lock` holds the pid."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / LOCK_NAME
        self._file = open(path, "a+")
        try:
            fcntl.flock(self._file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._file.seek(0)
            holder = self._file.read().strip() or "unknown"
            self._file.close()
            raise WorkbenchError(f"{self.folder} is being written by another workbench process (pid {holder}); "
                                 "wait for it to finish or stop it") from None
        self._file.seek(0)
        self._file.truncate()
        self._file.write(str(os.getpid()))
        self._file.flush()

    @property
    def held(self) -> bool:
        return not self._file.closed

    def release(self) -> None:
        if self.held:
            self._file.close()               # closing the descriptor releases the flock

    def __enter__(self) -> "FolderLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def lock_holder(folder: Path) -> str | None:
    """The pid holding `folder`'s write lock, or None if nobody writes it now."""
    path = Path(folder) / LOCK_NAME
    if not path.is_file():
        return None
    with open(path) as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return f.read().strip() or "unknown"
    return None
