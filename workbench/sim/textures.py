"""Procedural textures that a cell draws per episode: a wood grain on the table top and a printed
pattern of bands on the task's objects. Each is an image made from a seed and a colour, so the
same episode gets the same texture in every world that builds it (the mirror that renders delayed
frames, the teleop window's render process)."""

from __future__ import annotations

import os
import tempfile

import numpy as np
from PIL import Image

from .bullet import pb

SIZE = 256          # px over the table's 1.6 m (6 mm a texel; TinyRenderer samples nearest-neighbour)


def grain(color, contrast: float, seed: int) -> np.ndarray:
    """A table top's wood grain: wavy stripes `contrast` darker than `color` at their darkest."""
    rng = np.random.default_rng(seed)
    y = np.linspace(0.0, 1.0, SIZE)[:, None]
    x = np.linspace(0.0, 1.0, SIZE)[None, :]
    rings = rng.uniform(10, 24)
    wander = np.cumsum(rng.standard_normal((SIZE, 1)), axis=0) / SIZE * 3
    phase = rings * y + rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * rng.uniform(1, 4) * x + rng.uniform(0, 6.3)) + wander
    dark = 0.5 + 0.5 * np.sin(2 * np.pi * phase)
    shade = 1.0 - contrast * dark
    return _rgb(np.asarray(color[:3])[None, None, :] * shade[..., None])


def bands(color, contrast: float, seed: int) -> np.ndarray:
    """An object's printed pattern: 2-6 bands of another colour, mixed in by `contrast`."""
    rng = np.random.default_rng(seed)
    ink = rng.uniform(0.05, 0.95, 3)
    edges = np.sort(rng.uniform(0, 1, 2 * int(rng.integers(2, 7))))
    y = np.linspace(0.0, 1.0, SIZE)
    inside = (np.searchsorted(edges, y) % 2 == 1)[:, None, None]
    base = np.asarray(color[:3])[None, None, :]
    image = np.where(inside, (1 - contrast) * base + contrast * ink, base)
    return _rgb(np.broadcast_to(image, (SIZE, SIZE, 3)))


def _rgb(image: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(image * 255), 0, 255).astype(np.uint8)


def apply(client: int, body: int, image: np.ndarray) -> None:
    """Paint `body` (its base's shapes) with `image`; its colour becomes the texture's own."""
    fd, path = tempfile.mkstemp(suffix=".png", prefix="workbench-texture-")
    try:
        os.close(fd)
        Image.fromarray(image).save(path)
        texture = pb.loadTexture(path, physicsClientId=client)      # read now: the file may go
    finally:
        os.unlink(path)
    pb.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
