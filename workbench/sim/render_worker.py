"""The cameras rendered in a second process, while the first simulates the next step.

Rendering is the simulation's largest cost (at 224 px both cameras take about 28 ms of a 33 ms
control period) and PyBullet holds the GIL while it renders, so a thread cannot overlap it.
The worker holds a mirror of the world: the same WorldConfig, reset with the same seed and
scene, so it has the same bodies, shapes, colours and cell looks. For each frame it takes every
body's base pose and joint positions, copied exactly (those of the capture the world's frame
clock delivers, where the cell delays frames), and renders; the world adds the cell's noise. Its
images equal in-process rendering bit for bit (tests/test_render_worker.py). Only the teleop window uses it: headless collection
and rollouts already fill the cores with one episode per worker process.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import signal

import numpy as np

from ..utils.errors import WorkbenchError
from .snapshot import apply_snapshot


def _serve(conn, config, sensors, cameras) -> None:
    from .world import World

    signal.signal(signal.SIGINT, signal.SIG_IGN)        # Ctrl-C is the session's; it closes this process
    world = World(dataclasses.replace(config, gui=False), sensors, mirror=True)
    cams = {name: world.cameras[name] for name in cameras}
    try:
        while True:
            msg = conn.recv()
            if msg[0] == "reset":
                world.reset(msg[1], msg[2])
            elif msg[0] == "render":
                apply_snapshot(world, msg[1])
                conn.send({name: cam.render(world) for name, cam in cams.items()})
            else:
                return
    except EOFError:                                    # the session is gone
        return
    finally:
        world.close()


class RenderWorker:
    """`submit(world)` queues a render of the world's current state; `result()` waits for the
    images of the oldest frame submitted. At most `DEPTH` frames in flight. `cameras`: the ones
    it renders (default: all); the caller renders the others meanwhile, which balances the two
    processes' work."""

    DEPTH = 2

    def __init__(self, world, cameras: tuple[str, ...] | None = None):
        self.cameras = tuple(world.cameras) if cameras is None else tuple(cameras)
        unknown = set(self.cameras) - set(world.cameras)
        if unknown:
            raise WorkbenchError(f"render worker: unknown camera(s) {', '.join(sorted(unknown))}; "
                                 f"expected some of: {', '.join(world.cameras)}")
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child, world.config, world.sensors, self.cameras),
                                   daemon=True, name="workbench-render")
        self.process.start()
        child.close()
        self.pending = 0                                 # frames submitted and not collected

    def reset(self, seed: int, scene) -> None:
        """The mirror rebuilds the scene the world was just reset to (same seed, same builder)."""
        while self.pending:
            self.result()
        self._send(("reset", seed, scene))

    def submit(self, world) -> None:
        if self.pending >= self.DEPTH:
            raise RuntimeError(f"RenderWorker.submit: {self.pending} frames not collected")
        self._send(("render", world.frame_snapshot()))
        self.pending += 1

    def result(self) -> dict[str, np.ndarray]:
        try:
            images = self.conn.recv()
        except (EOFError, OSError):
            raise WorkbenchError(f"the render process stopped (exit code {self.process.exitcode}); "
                                 "the episodes saved so far are kept") from None
        self.pending -= 1
        return images

    def _send(self, msg) -> None:
        try:
            self.conn.send(msg)
        except (BrokenPipeError, OSError):
            raise WorkbenchError(f"the render process stopped (exit code {self.process.exitcode}); "
                                 "the episodes saved so far are kept") from None

    def close(self) -> None:
        try:
            self.conn.send(("close",))
        except (BrokenPipeError, OSError):
            pass
        self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.terminate()
        self.conn.close()
