"""Statistics for success rates that a reader can act on.

- One policy: successes / trials with the Wilson score 95 % interval (it stays inside [0, 1] and
  keeps its coverage near 0 % and 100 %, where the normal approximation does not).
- Two conditions: every condition is rolled out on the same placements, so they are compared
  pairwise. Exact McNemar test: under "no difference", each discordant placement (one condition
  succeeds, the other fails) goes either way with probability 1/2; the two-sided p-value is the
  binomial tail of the smaller count. Beside it the paired difference with a 95 % paired
  bootstrap interval (placements resampled, seeded, so the same data give the same interval).
- Planning: the power of that test for two true rates, and the smallest difference a number of
  trials resolves, assuming outcomes independent of the placement (the worst case for pairing:
  placements that are hard for both conditions only add power).
"""

from __future__ import annotations

import math

import numpy as np

Z95 = 1.959963984540054
ALPHA = 0.05


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion, as fractions."""
    if trials <= 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def paired_comparison(a: list[bool], b: list[bool], seed: int = 0, resamples: int = 4000) -> dict:
    """A vs B on the same placements (a[i], b[i]: the outcomes on placement i)."""
    if len(a) != len(b) or not a:
        raise ValueError(f"paired outcomes need equal, non-zero lengths, got {len(a)} and {len(b)}")
    x, y = np.asarray(a, bool), np.asarray(b, bool)
    only_a, only_b = int(np.sum(x & ~y)), int(np.sum(~x & y))
    d = x.astype(float) - y.astype(float)
    idx = np.random.default_rng(seed).integers(0, len(d), (resamples, len(d)))
    boot = d[idx].mean(1)
    p = mcnemar_exact(only_a, only_b)
    return {"pairs": len(d), "a_pct": round(100 * x.mean(), 1), "b_pct": round(100 * y.mean(), 1),
            "diff_pct": round(100 * d.mean(), 1), "only_a": only_a, "only_b": only_b,
            "ci95_pct": [round(100 * float(np.percentile(boot, 2.5)), 1),
                         round(100 * float(np.percentile(boot, 97.5)), 1)],
            "p_value": round(p, 4), "resolved": p < ALPHA}


def _binom_pmf(n: int, p: float) -> np.ndarray:
    k = np.arange(n + 1)
    if p <= 0 or p >= 1:
        return (k == (0 if p <= 0 else n)).astype(float)
    lg = np.array([math.lgamma(i + 1) for i in range(n + 1)])
    return np.exp(lg[n] - lg - lg[::-1] + k * math.log(p) + (n - k) * math.log(1 - p))


def mcnemar_power(p_a: float, p_b: float, n: int, alpha: float = ALPHA) -> float:
    """Probability that the exact McNemar test on n independent placements rejects "no
    difference" at `alpha` when the true rates are p_a and p_b: over the number m of discordant
    placements, the chance that their split is extreme enough."""
    q_a, q_b = p_a * (1 - p_b), p_b * (1 - p_a)          # P(only A), P(only B) on one placement
    if q_a + q_b <= 0:
        return 0.0
    discordant, share = _binom_pmf(n, q_a + q_b), q_a / (q_a + q_b)
    power = 0.0
    for m in range(1, n + 1):
        half = _binom_pmf(m, 0.5)
        tails = 2 * np.cumsum(half)                       # two-sided p-value when min(only_a, only_b) = k
        reject = np.flatnonzero(tails[: m // 2 + 1] < alpha)
        if not reject.size:
            continue
        k_max = int(reject[-1])
        split = _binom_pmf(m, share)
        power += discordant[m] * (split[: k_max + 1].sum() + split[m - k_max:].sum())
    return float(power)


def resolvable_difference(n: int, top: float = 0.8, power: float = 0.8) -> int | None:
    """The smallest difference in whole 5-point steps, `top` vs `top` - d, that n paired
    placements resolve with `power` (None: not even 50 points)."""
    for d in range(5, 55, 5):
        if mcnemar_power(top, top - d / 100, n) >= power:
            return d
    return None
