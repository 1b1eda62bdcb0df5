"""RGB cameras: one on the wrist ("hand", follows a robot link) and fixed ones ("front").

Rendering is the simulation's bottleneck, so the renderer is TinyRenderer (CPU, deterministic)
with segmentation masks and shadows off, and the robot is drawn from primitive shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from .bullet import pb

SIZE_RANGE = (8, 2048)          # pixels, per side: what TinyRenderer and the bags handle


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


class Camera:
    def __init__(self, name: str, config: CameraConfig):
        self.name = name
        self.config = config
        c = config
        self.projection = pb.computeProjectionMatrixFOV(c.fov_deg, c.width / c.height, c.near, c.far)
        self.fixed_view = None if c.mount else pb.computeViewMatrix(c.eye, c.target, (0, 0, 1))

    def render(self, world) -> np.ndarray:
        """HxWx3 uint8 RGB."""
        c = self.config
        view = self.fixed_view
        if view is None:
            pose = world.robot.link_pose(c.mount)
            eye = pose[:3, 3]
            # Optical frame: +z forward, -y up (ROS convention).
            view = pb.computeViewMatrix(eye, eye + pose[:3, 2], -pose[:3, 1])
        _, _, rgba, _, _ = pb.getCameraImage(
            c.width, c.height, view, self.projection, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK, shadow=0, lightDirection=(0.4, -0.3, 1.0),
            physicsClientId=world.client)
        return np.asarray(rgba, dtype=np.uint8).reshape(c.height, c.width, 4)[:, :, :3]
