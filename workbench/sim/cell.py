"""What a real cell adds to the clean scene, as a task file's `[cell]` table sets it.

    capture ─► latency (2-4 control steps, as USB cameras deliver) ─► drops (the previous frame
             again) ─► sensor noise ─► the observation's image
    per episode: the fixed camera's pose jitter, the light, the table's colour and wood grain,
                 printed patterns on the objects (`textures.py`), other things on the bench
                 (distractors: boxes and cylinders of any colour, clear of the task's objects)
    per cell: where the wrist camera is mounted (e.g. on a flange bracket beside the gripper's housing)

Without the table every setting keeps the clean cell's value and nothing is drawn, so clean
scenes stay bit for bit what they were. The fingertip sensors are not touched here: they keep
their 100 Hz and their own noise model (`sensors.py`). Each setting's real-world counterpart and
the source of its magnitude are stated where a task file sets it and in the README.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from ..utils.config import ColourSpan, IntSpan, Ordered, Span, Unit, Within

# TinyRenderer's defaults, which the clean cell renders with.
CLEAN_LIGHT = {"lightDirection": (0.4, -0.3, 1.0)}
CLEAN_TABLE_COLOR = (0.55, 0.45, 0.35, 1.0)
# Distractors stand on the table area the arm works over (m, world frame), are dynamic (a policy
# may knock them over) and draw their colours per channel from DISTRACTOR_SHADES.
BENCH_X, BENCH_Y = (0.30, 0.75), (-0.35, 0.35)
DISTRACTOR_SHADES = (0.1, 0.95)
DISTRACTOR_GAP = 0.01       # m between two distractors' footprints
PLACE_TRIES = 50            # positions tried per distractor before the bench counts as full


@dataclass
class CellConfig:
    camera_latency: IntSpan = (0, 0)              # control steps from a frame's capture to its delivery
    frame_drop: Unit = 0.0                        # chance that a capture is lost: the previous one comes again
    image_noise: Annotated[float, Within(0.0, 50.0)] = 0.0        # σ of the pixel noise, in 8-bit levels
    front_jitter: Annotated[float, Within(0.0, 0.1)] = 0.0        # m, uniform per axis on the fixed camera's eye and target
    light_azimuth: Span | None = None             # rad about z of the light's direction
    light_elevation: Annotated[tuple[float, float], Within(0.05, 1.5708)] | None = None   # rad above the table
    light_ambient: Span | None = None             # TinyRenderer coefficients (clean: 0.6, 0.35, 0.05)
    light_diffuse: Span | None = None
    light_specular: Span | None = None            # glare on the objects
    table_color: ColourSpan | None = None
    # The wrist camera's optical centre (m) in the gripper base's frame (z: the approach axis, x:
    # the camera's side) and its optical axis' tilt (rad) from the approach axis towards the
    # fingers; the URDF's camera (clean: [0.05, 0, 0.101], 0.30) and its drawn housing give way.
    hand_camera_xyz: Annotated[tuple[float, float, float], Within(-0.3, 0.3)] | None = None
    hand_camera_pitch: Annotated[float, Within(-1.2, 1.2)] | None = None
    # The fixed camera's eye and the point it looks at (m, world frame) where the cell mounts it
    # elsewhere than the clean cell's tripod (e.g. above the bench); its jitter applies on top.
    front_camera_eye: Annotated[tuple[float, float, float], Within(-3.0, 3.0)] | None = None
    front_camera_target: Annotated[tuple[float, float, float], Within(-3.0, 3.0)] | None = None
    # Other things on the bench, per episode: a count, their half-width (box) or radius
    # (cylinder), their height, and how far (m) their footprints stay from the task's objects'
    # (2F-140 fingers open 7 cm either side of the tool axis: the expert's grasp stays clear).
    distractors: Annotated[tuple[int, int], Ordered(), Within(0, 8)] = (0, 0)
    distractor_size: Annotated[tuple[float, float], Ordered(), Within(0.01, 0.1)] = (0.02, 0.045)
    distractor_height: Annotated[tuple[float, float], Ordered(), Within(0.01, 0.2)] = (0.03, 0.10)
    distractor_clearance: Annotated[float, Within(0.0, 0.3)] = 0.08
    distractor_mass: Annotated[float, Within(0.01, 5.0)] = 0.3        # kg
    distractor_reflectivity: Unit = 0.6
    # Textures, per episode: a wood grain on the table top (how much darker its dark stripes are)
    # and printed bands on the task's objects (how much of another colour they mix in).
    table_grain: Annotated[tuple[float, float], Ordered(), Within(0.0, 1.0)] | None = None
    object_print: Annotated[tuple[float, float], Ordered(), Within(0.0, 1.0)] | None = None

    def __post_init__(self):
        for a, b, what in (("hand_camera_xyz", "hand_camera_pitch", "the wrist camera's mount"),
                           ("front_camera_eye", "front_camera_target", "the fixed camera's pose")):
            if (getattr(self, a) is None) != (getattr(self, b) is None):
                raise ValueError(f"{a}, {b}: expected both ({what}) or neither")
        if self.front_camera_eye is not None and np.allclose(self.front_camera_eye, self.front_camera_target):
            raise ValueError("front_camera_target: expected a point other than front_camera_eye, "
                             f"got {list(self.front_camera_target)} for both")
        if self.camera_latency[0] < 0:
            raise ValueError(f"camera_latency: expected control steps >= 0, got {list(self.camera_latency)}")
        for name in ("light_ambient", "light_diffuse", "light_specular"):
            span = getattr(self, name)
            if span is not None and not 0.0 <= span[0] <= span[1] <= 2.0:
                raise ValueError(f"{name}: expected [low, high] within [0, 2], got {list(span)}")

    def draw(self, rng: np.random.Generator, keep_clear: tuple = ()) -> "CellDraw":
        """One episode's cell; draws only what the table sets, in a fixed order. `keep_clear`:
        discs (x, y, radius) that distractors stay `distractor_clearance` away from."""
        lo, hi = self.camera_latency
        latency = int(rng.integers(lo, hi + 1)) if hi > lo else lo
        offsets = rng.uniform(-1, 1, (2, 3)) * self.front_jitter if self.front_jitter else np.zeros((2, 3))
        light = None
        if any(getattr(self, k) is not None for k in ("light_azimuth", "light_elevation", "light_ambient",
                                                      "light_diffuse", "light_specular")):
            az = float(rng.uniform(*self.light_azimuth)) if self.light_azimuth else math.atan2(-0.3, 0.4)
            el = float(rng.uniform(*self.light_elevation)) if self.light_elevation else math.atan2(1.0, 0.5)
            light = {"lightDirection": (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))}
            for key, name in (("lightAmbientCoeff", "light_ambient"), ("lightDiffuseCoeff", "light_diffuse"),
                              ("lightSpecularCoeff", "light_specular")):
                span = getattr(self, name)
                if span is not None:
                    light[key] = float(rng.uniform(*span))
        table = None
        if self.table_color is not None:
            u = rng.uniform()
            table = tuple(float(a + u * (b - a)) for a, b in zip(*self.table_color))
        mount = None if self.hand_camera_xyz is None else (self.hand_camera_xyz, self.hand_camera_pitch)
        front = None if self.front_camera_eye is None else (self.front_camera_eye, self.front_camera_target)
        distractors = self._distractors(rng, keep_clear) if self.distractors[1] else ()
        grain, prints = ((float(rng.uniform(*span)), int(rng.integers(2**31))) if span else None
                         for span in (self.table_grain, self.object_print))
        return CellDraw(latency, self.frame_drop, self.image_noise, offsets[0], offsets[1], light, table, mount,
                        distractors, self.distractor_mass, self.distractor_reflectivity, grain, prints, front)

    def _distractors(self, rng: np.random.Generator, keep_clear) -> tuple["Distractor", ...]:
        """Up to the drawn count, each where it clears `keep_clear` and the others (fewer where
        the bench is full; the episode record says how many stood)."""
        clear = [(x, y, r + self.distractor_clearance) for x, y, r in keep_clear]
        placed: list[Distractor] = []
        for _ in range(int(rng.integers(self.distractors[0], self.distractors[1] + 1))):
            shape = "box" if rng.random() < 0.5 else "cylinder"
            size, height = float(rng.uniform(*self.distractor_size)), float(rng.uniform(*self.distractor_height))
            color = tuple(float(v) for v in rng.uniform(*DISTRACTOR_SHADES, 3)) + (1.0,)
            yaw = float(rng.uniform(-math.pi, math.pi))
            radius = footprint_radius(shape, size)
            discs = clear + [(d.x, d.y, d.radius + DISTRACTOR_GAP) for d in placed]
            for _ in range(PLACE_TRIES):
                x, y = float(rng.uniform(*BENCH_X)), float(rng.uniform(*BENCH_Y))
                if all(math.hypot(x - cx, y - cy) > radius + cr for cx, cy, cr in discs):
                    placed.append(Distractor(shape, x, y, yaw, size, height, color))
                    break
        return tuple(placed)


def footprint_radius(shape: str, size: float) -> float:
    """The radius of the disc about its centre that a distractor of `shape` and `size` stands in."""
    return size * (math.sqrt(2) if shape == "box" else 1.0)


@dataclass(frozen=True)
class Distractor:
    """One thing on the bench besides the task's objects: a box (half-width `size`) or a
    cylinder (radius `size`), standing on the table."""
    shape: str
    x: float
    y: float
    yaw: float
    size: float
    height: float
    color: tuple

    @property
    def radius(self) -> float:
        return footprint_radius(self.shape, self.size)

    def describe(self) -> dict:
        return {"shape": self.shape, "xy_m": [round(self.x, 4), round(self.y, 4)], "yaw_rad": round(self.yaw, 4),
                "size_m": round(self.size, 4), "height_m": round(self.height, 4),
                "color": [round(v, 3) for v in self.color]}


@dataclass
class CellDraw:
    """One episode's cell, as the world applies it."""
    latency: int = 0
    frame_drop: float = 0.0
    image_noise: float = 0.0
    eye_offset: np.ndarray | None = None
    target_offset: np.ndarray | None = None
    light: dict | None = None
    table_color: tuple | None = None
    hand_mount: tuple | None = None             # (xyz, pitch): the wrist camera's, as CellConfig sets it
    distractors: tuple[Distractor, ...] = ()
    distractor_mass: float = 0.3
    distractor_reflectivity: float = 0.6
    table_grain: tuple[float, int] | None = None        # (contrast, texture seed)
    object_print: tuple[float, int] | None = None
    front_pose: tuple | None = None             # (eye, target): the fixed camera's, as CellConfig sets it

    @property
    def delays_frames(self) -> bool:
        return self.latency > 0 or self.frame_drop > 0

    def describe(self) -> dict:
        """For the episode record."""
        out = {"camera_latency_steps": self.latency, "frame_drop": self.frame_drop, "image_noise": self.image_noise}
        if self.eye_offset is not None and np.any(self.eye_offset):
            out["front_eye_offset_m"] = [round(float(v), 5) for v in self.eye_offset]
            out["front_target_offset_m"] = [round(float(v), 5) for v in self.target_offset]
        if self.light is not None:
            out["light"] = {k: [round(float(x), 4) for x in v] if isinstance(v, tuple) else round(v, 4)
                            for k, v in self.light.items()}
        if self.table_color is not None:
            out["table_color"] = [round(v, 4) for v in self.table_color]
        if self.hand_mount is not None:
            out["hand_camera_xyz_m"], out["hand_camera_pitch_rad"] = list(self.hand_mount[0]), self.hand_mount[1]
        if self.front_pose is not None:
            out["front_camera_eye_m"], out["front_camera_target_m"] = (list(v) for v in self.front_pose)
        if self.distractors:
            out["distractors"] = [d.describe() for d in self.distractors]
        for name in ("table_grain", "object_print"):
            if getattr(self, name) is not None:
                contrast, seed = getattr(self, name)
                out[name] = {"contrast": round(contrast, 4), "seed": seed}
        return out


class FrameClock:
    """Which capture each control step delivers: the newest one at least `latency` steps old
    that was not dropped (step 0's capture until there is one). The drops are drawn once per
    step, whether or not anything renders, so the frames do not depend on when images are read."""

    def __init__(self, latency: int, drop: float, rng: np.random.Generator):
        self.latency, self.drop, self.rng = latency, drop, rng
        self.kept: list[bool] = []

    def tick(self) -> int:
        """Advance to the next step (the first call is step 0); the step whose capture it delivers."""
        self.kept.append(bool(self.rng.random() >= self.drop) or not self.kept)
        s = len(self.kept) - 1 - self.latency
        while s > 0 and not self.kept[s]:
            s -= 1
        return max(s, 0)


def add_noise(image: np.ndarray, sigma: float, key: tuple[int, ...]) -> np.ndarray:
    """Gaussian pixel noise drawn from `key` (episode seed, capture step, camera), so a frame
    gets the same noise however often it is delivered or rendered."""
    rng = np.random.default_rng(key)
    noisy = image.astype(np.float32) + rng.standard_normal(image.shape, dtype=np.float32) * sigma
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
