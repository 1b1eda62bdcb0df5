"""stages.json: the seconds each stage of a `workbench run` took, summed over resumed attempts,
and whether its last attempt finished."""

from __future__ import annotations

from pathlib import Path

from ..utils.fsio import NUMBER, atomic_write_json, check_fields, read_json
from .plan import Stage


def read_stages(path: Path) -> dict:
    """stages.json (seconds and completeness per stage name), checked; {} before the first stage."""
    if not path.is_file():
        return {}
    data = read_json(path)
    check_fields(data, {name: {"seconds": NUMBER, "complete": bool} for name in data}, str(path))
    return data


def book(out: Path, timings: dict, stage: Stage, seconds: float, complete: bool) -> None:
    """Add a stage's seconds to stages.json (a resumed stage's earlier attempts included)."""
    earlier = timings.get(stage.name, {}).get("seconds", 0) if stage.status == "resume" else 0
    stage.seconds = seconds
    timings[stage.name] = {"seconds": round(earlier + seconds, 1), "complete": complete}
    atomic_write_json(out / "stages.json", timings)
