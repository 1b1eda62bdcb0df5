import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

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


@pytest.fixture
def dataset(tiny_dataset, tmp_path) -> Path:
    """A private copy of the 3-episode, 16 px PickCup dataset."""
    out = tmp_path / "ds"
    shutil.copytree(tiny_dataset, out, ignore=shutil.ignore_patterns(".cache", ".lock"))
    return out


@pytest.fixture(scope="session")
def trained_run(tiny_dataset, tmp_path_factory) -> Path:
    """A tiny PROPRA pretraining run on the tiny dataset (sizes: test_pretrain.TINY)."""
    from test_pretrain import TINY

    from workbench.learn.pretrain import pretrain
    out = tmp_path_factory.mktemp("runs") / "propra"
    pretrain(tiny_dataset, "propra", out, progress=False, overrides=TINY)
    return out


@pytest.fixture
def run_copy(trained_run, tmp_path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(trained_run, out)
    return out


def start_verb(cmd: list[str], env: dict | None = None) -> subprocess.Popen:
    """A verb in a child process that receives Ctrl-C as a terminal would send it (a background
    job inherits SIGINT ignored), its stderr captured."""
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def wait_for(path: Path, seconds: float) -> bool:
    """Whether `path` appeared within `seconds`."""
    deadline = time.time() + seconds
    while not path.exists() and time.time() < deadline:
        time.sleep(0.2)
    return path.exists()
