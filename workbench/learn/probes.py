"""`workbench analyze`: what the frozen sensor embeddings know (paper V-D, VI).

- Time to contact: over the approach interval (the 60 control steps before t_c), ridge regression
  from an embedding to the remaining time (t_c - t) / 30 s, cross-validated by episode (5 folds),
  R² of the pooled out-of-fold predictions. References: the raw proximity values at t (6 counts,
  relative to the zero point as the encoders' input is) and the untrained encoder (the run's
  seeded initial weights); also the tactile embedding.
- Cross-sensor retrieval: during contact in held-out episodes, every 5th step (neighbouring steps
  are near-identical, so a hit on the step beside is no retrieval), for each tactile embedding, is
  the most similar proximity embedding among all queries' the one of the same step? Recall@1 and
  its chance level 1/N (N queries), their ratio, and the hits behind it.
- Holdout: a regressor fitted on the demonstrations, applied without refitting to other
  recordings (policy executions); every episode's counts are relative to its own zero point
  (`samples.sensor_histories`), which aligns their initial resting proximity to the
  demonstrations'. The refit R² on those recordings is reported beside it.

Held out means the encoders never trained on the episodes: `--data` should be demonstrations
collected on other seeds (`workbench run` collects them in the probe seed range, `tasks.seeds`).
On the run's own data the time-to-contact R² is in-sample, and the result says so.

Ridge features are centred, not scaled; the penalty is fixed (1.0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data.dataset import Dataset, load_dataset
from ..sim.phases import APPROACH_STEPS, CONTACT
from ..utils.errors import WorkbenchError
from ..utils.fsio import NUMBER, atomic_write_json
from .pretrain import CHANNELS, Encoders, dataset_task, load_encoders

RIDGE_ALPHA = 1.0
RETRIEVAL_STRIDE = 5        # control steps between retrieval queries (1/6 s)


@dataclass
class Approach:
    """Approach-interval samples of a dataset: encoder inputs, raw proximity, time to contact."""
    proximity: np.ndarray        # [N, L, 6] the run's encoder input (relative to the zero point)
    tactile: np.ndarray          # [N, L, 3]
    raw: np.ndarray              # [N, 6] proximity at t, in the same units
    ttc: np.ndarray              # [N] seconds to contact
    episode: np.ndarray          # [N]


# What `analyze --out` writes and `workbench run` reads back.
STAT = (int, float, type(None))
RETRIEVAL = {"recall_at_1": STAT, "chance": STAT, "ratio": STAT, "queries": int, "hits": int}
HOLDOUT_FIELDS = {"data": str, "episodes": int, "r2_without_refit": NUMBER, "r2_refit": NUMBER}
ANALYZE_FIELDS = {"task": (str, type(None)), "method": str, "notes": [str], "episodes_seen_by_encoder": int,
                  "ttc_r2": {"proximity_embedding": NUMBER, "tactile_embedding": NUMBER, "raw_proximity": NUMBER,
                             "untrained_encoder": NUMBER},
                  "retrieval": {**RETRIEVAL, "untrained": RETRIEVAL}, "?holdout": (type(None), HOLDOUT_FIELDS)}

def approach_samples(enc: Encoders, ds: Dataset) -> Approach:
    prox, tac, ttc, ep_idx = [], [], [], []
    for e, ep in enumerate(ds.episodes):
        tc = ep.contact_onset
        if tc is None or tc < 2:
            continue
        steps = np.arange(max(0, tc - APPROACH_STEPS), tc)
        prox.append(enc.histories(ep, "proximity")[steps])
        tac.append(enc.histories(ep, "tactile")[steps])
        ttc.append((tc - steps) / ep.record.get("rates", {}).get("control_hz", 30))
        ep_idx.append(np.full(len(steps), e))
    if not prox:
        raise WorkbenchError(f"{ds.root}: no episode has a contact onset; nothing to probe")
    prox = np.concatenate(prox)
    return Approach(prox, np.concatenate(tac), prox[:, -1], np.concatenate(ttc), np.concatenate(ep_idx))


class Ridge:
    """Least squares with an L2 penalty and an intercept, on centred but unscaled features (as
    scikit-learn's Ridge): embedding dimensions that barely vary, such as the tactile
    embedding's before contact, then carry little weight instead of amplified noise."""

    def __init__(self, alpha: float = RIDGE_ALPHA):
        self.alpha = alpha

    def fit(self, x: np.ndarray, y: np.ndarray) -> "Ridge":
        x = x.astype(np.float64)
        self.mu, self.y0 = x.mean(0), y.mean()
        z = x - self.mu
        self.w = np.linalg.solve(z.T @ z + self.alpha * np.eye(z.shape[1]), z.T @ (y - self.y0))
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        return (x.astype(np.float64) - self.mu) @ self.w + self.y0


def r2(y: np.ndarray, pred: np.ndarray) -> float:
    return float(1.0 - np.sum((y - pred) ** 2) / max(np.sum((y - y.mean()) ** 2), 1e-12))


def cv_r2(x: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: int = 5, seed: int = 0) -> float:
    """R² of out-of-fold predictions, folds made of whole episodes."""
    uniq = np.random.default_rng(seed).permutation(np.unique(groups))
    k = min(folds, len(uniq))
    if k < 2:
        raise WorkbenchError("time-to-contact probe needs at least 2 episodes with a contact onset")
    pred = np.zeros_like(y)
    for f in range(k):
        test = np.isin(groups, uniq[f::k])
        pred[test] = Ridge().fit(x[~test], y[~test]).predict(x[test])
    return r2(y, pred)


def retrieval(enc: Encoders, ds: Dataset, episodes: list[int], stride: int = RETRIEVAL_STRIDE) -> dict:
    """Recall@1 of the same-step proximity embedding from the tactile one, at every `stride`-th
    contact step."""
    tac, prox = [], []
    for e in episodes:
        ep = ds.episodes[e]
        steps = np.flatnonzero(ep.phases == CONTACT)[::stride]
        tac.append(enc.histories(ep, "tactile")[steps])
        prox.append(enc.histories(ep, "proximity")[steps])
    tac, prox = np.concatenate(tac), np.concatenate(prox)
    n = len(tac)
    if n < 2:
        return {"recall_at_1": None, "chance": None, "ratio": None, "queries": n, "hits": 0}
    sim = enc.encode("tactile", tac) @ enc.encode("proximity", prox).T
    hits = int(np.sum(np.argmax(sim, 1) == np.arange(n)))
    return {"recall_at_1": hits / n, "chance": 1.0 / n, "ratio": float(hits), "queries": n, "hits": hits}


def analyze(encoders: Path, data: Path, holdout: Path | None = None, out: Path | None = None) -> dict:
    enc = load_encoders(encoders)
    untrained = enc.untrained()
    ds = load_dataset(data, images=False, expect_channels=CHANNELS)
    app = approach_samples(enc, ds)
    feats = {
        "embedding": enc.encode("proximity", app.proximity),
        "tactile_embedding": enc.encode("tactile", app.tactile),
        "raw": app.raw,
        "untrained": untrained.encode("proximity", app.proximity),
    }
    ttc = {name: cv_r2(x, app.ttc, app.episode) for name, x in feats.items()}
    # Held-out episodes: all of --data, or on the run's own data only its validation episodes.
    # Data identity is by resolved path, so it does not depend on the working directory.
    names = [ep.name for ep in ds.episodes]
    same_data = Path(enc.meta.get("data", "")).resolve() == Path(data).resolve()
    seen = [n for n in names if same_data and n in set(enc.meta.get("train_episodes", []))]
    held = [i for i, n in enumerate(names) if n not in seen] or list(range(len(names)))
    task, run_task = dataset_task(ds), enc.meta.get("task")
    notes = []
    if run_task is not None and run_task != task:
        notes.append(f"the encoders were pretrained on {run_task} data and are probed on {task} data")
    if seen:
        notes.append(f"{len(seen)} of the {len(names)} episodes of --data trained the encoders: the time-to-contact "
                     f"R² is in-sample and retrieval uses the other {len(held)}; probe held-out demonstrations "
                     "(other seeds) for held-out figures")
    result = {
        "task": task, "method": enc.meta["method"], "encoders": str(encoders), "encoders_task": run_task,
        "data": str(Path(data).resolve()), "same_data": same_data, "notes": notes,
        "episodes": len(ds.episodes), "episodes_seen_by_encoder": len(seen), "approach_samples": int(len(app.ttc)),
        "ttc_r2": {"proximity_embedding": ttc["embedding"], "tactile_embedding": ttc["tactile_embedding"],
                   "raw_proximity": ttc["raw"], "untrained_encoder": ttc["untrained"]},
        "retrieval": {"episodes": [names[i] for i in held], "stride": RETRIEVAL_STRIDE, **retrieval(enc, ds, held),
                      "untrained": retrieval(untrained, ds, held)},
    }
    if holdout is not None:
        result["holdout"] = _holdout(enc, app, feats["embedding"], Path(holdout), ds, notes)
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(Path(out), result)
    return result


def _holdout(enc: Encoders, demo_app: Approach, demo_emb: np.ndarray, holdout: Path, demos: Dataset,
             notes: list[str]) -> dict:
    """The demonstration-fitted regressor on other recordings. Unlike things are refused (another
    task) or noted (not policy executions, other image sizes, which the probe does not read)."""
    hds = load_dataset(holdout, images=False, expect_channels=CHANNELS)
    if not enc.config.relative:
        raise WorkbenchError(f"--holdout needs encoders trained on zero-pointed counts; {enc.run} was not")
    task, demo_task = dataset_task(hds), dataset_task(demos)
    if task != demo_task:
        raise WorkbenchError(f"--holdout {holdout} holds {task} episodes, --data {demos.root} {demo_task} ones; the "
                             "holdout probe applies a regressor to recordings of the same task")
    devices = sorted({str(ep.record.get("device")) for ep in hds.episodes})
    kind = "policy executions" if devices == ["policy"] else f"recordings by {', '.join(devices)}"
    if devices != ["policy"]:
        notes.append(f"--holdout {holdout} holds {kind}, not (only) policy executions")
    # recordings without cameras (`workbench run`'s probe data) differ in nothing worth a note
    sizes = sorted({str(ep.image_sizes) for ep in [*hds.episodes, *demos.episodes] if ep.image_sizes})
    if len(sizes) > 1:
        notes.append(f"--holdout {holdout} and --data differ in image size ({' vs '.join(sizes)}); the probe reads "
                     "the fingertip streams only")
    app = approach_samples(enc, hds)
    emb = enc.encode("proximity", app.proximity)
    fitted = Ridge().fit(demo_emb, demo_app.ttc)
    return {"data": str(holdout), "kind": kind, "episodes": len(hds.episodes), "approach_samples": int(len(app.ttc)),
            "r2_without_refit": r2(app.ttc, fitted.predict(emb)),
            "r2_refit": cv_r2(emb, app.ttc, app.episode)}


def format_rows(result: dict) -> str:
    """Table III row (TTC R²) and the retrieval figure's value for one run."""
    t, r = result["ttc_r2"], result["retrieval"]
    fmt = lambda v: "   -  " if v is None else f"{v:6.3f}"   # noqa: E731
    lines = [f"note: {n}" for n in result.get("notes", [])] + [
        "Time to contact before contact, R² (Table III)",
        f"{'task':12s} {'method':11s} {'proximity':>9s} {'tactile':>8s} {'untrained':>9s} {'raw':>7s}",
        f"{str(result['task']):12s} {result['method']:11s} {fmt(t['proximity_embedding']):>9s} "
        f"{fmt(t['tactile_embedding']):>8s} {fmt(t['untrained_encoder']):>9s} {fmt(t['raw_proximity']):>7s}",
        "",
        "Cross-sensor retrieval during contact, Recall@1 / chance (retrieval figure)",
        f"{'method':11s} {'ratio':>7s} {'untrained':>9s} {'hits':>5s} {'queries':>8s}",
        f"{result['method']:11s} {fmt(r['ratio']):>7s} {fmt(r['untrained']['ratio']):>9s} {r['hits']:5d} "
        f"{r['queries']:8d}  (every {r.get('stride', 1)}th contact step of {len(r['episodes'])} held-out episodes, "
        f"chance {fmt(r['chance'])})",
    ]
    if "holdout" in result:
        h = result["holdout"]
        lines += ["", f"Holdout ({h.get('kind', 'policy executions')}), TTC R²",
                  f"without refit {fmt(h['r2_without_refit'])}   refit {fmt(h['r2_refit'])}   "
                  f"({h['episodes']} episodes)"]
    return "\n".join(lines)
