"""The task registry: every `tasks/<name>.toml` is a task; its `kind` picks the class. Tasks
import `devices` (their scripted experts), `sim` and `utils`.
"""

from __future__ import annotations

from pathlib import Path

from ..utils.config import load_toml
from ..utils.errors import WorkbenchError
from ..utils.paths import TASKS_DIR
from .base import Task
from .move_pen import MovePenTask
from .open_lid import OpenLidTask
from .pick import PickTask

KINDS: dict[str, type[Task]] = {"pick": PickTask, "move_pen": MovePenTask, "open_lid": OpenLidTask}


def task_names(tasks_dir: Path = TASKS_DIR) -> list[str]:
    return sorted(p.stem for p in tasks_dir.glob("*.toml"))


def load_task_file(path: Path) -> Task:
    path = Path(path)
    data = load_toml(path)
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise WorkbenchError(f"{path}: kind {kind!r} unknown; expected one of: {', '.join(KINDS)}")
    return KINDS[kind](path.stem, path, dict(data))


def load_task(name: str, tasks_dir: Path = TASKS_DIR) -> Task:
    names = task_names(tasks_dir)
    if name not in names:
        raise WorkbenchError(f"unknown task {name!r}; expected one of: {', '.join(names)}")
    return load_task_file(tasks_dir / f"{name}.toml")


__all__ = ["KINDS", "Task", "load_task", "load_task_file", "task_names"]
