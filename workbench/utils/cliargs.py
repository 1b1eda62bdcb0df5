"""Argument checking at parse time, for every verb: ranges, output paths, one-line errors.

A verb's arguments are known good before it creates anything: numeric flags carry their range in
their `type=` (and in the error message), output paths are checked for what can be known without
writing, and every argparse error is ONE stderr line `workbench <verb>: error: ...`, exit 2.

    p = sub.add_parser("train")                  # sub-parsers inherit `Parser`
    p.add_argument("--seed", type=seed_int)
    p.add_argument("--epochs", type=int_range(1))
    p.add_argument("--min-success", type=float_range(0.0, 1.0))
    p.add_argument("--out", type=out_dir)        # a folder to create or reuse
    p.add_argument("--junit", type=out_file)     # a file to write
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import Callable, NoReturn

from .errors import WorkbenchError, one_line
from .fsio import broken_link
from .runs import require_run
from .streams import silence_stdout, torchrun_rank

SEED_MAX = 2**31 - 1      # what numpy, torch and pybullet all accept as a seed
MAX_WORKERS = 64          # --workers' upper bound


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block), exit 2. `add_subparsers`
    passes the class on, so every verb's parser behaves the same."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but arguments no parser knows are reported by the verb's own parser
        (`workbench info: error: unrecognized arguments: --bogus`), not by the top one."""
        namespace, extras = self.parse_known_args(args, namespace)
        if extras:
            owner = self
            for action in self._actions:
                if isinstance(action, argparse._SubParsersAction):
                    owner = action.choices.get(getattr(namespace, action.dest, None), owner)
            owner.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace


def _describe(lo: float | None, hi: float | None, kind: str) -> str:
    if lo is None and hi is None:
        return kind
    if lo is not None and hi is not None:
        return f"{kind} in {lo}..{hi}"
    return f"{kind} >= {lo}" if lo is not None else f"{kind} <= {hi}"


def int_range(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """argparse type: an integer in [lo, hi] (either bound may be open)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected an {_describe(lo, hi, 'integer')}, got {text!r}")
        return value
    parse.__name__ = "integer"
    return parse


def float_range(lo: float | None = None, hi: float | None = None) -> Callable[[str], float]:
    """argparse type: a finite number in [lo, hi] (either bound may be open)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected a {_describe(lo, hi, 'number')}, got {text!r}")
        return value
    parse.__name__ = "number"
    return parse


seed_int = int_range(0, SEED_MAX)       # --seed of every verb


def _existing_ancestor(path: Path) -> Path:
    return next(p for p in (path, *path.parents) if p.exists())


def _check_creatable(path: Path) -> None:
    """What can be known without writing: the nearest existing ancestor is a writable folder."""
    above = _existing_ancestor(path.parent.absolute())
    if not above.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: {above} is a file, not a folder")
    if not os.access(above, os.W_OK):
        raise argparse.ArgumentTypeError(f"{path}: {above} is not writable")


def _check_link(path: Path) -> None:
    problem = broken_link(path)
    if problem:
        raise argparse.ArgumentTypeError(problem)


def dataset_dir(text: str) -> Path:
    """argparse type: a folder to read (a dataset, a folder of bags, one bag, an export) that exists;
    what it holds is checked by the verb. Refused here, before any heavy import."""
    path = Path(text)
    _check_link(path)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"dataset folder {path} does not exist")
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a file, not a dataset folder")
    return path


def run_of(verb: str) -> Callable[[str], Path]:
    """argparse type: the folder of a usable `workbench <verb>` run (`runs.require_run`), checked
    at parse time, so a wrong path is refused before torch is imported."""
    def parse(text: str) -> Path:
        path = Path(text)
        _check_link(path)
        try:
            require_run(path, verb)
        except WorkbenchError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return path
    parse.__name__ = f"{verb} run"
    return parse


def out_dir(text: str) -> Path:
    """argparse type: a folder to write into (created if missing; an existing one is reused)."""
    path = Path(text)
    _check_link(path)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a file, expected a folder")
    if path.is_dir():
        if not os.access(path, os.W_OK):
            raise argparse.ArgumentTypeError(f"{path} is not writable")
    else:
        _check_creatable(path)
    return path


def out_file(text: str) -> Path:
    """argparse type: a file to write (replaced if it exists; its folder is created if missing)."""
    path = Path(text)
    _check_link(path)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a folder, expected a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{path} is not writable")
    _check_creatable(path)
    return path


def add_rerun_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--rerun", action="store_true", help="stream to a Rerun viewer (spawned or connected)")
    g.add_argument("--rerun-save", metavar="FILE.rrd", type=out_file, help="log to an .rrd file (works headless)")


def add_anchor_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--anchor", choices=["absolute", "relative"], default="absolute",
                   help="PROPRA's anchor h_t: absolute (the paper's: q_t and the next actions) or relative (q_t "
                        "withheld, the arm's targets relative to a_t's, so the anchor cannot name the placement)")


def add_random_shift_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--random-shift", type=int_range(0, 32), metavar="PX",
                   help="override the preset's image augmentation: shift by up to PX pixels (quick: 4; paper and "
                        "0: none)")


def add_ray_flag(p: argparse.ArgumentParser, what: str = "the --workers are Ray actors") -> None:
    p.add_argument("--ray", nargs="?", const="", metavar="ADDRESS", help=f"{what} (pip install -e '.[ray]'); "
                   "ADDRESS as ray.init takes it: none (local or RAY_ADDRESS), auto, HOST:PORT")


def os_error_line(e: OSError) -> str:
    """'PATH: the OS's reason' (both paths of a failed rename or copy)."""
    reason = e.strerror or str(e)
    if e.filename is not None and e.filename2 is not None:
        return one_line(f"{e.filename} -> {e.filename2}: {reason}")
    if e.filename is not None:
        return one_line(f"{e.filename}: {reason}")
    return one_line(str(e))


def fail(verb: str | None, message: str) -> int:
    print(f"{_rank_prefix()}workbench{f' {verb}' if verb else ''}: error: {one_line(message)}", file=sys.stderr)
    return 2


def exit_code(verb: str | None, e: BaseException) -> int:
    """Where every verb's WorkbenchError, OSError and Ctrl-C (or SIGTERM) end: one stderr line and
    the exit code (2 an error, 130 interrupted, 0 a reader that went away). Under torchrun the
    ranks other than 0 stay silent about input errors and interrupts, which rank 0 reports the
    same way, and name their rank on any other error."""
    quiet = torchrun_rank() != 0
    if isinstance(e, KeyboardInterrupt):
        if not quiet:
            print(f"workbench{f' {verb}' if verb else ''}: interrupted", file=sys.stderr)
        return 130
    if isinstance(e, WorkbenchError):
        return 2 if quiet else fail(verb, str(e))
    if isinstance(e, BrokenPipeError):       # the reader went away (`workbench info DIR | head`): not an error
        silence_stdout()
        return 0
    if e.filename == "stdout":
        silence_stdout()
    return fail(verb, os_error_line(e))


def _rank_prefix() -> str:
    rank = torchrun_rank()
    return f"[rank {rank}] " if rank else ""
