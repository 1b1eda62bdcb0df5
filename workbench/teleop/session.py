"""The operator's window (pygame) and the teleop collection session.

    READY ──space / right button──► RECORDING ──space, or success held 1 s──► REVIEW
      ▲                                 │                                       │
      └────── r (reset: discard) ◄──────┘        enter / right: save ◄──────────┤
      └──────────────────────────────────────── backspace / left: discard ◄─────┘

In READY the scene waits at t = 0 (nothing moves, nothing is recorded), so every saved episode
starts at its reset. Esc quits; while a take is unsaved it asks once first. What the window
shows is drawn by `hud.draw` from a `Frame` (the world now) and a `Status` (the session).
"""

from __future__ import annotations

import os
import time
from collections import deque
from typing import Callable

import numpy as np

from ..record.collect import CollectConfig, EpisodeRecorder, make_world
from ..data.dataset import DatasetWriter
from ..devices.keyboard import KEY_HELP, KeyboardDevice
from ..devices.spacemouse import SpaceMouseDevice
from ..record.episode import EpisodeLoop
from ..utils.errors import WorkbenchError
from .hud import AMBER, GREEN, READY, RECORDING, RED, REVIEW, SIZE, Element, Frame, Status, draw, make_fonts
from ..data.rerun_log import RerunLogger
from ..tasks import load_task
from ..sim.world import TABLE_TOP, World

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
NOTICE_S = 2.0                                      # how long "saved episode_0007" stays on screen


class LoopRate:
    """Frames per second and real-time factor (simulated seconds per wall second) over the last
    30 frames. On a busy machine the loop falls behind 30 Hz and motion slows; this says so."""

    def __init__(self, control_hz: int, frames: int = 30):
        self.control_hz = control_hz
        self.samples: deque[tuple[float, int]] = deque(maxlen=frames)

    def tick(self, now: float, sim_steps: int) -> None:
        """`sim_steps`: control steps simulated in the session so far."""
        self.samples.append((now, sim_steps))

    def _span(self) -> tuple[float, int] | None:
        if len(self.samples) < 2 or self.samples[-1][0] <= self.samples[0][0]:
            return None
        return self.samples[-1][0] - self.samples[0][0], self.samples[-1][1] - self.samples[0][1]

    @property
    def fps(self) -> float | None:
        span = self._span()
        return None if span is None else (len(self.samples) - 1) / span[0]

    @property
    def realtime_factor(self) -> float | None:
        """None while nothing is simulated (READY waits at t = 0)."""
        span = self._span()
        return None if span is None or span[1] == 0 else span[1] / span[0] / self.control_hz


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
        images=loop.obs.images, arrows={name: key_arrows(world, cam) for name, cam in world.cameras.items()},
        tactile=world.sensor_history("tactile", 1)[0], tactile_rest=rest["tactile"],
        proximity=world.sensor_history("proximity", 1)[0], proximity_rest=rest["proximity"],
        gripper_cmd=world.gripper_cmd, opening=float(loop.obs.state[6] + loop.obs.state[7]),
        tcp=pose[:3, 3], finger_axis=tuple(axis / max(np.linalg.norm(axis), 1e-9)),
        height=float(pose[2, 3] - TABLE_TOP), contacts=world.finger_contacts(), objects=world.objects_from_above(),
        time_left_s=(loop.limit - loop.t) / world.config.control_hz, fps=rate.fps,
        realtime_factor=rate.realtime_factor)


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


FrameHook = Callable[[int], None]


def collect_teleop(cfg: CollectConfig, realtime: bool = True, frame_hook: FrameHook | None = None,
                   max_frames: int | None = None, spacemouse_reader=None) -> dict:
    """Run the operator's session until the folder holds `cfg.episodes` (or the operator quits).

    `frame_hook(frame)` is called before each frame's events are read (tests post key events
    there); `max_frames` bounds the session; `realtime=False` runs as fast as possible. Takes not
    saved are counted apart: `discarded` by the operator, `failures` of the expert (scripted
    device), `aborted` (unsaved when the session ended).
    """
    task = load_task(cfg.task)
    if cfg.workers != 1:
        raise WorkbenchError("--workers applies to --device scripted only")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    keyboard = KeyboardDevice()
    spacemouse = SpaceMouseDevice(spacemouse_reader) if cfg.device == "spacemouse" else None
    if spacemouse is not None:
        spacemouse.connect()                  # no device, no window: refuse before opening anything
    watch = cfg.device == "scripted"           # the expert acts; the window only shows it
    device = spacemouse or keyboard
    world = make_world(cfg.image_size)
    try:
        window = TeleopWindow(SPACEMOUSE_HELP if spacemouse else [])
    except Exception as e:   # noqa: BLE001 - pygame.error and friends
        world.close()
        device.close()
        raise WorkbenchError(f"cannot open the teleop window ({e}); on a machine without a display use "
                             "--device scripted --headless") from None
    pg = window.pg
    ds = logger = None
    counts = {"saved": 0, "discarded": 0, "failures": 0, "aborted": 0}
    notice, notice_until = None, 0.0

    def announce(text: str, color) -> None:
        nonlocal notice, notice_until
        notice, notice_until = (text, color), time.monotonic() + NOTICE_S

    try:
        ds = DatasetWriter(cfg.out, cfg.settings())
        start = ds.count
        logger = RerunLogger(spawn=cfg.rerun, save=cfg.rerun_save) if (cfg.rerun or cfg.rerun_save) else None
        clock = pg.time.Clock()
        rate = LoopRate(world.config.control_hz)
        frame, sim_steps, quit_requested = 0, 0, False
        while ds.count < cfg.episodes and not quit_requested:
            seed = ds.next_seed
            loop = EpisodeLoop(world, task, seed, None if watch else device,
                               stop_after_success_s=None if watch else 1.0)
            status = Status(task.title, ds.count + 1, cfg.episodes, speed=keyboard.speed_scale,
                            spacemouse=spacemouse is not None)
            recorder = None
            episode_done = False
            thrown_away_as = "aborted"            # what an unsaved take counts as when this scene ends
            pending: list[str] = []               # session actions raised by the loop itself
            if watch:
                recorder = EpisodeRecorder(world, ds.tmp_path(seed), cfg.image_format, logger, ds.count)
                status.state = RECORDING
            while not episode_done:
                if max_frames is not None and frame >= max_frames:
                    quit_requested = True
                    break
                if frame_hook is not None:
                    frame_hook(frame)
                frame += 1
                action_keys, pending = pending, []
                for event in pg.event.get():
                    if event.type == pg.QUIT:
                        action_keys.append("escape")
                    elif event.type == pg.KEYDOWN:
                        name = pg.key.name(event.key)
                        if name != "escape":
                            status.confirm_quit = False           # any other key answers "go on"
                        if not keyboard.key_down(name):
                            action_keys.append(name)
                    elif event.type == pg.KEYUP:
                        keyboard.key_up(pg.key.name(event.key))
                if spacemouse is not None:
                    spacemouse.poll()
                    for press in spacemouse.pop_presses():
                        status.confirm_quit = False
                        if status.state == RECORDING:
                            action_keys.append("space" if press == "right" else "gripper")
                        elif status.state == REVIEW:
                            action_keys.append("return" if press == "right" else "backspace")
                        elif press == "right":
                            action_keys.append("space")
                for key in action_keys:
                    if key == "escape":
                        if status.state != READY and not status.confirm_quit:
                            status.confirm_quit = True            # a take would be lost: ask once
                        else:
                            quit_requested = episode_done = True
                    elif key in ("h", "f1"):
                        window.show_help = not window.show_help
                    elif key in ("+", "=", "[+]"):
                        keyboard.change_speed(+1)
                    elif key in ("-", "[-]"):
                        keyboard.change_speed(-1)
                    elif key == "r":
                        thrown_away_as = "discarded"
                        announce("discarded, new scene" if recorder is not None else "new scene", AMBER)
                        episode_done = True
                    elif key == "gripper" and spacemouse is not None:
                        spacemouse.toggle_gripper()
                    elif key == "space" and status.state == READY:
                        recorder = EpisodeRecorder(world, ds.tmp_path(seed), cfg.image_format, logger, ds.count)
                        status.state = RECORDING
                    elif key == "space" and status.state == RECORDING:
                        status.state = REVIEW
                    elif key == "m" and status.state == REVIEW:
                        status.marked = not (status.detected if status.marked is None else status.marked)
                    elif key in ("return", "enter") and status.state == REVIEW:
                        success = status.detected if status.marked is None else status.marked
                        record = recorder.finish(task, loop.result(), device.name, success=success)
                        announce(f"saved {ds.add(recorder.path, record)}", GREEN)
                        recorder = None
                        counts["saved"] += 1
                        episode_done = True
                    elif key == "backspace" and status.state in (RECORDING, REVIEW):
                        expert_failed = watch and loop.finished and not loop.result().success
                        thrown_away_as = "failures" if expert_failed else "discarded"
                        announce("expert failed: not saved" if expert_failed else "discarded",
                                 RED if expert_failed else AMBER)
                        episode_done = True
                status.speed = keyboard.speed_scale
                if status.state == RECORDING and not episode_done:
                    recorder(*loop.step())
                    sim_steps += 1
                    status.step = loop.t
                    status.detected = task.success(world)
                    if loop.finished:
                        status.state = REVIEW
                        status.message = "success held 1 s" if loop.result().success else "time limit"
                        if watch:                 # the expert's episodes save themselves if they succeed
                            pending.append("return" if loop.result().success else "backspace")
                rate.tick(time.monotonic(), sim_steps)
                status.notice = notice if time.monotonic() < notice_until else None
                window.draw(world_frame(world, loop, rate), status)
                if realtime:
                    clock.tick(world.config.control_hz)
            if recorder is not None:              # left without saving: throw the take away
                recorder.abort()
                ds.discard(recorder.path)
                counts[thrown_away_as] += 1
            ds.skip_seed(seed)                    # the next scene is a new placement
    finally:
        world.close()
        window.close()
        device.close()
        if logger is not None:
            logger.close()
        if ds is not None:
            ds.close()
    return {"out": str(cfg.out), "task": cfg.task, "episodes": ds.count, "added": ds.count - start, **counts}
