import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import pytest  # noqa: E402

from workbench.world import World, WorldConfig  # noqa: E402


@pytest.fixture
def world():
    """A headless world without cameras (fast); tests that need images build their own."""
    w = World(WorldConfig(cameras={}))
    yield w
    w.close()
