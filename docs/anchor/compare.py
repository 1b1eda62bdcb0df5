"""Pool the validation rollouts of two `workbench run` folders, condition by condition, and
compare them paired by seed and placement (docs/anchor/README.md).

    python docs/anchor/compare.py RUN_A:CONDITION RUN_B:CONDITION [...]

Each argument names a run folder and a condition in it; every pair after the first is compared
with the first, on the seeds both hold.
"""

import json
import sys
from pathlib import Path

from workbench.experiment.statistics import paired_comparison, wilson_interval


def outcomes(spec: str) -> dict[tuple[int, int], bool]:
    run, condition = spec.rsplit(":", 1)
    files = sorted(Path(run, "validation").glob(f"{condition}_s*/eval.json"))
    if not files:
        sys.exit(f"{spec}: no {run}/validation/{condition}_s*/eval.json")
    out = {}
    for f in files:
        seed = int(f.parent.name.rsplit("_s", 1)[1])
        out.update({(seed, t["seed"]): bool(t["success"]) for t in json.loads(f.read_text())["per_trial"]})
    return out


runs = {spec: outcomes(spec) for spec in sys.argv[1:]}
for spec, o in runs.items():
    k, n = sum(o.values()), len(o)
    lo, hi = wilson_interval(k, n)
    print(f"{spec}: {k} / {n} = {100 * k / n:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}]")
first, *rest = runs
for spec in rest:
    keys = sorted(set(runs[first]) & set(runs[spec]))
    c = paired_comparison([runs[spec][k] for k in keys], [runs[first][k] for k in keys])
    print(f"{spec} - {first}: {c['diff_pct']:+.1f} [{c['ci95_pct'][0]:+.1f}, {c['ci95_pct'][1]:+.1f}] "
          f"on {c['pairs']} pairs ({c['only_a']} / {c['only_b']} discordant), McNemar p {c['p_value']}")
