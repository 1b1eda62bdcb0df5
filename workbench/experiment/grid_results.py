"""The grid's tables: the paper's Tables I-III across tasks, from each task's results.json.

A cell is the task's mean ± SD over seeds (sample SD, n − 1). The average column averages the
tasks within each seed, then gives the mean ± SD of those averages over seeds, so its SD is the
seed-to-seed spread of the whole grid (the paper gives the average's mean only).
"""

from __future__ import annotations

from pathlib import Path

from ..utils.fsio import atomic_savefig, atomic_write_json, atomic_write_text
from .paper import PAPER_SUCCESS, PAPER_SUCCESS_AVG, PAPER_TASKS, PAPER_TTC, paper_task
from .report import NAMES, _diff, _no_probes, _p, _paper_pm, _pm
from .results import _stat

ENCODERS = ("propra", "image", "image-pair", "untrained", "raw")       # Table III's rows, the paper's order


def _average(cells: list[dict | None], digits: int) -> dict | None:
    """Mean ± SD over seeds of the per-seed mean over tasks; None unless every task has every seed."""
    if not cells or any(c is None or c.get("mean") is None for c in cells):
        return None
    n = min(len(c["per_seed"]) for c in cells)
    if n == 0 or any(len(c["per_seed"]) != n for c in cells):
        return None
    return _stat([sum(c["per_seed"][i] for c in cells) / len(cells) for i in range(n)], digits)


def _label(g: dict, t: str) -> str:
    """A task's column: the paper's name for one of its four clean scenes, else the file's name."""
    return (g["paper"]["tasks"].get(t) or t) if t in PAPER_TASKS else t


def _ttc_cell(r: dict, encoder: str) -> dict | None:
    probes = r["probes"]
    if encoder in probes:
        return probes[encoder]["ttc_r2"]["proximity_embedding"]
    if encoder in ("untrained", "raw") and probes:       # from the first method's run, as in the task's table
        return next(iter(probes.values()))["ttc_r2"]["untrained_encoder" if encoder == "untrained" else "raw_proximity"]
    return None


def grid_results(runs: list[dict], wall_s: float, ray: str | None = None) -> dict:
    """DIR/results.json's content from the tasks' results.json contents (the same conditions,
    seeds and trials: one grid)."""
    tasks = [r["task"] for r in runs]
    first = runs[0]
    success = {}
    for c in first["conditions"]:
        cells = {r["task"]: r["success_pct"][c] for r in runs}
        success[c] = {"label": cells[tasks[0]]["label"],
                      "tasks": {t: {k: cells[t][k] for k in ("mean", "sd", "per_seed", "n", "pooled", "paper")}
                                for t in tasks},
                      "average": _average(list(cells.values()), 1), "paper_average": PAPER_SUCCESS_AVG.get(c)}
    vision_vs_none = {}
    for r in runs:
        c = next((x for x in r["comparisons"] if x["a"] == "none" and x["b"] == "vision"), None)
        if c is not None:
            vision_vs_none[r["task"]] = {k: c[k] for k in ("diff_pct", "ci95_pct", "p_value", "resolved")}
    ttc = {}
    for e in ENCODERS:
        cells = {r["task"]: _ttc_cell(r, e) for r in runs}
        if any(v is not None for v in cells.values()):
            ttc[e] = {"tasks": cells, "average": _average(list(cells.values()), 3),
                      "paper": {t: PAPER_TTC.get(paper_task(t), {}).get(e) for t in tasks}}
    retrieval = {m: {r["task"]: r["probes"][m]["retrieval_ratio"] for r in runs if m in r["probes"]}
                 for m in ("propra", "image", "image-pair") if any(m in r["probes"] for r in runs)}
    return {
        "tasks": tasks, "preset": first["preset"], "conditions": first["conditions"], "seeds": first["seeds"],
        "trials": first["trials"], "eval_split": first["eval_split"], "eval_seeds": first["eval_seeds"],
        "max_steps": {r["task"]: r["max_steps"] for r in runs}, "epochs": first["epochs"],
        "pretrain_epochs": first["pretrain_epochs"], "image_init": first["image_init"],
        "anchor": first.get("anchor", "absolute"),
        "sd": "sample standard deviation over seeds (n - 1); the average: the tasks averaged within each seed, "
              "then mean and SD over seeds",
        "success_pct": success, "vision_vs_none": vision_vs_none, "ttc_r2": ttc, "retrieval_ratio": retrieval,
        "runs": {r["task"]: {"results": f"{r['task']}/results.json", "wall_s": r["wall_s"],
                             "stages_s": round(sum(st["seconds"] or 0 for st in r["stages"]), 1),
                             "stages": len(r["stages"]), "skipped": sum(s["status"] == "skipped" for s in r["stages"])}
                 for r in runs},
        "paper": {"source": "PROPRA paper, Tables I-III (real robot, 3 seeds x 20 trials)",
                  "tasks": {t: PAPER_TASKS.get(paper_task(t)) for t in tasks}},
        "ray": ray, "wall_s": round(wall_s, 1),
    }


def _cell(ours: dict | None, paper, digits: int = 1) -> str:
    text = _pm(ours, digits)
    if isinstance(paper, (int, float)):            # the paper's average: a mean without SD
        return f"{text} ({paper:.{digits}f})"
    return text + (f" ({_paper_pm(paper, digits)})" if paper is not None else "")


def success_table(g: dict) -> list[str]:
    """Table II's lines: every condition on every task and the average (the summary prints it too)."""
    tasks, s = g["tasks"], g["success_pct"]
    names = [_label(g, t) for t in tasks]
    lines = ["| | " + " | ".join(names) + " | average |", "|---|" + "---:|" * (len(tasks) + 1)]
    for st in s.values():
        lines.append(f"| {st['label']} | " + " | ".join(_cell(st["tasks"][t], st["tasks"][t]["paper"]) for t in tasks)
                     + f" | {_cell(st['average'], st['paper_average'])} |")
    return lines


def grid_markdown(g: dict) -> str:
    tasks, s = g["tasks"], g["success_pct"]
    names = [_label(g, t) for t in tasks]
    ev = g["eval_seeds"]
    head = "| | " + " | ".join(names) + " | average |"
    rule = "|---|" + "---:|" * (len(tasks) + 1)
    lines = [f"# workbench run: {', '.join(names)}", "",
             f"`{g['preset']}` preset, {len(g['seeds'])} seed{'s' if len(g['seeds']) > 1 else ''} "
             f"({', '.join(map(str, g['seeds']))}), {g['trials']} rollouts per policy on the **{g['eval_split']}** "
             f"range (seeds {ev[0]}..{ev[1]}, the same placements for every policy); policies trained "
             f"{g['epochs']} epochs. Each task's own tables, with pooled intervals and every paired test, are in "
             "`<task>/results.md`.", "",
             "Cells: mean ± SD over seeds (sample SD, n − 1; none with one seed), the paper's real-robot value in "
             "parentheses. The average column averages the tasks within each seed, then gives mean ± SD over "
             "seeds.", ""]

    lines += ["## Table I: vision only vs + tactile & proximity (no pretraining), success in %", ""]
    if "vision" in s and "none" in s:
        lines += ["| task | vision only | + tactile & proximity | Δ [95 % CI], McNemar p |", "|---|---:|---:|---:|"]
        for t, name in zip(tasks, names):
            v, n = s["vision"]["tasks"][t], s["none"]["tasks"][t]
            c = g["vision_vs_none"].get(t)
            lines.append(f"| {name} | {_cell(v, v['paper'])} | {_cell(n, n['paper'])} | "
                         f"{_diff(c) + ', p ' + _p(c['p_value']) if c else '–'} |")
        lines += [f"| average | {_cell(s['vision']['average'], s['vision']['paper_average'])} | "
                  f"{_cell(s['none']['average'], s['none']['paper_average'])} | |", ""]
    else:
        lines += ["Not run: it needs the conditions `vision` and `none`.", ""]

    lines += ["## Table II: success by condition, in %", ""] + success_table(g) + [""]

    lines += ["## Table III: time to contact before contact, R² from the frozen proximity embedding", ""]
    if g["ttc_r2"]:
        lines += ["On each task's held-out demonstrations (seeds its encoders never saw); No pretr. and Raw from "
                  "the first method's run.", "", head, rule]
        for e, row in g["ttc_r2"].items():
            lines.append(f"| {NAMES[e]} | " + " | ".join(_cell(row["tasks"][t], row["paper"][t], 3) for t in tasks)
                         + f" | {_pm(row['average'], 3)} |")
        lines.append("")
        lines += ["## Retrieval: Recall@1 / chance, tactile → proximity during contact", "",
                  "| | " + " | ".join(names) + " |", "|---|" + "---:|" * len(tasks)]
        for m, row in g["retrieval_ratio"].items():
            lines.append(f"| {NAMES[m]} | " + " | ".join(_pm(row.get(t), 2) for t in tasks) + " |")
        lines.append("")
    else:
        lines += [_no_probes(g["conditions"], "the probes failed on every task (each task's results.md says why)"), ""]

    lines += ["## Runs", "", "Stage time: the seconds its stages took, over every attempt (a resumed or "
              "re-printed run's earlier work included); this invocation: the wall time of the last.", "",
              "| task | results | stages (skipped) | stage time [s] | this invocation [s] |", "|---|---|---:|---:|---:|"]
    lines += [f"| {name} | `{g['runs'][t]['results']}` | {g['runs'][t]['stages']} ({g['runs'][t]['skipped']}) | "
              f"{g['runs'][t].get('stages_s', 0):.0f} | {g['runs'][t]['wall_s']:.0f} |" for t, name in zip(tasks, names)]
    lines += ["", f"Wall time of this invocation: {g['wall_s']:.0f} s" + (" on Ray." if g["ray"] is not None else "."),
              "", "Plots: `plots/success.png`" + (", `plots/ttc.png`" if g["ttc_r2"] else "") + "."]
    return "\n".join(lines) + "\n"


def plot_grid(out: Path, g: dict) -> list[Path]:
    """plots/success.png: per task (and the average) a bar per condition, mean ± SD over seeds,
    the paper's value as a diamond; plots/ttc.png likewise for the TTC R²."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    groups = g["tasks"] + ["average"]
    labels = [_label(g, t) for t in g["tasks"]] + ["average"]
    written = []

    def grouped(name: str, rows: dict, ylabel: str, title: str, paper_of, ylim=None) -> None:
        fig, ax = plt.subplots(figsize=(1.6 * len(groups) + 2.5, 3.8))
        width = 0.8 / max(len(rows), 1)
        for k, (key, row) in enumerate(rows.items()):
            cells = [row["tasks"].get(t) for t in g["tasks"]] + [row["average"]]
            x = [i + (k - (len(rows) - 1) / 2) * width for i in range(len(groups))]
            means = [c["mean"] if c and c.get("mean") is not None else 0.0 for c in cells]
            sds = [c["sd"] if c and c.get("sd") is not None else 0.0 for c in cells]
            ax.bar(x, means, width, yerr=sds, capsize=2, label=row.get("label") or NAMES.get(key, key))
            paper = [paper_of(key, t) for t in groups]
            ax.scatter([xi for xi, p in zip(x, paper) if p is not None], [p for p in paper if p is not None],
                       marker="D", s=14, color="black", zorder=4)
        ax.set_xticks(range(len(groups)), labels)
        ax.set_ylabel(ylabel)
        if ylim:
            ax.set_ylim(*ylim)
        ax.set_title(title + " (◆ the paper's real robot)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, ncol=min(len(rows), 5))
        fig.tight_layout()
        atomic_savefig(plots / name, fig, dpi=100)
        plt.close(fig)
        written.append(plots / name)

    def paper_success(c: str, t: str):
        if t == "average":
            return PAPER_SUCCESS_AVG.get(c)
        return (PAPER_SUCCESS.get(paper_task(t), {}).get(c) or (None,))[0]

    def paper_ttc(e: str, t: str):
        return None if t == "average" else (PAPER_TTC.get(paper_task(t), {}).get(e) or (None,))[0]

    grouped("success.png", g["success_pct"], "success [%]",
            f"success, {g['trials']} {g['eval_split']}-range rollouts per policy", paper_success, (0, 100))
    if g["ttc_r2"]:
        grouped("ttc.png", g["ttc_r2"], "TTC R²", "time to contact from the proximity embedding", paper_ttc)
    return written


def write_grid_results(out: Path, g: dict) -> list[Path]:
    atomic_write_json(out / "results.json", g)
    atomic_write_text(out / "results.md", grid_markdown(g))
    return plot_grid(out, g)
