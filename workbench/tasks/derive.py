"""A task file that keeps some of another file's realism: `base` plus `only`.

    base = "pick_cup_real"                  # the task file it derives from (itself not derived)
    only = ["cell.camera_latency", "vary.riser", "hold_s"]

The derived task is the base file with every mechanism of its realism removed except the ones
`only` names: `vary.<key>` (an entry of `[vary]`), `cell.<setting>` (a setting of its `[cell]`
table or of the cell file it names) and `hold_s`; without `only` it keeps them all. Keys the
derived file sets itself (its title, summary, `between_sessions`) replace the base's. An
ablation therefore holds no numbers of its own: each mechanism keeps exactly the magnitude the
variant gives it, and a change to the variant reaches it.

A derived file may add mechanisms of its own (`[vary]` entries, `[cell]` settings, `hold_s`) to
what it keeps, replacing a kept one of the same key: a variant of the variant that changes one
thing, e.g. where the fixed camera is mounted (`cell = "overhead"` adds the settings of
`tasks/cells/overhead.toml`, as a `[cell]` table of them would). The record names them (`derived.adds`).
"""

from __future__ import annotations

from pathlib import Path

from ..utils.config import load_toml
from ..utils.errors import WorkbenchError

REALISM = ("vary", "cell", "hold_s")        # a task file's keys that carry realism


def realism_keys(data: dict, path: Path) -> list[str]:
    """Every mechanism key of a task file's data, in `only`'s spelling."""
    keys = [f"vary.{k}" for k in data.get("vary", {}) or {}]
    keys += [f"cell.{k}" for k in cell_table(data.get("cell"), path)]
    return keys + (["hold_s"] if data.get("hold_s") else [])


def cell_table(cell, path: Path) -> dict:
    """The `[cell]` table itself, or the one of `tasks/cells/<name>.toml` that `cell = "<name>"` names."""
    if isinstance(cell, str):
        cell_path = path.parent / "cells" / f"{cell}.toml"
        if not cell_path.is_file():
            known = ", ".join(sorted(p.stem for p in cell_path.parent.glob("*.toml"))) or "(none)"
            raise WorkbenchError(f"{path}: cell: no cell file {cell_path}; expected one of: {known}")
        return load_toml(cell_path)
    if cell is not None and not isinstance(cell, dict):
        raise WorkbenchError(f"{path}: cell: expected a table or a cell's name, got {type(cell).__name__} {cell!r}")
    return dict(cell or {})


def derive(data: dict, path: Path) -> dict:
    """The data of a derived task file (`base` and `only`), or `data` unchanged without `base`."""
    if "base" not in data:
        if "only" in data:
            raise WorkbenchError(f"{path}: only: needs base = \"<task>\", the file whose realism it keeps part of")
        return data
    base, only = data.pop("base"), data.pop("only", None)
    base_path = path.parent / f"{base}.toml" if isinstance(base, str) else None
    if base_path is None or not base_path.is_file() or base_path == path:
        known = ", ".join(sorted(p.stem for p in path.parent.glob("*.toml") if p != path)) or f"(none in {path.parent})"
        raise WorkbenchError(f"{path}: base: expected the name of another task file beside it, one of: {known}; "
                             f"got {base!r}")
    own = {k: data.pop(k) for k in REALISM if k in data}
    if "vary" in own and not isinstance(own["vary"], dict):
        raise WorkbenchError(f"{path}: vary: expected a table of settings to add, got {type(own['vary']).__name__}")
    source = load_toml(base_path)
    if "base" in source:
        raise WorkbenchError(f"{path}: base: {base_path} derives from another file itself; "
                             f"expected a file without base")
    available = realism_keys(source, base_path)
    only = available if only is None else only
    if not isinstance(only, list) or not only or not all(isinstance(k, str) for k in only):
        raise WorkbenchError(f"{path}: only: expected a non-empty list of the base's mechanism keys, "
                             f"some of: {', '.join(available)}; got {only!r}")
    unknown = [k for k in only if k not in available]
    if unknown:
        raise WorkbenchError(f"{path}: only: {', '.join(unknown)} not among {base_path.name}'s mechanisms; "
                             f"expected some of: {', '.join(available)}")
    out = {k: v for k, v in source.items() if k not in REALISM + ("between_sessions",)}
    sessions = source.get("between_sessions")             # the base's, for the mechanisms kept
    if isinstance(sessions, list) and any(k in only for k in sessions):
        out["between_sessions"] = [k for k in sessions if k in only]
    vary = {k: v for k, v in (source.get("vary") or {}).items() if f"vary.{k}" in only}
    cell = {k: v for k, v in cell_table(source.get("cell"), base_path).items() if f"cell.{k}" in only}
    out.update({"vary": vary} if vary else {})
    out.update({"cell": cell} if cell else {})
    out.update({"hold_s": source["hold_s"]} if "hold_s" in only else {})
    added = {"vary": own.get("vary") or {}, "cell": cell_table(own.get("cell"), path)}
    adds = [f"{key}.{k}" for key, table in added.items() for k in table] + (["hold_s"] if "hold_s" in own else [])
    for key, table in added.items():
        if table:
            out[key] = out.get(key, {}) | table
    out.update({"hold_s": own["hold_s"]} if "hold_s" in own else {})
    out.update(data)
    out["derived"] = {"base": base, "only": list(only)} | ({"adds": adds} if adds else {})
    return out
