"""Pretraining samples from a dataset: sensor histories x^m_t, anchors h_t, images, and the split.

    x^m_t = the latest L samples of modality m at control step t, relative    [L, C_m]
            to the episode's zero point (see `sensor_histories`)
    h_t   = [q_t, a_t, a_{t+5}, ..., a_{t+5(H-1)}]   (past the end: the last action repeated)
            or, with the relative anchor, q_t withheld (zeros) and each arm target taken relative
            to a_t's (the gripper's commands kept as they are); see `anchor_vector`
    samples are taken every `stride` control steps of every episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data.dataset import Dataset, Episode
from ..data.state import state_features
from ..utils.errors import WorkbenchError

MODALITIES = ("tactile", "proximity")
ANCHORS = ("absolute", "relative")
ARM_ACTIONS = 6              # a_t's arm joint targets come first, the gripper's command after them
ZERO_POINT_SAMPLES = 10      # 0.1 s at 100 Hz; every episode starts with the fingers far from anything


def zero_point(ep: Episode, modality: str) -> np.ndarray:
    """[C] the episode's measured resting counts: the mean of its first 10 samples."""
    return ep.sensors[modality][1][:ZERO_POINT_SAMPLES].mean(0).astype(np.float32)


def sensor_histories(ep: Episode, modality: str, history: int, relative: bool = True) -> np.ndarray:
    """[T, L, C] float32 encoder input for every control step of an episode.

    With `relative`, counts are taken relative to the episode's zero point. Resting counts drift
    from episode to episode (the simulated sensors draw a per-episode offset, as real ones drift
    between sessions); measured at the start of each episode, as a real system would, the zero
    point removes that drift, so an encoder cannot tell episodes apart by their offsets. It is the
    paper's alignment of initial resting proximity, applied to every episode.
    """
    h = ep.history(modality, history).astype(np.float32)
    return h - zero_point(ep, modality) if relative else h


@dataclass
class Samples:
    episode: np.ndarray                  # [N] index into `names`
    step: np.ndarray                     # [N] control step
    sensors: dict[str, np.ndarray]       # modality -> [N, L, C] float32 counts
    anchor: np.ndarray                   # [N, P + H*A] float32
    names: list[str]                     # episode names
    images: list[dict[str, np.ndarray]]  # per episode: camera -> [T, H, W, 3] uint8 (may be empty)
    resting: dict[str, np.ndarray]       # modality -> [N, C] the episode's resting values, in the units of `sensors`

    def __len__(self) -> int:
        return len(self.step)

    def gather_images(self, idx: np.ndarray, cameras: tuple[str, ...]) -> dict[str, np.ndarray]:
        return {cam: np.stack([self.images[self.episode[i]][cam][self.step[i]] for i in idx]) for cam in cameras}


def anchor_vector(state: np.ndarray, action: np.ndarray, t: int, horizon: int, action_stride: int,
                  anchor: str = "absolute") -> np.ndarray:
    """h_t for one step of one episode (state [T, 8] as recorded, read with the 6-D rotation:
    P = 11; action [T, A]).

    The absolute anchor is the paper's. The relative one keeps the layout (and so the anchor
    encoder's shape) but withholds what tells the placement: q_t is zero and the arm's targets are
    offsets from a_t's, so the anchor says how the arm is about to move and how the gripper is
    commanded, not where the object stands. On a task whose placements vary, absolute joint
    targets name the episode and PROPRA can match the sensors to them by memorising episodes
    (docs/pretraining/).
    """
    idx = np.minimum(t + action_stride * np.arange(horizon), len(action) - 1)
    chunk = action[idx]                        # a copy (fancy indexing)
    q = state_features(state[t])
    if anchor == "relative":
        chunk[:, :ARM_ACTIONS] -= action[t, :ARM_ACTIONS]
        q = np.zeros_like(q)
    return np.concatenate([q, chunk.reshape(-1)])


def build_samples(ds: Dataset, history: int = 50, stride: int = 5, horizon: int = 10, action_stride: int = 5,
                  relative: bool = True, modalities: tuple[str, ...] = MODALITIES, anchor: str = "absolute") -> Samples:
    ep_idx, steps, anchors = [], [], []
    sensors = {m: [] for m in modalities}
    resting = {m: [] for m in modalities}
    for e, ep in enumerate(ds.episodes):
        for m in modalities:
            if m not in ep.sensors:
                raise WorkbenchError(f"{ds.root}/{ep.name}: no {m} samples; pretraining needs {', '.join(modalities)}")
        t_idx = np.arange(0, ep.length, stride)
        ep_idx.append(np.full(len(t_idx), e))
        steps.append(t_idx)
        for m in modalities:
            sensors[m].append(sensor_histories(ep, m, history, relative)[t_idx])
            zp, cal = zero_point(ep, m), ep.resting(m)
            rest = zp if cal is None else cal.astype(np.float32)
            rest = rest - zp if relative else rest
            resting[m].append(np.repeat(rest[None], len(t_idx), 0))
        anchors.append(np.stack([anchor_vector(ep.state, ep.action, t, horizon, action_stride, anchor)
                                for t in t_idx]))
    return Samples(np.concatenate(ep_idx), np.concatenate(steps), {m: np.concatenate(v) for m, v in sensors.items()},
                   np.concatenate(anchors).astype(np.float32), [ep.name for ep in ds.episodes],
                   [ep.images for ep in ds.episodes], {m: np.concatenate(v) for m, v in resting.items()})


def split_episodes(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Episode-level split: round(val_fraction * n) (at least 1) validation episodes."""
    n_val = max(1, int(round(val_fraction * n)))
    if n - n_val < 1:
        raise WorkbenchError(f"{n} episode(s) are too few for a train/validation split; need at least {n_val + 1}")
    order = np.random.default_rng(seed).permutation(n)
    return np.sort(order[n_val:]), np.sort(order[:n_val])


@dataclass
class Normalizer:
    """Channel-wise mean/std per sensor modality and per anchor dimension (training split only)."""
    mean: dict[str, np.ndarray]
    std: dict[str, np.ndarray]

    @classmethod
    def fit(cls, samples: Samples, train: np.ndarray) -> "Normalizer":
        mean, std = {}, {}
        for m, x in samples.sensors.items():
            flat = x[train].reshape(-1, x.shape[-1])
            mean[m], std[m] = flat.mean(0), np.maximum(flat.std(0), 1.0)          # counts: >= 1 AD
        a = samples.anchor[train]
        mean["anchor"], std["anchor"] = a.mean(0), np.maximum(a.std(0), 1e-3)
        return cls(mean, std)

    def __call__(self, key: str, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean[key]) / self.std[key]).astype(np.float32)

    def to_json(self) -> dict:
        return {"mean": {k: v.tolist() for k, v in self.mean.items()}, "std": {k: v.tolist() for k, v in self.std.items()}}

    @classmethod
    def from_json(cls, data: dict) -> "Normalizer":
        return cls({k: np.array(v, np.float32) for k, v in data["mean"].items()},
                   {k: np.array(v, np.float32) for k, v in data["std"].items()})
