"""`workbench replay`: log recorded episodes to Rerun (cameras, sensors, state, action, phases)."""

from __future__ import annotations

from pathlib import Path

from .data.dataset import dataset_bags, load_dataset
from .errors import WorkbenchError
from .rerun_log import RerunLogger, log_recorded_episode


def replay(root: Path, episode: int | None = None, spawn: bool = True, save: Path | None = None) -> int:
    """Returns the number of episodes logged."""
    dirs = dataset_bags(root)
    if episode is not None and not 0 <= episode < len(dirs):
        raise WorkbenchError(f"--episode {episode} out of range: {root} holds episodes 0..{len(dirs) - 1}")
    ds = load_dataset(root, images=True)
    chosen = list(enumerate(ds.episodes)) if episode is None else [(episode, ds.episodes[episode])]
    logger = RerunLogger(spawn=spawn and save is None, save=save)
    try:
        for k, ep in chosen:
            logger.log_text(f"{ep.name}: task {ep.record.get('task')}, seed {ep.record.get('seed')}, "
                            f"success {ep.record.get('success')}, contact onset {ep.contact_onset}")
            log_recorded_episode(logger, k, ep)
    finally:
        logger.close()
    return len(chosen)
