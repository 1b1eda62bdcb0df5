"""A dataset folder: one rosbag2 per episode, an index, atomic writes, resume, cached reading.

    DIR/
      index.json            summary: task, settings, one row per saved episode (reconciled with the bags)
      .lock                 held by the collection writing the folder (a second one is refused)
      episode_0000/         a complete rosbag2 (metadata.yaml + .mcap)
      episode_0001/
      .tmp-<seed>/          an episode being recorded; renamed when complete, removed on restart
      .cache/               decoded arrays per episode, invalidated when its bag changes

An episode folder appears only by an atomic rename after its bag is closed, so a crash or Ctrl-C
loses at most the episode in progress.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import WorkbenchError
from ..fsio import FolderLock, atomic_write, atomic_write_json, read_json
from ..phases import contact_onset, phase_labels
from ..runs import MARKER as RUN_MARKER
from .bag import EpisodeData, read_bag

INDEX = "index.json"
CACHE_VERSION = 1
# Settings a folder keeps for all its episodes: a top-up must ask for the same (name as shown).
KEPT_SETTINGS = {"task": "task", "image_size": "--image-size", "image_format": "--image-format"}


def episode_dirs(root: Path) -> list[Path]:
    return sorted(p for p in Path(root).glob("episode_*") if p.is_dir())


def summarize(name: str, record: dict) -> dict:
    keys = ("seed", "steps", "success", "contact_onset", "device")
    return {"name": name, **{k: record.get(k) for k in keys}}


class DatasetWriter:
    """Adds episodes to a dataset folder; reopening a folder resumes it. The folder is locked
    for writing until `close()` (a second collection into it is refused); its settings (task,
    image size and format) are fixed by its first collection, so a top-up never mixes them."""

    def __init__(self, root: Path, settings: dict):
        self.root = Path(root)
        if (self.root / RUN_MARKER).is_file():
            raise WorkbenchError(f"{self.root} is a run folder (it holds {RUN_MARKER}), not a dataset folder")
        self.lock = FolderLock(self.root)               # creates the folder; refuses a second writer
        try:
            self.remove_temporaries()                   # episodes a crash left unfinished
            self.index = self._load_index(settings)
            self._save_index()
        except BaseException:
            self.lock.release()
            raise

    def _load_index(self, settings: dict) -> dict:
        path = self.root / INDEX
        index = {"settings": settings, "episodes": [], "next_seed": settings.get("seed", 0)}
        if path.is_file():
            old = _read_index(path)
            for key, label in KEPT_SETTINGS.items():
                was, asked = old["settings"].get(key), settings.get(key)
                if None not in (was, asked) and was != asked:
                    raise WorkbenchError(f"{self.root} holds a {label} {was!r} dataset; asked to collect {asked!r} "
                                         f"(top it up with the same {label}, or collect into another folder)")
            index["settings"] = {**settings, **old["settings"]}
            index["next_seed"] = max(index["next_seed"], old.get("next_seed", 0))
            index["episodes"] = old["episodes"]
        # Reconcile with the folders actually present (episodes added by hand, or a lost index).
        known = {e["name"]: e for e in index["episodes"]}
        rows = []
        for d in episode_dirs(self.root):
            if d.name in known:
                rows.append(known[d.name])
            else:
                rows.append(summarize(d.name, read_bag(d, images=False).record))
        index["episodes"] = rows
        if rows:
            index["next_seed"] = max(index["next_seed"], max(r["seed"] for r in rows) + 1)
        return index

    def _save_index(self) -> None:
        atomic_write_json(self.root / INDEX, self.index, sort_keys=True)

    @property
    def count(self) -> int:
        return len(self.index["episodes"])

    @property
    def next_seed(self) -> int:
        return self.index["next_seed"]

    def tmp_path(self, seed: int) -> Path:
        """Where the episode of `seed` is recorded until it is added. The bag folder is named
        `episode` so that every bag's file is `episode.mcap` after the rename."""
        tmp = self.root / f".tmp-{seed}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        return tmp / "episode"

    def discard(self, bag: Path) -> None:
        shutil.rmtree(bag.parent if bag.parent.name.startswith(".tmp-") else bag, ignore_errors=True)

    def add(self, bag: Path, record: dict) -> str:
        """Move a finished bag into place as the next episode and index it."""
        name = f"episode_{self.count:04d}"
        os.replace(bag, self.root / name)
        if bag.parent.name.startswith(".tmp-"):
            bag.parent.rmdir()
        self.index["episodes"].append(summarize(name, record))
        self.index["next_seed"] = max(self.index["next_seed"], record["seed"] + 1)
        self._save_index()
        return name

    def skip_seed(self, seed: int) -> None:
        """Remember that a seed was tried (a failed or discarded episode), so resuming moves on."""
        self.index["next_seed"] = max(self.index["next_seed"], seed + 1)
        self._save_index()

    def remove_temporaries(self) -> None:
        for stale in self.root.glob(".tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)

    def close(self) -> None:
        """Remove what an interrupted episode left and release the folder."""
        if self.lock.held:
            self.remove_temporaries()
        self.lock.release()

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _read_index(path: Path) -> dict:
    """index.json, checked: it is a primary file (settings, seeds tried), so a damaged one is an
    error naming it rather than a silent rebuild that would forget the settings."""
    hint = "; delete it to rebuild the index from the bags"
    try:
        index = read_json(path, ("settings", "episodes"))
    except WorkbenchError as e:
        raise WorkbenchError(f"{e}{hint}") from None
    ok = (isinstance(index["settings"], dict) and isinstance(index["episodes"], list)
          and all(isinstance(e, dict) and isinstance(e.get("name"), str) and isinstance(e.get("seed"), int)
                  for e in index["episodes"])
          and isinstance(index.get("next_seed", 0), int))
    if not ok:
        raise WorkbenchError(f"{path}: damaged, settings/episodes/next_seed do not have the expected form{hint}")
    return index


# --- reading ---------------------------------------------------------------------------------

@dataclass
class Episode:
    """Training arrays of one episode (T control steps)."""
    name: str
    record: dict
    state: np.ndarray                      # [T, 8] q_t
    action: np.ndarray                     # [T, A] a_t
    joints: np.ndarray                     # [T, J]
    step_ns: np.ndarray                    # [T]
    sensors: dict[str, tuple[np.ndarray, np.ndarray]]   # modality -> (times ns [N], counts [N, C])
    images: dict[str, np.ndarray]          # camera -> [T, H, W, 3] uint8

    @property
    def length(self) -> int:
        return len(self.step_ns)

    def history(self, modality: str, length: int = 50) -> np.ndarray:
        """[T, L, C]: for each step, the latest L samples at or before it, padded at the start by
        repeating the first sample (exactly what `World.sensor_history` returns live)."""
        times, counts = self.sensors[modality]
        last = np.searchsorted(times, self.step_ns, side="right") - 1          # index of latest sample
        idx = last[:, None] - np.arange(length - 1, -1, -1)[None, :]
        return counts[np.clip(idx, 0, None)]

    def latest(self, modality: str) -> np.ndarray:
        """[T, C]: the latest sample at each step."""
        return self.history(modality, 1)[:, 0]

    def resting(self, modality: str) -> np.ndarray | None:
        cal = self.record.get("calibration", {}).get(modality)
        return None if cal is None else np.asarray(cal["resting"], dtype=float)

    @property
    def contact_onset(self) -> int | None:
        return contact_onset(self.latest("tactile"), self.resting("tactile"))

    @property
    def phases(self) -> np.ndarray:
        return phase_labels(self.length, self.contact_onset)


def _bag_key(bag: Path) -> list:
    return sorted([f.name, f.stat().st_size, f.stat().st_mtime_ns] for f in bag.iterdir() if f.is_file())


def _resize(images: np.ndarray, size: int) -> np.ndarray:
    from PIL import Image
    if images.shape[1] == size and images.shape[2] == size:
        return images
    return np.stack([np.asarray(Image.fromarray(im).resize((size, size), Image.BILINEAR)) for im in images])


def _load_cached(bag: Path, cache: Path, images: bool, image_size: int | None) -> Episode:
    tag = "noimg" if not images else f"img{image_size or 'native'}"
    path = cache / f"{bag.name}-{tag}.npz"
    key = json.dumps([CACHE_VERSION, _bag_key(bag)])
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["key"]) == key:
                    sensors = {m: (z[f"sensor_t_{m}"], z[f"sensor_v_{m}"])
                               for m in json.loads(str(z["modalities"]))}
                    cams = {c: z[f"image_{c}"] for c in json.loads(str(z["cameras"]))}
                    return Episode(bag.name, json.loads(str(z["record"])), z["state"], z["action"], z["joints"],
                                   z["step_ns"], sensors, cams)
        except Exception:   # noqa: BLE001 - a derived file: whatever is wrong with it, it is rebuilt below
            pass
    data: EpisodeData = read_bag(bag, images=images)
    cams = {c: _resize(v, image_size) if image_size else v for c, v in data.images.items()}
    arrays = {"key": key, "record": json.dumps(data.record), "state": data.state, "action": data.action,
              "joints": data.joints, "step_ns": data.step_ns, "modalities": json.dumps(list(data.sensors)),
              "cameras": json.dumps(list(cams))}
    for m, (t, v) in data.sensors.items():
        arrays[f"sensor_t_{m}"], arrays[f"sensor_v_{m}"] = t, v
    for c, v in cams.items():
        arrays[f"image_{c}"] = v
    try:
        cache.mkdir(exist_ok=True)
        atomic_write(path, lambda tmp: _savez(tmp, arrays))
    except OSError:
        pass                # a read-only dataset or a full disk: read the bag every time instead
    return Episode(bag.name, data.record, data.state, data.action, data.joints, data.step_ns, data.sensors, cams)


def _savez(path: Path, arrays: dict) -> None:
    with open(path, "wb") as f:          # a file object: np.savez would append .npz to a path
        np.savez(f, **arrays)


@dataclass
class Dataset:
    root: Path
    episodes: list[Episode]
    skipped: list[tuple[str, str]]         # (episode folder, reason) of bags that failed to load

    def __len__(self) -> int:
        return len(self.episodes)


def dataset_bags(root: Path) -> list[Path]:
    """The episode bags of a dataset folder; a path that is not one says what it is instead."""
    root = Path(root)
    if not root.exists():
        raise WorkbenchError(f"dataset folder {root} does not exist")
    if not root.is_dir():
        raise WorkbenchError(f"{root} is a file, not a dataset folder")
    bags = episode_dirs(root)
    if not bags:
        raise WorkbenchError(f"dataset folder {root} holds no episode_* bags")
    return bags


def load_dataset(root: Path, images: bool = True, image_size: int | None = None, skip_bad: bool = False,
                 expect_channels: dict[str, int] | None = None) -> Dataset:
    """Read every episode bag of a folder (through the cache). With `skip_bad`, bags that fail to
    load are left out and listed in `skipped`; otherwise the first bad bag is an error."""
    root = Path(root)
    bags = dataset_bags(root)
    episodes, skipped = [], []
    for bag in bags:
        try:
            ep = _load_cached(bag, root / ".cache", images, image_size)
            for m, c in (expect_channels or {}).items():
                if m not in ep.sensors:
                    raise WorkbenchError(f"bag {bag}: no {m} samples")
                if ep.sensors[m][1].shape[1] != c:
                    raise WorkbenchError(f"bag {bag}: {m} has {ep.sensors[m][1].shape[1]} channels, expected {c}")
            episodes.append(ep)
        except WorkbenchError as e:
            if not skip_bad:
                raise
            skipped.append((bag.name, str(e)))
    if not episodes:
        raise WorkbenchError(f"dataset folder {root}: none of its {len(bags)} bags could be read")
    return Dataset(root, episodes, skipped)
