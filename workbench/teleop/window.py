"""The teleop window: pygame's display with the HUD drawn from the world now, and the loop rate it
shows (frames per second, real-time factor)."""

from __future__ import annotations

from collections import deque

import numpy as np

from ..devices.keyboard import KEY_HELP
from ..record.episode import EpisodeLoop
from ..sim.world import TABLE_TOP, World
from .hud import SIZE, Element, Frame, Status, draw, make_fonts

SESSION_HELP = [
    ("space", "start / stop recording"),
    ("enter", "save the episode (after stopping)"),
    ("backspace", "discard the episode"),
    ("m", "mark / unmark success (after stopping)"),
    ("r", "reset: discard and start a new scene"),
    ("+ / -", "speed up / down"),
    ("h", "show / hide this help"),
    ("esc", "quit (asks once while a take is unsaved)"),
]
SPACEMOUSE_HELP = [
    ("SpaceMouse cap", "translate / rotate the TCP"),
    ("left button", "toggle gripper; in review: discard"),
    ("right button", "start / stop recording; in review: save"),
]
KEY_AXES = (("W", "S"), ("A", "D"), ("Q", "E"))     # keys moving the TCP along +x / -x, +y / -y, +z / -z


class LoopRate:
    """Frames per second over the last 30 frames, and the real-time factor (simulated seconds per
    wall second) over the running frames among them. On a busy machine the loop falls behind
    30 Hz and motion slows; this says so. A frame that simulated nothing (READY, REVIEW) restarts
    the real-time window, so the factor right after a stop is not an average with paused frames
    (which read "x0.04 (slow)")."""

    def __init__(self, control_hz: int, frames: int = 30):
        self.control_hz = control_hz
        self.frames: deque[float] = deque(maxlen=frames)
        self.running: deque[tuple[float, int]] = deque(maxlen=frames)

    def tick(self, now: float, sim_steps: int) -> None:
        """`sim_steps`: control steps simulated in the session so far."""
        self.frames.append(now)
        if self.running and self.running[-1][1] == sim_steps:
            self.running.clear()
        self.running.append((now, sim_steps))

    @property
    def fps(self) -> float | None:
        if len(self.frames) < 2 or self.frames[-1] <= self.frames[0]:
            return None
        return (len(self.frames) - 1) / (self.frames[-1] - self.frames[0])

    @property
    def realtime_factor(self) -> float | None:
        """None while nothing is simulated (READY waits at t = 0)."""
        if len(self.running) < 2 or self.running[-1][0] <= self.running[0][0]:
            return None
        (t0, s0), (t1, s1) = self.running[0], self.running[-1]
        return (s1 - s0) / (t1 - t0) / self.control_hz


def key_arrows(world: World, camera) -> list[tuple[str, str, tuple[float, float] | None]]:
    """Which way each motion key pair moves the TCP in a camera's image: the image direction of
    the world axis at the TCP; None for an axis mostly along the line of sight (it moves toward or
    away from the camera; in the hand view that is Q / E)."""
    p = world.tcp_pose()[:3, 3]
    forward = -np.asarray(camera.view_matrix(world)).reshape(4, 4).T[2, :3]   # OpenGL cameras look along -z
    uv = camera.project(world, np.vstack([p, p + 0.02 * np.eye(3)]))
    out = []
    for axis, (plus, minus) in enumerate(KEY_AXES):
        d = uv[axis + 1] - uv[0]
        along_sight = abs(forward[axis]) > 0.8 or np.linalg.norm(d) < 1e-6
        out.append((plus, minus, None if along_sight else tuple(d / np.linalg.norm(d))))
    return out


def world_frame(world: World, loop: EpisodeLoop, rate: LoopRate) -> Frame:
    pose = world.tcp_pose()
    axis = pose[:3, 1][:2]
    rest = {s.name: s.resting() for s in world.sensors}
    return Frame(
        images=loop.latest_images(), arrows={name: key_arrows(world, cam) for name, cam in world.cameras.items()},
        tactile=world.sensor_history("tactile", 1)[0], tactile_rest=rest["tactile"],
        proximity=world.sensor_history("proximity", 1)[0], proximity_rest=rest["proximity"],
        gripper_cmd=world.gripper_cmd, opening=float(loop.obs.state[6] + loop.obs.state[7]),
        tcp=pose[:3, 3], finger_axis=tuple(axis / max(np.linalg.norm(axis), 1e-9)),
        height=float(pose[2, 3] - TABLE_TOP), contacts=world.finger_contacts(), objects=world.objects_from_above(),
        time_left_s=(loop.limit - loop.t) / world.config.control_hz, fps=rate.fps,
        realtime_factor=rate.realtime_factor,
        channels={s.name: _channel_names(s.calibration()) for s in world.sensors})


def _channel_names(calibration: dict) -> list[str]:
    """The links (tactile cells) or frames (proximity emitters) a sensor's channels read."""
    return list(calibration.get("cells") or calibration.get("frames") or [])


class TeleopWindow:
    def __init__(self, device_help: list[tuple[str, str]]):
        import pygame
        self.pg = pygame
        pygame.display.init()           # not pygame.init(): no audio device is needed
        self.fonts = make_fonts()
        self.help_rows = [("", "teleop bindings")] + KEY_HELP + device_help + [("", "")] + SESSION_HELP
        self.screen = pygame.display.set_mode(SIZE)
        pygame.display.set_caption("workbench teleop")
        self.show_help = False

    def draw(self, frame: Frame, status: Status) -> list[Element]:
        elements = draw(self.screen, self.fonts, frame, status, self.help_rows if self.show_help else None)
        self.pg.display.flip()
        return elements

    def close(self) -> None:
        self.pg.display.quit()
        self.pg.quit()
