"""Speed benchmarks: `workbench bench sim` measures control steps per second of the World.

Figures are printed, never asserted in tests: they depend on the machine.
"""

from __future__ import annotations

import time

import numpy as np

from .cameras import default_cameras
from .world import GRIPPER_MAX, TwistCommand, World, WorldConfig


def _bench_scene(world: World, rng: np.random.Generator) -> None:
    world.add_box((0.025, 0.025, 0.04), (0.5, 0.0, 0.04), mass=0.2, color=(0.9, 0.9, 0.9, 1), reflectivity=0.9)


def _grasp_motion(step: int) -> TwistCommand:
    """Descend onto the box, close, lift, open and rise back: contacts and proximity returns included."""
    phase = step % 150
    if phase < 60:
        return TwistCommand(np.array([0, 0, -0.1, 0, 0, 0.0]), GRIPPER_MAX)
    if phase < 90:
        return TwistCommand(np.zeros(6), 0.0)
    if phase < 120:
        return TwistCommand(np.array([0, 0, 0.1, 0, 0, 0.0]), 0.0)
    return TwistCommand(np.array([0, 0, 0.1, 0, 0, 0.0]), GRIPPER_MAX)


def bench_sim(steps: int = 300, seed: int = 0) -> list[dict]:
    """Control steps per second for growing configurations of the simulation, one core."""
    configs = [
        ("physics", {}, []),
        ("physics+sensors", {}, None),
        ("physics+sensors+cameras96", default_cameras(96), None),
        ("physics+sensors+cameras224", default_cameras(224), None),
    ]
    results = []
    for name, cameras, sensors in configs:
        config = WorldConfig(cameras=cameras)
        with World(config, sensors=sensors) as world:
            world.reset(seed, _bench_scene)
            start = time.perf_counter()
            for k in range(steps):
                world.step(_grasp_motion(k))
            elapsed = time.perf_counter() - start
        rate = steps / elapsed
        results.append({"name": name, "steps_per_s": round(rate, 1),
                        "realtime_factor": round(rate / config.control_hz, 2)})
    return results
