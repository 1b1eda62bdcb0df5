"""The results of a `workbench run`: results.json, built from the stages' outputs, with the
statistics of `statistics`; `report` turns it into results.md and the summary."""

from __future__ import annotations

import math
import statistics
from pathlib import Path

from ..learn.probes import ANALYZE_FIELDS
from ..utils.fsio import atomic_write_json, atomic_write_text, read_json
from .config import RunConfig
from .evaluate import EVAL_FIELDS, HELD_S
from .paper import PAPER_SUCCESS, PAPER_SUCCESS_AVG, PAPER_TASKS, PAPER_TTC, paper_task
from .plots import plot_results
from .report import results_markdown
from .statistics import paired_comparison, resolvable_difference, wilson_interval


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


def failure_summary(trials: list[dict]) -> dict:
    """How a condition's failed rollouts ended, pooled over seeds: how many never touched the
    object (no tactile contact) and never closed the gripper, and where the others first closed
    (median distance from the grasp object and height above it, cm), and how many held the object
    in the gripper for HELD_S or more before failing. A figure is None where an eval.json predates it."""
    failed = [t for t in trials if not t["success"]]
    known = all("closed" in t for t in failed)
    closed = [t["closed"] for t in failed if t.get("closed")]
    def cm(key: str) -> float | None:
        return round(100 * statistics.median(c[key] for c in closed), 1) if known and closed else None
    held = sum(t["held_s"] >= HELD_S for t in failed) if all("held_s" in t for t in failed) else None
    return {"failures": len(failed), "without_contact": sum(t.get("contact_onset") is None for t in failed),
            "never_closed": len(failed) - len(closed) if known else None,
            "closed_xy_cm_median": cm("xy_m"), "closed_dz_cm_median": cm("dz_m"), "held": held}


def _rel(path: Path, out: Path) -> str:
    """A path as results.json records it: relative to the run folder (so committed results name
    no machine's folders), or as the user gave it where it lies outside."""
    try:
        return str(Path(path).resolve().relative_to(Path(out).resolve()))
    except ValueError:
        return str(path)


def _rate(successes: int, trials: int) -> dict:
    lo, hi = wilson_interval(successes, trials)
    return {"successes": successes, "trials": trials, "pct": round(100 * successes / max(trials, 1), 1),
            "wilson95_pct": [round(100 * lo, 1), round(100 * hi, 1)]}


def build_results(cfg: RunConfig, plan, timings: dict, stages: list, wall_s: float) -> dict:
    """results.json's content from the outputs of `plan`'s (a RunPlan's) stages."""
    lay = plan.layout
    policies, first_report, outcomes, trials = [], None, {}, {}
    for seed in cfg.seed_list:
        for c in cfg.ordered:
            report = read_json(plan.eval_report(c, seed), EVAL_FIELDS)
            first_report = first_report or report
            outcomes[c, seed] = {t["seed"]: t["success"] for t in report["per_trial"]}
            trials.setdefault(c, []).extend(report["per_trial"])
            valid = None
            if cfg.validation_trials:
                v = read_json(plan.eval_report(c, seed, validation=True), EVAL_FIELDS)
                valid = {**_rate(v["successes"], v["trials"]), "seeds": v["seeds"]}
            policies.append({
                "condition": c, "seed": seed, "success_rate": report["success_rate"], "successes": report["successes"],
                "trials": report["trials"], "wilson95_pct": _rate(report["successes"], report["trials"])["wilson95_pct"],
                "epochs": report.get("epochs"),
                "train_s": timings.get(f"train {c} s{seed}", {}).get("seconds"), "eval_s": report.get("wall_s"),
                "policy": _rel(lay.policy(c, seed), cfg.out), "rollouts": _rel(lay.rollouts(c, seed), cfg.out),
                "validation": valid, "outcomes": [outcomes[c, seed][k] for k in sorted(outcomes[c, seed])],
            })
    success, paper_key = {}, paper_task(cfg.task)
    for c in cfg.ordered:
        mine = [p for p in policies if p["condition"] == c]
        paper = PAPER_SUCCESS.get(paper_key, {}).get(c)
        success[c] = {**_stat([100 * p["success_rate"] for p in mine], 1), "label": cfg.label(c),
                      "pooled": _rate(sum(p["successes"] for p in mine), sum(p["trials"] for p in mine)),
                      "paper": None if paper is None else {"mean": paper[0], "sd": paper[1]},
                      "paper_average": PAPER_SUCCESS_AVG.get(c), "failures": failure_summary(trials[c])}
    comparisons = []
    for i, a in enumerate(cfg.ordered):          # every pair, on the same placements of the same seeds
        for b in cfg.ordered[i + 1:]:
            xa, xb = [], []
            for seed in cfg.seed_list:
                common = sorted(set(outcomes[a, seed]) & set(outcomes[b, seed]))
                xa += [outcomes[a, seed][k] for k in common]
                xb += [outcomes[b, seed][k] for k in common]
            if xa:
                comparisons.append({"a": b, "b": a, **paired_comparison(xb, xa)})   # the later condition first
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
            "seeds": len(rows), "ttc_r2": ttc, "episodes": rows[0]["episodes"],
            "episodes_seen_by_encoder": max(r["episodes_seen_by_encoder"] for r in rows),
            "retrieval_ratio": _stat([x["ratio"] for x in ret if x.get("ratio") is not None], 2),
            "retrieval_ratio_untrained": _stat([x["untrained"]["ratio"] for x in ret
                                                if x["untrained"].get("ratio") is not None], 2),
            "retrieval_queries": [x["queries"] for x in ret], "retrieval_stride": ret[0].get("stride", 1),
            "holdout": None if not hold else {
                "data": [_rel(Path(h["data"]), cfg.out) for h in hold], "episodes": [h["episodes"] for h in hold],
                "r2_without_refit": _stat([h["r2_without_refit"] for h in hold], 3),
                "r2_refit": _stat([h["r2_refit"] for h in hold], 3)},
        }
    report = first_report or {}
    pairs = cfg.trials * len(cfg.seed_list)
    return {
        "task": cfg.task, "preset": cfg.preset, "conditions": cfg.ordered, "seeds": cfg.seed_list,
        "trials": cfg.trials, "eval_seeds": report.get("seeds"), "eval_split": report.get("split"),
        "validation_trials": cfg.validation_trials, "max_steps": report.get("max_steps"),
        "data": {"path": _rel(lay.data, cfg.out), "episodes": plan.data_episodes, "collected": plan.collecting,
                 "probe": _rel(lay.probe_data, cfg.out) if cfg.methods else None,
                 "probe_episodes": cfg.probe_episodes if cfg.methods else None},
        "epochs": plan.policy_epochs, "pretrain_epochs": {m: plan.pretrain_epochs[m] for m in cfg.methods},
        "image_init": "ImageNet weights" if cfg.image_weights else "random", "anchor": cfg.anchor,
        "sd": "sample standard deviation over seeds (n - 1, as the paper's); null with one seed",
        "intervals": "Wilson score 95 % per policy and pooled over seeds; paired differences: exact McNemar "
                     "p-value and a 95 % paired bootstrap interval over the shared placements",
        "resolvable_difference_pct": resolvable_difference(pairs),
        "policies": policies, "success_pct": success, "comparisons": comparisons, "probes": probes, "notes": notes,
        "paper": {"task": PAPER_TASKS.get(paper_key), "source": "PROPRA paper, Tables I-III (real robot, 3 seeds x 20 "
                  "trials)", "success_pct": PAPER_SUCCESS.get(paper_key), "success_pct_average": PAPER_SUCCESS_AVG,
                  "ttc_r2": PAPER_TTC.get(paper_key)},
        "stages": [{"stage": s.name, "status": "skipped" if s.status == "skip" else
                    {"run": "done", "redo": "redone", "resume": "resumed"}[s.status],
                    "seconds": timings.get(s.name, {}).get("seconds")} for s in stages],
        "wall_s": round(wall_s, 1),
    }


def write_results(out: Path, r: dict) -> list[Path]:
    atomic_write_json(out / "results.json", r)
    atomic_write_text(out / "results.md", results_markdown(r))
    return plot_results(out, r)



