"""Episodes as a LeRobotDataset (format v3.0), written with pyarrow against LeRobot's schema, and
read back for `workbench info`.

    OUT/
      meta/info.json                          codebase_version "v3.0", fps, features, totals, path templates
      meta/stats.json                         min, max, mean, std, count per feature
      meta/tasks.parquet                      task string (the index) -> task_index
      meta/episodes/chunk-000/file-000.parquet   one row per episode: its index range, file, task, success
      data/chunk-000/file-000.parquet         one row per frame; a new file past 100 MB

Frames lie on a fixed 1/fps grid from the episode's first control step: frame k (timestamp k/fps)
takes the control step nearest k/fps, so a workbench bag at its own 30 Hz maps step for step and
a robot bag with jittered wall-clock stamps is resampled to the grid (nearest step, nothing
interpolated). A frame carries that step's q_t (`observation.state`), a_t (`action`), camera
images and fingertip history: `observation.tactile` / `observation.proximity` hold the latest L
samples of the 100 Hz stream at or before the step ([L, C], oldest first, AD counts as float32;
L = 50 is the paper's x_t, L = 1 gives the latest sample as [C]). Images are `image` features:
each step's JPEG or PNG file copied from the bag unchanged (no re-encoding, no video codec needed
to read them back; LeRobot decodes them with PIL).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..sim.robot import ARM_JOINTS
from ..utils.errors import WorkbenchError
from ..utils.fsio import atomic_write_json, folder_bytes, naming
from .bag import decode_image, rate_hz, read_bag
from .dataset import load_dataset
from .rerun_log import STATE_NAMES

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000                     # files per chunk folder (LeRobot's default)
DATA_FILE_MB = 100                     # a data file is closed past this size (LeRobot's default)
VIDEO_FILE_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
IMAGE_STATS_FRAMES = 40                # frames per episode decoded for the image statistics
INDEX_FEATURES = {name: {"dtype": dtype, "shape": [1], "names": None} for name, dtype in (
    ("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"), ("index", "int64"),
    ("task_index", "int64"))}


@dataclass
class ExportConfig:
    source: Path                       # a dataset folder, a folder of bags, or one bag
    out: Path
    fps: int | None = None             # None: the data's control rate
    repo_id: str | None = None         # None: local/<out folder name>
    sensor_history: int = 50           # L samples per frame (1: the latest sample)
    overwrite: bool = False
    progress: bool = True


def frame_steps(step_ns: np.ndarray, fps: int) -> np.ndarray:
    """Index of the control step nearest each frame time k / fps, for the frames up to the last
    step's time (give or take half a control period: a jittered last step still counts)."""
    half = float(np.median(np.diff(step_ns))) / 2 if len(step_ns) > 1 else 0.0
    times = np.arange(int(np.floor((step_ns[-1] + half) * fps / 1e9)) + 1) * (1e9 / fps)
    right = np.clip(np.searchsorted(step_ns, times), 1, len(step_ns) - 1)
    left = right - 1
    nearer_left = np.abs(times - step_ns[left]) <= np.abs(step_ns[right] - times)
    return np.where(nearer_left, left, right) if len(step_ns) > 1 else np.zeros(len(times), dtype=int)


def is_lerobot_export(path: Path) -> bool:
    try:
        return json.loads((Path(path) / "meta" / "info.json").read_text()).get("codebase_version") == CODEBASE_VERSION
    except (OSError, ValueError, AttributeError):
        return False


def _check_out(out: Path, overwrite: bool) -> None:
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        return
    if not out.is_dir():
        raise WorkbenchError(f"--out {out} is a file, expected a folder")
    if not overwrite:
        raise WorkbenchError(f"--out {out} exists and is not empty; give --overwrite to replace an earlier "
                             "export, or choose another --out")
    if not is_lerobot_export(out):
        raise WorkbenchError(f"--out {out} holds something other than a LeRobot export (no meta/info.json of "
                             f"format {CODEBASE_VERSION}); --overwrite replaces only an earlier export")


def _channel_names(record: dict, modality: str, channels: int) -> list[str]:
    cal = (record.get("calibration") or {}).get(modality) or {}
    names = cal.get("cells") or cal.get("frames")
    return list(names) if names and len(names) == channels else [f"{modality}_{i}" for i in range(channels)]


def _features(ep, cameras: dict, history: int) -> dict:
    a = ep.action.shape[1]
    feats = {
        "observation.state": {"dtype": "float32", "shape": [8], "names": list(STATE_NAMES)},
        "action": {"dtype": "float32", "shape": [a],
                   "names": [*ARM_JOINTS, "gripper_opening"] if a == len(ARM_JOINTS) + 1
                   else [f"action_{i}" for i in range(a)]},
    }
    for m, (_, counts) in ep.sensors.items():
        channels = _channel_names(ep.record, m, counts.shape[1])
        feats[f"observation.{m}"] = (
            {"dtype": "float32", "shape": [counts.shape[1]], "names": channels} if history == 1 else
            {"dtype": "float32", "shape": [history, counts.shape[1]],
             "names": {"sample": [f"t-{history - 1 - i}" for i in range(history)], "channel": channels}})
    for cam, (h, w) in cameras.items():
        feats[f"observation.images.{cam}"] = {"dtype": "image", "shape": [h, w, 3],
                                              "names": ["height", "width", "channels"]}
    return {**feats, **INDEX_FEATURES}


def _arrow_type(pa, ft: dict):
    if ft["dtype"] == "image":
        return pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    scalar = getattr(pa, ft["dtype"])()
    if ft["shape"] == [1]:
        return scalar
    if len(ft["shape"]) == 1:
        return pa.list_(scalar, ft["shape"][0])
    return pa.list_(pa.list_(scalar, ft["shape"][1]), ft["shape"][0])


def _column(pa, values: np.ndarray):
    """[N, ...] float32 as nested fixed-size lists, built from the flat buffer (no Python lists)."""
    column = pa.array(values.reshape(-1))
    for size in reversed(values.shape[1:]):
        column = pa.FixedSizeListArray.from_arrays(column, size)
    return column


class _Stats:
    """Running min, max, mean, std per feature element (images: per channel, in [0, 1], as LeRobot's)."""

    def __init__(self):
        self.n, self.sum, self.sq, self.lo, self.hi = {}, {}, {}, {}, {}

    def add(self, key: str, values: np.ndarray, axes: tuple[int, ...] = (0,)) -> None:
        v = values.astype(np.float64)
        count = int(np.prod([v.shape[a] for a in axes]))
        s, q, lo, hi = v.sum(axes), (v * v).sum(axes), v.min(axes), v.max(axes)
        if key not in self.n:
            self.n[key], self.sum[key], self.sq[key], self.lo[key], self.hi[key] = count, s, q, lo, hi
        else:
            self.n[key] += count
            self.sum[key], self.sq[key] = self.sum[key] + s, self.sq[key] + q
            self.lo[key], self.hi[key] = np.minimum(self.lo[key], lo), np.maximum(self.hi[key], hi)

    def result(self, key: str, frames: int, shape=None) -> dict:
        mean = self.sum[key] / self.n[key]
        std = np.sqrt(np.maximum(self.sq[key] / self.n[key] - mean ** 2, 0.0))
        fit = (lambda x: x.reshape(shape)) if shape else (lambda x: x)   # noqa: E731
        return {"min": fit(self.lo[key]).tolist(), "max": fit(self.hi[key]).tolist(),
                "mean": fit(mean).tolist(), "std": fit(std).tolist(), "count": [frames]}


def _tasks_table(pa, texts: list[str]):
    """meta/tasks.parquet as pandas writes a frame indexed by the task string (LeRobot reads it with
    pandas and looks a task up by the index); written without pandas, with pandas' schema metadata."""
    meta = {"index_columns": ["task"], "column_indexes": [{"name": None, "field_name": None,
                                                           "pandas_type": "unicode", "numpy_type": "object",
                                                           "metadata": {"encoding": "UTF-8"}}],
            "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                         "numpy_type": "int64", "metadata": None},
                        {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
                         "metadata": None}],
            "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3"}
    table = pa.table({"task_index": pa.array(range(len(texts)), pa.int64()), "task": pa.array(texts, pa.string())})
    return table.replace_schema_metadata({"pandas": json.dumps(meta)})


class _DataFiles:
    """data/chunk-XXX/file-XXX.parquet, each episode whole in one file; a new file past DATA_FILE_MB."""

    def __init__(self, pa, pq, root: Path, schema):
        self.pa, self.pq, self.root, self.schema = pa, pq, root, schema
        self.file, self.writer, self.bytes = 0, None, 0

    def write(self, table) -> tuple[int, int]:
        if self.writer is not None and self.bytes + table.nbytes > DATA_FILE_MB * 2**20:
            self.close()
            self.file += 1
        chunk, file = divmod(self.file, CHUNKS_SIZE)
        if self.writer is None:
            path = self.root / DATA_PATH.format(chunk_index=chunk, file_index=file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.writer, self.bytes = self.pq.ParquetWriter(path, self.schema, compression="snappy"), 0
        self.writer.write_table(table)
        self.bytes += table.nbytes
        return chunk, file

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


class _EpisodeWriter:
    """Appends episodes as frames to the data files and keeps what the metadata need: the
    episode rows, the task strings, the running statistics."""

    def __init__(self, pa, pq, root: Path, features: dict, cameras: dict, fps: int, history: int):
        self.pa, self.features, self.cameras, self.fps, self.history = pa, features, cameras, fps, history
        self.schema = pa.schema([(k, _arrow_type(pa, ft)) for k, ft in features.items()])
        self.data = _DataFiles(pa, pq, root, self.schema)
        self.stats, self.episodes, self.texts, self.total = _Stats(), [], [], 0

    def add(self, ep, task: str) -> None:
        pa, e, start = self.pa, len(self.episodes), self.total
        steps = frame_steps(ep.step_ns, self.fps)
        n = len(steps)
        if task not in self.texts:
            self.texts.append(task)
        cols = {"observation.state": ep.state[steps], "action": ep.action[steps]}
        for m in ep.sensors:
            hist = ep.history(m, self.history)[steps].astype(np.float32)
            cols[f"observation.{m}"] = hist[:, 0] if self.history == 1 else hist
        row = {"episode_index": e, "tasks": [task], "length": n, "dataset_from_index": start,
               "dataset_to_index": start + n}
        for key, values in cols.items():
            axes = (0,) if values.ndim == 2 else (0, 1)
            self.stats.add(key, values, axes)
            own = _Stats()
            own.add(key, values, axes)
            row.update({f"stats/{key}/{s}": v for s, v in own.result(key, n).items()})
        arrays = {k: _column(pa, v) for k, v in cols.items()}
        bag = read_bag(ep.path, images=False, encoded=True)
        for cam in self.cameras:
            key = f"observation.images.{cam}"
            files = [bag.encoded[cam][s] for s in steps]
            arrays[key] = pa.array([{"bytes": f, "path": None} for f in files], _arrow_type(pa, self.features[key]))
            sample = np.unique(np.linspace(0, n - 1, min(n, IMAGE_STATS_FRAMES)).astype(int))
            self.stats.add(key, np.stack([decode_image(files[i]) for i in sample]) / 255.0, (0, 1, 2))
        arrays["timestamp"] = pa.array(np.arange(n, dtype=np.float32) / np.float32(self.fps), pa.float32())
        arrays["frame_index"] = pa.array(np.arange(n), pa.int64())
        arrays["episode_index"] = pa.array(np.full(n, e), pa.int64())
        arrays["index"] = pa.array(np.arange(start, start + n), pa.int64())
        arrays["task_index"] = pa.array(np.full(n, self.texts.index(task)), pa.int64())
        chunk, file = self.data.write(pa.table(arrays, schema=self.schema))
        row.update({"data/chunk_index": chunk, "data/file_index": file, "meta/episodes/chunk_index": 0,
                    "meta/episodes/file_index": 0, "success": ep.record.get("success"),
                    "seed": ep.record.get("seed"), "source": ep.name})
        self.episodes.append(row)
        self.total += n


def export_lerobot(cfg: ExportConfig, task_text: Callable[[str | None], str]) -> dict:
    """Write the episodes `cfg.source` stands for as a LeRobotDataset in `cfg.out`, into a temporary
    sibling renamed into place at the end (nothing half-written is left); returns a summary.

    `task_text(name)` is the task string of a recorded task name (None when a bag has no /episode)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    out = Path(cfg.out)
    _check_out(out, cfg.overwrite)
    if cfg.sensor_history < 1:
        raise WorkbenchError(f"--sensor-history must be at least 1, got {cfg.sensor_history}")
    ds = load_dataset(cfg.source, images=False, announce=False)       # episodes that differ are named here
    first = ds.episodes[0]
    control_hz = rate_hz(first.step_ns) or 1
    fps = cfg.fps or control_hz
    if control_hz % fps:
        divisors = ", ".join(str(d) for d in range(1, control_hz + 1) if control_hz % d == 0)
        raise WorkbenchError(f"--fps {fps} does not divide the data's control rate of {control_hz} Hz (frames are "
                             f"control steps, never interpolated); expected one of {divisors}")
    cameras = {c: tuple(hw) for c, hw in first.image_sizes.items()}
    features = _features(first, cameras, cfg.sensor_history)

    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        with naming(out):                  # a full disk names the export, not just [Errno 28]
            writer = _EpisodeWriter(pa, pq, tmp, features, cameras, fps, cfg.sensor_history)
            for ep in tqdm(ds.episodes, desc="export", unit="episode", disable=not cfg.progress):
                writer.add(ep, task_text(ep.record.get("task")))
            writer.data.close()
            _write_meta(pa, pq, tmp, cfg, writer)
        if out.exists():
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"out": str(out), "repo_id": cfg.repo_id or f"local/{out.name}", "episodes": len(writer.episodes),
            "frames": writer.total, "fps": fps, "tasks": writer.texts, "skipped": ds.skipped,
            "bytes": folder_bytes(out)}


def _write_meta(pa, pq, root: Path, cfg: ExportConfig, w: _EpisodeWriter) -> None:
    (root / "meta").mkdir(exist_ok=True)
    repo_id = cfg.repo_id or f"local/{Path(cfg.out).name}"
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": "ur5e_2f140", "total_episodes": len(w.episodes),
            "total_frames": w.total, "total_tasks": len(w.texts), "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_MB, "video_files_size_in_mb": VIDEO_FILE_MB, "fps": w.fps,
            "splits": {"train": f"0:{len(w.episodes)}"}, "data_path": DATA_PATH, "video_path": None,
            "features": w.features,
            "workbench": {"source": str(cfg.source), "sensor_history": cfg.sensor_history, "repo_id": repo_id}}
    atomic_write_json(root / "meta" / "info.json", info, indent=4)
    stats = {k: w.stats.result(k, w.total, (3, 1, 1) if k.startswith("observation.images.") else None)
             for k in w.stats.n}
    atomic_write_json(root / "meta" / "stats.json", stats, indent=4)
    pq.write_table(_tasks_table(pa, w.texts), root / "meta" / "tasks.parquet")
    path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(w.episodes), path)


def lerobot_info(root: Path) -> dict:
    """What an exported LeRobotDataset folder holds (for `workbench info`)."""
    import pyarrow.parquet as pq
    root = Path(root)
    try:
        info = json.loads((root / "meta" / "info.json").read_text())
        episodes = pq.read_table(root / EPISODES_PATH.format(chunk_index=0, file_index=0),
                                 columns=["length", "success"]).to_pydict()
        tasks = pq.read_table(root / "meta" / "tasks.parquet").column("task").to_pylist()
    except (OSError, ValueError, KeyError) as e:
        raise WorkbenchError(f"{root}: a damaged LeRobot export ({type(e).__name__}: {e})") from None
    success = episodes["success"]
    return {"root": str(root), "format": f"LeRobotDataset {info['codebase_version']}", "fps": info["fps"],
            "episodes": info["total_episodes"], "frames": info["total_frames"], "tasks": tasks,
            "lengths": episodes["length"], "success": sum(1 for s in success if s), "success_known": sum(
                1 for s in success if s is not None),
            "features": {k: (ft["dtype"], ft["shape"]) for k, ft in info["features"].items()},
            "bytes": folder_bytes(root),
            "data_files": len(list((root / "data").glob("*/*.parquet")))}
