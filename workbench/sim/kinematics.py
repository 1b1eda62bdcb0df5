"""UR5e kinematics from its DH parameters: forward kinematics, Jacobian, damped least-squares IK.

Pure numpy and fast (a few microseconds per FK), so the 30 Hz controller can run several IK
iterations per control step without touching the physics engine. The URDF in robots/ is generated
from the same table, and a test checks PyBullet's link frames against `flange_pose` to < 1 mm.
"""

from __future__ import annotations

import numpy as np

# Universal Robots / ROS-Industrial default_kinematics.yaml for the UR5e (metres, radians).
DH_D = np.array([0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996])
DH_A = np.array([0.0, -0.425, -0.3922, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])


# --- rotations ---------------------------------------------------------------------------

def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotvec_to_matrix(r: np.ndarray) -> np.ndarray:
    """Rodrigues' formula."""
    theta = float(np.linalg.norm(r))
    if theta < 1e-12:
        return np.eye(3) + skew(r)
    k = skew(np.asarray(r) / theta)
    return np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


def matrix_to_rotvec(m: np.ndarray) -> np.ndarray:
    """Inverse of `rotvec_to_matrix`; the angle is in [0, pi]."""
    cos = np.clip((np.trace(m) - 1.0) / 2.0, -1.0, 1.0)
    theta = float(np.arccos(cos))
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    if theta < 1e-6:
        return axis / 2.0
    if np.pi - theta < 1e-4:
        # Near pi the antisymmetric part vanishes; read the axis off the symmetric part.
        b = (m + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(b)))
        v = b[:, i] / np.sqrt(max(b[i, i], 1e-12))
        return v * theta
    return axis * (theta / (2.0 * np.sin(theta)))


def quat_to_matrix(q) -> np.ndarray:
    """PyBullet quaternion order (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrix -> quaternion (x, y, z, w) with w >= 0."""
    t = np.trace(m)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    return q if q[3] >= 0 else -q


# --- forward kinematics ------------------------------------------------------------------

def _dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def joint_frames(q: np.ndarray) -> list[np.ndarray]:
    """Base->frame i transforms for i = 0..6 (frame 0 = base, frame 6 = flange)."""
    frames = [np.eye(4)]
    for i in range(6):
        frames.append(frames[-1] @ _dh(q[i], DH_D[i], DH_A[i], DH_ALPHA[i]))
    return frames


def flange_pose(q: np.ndarray) -> np.ndarray:
    """4x4 pose of the flange (tool0) in the DH base frame."""
    return joint_frames(q)[-1]


def tool_pose(q: np.ndarray, tool: np.ndarray) -> np.ndarray:
    """Pose of a tool frame given its fixed transform from the flange."""
    return flange_pose(q) @ tool


def jacobian(q: np.ndarray, tool: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Geometric Jacobian (6x6, linear rows first) of the tool point, and the tool pose."""
    frames = joint_frames(q)
    pose = frames[-1] @ tool
    p = pose[:3, 3]
    jac = np.zeros((6, 6))
    for i in range(6):
        z = frames[i][:3, 2]
        o = frames[i][:3, 3]
        jac[:3, i] = np.cross(z, p - o)
        jac[3:, i] = z
    return jac, pose


def pose_error(target: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """6-D error (position, rotation vector) that moves `pose` onto `target`, in the base frame."""
    return np.concatenate([target[:3, 3] - pose[:3, 3], matrix_to_rotvec(target[:3, :3] @ pose[:3, :3].T)])


def solve_ik(target: np.ndarray, q0: np.ndarray, tool: np.ndarray, lower: np.ndarray, upper: np.ndarray,
             iterations: int = 20, damping: float = 0.02, tol: float = 1e-5) -> tuple[np.ndarray, float]:
    """Damped least-squares IK from `q0`; returns (q, final error norm). Deterministic."""
    q = np.array(q0, dtype=float)
    err_norm = np.inf
    for _ in range(iterations):
        jac, pose = jacobian(q, tool)
        err = pose_error(target, pose)
        err_norm = float(np.linalg.norm(err))
        if err_norm < tol:
            break
        jjt = jac @ jac.T + (damping ** 2) * np.eye(6)
        q = np.clip(q + jac.T @ np.linalg.solve(jjt, err), lower, upper)
    else:
        err_norm = float(np.linalg.norm(pose_error(target, tool_pose(q, tool))))
    return q, err_norm
