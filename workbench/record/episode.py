"""One episode: reset the task's scene, let a device act until done, report the outcome.

The same loop records teleop demonstrations, generates scripted ones and evaluates policies:

    obs_0 = reset(seed) ─► a_t = device.get_action(obs_t) ─► obs_{t+1} = world.step(a_t) ─► ...
                                    └─ each step yields the recorded pair (obs_t, a_t)

`EpisodeLoop` advances one control step per call (the teleop window drives it frame by frame);
`run_episode` runs it to the end (experts, evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..devices.base import Device
from ..sim.world import Observation, World
from ..tasks import Task

StepCallback = Callable[[Observation, np.ndarray], None]


@dataclass
class EpisodeResult:
    seed: int
    steps: int                 # control steps taken (number of actions)
    success: bool              # the task's predicate at the end of the episode
    success_step: int | None   # first step at which the predicate held
    timed_out: bool


def expert_rng(seed: int) -> np.random.Generator:
    """The expert's own stream, independent of the scene's and the sensors' (World.reset)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2,)))


class EpisodeLoop:
    """Reset on construction; `step()` applies one action and returns the pair (obs_t, a_t).

    The episode is finished when the device is done, at the task's time limit, or (with
    `stop_after_success_s`, as in evaluation and teleop) once success has held that long. A
    task with `hold_s` succeeds only if its predicate has held that long when the episode ends.
    Without a device, the task's scripted expert acts. With `render_all` False, a step renders
    the cameras only when the device will read them (`Device.reads_images`): for rollouts that
    record nothing; the episode is the same, as rendering does not touch the physics. With a
    `renderer` (sim.render_worker), two frames are in flight: `step()` simulates t+1 and hands it
    to the worker before it waits for the worker's images of t (rendered while this process drew
    and recorded t-1), so the worker never waits for the physics; every observation `step()`
    returns is complete, as without one.
    """

    def __init__(self, world: World, task: Task, seed: int, device: Device | None = None,
                 stop_after_success_s: float | None = None, render_all: bool = True, renderer=None):
        self.world, self.task, self.seed, self.render_all = world, task, seed, render_all
        self.renderer = renderer
        self.obs = world.reset(seed, task.build)
        if renderer is not None:
            renderer.reset(seed, task.build)
        self.device = device if device is not None else task.expert(world, expert_rng(seed))
        self.device.reset()
        hz = world.config.control_hz
        self.limit = task.max_steps(hz)
        self.need = int(round(task.hold_s * hz))        # steps success must have held (a held grasp)
        self.hold = None if stop_after_success_s is None else max(int(round(stop_after_success_s * hz)), self.need)
        self.t, self.held, self.success_step = 0, 0, None
        self.shown = self.obs.images

    @property
    def finished(self) -> bool:
        return (self.t >= self.limit or self.device.done
                or (self.hold is not None and self.held >= self.hold))

    def step(self) -> tuple[Observation, np.ndarray]:
        obs = self.obs
        if self.device.reads_images:
            self._complete(obs)
        command = self.device.get_action(obs)
        if self.renderer is None:
            self.obs = self.world.step(command, render=self.render_all or self.device.reads_images)
        else:
            self.obs = self.world.step(command, render=False)
            self.renderer.submit(self.world)          # renders its cameras while this one renders the rest
            self.obs.images.update({c: self.world.render(c) for c in self.world.cameras
                                    if c not in self.renderer.cameras})
            self._complete(obs)
        action = self.world.action
        self.t += 1
        if self.task.success(self.world):
            self.success_step = self.t if self.success_step is None else self.success_step
            self.held += 1
        else:
            self.held = 0
        return obs, action

    def latest_images(self) -> dict[str, np.ndarray]:
        """The newest camera images there are: with a renderer, those of the step before while
        the current one renders (a window shows them), the current ones once the episode ends."""
        if self.finished:
            self._complete(self.obs)
        return self.obs.images if len(self.obs.images) == len(self.world.cameras) else self.shown

    def _complete(self, obs: Observation) -> Observation:
        """Collect the worker's images of `obs` (the oldest frame in flight) unless they are in."""
        if self.renderer is not None and len(obs.images) < len(self.world.cameras):
            drawn = {c: self.world.finish_image(c, im, obs.frame_step) for c, im in self.renderer.result().items()}
            images = {**obs.images, **drawn}
            obs.images = {c: images[c] for c in self.world.cameras}       # the world's order, as in process
        self.shown = obs.images
        return obs

    def result(self) -> EpisodeResult:
        success = self.task.success(self.world) and self.held >= self.need
        return EpisodeResult(seed=self.seed, steps=self.t, success=success,
                             success_step=self.success_step, timed_out=self.t >= self.limit and not self.device.done)


def run_episode(world: World, task: Task, seed: int, device: Device | None = None,
                on_step: StepCallback | None = None, stop_after_success_s: float | None = None) -> EpisodeResult:
    loop = EpisodeLoop(world, task, seed, device, stop_after_success_s)
    while not loop.finished:
        obs, action = loop.step()
        if on_step is not None:
            on_step(obs, action)
    return loop.result()
