"""The teleop collection session: takes recorded at the operator's window until the folder is full.

    READY ──space / right button──► RECORDING ──space, or success held 1 s──► REVIEW
      ▲                                 │                                       │
      └────── r (reset: discard) ◄──────┘        enter / right: save ◄──────────┤
      └──────────────────────────────────────── backspace / left: discard ◄─────┘

In READY the scene waits at t = 0 (nothing moves, nothing is recorded), so every saved episode
starts at its reset. Esc quits; while a take is unsaved it asks once first. Each frame reads the
operator's input as action names (`read_actions`), applies them to the take (`Session.apply`),
steps the world while recording, and draws the window (`window.TeleopWindow`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

from ..data.dataset import DatasetWriter
from ..data.rerun_log import RerunLogger
from ..devices.keyboard import KeyboardDevice
from ..devices.spacemouse import SpaceMouseDevice
from ..record.collect import CollectConfig, EpisodeRecorder, make_world
from ..record.episode import EpisodeLoop
from ..sim.render_worker import RenderWorker
from ..tasks import Task, load_task
from ..utils.errors import WorkbenchError
from ..utils.memory import peak_rss_mib, rss_mib
from .hud import AMBER, GREEN, READY, RECORDING, RED, REVIEW, Status
from .window import SPACEMOUSE_HELP, LoopRate, TeleopWindow, world_frame

NOTICE_S = 2.0                                      # how long "saved episode_0007" stays on screen
# The render process draws the hand camera (the costlier one, about 24 ms at 224 px in contact);
# this process the front one (8-9 ms) beside physics, bag, HUD and flip: two equal halves.
WORKER_CAMERAS = ("hand",)

FrameHook = Callable[[int], None]


def read_actions(pg, keyboard: KeyboardDevice, spacemouse: SpaceMouseDevice | None, status: Status) -> list[str]:
    """This frame's input as action names: the keys that are not motion keys (those the keyboard
    device keeps as held), window close as "escape", and SpaceMouse button presses as the key they
    stand for in the session's state."""
    actions = []
    for event in pg.event.get():
        if event.type == pg.QUIT:
            actions.append("escape")
        elif event.type == pg.KEYDOWN:
            name = pg.key.name(event.key)
            if name != "escape":
                status.confirm_quit = False           # any other key answers "go on"
            if not keyboard.key_down(name):
                actions.append(name)
        elif event.type == pg.KEYUP:
            keyboard.key_up(pg.key.name(event.key))
    if spacemouse is not None:
        spacemouse.poll()
        for press in spacemouse.pop_presses():
            status.confirm_quit = False
            if status.state == RECORDING:
                actions.append("space" if press == "right" else "gripper")
            elif status.state == REVIEW:
                actions.append("return" if press == "right" else "backspace")
            elif press == "right":
                actions.append("space")
    return actions


@dataclass
class Take:
    """One scene (a seed's placement) and what the operator has done in it."""
    seed: int
    loop: EpisodeLoop
    status: Status
    recorder: EpisodeRecorder | None = None
    done: bool = False                    # the scene ends after this frame
    thrown_away_as: str = "aborted"       # what an unsaved take counts as when the scene ends
    pending: list[str] = field(default_factory=list)   # actions raised by the loop itself


class Session:
    """The session's state across takes: the dataset, the devices, the counts of takes not saved,
    the notice on screen. `apply` is the state machine drawn in this module's docstring."""

    def __init__(self, cfg: CollectConfig, task: Task, world, window: TeleopWindow, ds: DatasetWriter,
                 logger: RerunLogger | None, keyboard: KeyboardDevice, spacemouse: SpaceMouseDevice | None,
                 renderer: RenderWorker | None = None):
        self.cfg, self.task, self.world, self.window, self.ds, self.logger = cfg, task, world, window, ds, logger
        self.renderer = renderer
        self.keyboard, self.spacemouse = keyboard, spacemouse
        self.device = spacemouse or keyboard
        self.watch = cfg.device == "scripted"          # the expert acts; the window only shows it
        self.counts = {"saved": 0, "discarded": 0, "failures": 0, "aborted": 0}
        self.quit_requested = False
        self.notice, self.notice_until = None, 0.0

    def announce(self, text: str, color) -> None:
        self.notice, self.notice_until = (text, color), time.monotonic() + NOTICE_S

    def new_take(self) -> Take:
        seed = self.ds.next_seed
        loop = EpisodeLoop(self.world, self.task, seed, None if self.watch else self.device,
                           stop_after_success_s=None if self.watch else 1.0, renderer=self.renderer)
        status = Status(self.task.title, self.ds.count + 1, self.cfg.episodes, speed=self.keyboard.speed_scale,
                        spacemouse=self.spacemouse is not None, goal=self.task.summary, watching=self.watch)
        take = Take(seed, loop, status)
        if self.watch:
            self._start_recording(take)
        return take

    def _start_recording(self, take: Take) -> None:
        take.recorder = EpisodeRecorder(self.world, self.ds.tmp_path(take.seed), self.cfg.image_format, self.logger,
                                        self.ds.count)
        take.status.state = RECORDING

    def apply(self, take: Take, key: str) -> None:
        """One action name (a key, or what a button or the loop stands for) in the take's state."""
        status, loop = take.status, take.loop
        if key == "escape":
            if status.state != READY and not status.confirm_quit:
                status.confirm_quit = True            # a take would be lost: ask once
            else:
                self.quit_requested = take.done = True
        elif key in ("h", "f1"):
            self.window.show_help = not self.window.show_help
        elif key in ("+", "=", "[+]"):
            self.keyboard.change_speed(+1)
        elif key in ("-", "[-]"):
            self.keyboard.change_speed(-1)
        elif key == "r":
            take.thrown_away_as = "discarded"
            self.announce("discarded, new scene" if take.recorder is not None else "new scene", AMBER)
            take.done = True
        elif key == "gripper" and self.spacemouse is not None:
            self.spacemouse.toggle_gripper()
        elif key == "space" and status.state == READY:
            self._start_recording(take)
        elif key == "space" and status.state == RECORDING:
            status.state = REVIEW
        elif key == "m" and status.state == REVIEW:      # mark the opposite of the detection; again: unmark
            status.marked = None if status.marked is not None else not status.detected
        elif key in ("return", "enter") and status.state == REVIEW:
            success = status.detected if status.marked is None else status.marked
            device = "scripted" if self.watch else self.device.name     # what drove the take
            record = take.recorder.finish(self.task, loop.result(), device, success=success)
            self.announce(f"saved {self.ds.add(take.recorder.path, record)}", GREEN)
            take.recorder = None
            self.counts["saved"] += 1
            take.done = True
        elif key == "backspace" and status.state in (RECORDING, REVIEW):
            expert_failed = self.watch and loop.finished and not loop.result().success
            take.thrown_away_as = "failures" if expert_failed else "discarded"
            self.announce("expert failed: not saved" if expert_failed else "discarded",
                          RED if expert_failed else AMBER)
            take.done = True

    def advance(self, take: Take) -> bool:
        """One control step of a take being recorded; False when nothing was simulated."""
        status, loop = take.status, take.loop
        if status.state != RECORDING or take.done:
            return False
        take.recorder(*loop.step())
        status.step = loop.t
        status.detected = self.task.success(self.world)
        if loop.finished:
            status.state = REVIEW
            status.message = "success held 1 s" if loop.result().success else "time limit"
            if self.watch:                 # the expert's episodes save themselves if they succeed
                take.pending.append("return" if loop.result().success else "backspace")
        return True

    def last_word(self, take: Take, rate: LoopRate, realtime: bool) -> None:
        """The save that completes the dataset stays on screen (the window would close at once):
        "saved episode_0049: all 50 episodes recorded", for NOTICE_S."""
        self.announce(f"{self.notice[0]}: all {self.cfg.episodes} episodes recorded", GREEN)
        take.status.notice = self.notice
        self.window.draw(world_frame(self.world, take.loop, rate), take.status)
        if realtime:
            time.sleep(max(0.0, self.notice_until - time.monotonic()))

    def end_take(self, take: Take) -> None:
        """The scene is over: an unsaved take is thrown away and counted; the next scene is a new placement."""
        if take.recorder is not None:
            take.recorder.abort()
            self.ds.discard(take.recorder.path)
            self.counts[take.thrown_away_as] += 1
        self.ds.skip_seed(take.seed)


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
    keyboard = KeyboardDevice()
    spacemouse = SpaceMouseDevice(spacemouse_reader) if cfg.device == "spacemouse" else None
    if spacemouse is not None:
        spacemouse.connect()                  # no device, no window: refuse before opening anything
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
    ds = logger = renderer = None
    try:
        ds = DatasetWriter(cfg.out, cfg.settings())
        renderer = RenderWorker(world, WORKER_CAMERAS)     # renders obs_{t+1} while this process records obs_t
        start = ds.count
        logger = RerunLogger(spawn=cfg.rerun, save=cfg.rerun_save) if (cfg.rerun or cfg.rerun_save) else None
        session = Session(cfg, task, world, window, ds, logger, keyboard, spacemouse, renderer)
        clock = pg.time.Clock()
        rate = LoopRate(world.config.control_hz)
        frame, sim_steps = 0, 0
        while ds.count < cfg.episodes and not session.quit_requested:
            take = session.new_take()
            while not take.done:
                if max_frames is not None and frame >= max_frames:
                    session.quit_requested = True
                    break
                if frame_hook is not None:
                    frame_hook(frame)
                frame += 1
                actions, take.pending = take.pending + read_actions(pg, keyboard, spacemouse, take.status), []
                for key in actions:
                    session.apply(take, key)
                take.status.speed = keyboard.speed_scale
                sim_steps += session.advance(take)
                rate.tick(time.monotonic(), sim_steps)
                take.status.notice = session.notice if time.monotonic() < session.notice_until else None
                window.draw(world_frame(world, take.loop, rate), take.status)
                if realtime:
                    clock.tick(world.config.control_hz)
            session.end_take(take)
            if ds.count >= cfg.episodes and take.status.notice is not None:
                session.last_word(take, rate, realtime)
    finally:
        render_rss = None
        if renderer is not None:
            render_rss = rss_mib(renderer.process.pid)
            renderer.close()
        world.close()
        window.close()
        device.close()
        if logger is not None:
            logger.close()
        if ds is not None:
            ds.close()
    return {"out": str(cfg.out), "task": cfg.task, "episodes": ds.count, "added": ds.count - start, **session.counts,
            "peak_rss_mib": peak_rss_mib(), "render_rss_mib": render_rss}
