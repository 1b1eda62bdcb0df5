"""RGB cameras: one on the wrist ("hand", follows a robot link) and fixed ones ("front").

Rendering is the simulation's bottleneck, so the renderer is TinyRenderer (CPU, deterministic)
with segmentation masks and shadows off, and the robot is drawn from primitive shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bullet import pb
from .cell import CLEAN_LIGHT

SIZE_RANGE = (8, 2048)          # pixels, per side: what TinyRenderer and the bags handle
HAND_BASE = "gripper_base"      # the link a cell's wrist-camera mount is given in


@dataclass
class CameraConfig:
    width: int = 224
    height: int = 224
    fov_deg: float = 60.0
    near: float = 0.01
    far: float = 3.0
    mount: str | None = None            # robot link carrying the camera (optical axis = link +z)
    eye: tuple[float, float, float] = (1.05, -0.45, 0.50)    # fixed cameras only
    target: tuple[float, float, float] = (0.48, 0.0, 0.06)

    def __post_init__(self):
        lo, hi = SIZE_RANGE
        if not (lo <= self.width <= hi and lo <= self.height <= hi):
            raise ValueError(f"camera resolution {self.width}x{self.height} outside {lo}..{hi}")


def default_cameras(size: int = 224) -> dict[str, CameraConfig]:
    return {
        "hand": CameraConfig(size, size, fov_deg=75.0, mount="hand_camera"),
        "front": CameraConfig(size, size, fov_deg=55.0),
    }


def mount_pose(xyz, pitch: float) -> np.ndarray:
    """4x4 optical frame (z forward, x right, y down) at `xyz`, its axis tilted by `pitch` from
    the approach axis (+z) towards -x, image "up" towards +x: the URDF's convention for its camera."""
    c, s = np.cos(pitch), np.sin(pitch)
    tilt = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])      # about y by -pitch
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # about z by 90 degrees
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = tilt @ turn, xyz
    return pose


class Camera:
    def __init__(self, name: str, config: CameraConfig):
        self.name = name
        self.config = config
        c = config
        self.projection = pb.computeProjectionMatrixFOV(c.fov_deg, c.width / c.height, c.near, c.far)
        self.place()

    def place(self, eye_offset=None, target_offset=None, light: dict | None = None, mount=None, front=None) -> None:
        """This episode's pose (a fixed camera's eye and target, `front` = (eye, target) or the
        configured ones, moved by the offsets, m; a robot camera's `mount`, (xyz, pitch) in
        HAND_BASE's frame, instead of its URDF link) and light (`getCameraImage`'s light
        keywords); without arguments, the configured ones."""
        c = self.config
        base_eye, base_target = (c.eye, c.target) if front is None else front
        eye = np.add(base_eye, 0.0 if eye_offset is None else eye_offset)
        target = np.add(base_target, 0.0 if target_offset is None else target_offset)
        self.fixed_view = None if c.mount else pb.computeViewMatrix(eye.tolist(), target.tolist(), (0, 0, 1))
        self.mount = mount_pose(*mount) if mount is not None and c.mount else None
        self.light = dict(CLEAN_LIGHT if light is None else light)

    def view_matrix(self, world) -> tuple[float, ...]:
        if self.fixed_view is not None:
            return self.fixed_view
        if self.mount is None:
            pose = world.robot.link_pose(self.config.mount)
        else:
            pose = world.robot.link_pose(HAND_BASE) @ self.mount
        eye = pose[:3, 3]
        # Optical frame: +z forward, -y up (ROS convention).
        return pb.computeViewMatrix(eye, eye + pose[:3, 2], -pose[:3, 1])

    def project(self, world, points: np.ndarray) -> np.ndarray:
        """[N, 2] image coordinates (x right, y down, in pixels) of world points [N, 3]."""
        c = self.config
        # PyBullet's matrices are OpenGL's: column-major, clip = P V p.
        view = np.asarray(self.view_matrix(world)).reshape(4, 4).T
        proj = np.asarray(self.projection).reshape(4, 4).T
        clip = np.c_[np.asarray(points, dtype=float), np.ones(len(points))] @ (proj @ view).T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1) / 2 * c.width, (1 - ndc[:, 1]) / 2 * c.height]

    def render(self, world) -> np.ndarray:
        """HxWx3 uint8 RGB."""
        c = self.config
        _, _, rgba, _, _ = pb.getCameraImage(
            c.width, c.height, self.view_matrix(world), self.projection, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK, shadow=0, physicsClientId=world.client, **self.light)
        return np.asarray(rgba, dtype=np.uint8).reshape(c.height, c.width, 4)[:, :, :3]
