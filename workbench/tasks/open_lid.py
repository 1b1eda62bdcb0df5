"""OpenLid: grasp a container's lid by its handle and lift it off; the container stays put."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..devices.scripted import Grip, Move, Wait, grasp_yaw
from ..utils.config import Colour, Unit
from .base import ExpertTiming, Region, Task, quat_yaw
from .move_pen import Container
from . import objects


@dataclass
class Lid:
    thickness: float
    handle: tuple[float, float, float]  # full size of the handle bar: along, across, height (m)
    mass: float
    color: Colour
    reflectivity: Unit
    friction: float
    grasp_above_lid: float              # m, TCP height above the lid's top surface when grasping

    def __post_init__(self):
        if self.thickness <= 0 or min(self.handle) <= 0 or self.mass <= 0:
            raise ValueError("thickness, handle and mass must be positive")


@dataclass
class OpenLidConfig(objects.Stand):
    region: Region
    container: Container
    lid: Lid
    open_height: float = 0.06           # m the lid must rise above its seat
    container_tolerance: float = 0.015  # m the container may move
    expert: ExpertTiming = field(default_factory=ExpertTiming)


class OpenLidTask(Task):
    Config = OpenLidConfig
    grasp_object = "lid"

    def place(self, world, rng):
        c = self.config
        x, y, yaw = self.place_apart(rng, {"container": c.region}, {"container": c.container.footprint_radius})["container"]
        k, lid = c.container, c.lid
        c.build(world, x, y, k.footprint_radius)
        world.objects["container"] = objects.open_box(world, x, y, yaw, k.inner, k.wall, k.height, k.mass, k.color,
                                                      k.reflectivity, k.friction, z=c.riser)
        world.objects["lid"] = objects.lid(world, x, y, c.riser + k.height + 0.0005, yaw, k.inner, k.wall,
                                           lid.thickness, lid.handle, lid.mass, lid.color, lid.reflectivity,
                                           lid.friction)

    def success(self, world):
        lid, _ = world.body_pose(world.objects["lid"])
        box, _ = world.body_pose(world.objects["container"])
        lid0 = world.initial_poses["lid"][0]
        box0 = world.initial_poses["container"][0]
        return bool(lid[2] - lid0[2] >= self.config.open_height
                    and np.linalg.norm(box - box0) <= self.config.container_tolerance)

    def plan(self, world, rng):
        c, e = self.config, self.config.expert.draw(rng)
        lid, orn = world.initial_poses["lid"]
        yaw = grasp_yaw(quat_yaw(orn))            # the handle bar runs along the lid's x
        top = lid[2] + c.lid.thickness
        grasp = np.array([lid[0], lid[1], top + c.lid.grasp_above_lid]) + rng.uniform(-1, 1, 3) * e["offset"] * [1, 0.5, 0.5]
        return [
            Wait(e["start_wait"]),
            Move(grasp + [0.0, 0.0, e["approach_height"]], yaw, e["transfer_speed"], tol=0.006),
            Move(grasp, yaw, e["approach_speed"]),
            Grip(0.0, e["close_steps"]),
            Wait(e["settle_steps"]),
            Move(grasp + [0.0, 0.0, c.open_height + 0.06], yaw, e["lift_speed"]),
            Wait(e["hold_steps"]),
        ]
