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

Reading takes more than this layout: any folder of rosbag2 bags (a bag folder is a folder with a
metadata.yaml, whatever its name, e.g. `ros2 bag record`'s `rosbag2_2026_12_14-16_12_00`), or
one bag folder on its own; see `find_bags`.
"""

from __future__ import annotations

import json
import os
import shutil
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..sim.phases import contact_onset, phase_labels
from ..utils.errors import WorkbenchError
from ..utils.fsio import FolderLock, atomic_write, atomic_write_json, read_json
from ..utils.runs import MARKER as RUN_MARKER
from .bag import CAMERA_TOPICS, EpisodeData, bag_storage, rate_hz, read_bag

INDEX = "index.json"
CACHE_VERSION = 3
# Settings a folder keeps for all its episodes: a top-up must ask for the same (name as shown). A
# folder of recorded rollouts (`eval --record`) also keeps the policy and the rollout settings.
KEPT_SETTINGS = {"task": "task", "image_size": "--image-size", "image_format": "--image-format", "cameras": "cameras",
                 "recorded_by": "verb", "policy": "--policy", "policy_epochs": "policy epochs",
                 "max_steps": "--max-steps", "action_steps": "--action-steps"}


def episode_dirs(root: Path) -> list[Path]:
    """The episodes this writer saved (reading takes any bag folders: `find_bags`)."""
    return sorted(p for p in Path(root).glob("episode_*") if p.is_dir())


def is_bag(path: Path) -> bool:
    return (Path(path) / "metadata.yaml").is_file()


def find_bags(root: Path) -> list[Path]:
    """The bags a dataset path stands for: itself if it is a bag folder, else every bag folder
    directly inside it, any names, sorted by name (so `rosbag2_<date>-<time>` runs in time order)."""
    root = Path(root)
    if not root.exists():
        raise WorkbenchError(f"dataset folder {root} does not exist")
    if not root.is_dir():
        raise WorkbenchError(f"{root} is a file, not a dataset folder")
    if is_bag(root):
        return [root]
    bags = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".") and is_bag(p))
    if not bags:
        raise WorkbenchError(f"{root} is no rosbag2 bag and holds none (a bag is a folder with a metadata.yaml)")
    return bags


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
                    what = (f"episodes recorded by `workbench {was}`, not `workbench {asked}`" if key == "recorded_by"
                            else f"episodes recorded with {label} {was!r}; asked for {asked!r}")
                    raise WorkbenchError(f"{self.root} holds {what} (add to it with the same {label}, or use another "
                                         "folder)")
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

    def require_new_seeds(self, seeds: list[int]) -> None:
        """Each seed's episode is in a folder once: refuse seeds it holds already."""
        held = sorted({e["seed"] for e in self.index["episodes"]} & set(seeds))
        if held:
            shown = ", ".join(map(str, held[:5])) + (" …" if len(held) > 5 else "")
            raise WorkbenchError(f"{self.root} holds the episodes of seeds {shown} already; record into another "
                                 "folder (or remove it first)")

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
    """Training arrays of one episode (T control steps); times in ns from the episode start."""
    path: Path                             # its bag folder
    record: dict
    state: np.ndarray                      # [T, 8] q_t
    action: np.ndarray                     # [T, A] a_t
    joints: np.ndarray                     # [T, J]
    step_ns: np.ndarray                    # [T]
    sensors: dict[str, tuple[np.ndarray, np.ndarray]]   # modality -> (times ns [N], counts [N, C])
    images: dict[str, np.ndarray]          # camera -> [T, H, W, 3] uint8
    image_sizes: dict[str, tuple[int, int]]   # camera -> (height, width) as recorded
    objects: np.ndarray | None = None      # [T, n, 7] true object poses (the oracle's input), where recorded

    @property
    def name(self) -> str:
        return self.path.name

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


def resize_images(images: np.ndarray, size: int) -> np.ndarray:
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
                    sizes = {c: tuple(hw) for c, hw in json.loads(str(z["image_sizes"])).items()}
                    return Episode(bag, json.loads(str(z["record"])), z["state"], z["action"], z["joints"],
                                   z["step_ns"], sensors, cams, sizes, z["objects"] if "objects" in z else None)
        except Exception:   # noqa: BLE001 - a derived file: whatever is wrong with it, it is rebuilt below
            pass
    data: EpisodeData = read_bag(bag, images=images)
    cams = {c: resize_images(v, image_size) if image_size else v for c, v in data.images.items()}
    arrays = {"key": key, "record": json.dumps(data.record), "state": data.state, "action": data.action,
              "joints": data.joints, "step_ns": data.step_ns, "modalities": json.dumps(list(data.sensors)),
              "cameras": json.dumps(list(cams)), "image_sizes": json.dumps(data.image_sizes)}
    for m, (t, v) in data.sensors.items():
        arrays[f"sensor_t_{m}"], arrays[f"sensor_v_{m}"] = t, v
    for c, v in cams.items():
        arrays[f"image_{c}"] = v
    if data.objects is not None:
        arrays["objects"] = data.objects
    try:
        cache.mkdir(exist_ok=True)
        atomic_write(path, lambda tmp: _savez(tmp, arrays))
    except OSError:
        pass                # a read-only dataset or a full disk: read the bag every time instead
    return Episode(bag, data.record, data.state, data.action, data.joints, data.step_ns, data.sensors, cams,
                   data.image_sizes, data.objects)


def _savez(path: Path, arrays: dict) -> None:
    with open(path, "wb") as f:          # a file object: np.savez would append .npz to a path
        np.savez(f, **arrays)


@dataclass
class Dataset:
    root: Path
    episodes: list[Episode]
    skipped: list[tuple[str, str]]         # (bag folder name, reason) of bags left out

    def __len__(self) -> int:
        return len(self.episodes)

    def describe(self) -> str:
        """One line: which bags were used (and which were left out)."""
        names = [ep.name for ep in self.episodes]
        shown = ", ".join(names) if len(names) <= 4 else f"{names[0]}, {names[1]} … {names[-1]}"
        storages = ", ".join(sorted({bag_storage(ep.path) for ep in self.episodes}))
        line = f"{self.root}: {_plural(len(names), 'bag')} ({storages}): {shown}"
        if self.skipped:
            line += f"; left out {len(self.skipped)}: {', '.join(n for n, _ in self.skipped)} (`workbench info` says why)"
        return line


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def episode_layout(ep: Episode) -> dict[str, str]:
    """What the episodes of one dataset must share: channels and rates, action size, image sizes."""
    def hz(times: np.ndarray) -> str:
        rate = rate_hz(times)
        return "unknown" if rate is None else f"{rate} Hz"
    out = {"control rate": hz(ep.step_ns), "action size": str(ep.action.shape[1])}
    for m, (times, counts) in ep.sensors.items():
        out[f"{m} channels"] = str(counts.shape[1])
        out[f"{m} rate"] = hz(times)
    for cam in CAMERA_TOPICS:
        h, w = ep.image_sizes.get(cam, (0, 0))
        out[f"{cam} images"] = f"{w}x{h}" if cam in ep.image_sizes else "none"
    return out


def layout_differences(episodes: list[Episode]) -> dict[str, str]:
    """Episode name -> how it differs from what most episodes share (empty if they all agree)."""
    layouts = [episode_layout(ep) for ep in episodes]
    odd: dict[str, list[str]] = {}
    for key in dict.fromkeys(k for layout in layouts for k in layout):
        values = [layout.get(key, "none") for layout in layouts]
        common, n = Counter(values).most_common(1)[0]
        for ep, value in zip(episodes, values):
            if value != common:
                odd.setdefault(ep.name, []).append(f"{key} {value}, not {common} as in {n} of {len(episodes)} episodes")
    return {name: "; ".join(reasons) for name, reasons in odd.items()}


def load_dataset(root: Path, images: bool = True, image_size: int | None = None, skip_bad: bool = False,
                 expect_channels: dict[str, int] | None = None, announce: bool = True) -> Dataset:
    """Read the bags `root` stands for (a folder of bags or one bag, see `find_bags`) through the
    cache, and check that the episodes agree with each other (`episode_layout`).

    With `skip_bad`, bags that fail to load or differ from most others are left out and listed in
    `skipped`; otherwise the first problem is an error. `announce` prints one line
    on stdout saying which bags were used (information, not an error: stderr is for errors)."""
    root = Path(root)
    bags = find_bags(root)
    cache = (root.parent if bags == [root] else root) / ".cache"     # never inside a bag folder
    episodes, skipped = [], []
    for bag in bags:
        try:
            ep = _load_cached(bag, cache, images, image_size)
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
    odd = layout_differences(episodes)
    if odd and not skip_bad:
        raise WorkbenchError(f"{root}: episodes differ from each other: "
                             + "; ".join(f"{name}: {reason}" for name, reason in odd.items()))
    skipped += [(name, f"differs from the other episodes: {reason}") for name, reason in odd.items()]
    ds = Dataset(root, [ep for ep in episodes if ep.name not in odd], skipped)
    if announce:
        print(ds.describe())
    return ds
