"""One recorded episode as a picture: what each camera delivered 1 s before contact and at
contact, above the fingertips' tactile and proximity traces (`workbench replay --png`).

It shows what the cameras miss: near contact the hand camera's view is filled by the object and
the fingers, the front camera's frame is late (a realistic cell's latency), while the fingertips
register the approach (proximity) and the contact (tactile) at 100 Hz.
"""

from __future__ import annotations

from pathlib import Path


from ..utils.errors import WorkbenchError
from .dataset import Episode


def episode_figure(ep: Episode, out: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not ep.images:
        raise WorkbenchError(f"{ep.path}: the bag holds no camera images (recorded with --no-cameras)")
    hz = ep.record.get("rates", {}).get("control_hz", 30)
    onset = ep.contact_onset
    at = onset if onset is not None else ep.length // 2
    shown = [max(at - hz, 0), at]
    cams = list(ep.images)
    fig = plt.figure(figsize=(2.4 * len(shown) * len(cams), 6.4))
    grid = fig.add_gridspec(3, len(shown) * len(cams), height_ratios=[1.3, 1, 1])
    for i, t in enumerate(shown):
        for j, cam in enumerate(cams):
            ax = fig.add_subplot(grid[0, i * len(cams) + j])
            ax.imshow(ep.images[cam][t])
            when = "contact" if t == at and onset is not None else f"{(t - at) / hz:+.1f} s"
            ax.set_title(f"{cam}, step {t} ({when})", fontsize=8)
            ax.axis("off")
    start = ep.step_ns[0]
    for row, modality in enumerate(("tactile", "proximity"), start=1):
        ax = fig.add_subplot(grid[row, :])
        times, counts = ep.sensors[modality]
        rest = ep.resting(modality)
        rel = counts.astype(float) - (0.0 if rest is None else rest)
        ax.plot((times - start) / 1e9, rel, lw=0.8)
        for t in shown:
            ax.axvline((ep.step_ns[t] - start) / 1e9, color="k", ls=":" if t != at else "-", lw=0.8)
        ax.set_ylabel(f"{modality}\n(counts - rest)", fontsize=8)
        ax.tick_params(labelsize=7)
    ax.set_xlabel("time (s)", fontsize=8)
    variant = ep.record.get("variant")
    title = f"{ep.record.get('task')} seed {ep.record.get('seed')}, {ep.record.get('device')}, " \
            f"success {ep.record.get('success')}"
    if variant:
        title += f", camera latency {variant['cell'].get('camera_latency_steps')} steps"
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
