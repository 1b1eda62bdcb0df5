"""`workbench info DIR`: what a dataset, a folder of robot bags or one bag holds, as `ros2 bag
info` tells it for one bag: episodes, tasks, devices, steps, success, contact onsets, sensors,
image sizes, storage, size, and the bags that cannot be used and why; and what a LeRobotDataset
that `workbench export` wrote holds."""

from __future__ import annotations

import datetime
from collections import Counter
from pathlib import Path

import numpy as np

from ..utils.fsio import folder_bytes
from .bag import TOPICS, bag_overview, bag_storage
from .dataset import episode_layout, find_bags, load_dataset

WALL_CLOCK_NS = 10**17       # log times above this (1973) are wall-clock, below simulation time


def _recorded_at(start_ns: int, record: dict) -> str | None:
    if start_ns > WALL_CLOCK_NS:
        stamp = datetime.datetime.fromtimestamp(start_ns / 1e9, datetime.timezone.utc)
        return stamp.isoformat(timespec="seconds")
    return record.get("recorded_at")          # a workbench bag logs simulation time; its record says when


def dataset_info(root: Path) -> dict:
    """A JSON-able summary; bags that cannot be read or differ from the others are listed, not fatal."""
    bags = find_bags(root)
    ds = load_dataset(root, images=False, skip_bad=True, announce=False)
    episodes, other_topics = [], set()
    for ep in ds.episodes:
        overview = bag_overview(ep.path)
        other_topics |= set(overview["topics"]) - set(TOPICS)
        episodes.append({
            "name": ep.name, "task": ep.record.get("task"), "seed": ep.record.get("seed"),
            "device": ep.record.get("device"), "steps": ep.length, "success": ep.record.get("success"),
            "contact_onset": ep.contact_onset, "image_sizes": {c: f"{w}x{h}" for c, (h, w) in ep.image_sizes.items()},
            "storage": bag_storage(ep.path), "bytes": folder_bytes(ep.path),
            "recorded_at": _recorded_at(overview["start_ns"], ep.record), "note": ep.record.get("note")})
    onsets = [e["contact_onset"] for e in episodes if e["contact_onset"] is not None]
    steps = [e["steps"] for e in episodes]
    return {
        "path": str(root), "bags": len(bags), "episodes": episodes,
        "skipped": [{"name": name, "reason": reason} for name, reason in ds.skipped],
        "tasks": Counter(str(e["task"]) for e in episodes), "devices": Counter(str(e["device"]) for e in episodes),
        "success": Counter(str(e["success"]) for e in episodes),
        "steps": {"total": sum(steps), "median": float(np.median(steps)), "min": min(steps), "max": max(steps)},
        "contact_onset": {"episodes": len(onsets), "median": float(np.median(onsets)) if onsets else None,
                          "min": min(onsets, default=None), "max": max(onsets, default=None)},
        "layout": episode_layout(ds.episodes[0]),
        "storage": Counter(bag_storage(b) for b in bags), "bytes": sum(folder_bytes(b) for b in bags),
        "other_topics": sorted(other_topics),
    }


def human_bytes(n: float) -> str:
    if n < 1024:
        return f"{n:.0f} B"
    for unit in ("KiB", "MiB", "GiB"):
        n /= 1024
        if n < 1024 or unit == "GiB":
            break
    return f"{n:.1f} {unit}"


def _counts(counter: dict, names: dict[str, str] | None = None) -> str:
    names = names or {}
    return ", ".join(f"{names.get(k, k)} {n}" for k, n in sorted(counter.items(), key=lambda kv: -kv[1]))


def format_info(info: dict) -> list[str]:
    """The summary lines (the per-episode table is `episode_rows`)."""
    unknown = {"None": "unknown"}
    layout = info["layout"]
    s, c = info["steps"], info["contact_onset"]
    hz = layout["control rate"]
    seconds = f" = {s['total'] / int(hz.split()[0]):.1f} s at {hz}" if hz != "unknown" else ""
    n = len(info["episodes"])
    onset = (f"median step {c['median']:g} ({c['min']} … {c['max']}); " if c["median"] is not None else "") + \
        f"{c['episodes']} of {n} episode{'s' if n != 1 else ''} in contact"
    images = ", ".join(f"{cam} {layout[f'{cam} images']}" for cam in ("hand", "front")
                       if layout[f"{cam} images"] != "none") or "none"
    stamps = sorted(e["recorded_at"] for e in info["episodes"] if e["recorded_at"])
    lines = [
        f"{info['path']}: {info['bags']} bag{'s' if info['bags'] != 1 else ''}, {n} usable "
        f"({_counts(info['storage'])}), {human_bytes(info['bytes'])}",
        f"  task           {_counts(info['tasks'], unknown)}",
        f"  devices        {_counts(info['devices'], unknown)}",
        f"  steps          median {s['median']:g} ({s['min']} … {s['max']}), {s['total']} in all{seconds}",
        f"  success        {_counts(info['success'], {'True': 'yes', 'False': 'no', 'None': 'unknown'})}",
        f"  contact onset  {onset}",
        f"  images         {images}",
        f"  sensors        tactile {layout['tactile channels']} channels at {layout['tactile rate']}, proximity "
        f"{layout['proximity channels']} channels at {layout['proximity rate']}; control {hz}, "
        f"action size {layout['action size']}",
    ]
    if stamps:
        lines.append(f"  recorded       {stamps[0]} … {stamps[-1]}" if len(stamps) > 1 else f"  recorded       {stamps[0]}")
    if info["other_topics"]:
        lines.append(f"  other topics   {', '.join(info['other_topics'])} (not read)")
    notes = Counter(e["note"] for e in info["episodes"] if e["note"])
    lines += [f"  note           {n} × {note}" for note, n in notes.items()]
    lines += [f"  left out       {bad['name']}: {bad['reason']}" for bad in info["skipped"]]
    return lines


def _show(value):
    if value is None:
        return "?"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return value


def episode_rows(info: dict) -> list[dict]:
    """One display row per usable episode."""
    return [{"episode": e["name"], "task": _show(e["task"]), "seed": _show(e["seed"]), "device": _show(e["device"]),
             "steps": e["steps"], "success": _show(e["success"]), "onset": _show(e["contact_onset"]),
             "images": " ".join(e["image_sizes"].values()) or "-", "storage": e["storage"],
             "size": human_bytes(e["bytes"])} for e in info["episodes"]]


def format_lerobot_info(i: dict) -> list[str]:
    """`info` of an exported LeRobotDataset folder (`lerobot.lerobot_info`)."""
    lengths = i["lengths"]
    lines = [f"{i['root']}: {i['format']}, {i['episodes']} episodes, {i['frames']} frames at {i['fps']} fps, "
             f"{human_bytes(i['bytes'])} in {i['data_files']} data file{'s' if i['data_files'] != 1 else ''}",
             f"  tasks          {'; '.join(i['tasks'])}",
             f"  success        {i['success']} of {i['success_known']} episodes with a known outcome",
             f"  frames         median {int(np.median(lengths)) if lengths else 0} per episode "
             f"(min {min(lengths, default=0)}, max {max(lengths, default=0)})"]
    lines += [f"  {k:40s} {dtype} {list(shape)}" for k, (dtype, shape) in i["features"].items()]
    return lines
