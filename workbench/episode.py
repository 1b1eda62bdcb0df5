"""One episode: reset the task's scene, let a device act until done, report the outcome.

The same loop records teleop demonstrations, generates scripted ones and evaluates policies:

    obs_0 = reset(seed) ─► device.get_action(obs_t) = a_t ─► world.step(a_t) = obs_{t+1} ─► ...
                                         └─ on_step(obs_t, a_t) (recording, live views)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .devices.base import Device
from .tasks import Task
from .world import Observation, World

StepCallback = Callable[[Observation, np.ndarray], None]


@dataclass
class EpisodeResult:
    seed: int
    steps: int                 # control steps taken (number of actions)
    success: bool
    success_step: int | None   # first step at which the task's predicate held
    timed_out: bool


def expert_rng(seed: int) -> np.random.Generator:
    """The expert's own stream, independent of the scene's and the sensors' (World.reset)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2,)))


def run_episode(world: World, task: Task, seed: int, device: Device | None = None,
                on_step: StepCallback | None = None, stop_after_success_s: float | None = None) -> EpisodeResult:
    """Run one episode. Without a device, the task's scripted expert acts.

    The episode ends when the device is done, at the task's time limit, or (if
    `stop_after_success_s` is set, as in evaluation) once success has held that long.
    """
    obs = world.reset(seed, task.build)
    if device is None:
        device = task.expert(world, expert_rng(seed))
    device.reset()
    limit = task.max_steps(world.config.control_hz)
    hold = None if stop_after_success_s is None else int(round(stop_after_success_s * world.config.control_hz))
    success_step, held, t = None, 0, 0
    while t < limit and not device.done:
        command = device.get_action(obs)
        next_obs = world.step(command)
        if on_step is not None:
            on_step(obs, world.action)
        obs = next_obs
        t += 1
        if task.success(world):
            success_step = t if success_step is None else success_step
            held += 1
            if hold is not None and held >= hold:
                break
        else:
            held = 0
    return EpisodeResult(seed=seed, steps=t, success=task.success(world), success_step=success_step,
                         timed_out=t >= limit and not device.done)
