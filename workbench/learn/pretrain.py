"""`workbench pretrain`: PROPRA and the paper's baselines in one training loop.

    method       anchor                              sampling                      extra term
    propra       MLP(q_t, a_t .. a_{t+45})           4x weights + 25 % hard neg.   none
                 (--anchor relative: q_t withheld, arm targets relative to a_t's)
    image        ResNet-18-GN image embedding at t   uniform                       none
    image-pair   ResNet-18-GN image embedding at t   uniform                       tactile-proximity, cw = 1
    none         -                                   -                             (random weights saved)

Output folder: encoders.safetensors (best validation loss), config.json, normalizer.json,
curve.json and curve.png; optionally a Rerun recording of losses and embeddings.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .. import __version__
from ..data.dataset import Episode, load_dataset
from ..utils.config import from_dict
from ..utils.errors import WorkbenchError
from ..utils.fsio import atomic_save_safetensors, atomic_savefig, atomic_write_json, read_json, read_safetensors
from ..utils.runs import RunFolder, require_run
from .contrastive import BatchSampler, Objective, propra_weights
from .distributed import Ranks, autocast_for, gather, hold_interrupts, launched, machine, peers_watched, wrap
from .encoders import AnchorEncoder, ImageEncoder, SensorEncoder, SensorEncoderConfig, read_resnet18_weights
from .samples import ANCHORS, MODALITIES, Normalizer, Samples, build_samples, sensor_histories, split_episodes

METHODS = ("propra", "image", "image-pair", "none")
IMAGE_METHODS = ("image", "image-pair")
CHANNELS = {"tactile": 3, "proximity": 6}
RUN_FILES = ("config.json", "normalizer.json", "encoders.safetensors")      # what a usable run holds


@dataclass
class PretrainConfig:
    epochs: int = 1000
    batch: int = 512
    lr: float = 1e-4
    weight_decay: float = 1e-6
    d_model: int = 128
    layers: int = 4
    heads: int = 4
    ff: int = 512
    dropout: float = 0.1                  # PyTorch's Transformer default; the paper does not say
    embed: int = 512
    history: int = 50                     # L
    relative: bool = True                 # sensor counts relative to each episode's zero point
    anchor: str = "absolute"              # h_t as the paper's, or "relative" (samples.anchor_vector)
    stride: int = 5                       # a pretraining sample every 5th control step
    horizon: int = 10                     # H
    action_stride: int = 5                # the chunk's actions are 5 control steps apart (1.67 s)
    val_fraction: float = 0.04
    temperature: float = 0.07
    hard_fraction: float = 0.25
    weight_factor: float = 4.0
    image_size: int = 224
    cameras: tuple[str, ...] = ("hand", "front")

    def __post_init__(self):
        for name in ("epochs", "batch", "history", "stride", "horizon", "action_stride"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.anchor not in ANCHORS:
            raise ValueError(f"anchor must be one of {', '.join(ANCHORS)}, got {self.anchor!r}")

    def sensor_encoder(self, modality: str) -> SensorEncoderConfig:
        return SensorEncoderConfig(CHANNELS[modality], self.d_model, self.layers, self.heads, self.ff, self.dropout,
                                   self.embed)


PRESETS = {
    "paper": PretrainConfig(),
    # Sized for a 2-core CPU (README lists the deviations). Every method gets the same epochs: 10
    # covers the best validation epoch PROPRA reached within 20 on all four tasks (4-8).
    "quick": PretrainConfig(epochs=10, batch=256, d_model=64, layers=2, ff=128, image_size=64),
}


def build_models(cfg: PretrainConfig, method: str, anchor_dim: int, seed: int) -> dict[str, torch.nn.Module]:
    """Fresh encoders with seed-determined weights (the 'untrained encoder' reference uses the same)."""
    torch.manual_seed(seed)
    models: dict[str, torch.nn.Module] = {m: SensorEncoder(cfg.sensor_encoder(m)) for m in MODALITIES}
    if method == "propra":
        models["anchor"] = AnchorEncoder(anchor_dim, embed=cfg.embed)
    elif method in IMAGE_METHODS:
        models["image"] = ImageEncoder(cfg.embed)
    return models


def _state_dict(models: dict, objective: Objective) -> dict[str, torch.Tensor]:
    out = {f"{name}.{k}": v.detach().cpu().clone().contiguous() for name, m in models.items()
           for k, v in m.state_dict().items()}
    out["objective.log_tau"] = objective.log_tau.detach().cpu().clone().reshape(1)
    return out


class Batcher:
    """Turns sample indices into model inputs (normalised arrays as tensors on `device`)."""

    def __init__(self, samples: Samples, norm: Normalizer, method: str, cameras: tuple[str, ...],
                 device: torch.device = torch.device("cpu")):
        self.samples, self.method, self.cameras, self.device = samples, method, cameras, device
        self.sensors = {m: norm(m, samples.sensors[m]) for m in MODALITIES}
        self.anchor = norm("anchor", samples.anchor)

    def __call__(self, idx: np.ndarray) -> dict:
        put = lambda a: torch.from_numpy(a).to(self.device, non_blocking=True)   # noqa: E731 - on CPU: itself
        batch = {m: put(self.sensors[m][idx]) for m in MODALITIES}
        if self.method == "propra":
            batch["anchor"] = put(self.anchor[idx])
        elif self.method in IMAGE_METHODS:
            batch["images"] = {c: put(v) for c, v in self.samples.gather_images(idx, self.cameras).items()}
        return batch


def embed(models: dict, batch: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    sensors = {m: models[m](batch[m]) for m in MODALITIES}
    if "anchor" in batch:
        anchor = models["anchor"](batch["anchor"])
    else:   # one image encoder shared by the cameras; the anchor is the mean of their embeddings
        anchor = torch.stack([models["image"](im) for im in batch["images"].values()]).mean(0)
    return anchor, sensors


class ContrastiveLoss(torch.nn.Module):
    """The pretraining loss over the global batch as a module's forward, which DDP wraps: each
    rank embeds its rows, and the objective sees every rank's embeddings (`distributed.gather`),
    so every rank computes the loss one process would."""

    def __init__(self, models: dict, objective: Objective, ranks: Ranks):
        super().__init__()
        self.models, self.objective, self.ranks = torch.nn.ModuleDict(models), objective, ranks

    def forward(self, batch: dict) -> torch.Tensor:
        anchor, sensors = embed(self.models, batch)
        anchor = gather(anchor, self.ranks)
        return self.objective(anchor, {m: gather(e, self.ranks) for m, e in sensors.items()})[0]


def train_step(models: dict, objective: Objective, opt: torch.optim.Optimizer, batch: dict,
               loss_fn: ContrastiveLoss | None = None, autocast=None) -> float:
    """One optimiser step on one batch (under torchrun: this rank's rows, `loss_fn` the
    DDP-wrapped loss), under `autocast` (bf16 on CUDA); returns the loss."""
    with autocast if autocast is not None else contextlib.nullcontext():
        loss = loss_fn(batch) if loss_fn is not None else objective(*embed(models, batch))[0]
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return float(loss.detach())


def pretrain(data: Path, method: str, out: Path, preset: str = "quick", seed: int = 0,
             image_weights: Path | None = None, rerun: bool = False, rerun_save: Path | None = None,
             progress: bool = True, overrides: dict | None = None, overwrite: bool = False,
             device: str | None = None) -> dict:
    """Pretrain into the run folder `out` (refused if it holds another run, unless `overwrite`),
    on `device` (auto: CUDA with bf16 autocast when present, else CPU).
    Ctrl-C during training keeps the best checkpoint so far and returns with `interrupted` set
    (`checkpoint` says whether one was reached); the folder's run.json records which."""
    if method not in METHODS:
        raise WorkbenchError(f"--method {method!r} unknown; expected one of: {', '.join(METHODS)}")
    if preset not in PRESETS:
        raise WorkbenchError(f"--preset {preset!r} unknown; expected one of: {', '.join(PRESETS)}")
    uses_images = method in IMAGE_METHODS
    if image_weights is not None and not uses_images:
        raise WorkbenchError(f"--image-weights applies to the image-anchored methods ({', '.join(IMAGE_METHODS)}); "
                             f"--method {method} has no image encoder")
    try:
        cfg = dataclasses.replace(PRESETS[preset], **(overrides or {}))
    except ValueError as e:
        raise WorkbenchError(str(e)) from None
    if cfg.anchor != "absolute" and method != "propra":
        raise WorkbenchError(f"--anchor {cfg.anchor} applies to --method propra; the {method} method has no "
                             "proprioception anchor")
    image_state = read_resnet18_weights(image_weights) if image_weights is not None else None
    out = Path(out)
    ranks = launched()                  # torchrun's processes, or this one alone
    dev = ranks.device(device)
    autocast = autocast_for(dev)
    run = RunFolder(out, "pretrain", overwrite=overwrite,       # refused now, before any work
                    info={"distributed": ranks.describe(), "machine": machine(dev)})
    ds = load_dataset(data, images=uses_images, image_size=cfg.image_size if uses_images else None,
                      expect_channels=CHANNELS)
    if uses_images:
        for ep in ds.episodes:
            missing = [c for c in cfg.cameras if c not in ep.images]
            if missing:
                raise WorkbenchError(f"{data}/{ep.name}: no {missing[0]} camera images; method {method} needs "
                                     f"{', '.join(cfg.cameras)}")
    samples = build_samples(ds, cfg.history, cfg.stride, cfg.horizon, cfg.action_stride, cfg.relative,
                            anchor=cfg.anchor)
    train_eps, val_eps = split_episodes(len(ds), cfg.val_fraction, seed)
    train = np.flatnonzero(np.isin(samples.episode, train_eps))
    val = np.flatnonzero(np.isin(samples.episode, val_eps))
    norm = Normalizer.fit(samples, train)
    if method != "none":                 # the batch BatchSampler will draw
        ranks.check_batch(min(cfg.batch, len(train)), f"pretrain --preset {preset}")
    batcher = Batcher(samples, norm, method, cfg.cameras, dev)
    models = build_models(cfg, method, samples.anchor.shape[1], seed)
    objective = Objective(cfg.temperature, pair_weight=1.0 if method == "image-pair" else 0.0).to(dev)
    image_init = "none"
    if uses_images:
        image_init = "random initialisation (no --image-weights given)"
        if image_weights is not None:
            n = models["image"].backbone.load_pretrained(image_state, str(image_weights))
            image_init = f"ImageNet weights from {image_weights} ({n} tensors)"
    for m in models.values():
        m.to(dev)
    meta = {
        "method": method, "preset": preset, "seed": seed, "software": f"workbench {__version__}",
        # The data's identity is its resolved path (not the path as typed) and its task.
        "data": str(Path(data).resolve()), "task": dataset_task(ds),
        "config": dataclasses.asdict(cfg), "anchor_dim": int(samples.anchor.shape[1]), "channels": CHANNELS,
        "train_episodes": [samples.names[i] for i in train_eps], "val_episodes": [samples.names[i] for i in val_eps],
        "samples": {"train": int(len(train)), "val": int(len(val))}, "image_encoder": image_init,
        "distributed": ranks.describe(), "device": dev.type,
    }

    def save_checkpoint(extra: dict) -> None:
        if ranks.main:
            atomic_save_safetensors(out / "encoders.safetensors", _state_dict(models, objective))
            atomic_write_json(out / "config.json", {**meta, **extra})
        ranks.barrier()

    # Fixed validation batches; InfoNCE is measured at the training batch size where possible.
    val_bs = min(cfg.batch, len(val))
    val_batches = [val[k:k + val_bs] for k in range(0, len(val) - val_bs + 1, val_bs)]

    def validate() -> float:
        for m in models.values():
            m.eval()
        with torch.no_grad(), autocast:
            losses = [float(objective(*embed(models, batcher(idx)))[0]) for idx in val_batches]
        for m in models.values():
            m.train()
        return float(np.mean(losses))

    ranks.barrier()                      # every rank has checked the folder before rank 0 takes it
    with ranks.folder(run):
        if ranks.main:
            atomic_write_json(out / "normalizer.json", norm.to_json())
        if method == "none":          # untrained encoders for transfer: nothing to align against
            save_checkpoint({"best_epoch": 0, "best_val_loss": None})
            ranks.folder(run).finish()
            ranks.barrier()
            return {"method": method, "epochs": 0, "best_epoch": 0, "best_val_loss": None, "interrupted": False,
                    "checkpoint": True, "out": str(out)}
        from ..data.rerun_log import training_recording
        logger = training_recording(rerun, rerun_save, "workbench-pretrain") if ranks.main else None
        curve = [{"epoch": 0, "train_loss": None, "val_loss": validate(), "temperature": float(objective.tau.detach())}]
        summary = {"method": method, "initial_val_loss": curve[0]["val_loss"],
                   "log_val_batch": float(np.log(val_bs)), "image_encoder": image_init}

        rng = np.random.default_rng(seed)
        weights = None
        if method == "propra":
            tac, prox = samples.sensors["tactile"][train, -1], samples.sensors["proximity"][train, -1]
            weights = propra_weights(tac, samples.resting["tactile"][train], prox, samples.episode[train],
                                     cfg.weight_factor)
        sampler = BatchSampler(samples.episode[train], samples.step[train], cfg.batch, rng, weights,
                               cfg.hard_fraction if method == "propra" else 0.0)
        rows = ranks.rows(sampler.batch)[0]
        loss_fn = wrap(ContrastiveLoss(models, objective, ranks), ranks) if ranks.distributed else None
        ranks.seed_dropout(seed)
        params = [p for m in models.values() for p in m.parameters()] + list(objective.parameters())
        opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
        epochs = cfg.epochs
        best, best_epoch, interrupted, stopped = None, 0, False, None
        load_s = step_s = 0.0
        from tqdm import tqdm
        bar = tqdm(range(1, epochs + 1), desc=f"pretrain {method}", unit="epoch",
                   disable=not (progress and ranks.main), dynamic_ncols=True)
        try:
            with peers_watched():
                for epoch in bar:
                    losses = []
                    for idx in sampler:
                        t0 = time.perf_counter()
                        batch = batcher(train[idx[rows]])
                        t1 = time.perf_counter()
                        losses.append(train_step(models, objective, opt, batch, loss_fn, autocast))
                        t2 = time.perf_counter()
                        load_s += t1 - t0
                        step_s += t2 - t0
                    v = validate()
                    curve.append({"epoch": epoch, "train_loss": float(np.mean(losses)), "val_loss": v,
                                  "temperature": float(objective.tau.detach())})
                    if best is None or v < best:
                        best, best_epoch = v, epoch
                        save_checkpoint({"best_epoch": best_epoch, "best_val_loss": best})
                    bar.set_postfix(train=f"{curve[-1]['train_loss']:.3f}", val=f"{v:.3f}",
                                    tau=f"{float(objective.tau.detach()):.3f}")
                    if logger is not None:
                        logger.set_time("epoch", sequence=epoch)
                        import rerun as rr
                        logger.log("pretrain/loss/train", rr.Scalars(curve[-1]["train_loss"]))
                        logger.log("pretrain/loss/val", rr.Scalars(v))
                        logger.log("pretrain/temperature", rr.Scalars(float(objective.tau.detach())))
        except KeyboardInterrupt as e:
            interrupted = True           # the best checkpoint so far (if any) is on disk
            stopped = str(e) or None     # why, where another rank stopped the job (distributed.PeerStopped)
            release = hold_interrupts()  # until the summary says what is kept
        finally:
            bar.close()
        meta_extra = {"best_epoch": best_epoch, "best_val_loss": best, "interrupted": interrupted,
                      "epochs_done": len(curve) - 1, "load_share": load_s / max(step_s, 1e-9)}
        if ranks.main:
            _write_curve(out, curve)
            atomic_write_json(out / "config.json", {**meta, **meta_extra})
        ranks.folder(run).finish("interrupted" if interrupted else "complete")
    if not interrupted:
        ranks.barrier()                  # the folder is complete and unlocked before any rank reads it
    else:
        release()
        if not ranks.main:
            raise KeyboardInterrupt      # without a word: rank 0 says what is kept
    if logger is not None:
        if best_epoch:
            _log_embeddings(logger, out, samples, val_eps, method)
        logger.flush()
    return {**summary, "best_val_loss": best, "best_epoch": best_epoch, "epochs": len(curve) - 1,
            "interrupted": interrupted, "stopped": stopped, "checkpoint": best_epoch > 0,
            "load_share": meta_extra["load_share"], "out": str(out)}


def dataset_task(ds) -> str | list[str] | None:
    """The task of a dataset's episodes (a sorted list if they mix tasks)."""
    tasks = sorted({str(ep.record.get("task")) for ep in ds.episodes})
    return tasks[0] if len(tasks) == 1 else tasks


def _write_curve(out: Path, curve: list[dict]) -> None:
    atomic_write_json(out / "curve.json", curve)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ep = [c["epoch"] for c in curve]
    ax.plot(ep[1:], [c["train_loss"] for c in curve[1:]], label="train")
    ax.plot(ep, [c["val_loss"] for c in curve], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("InfoNCE")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    atomic_savefig(out / "curve.png", fig, dpi=100)
    plt.close(fig)


# --- loading ---------------------------------------------------------------------------------

@dataclass
class Encoders:
    """A pretraining run loaded back: its config, normaliser and the two sensor encoders."""
    run: Path
    meta: dict
    config: PretrainConfig
    normalizer: Normalizer
    sensors: dict[str, SensorEncoder]

    def histories(self, ep: Episode, modality: str) -> np.ndarray:
        """[T, L, C] this run's encoder input for every step of an episode."""
        return sensor_histories(ep, modality, self.config.history, self.config.relative)

    def encode(self, modality: str, histories: np.ndarray, batch: int = 1024) -> np.ndarray:
        """[N, L, C] histories (as `histories` gives them) -> [N, embed] L2-normalised embeddings."""
        enc = self.sensors[modality].eval()
        x = self.normalizer(modality, histories)
        out = []
        with torch.no_grad():
            for k in range(0, len(x), batch):
                out.append(torch.nn.functional.normalize(enc(torch.from_numpy(x[k:k + batch])), dim=-1).numpy())
        return np.concatenate(out) if out else np.zeros((0, self.config.embed), np.float32)

    def untrained(self) -> "Encoders":
        """The same architecture with the run's initial (seeded, random) weights."""
        fresh = build_models(self.config, "none", self.meta["anchor_dim"], self.meta["seed"])
        return Encoders(self.run, self.meta, self.config, self.normalizer, {m: fresh[m] for m in MODALITIES})


def load_encoders(run: Path) -> Encoders:
    """A finished (or interrupted, with a checkpoint) pretraining run; anything else, or a damaged
    file in it, is a WorkbenchError naming the run or the file."""
    run = Path(run)
    require_run(run, "pretrain", RUN_FILES, flag="--encoders")
    meta = read_json(run / "config.json", {"method": str, "seed": int, "config": dict, "anchor_dim": int})
    fields = {f.name for f in dataclasses.fields(PretrainConfig)}
    cfg = from_dict(PretrainConfig, {k: v for k, v in meta["config"].items() if k in fields},
                    str(run / "config.json"), "config")
    try:
        normalizer = Normalizer.from_json(read_json(run / "normalizer.json", {"mean": dict, "std": dict}))
    except (TypeError, ValueError, AttributeError, KeyError) as e:
        raise WorkbenchError(f"{run / 'normalizer.json'}: damaged, unexpected content ({e})") from None
    path = run / "encoders.safetensors"
    state = read_safetensors(path)
    sensors = {}
    for m in MODALITIES:
        enc = SensorEncoder(cfg.sensor_encoder(m))
        own = {k[len(m) + 1:]: v for k, v in state.items() if k.startswith(m + ".")}
        expected = enc.state_dict()
        wrong = sorted(k for k in expected.keys() | own.keys()
                       if k not in own or k not in expected or own[k].shape != expected[k].shape)
        if wrong:
            raise WorkbenchError(f"{path}: the {m} encoder's weights do not fit config.json "
                                 f"({len(wrong)} tensors missing, extra or of another shape, e.g. {m}.{wrong[0]})")
        enc.load_state_dict(own)
        sensors[m] = enc
    return Encoders(run, meta, cfg, normalizer, sensors)


def _log_embeddings(rec, out: Path, samples: Samples, val_eps: np.ndarray, method: str) -> None:
    """Validation episodes' embeddings, projected to 2-D (PCA), along the episode timeline."""
    import rerun as rr
    enc = load_encoders(out)
    for m in MODALITIES:
        idx = np.flatnonzero(np.isin(samples.episode, val_eps))
        emb = enc.encode(m, samples.sensors[m][idx])
        centred = emb - emb.mean(0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        proj = centred @ vt[:2].T
        for k, i in enumerate(idx):
            rec.set_time("episode_index", sequence=int(samples.episode[i]))
            rec.set_time("frame_index", sequence=int(samples.step[i]))
            rec.log(f"embeddings/{m}/pca", rr.Scalars(proj[k]))
