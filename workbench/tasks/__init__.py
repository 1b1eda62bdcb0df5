"""The task registry: every `tasks/<name>.toml` is a task; its `kind` picks the class. Tasks
import `devices` (their scripted experts), `sim` and `utils`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..utils.config import load_toml
from ..utils.errors import WorkbenchError
from ..utils.paths import TASKS_DIR
from .base import Task
from .derive import derive
from .move_pen import MovePenTask
from .open_lid import OpenLidTask
from .pick import PickTask

KINDS: dict[str, type[Task]] = {"pick": PickTask, "move_pen": MovePenTask, "open_lid": OpenLidTask}


def task_names(tasks_dir: Path = TASKS_DIR) -> list[str]:
    return sorted(p.stem for p in tasks_dir.glob("*.toml"))


def load_task_file(path: Path) -> Task:
    path = Path(path)
    data = derive(load_toml(path), path)
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise WorkbenchError(f"{path}: kind {kind!r} unknown; expected one of: {', '.join(KINDS)}")
    return KINDS[kind](path.stem, path, dict(data))


def check_task_name(name: str, tasks_dir: Path = TASKS_DIR) -> str:
    """`name` if a task file has it, else a WorkbenchError listing the names (and the one meant,
    where only the case differs: names are matched exactly, never case-folded)."""
    names = task_names(tasks_dir)
    if name not in names:
        meant = [n for n in names if n.lower() == name.lower()]
        hint = f" (names are lower case: {meant[0]})" if meant else ""
        raise WorkbenchError(f"unknown task {name!r}{hint}; expected one of: {', '.join(names)}")
    return name


def load_task(name: str, tasks_dir: Path = TASKS_DIR) -> Task:
    return load_task_file(tasks_dir / f"{check_task_name(name, tasks_dir)}.toml")


def task_name(text: str) -> str:
    """argparse type of --task: a task file's name, checked at parse time."""
    try:
        return check_task_name(text)
    except WorkbenchError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


GROUPS = {   # --tasks keywords: which task files each names
    "all": lambda t: not t.realistic,                          # the clean scenes: the paper's four tasks
    "all-real": lambda t: bool(t.variation and t.cell and t.hold_s) and not t.derived,  # their variants
    # derived files without a setting of their own (a derived file that adds one is a variant of its base):
    # the variants' mechanisms some at a time, and the variants with their demonstrations on one day
    "ablation": lambda t: bool(t.derived) and not t.between_sessions and not t.derived.get("adds"),
    "all-sessions": lambda t: bool(t.derived) and bool(t.between_sessions) and not t.derived.get("adds"),
    # the variants seen from above with the object on a stand of unknown height
    "all-shelf": lambda t: t.name.endswith("_shelf"),
}


def task_list(text: str) -> list[str]:
    """argparse type of --tasks: one of GROUPS' keywords or a comma-separated list of names."""
    if text.strip() in GROUPS:
        keep = GROUPS[text.strip()]
        return [n for n in task_names() if keep(load_task(n))]
    names = list(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise argparse.ArgumentTypeError(f"no task given; expected {', '.join(GROUPS)} or a comma-separated list "
                                         f"of: {', '.join(task_names())}")
    try:
        return [task_name(n) for n in names]
    except argparse.ArgumentTypeError as e:
        if len(names) > 1:
            raise
        raise argparse.ArgumentTypeError(f"{e}; or a group: {', '.join(GROUPS)}") from None   # a misspelt group?


__all__ = ["KINDS", "Task", "check_task_name", "load_task", "load_task_file", "task_list", "task_name", "task_names"]
