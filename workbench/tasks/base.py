"""What a task is: a scene with randomised placement, a success predicate and a scripted expert.

Numbers live in `tasks/<name>.toml` (dimensions, masses, friction, reflectivity, placement
region, thresholds, expert timing); the behaviour lives in one small class per task kind.
Tasks cost N, methods cost M: nothing outside this package knows which task is running.

A task file may also carry the realism of a real cell, each a mechanism of its own that every
task kind takes: `[vary]` (any of the config's numbers and colours drawn per episode,
`variation.py`), `[cell]` (cameras, light, table, textures and distractors, `sim/cell.py`; or
`cell = "lab"`, the shared `tasks/cells/lab.toml`) and `hold_s` (success needs the predicate to have held that long: a
grasp that slips fails). A realistic variant is a task file of its own (`pick_cup_real`), so
the clean scene keeps its name and its results; a file with `base` and `only` keeps some of a
variant's mechanisms (an ablation, `derive.py`); `between_sessions` names those that stay fixed
while demonstrations are recorded (`sessions.py`).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np

from ..devices.scripted import ScriptedExpert
from ..sim.cell import CellConfig
from ..sim.world import ROBOT_KEEPOUT, World, WorldConfig
from ..utils.config import IntSpan, Span, Within, from_dict
from ..utils.errors import WorkbenchError
from .derive import cell_table, realism_keys
from .sessions import in_demonstration_session, session_keys, without
from .variation import Variation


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
    hold_s: Annotated[float, Within(0.0, 60.0)] = 0.0     # success must have held this long (s)
    paper: str = ""             # the paper's task this file stands for (a variant's), for the tables' paper column

    def __post_init__(self):
        if self.time_limit_s <= 0:
            raise ValueError(f"time_limit_s must be positive, got {self.time_limit_s:g}")


META_KEYS = tuple(TaskMeta.__dataclass_fields__)


def load_cell(cell, path: Path) -> CellConfig:
    """A task file's `[cell]` table, or the shared `tasks/cells/<name>.toml` that `cell = "<name>"` names."""
    source = f"{path.parent / 'cells' / cell}.toml (the cell of {path})" if isinstance(cell, str) else str(path)
    return from_dict(CellConfig, cell_table(cell, path), source, "cell")


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def quat_yaw(q) -> float:
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class Task(abc.ABC):
    """A task built from its TOML file. Subclasses set `Config` (a dataclass) and implement
    `place`, `success` and `plan`, reading `self.config`: the current episode's (drawn by
    `build` from `file_config` and the `[vary]` table)."""

    Config: type
    grasp_object = "object"     # the `world.objects` key the gripper is meant to close on (eval's closing offset)

    def __init__(self, name: str, path: Path, data: dict):
        self.name = name
        self.path = path
        sessions = data.pop("between_sessions", None)
        sessions = () if sessions is None else session_keys(sessions, realism_keys(data, path), path)
        meta = from_dict(TaskMeta, {k: data.pop(k) for k in META_KEYS if k in data}, str(path))
        self.title, self.summary, self.time_limit_s = meta.title, meta.summary, meta.time_limit_s
        self.hold_s, self.paper = meta.hold_s, meta.paper
        vary, cell = data.pop("vary", None), data.pop("cell", None)
        self.derived: dict | None = data.pop("derived", None)     # {"base", "only"} of a derived file
        self.file_config = self.config = from_dict(self.Config, data, str(path))
        if vary is not None and not isinstance(vary, dict):
            raise WorkbenchError(f"{path}: vary: expected a table, got {type(vary).__name__} {vary!r}")
        self.variation = Variation(vary, self.file_config, str(path)) if vary else None
        self.cell = None if cell is None else load_cell(cell, path)
        self.between_sessions = sessions
        self._session = (self.variation, self.cell)          # what the demonstrations' session draws
        if sessions:
            same_day_vary, same_day_cell = without(vary, cell_table(cell, path), sessions)
            self._session = (Variation(same_day_vary, self.file_config, str(path)) if same_day_vary else None,
                             None if cell is None else from_dict(CellConfig, same_day_cell, str(path), "cell"))
        steps = self.max_steps(WorldConfig.control_hz)
        if self.cell is not None and self.cell.camera_latency[1] >= steps:
            raise WorkbenchError(f"{path}: cell.camera_latency: expected control steps in [0, {steps - 1}] (the "
                                 f"episode is {steps} steps at {WorldConfig.control_hz} Hz), "
                                 f"got {list(self.cell.camera_latency)}")
        if self.hold_s >= self.time_limit_s:
            raise WorkbenchError(f"{path}: hold_s: expected less than time_limit_s ({self.time_limit_s:g}), "
                                 f"got {self.hold_s:g}")
        self.drawn: dict = {}

    @property
    def realistic(self) -> bool:
        """Whether the file adds any of a real cell's realism to the clean scene."""
        return bool(self.variation or self.cell or self.hold_s)

    # --- scene ------------------------------------------------------------------------------
    def build(self, world: World, rng: np.random.Generator) -> None:
        """Draw this episode's config, place the objects, then draw the cell (in that order, so
        a file without `[vary]` and `[cell]` draws exactly what it always drew). A demonstration's
        seed draws without the file's `between_sessions` (`sessions.py`)."""
        variation, cell = self._session if in_demonstration_session(world.seed) else (self.variation, self.cell)
        self.config, self.drawn = variation.draw(self.file_config, rng) if variation else (self.file_config, {})
        self.place(world, rng)
        if cell is not None:
            world.apply_cell(cell.draw(rng, world.footprints()))

    @abc.abstractmethod
    def place(self, world: World, rng: np.random.Generator) -> None:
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

    def describe_variant(self, world: World) -> dict | None:
        """What this episode drew, for the episode record (None for a clean scene)."""
        if not self.realistic:
            return None
        out = {"hold_s": self.hold_s, "vary": dict(self.drawn), "cell": world.cell.describe()}
        if self.between_sessions:
            out["session"] = {"demonstrations": in_demonstration_session(world.seed),
                              "between_sessions": list(self.between_sessions)}
        return out | ({"derived": self.derived} if self.derived else {})

    def describe_objects(self, world: World) -> dict:
        """Initial object poses for the episode record."""
        return {name: {"position": [round(float(v), 5) for v in pos], "yaw": round(quat_yaw(orn), 5)}
                for name, (pos, orn) in world.initial_poses.items()}
