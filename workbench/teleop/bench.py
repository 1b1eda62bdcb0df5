"""`workbench bench teleop`: the operator's loop as the window runs it, timed part by part.

A scripted PickCup take (approach, contact, lift) at each image size, each frame as in a session:
world step (physics, sensors, both cameras), bag write, the HUD drawn from the world, the display
flip. Run under SDL's dummy driver, so the flip costs what a real display's does not (about 5 ms
measured under Xvfb at 224 px, issue 18); the other parts are the session's own.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np


def bench_teleop(sizes: tuple[int, ...] = (96, 224), seed: int = 0, max_steps: int | None = None) -> list[dict]:
    os.environ["SDL_VIDEODRIVER"] = "dummy"           # before pygame opens a display: no window is shown
    from ..record.collect import EpisodeRecorder, make_world
    from ..record.episode import EpisodeLoop
    from ..sim.phases import CONTACT_THRESHOLD_AD
    from ..tasks import load_task
    from .hud import RECORDING, Status, draw
    from .window import LoopRate, TeleopWindow, world_frame

    task = load_task("pick_cup")
    rows = []
    for size in sizes:
        world = make_world(size)
        window = TeleopWindow([])
        try:
            with tempfile.TemporaryDirectory() as tmp:
                loop = EpisodeLoop(world, task, seed)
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
            window.close()
            world.close()
        frame_s, touching = np.array(frame_s), np.array(touching)
        hz = world.config.control_hz
        row = {"name": f"teleop {size} px", "frames": len(frame_s), "fps": round(1 / frame_s.mean(), 1),
               "realtime_factor": round(1 / frame_s.mean() / hz, 2),
               "fps_in_contact": round(1 / frame_s[touching].mean(), 1) if touching.any() else None,
               **{f"{name}_ms": round(1000 * float(np.mean(v)), 1) for name, v in parts.items()}}
        rows.append(row)
    return rows

