"""Reflective optical proximity sensors (LED pulse + phototransistor) on the fingertip module.

Per channel and sample: a cone of rays from the channel's emitter frame (its +z is the optical
axis). Each ray that hits something other than the sensor's own finger returns

    reflectivity(object) * cos(incidence) * ray_weight / (d + d0)^2 * window(d)

where window(d) = (1 - (d / range)^2)^2 fades the return to zero at the range limit, so a
channel reads its resting (ambient) value when nothing is within a few centimetres. The summed
intensity is scaled to AD counts on top of the channel's ambient offset, plus per-episode
zero-point drift and read noise, and saturates at 4095. The reading rises monotonically as a
surface approaches along the axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bullet import pb
from ..kinematics import quat_to_matrix
from .base import SensorModality, to_counts


@dataclass
class ProximityConfig:
    frames: tuple[str, ...] = (
        "left_proximity_0_inner_distal", "left_proximity_1_inner_middle", "left_proximity_2_inner_proximal",
        "left_proximity_3_tip_center", "left_proximity_4_tip_inward", "left_proximity_5_outer")
    own_links_prefix: str = "left_"      # hits on links of the sensor's own finger are ignored
    resting: tuple[float, ...] = (205.0, 190.0, 214.0, 181.0, 199.0, 226.0)   # ambient AD counts
    range: float = 0.06                  # m; returns fade to zero at this distance
    d0: float = 0.008                    # m; near-field softening of 1/d^2 (dark objects stay unsaturated)
    cone_half_angle_deg: float = 12.0
    ring_rays: int = 6                   # rays on the cone besides the central one
    gain_reference: float = 2800.0       # AD above ambient for a white (reflectivity 1) plate at 10 mm
    episode_offset_std: float = 12.0     # AD; zero-point drift between episodes
    noise_std: float = 3.0               # AD

    def __post_init__(self):
        if len(self.resting) != len(self.frames):
            raise ValueError(f"proximity: {len(self.frames)} frames but {len(self.resting)} resting values")
        if self.range <= 0 or self.d0 <= 0:
            raise ValueError("proximity: range and d0 must be positive")


def _window(d: np.ndarray, rng: float) -> np.ndarray:
    return np.where(d < rng, (1.0 - (d / rng) ** 2) ** 2, 0.0)


class ProximitySensor(SensorModality):
    name = "proximity"

    def __init__(self, config: ProximityConfig | None = None):
        c = self.config = config or ProximityConfig()
        self.channels = len(c.frames)
        # Ray directions in the emitter frame: the axis, then a ring on the cone.
        half = np.radians(c.cone_half_angle_deg)
        az = np.linspace(0.0, 2 * np.pi, c.ring_rays, endpoint=False)
        ring = np.stack([np.sin(half) * np.cos(az), np.sin(half) * np.sin(az), np.full_like(az, np.cos(half))], 1)
        self.directions = np.concatenate([[[0.0, 0.0, 1.0]], ring])
        # Emission falls off away from the axis (cos^4); weights sum to one.
        w = self.directions[:, 2] ** 4
        self.weights = w / w.sum()
        self.gain = c.gain_reference * (0.01 + c.d0) ** 2 / _window(np.array(0.01), c.range)

    def attach(self, world, rng):
        self.rng = rng
        self.world = world
        self.links = [world.robot.link_index[f] for f in self.config.frames]
        self.own = world.robot.links_of(self.config.own_links_prefix)
        self.offset = np.array(self.config.resting) + rng.normal(0.0, self.config.episode_offset_std, self.channels)

    def intensities(self) -> np.ndarray:
        """Noise-free reflected intensity per channel (before scaling to counts).

        Called 100 times a second in every episode, so the rays are built and scored as arrays."""
        w, c = self.world, self.config
        states = pb.getLinkStates(w.robot.id, self.links, computeForwardKinematics=True,
                                  physicsClientId=w.client)
        n_rays = len(self.directions)
        origins = np.array([st[4] for st in states])                                  # [C, 3]
        rots = np.stack([quat_to_matrix(st[5]) for st in states])                     # [C, 3, 3]
        ends = (origins[:, None, :] + (self.directions @ rots.transpose(0, 2, 1)) * c.range).reshape(-1, 3)
        starts = np.repeat(origins, n_rays, 0)
        hits = pb.rayTestBatch(starts.tolist(), ends.tolist(), physicsClientId=w.client)
        found = [(i, h) for i, h in enumerate(hits)
                 if h[0] >= 0 and not (h[0] == w.robot.id and h[1] in self.own)]
        out = np.zeros(self.channels)
        if not found:
            return out
        idx = np.array([i for i, _ in found])
        d = np.array([h[2] for _, h in found]) * c.range
        normals = np.array([h[4] for _, h in found])
        dirs = (ends[idx] - starts[idx]) / c.range
        cos_inc = np.maximum(0.0, -np.einsum("ij,ij->i", normals, dirs))
        refl = np.array([w.reflectivity(h[0], h[1]) for _, h in found])
        term = refl * cos_inc * self.weights[idx % n_rays] * _window(d, c.range) / (d + c.d0) ** 2
        return np.bincount(idx // n_rays, weights=term, minlength=self.channels)

    def read(self, world):
        value = self.offset + self.gain * self.intensities()
        return to_counts(value + self.rng.normal(0.0, self.config.noise_std, self.channels))

    def resting(self):
        return self.offset.copy()

    def calibration(self):
        return {"resting": [round(float(v), 1) for v in self.offset], "frames": list(self.config.frames),
                "range_m": self.config.range}
