"""results.md (the paper's tables, ours beside its numbers, with intervals and paired tests) and
the summary `workbench run` prints, both from results.json's content."""

from __future__ import annotations

from .config import CONDITIONS
from .evaluate import HELD_S
from .paper import PAPER_SUCCESS_AVG

NAMES = {"propra": "PROPRA", "image": "Image", "image-pair": "Image + pair", "untrained": "No pretr.", "raw": "Raw"}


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


def _ci(rate: dict) -> str:
    lo, hi = rate["wilson95_pct"]
    return f"{rate['successes']}/{rate['trials']} = {rate['pct']:.1f} [{lo:.0f}, {hi:.0f}]"


def _p(p: float) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _diff(c: dict) -> str:
    lo, hi = c["ci95_pct"]
    return f"{c['diff_pct']:+.1f} [{lo:+.0f}, {hi:+.0f}]"


def _find(r: dict, a: str, b: str) -> dict | None:
    return next((c for c in r["comparisons"] if c["a"] == a and c["b"] == b), None)


def results_markdown(r: dict) -> str:
    """results.md: the paper's tables for the conditions that ran, ours beside the paper's."""
    task, paper_task = r["task"], r["paper"]["task"] or r["task"]
    s, probes = r["success_pct"], r["probes"]
    seeds, ev = r["seeds"], r["eval_seeds"]
    budget = ""
    if r["pretrain_epochs"]:
        epochs = ", ".join(f"{m} {e}" for m, e in r["pretrain_epochs"].items())
        budget = f"; pretraining epochs {epochs}"
        if any(m in r["pretrain_epochs"] for m in ("image", "image-pair")):
            budget += f", the image anchors' ResNet-18 from {r['image_init']} initialisation"
        if r.get("anchor", "absolute") != "absolute" and "propra" in r["pretrain_epochs"]:
            budget += f", PROPRA's anchor {r['anchor']} (`--anchor`)"
    lines = [f"# workbench run: {task}", "",
             f"`{r['preset']}` preset, {len(seeds)} seed{'s' if len(seeds) > 1 else ''} "
             f"({', '.join(map(str, seeds))}), {r['trials']} rollouts per policy on the **{r['eval_split']}** range "
             f"(seeds {ev[0]}..{ev[1]}: the same placements for every policy, never used to tune anything), capped at "
             f"{r['max_steps']} steps; data `{r['data']['path']}` ({r['data']['episodes']} episodes); policies trained "
             f"{r['epochs']} epochs{budget}.", "",
             "Success in %: mean ± SD over seeds (sample SD, n − 1; none with one seed), and pooled over seeds as "
             "successes / trials with the Wilson 95 % interval in brackets. The paper's numbers are from the real "
             f"robot (3 seeds × 20 trials), its {paper_task} column and its average over the four tasks, for scale.",
             ""]
    if r.get("resolvable_difference_pct"):
        lines += [f"With {r['trials'] * len(seeds)} paired placements per pair of conditions, a difference of "
                  f"{r['resolvable_difference_pct']} points (80 % vs {80 - r['resolvable_difference_pct']} %) is "
                  "resolved with 80 % power by the exact McNemar test at p < 0.05 (outcomes independent of the "
                  "placement, the worst case).", ""]

    lines += ["## Table I: vision only vs + tactile & proximity (no pretraining)", ""]
    if "vision" in s and "none" in s:
        delta = lambda a, b: "–" if a is None or b is None else f"{b - a:+.1f}"   # noqa: E731
        pv, pn = (s["vision"]["paper"] or {}), (s["none"]["paper"] or {})
        c = _find(r, "none", "vision")
        lines += ["| | vision only | + tactile & proximity | Δ |", "|---|---:|---:|---:|",
                  f"| ours ({task}), mean ± SD | {_pm(s['vision'])} | {_pm(s['none'])} | "
                  f"{delta(s['vision']['mean'], s['none']['mean'])} |",
                  f"| ours, pooled [95 % CI] | {_ci(s['vision']['pooled'])} | {_ci(s['none']['pooled'])} | "
                  f"{_diff(c)}, McNemar p {_p(c['p_value'])} |",
                  f"| paper ({paper_task}) | {_paper_pm(s['vision']['paper'])} | {_paper_pm(s['none']['paper'])} | "
                  f"{delta(pv.get('mean'), pn.get('mean'))} |",
                  f"| paper (average) | {PAPER_SUCCESS_AVG['vision']:.1f} | {PAPER_SUCCESS_AVG['none']:.1f} | "
                  f"{PAPER_SUCCESS_AVG['none'] - PAPER_SUCCESS_AVG['vision']:+.1f} |", ""]
    else:
        lines += ["Not run: it needs the conditions `vision` and `none`.", ""]

    lines += ["## Table II: success by pretraining condition", ""]
    rows = [c for c in ("none", "image", "image-pair", "propra") if c in s]
    if rows:
        lines += ["| pretraining | ours, mean ± SD | pooled [95 % CI] | per seed | paper " + paper_task
                  + " | paper average |", "|---|---:|---:|---|---:|---:|"]
        for c in rows:
            lines.append(f"| {s[c]['label']} | {_pm(s[c])} | {_ci(s[c]['pooled'])} | "
                         f"{', '.join(f'{v:.0f}' for v in s[c]['per_seed'])} | "
                         f"{_paper_pm(s[c]['paper'])} | {s[c]['paper_average']:.1f} |")
        lines.append("")
    else:
        lines += ["Not run: it needs one of the conditions `none`, `image`, `image-pair`, `propra`.", ""]
    if "vision" in s and "none" not in s:
        lines += [f"Vision only: {_pm(s['vision'])}, pooled {_ci(s['vision']['pooled'])} (paper {paper_task} "
                  f"{_paper_pm(s['vision']['paper'])}, average {PAPER_SUCCESS_AVG['vision']:.1f}).", ""]

    if "oracle" in s:
        lines += [f"Oracle (vision + the true object poses, an upper bound): {_pm(s['oracle'])}, pooled "
                  f"{_ci(s['oracle']['pooled'])}.", ""]

    if r["comparisons"]:
        lines += ["## Paired differences (same placements, pooled over seeds)", "",
                  "| A vs B | A | B | A − B [95 % CI] | only A / only B succeeded | McNemar p | resolved |",
                  "|---|---:|---:|---:|---:|---:|---|"]
        lines += [f"| {s[c['a']]['label']} vs {s[c['b']]['label']} | {c['a_pct']:.1f} | {c['b_pct']:.1f} | "
                  f"{_diff(c)} | {c['only_a']} / {c['only_b']} | {_p(c['p_value'])} | "
                  f"{'yes' if c['resolved'] else 'no'} |" for c in r["comparisons"]]
        lines += ["", "A difference is *resolved* when the exact McNemar test gives p < 0.05 (no correction for the "
                  f"{len(r['comparisons'])} comparisons); the interval is a paired bootstrap over placements.", ""]

    lines += _failure_lines(r)
    lines += _probe_lines(r, task, paper_task)

    lines += ["## Policies", "", "| condition | seed | success (test) [95 % CI] | validation | train [s] | eval [s] "
              "| epochs |", "|---|---:|---:|---:|---:|---:|---:|"]
    fmt_s = lambda v: "–" if v is None else f"{v:.0f}"   # noqa: E731
    for p in r["policies"]:
        lo, hi = p["wilson95_pct"]
        v = p.get("validation")
        lines.append(f"| {p['condition']} | {p['seed']} | {p['successes']}/{p['trials']} = "
                     f"{100 * p['success_rate']:.0f} % [{lo:.0f}, {hi:.0f}] | "
                     f"{'–' if not v else _ci(v)} | {fmt_s(p['train_s'])} | {fmt_s(p['eval_s'])} | {p['epochs']} |")
    if r["notes"]:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in r["notes"]]
    lines += ["", "Plots: `plots/success.png`" + (", `plots/probes.png`" if probes else "") + "."]
    return "\n".join(lines) + "\n"


def _failure_lines(r: dict) -> list[str]:
    """How each condition's failed rollouts ended (results.json's `success_pct[c].failures`)."""
    s = r["success_pct"]
    if not any(s[c].get("failures", {}).get("failures") for c in r["conditions"]):
        return []
    num = lambda v: "–" if v is None else f"{v:g}"   # noqa: E731
    lines = ["## How the failures ended (pooled over seeds)", "",
             "| condition | failures | no contact | never closed | closed: median distance from the object [cm] "
             "| closed: median height above it [cm] | held it, then failed |", "|---|---:|---:|---:|---:|---:|---:|"]
    for c in r["conditions"]:
        f = s[c].get("failures")
        if f:
            lines.append(f"| {s[c]['label']} | {f['failures']} | {f['without_contact']} | {num(f['never_closed'])} | "
                         f"{num(f['closed_xy_cm_median'])} | {num(f['closed_dz_cm_median'])} | "
                         f"{num(f.get('held'))} |")
    return lines + ["", "Where the gripper was first commanded below half its stroke, against the grasp object's "
                    "frame (the simulator's pose, which no policy but the oracle sees); *held* where the gripper had the "
                    f"object, touching both fingers and nothing else, for {HELD_S:g} s or more; – where an eval.json "
                    "predates the figure.", ""]


def _no_probes(conditions: list[str], why_failed: str) -> str:
    """Why a report has no probe table: they failed (`why_failed`), or no condition pretrains an encoder."""
    if any(CONDITIONS[c].method for c in conditions):
        return f"Not computed: {why_failed}."
    return "Not run: it needs a pretraining condition (`image`, `image-pair` or `propra`)."


def _probe_lines(r: dict, task: str, paper_task: str) -> list[str]:
    probes = r["probes"]
    lines = ["## Table III: time to contact before contact, R² from the frozen proximity embedding", ""]
    if not probes:
        return lines + [_no_probes(r["conditions"], "the probes failed (Notes)"), ""]
    paper_ttc = r["paper"]["ttc_r2"] or {}
    first = next(iter(probes.values()))
    cols = list(probes) + ["untrained", "raw"]
    ours = [_pm(probes[m]["ttc_r2"]["proximity_embedding"], 3) for m in probes] + [
        _pm(first["ttc_r2"]["untrained_encoder"], 3), _pm(first["ttc_r2"]["raw_proximity"], 3)]
    seen = first.get("episodes_seen_by_encoder", 0)
    where = (f"{first['episodes']} held-out demonstrations (`{r['data']['probe']}`, seeds the encoders never saw), "
             "ridge cross-validated by episode (5 folds)") if not seen else (
             f"{first['episodes']} episodes, {seen} of which trained the encoders (in-sample)")
    lines += [f"On {where}.", "",
              "| | " + " | ".join(NAMES[c] for c in cols) + " |", "|---|" + "---:|" * len(cols),
              f"| ours ({task}) | " + " | ".join(ours) + " |",
              f"| paper ({paper_task}) | " + " | ".join(_paper_pm(paper_ttc.get(c), 3) for c in cols) + " |", "",
              "Tactile embedding (ours): " + ", ".join(
                  f"{NAMES[m]} {_pm(probes[m]['ttc_r2']['tactile_embedding'], 3)}" for m in probes)
              + " (the paper: R² ≤ 0.02). No pretr. and Raw come from the first method's run (the same seeded "
              "initial weights for every method).", ""]
    queries = first.get("retrieval_queries") or []
    lines += ["## Retrieval: Recall@1 / chance, tactile → proximity during contact (held-out episodes)", "",
              f"Every {first.get('retrieval_stride', 1)}th contact step of the held-out episodes is a query "
              f"({', '.join(map(str, queries))} queries per seed, so chance is 1/{queries[0] if queries else '?'}); "
              "the ratio is the number of exact hits.", "",
              "| method | ours | untrained encoder |", "|---|---:|---:|"]
    lines += [f"| {NAMES[m]} | {_pm(p['retrieval_ratio'], 2)} | {_pm(p['retrieval_ratio_untrained'], 2)} |"
              for m, p in probes.items()]
    lines += ["", "(the paper, as a figure: PROPRA 6–12× chance on PickCup, MovePen and OpenLid, 3.6× on "
              "PickSponge; untrained 1–2×)", "",
              "## Holdout: TTC R² on recorded policy rollouts, the held-out-demonstration regressor without refit", ""]
    held = {m: p["holdout"] for m, p in probes.items() if p["holdout"]}
    if held:
        lines += ["| method | without refit | refit | rollouts |", "|---|---:|---:|---|"]
        lines += [f"| {NAMES[m]} | {_pm(h['r2_without_refit'], 3)} | {_pm(h['r2_refit'], 3)} | "
                  f"{', '.join(map(str, h['episodes']))} from {', '.join(f'`{d}`' for d in h['data'])} |"
                  for m, h in held.items()]
        lines.append("")
    else:
        lines += ["Not available: no recorded rollout reached contact (see the notes).", ""]
    return lines


def summary_lines(r: dict) -> list[str]:
    """What `workbench run` prints at the end."""
    counts = {}
    for st in r["stages"]:
        counts[st["status"]] = counts.get(st["status"], 0) + 1
    done = ", ".join(f"{n} {k}" for k, n in counts.items())
    m, sec = divmod(int(round(r["wall_s"])), 60)
    lines = [f"workbench run {r['task']} ({r['preset']}): {len(r['stages'])} stages ({done}) in {m} min {sec} s; "
             f"success on the {r['eval_split']} range, seeds {r['eval_seeds'][0]}..{r['eval_seeds'][1]}", ""]
    rows = [("condition", "seed", "success [95 % CI]", "train_s", "eval_s")] + [
        (p["condition"], str(p["seed"]), f"{p['successes']}/{p['trials']} {100 * p['success_rate']:.0f} % "
         f"[{p['wilson95_pct'][0]:.0f}, {p['wilson95_pct'][1]:.0f}]",
         "-" if p["train_s"] is None else f"{p['train_s']:.0f}", "-" if p["eval_s"] is None else f"{p['eval_s']:.0f}")
        for p in r["policies"]]
    widths = [max(len(row[i]) for row in rows) for i in range(5)]
    lines += ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in rows]
    lines.append("")
    paper_task = r["paper"]["task"] or r["task"]
    for c, st in r["success_pct"].items():
        paper = ("not the paper's" if st["paper_average"] is None else
                 f"paper {paper_task} {_paper_pm(st['paper'])}, average {st['paper_average']:.1f}")
        lines.append(f"success {c:11s} {_pm(st):>13s} %  pooled {_ci(st['pooled'])}  ({paper})")
    if r["comparisons"]:
        yes = [c for c in r["comparisons"] if c["resolved"]]
        no = [c for c in r["comparisons"] if not c["resolved"]]
        lines.append("resolved (McNemar p < 0.05): " + (", ".join(
            f"{c['a']} {'>' if c['diff_pct'] > 0 else '<'} {c['b']} ({c['diff_pct']:+.0f} points, p {_p(c['p_value'])})"
            for c in yes) or "none"))
        if no:
            lines.append("not resolved: " + ", ".join(f"{c['a']} vs {c['b']} ({c['diff_pct']:+.0f}, "
                                                       f"p {_p(c['p_value'])})" for c in no))
    for method, p in r["probes"].items():
        paper = (r["paper"]["ttc_r2"] or {}).get(method)
        lines.append(f"TTC R² {method:12s} {_pm(p['ttc_r2']['proximity_embedding'], 3):>13s}     "
                     f"(held-out demonstrations; paper {_paper_pm(paper, 3)}; untrained "
                     f"{_pm(p['ttc_r2']['untrained_encoder'], 3)}, raw {_pm(p['ttc_r2']['raw_proximity'], 3)})")
    return lines
