"""Atomic file writes: the one way every artifact reaches the disk.

A file is written to a temporary sibling, flushed to disk and renamed over its destination, so a
reader (or a crash, Ctrl-C or a full disk) sees either the old whole file or the new whole file,
never half of one. Every verb writes through these helpers.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Callable


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call `write(tmp)` to produce the file at a temporary path, then rename it to `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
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
