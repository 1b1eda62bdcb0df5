"""Keyboard teleoperation through pygame key events.

Motion keys are held: each held key adds its direction to the twist. Bindings follow the ones
RoboManipBaselines users know (world frame; +x points from the robot towards the front camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.world import GRIPPER_MAX, TwistCommand
from .base import Device

# key name -> (twist component, sign) ; gripper keys handled separately
MOTION_KEYS = {
    "w": (0, +1), "s": (0, -1), "a": (1, +1), "d": (1, -1), "q": (2, +1), "e": (2, -1),
    "j": (3, +1), "l": (3, -1), "i": (4, +1), "k": (4, -1), "u": (5, +1), "o": (5, -1),
}
GRIPPER_KEYS = {"z": -1, "x": +1}        # z closes, x opens (while held)
SPEED_SCALES = (0.25, 0.5, 1.0, 2.0)

KEY_HELP = [
    ("W / S", "TCP +x / -x (towards / away from the front camera)"),
    ("A / D", "TCP +y / -y"),
    ("Q / E", "TCP up / down"),
    ("J / L", "roll + / -"),
    ("I / K", "pitch + / -"),
    ("U / O", "yaw + / -"),
    ("Z / X", "close / open gripper (hold)"),
]


@dataclass
class KeyboardGains:
    linear: float = 0.06          # m/s at speed scale 1
    angular: float = 0.4          # rad/s at speed scale 1
    gripper: float = 0.12         # m/s of commanded opening while a gripper key is held
    control_hz: int = 30


class KeyboardDevice(Device):
    name = "keyboard"

    def __init__(self, gains: KeyboardGains | None = None):
        self.gains = gains or KeyboardGains()
        self.held: set[str] = set()
        self.scale_index = SPEED_SCALES.index(1.0)
        self.gripper = GRIPPER_MAX

    @property
    def speed_scale(self) -> float:
        return SPEED_SCALES[self.scale_index]

    def change_speed(self, step: int) -> None:
        self.scale_index = int(np.clip(self.scale_index + step, 0, len(SPEED_SCALES) - 1))

    def reset(self) -> None:
        self.held.clear()
        self.gripper = GRIPPER_MAX

    def key_down(self, key: str) -> bool:
        """Returns True if the key is one of this device's (so the window need not handle it)."""
        if key in MOTION_KEYS or key in GRIPPER_KEYS:
            self.held.add(key)
            return True
        return False

    def key_up(self, key: str) -> None:
        self.held.discard(key)

    def get_action(self, obs) -> TwistCommand:
        g = self.gains
        twist = np.zeros(6)
        for key in self.held:
            if key in MOTION_KEYS:
                axis, sign = MOTION_KEYS[key]
                twist[axis] += sign * (g.linear if axis < 3 else g.angular) * self.speed_scale
            elif key in GRIPPER_KEYS:
                self.gripper += GRIPPER_KEYS[key] * g.gripper / g.control_hz
        self.gripper = float(np.clip(self.gripper, 0.0, GRIPPER_MAX))
        return TwistCommand(twist, self.gripper)
