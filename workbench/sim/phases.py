"""Contact onset and phase labels (pre / approach / contact) of a recorded episode.

t_c is the first control step at which any tactile channel deviates from its resting value by
more than 150 AD counts; *approach* is the 60 control steps before t_c, *pre* everything
earlier, *contact* t >= t_c. The labels are for analysis only, never a training input.
"""

from __future__ import annotations

import numpy as np

CONTACT_THRESHOLD_AD = 150
APPROACH_STEPS = 60
PRE, APPROACH, CONTACT = 0, 1, 2
PHASE_NAMES = ("pre", "approach", "contact")


def contact_onset(tactile: np.ndarray, resting: np.ndarray | None = None,
                  threshold: float = CONTACT_THRESHOLD_AD) -> int | None:
    """First step index with a tactile deviation > threshold, or None if the episode never touches.

    tactile: [T, C] counts, one row per control step (the latest sample at that step).
    resting: [C] resting values (from the episode's sensor calibration); if omitted, the median
    of the first 10 steps stands in for it.
    """
    tactile = np.asarray(tactile, dtype=float)
    if tactile.ndim != 2 or len(tactile) == 0:
        raise ValueError(f"tactile must be [T, C] with T > 0, got shape {tactile.shape}")
    rest = np.median(tactile[:10], axis=0) if resting is None else np.asarray(resting, dtype=float)
    touching = np.any(np.abs(tactile - rest) > threshold, axis=1)
    hits = np.flatnonzero(touching)
    return int(hits[0]) if hits.size else None


def phase_labels(length: int, onset: int | None, approach_steps: int = APPROACH_STEPS) -> np.ndarray:
    """Per-step labels PRE (0), APPROACH (1), CONTACT (2); all PRE when there is no contact."""
    labels = np.full(length, PRE, dtype=np.int8)
    if onset is not None:
        labels[max(0, onset - approach_steps):onset] = APPROACH
        labels[onset:] = CONTACT
    return labels
