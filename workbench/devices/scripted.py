"""Scripted experts: a plan of segments followed closed-loop through the teleop interface.

The expert sends exactly what an operator's device sends (an end-effector twist + a gripper
opening), so its demonstrations look like teleoperation: P-controlled moves with a speed cap,
gripper ramps like a held key, pauses, and a slowly drifting hand tremor (Ornstein-Uhlenbeck
noise on the twist). Tasks write the plans (`workbench/tasks/*.py`); randomised timing and
offsets come from the episode's seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.kinematics import matrix_to_rotvec, rotvec_to_matrix
from ..sim.world import GRIPPER_MAX, Observation, TwistCommand
from .base import Device

# TCP orientation pointing down with the fingers closing along world y (the home orientation).
DOWN = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


def down_rotation(yaw: float) -> np.ndarray:
    """TCP pointing down, turned by `yaw` about world z: fingers close along (−sin yaw, cos yaw, 0)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ DOWN


def grasp_yaw(axis_yaw: float) -> float:
    """Gripper yaw that closes the fingers across an object whose long axis has `axis_yaw`,
    folded into [-pi/2, pi/2] so that the wrist turns the short way."""
    return float((axis_yaw + np.pi / 2) % np.pi - np.pi / 2)


@dataclass
class Move:
    """Go to a TCP position and yaw at up to `speed` m/s; done within `tol` m and 0.03 rad."""
    position: np.ndarray
    yaw: float
    speed: float
    tol: float = 0.004
    max_steps: int = 300


@dataclass
class Grip:
    """Ramp the gripper command to `opening` (m) over `steps` control steps, holding still."""
    opening: float
    steps: int


@dataclass
class Wait:
    steps: int


Segment = Move | Grip | Wait


class ScriptedExpert(Device):
    name = "scripted"

    def __init__(self, plan: list[Segment], rng: np.random.Generator, tremor: float = 0.004,
                 position_gain: float = 2.5, rotation_gain: float = 2.0, max_angular_speed: float = 0.8,
                 dt: float = 1 / 30):
        self.plan = list(plan)
        self.rng = rng
        self.tremor = tremor
        self.kp, self.kr, self.wmax, self.dt = position_gain, rotation_gain, max_angular_speed, dt
        self.index = 0
        self.steps_in_segment = 0
        self.gripper = GRIPPER_MAX
        self.grip_from = GRIPPER_MAX
        self.noise = np.zeros(3)

    @property
    def done(self) -> bool:
        return self.index >= len(self.plan)

    def _advance(self) -> None:
        self.index += 1
        self.steps_in_segment = 0
        self.grip_from = self.gripper

    def _segment_finished(self, seg: Segment, obs: Observation) -> bool:
        if isinstance(seg, Move):
            err = np.linalg.norm(seg.position - obs.state[:3])
            rot = rotvec_to_matrix(obs.state[3:6])
            ang = np.linalg.norm(matrix_to_rotvec(down_rotation(seg.yaw) @ rot.T))
            return (err < seg.tol and ang < 0.03) or self.steps_in_segment >= seg.max_steps
        return self.steps_in_segment >= seg.steps

    def get_action(self, obs: Observation) -> TwistCommand:
        while not self.done and self._segment_finished(self.plan[self.index], obs):
            self._advance()
        twist = np.zeros(6)
        if self.done:
            return TwistCommand(twist, self.gripper)
        seg = self.plan[self.index]
        self.steps_in_segment += 1
        if isinstance(seg, Move):
            v = self.kp * (seg.position - obs.state[:3])
            speed = np.linalg.norm(v)
            if speed > seg.speed:
                v *= seg.speed / speed
            # Tremor: OU process with ~0.5 s correlation, faded out close to the goal.
            self.noise += -self.noise * (self.dt / 0.5) + self.rng.normal(0, self.tremor, 3) * np.sqrt(self.dt / 0.5) * 2
            fade = min(1.0, np.linalg.norm(seg.position - obs.state[:3]) / 0.03)
            twist[:3] = v + self.noise * fade
            w = self.kr * matrix_to_rotvec(down_rotation(seg.yaw) @ rotvec_to_matrix(obs.state[3:6]).T)
            n = np.linalg.norm(w)
            twist[3:] = w if n <= self.wmax else w * (self.wmax / n)
        elif isinstance(seg, Grip):
            frac = min(1.0, self.steps_in_segment / max(seg.steps, 1))
            self.gripper = float(np.clip(self.grip_from + frac * (seg.opening - self.grip_from), 0.0, GRIPPER_MAX))
        return TwistCommand(twist, self.gripper)
