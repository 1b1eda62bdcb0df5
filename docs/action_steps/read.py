"""Pair each stand file's validation rollouts at 8 steps per chunk with another setting's
(docs/action_steps/README.md): per file and condition, pooled over the files, and the gaps.

    python docs/action_steps/read.py STEPS        # 4 or 16

It reads `<file>/<condition>_s0.as8.eval.json` and `....as<STEPS>.eval.json` beside it, paired by
placement.
"""

import sys
from pathlib import Path

from workbench.utils.cliargs import exit_code
from workbench.utils.errors import WorkbenchError
from workbench.utils.fsio import read_json

HERE = Path(__file__).parent
FILES = ("pen", "cup", "lid", "sponge")
CONDITIONS = ("vision", "none", "propra")


def outcomes(file: str, condition: str, steps: int) -> dict[int, bool]:
    path = HERE / file / f"{condition}_s0.as{steps}.eval.json"
    doc = read_json(path, {**EVAL_FIELDS, "action_steps": int})
    if doc["action_steps"] != steps:
        raise WorkbenchError(f"{path}: action_steps is {doc['action_steps']}, expected {steps}")
    return {t["seed"]: t["success"] for t in doc["per_trial"]}


def rate(o: list[bool]) -> str:
    k, n = sum(o), len(o)
    lo, hi = wilson_interval(k, n)
    return f"{k} / {n} = {100 * k / n:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


def diff(a: list[bool], b: list[bool]) -> str:
    c = paired_comparison(a, b)
    return (f"{c['diff_pct']:+.1f} [{c['ci95_pct'][0]:+.1f}, {c['ci95_pct'][1]:+.1f}] "
            f"({c['only_a']} / {c['only_b']}, p {c['p_value']:.3g})")


def report(steps: int) -> None:
    pooled = {s: {c: [] for c in CONDITIONS} for s in (8, steps)}
    for file in FILES:
        per = {s: {} for s in (8, steps)}
        for c in CONDITIONS:
            base, other = outcomes(file, c, 8), outcomes(file, c, steps)
            keys = sorted(set(base) & set(other))
            per[8][c], per[steps][c] = [base[k] for k in keys], [other[k] for k in keys]
            print(f"{file:7s}{c:7s} 8: {rate(per[8][c]):24s} {steps}: {rate(per[steps][c]):24s} "
                  f"{steps} - 8: {diff(per[steps][c], per[8][c])}")
        for s in (8, steps):
            print(f"{file:7s}at {s:2d}: PROPRA - vision {diff(per[s]['propra'], per[s]['vision'])}, "
                  f"PROPRA - none {diff(per[s]['propra'], per[s]['none'])}")
            for c in CONDITIONS:
                pooled[s][c] += per[s][c]
    print(f"pooled over {', '.join(FILES)}:")
    for c in CONDITIONS:
        print(f"  {c:7s} 8: {rate(pooled[8][c])}  {steps}: {rate(pooled[steps][c])}  "
              f"{steps} - 8: {diff(pooled[steps][c], pooled[8][c])}")
    every = {s: sum((pooled[s][c] for c in CONDITIONS), []) for s in (8, steps)}
    print(f"  every condition, {steps} - 8: {diff(every[steps], every[8])} on {len(every[8])} pairs")
    for s in (8, steps):
        print(f"  at {s:2d}: PROPRA - vision {diff(pooled[s]['propra'], pooled[s]['vision'])}, "
              f"PROPRA - none {diff(pooled[s]['propra'], pooled[s]['none'])}")


if len(sys.argv) != 2 or sys.argv[1] not in ("4", "16"):
    sys.exit("usage: read.py STEPS (4 or 16)")
try:                                    # a missing or damaged file, or Ctrl-C: the verbs' one stderr line and exit code
    # imported inside the handler (they take a second: pybullet), as the verbs import theirs
    from workbench.experiment.evaluate import EVAL_FIELDS
    from workbench.experiment.statistics import paired_comparison, wilson_interval
    report(int(sys.argv[1]))
except (WorkbenchError, OSError, KeyboardInterrupt) as e:
    sys.exit(exit_code("read.py", e))
