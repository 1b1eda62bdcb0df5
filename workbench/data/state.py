"""The robot state as the learners see it. The bags keep q_t as recorded (TCP position, rotation
vector, finger openings: P = 8, the contract a robot's recorder writes too); encoders and
policies read it with the orientation as the first two columns of the rotation matrix (P = 11).

Why: the TCP points down, a rotation of about pi, exactly where a rotation vector is
discontinuous: a 2 mrad tilt turns (3.11, 0.47, 0) into (-3.11, -0.47, 0), so that component is
a bimodal +-pi bit. The 6-D representation (Zhou et al., CVPR 2019) is continuous everywhere.
"""

from __future__ import annotations

import numpy as np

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


def state_features(q: np.ndarray) -> np.ndarray:
    """[..., 8] q_t as recorded -> [..., 11] float32: position, 6-D rotation, finger openings."""
    q = np.asarray(q)
    if q.shape[-1] != 8:
        raise ValueError(f"q_t has {q.shape[-1]} values, expected 8")
    return np.concatenate([q[..., :3], rotvec_to_6d(q[..., 3:6]), q[..., 6:]], axis=-1).astype(np.float32)
