"""The interface every fingertip sensor modality implements, and the 100 Hz sample buffer.

A modality turns the physics state into one vector of AD counts per sample. The world calls
`on_substep` after every physics step (for quantities that must be integrated, like force) and
`read` at the sensor rate. Adding a third modality means writing one such class and passing it
to the world; nothing else changes. What a modality may read of the world is the `Cell`
protocol below, which `sim.world.World` satisfies (so this module never imports the world).
"""

from __future__ import annotations

import abc
from typing import Protocol

import numpy as np

AD_MAX = 4095  # 12-bit converter


class RobotLinks(Protocol):
    id: int                                   # PyBullet body id
    link_index: dict[str, int]                # link name -> PyBullet link index

    def links_of(self, prefix: str) -> set[int]:
        """The link indices whose names start with `prefix` (a finger's own links)."""


class Cell(Protocol):
    """What a modality reads of the simulated cell: the physics client, the robot's links and the
    optical reflectivity of what a ray hits."""
    client: int
    robot: RobotLinks

    def reflectivity(self, body: int, link: int = -1) -> float:
        """Reflectivity in [0, 1] of a body's link, as the proximity sensors see it."""


class SensorModality(abc.ABC):
    name: str        # topic name under /fingertip/, e.g. "tactile"
    channels: int

    @abc.abstractmethod
    def attach(self, world: Cell, rng: np.random.Generator) -> None:
        """Called once per episode after the scene is built: resolve links, draw calibration."""

    def on_substep(self, world: Cell) -> None:
        """Called after every physics step; default: nothing to integrate."""

    @abc.abstractmethod
    def read(self, world: Cell) -> np.ndarray:
        """One sample: `channels` AD counts as uint16."""

    @abc.abstractmethod
    def resting(self) -> np.ndarray:
        """Expected reading with nothing in contact or in range (this episode's calibration)."""

    def calibration(self) -> dict:
        """What is needed to interpret this episode's counts; stored in the /episode record."""
        return {"resting": [int(v) for v in self.resting()]}


def to_counts(values: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(values), 0, AD_MAX).astype(np.uint16)


class SampleBuffer:
    """Ring buffer of the latest samples of one modality, with their times.

    `history(L)` returns the latest L samples; before L samples exist it repeats the first one,
    which is also how the dataset reader pads, so live and recorded histories are identical.
    """

    def __init__(self, channels: int, capacity: int):
        self.capacity = capacity
        self.values = np.zeros((capacity, channels), dtype=np.uint16)
        self.times = np.zeros(capacity, dtype=np.float64)
        self.count = 0      # samples pushed since the last clear

    def clear(self) -> None:
        self.count = 0

    def push(self, time: float, value: np.ndarray) -> None:
        i = self.count % self.capacity
        self.values[i] = value
        self.times[i] = time
        self.count += 1

    def latest(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The last n samples (n <= capacity and <= count), oldest first."""
        if n > min(self.count, self.capacity):
            raise ValueError(f"asked for {n} samples, buffer holds {min(self.count, self.capacity)}")
        idx = (np.arange(self.count - n, self.count)) % self.capacity
        return self.times[idx].copy(), self.values[idx].copy()

    def history(self, length: int) -> np.ndarray:
        if self.count == 0:
            raise ValueError("no samples yet")
        n = min(length, self.count, self.capacity)
        _, values = self.latest(n)
        if n < length:
            values = np.concatenate([np.repeat(values[:1], length - n, axis=0), values])
        return values
