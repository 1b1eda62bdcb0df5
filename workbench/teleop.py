"""The operator's window (pygame) and the teleop collection session.

    READY ──space / right button──► RECORDING ──space, or success held 1 s──► REVIEW
      ▲                                 │                                       │
      └────── r (reset: discard) ◄──────┘        enter / right: save ◄──────────┤
      └──────────────────────────────────────── backspace / left: discard ◄─────┘

In READY the scene waits at t = 0 (nothing moves, nothing is recorded), so every saved episode
starts at its reset. The window shows both cameras, the 3 tactile and 6 proximity channels as
bars (with the 150 AD contact threshold), the gripper, the task, episode k of N, the state, and
a help overlay with every binding (h).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .collect import CollectConfig, EpisodeRecorder, make_world
from .data.dataset import DatasetWriter
from .devices.keyboard import KEY_HELP, KeyboardDevice
from .devices.spacemouse import SpaceMouseDevice
from .episode import EpisodeLoop
from .errors import WorkbenchError
from .phases import CONTACT_THRESHOLD_AD
from .rerun_log import RerunLogger
from .sensors import AD_MAX
from .tasks import load_task
from .world import GRIPPER_MAX

READY, RECORDING, REVIEW = "READY", "RECORDING", "REVIEW"

SESSION_HELP = [
    ("space", "start / stop recording"),
    ("enter", "save the episode (after stopping)"),
    ("backspace", "discard the episode"),
    ("m", "mark / unmark success (after stopping)"),
    ("r", "reset: discard and start a new scene"),
    ("+ / -", "speed up / down"),
    ("h", "show / hide this help"),
    ("esc", "quit (the unsaved episode is discarded)"),
]
SPACEMOUSE_HELP = [
    ("SpaceMouse cap", "translate / rotate the TCP"),
    ("left button", "toggle gripper; in review: discard"),
    ("right button", "start / stop recording; in review: save"),
]

BG, FG, DIM = (24, 26, 30), (230, 230, 230), (140, 140, 150)
RED, GREEN, AMBER, BLUE = (220, 70, 60), (80, 200, 110), (230, 170, 50), (90, 150, 230)


@dataclass
class Status:
    task: str
    episode: int          # 1-based index of the episode being recorded
    total: int
    state: str = READY
    step: int = 0
    detected: bool = False
    marked: bool | None = None
    speed: float = 1.0
    message: str = ""


class TeleopWindow:
    VIEW = 256

    def __init__(self, cameras: list[str], device_help: list[tuple[str, str]]):
        import pygame
        self.pg = pygame
        pygame.display.init()           # not pygame.init(): no audio device is needed
        pygame.font.init()
        self.cameras = cameras
        self.device_help = device_help
        self.size = (2 * self.VIEW + 3 * 10 + 300, self.VIEW + 260)
        self.screen = pygame.display.set_mode(self.size)
        pygame.display.set_caption("workbench teleop")
        self.font = pygame.font.Font(None, 22)
        self.small = pygame.font.Font(None, 18)
        self.show_help = False

    def _text(self, text, pos, color=FG, font=None):
        self.screen.blit((font or self.font).render(text, True, color), pos)

    def _bars(self, x, y, label, values, resting, threshold=None, width=22, height=150):
        self._text(label, (x, y), DIM, self.small)
        y0 = y + 18
        for k, v in enumerate(values):
            bx = x + k * (width + 6)
            self.pg.draw.rect(self.screen, (50, 52, 58), (bx, y0, width, height))
            h = int(height * min(float(v), AD_MAX) / AD_MAX)
            over = threshold is not None and abs(float(v) - resting[k]) > threshold
            self.pg.draw.rect(self.screen, RED if over else BLUE, (bx, y0 + height - h, width, h))
            rest_y = y0 + height - int(height * resting[k] / AD_MAX)
            self.pg.draw.line(self.screen, DIM, (bx, rest_y), (bx + width, rest_y), 1)
            if threshold is not None:
                ty = y0 + height - int(height * (resting[k] + threshold) / AD_MAX)
                self.pg.draw.line(self.screen, AMBER, (bx - 2, ty), (bx + width + 2, ty), 2)
            self._text(str(int(v)), (bx - 2, y0 + height + 4), DIM, self.small)

    def draw(self, images: dict, tactile, tactile_rest, proximity, proximity_rest, gripper_cmd: float,
             opening: float, status: Status) -> None:
        pg = self.pg
        self.screen.fill(BG)
        for k, cam in enumerate(self.cameras):
            x = 10 + k * (self.VIEW + 10)
            if cam in images:
                surf = pg.surfarray.make_surface(np.ascontiguousarray(images[cam].transpose(1, 0, 2)))
                self.screen.blit(pg.transform.scale(surf, (self.VIEW, self.VIEW)), (x, 10))
            self._text(cam, (x + 4, 14), AMBER, self.small)
        y = self.VIEW + 24
        self._bars(10, y, "tactile [AD]", tactile, tactile_rest, CONTACT_THRESHOLD_AD)
        self._bars(120, y, "proximity [AD]", proximity, proximity_rest)
        self._text(f"grey: resting value   amber: rest + {CONTACT_THRESHOLD_AD} AD (contact onset)   "
                   "red bar: in contact", (10, y + 210), DIM, self.small)
        gx, gy = 330, y + 18
        self._text("gripper opening", (gx, y), DIM, self.small)
        pg.draw.rect(self.screen, (50, 52, 58), (gx, gy, 180, 18))
        pg.draw.rect(self.screen, GREEN, (gx, gy, int(180 * opening / GRIPPER_MAX), 18))
        cx = gx + int(180 * gripper_cmd / GRIPPER_MAX)
        pg.draw.line(self.screen, AMBER, (cx, gy - 3), (cx, gy + 21), 2)
        self._text(f"measured {opening * 1000:.0f} mm, commanded {gripper_cmd * 1000:.0f} mm", (gx, gy + 24), DIM,
                   self.small)
        # Status column.
        sx = 2 * self.VIEW + 30
        color = {READY: AMBER, RECORDING: RED, REVIEW: GREEN}[status.state]
        lines = [
            (f"task: {status.task}", FG),
            (f"episode {status.episode} of {status.total}", FG),
            (status.state, color),
            (f"step {status.step}", FG),
            (f"task success: {'yes' if status.detected else 'no'}", GREEN if status.detected else DIM),
            (f"marked: {'-' if status.marked is None else ('success' if status.marked else 'failure')}", FG),
            (f"speed x{status.speed:g}", FG),
            (status.message, AMBER),
            ("h: help", DIM),
        ]
        for k, (text, col) in enumerate(lines):
            self._text(text, (sx, 14 + 24 * k), col)
        if self.show_help:
            overlay = pg.Surface(self.size, pg.SRCALPHA)
            overlay.fill((0, 0, 0, 215))
            self.screen.blit(overlay, (0, 0))
            rows = [("", "teleop bindings")] + KEY_HELP + self.device_help + [("", "")] + SESSION_HELP
            for k, (key, what) in enumerate(rows):
                self._text(key, (30, 20 + 21 * k), AMBER)
                self._text(what, (200, 20 + 21 * k))
        pg.display.flip()

    def close(self) -> None:
        self.pg.display.quit()
        self.pg.quit()


FrameHook = Callable[[int], None]


def _key_name(pg, event) -> str:
    return pg.key.name(event.key)


def collect_teleop(cfg: CollectConfig, realtime: bool = True, frame_hook: FrameHook | None = None,
                   max_frames: int | None = None, spacemouse_reader=None) -> dict:
    """Run the operator's session until the folder holds `cfg.episodes` (or the operator quits).

    `frame_hook(frame)` is called before each frame's events are read (tests post key events
    there); `max_frames` bounds the session; `realtime=False` runs as fast as possible.
    """
    task = load_task(cfg.task)
    if cfg.workers != 1:
        raise WorkbenchError("--workers applies to --device scripted only")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    keyboard = KeyboardDevice()
    spacemouse = SpaceMouseDevice(spacemouse_reader) if cfg.device == "spacemouse" else None
    watch = cfg.device == "scripted"           # the expert acts; the window only shows it
    world = make_world(cfg.image_size)
    try:
        window = TeleopWindow(list(world.cameras), SPACEMOUSE_HELP if spacemouse else [])
    except Exception as e:   # noqa: BLE001 - pygame.error and friends
        world.close()
        raise WorkbenchError(f"cannot open the teleop window ({e}); on a machine without a display use "
                             "--device scripted --headless") from None
    pg = window.pg
    device = spacemouse or keyboard
    ds = logger = None
    try:
        if spacemouse is not None:
            spacemouse.connect()
        ds = DatasetWriter(cfg.out, cfg.settings())
        start = ds.count
        logger = RerunLogger(spawn=cfg.rerun, save=cfg.rerun_save) if (cfg.rerun or cfg.rerun_save) else None
        clock = pg.time.Clock()
        frame, quit_requested = 0, False
        saved, discarded = 0, 0
        while ds.count < cfg.episodes and not quit_requested:
            seed = ds.next_seed
            loop = EpisodeLoop(world, task, seed, None if watch else device,
                               stop_after_success_s=None if watch else 1.0)
            status = Status(task.title, ds.count + 1, cfg.episodes, speed=keyboard.speed_scale)
            recorder = None
            episode_done = False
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
                        name = _key_name(pg, event)
                        if not keyboard.key_down(name):
                            action_keys.append(name)
                    elif event.type == pg.KEYUP:
                        keyboard.key_up(_key_name(pg, event))
                if spacemouse is not None:
                    spacemouse.poll()
                    presses = spacemouse.pop_presses()
                    for press in presses:
                        if status.state == RECORDING:
                            action_keys.append("space" if press == "right" else "gripper")
                        elif status.state == REVIEW:
                            action_keys.append("return" if press == "right" else "backspace")
                        elif press == "right":
                            action_keys.append("space")
                for key in action_keys:
                    if key == "escape":
                        quit_requested = episode_done = True
                    elif key in ("h", "f1"):
                        window.show_help = not window.show_help
                    elif key in ("+", "=", "[+]"):
                        keyboard.change_speed(+1)
                    elif key in ("-", "[-]"):
                        keyboard.change_speed(-1)
                    elif key == "r":
                        status.message = "reset"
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
                        ds.add(recorder.path, record)
                        recorder, saved = None, saved + 1
                        episode_done = True
                    elif key == "backspace" and status.state in (RECORDING, REVIEW):
                        status.message = "discarded"
                        episode_done = True
                status.speed = keyboard.speed_scale
                if status.state == RECORDING and not episode_done:
                    recorder(*loop.step())
                    status.step = loop.t
                    status.detected = task.success(world)
                    if loop.finished:
                        status.state = REVIEW
                        status.message = "success held 1 s" if loop.result().success else "time limit"
                        if watch:                 # the expert's episodes save themselves if they succeed
                            pending.append("return" if loop.result().success else "backspace")
                obs = loop.obs
                rest = {s.name: s.resting() for s in world.sensors}
                window.draw(obs.images, world.sensor_history("tactile", 1)[0], rest["tactile"],
                            world.sensor_history("proximity", 1)[0], rest["proximity"], world.gripper_cmd,
                            float(obs.state[6] + obs.state[7]), status)
                if realtime:
                    clock.tick(world.config.control_hz)
            if recorder is not None:              # left without saving: throw the episode away
                recorder.abort()
                ds.discard(recorder.path)
                discarded += 1
            ds.skip_seed(seed)                    # the next scene is a new placement
    finally:
        world.close()
        window.close()
        device.close()
        if logger is not None:
            logger.close()
        if ds is not None:
            ds.close()
    return {"out": str(cfg.out), "task": cfg.task, "episodes": ds.count, "added": ds.count - start,
            "saved": saved, "failures": discarded}
