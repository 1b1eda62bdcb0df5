import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import pytest  # noqa: E402

from workbench.sim.world import World, WorldConfig  # noqa: E402


@pytest.fixture
def world():
    """A headless world without cameras (fast); tests that need images build their own."""
    w = World(WorldConfig(cameras={}))
    yield w
    w.close()


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """Three scripted PickCup episodes with 16x16 images: real bags for the learning tests."""
    from workbench.record.collect import CollectConfig, collect_scripted

    out = tmp_path_factory.mktemp("tiny") / "pick_cup"
    collect_scripted(CollectConfig(task="pick_cup", out=out, episodes=3, image_size=16))
    return out


@pytest.fixture(scope="session")
def tiny_policy(tiny_dataset, tmp_path_factory):
    """A tiny vision+sensors policy trained 2 epochs on the tiny dataset (sizes: test_policy.TINY)."""
    from test_policy import TINY

    from workbench.learn.train import train

    out = tmp_path_factory.mktemp("policy") / "run"
    train(tiny_dataset, out, None, obs="vision+sensors", preset="quick", seed=0, epochs=2, progress=False,
          overrides=TINY)
    return out
