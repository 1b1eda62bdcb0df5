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


def _expert_stats(args: tuple[str, list[int]]) -> list[dict]:
    """Run the expert on some seeds of one task; per episode: success, length, contact onset,
    and how much the sensors move in the approach interval (the 60 steps before contact)."""
    from .episode import run_episode
    from .phases import APPROACH_STEPS, contact_onset
    from .tasks import load_task

    name, seeds = args
    task = load_task(name)
    out = []
    with World(WorldConfig(cameras={})) as world:
        for seed in seeds:
            tac, prox = [], []

            def record(obs, action):
                tac.append(world.sensor_history("tactile", 1)[0])
                prox.append(world.sensor_history("proximity", 1)[0])

            result = run_episode(world, task, seed, on_step=record)
            tac, prox = np.array(tac, dtype=float), np.array(prox, dtype=float)
            onset = contact_onset(tac, world.sensors[0].resting())
            row = {"seed": seed, "success": result.success, "steps": result.steps, "contact_onset": onset}
            if onset is not None and onset >= APPROACH_STEPS:
                window = slice(onset - APPROACH_STEPS, onset)
                row["approach_proximity_range"] = float((prox[window].max(0) - prox[window].min(0)).max())
                row["approach_tactile_deviation"] = float(np.abs(tac[window] - world.sensors[0].resting()).max())
            out.append(row)
    return out


def bench_experts(episodes: int = 50, workers: int = 2, tasks: list[str] | None = None) -> list[dict]:
    """Scripted-expert success rate and episode statistics per task (both cores by default)."""
    from concurrent.futures import ProcessPoolExecutor

    from .tasks import task_names

    names = tasks or task_names()
    jobs = [(n, list(range(k, episodes, workers))) for n in names for k in range(workers)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(_expert_stats, jobs))
    summary = []
    for name in names:
        eps = [r for (n, _), part in zip(jobs, rows) if n == name for r in part]
        onsets = [r["contact_onset"] for r in eps if r["contact_onset"] is not None]
        ranges = [r["approach_proximity_range"] for r in eps if "approach_proximity_range" in r]
        devs = [r["approach_tactile_deviation"] for r in eps if "approach_tactile_deviation" in r]
        summary.append({
            "task": name, "episodes": len(eps),
            "success_rate": round(float(np.mean([r["success"] for r in eps])), 3),
            "median_steps": float(np.median([r["steps"] for r in eps])),
            "median_contact_onset": float(np.median(onsets)) if onsets else None,
            "median_approach_proximity_range_ad": round(float(np.median(ranges)), 1) if ranges else None,
            "max_approach_tactile_deviation_ad": round(float(np.max(devs)), 1) if devs else None,
        })
    return summary
