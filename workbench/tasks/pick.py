"""PickCup and PickSponge: grasp one object from above and lift it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..devices.scripted import Grip, Move, Wait, grasp_yaw
from ..utils.config import Colour, Unit
from .base import ExpertTiming, Region, Task, quat_yaw
from . import objects

SHAPES = ("cup", "block")


@dataclass
class PickObject:
    shape: str                          # "cup": size = (radius, height, wall); "block": size = (sx, sy, sz)
    size: tuple[float, ...]
    mass: float                         # kg
    color: Colour
    reflectivity: Unit            # seen by the proximity sensors, 0..1
    friction: float
    grasp_height: float                 # m, TCP height above the table when grasping
    stiffness: float | None = None      # N/m contact stiffness: compliant (soft) object if set
    damping: float | None = None        # N s/m

    def __post_init__(self):
        if self.shape not in SHAPES:
            raise ValueError(f"shape {self.shape!r} unknown; expected one of: {', '.join(SHAPES)}")
        need = 3
        if len(self.size) != need or min(self.size) <= 0:
            raise ValueError(f"size needs {need} positive numbers for a {self.shape}, got {list(self.size)}")
        if self.mass <= 0:
            raise ValueError(f"mass must be positive, got {self.mass}")

    @property
    def footprint_radius(self) -> float:
        return self.size[0] if self.shape == "cup" else 0.5 * float(np.hypot(self.size[0], self.size[1]))


@dataclass
class PickConfig(objects.Stand):
    region: Region
    object: PickObject
    lift: float = 0.10                  # m the object must rise above its start
    expert: ExpertTiming = field(default_factory=ExpertTiming)


class PickTask(Task):
    Config = PickConfig

    def place(self, world, rng):
        c = self.config
        pose = self.place_apart(rng, {"object": c.region}, {"object": c.object.footprint_radius})["object"]
        o = c.object
        c.build(world, pose[0], pose[1], o.footprint_radius)
        if o.shape == "cup":
            radius, height, wall = o.size
            body = objects.cup(world, *pose, radius, height, wall, o.mass, o.color, o.reflectivity, o.friction,
                               z=c.riser)
        else:
            body = objects.block(world, *pose, o.size, o.mass, o.color, o.reflectivity, o.friction,
                                 o.stiffness, o.damping, z=c.riser)
        world.objects["object"] = body

    def success(self, world):
        pos, _ = world.body_pose(world.objects["object"])
        return bool(pos[2] - world.initial_poses["object"][0][2] >= self.config.lift)

    def plan(self, world, rng):
        c, e = self.config, self.config.expert.draw(rng)
        pos, orn = world.initial_poses["object"]
        # A cup is round: keep the wrist near its home yaw. A block is grasped across its short side.
        if c.object.shape == "cup":
            yaw = float(rng.uniform(-0.3, 0.3))
        else:
            sx, sy, _ = c.object.size
            yaw = grasp_yaw(quat_yaw(orn) + (0.0 if sx >= sy else np.pi / 2))
        grasp = np.array([pos[0], pos[1], c.riser + c.object.grasp_height]) + rng.uniform(-1, 1, 3) * e["offset"]
        above = grasp + [0.0, 0.0, e["approach_height"]]
        lifted = grasp + [0.0, 0.0, c.lift + 0.05]
        return [
            Wait(e["start_wait"]),
            Move(above, yaw, e["transfer_speed"], tol=0.006),
            Move(grasp, yaw, e["approach_speed"]),
            Grip(0.0, e["close_steps"]),
            Wait(e["settle_steps"]),
            Move(lifted, yaw, e["lift_speed"]),
            Wait(e["hold_steps"]),
        ]
