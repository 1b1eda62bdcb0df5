"""The render process: its images are the in-process renderer's, bit for bit, and a teleop
take recorded with it is the headless recording of the same seed."""

import numpy as np
import pytest

from workbench.cli import main
from workbench.data.dataset import load_dataset
from workbench.record.collect import CollectConfig, make_world
from workbench.record.episode import EpisodeLoop
from workbench.sim.render_worker import RenderWorker
from workbench.tasks import load_task
from workbench.teleop.session import collect_teleop
from workbench.utils.errors import WorkbenchError


def _episode(renderer, steps: int, task: str = "pick_cup"):
    world = make_world(32)
    try:
        loop = EpisodeLoop(world, load_task(task), 3, renderer=renderer(world) if renderer else None)
        assert list(loop.obs.images) == ["hand", "front"]
        out = [loop.step()[0] for _ in range(steps)]
        final = loop.latest_images()
        if loop.renderer is not None:
            loop.renderer.close()
        return out, final
    finally:
        world.close()


@pytest.mark.parametrize("cameras, task", [(None, "pick_cup"), (("hand",), "pick_cup"), (("hand",), "pick_cup_real")])
def test_a_render_worker_gives_the_in_process_images_bit_for_bit(cameras, task):
    """All cameras in the worker, or the hand camera there and the front one in this process; in a
    realistic cell too (delayed frames, drops, noise, light)."""
    steps = 220                        # the expert reaches the cup: contact, the hand camera full of it
    plain, plain_last = _episode(None, steps, task)
    piped, piped_last = _episode(lambda world: RenderWorker(world, cameras), steps, task)
    assert [o.step for o in piped] == list(range(steps))
    for a, b in zip(plain, piped):
        assert list(a.images) == list(b.images) == ["hand", "front"]
        for cam in a.images:
            assert np.array_equal(a.images[cam], b.images[cam]), (a.step, cam)
        assert np.array_equal(a.state, b.state)
    # what a window shows mid-episode: in process, the step the world is at; with the worker, the
    # step before while that one renders
    for cam in plain_last:
        assert np.array_equal(piped_last[cam], plain[-1].images[cam])


def test_a_watched_take_in_the_window_records_the_headless_episode(tmp_path):
    """The window (render worker, pipelined) and headless collection write the same bag."""
    common = dict(task="pick_cup", episodes=1, device="scripted", image_size=32, seed=5)
    collect_teleop(CollectConfig(out=tmp_path / "window", **common), realtime=False, max_frames=2000)
    assert main(["collect", "--task", "pick_cup", "--episodes", "1", "--device", "scripted", "--headless",
                 "--image-size", "32", "--seed", "5", "--out", str(tmp_path / "headless")]) == 0
    (w,), (h,) = load_dataset(tmp_path / "window").episodes, load_dataset(tmp_path / "headless").episodes
    assert w.length == h.length > 100
    for cam in h.images:
        assert np.array_equal(w.images[cam], h.images[cam]), cam
    assert np.array_equal(w.state, h.state) and np.array_equal(w.action, h.action)
    assert w.record["device"] == h.record["device"] == "scripted"


def test_a_render_worker_that_died_is_one_clear_error():
    world = make_world(16)
    try:
        world.reset(0, load_task("pick_cup").build)
        with pytest.raises(WorkbenchError, match="unknown camera.*wrist.*expected some of: hand, front"):
            RenderWorker(world, ("wrist",))
        worker = RenderWorker(world)
        worker.reset(0, load_task("pick_cup").build)
        worker.process.kill()
        worker.process.join()
        with pytest.raises(WorkbenchError, match="render process stopped"):
            worker.submit(world)
            worker.result()
        worker.close()
    finally:
        world.close()
