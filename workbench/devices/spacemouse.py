"""3Dconnexion SpaceMouse teleoperation: pygame's joystick API, or raw HID reports as a fallback.

SDL exposes most SpaceMouse models as a 6-axis joystick; where it does not (no joystick driver,
or a wireless receiver SDL ignores), `/dev/hidraw*` of vendor 0x256F (3Dconnexion) is read and
its input reports are parsed here:

    report 1: int16 LE x, y, z (translation) [+ rx, ry, rz on models that send 13-byte reports]
    report 2: int16 LE rx, ry, rz (rotation, on models that split them)
    report 3: button bitmask (bit 0 left, bit 1 right)

Raw values (about ±350 at full deflection) are scaled to [-1, 1], a dead-zone is removed, and
an axis map turns device axes into an end-effector twist in the world frame. The defaults assume
the operator faces the robot from the front camera's side.

Buttons: left toggles the gripper (the command ramps like a held key); right starts/stops
recording, and in review left discards, right saves (handled by the teleop window).
"""

from __future__ import annotations

import glob
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..sim.world import GRIPPER_MAX, TwistCommand
from ..utils.errors import WorkbenchError
from .base import Device

VENDOR_3DCONNEXION = 0x256F
FULL_SCALE = 350.0
AXES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass
class SpaceMouseConfig:
    axis_map: str = "y,x,-z,ry,rx,-rz"   # twist (vx, vy, vz, wx, wy, wz) from device axes, with signs
    dead_zone: float = 0.08              # fraction of full deflection ignored around rest
    linear: float = 0.10                 # m/s at full deflection
    angular: float = 0.6                 # rad/s at full deflection
    gripper: float = 0.12                # m/s of commanded opening while the gripper moves
    control_hz: int = 30

    def __post_init__(self):
        parse_axis_map(self.axis_map)


def parse_axis_map(spec: str) -> list[tuple[int, float]]:
    """'y,x,-z,ry,rx,-rz' -> [(device axis index, sign)] for the six twist components."""
    parts = [p.strip() for p in spec.split(",")]
    if len(parts) != 6:
        raise WorkbenchError(f"axis map {spec!r}: expected 6 comma-separated axes from {', '.join(AXES)}")
    out = []
    for p in parts:
        sign = -1.0 if p.startswith("-") else 1.0
        name = p.lstrip("+-")
        if name not in AXES:
            raise WorkbenchError(f"axis map {spec!r}: unknown axis {name!r}; expected one of {', '.join(AXES)}")
        out.append((AXES.index(name), sign))
    return out


@dataclass
class RawState:
    """Latest device state: six axes scaled to [-1, 1] (x, y, z, rx, ry, rz) and button bits."""
    axes: np.ndarray = field(default_factory=lambda: np.zeros(6))
    buttons: int = 0


def parse_report(report: bytes, state: RawState) -> RawState:
    """Update `state` from one HID input report (see the module docstring)."""
    if not report:
        return state
    rid, body = report[0], report[1:]
    if rid in (1, 2):
        n = len(body) // 2
        values = np.array(struct.unpack(f"<{n}h", body[:2 * n]), dtype=float) / FULL_SCALE
        values = np.clip(values, -1.0, 1.0)
        axes = state.axes.copy()
        if rid == 1:
            axes[:min(n, 6)] = values[:6]
        else:
            axes[3:3 + min(n, 3)] = values[:3]
        return RawState(axes, state.buttons)
    if rid == 3:
        return RawState(state.axes.copy(), int.from_bytes(body, "little"))
    return state


def axes_to_twist(axes: np.ndarray, config: SpaceMouseConfig) -> np.ndarray:
    """Dead-zone (rescaled so output is continuous), axis map, then speed scaling."""
    a = np.asarray(axes, dtype=float)
    dz = config.dead_zone
    shaped = np.sign(a) * np.clip((np.abs(a) - dz) / (1.0 - dz), 0.0, 1.0)
    twist = np.zeros(6)
    for k, (index, sign) in enumerate(parse_axis_map(config.axis_map)):
        twist[k] = sign * shaped[index] * (config.linear if k < 3 else config.angular)
    return twist


# Read access to 3Dconnexion hidraw nodes for the user at the seat (systemd-logind's uaccess tag).
UDEV_RULE = 'KERNEL=="hidraw*", ATTRS{idVendor}=="256f", MODE="0660", TAG+="uaccess"'


def find_hidraw() -> Path | None:
    """The first /dev/hidraw* whose device is a 3Dconnexion product, if any."""
    for uevent in sorted(glob.glob("/sys/class/hidraw/hidraw*/device/uevent")):
        text = Path(uevent).read_text(errors="ignore")
        for line in text.splitlines():
            if line.startswith("HID_ID="):
                _, vendor, _ = line.split("=", 1)[1].split(":")
                if int(vendor, 16) == VENDOR_3DCONNEXION:
                    return Path("/dev") / Path(uevent).parent.parent.name
    return None


class HidrawReader:
    """Non-blocking reader of raw HID reports; `poll()` drains pending reports to the latest state."""

    def __init__(self, path: Path):
        try:
            self.fd = os.open(str(path), os.O_RDONLY | os.O_NONBLOCK)
        except PermissionError as e:
            raise WorkbenchError(f"cannot open {path} ({e.strerror}): the SpaceMouse is there but this user may not "
                                 f"read it; allow it with a udev rule, e.g. {UDEV_RULE!r} in "
                                 "/etc/udev/rules.d/99-spacemouse.rules, then `sudo udevadm control --reload && sudo "
                                 "udevadm trigger` and plug it in again") from None
        except OSError as e:
            raise WorkbenchError(f"cannot open {path} ({e.strerror}); add a udev rule or run with access to it") from None
        self.state = RawState()

    def poll(self) -> RawState:
        while True:
            try:
                report = os.read(self.fd, 64)
            except BlockingIOError:
                break
            if not report:
                break
            self.state = parse_report(report, self.state)
        return self.state

    def close(self) -> None:
        os.close(self.fd)


class JoystickReader:
    """A SpaceMouse seen by SDL as a joystick (pygame must be initialised by the window)."""

    def __init__(self, joystick):
        self.js = joystick

    def poll(self) -> RawState:
        axes = np.array([self.js.get_axis(i) for i in range(min(6, self.js.get_numaxes()))] + [0.0] * 6)[:6]
        buttons = sum(1 << i for i in range(self.js.get_numbuttons()) if self.js.get_button(i))
        return RawState(np.clip(axes, -1.0, 1.0), buttons)

    def close(self) -> None:
        pass


def open_spacemouse():
    """A joystick reader if SDL lists a SpaceMouse, else the raw HID reader; a clear error if neither."""
    import pygame
    pygame.joystick.init()
    for i in range(pygame.joystick.get_count()):
        js = pygame.joystick.Joystick(i)
        if any(word in js.get_name().lower() for word in ("spacemouse", "3dconnexion", "spacenavigator", "space navigator")):
            js.init()
            return JoystickReader(js)
    path = find_hidraw()
    if path is None:
        raise WorkbenchError("no SpaceMouse found: no SDL joystick named like one, and no /dev/hidraw* of vendor "
                             "0x256F (is it plugged in? try --device keyboard)")
    return HidrawReader(path)


class SpaceMouseDevice(Device):
    name = "spacemouse"

    def __init__(self, reader=None, config: SpaceMouseConfig | None = None):
        self.config = config or SpaceMouseConfig()
        self.reader = reader
        self.gripper = GRIPPER_MAX
        self.gripper_target = GRIPPER_MAX
        self.buttons = 0
        self.pressed: list[str] = []          # "left"/"right" rising edges since the last poll

    def connect(self) -> None:
        if self.reader is None:
            self.reader = open_spacemouse()

    def reset(self) -> None:
        self.gripper = self.gripper_target = GRIPPER_MAX

    def poll(self) -> RawState:
        """Read the device; records button presses (rising edges) in `pressed`."""
        state = self.reader.poll()
        rising = state.buttons & ~self.buttons
        self.buttons = state.buttons
        for bit, name in ((0, "left"), (1, "right")):
            if rising & (1 << bit):
                self.pressed.append(name)
        self.last = state
        return state

    def pop_presses(self) -> list[str]:
        out, self.pressed = self.pressed, []
        return out

    def toggle_gripper(self) -> None:
        self.gripper_target = 0.0 if self.gripper_target > 0 else GRIPPER_MAX

    def get_action(self, obs) -> TwistCommand:
        state = self.poll()
        step = self.config.gripper / self.config.control_hz
        self.gripper = float(np.clip(self.gripper_target, self.gripper - step, self.gripper + step))
        return TwistCommand(axes_to_twist(state.axes, self.config), self.gripper)

    def close(self) -> None:
        if self.reader is not None:
            self.reader.close()
