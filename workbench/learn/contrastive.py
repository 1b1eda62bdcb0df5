"""The contrastive objective and PROPRA's batch sampler.

Symmetric InfoNCE between two sets of L2-normalised embeddings (paper Eq. 5): cross-entropy of
the similarity matrix / tau against the diagonal, in both directions, averaged. tau is learned
(as log tau, initialised at log 0.07).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


def info_nce(a: torch.Tensor, b: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """a, b: [B, D] L2-normalised; row i of a and row i of b are the positive pair."""
    logits = a @ b.T / tau
    target = torch.arange(len(a), device=a.device)
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))


class Objective(nn.Module):
    """Loss = mean over modalities of InfoNCE(anchor, modality) + pair_weight * InfoNCE(tactile, proximity).

    PROPRA: the anchor is the proprioception/action embedding and pair_weight = 0 (no direct term).
    Image anchor: the anchor is the image embedding; image-pair adds the direct term with weight 1.
    """

    def __init__(self, temperature: float = 0.07, pair_weight: float = 0.0):
        super().__init__()
        self.log_tau = nn.Parameter(torch.tensor(float(np.log(temperature))))
        self.pair_weight = pair_weight

    @property
    def tau(self) -> torch.Tensor:
        return self.log_tau.exp().clamp(min=1e-3)

    def forward(self, anchor: torch.Tensor, sensors: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict]:
        z = F.normalize(anchor, dim=-1)
        u = {m: F.normalize(e, dim=-1) for m, e in sensors.items()}
        terms = {m: info_nce(z, e, self.tau) for m, e in u.items()}
        loss = torch.stack(list(terms.values())).mean()
        if self.pair_weight:
            terms["tactile-proximity"] = info_nce(u["tactile"], u["proximity"], self.tau)
            loss = loss + self.pair_weight * terms["tactile-proximity"]
        return loss, {k: float(v.detach()) for k, v in terms.items()}


def propra_weights(tactile: np.ndarray, tactile_rest: np.ndarray, proximity: np.ndarray, episode: np.ndarray,
                   factor: float = 4.0, proximity_percentile: float = 20.0, tactile_percentile: float = 75.0,
                   proximity_near_is_low: bool = False) -> np.ndarray:
    """Sampling weight per sample (paper V-C): `factor` for steps whose mean proximity is in its
    extreme `proximity_percentile` % on the near side, and for steps where the tactile amplitude
    crosses its `tactile_percentile` percentile (between consecutive samples of an episode, in
    either direction); 1 otherwise.

    tactile, proximity: [N, C] latest sample per step; samples ordered by step within episodes.
    The paper's sensor reads lower counts when close ("below the 20th percentile"); this
    simulation's reads higher, so by default the near side is the top 20 %.
    """
    prox_mean = proximity.mean(1)
    if proximity_near_is_low:
        near = prox_mean < np.percentile(prox_mean, proximity_percentile)
    else:
        near = prox_mean > np.percentile(prox_mean, 100.0 - proximity_percentile)
    amp = np.abs(tactile - tactile_rest).max(1)
    thr = np.percentile(amp, tactile_percentile)
    above = amp > thr
    same_episode = np.r_[False, episode[1:] == episode[:-1]]
    crossing = same_episode & (above != np.r_[above[:1], above[:-1]])
    w = np.ones(len(episode))
    w[near | crossing] = factor
    return w


class BatchSampler:
    """Batches of distinct sample indices. A `hard_fraction` of each batch (PROPRA) is drawn from
    other episodes at nearly the same step (|dt| <= `window` control steps) as a sample already in
    the batch: same interval of the task, different episode, hence hard negatives."""

    def __init__(self, episode: np.ndarray, step: np.ndarray, batch: int, rng: np.random.Generator,
                 weights: np.ndarray | None = None, hard_fraction: float = 0.0, window: int = 10):
        self.episode, self.step, self.rng = episode, step, rng
        self.batch = min(batch, len(episode))
        self.p = None if weights is None else weights / weights.sum()
        self.n_hard = int(round(hard_fraction * self.batch))
        self.window = window
        order = np.argsort(step, kind="stable")
        self.sorted_idx, self.sorted_step = order, step[order]

    def __len__(self) -> int:
        return max(1, len(self.episode) // self.batch)

    def _hard(self, chosen: list[int], taken: set[int]) -> int | None:
        ref = chosen[self.rng.integers(len(chosen))]
        lo = np.searchsorted(self.sorted_step, self.step[ref] - self.window, "left")
        hi = np.searchsorted(self.sorted_step, self.step[ref] + self.window, "right")
        cand = self.sorted_idx[lo:hi]
        cand = cand[(self.episode[cand] != self.episode[ref])]
        cand = np.array([c for c in cand if c not in taken])
        return int(self.rng.choice(cand)) if len(cand) else None

    def sample(self) -> np.ndarray:
        n_base = self.batch - self.n_hard
        base = self.rng.choice(len(self.episode), n_base, replace=False, p=self.p)
        chosen, taken = list(base), set(int(i) for i in base)
        for _ in range(self.n_hard):
            j = self._hard(chosen, taken)
            if j is None:                      # no partner in another episode: fall back to uniform
                free = np.setdiff1d(np.arange(len(self.episode)), list(taken))
                j = int(self.rng.choice(free))
            chosen.append(j)
            taken.add(j)
        return np.array(chosen)

    def __iter__(self):
        for _ in range(len(self)):
            yield self.sample()
