"""Pool the rollouts of two `workbench run`s, condition by condition, and compare them paired
by policy seed and placement (docs/anchor/README.md).

    python docs/anchor/compare.py SOURCE_A:CONDITION SOURCE_B:CONDITION [...]

A source is a run folder (its validation rollouts, `validation/CONDITION_s*/eval.json`) or a
task's `results.json` (its test rollouts, the `outcomes` of each policy). Every argument after the
first is compared with the first, on the (seed, placement) pairs both hold. Sources joined by
commas are pooled as tasks: list them in the same order in every argument, so that the n-th
source pairs with the n-th.
"""

import sys
from pathlib import Path

from workbench.utils.cliargs import exit_code
from workbench.utils.errors import WorkbenchError
from workbench.utils.fsio import read_json

RESULTS = {"eval_seeds": [int], "policies": [{"condition": str, "seed": int, "outcomes": [bool]}]}


def results_outcomes(results: Path, condition: str) -> dict[tuple[int, int], bool]:
    doc = read_json(results, RESULTS)
    first = doc["eval_seeds"][0]
    out = {(p["seed"], first + i): bool(ok)
           for p in doc["policies"] if p["condition"] == condition
           for i, ok in enumerate(p["outcomes"])}
    if not out:
        raise WorkbenchError(f"{results}: no policy of condition {condition!r}")
    return out


def outcomes(spec: str) -> dict[tuple[int, int, int], bool]:
    sources, condition = spec.rsplit(":", 1)
    return {(n, *key): ok for n, source in enumerate(sources.split(","))
            for key, ok in source_outcomes(source, condition).items()}


def source_outcomes(run: str, condition: str) -> dict[tuple[int, int], bool]:
    if run.endswith(".json"):
        return results_outcomes(Path(run), condition)
    files = sorted(Path(run, "validation").glob(f"{condition}_s*/eval.json"))
    if not files:
        raise WorkbenchError(f"{run}: no {run}/validation/{condition}_s*/eval.json")
    out = {}
    for f in files:
        seed = int(f.parent.name.rsplit("_s", 1)[1])
        out.update({(seed, t["seed"]): bool(t["success"]) for t in read_json(f, EVAL_FIELDS)["per_trial"]})
    return out


def report(specs: list[str]) -> None:
    runs = {spec: outcomes(spec) for spec in specs}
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


if not sys.argv[1:] or any(":" not in spec for spec in sys.argv[1:]):
    sys.exit("usage: compare.py SOURCE_A:CONDITION SOURCE_B:CONDITION [...] (a run folder or a results.json)")
try:                                    # a missing or damaged file, or Ctrl-C: the verbs' one stderr line and exit code
    # imported inside the handler (they take a second: pybullet), as the verbs import theirs
    from workbench.experiment.evaluate import EVAL_FIELDS
    from workbench.experiment.statistics import paired_comparison, wilson_interval
    report(sys.argv[1:])
except (WorkbenchError, OSError, KeyboardInterrupt) as e:
    sys.exit(exit_code("compare.py", e))
