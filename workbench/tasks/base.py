"""What a task is: a scene with randomised placement, a success predicate and a scripted expert.

Numbers live in `tasks/<name>.toml` (dimensions, masses, friction, reflectivity, placement
region, thresholds, expert timing); the behaviour lives in one small class per task kind.
Tasks cost N, methods cost M: nothing outside this package knows which task is running.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..devices.scripted import ScriptedExpert
from ..sim.world import World
from ..utils.config import IntSpan, Span, from_dict
from ..utils.errors import WorkbenchError

# Keep-out disc around the robot base (m, world frame): objects never start there.
ROBOT_KEEPOUT = 0.20


@dataclass
class Region:
    """Uniform placement of an object's centre (m) and yaw (rad) on the table."""
    x: Span
    y: Span
    yaw: Span = (0.0, 0.0)

    def sample(self, rng: np.random.Generator) -> tuple[float, float, float]:
        return (float(rng.uniform(*self.x)), float(rng.uniform(*self.y)), float(rng.uniform(*self.yaw)))


@dataclass
class ExpertTiming:
    """Randomised pacing of the scripted expert (control steps unless stated)."""
    start_wait: IntSpan = (5, 20)           # operator reaction before moving
    transfer_speed: Span = (0.08, 0.11)     # m/s towards the pre-grasp pose
    approach_speed: Span = (0.025, 0.033)   # m/s for the final descent
    approach_height: Span = (0.08, 0.11)    # m above the grasp pose where descent starts
    close_steps: IntSpan = (20, 60)         # gripper closing ramp, like a held key at a chosen speed
    settle_steps: IntSpan = (12, 22)        # hold after closing
    lift_speed: Span = (0.06, 0.08)
    hold_steps: IntSpan = (35, 55)          # hold at the end
    offset: float = 0.012                   # m, uniform grasp-point error per axis (teleop-like)
    tremor: float = 0.004                   # m/s, hand tremor on the twist

    def draw(self, rng: np.random.Generator) -> dict:
        out = {}
        for name, value in vars(self).items():
            if isinstance(value, tuple):
                lo, hi = value
                out[name] = int(rng.integers(lo, hi + 1)) if isinstance(lo, int) else float(rng.uniform(lo, hi))
            else:
                out[name] = value
        return out


@dataclass
class TaskMeta:
    """The top-level keys of a task file, typed like its tables."""
    kind: str
    title: str
    summary: str
    time_limit_s: float

    def __post_init__(self):
        if self.time_limit_s <= 0:
            raise ValueError(f"time_limit_s must be positive, got {self.time_limit_s:g}")


META_KEYS = tuple(TaskMeta.__dataclass_fields__)


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def quat_yaw(q) -> float:
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class Task(abc.ABC):
    """A task built from its TOML file. Subclasses set `Config` (a dataclass) and implement
    `build`, `success` and `plan`."""

    Config: type

    def __init__(self, name: str, path: Path, data: dict):
        self.name = name
        self.path = path
        meta = from_dict(TaskMeta, {k: data.pop(k) for k in META_KEYS if k in data}, str(path))
        self.title, self.summary, self.time_limit_s = meta.title, meta.summary, meta.time_limit_s
        self.config = from_dict(self.Config, data, str(path))

    # --- scene ------------------------------------------------------------------------------
    @abc.abstractmethod
    def build(self, world: World, rng: np.random.Generator) -> None:
        """Add the task's objects (registered in `world.objects` by name) at randomised poses."""

    def place_apart(self, rng: np.random.Generator, regions: dict[str, Region], radii: dict[str, float],
                    clearance: float = 0.02, tries: int = 200) -> dict[str, tuple[float, float, float]]:
        """Sample one pose per object so that footprints (discs) neither overlap each other nor
        the robot's base; a clear error if the regions do not allow it."""
        for _ in range(tries):
            poses = {name: region.sample(rng) for name, region in regions.items()}
            ok = all(math.hypot(x, y) > ROBOT_KEEPOUT + radii[n] for n, (x, y, _) in poses.items())
            names = list(poses)
            for i, a in enumerate(names):
                for b in names[i + 1:]:
                    d = math.dist(poses[a][:2], poses[b][:2])
                    ok &= d > radii[a] + radii[b] + clearance
            if ok:
                return poses
        raise WorkbenchError(f"task {self.name}: could not place {', '.join(regions)} apart and clear of the robot "
                             f"in {tries} tries; widen the regions in {self.path}")

    # --- outcome ----------------------------------------------------------------------------
    @abc.abstractmethod
    def success(self, world: World) -> bool:
        """Whether the task is accomplished in the current simulation state."""

    # --- expert -----------------------------------------------------------------------------
    @abc.abstractmethod
    def plan(self, world: World, rng: np.random.Generator) -> list:
        """The expert's segments for this episode, from the objects' initial poses."""

    def expert(self, world: World, rng: np.random.Generator) -> ScriptedExpert:
        timing = getattr(self.config, "expert", ExpertTiming())
        return ScriptedExpert(self.plan(world, rng), rng, tremor=timing.tremor)

    def max_steps(self, control_hz: int) -> int:
        return int(round(self.time_limit_s * control_hz))

    def describe_objects(self, world: World) -> dict:
        """Initial object poses for the episode record."""
        return {name: {"position": [round(float(v), 5) for v in pos], "yaw": round(quat_yaw(orn), 5)}
                for name, (pos, orn) in world.initial_poses.items()}
