"""MovePen: grasp a pen lying on the table and drop it into a container."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..devices.scripted import Grip, Move, Wait, grasp_yaw
from ..sim.world import GRIPPER_MAX
from ..utils.config import Colour, Unit
from . import objects
from .base import ExpertTiming, Region, Task, quat_yaw


@dataclass
class Pen:
    radius: float
    length: float
    mass: float
    color: Colour
    reflectivity: Unit
    friction: float
    grasp_height: float                 # m, TCP height above the table when grasping

    def __post_init__(self):
        if self.radius <= 0 or self.length <= 0 or self.mass <= 0:
            raise ValueError("radius, length and mass must be positive")


@dataclass
class Container:
    inner: tuple[float, float]          # inner size x, y (m)
    wall: float
    height: float
    mass: float
    color: Colour
    reflectivity: Unit
    friction: float

    def __post_init__(self):
        if min(self.inner) <= 0 or self.wall <= 0 or self.height <= 0:
            raise ValueError("inner, wall and height must be positive")

    @property
    def footprint_radius(self) -> float:
        return 0.5 * float(np.hypot(self.inner[0] + 2 * self.wall, self.inner[1] + 2 * self.wall))


@dataclass
class MovePenConfig(objects.Stand):
    pen_region: Region
    container_region: Region
    pen: Pen
    container: Container
    drop_height: float = 0.06           # m above the rim at which the expert carries and drops the pen
    expert: ExpertTiming = field(default_factory=ExpertTiming)


class MovePenTask(Task):
    Config = MovePenConfig
    grasp_object = "pen"

    def place(self, world, rng):
        c = self.config
        poses = self.place_apart(rng, {"pen": c.pen_region, "container": c.container_region},
                                 {"pen": c.pen.length / 2, "container": c.container.footprint_radius})
        p, k = c.pen, c.container
        c.build(world, *poses["pen"][:2], p.length / 2)
        world.objects["pen"] = objects.rod(world, *poses["pen"], p.radius, p.length, p.mass, p.color,
                                           p.reflectivity, p.friction, z=c.riser)
        world.objects["container"] = objects.open_box(world, *poses["container"], k.inner, k.wall, k.height, k.mass,
                                                      k.color, k.reflectivity, k.friction)

    def success(self, world):
        """The pen's centre lies inside the container's inner footprint, below its rim."""
        pen, _ = world.body_pose(world.objects["pen"])
        box, orn = world.body_pose(world.objects["container"])
        yaw = quat_yaw(orn)
        d = pen[:2] - box[:2]
        local = np.array([np.cos(yaw) * d[0] + np.sin(yaw) * d[1], -np.sin(yaw) * d[0] + np.cos(yaw) * d[1]])
        inner = np.array(self.config.container.inner) / 2
        return bool(np.all(np.abs(local) < inner) and pen[2] - box[2] < self.config.container.height)

    def plan(self, world, rng):
        c, e = self.config, self.config.expert.draw(rng)
        pen, pen_orn = world.initial_poses["pen"]
        box, box_orn = world.initial_poses["container"]
        yaw = grasp_yaw(quat_yaw(pen_orn))
        # Carry the pen along the container's longer inner side.
        box_yaw = quat_yaw(box_orn) + (0.0 if c.container.inner[0] >= c.container.inner[1] else np.pi / 2)
        carry_yaw = grasp_yaw(box_yaw)
        grasp = (np.array([pen[0], pen[1], c.riser + c.pen.grasp_height])
                 + rng.uniform(-1, 1, 3) * e["offset"] * [1, 1, 0.5])
        above = grasp + [0.0, 0.0, e["approach_height"]]
        carry_z = max(c.container.height, c.riser) + c.drop_height     # clear of the rim and of the stand
        return [
            Wait(e["start_wait"]),
            Move(above, yaw, e["transfer_speed"], tol=0.006),
            Move(grasp, yaw, e["approach_speed"]),
            Grip(0.0, e["close_steps"]),
            Wait(e["settle_steps"]),
            Move(np.array([grasp[0], grasp[1], carry_z]), yaw, e["lift_speed"], tol=0.01),
            Move(np.array([box[0], box[1], carry_z]), carry_yaw, e["transfer_speed"]),
            Grip(GRIPPER_MAX, 10),
            Wait(e["hold_steps"]),
        ]
