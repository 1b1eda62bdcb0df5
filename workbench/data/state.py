"""The robot state as the learners see it. The bags keep q_t as recorded (TCP position, rotation
vector, finger openings: P = 8, the contract a robot's recorder writes too); encoders and
policies read it with the orientation as the first two columns of the rotation matrix (P = 11).

Why: the TCP points down, a rotation of about pi, exactly where a rotation vector is
discontinuous: a 2 mrad tilt turns (3.11, 0.47, 0) into (-3.11, -0.47, 0), so that component is
a bimodal +-pi bit. The 6-D representation (Zhou et al., CVPR 2019) is continuous everywhere.
"""

from __future__ import annotations

import numpy as np

from ..utils.errors import WorkbenchError

STATE_REPRESENTATION = "tcp position (3), rotation 6-D: first two columns of the rotation matrix (6), fingers (2)"
STATE_DIM = 11


def rotvec_to_6d(r: np.ndarray) -> np.ndarray:
    """[..., 3] rotation vectors -> [..., 6]: the rotation matrix's columns 0 and 1, stacked."""
    r = np.asarray(r, np.float64)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    k = r / np.maximum(theta, 1e-12)
    s, c = np.sin(theta)[..., None], (1.0 - np.cos(theta))[..., None]
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    kmat = np.stack([np.stack([zero, -kz, ky], -1), np.stack([kz, zero, -kx], -1),
                     np.stack([-ky, kx, zero], -1)], -2)
    m = np.eye(3) + s * kmat + c * (kmat @ kmat)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def object_features(poses: np.ndarray) -> np.ndarray:
    """[..., n, 7] true object poses (position, quaternion xyzw) -> [..., 9 n] float32: position
    and 6-D rotation per object, continuous as q_t's (the oracle condition's extra input)."""
    poses = np.asarray(poses, dtype=np.float64)
    x, y, z, w = (poses[..., k] for k in range(3, 7))
    col0 = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], -1)
    col1 = np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], -1)
    out = np.concatenate([poses[..., :3], col0, col1], -1)
    return out.reshape(*out.shape[:-2], -1).astype(np.float32)


def policy_state(q: np.ndarray, objects: np.ndarray | None, oracle: bool, where: str) -> np.ndarray:
    """[..., 8] q_t (and [..., n, 7] object poses) -> the policy's state input: q_t's features,
    followed for the oracle by the true object poses' features."""
    features = state_features(q)
    if not oracle:
        return features
    if objects is None:
        raise WorkbenchError(f"{where}: no true object poses (/objects/pose), which the oracle condition reads; "
                             "record the demonstrations with this version of workbench")
    return np.concatenate([features, object_features(objects)], -1)


def state_features(q: np.ndarray) -> np.ndarray:
    """[..., 8] q_t as recorded -> [..., 11] float32: position, 6-D rotation, finger openings."""
    q = np.asarray(q)
    if q.shape[-1] != 8:
        raise ValueError(f"q_t has {q.shape[-1]} values, expected 8")
    return np.concatenate([q[..., :3], rotvec_to_6d(q[..., 3:6]), q[..., 6:]], axis=-1).astype(np.float32)
