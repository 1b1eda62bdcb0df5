"""The protocol's seed ranges and the statistics of success rates, against hand-computed values."""

import math

import pytest

from workbench.experiment.statistics import (mcnemar_exact, mcnemar_power, paired_comparison, resolvable_difference,
                                             wilson_interval)
from workbench.tasks.seeds import OUTSIDE, SPLITS, describe, split_of, splits_of


def test_seed_ranges_are_disjoint_and_named():
    ranges = list(SPLITS.values())
    assert all(a.stop <= b.start for a, b in zip(ranges, ranges[1:]))
    assert [split_of(s) for s in (0, 999, 1000, 1999, 2000, 2999, 3000, 4000)] == [
        "demonstrations", "demonstrations", "validation", "validation", "test", "test", "probe", OUTSIDE]
    assert splits_of([1998, 1999, 2000]) == "validation+test"
    assert describe(list(range(2000, 2100))) == "seeds 2000..2099 (test range)"


def test_wilson_interval_matches_hand_computed_values():
    # 18/20: p = 0.9, z = 1.96: centre (0.9 + 0.096) / 1.192, half 1.96 sqrt(0.0045 + 0.0024) / 1.192
    z = 1.959963984540054
    centre = (0.9 + z * z / 40) / (1 + z * z / 20)
    half = z * math.sqrt(0.9 * 0.1 / 20 + z * z / 1600) / (1 + z * z / 20)
    lo, hi = wilson_interval(18, 20)
    assert (lo, hi) == pytest.approx((centre - half, centre + half)) and lo == pytest.approx(0.6990, abs=1e-4)
    assert hi == pytest.approx(0.9721, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0) and wilson_interval(10, 10)[0] == pytest.approx(0.7225, abs=1e-4)


def test_exact_mcnemar_is_the_binomial_tail_of_the_discordant_pairs():
    # 10 vs 2 discordant: 2 * (C(12,0) + C(12,1) + C(12,2)) / 2^12 = 2 * 79 / 4096
    assert mcnemar_exact(10, 2) == pytest.approx(158 / 4096)
    assert mcnemar_exact(2, 10) == mcnemar_exact(10, 2)
    assert mcnemar_exact(5, 0) == pytest.approx(2 / 32) and mcnemar_exact(6, 0) == pytest.approx(2 / 64)
    assert mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(3, 3) == 1.0


def test_paired_comparison_counts_the_discordant_placements():
    a = [True] * 8 + [False] * 2
    b = [True] * 4 + [False] * 4 + [True, False]
    c = paired_comparison(a, b)
    assert (c["pairs"], c["only_a"], c["only_b"]) == (10, 4, 1)
    assert c["a_pct"] == 80.0 and c["b_pct"] == 50.0 and c["diff_pct"] == 30.0
    assert c["p_value"] == pytest.approx(mcnemar_exact(4, 1), abs=1e-4) and not c["resolved"]
    lo, hi = c["ci95_pct"]
    assert lo <= 30.0 <= hi and paired_comparison(a, b) == c          # seeded: the same interval every time
    with pytest.raises(ValueError):
        paired_comparison(a, b[:3])


def test_power_matches_a_direct_enumeration_and_sets_the_default_trials():
    def brute(pa, pb, n):                 # every (only_a, only_b) outcome, multinomial probabilities
        qa, qb = pa * (1 - pb), pb * (1 - pa)
        total = 0.0
        for x in range(n + 1):
            for y in range(n + 1 - x):
                if mcnemar_exact(x, y) < 0.05:
                    total += math.factorial(n) / (math.factorial(x) * math.factorial(y) * math.factorial(n - x - y)) \
                        * qa ** x * qb ** y * (1 - qa - qb) ** (n - x - y)
        return total
    for n in (10, 25):
        assert mcnemar_power(0.8, 0.6, n) == pytest.approx(brute(0.8, 0.6, n), rel=1e-9)
    assert mcnemar_power(0.7, 0.7, 50) < 0.05                 # no difference: rejected at most at the level
    from workbench.experiment.config import TRIALS
    assert resolvable_difference(TRIALS) == 20                # the default resolves 20 points (80 % vs 60 %)
    assert resolvable_difference(20) == 50 and resolvable_difference(300) == 15
