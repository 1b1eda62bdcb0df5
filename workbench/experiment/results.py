"""The results of a `workbench run`: results.json (built from the stages' outputs), results.md
(the paper's tables, ours beside its numbers) and the summary printed at the end."""

from __future__ import annotations

import math
from pathlib import Path

from ..learn.probes import ANALYZE_FIELDS
from ..utils.fsio import atomic_write_json, atomic_write_text, read_json
from .config import CONDITIONS, RunConfig
from .evaluate import EVAL_FIELDS
from .paper import PAPER_SUCCESS, PAPER_SUCCESS_AVG, PAPER_TASKS, PAPER_TTC
from .plots import plot_results


def mean_sd(values: list[float]) -> tuple[float | None, float | None]:
    """Mean and the sample standard deviation (n - 1, as the paper's ± over 3 seeds); SD None
    below two values."""
    if not values:
        return None, None
    mean = sum(values) / len(values)
    if len(values) < 2:
        return mean, None
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))


def _stat(values: list[float], digits: int) -> dict:
    mean, sd = mean_sd(values)
    return {"mean": None if mean is None else round(mean, digits), "sd": None if sd is None else round(sd, digits),
            "per_seed": [round(v, digits) for v in values], "n": len(values)}


def build_results(cfg: RunConfig, plan, timings: dict, stages: list, wall_s: float) -> dict:
    """results.json's content from the outputs of `plan`'s (a RunPlan's) stages."""
    lay = plan.layout
    policies, first_report = [], None
    for seed in cfg.seed_list:
        for c in cfg.ordered:
            report = read_json(lay.policy(c, seed) / "eval.json", EVAL_FIELDS)
            first_report = first_report or report
            policies.append({
                "condition": c, "seed": seed, "success_rate": report["success_rate"], "successes": report["successes"],
                "trials": report["trials"], "epochs": report.get("epochs"),
                "train_s": timings.get(f"train {c} s{seed}", {}).get("seconds"), "eval_s": report.get("wall_s"),
                "policy": str(lay.policy(c, seed)), "rollouts": str(lay.rollouts(c, seed)),
            })
    success = {}
    for c in cfg.ordered:
        rates = [100 * p["success_rate"] for p in policies if p["condition"] == c]
        paper = PAPER_SUCCESS.get(cfg.task, {}).get(c)
        success[c] = {**_stat(rates, 1), "label": CONDITIONS[c].label,
                      "paper": None if paper is None else {"mean": paper[0], "sd": paper[1]},
                      "paper_average": PAPER_SUCCESS_AVG[c]}
    probes, notes = {}, list(plan.notes)
    for m in cfg.methods:
        rows = []
        for seed in cfg.seed_list:
            path = lay.analyze(m, seed)
            if not path.is_file():
                continue
            r = read_json(path, ANALYZE_FIELDS)
            rows.append(r)
            notes += [f"analyze {m} s{seed}: {n}" for n in r.get("notes", [])]
        if not rows:
            continue
        ttc = {k: _stat([r["ttc_r2"][k] for r in rows], 3) for k in rows[0]["ttc_r2"]}
        ret = [r["retrieval"] for r in rows]
        hold = [r["holdout"] for r in rows if r.get("holdout")]
        probes[m] = {
            "seeds": len(rows), "ttc_r2": ttc,
            "retrieval_ratio": _stat([x["ratio"] for x in ret if x.get("ratio") is not None], 2),
            "retrieval_ratio_untrained": _stat([x["untrained"]["ratio"] for x in ret
                                                if x["untrained"].get("ratio") is not None], 2),
            "holdout": None if not hold else {
                "data": [h["data"] for h in hold], "episodes": [h["episodes"] for h in hold],
                "r2_without_refit": _stat([h["r2_without_refit"] for h in hold], 3),
                "r2_refit": _stat([h["r2_refit"] for h in hold], 3)},
        }
    report = first_report or {}
    return {
        "task": cfg.task, "preset": cfg.preset, "conditions": cfg.ordered, "seeds": cfg.seed_list,
        "trials": cfg.trials, "eval_seeds": report.get("seeds"), "max_steps": report.get("max_steps"),
        "data": {"path": str(lay.data.resolve()), "episodes": plan.data_episodes, "collected": plan.collecting},
        "epochs": plan.policy_epochs, "pretrain_epochs": {m: plan.pretrain_epochs[m] for m in cfg.methods},
        "sd": "sample standard deviation over seeds (n - 1, as the paper's); null with one seed",
        "policies": policies, "success_pct": success, "probes": probes, "notes": notes,
        "paper": {"task": PAPER_TASKS.get(cfg.task), "source": "PROPRA paper, Tables I-III (real robot, 3 seeds "
                  "x 20 trials)", "success_pct": PAPER_SUCCESS.get(cfg.task), "success_pct_average": PAPER_SUCCESS_AVG,
                  "ttc_r2": PAPER_TTC.get(cfg.task)},
        "stages": [{"stage": s.name, "status": "skipped" if s.status == "skip" else
                    {"run": "done", "redo": "redone", "resume": "resumed"}[s.status],
                    "seconds": timings.get(s.name, {}).get("seconds")} for s in stages],
        "wall_s": round(wall_s, 1),
    }


def _pm(stat: dict | None, digits: int = 1) -> str:
    if stat is None or stat.get("mean") is None:
        return "–"
    text = f"{stat['mean']:.{digits}f}"
    return text + (f" ± {stat['sd']:.{digits}f}" if stat.get("sd") is not None else "")


def _paper_pm(pair: tuple | dict | None, digits: int = 1) -> str:
    if pair is None:
        return "–"
    mean, sd = (pair["mean"], pair["sd"]) if isinstance(pair, dict) else pair
    return f"{mean:.{digits}f}" + (f" ± {sd:.{digits}f}" if sd is not None else "")


def results_markdown(r: dict) -> str:
    """results.md: the paper's tables for the conditions that ran, ours beside the paper's."""
    task, paper_task = r["task"], r["paper"]["task"] or r["task"]
    s, probes = r["success_pct"], r["probes"]
    seeds = r["seeds"]
    ev = r["eval_seeds"]
    lines = [f"# workbench run: {task}", "",
             f"`{r['preset']}` preset, {len(seeds)} seed{'s' if len(seeds) > 1 else ''} "
             f"({', '.join(map(str, seeds))}), "
             f"{r['trials']} rollouts per policy on unseen placements (seeds {ev[0]}..{ev[1]}, the same for every "
             f"policy), capped at {r['max_steps']} steps; data {r['data']['path']} ({r['data']['episodes']} "
             f"episodes); policies trained {r['epochs']} epochs.", "",
             "Success in %, mean ± SD over seeds (sample SD, n − 1; no SD with one seed). The paper's numbers are "
             f"from the real robot (3 seeds × 20 trials), its {paper_task} column and its average over the four "
             "tasks, for scale.", ""]

    lines += ["## Table I: vision only vs + tactile & proximity (no pretraining)", ""]
    if "vision" in s and "none" in s:
        delta = lambda a, b: "–" if a is None or b is None else f"{b - a:+.1f}"   # noqa: E731
        pv, pn = (s["vision"]["paper"] or {}), (s["none"]["paper"] or {})
        lines += ["| | vision only | + tactile & proximity | Δ |", "|---|---:|---:|---:|",
                  f"| ours ({task}) | {_pm(s['vision'])} | {_pm(s['none'])} | "
                  f"{delta(s['vision']['mean'], s['none']['mean'])} |",
                  f"| paper ({paper_task}) | {_paper_pm(s['vision']['paper'])} | {_paper_pm(s['none']['paper'])} | "
                  f"{delta(pv.get('mean'), pn.get('mean'))} |",
                  f"| paper (average) | {PAPER_SUCCESS_AVG['vision']:.1f} | {PAPER_SUCCESS_AVG['none']:.1f} | "
                  f"{PAPER_SUCCESS_AVG['none'] - PAPER_SUCCESS_AVG['vision']:+.1f} |", ""]
    else:
        lines += ["Not run: it needs the conditions `vision` and `none`.", ""]

    lines += ["## Table II: success by pretraining condition", ""]
    rows = [c for c in ("none", "image", "image-pair", "propra") if c in s]
    if rows:
        lines += ["| pretraining | ours | per seed | paper " + paper_task + " | paper average |",
                  "|---|---:|---|---:|---:|"]
        for c in rows:
            lines.append(f"| {s[c]['label']} | {_pm(s[c])} | {', '.join(f'{v:.0f}' for v in s[c]['per_seed'])} | "
                         f"{_paper_pm(s[c]['paper'])} | {s[c]['paper_average']:.1f} |")
        lines.append("")
    else:
        lines += ["Not run: it needs one of the conditions `none`, `image`, `image-pair`, `propra`.", ""]
    if "vision" in s and "none" not in s:
        lines += [f"Vision only: {_pm(s['vision'])} (paper {paper_task} {_paper_pm(s['vision']['paper'])}, "
                  f"average {PAPER_SUCCESS_AVG['vision']:.1f}).", ""]

    lines += ["## Table III: time to contact before contact, R² from the frozen proximity embedding", ""]
    paper_ttc = r["paper"]["ttc_r2"] or {}
    if probes:
        first = next(iter(probes.values()))["ttc_r2"]
        cols = list(probes) + ["untrained", "raw"]
        names = {"propra": "PROPRA", "image": "Image", "image-pair": "Image + pair", "untrained": "No pretr.",
                 "raw": "Raw"}
        ours = [_pm(probes[m]["ttc_r2"]["proximity_embedding"], 3) for m in probes] + [
            _pm(first["untrained_encoder"], 3), _pm(first["raw_proximity"], 3)]
        lines += ["| | " + " | ".join(names[c] for c in cols) + " |", "|---|" + "---:|" * len(cols),
                  f"| ours ({task}) | " + " | ".join(ours) + " |",
                  f"| paper ({paper_task}) | " + " | ".join(_paper_pm(paper_ttc.get(c), 3) for c in cols) + " |", "",
                  "Tactile embedding (ours): " + ", ".join(
                      f"{names[m]} {_pm(probes[m]['ttc_r2']['tactile_embedding'], 3)}" for m in probes)
                  + " (the paper: R² ≤ 0.02). No pretr. and Raw come from the first method's run (the same seeded "
                  "initial weights for every method).", ""]
        lines += ["## Retrieval: Recall@1 / chance, tactile → proximity during contact (held-out episodes)", "",
                  "| method | ours | untrained encoder |", "|---|---:|---:|"]
        lines += [f"| {names[m]} | {_pm(p['retrieval_ratio'], 2)} | {_pm(p['retrieval_ratio_untrained'], 2)} |"
                  for m, p in probes.items()]
        lines += ["", "(the paper, as a figure: PROPRA 6–12× chance on PickCup, MovePen and OpenLid, 3.6× on "
                  "PickSponge; untrained 1–2×)", "",
                  "## Holdout: TTC R² on recorded policy rollouts, the demonstration-fitted regressor without refit",
                  ""]
        held = {m: p["holdout"] for m, p in probes.items() if p["holdout"]}
        if held:
            lines += ["| method | without refit | refit | rollouts |", "|---|---:|---:|---|"]
            lines += [f"| {names[m]} | {_pm(h['r2_without_refit'], 3)} | {_pm(h['r2_refit'], 3)} | "
                      f"{', '.join(map(str, h['episodes']))} from {', '.join(Path(d).name for d in h['data'])} |"
                      for m, h in held.items()]
            lines.append("")
        else:
            lines += ["Not available: no recorded rollout reached contact (see the notes).", ""]
    else:
        lines += ["Not run: it needs a pretraining condition (`image`, `image-pair` or `propra`).", ""]

    lines += ["## Policies", "", "| condition | seed | success | train [s] | eval [s] | epochs |",
              "|---|---:|---:|---:|---:|---:|"]
    fmt_s = lambda v: "–" if v is None else f"{v:.0f}"   # noqa: E731
    lines += [f"| {p['condition']} | {p['seed']} | {p['successes']}/{p['trials']} ({100 * p['success_rate']:.0f} %) | "
              f"{fmt_s(p['train_s'])} | {fmt_s(p['eval_s'])} | {p['epochs']} |" for p in r["policies"]]
    if r["notes"]:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in r["notes"]]
    lines += ["", "Plots: `plots/success.png`" + (", `plots/probes.png`" if probes else "") + "."]
    return "\n".join(lines) + "\n"


def write_results(out: Path, r: dict) -> list[Path]:
    atomic_write_json(out / "results.json", r)
    atomic_write_text(out / "results.md", results_markdown(r))
    return plot_results(out, r)



def summary_lines(r: dict) -> list[str]:
    """What `workbench run` prints at the end."""
    counts = {}
    for st in r["stages"]:
        counts[st["status"]] = counts.get(st["status"], 0) + 1
    done = ", ".join(f"{n} {k}" for k, n in counts.items())
    m, sec = divmod(int(round(r["wall_s"])), 60)
    lines = [f"workbench run {r['task']} ({r['preset']}): {len(r['stages'])} stages ({done}) in {m} min {sec} s", ""]
    rows = [("condition", "seed", "success", "train_s", "eval_s")] + [
        (p["condition"], str(p["seed"]), f"{p['successes']}/{p['trials']} {100 * p['success_rate']:.0f} %",
         "-" if p["train_s"] is None else f"{p['train_s']:.0f}", "-" if p["eval_s"] is None else f"{p['eval_s']:.0f}")
        for p in r["policies"]]
    widths = [max(len(row[i]) for row in rows) for i in range(5)]
    lines += ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in rows]
    lines.append("")
    paper_task = r["paper"]["task"] or r["task"]
    for c, st in r["success_pct"].items():
        lines.append(f"success {c:11s} {_pm(st):>13s} %   (paper {paper_task} {_paper_pm(st['paper'])}, "
                     f"average {st['paper_average']:.1f})")
    for method, p in r["probes"].items():
        paper = (r["paper"]["ttc_r2"] or {}).get(method)
        lines.append(f"TTC R² {method:12s} {_pm(p['ttc_r2']['proximity_embedding'], 3):>13s}     "
                     f"(paper {_paper_pm(paper, 3)}; untrained {_pm(p['ttc_r2']['untrained_encoder'], 3)}, "
                     f"raw {_pm(p['ttc_r2']['raw_proximity'], 3)})")
    return lines

