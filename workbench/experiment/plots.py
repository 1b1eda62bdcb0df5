"""The plots of a `workbench run`: success per condition and the probes, beside the paper's values."""

from __future__ import annotations

from pathlib import Path

from ..utils.fsio import atomic_savefig


def plot_results(out: Path, r: dict) -> list[Path]:
    """plots/success.png (success pooled over seeds with its Wilson 95 % interval, seeds as dots,
    the paper's value as a marker) and, with probes, plots/probes.png (TTC R², retrieval / chance, holdout R²)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    written = []

    def bars(ax, labels, stats, paper=None, ylabel="", chance=None, intervals=None):
        x = range(len(labels))
        means = [st["mean"] if st and st["mean"] is not None else 0.0 for st in stats]
        if intervals is not None:               # [lo, hi] around the pooled value
            heights = [st["pooled"]["pct"] for st in stats]
            errs = [[h - lo for h, (lo, _) in zip(heights, intervals)], [hi - h for h, (_, hi) in zip(heights, intervals)]]
            ax.bar(x, heights, yerr=errs, capsize=4, color="#4c78a8", label="ours, pooled (Wilson 95 %)")
        else:
            errs = [st["sd"] if st and st.get("sd") is not None else 0.0 for st in stats]
            ax.bar(x, means, yerr=errs, capsize=4, color="#4c78a8", label="ours (mean ± SD)")
        for i, st in enumerate(stats):
            if st:
                ax.scatter([i] * len(st["per_seed"]), st["per_seed"], color="black", s=12, zorder=3)
        if paper and any(p is not None for p in paper):
            ax.scatter([i for i, p in enumerate(paper) if p is not None], [p for p in paper if p is not None],
                       marker="D", color="#e45756", zorder=4, label="paper")
        if chance is not None:
            ax.axhline(chance, color="gray", lw=1, ls="--")
        ax.set_xticks(list(x), labels, rotation=20, ha="right")
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)

    s = r["success_pct"]
    conds = list(s)
    fig, ax = plt.subplots(figsize=(1.2 * len(conds) + 2.5, 3.6))
    bars(ax, [s[c]["label"] for c in conds], [s[c] for c in conds],
         [s[c]["paper"]["mean"] if s[c]["paper"] else None for c in conds], "success [%]",
         intervals=[s[c]["pooled"]["wilson95_pct"] for c in conds])
    ax.set_ylim(0, 100)
    ax.set_title(f"{r['task']}: success, {r['trials']} {r['eval_split']}-range rollouts per policy")
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(plots / "success.png", fig, dpi=100)
    plt.close(fig)
    written.append(plots / "success.png")

    probes = r["probes"]
    if probes:
        names = {"propra": "PROPRA", "image": "Image", "image-pair": "Image+pair"}
        first = next(iter(probes.values()))["ttc_r2"]
        paper = r["paper"]["ttc_r2"] or {}
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
        labels = [names[m] for m in probes] + ["No pretr.", "Raw"]
        stats = [probes[m]["ttc_r2"]["proximity_embedding"] for m in probes] + [first["untrained_encoder"],
                                                                               first["raw_proximity"]]
        bars(axes[0], labels, stats, [(paper.get(k) or (None,))[0] for k in list(probes) + ["untrained", "raw"]],
             "R²")
        axes[0].set_title("time to contact (Table III)")
        axes[0].legend(fontsize=8)
        bars(axes[1], [names[m] for m in probes] + ["untrained"],
             [probes[m]["retrieval_ratio"] for m in probes]
             + [next(iter(probes.values()))["retrieval_ratio_untrained"]],
             ylabel="Recall@1 / chance", chance=1.0)
        axes[1].set_title("cross-sensor retrieval")
        held = [m for m in probes if probes[m]["holdout"]]
        if held:
            bars(axes[2], [names[m] for m in held], [probes[m]["holdout"]["r2_without_refit"] for m in held],
                 ylabel="R² without refit")
        else:
            axes[2].text(0.5, 0.5, "no rollout reached contact", ha="center", va="center", transform=axes[2].transAxes)
        axes[2].set_title("holdout: policy rollouts")
        fig.tight_layout()
        atomic_savefig(plots / "probes.png", fig, dpi=100)
        plt.close(fig)
        written.append(plots / "probes.png")
    return written

