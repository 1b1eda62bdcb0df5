"""The ablation's rows pooled over seeds (docs/ablation/README.md).

    python docs/ablation/pool.py [TASK | FOLDER ...]

TASK: one of the five (objects, height, looks, cameras, hold; default all five), or a task's
folder of the same layout elsewhere (docs/clutter/pick_cup_distractors). Each task's outcomes: its
`results.json` (the first runs) and every `<task>/seed<N>/<condition>.eval.json` added later, keyed
by (policy seed, trial seed), so that vision only and PROPRA pair on the same placements. Prints one
markdown row per task, McNemar p to two significant digits as the README gives it.
"""

import json
import sys
from pathlib import Path

from workbench.experiment.statistics import paired_comparison, wilson_interval

HERE = Path(__file__).parent
TASKS = ("objects", "height", "looks", "cameras", "hold")


def outcomes(task: Path, condition: str) -> tuple[dict, dict]:
    """{(seed, trial seed): success}, and {seed: (failures, failures without contact)} where known."""
    doc = json.loads((task / "results.json").read_text())
    first = doc["eval_seeds"][0]
    out = {(p["seed"], first + i): bool(ok) for p in doc["policies"] if p["condition"] == condition
           for i, ok in enumerate(p["outcomes"])}
    no_contact = {}
    for f in sorted(task.glob(f"seed*/{condition}.eval.json")):
        seed = int(f.parent.name.removeprefix("seed"))
        trials = json.loads(f.read_text())["per_trial"]
        out.update({(seed, t["seed"]): bool(t["success"]) for t in trials})
        fails = [t for t in trials if not t["success"]]
        no_contact[seed] = (len(fails), sum(t["contact_onset"] is None for t in fails))
    return out, no_contact


def row(name: str) -> str:
    task = Path(name) if "/" in name else HERE / f"pick_cup_only_{name.removeprefix('pick_cup_only_')}"
    (vis, vis_nc), (pro, pro_nc) = outcomes(task, "vision"), outcomes(task, "propra")
    keys = sorted(set(vis) & set(pro))
    seeds = sorted({s for s, _ in keys})
    cells = []
    for o in (vis, pro):
        k, n = sum(o[key] for key in keys), len(keys)
        lo, hi = wilson_interval(k, n)
        per_seed = ", ".join(f"{100 * sum(o[x] for x in keys if x[0] == s) / sum(x[0] == s for x in keys):.1f}"
                             for s in seeds)
        cells.append(f"{k} / {n} = {100 * k / n:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}] ({per_seed})")
    c = paired_comparison([pro[k] for k in keys], [vis[k] for k in keys])
    p = "< 0.001" if c["p_value"] < 0.001 else f"{c['p_value']:.2g}"
    diff = f"{c['diff_pct']:+.1f} [{c['ci95_pct'][0]:+.0f}, {c['ci95_pct'][1]:+.0f}]".replace("-", "−")
    nc = " / ".join(f"{sum(v[1] for v in d.values())} of {sum(v[0] for v in d.values())}" for d in (vis_nc, pro_nc))
    return (f"| `{task.name}` | {len(seeds)} | {cells[0]} | {cells[1]} | "
            f"{'**' + diff + '**' if c['resolved'] else diff} | {c['only_a']} / {c['only_b']} | {p} | "
            f"{nc} (seeds {', '.join(str(s) for s in sorted(vis_nc))}) |")


for name in sys.argv[1:] or TASKS:
    print(row(name))
