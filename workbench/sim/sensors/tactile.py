"""Force-sensitive-resistor (FSR400-class) tactile cells on the fingertip pad.

Per cell and sample: normal force from PyBullet's contact points on that cell's pad link,
averaged over the physics steps since the last sample -> FSR resistance (open circuit below the
activation force, power law above it, floor at saturation) -> voltage divider with a fixed
measuring resistor -> 12-bit AD count, on top of the channel's resting offset (amplifier bias of
the preloaded pad), plus a small per-episode offset drift and Gaussian read noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bullet import pb
from .base import AD_MAX, SensorModality, to_counts


@dataclass
class TactileConfig:
    cells: tuple[str, ...] = ("left_tactile_cell_0", "left_tactile_cell_1", "left_tactile_cell_2")
    resting: tuple[float, ...] = (312.0, 296.0, 325.0)   # AD counts with no load
    activation_force: float = 0.2      # N; below it the FSR is open circuit
    r_at_1n: float = 6.0e3             # ohm at 1 N
    exponent: float = 0.9              # R = r_at_1n * F^-exponent
    r_min: float = 250.0               # ohm; saturation of the film
    r_measure: float = 3.3e3           # ohm; divider resistor to ground
    episode_offset_std: float = 6.0    # AD; zero-point drift between episodes
    noise_std: float = 2.0             # AD; read noise per sample

    def __post_init__(self):
        if len(self.resting) != len(self.cells):
            raise ValueError(f"tactile: {len(self.cells)} cells but {len(self.resting)} resting values")


class TactileSensor(SensorModality):
    name = "tactile"

    def __init__(self, config: TactileConfig | None = None):
        self.config = config or TactileConfig()
        self.channels = len(self.config.cells)

    def attach(self, world, rng):
        self.rng = rng
        self.robot_id = world.robot.id
        self.client = world.client
        self.links = [world.robot.link_index[c] for c in self.config.cells]
        self.offset = np.array(self.config.resting) + rng.normal(0.0, self.config.episode_offset_std, self.channels)
        self.force_sum = np.zeros(self.channels)
        self.substeps = 0

    def on_substep(self, world):
        for k, link in enumerate(self.links):
            contacts = pb.getContactPoints(bodyA=self.robot_id, linkIndexA=link, physicsClientId=self.client)
            self.force_sum[k] += sum(c[9] for c in contacts if c[2] != self.robot_id)
        self.substeps += 1

    def forces(self) -> np.ndarray:
        """Mean normal force per cell (N) since the last read."""
        return self.force_sum / max(self.substeps, 1)

    def read(self, world):
        force = self.forces()
        self.force_sum[:] = 0.0
        self.substeps = 0
        return to_counts(self.counts_from_force(force) + self.rng.normal(0.0, self.config.noise_std, self.channels))

    def counts_from_force(self, force: np.ndarray) -> np.ndarray:
        """Noise-free AD counts for a given normal force per cell (the FSR + divider chain)."""
        c = self.config
        active = force >= c.activation_force
        r_fsr = np.where(active, c.r_at_1n * np.maximum(force, c.activation_force) ** -c.exponent, np.inf)
        r_fsr = np.maximum(r_fsr, c.r_min)
        fraction = np.where(active, c.r_measure / (c.r_measure + r_fsr), 0.0)   # V_out / V_cc
        return self.offset + (AD_MAX - self.offset) * fraction

    def resting(self):
        return self.offset.copy()

    def calibration(self):
        return {"resting": [round(float(v), 1) for v in self.offset], "cells": list(self.config.cells),
                "activation_force_n": self.config.activation_force}
