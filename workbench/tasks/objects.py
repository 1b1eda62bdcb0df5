"""Task objects assembled from primitive parts (fast to render, exact to collide).

Every builder puts the body's frame at the centre of its footprint on the table (z = 0 at the
bottom) unless stated, and returns the PyBullet body id.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

from ..sim.world import Part, World
from ..utils.config import Colour, Unit, Within
from .base import yaw_quat


FOOT_GAP = 0.002     # m between the table and a cup's wall boxes (inside its 8 mm bottom disc)


def cup(world: World, x: float, y: float, yaw: float, radius: float, height: float, wall: float, mass: float,
        color, reflectivity: float, friction: float, segments: int = 16, z: float = 0.0) -> int:
    """A hollow cylinder with a bottom: a ring of wall boxes standing on a disc.

    The cup stands on the disc alone, as a real cup on its foot: the walls start `FOOT_GAP` above
    the table (hidden behind the disc's rim), so the table holds the disc's few contact points
    instead of 4 more per wall box, which made PickCup's physics step four times the others'."""
    parts = [Part("cylinder", (radius, 0.008), (0.0, 0.0, 0.004))]
    half_t = radius * math.tan(math.pi / segments) + 0.001
    r_c = radius - wall / 2
    half_h = (height - FOOT_GAP) / 2
    for k in range(segments):
        a = 2 * math.pi * k / segments
        parts.append(Part("box", (wall / 2, half_t, half_h), (r_c * math.cos(a), r_c * math.sin(a), FOOT_GAP + half_h),
                          yaw_quat(a)))
    return world.add_body(parts, (x, y, z), yaw_quat(yaw), mass=mass, color=color,
                          reflectivity=reflectivity, friction=friction)


def block(world: World, x: float, y: float, yaw: float, size, mass: float, color, reflectivity: float,
          friction: float, stiffness: float | None = None, damping: float | None = None, z: float = 0.0) -> int:
    """A box of full size (sx, sy, sz) resting on the table (or at `z`); stiffness makes it compliant (a sponge)."""
    sx, sy, sz = size
    return world.add_body([Part("box", (sx / 2, sy / 2, sz / 2), (0.0, 0.0, sz / 2))], (x, y, z), yaw_quat(yaw),
                          mass=mass, color=color, reflectivity=reflectivity, friction=friction,
                          contact_stiffness=stiffness, contact_damping=damping)


def coaster(world: World, x: float, y: float, radius: float, height: float, color, reflectivity: float) -> int:
    """A static disc on the table that an object stands on, so its height varies per episode."""
    return world.add_body([Part("cylinder", (radius, height), (0.0, 0.0, height / 2))], (x, y, 0.0), mass=0.0,
                          color=color, reflectivity=reflectivity, friction=0.8)


@dataclass(kw_only=True)
class Stand:
    """A task config's stand: the object lies on a static disc `riser` m high (0: on the table), so
    the height it is grasped at differs per episode when `[vary]` draws `riser`."""
    riser: Annotated[float, Within(0.0, 0.2)] = 0.0
    riser_margin: Annotated[float, Within(0.0, 0.2)] = 0.015   # m beyond the footprint: a coaster's
    riser_color: Colour = (0.62, 0.48, 0.33, 1.0)     # cork
    riser_reflectivity: Unit = 0.4

    def build(self, world: World, x: float, y: float, radius: float) -> None:
        """The disc under an object whose footprint has `radius`, `riser_margin` wider all round."""
        if self.riser > 0:
            world.objects["riser"] = coaster(world, x, y, radius + self.riser_margin, self.riser, self.riser_color,
                                             self.riser_reflectivity)


def rod(world: World, x: float, y: float, yaw: float, radius: float, length: float, mass: float, color,
        reflectivity: float, friction: float, z: float = 0.0) -> int:
    """A cylinder lying at height z along its local x axis (a pen); frame at its centre."""
    along_x = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))
    return world.add_body([Part("cylinder", (radius, length), (0.0, 0.0, 0.0), along_x)], (x, y, z + radius),
                          yaw_quat(yaw), mass=mass, color=color, reflectivity=reflectivity, friction=friction)


def open_box(world: World, x: float, y: float, yaw: float, inner, wall: float, height: float, mass: float,
             color, reflectivity: float, friction: float, z: float = 0.0) -> int:
    """A container open at the top, inner size (ix, iy), walls `wall` thick and `height` tall, its
    bottom at height z."""
    ix, iy = inner
    ox, oy = ix / 2 + wall, iy / 2 + wall
    parts = [
        Part("box", (ox, oy, wall / 2), (0.0, 0.0, wall / 2)),
        Part("box", (wall / 2, oy, height / 2), (ix / 2 + wall / 2, 0.0, height / 2)),
        Part("box", (wall / 2, oy, height / 2), (-ix / 2 - wall / 2, 0.0, height / 2)),
        Part("box", (ix / 2, wall / 2, height / 2), (0.0, iy / 2 + wall / 2, height / 2)),
        Part("box", (ix / 2, wall / 2, height / 2), (0.0, -iy / 2 - wall / 2, height / 2)),
    ]
    return world.add_body(parts, (x, y, z), yaw_quat(yaw), mass=mass, color=color,
                          reflectivity=reflectivity, friction=friction)


def lid(world: World, x: float, y: float, z: float, yaw: float, inner, wall: float, thickness: float,
        handle, mass: float, color, reflectivity: float, friction: float) -> int:
    """A lid for `open_box`: a plate over the walls, a lip that seats it inside them, and a handle
    bar of full size `handle` (along x, across y, height) on top. Frame at the plate's bottom centre."""
    ix, iy = inner
    hx, hy, hz = handle
    parts = [
        Part("box", (ix / 2 + wall + 0.004, iy / 2 + wall + 0.004, thickness / 2), (0.0, 0.0, thickness / 2)),
        Part("box", (ix / 2 - 0.003, iy / 2 - 0.003, 0.005), (0.0, 0.0, -0.005)),
        Part("box", (hx / 2, hy / 2, hz / 2), (0.0, 0.0, thickness + hz / 2)),
    ]
    return world.add_body(parts, (x, y, z), yaw_quat(yaw), mass=mass, color=color,
                          reflectivity=reflectivity, friction=friction)
