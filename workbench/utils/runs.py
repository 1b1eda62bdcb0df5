"""Run folders (pretrain, and the verbs after it): one run per folder, locked while written,
marked complete only at the end, so a folder never mixes two runs and a half-written one says
what it lacks.

    RUN/run.json   {"verb", "state": running | complete | interrupted | failed, "pid", "started",
                    "finished", "error", and the verb's own `info` fields}; written first (running)
                    and last (its final state)
    RUN/.lock      the writer's lock (fsio.FolderLock): a second writer is refused with its pid

A verb opens its folder in two steps, so a refusal comes before any work and nothing is created
before the inputs are known good:

    run = RunFolder(out, "train", overwrite=args.overwrite, resume=args.resume)  # checks only
    ...load and check the inputs...
    with run:                       # create, lock, clear (--overwrite), state "running"
        ...write artifacts through fsio's atomic helpers...
        run.finish("interrupted" if stopped else "complete")
    # an exception leaves state "failed" (Ctrl-C: "interrupted"), the lock is released

Readers call `require_run(path, verb, needs)` before loading anything from a run.
"""

from __future__ import annotations

import datetime
import os
import shutil
from pathlib import Path

from .errors import WorkbenchError, one_line
from .fsio import LOCK_NAME, FolderLock, atomic_write_json, lock_holder, read_json
from .memory import peak_rss_mib

MARKER = "run.json"
STATES = ("running", "complete", "interrupted", "failed")


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _contents(path: Path) -> list[str]:
    return sorted(p.name for p in path.iterdir() if p.name != LOCK_NAME) if path.is_dir() else []


def read_marker(path: Path) -> dict | None:
    """The run.json of a folder (checked), or None if it has none."""
    marker = Path(path) / MARKER
    if not marker.is_file():
        return None
    data = read_json(marker, {"verb": str, "state": str})
    if data["state"] not in STATES:
        raise WorkbenchError(f"{marker}: damaged, state {data['state']!r} is not one of {', '.join(STATES)}")
    return data


class RunFolder:
    """The output folder of one run of `verb`.

    The constructor only checks (nothing is created): a folder that holds another run is refused
    unless `overwrite` (it is emptied when the run starts) or, for verbs that can continue a run
    (`resume` is not None), `resume` (its files are kept; `previous` is its marker). A folder
    being written by another process, or holding files that are not a run, is always refused.
    """

    def __init__(self, path: Path, verb: str, overwrite: bool = False, resume: bool | None = None,
                 info: dict | None = None):
        self.path, self.verb, self.overwrite, self.resume = Path(path), verb, overwrite, resume
        self.info = dict(info or {})             # extra fields of run.json (e.g. `run`'s task and settings)
        self.lock: FolderLock | None = None
        self.state: str | None = None
        self.previous = self._check()

    def _check(self) -> dict | None:
        path = self.path
        if path.exists() and not path.is_dir():
            raise WorkbenchError(f"{path} is a file, expected a run folder")
        files = _contents(path)
        if not files:
            return None
        holder = lock_holder(path) if self.lock is None else None
        if holder is not None:
            raise WorkbenchError(f"{path} is being written by another workbench process (pid {holder}); "
                                 "wait for it to finish or stop it")
        marker = read_marker(path)
        if marker is None and "config.json" not in files:
            shown = ", ".join(files[:3]) + (", ..." if len(files) > 3 else "")
            raise WorkbenchError(f"{path} is not empty ({shown}) and holds no workbench run; choose another folder")
        if marker and marker["verb"] != self.verb:        # --overwrite replaces a run of this verb only
            raise WorkbenchError(f"{path} holds a {marker['verb']} run ({marker['state']}), not a {self.verb} run; "
                                 f"a {self.verb} run (and --overwrite) needs its own folder: choose another one")
        if self.resume and marker:
            return marker
        if self.overwrite:
            return marker
        resumable = self.resume is not None and "config.json" in files      # a checkpoint to continue from
        hint = "--overwrite to replace it" + (" or --resume to continue it" if resumable else "")
        held = f"a {marker['verb']} run ({marker['state']})" if marker else "a run of an earlier version"
        raise WorkbenchError(f"{path} already holds {held}; pass {hint}")

    def __enter__(self) -> "RunFolder":
        self.lock = FolderLock(self.path)        # creates the folder; refuses a concurrent writer
        try:
            self.previous = self._check()        # again, under the lock: the folder may have changed
            if self.overwrite and not (self.resume and self.previous):
                for name in _contents(self.path):
                    p = self.path / name
                    shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
                self.previous = None
            self._mark("running")
        except BaseException:
            self.lock.release()
            raise
        return self

    def _mark(self, state: str, error: str | None = None) -> None:
        self.state = state
        if state == "running":
            self._started = _now()
        marker = {**self.info, "verb": self.verb, "state": state, "pid": os.getpid(), "started": self._started}
        if state != "running":
            marker["finished"] = _now()
            marker["peak_rss_mib"] = peak_rss_mib()       # of the process that wrote the run
        if error:
            marker["error"] = one_line(error)
        atomic_write_json(self.path / MARKER, marker)

    def finish(self, state: str = "complete") -> None:
        """Record the run's final state ("complete" or "interrupted") and release the lock."""
        if state not in ("complete", "interrupted"):
            raise ValueError(f"finish(state={state!r})")
        self._mark(state)
        self.lock.release()

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.state == "running":
            try:
                self._mark("interrupted" if exc_type is not None and issubclass(exc_type, KeyboardInterrupt)
                           else "failed",
                           None if exc is None else str(exc) or exc_type.__name__)
            except OSError:
                pass                             # a full disk: the marker stays "running", which says as much
        self.lock.release()


def require_run(path: Path, verb: str, needs: tuple[str, ...] = (), flag: str = "") -> dict:
    """Check that `path` is a usable run of `verb` holding the files `needs`; returns its marker
    ({} for a run of an earlier version without one). A run still being written, cut off,
    failed, or interrupted before it wrote a needed file is a WorkbenchError saying so."""
    path = Path(path)
    where = f"{flag} {path}".strip()
    expected = f"expected the folder of a `workbench {verb}` run"
    if not path.is_dir():
        raise WorkbenchError(f"{where}: {'is a file' if path.exists() else 'no such folder'} ({expected})")
    marker = read_marker(path)
    if marker is not None:
        if marker["verb"] != verb:
            raise WorkbenchError(f"{where}: holds a {marker['verb']} run ({expected})")
        if marker["state"] == "running":
            holder = lock_holder(path)
            if holder is not None:
                raise WorkbenchError(f"{where}: the {verb} run is still being written (pid {holder})")
            raise WorkbenchError(f"{where}: the {verb} run did not finish (its process was killed or crashed); "
                                 "run it again with --overwrite")
        if marker["state"] == "failed":
            raise WorkbenchError(f"{where}: the {verb} run failed ({marker.get('error', 'no reason recorded')}); "
                                 "run it again with --overwrite")
    missing = [name for name in needs if not (path / name).is_file()]
    if missing:
        if marker is not None and marker["state"] == "interrupted":
            raise WorkbenchError(f"{where}: the {verb} run was interrupted before it wrote {', '.join(missing)}")
        raise WorkbenchError(f"{where}: no {missing[0]} ({expected})")
    return marker or {}
