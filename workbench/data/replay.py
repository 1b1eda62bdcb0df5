"""`workbench replay`: log recorded episodes to Rerun (cameras, sensors, state, action, phases)."""

from __future__ import annotations

from pathlib import Path

from ..utils.errors import WorkbenchError
from .dataset import find_bags, load_dataset
from .rerun_log import RerunLogger, log_recorded_episode


def replay(root: Path, episode: int | None = None, spawn: bool = True, save: Path | None = None) -> int:
    """Log every episode of `root` (a folder of bags or one bag), or only the `episode`-th in
    name order. Returns the number of episodes logged."""
    bags = find_bags(root)
    if episode is not None and not 0 <= episode < len(bags):
        raise WorkbenchError(f"--episode {episode} out of range: {root} holds episodes 0..{len(bags) - 1}")
    if episode is None:
        chosen = list(enumerate(load_dataset(root, images=True).episodes))
    else:
        chosen = [(episode, load_dataset(bags[episode], images=True).episodes[0])]
    logger = RerunLogger(spawn=spawn and save is None, save=save)
    try:
        for k, ep in chosen:
            logger.log_text(f"{ep.name}: task {ep.record.get('task')}, seed {ep.record.get('seed')}, "
                            f"success {ep.record.get('success')}, contact onset {ep.contact_onset}")
            log_recorded_episode(logger, k, ep)
    finally:
        logger.close()
    return len(chosen)
