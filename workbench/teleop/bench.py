"""`workbench bench teleop`: the operator's loop as the window runs it, timed part by part.

A scripted PickCup take (approach, contact, lift) at each image size, each frame as in a session:
world step (physics, sensors, both cameras), bag write, the HUD drawn from the world, the display
flip; once with the cameras rendered in process and once with the session's render worker (two
frames in flight), where the world step waits only for the hand camera rendered beside the rest.
Under SDL's dummy driver by default, where the flip costs nothing; with `display=True` into a
window on $DISPLAY (an X server, Xvfb included), where it costs what it does on screen.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np


def bench_teleop(sizes: tuple[int, ...] = (96, 224), seed: int = 0, max_steps: int | None = None,
                 render_process: tuple[bool, ...] = (False, True), display: bool = False) -> list[dict]:
    if display:
        from ..utils.display import require_display
        require_display("bench teleop --display", "run it without --display (SDL's dummy driver)")
    else:
        os.environ["SDL_VIDEODRIVER"] = "dummy"       # before pygame opens a display: no window is shown
    from ..record.collect import EpisodeRecorder, make_world
    from ..record.episode import EpisodeLoop
    from ..sim.render_worker import RenderWorker
    from ..sim.phases import CONTACT_THRESHOLD_AD
    from ..tasks import load_task
    from .hud import RECORDING, Status, draw
    from .session import WORKER_CAMERAS
    from .window import LoopRate, TeleopWindow, world_frame

    task = load_task("pick_cup")
    rows = []
    for size, piped in ((s, p) for s in sizes for p in render_process):
        world = make_world(size)
        window = TeleopWindow([])
        renderer = RenderWorker(world, WORKER_CAMERAS) if piped else None
        try:
            with tempfile.TemporaryDirectory() as tmp:
                loop = EpisodeLoop(world, task, seed, renderer=renderer)
                recorder = EpisodeRecorder(world, Path(tmp) / "bag", "jpeg")
                rate = LoopRate(world.config.control_hz)
                parts = {"world_step": [], "bag_write": [], "hud_draw": [], "flip": []}
                frame_s, touching = [], []
                while not loop.finished and (max_steps is None or len(frame_s) < max_steps):
                    t0 = time.perf_counter()
                    obs, action = loop.step()
                    t1 = time.perf_counter()
                    recorder(obs, action)
                    t2 = time.perf_counter()
                    status = Status(task.title, 1, 1, state=RECORDING, step=loop.t, goal=task.summary)
                    draw(window.screen, window.fonts, world_frame(world, loop, rate), status)
                    t3 = time.perf_counter()
                    window.pg.display.flip()
                    t4 = time.perf_counter()
                    rate.tick(t4, loop.t)
                    for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                        parts[name].append(dt)
                    frame_s.append(t4 - t0)
                    touching.append(bool(recorder.tactile) and float(np.max(np.abs(
                        recorder.tactile[-1] - recorder.resting["tactile"]))) > CONTACT_THRESHOLD_AD)
                recorder.abort()
        finally:
            if renderer is not None:
                renderer.close()
            window.close()
            world.close()
        frame_s, touching = np.array(frame_s), np.array(touching)
        hz = world.config.control_hz
        row = {"name": f"teleop {size} px" + (", render process" if piped else ""), "frames": len(frame_s),
               "fps": round(float(1 / frame_s.mean()), 1),
               "realtime_factor": round(float(1 / frame_s.mean() / hz), 2),
               "fps_in_contact": round(float(1 / frame_s[touching].mean()), 1) if touching.any() else None,
               # the slowest second of the take: what an operator feels, where the mean hides it
               "fps_worst_second": round(float(hz / np.convolve(frame_s, np.ones(hz), "valid").max()), 1),
               **{f"{name}_ms": round(1000 * float(np.mean(v)), 1) for name, v in parts.items()}}
        rows.append(row)
    return rows


def bench_teleop_memory(takes: int = 50, size: int = 32, every: int = 50) -> dict:
    """A whole teleop session (the window, its render process, the recorder) over `takes` saved
    scripted takes, as fast as it runs: resident memory sampled every `every` frames, so that
    growth across takes shows (the first tenth of the session is the baseline)."""
    os.environ["SDL_VIDEODRIVER"] = "dummy"
    from ..record.collect import CollectConfig
    from ..utils.memory import rss_mib
    from .session import collect_teleop

    samples: list[tuple[int, float]] = []

    def sample(frame: int) -> None:
        if frame % every == 0:
            samples.append((frame, rss_mib() or 0.0))

    with tempfile.TemporaryDirectory() as tmp:
        cfg = CollectConfig(task="pick_cup", out=Path(tmp) / "ds", episodes=takes, device="scripted", image_size=size)
        summary = collect_teleop(cfg, realtime=False, frame_hook=sample)
    frames, rss = np.array(samples).T
    base = rss[: max(1, len(rss) // 10)].max()
    slope = np.polyfit(frames[len(frames) // 10:], rss[len(rss) // 10:], 1)[0] if len(rss) > 20 else 0.0
    return {"name": f"teleop session {size} px, {summary['episodes']} takes", "frames": int(frames[-1]),
            "rss_first_tenth_mib": round(float(base), 1), "rss_end_mib": round(float(rss[-1]), 1),
            "growth_mib_per_1000_frames": round(float(slope) * 1000, 2), "peak_rss_mib": summary["peak_rss_mib"],
            "render_process_rss_mib": summary["render_rss_mib"]}
