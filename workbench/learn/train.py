"""`workbench train`: a diffusion policy from a dataset of episode bags.

    dataset ─► PolicyData (every control step: images, q_t, L-sample sensor histories, the
               16-action chunk a_t..a_{t+15}, the last action repeated past the episode's end)
            ─► DiffusionPolicy (sensor encoders from a pretraining run, or random) ─► RUN/

One code path for every condition of the paper; a condition is a config:

    --obs vision                          cameras + q_t                      "vision only"
    --obs vision+sensors --no-encoders    + fingertip tokens, random g_m     "no pretraining"
    --obs vision+sensors --encoders RUN   + the run's g_m and normaliser     PROPRA / image / image-pair
    --obs vision+oracle                   q_t + the true object poses        the oracle (an upper bound)

RUN/ holds weights-only checkpoints (policy.safetensors raw, policy_ema.safetensors for
evaluation), train_state.pt (optimiser, LR schedule, EMA step; loaded with weights_only=True),
config.json (everything needed to rebuild the policy), curve.json and curve.png.

Determinism and resumption: every epoch's sample order, diffusion noise, augmentation and
dropout draw from streams seeded by (seed, epoch), and a checkpoint is written after every
epoch, so `--resume` continues from the last one and ends where an uninterrupted run would.
Under torchrun the same loop runs data-parallel (`distributed`): each rank takes its share of
every global batch, DDP averages the gradients, and rank 0 writes the run folder.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .. import __version__
from ..data.bag import bag_image_format
from ..data.dataset import Dataset, load_dataset
from ..data.state import STATE_DIM, STATE_REPRESENTATION, policy_state
from ..utils.config import from_dict
from ..utils.errors import WorkbenchError
from ..utils.fsio import (atomic_save_safetensors, atomic_savefig, atomic_write, atomic_write_json, check_fields,
                          read_json, read_safetensors)
from ..utils.memory import peak_rss_mib
from ..utils.runs import RunFolder, require_run
from .distributed import Ranks, autocast_for, hold_interrupts, launched, machine, peers_watched, wrap
from .encoders import SensorEncoderConfig
from .policy import (EMA, PRESETS, DiffusionPolicy, PolicyConfig, PolicyShapes, config_from_json, config_to_json,
                     random_shift)
from .pretrain import CHANNELS, build_models, dataset_task, load_encoders
from .pretrain import PRESETS as PRETRAIN_PRESETS
from .samples import MODALITIES, sensor_histories
from .steps import PolicyLoss, epoch_streams, optimiser, train_epoch

RAW, EMA_WEIGHTS, STATE, CONFIG = "policy.safetensors", "policy_ema.safetensors", "train_state.pt", "config.json"
# config.json's fields that readers use (eval, --resume, `workbench run`), with their kinds.
POLICY_CONFIG_FIELDS = {"kind": str, "policy": dict, "shapes": dict, "task": (str, type(None)),
                        "episodes": [{"seed": (int, type(None))}], "render": {"image_size": int, "image_format": str},
                        "epochs_done": int, "obs": str, "data": str, "preset": str, "seed": int,
                        "?sensors": (type(None), {"?history": int, "?relative": bool, "?encoders": dict})}


@dataclass
class SensorInput:
    """How fingertip histories become encoder input: the same for training and rollouts."""
    history: int                                  # L
    relative: bool                                # counts relative to the episode's zero point
    encoders: dict[str, SensorEncoderConfig]
    channels: dict[str, int]                      # the channels the encoders were (pre)trained on
    weights: dict[str, dict[str, torch.Tensor]]   # initial encoder weights per modality
    mean: dict[str, np.ndarray] | None            # normaliser (None: fit on the dataset)
    std: dict[str, np.ndarray] | None
    source: dict                                  # what the config records about the encoders


def sensor_input(encoders: Path | None, preset: str, seed: int) -> SensorInput:
    """The pretraining run's encoders and normaliser, or seeded random encoders of the preset's size
    (the paper's 'no pretraining'). The anchor encoder is never transferred."""
    if encoders is None:
        pcfg = PRETRAIN_PRESETS[preset]
        fresh = build_models(pcfg, "none", 0, seed)
        return SensorInput(pcfg.history, pcfg.relative, {m: pcfg.sensor_encoder(m) for m in MODALITIES}, dict(CHANNELS),
                           {m: fresh[m].state_dict() for m in MODALITIES}, None, None,
                           {"run": None, "method": "none (random initialisation)", "preset": preset})
    enc = load_encoders(encoders)
    return SensorInput(enc.config.history, enc.config.relative, {m: enc.config.sensor_encoder(m) for m in MODALITIES},
                       {m: int(enc.meta.get("channels", CHANNELS)[m]) for m in MODALITIES},
                       {m: enc.sensors[m].state_dict() for m in MODALITIES},
                       {m: enc.normalizer.mean[m] for m in MODALITIES}, {m: enc.normalizer.std[m] for m in MODALITIES},
                       {"run": str(Path(encoders).resolve()), "method": enc.meta.get("method"),
                        "preset": enc.meta.get("preset"), "seed": enc.meta.get("seed"),
                        "data": enc.meta.get("data")})


@dataclass
class PolicyData:
    """Every control step of every episode, flattened; `chunks[i]` indexes a_t..a_{t+H-1}."""
    images: dict[str, np.ndarray]         # camera -> [N, S, S, 3] uint8
    state: np.ndarray                     # [N, 11] q_t with the 6-D rotation (data.state)
    joints: np.ndarray                    # [N, J] measured joint positions (relative actions' reference)
    sensors: dict[str, np.ndarray]        # modality -> [N, L, C] float32 (zero-point relative counts)
    action: np.ndarray                    # [N, A]
    chunks: np.ndarray                    # [N, H] int
    episode: np.ndarray                   # [N]

    def __len__(self) -> int:
        return len(self.state)

    @classmethod
    def build(cls, ds: Dataset, cfg: PolicyConfig, sensors: SensorInput | None) -> "PolicyData":
        images = {c: [] for c in cfg.cameras}
        state, joints, action, chunks, episode = [], [], [], [], []
        hist = {m: [] for m in (MODALITIES if sensors else ())}
        offset = 0
        for e, ep in enumerate(ds.episodes):
            for c in cfg.cameras:
                if c not in ep.images:
                    raise WorkbenchError(f"{ds.root}/{ep.name}: no {c} camera images; the policy needs "
                                         f"{', '.join(cfg.cameras)}")
                images[c].append(ep.images[c])
            state.append(policy_state(ep.state, ep.objects, cfg.uses_objects, f"{ds.root}/{ep.name}"))
            joints.append(ep.joints)
            action.append(ep.action)
            t = np.arange(ep.length)
            chunks.append(offset + np.minimum(t[:, None] + np.arange(cfg.horizon)[None], ep.length - 1))
            episode.append(np.full(ep.length, e))
            for m in hist:
                hist[m].append(sensor_histories(ep, m, sensors.history, sensors.relative))
            offset += ep.length
        return cls({c: np.concatenate(v) for c, v in images.items()}, np.concatenate(state).astype(np.float32),
                   np.concatenate(joints).astype(np.float32), {m: np.concatenate(v) for m, v in hist.items()},
                   np.concatenate(action).astype(np.float32), np.concatenate(chunks), np.concatenate(episode))

    def batch(self, idx: np.ndarray, device: torch.device, shift: int = 0,
              generator: torch.Generator | None = None, rows: slice | None = None) -> tuple[dict, torch.Tensor]:
        """Observation dict (raw units) and the [B, H, A] action chunks of the samples `idx`, or
        of its `rows` (a rank's share; the shifts are drawn for the whole of `idx`)."""
        draws = (0, len(idx)) if rows is None else (rows.start, len(idx))
        idx = idx if rows is None else idx[rows]
        images = {c: random_shift(torch.from_numpy(v[idx]), shift, generator, draws) if shift
                  else torch.from_numpy(v[idx]) for c, v in self.images.items()}
        obs = {"images": {c: v.to(device) for c, v in images.items()},
               "state": torch.from_numpy(self.state[idx]).to(device),
               "joints": torch.from_numpy(self.joints[idx]).to(device)}
        for m, v in self.sensors.items():
            obs[m] = torch.from_numpy(v[idx]).to(device)
        return obs, torch.from_numpy(self.action[self.chunks[idx]]).to(device)


def build_policy(cfg: PolicyConfig, data: PolicyData, sensors: SensorInput | None, seed: int) -> DiffusionPolicy:
    """Seeded fresh policy with its normalisers set from the training data (and the encoder run)."""
    torch.manual_seed(seed)
    shapes = PolicyShapes(data.state.shape[1], data.action.shape[1], dict(sensors.encoders) if sensors else {})
    model = DiffusionPolicy(cfg, shapes)
    with torch.no_grad():
        model.state_mean.copy_(torch.from_numpy(data.state.mean(0)))
        model.state_std.copy_(torch.from_numpy(np.maximum(data.state.std(0), 1e-3)))
        targets = data.action[data.chunks]                                        # [N, H, A]
        if cfg.relative_actions:
            targets = targets - model.action_reference({"joints": torch.from_numpy(data.joints)}).numpy()
        low, high = targets.min((0, 1)), targets.max((0, 1))
        pad = np.maximum(1e-2 - (high - low), 0) / 2          # a (nearly) constant dimension keeps a 1 cm / 10 mrad span
        model.action_low.copy_(torch.from_numpy(low - pad))
        model.action_high.copy_(torch.from_numpy(high + pad))
        for m in shapes.sensors:
            flat = data.sensors[m].reshape(-1, data.sensors[m].shape[-1])
            mean = sensors.mean[m] if sensors.mean is not None else flat.mean(0)
            std = sensors.std[m] if sensors.std is not None else np.maximum(flat.std(0), 1.0)
            getattr(model, f"{m}_mean").copy_(torch.as_tensor(mean, dtype=torch.float32))
            getattr(model, f"{m}_std").copy_(torch.as_tensor(std, dtype=torch.float32))
            model.encoder.sensors[m].load_state_dict(sensors.weights[m])
    return model


def shapes_to_json(shapes: PolicyShapes) -> dict:
    return {"state": STATE_REPRESENTATION, "state_dim": shapes.state_dim, "action_dim": shapes.action_dim,
            "sensors": {m: dataclasses.asdict(sc) for m, sc in shapes.sensors.items()}}


def shapes_from_json(data: dict, source: str = "policy config") -> PolicyShapes:
    check_fields(data, {"state_dim": int, "action_dim": int, "sensors": {m: dict for m in data.get("sensors", {})}},
                 source, "shapes.")
    if data.get("state") != STATE_REPRESENTATION:
        raise WorkbenchError(f"{source}: a policy trained on q_t with a rotation vector (state_dim {data['state_dim']}), "
                             f"before q_t's orientation became the 6-D rotation (state_dim {STATE_DIM}); "
                             "retrain it with this version")
    return PolicyShapes(data["state_dim"], data["action_dim"],
                        {m: from_dict(SensorEncoderConfig, sc, source, f"shapes.sensors.{m}")
                         for m, sc in data["sensors"].items()})


def _note_world_size(previous: dict, ranks: Ranks) -> None:
    was = (previous.get("distributed") or {}).get("world_size", 1)
    if was != ranks.world:
        print(f"train --resume: the run was trained by {was} process(es), now {ranks.world}: the global batch and "
              "its sample order are the same, so it continues as it began (up to float summation order)",
              file=sys.stderr)


def _state_dict(model_or_shadow) -> dict[str, torch.Tensor]:
    sd = model_or_shadow if isinstance(model_or_shadow, dict) else model_or_shadow.state_dict()
    return {k: v.detach().to("cpu").clone().contiguous() for k, v in sd.items()}


# --- training ----------------------------------------------------------------------------------

def train(data: Path, out: Path, encoders: Path | None = None, obs: str = "vision+sensors", preset: str = "quick",
          seed: int = 0, epochs: int | None = None, resume: bool = False, overwrite: bool = False,
          device: str | None = None,
          rerun: bool = False, rerun_save: Path | None = None, progress: bool = True, on_epoch_end=None,
          overrides: dict | None = None) -> dict:
    """Train (or, with `resume`, continue) a policy into `out`; returns a summary.
    `overrides` replace preset fields (tests use tiny sizes); `on_epoch_end(epoch)` is called
    after each epoch's checkpoint (tests use it to interrupt)."""
    if preset not in PRESETS:
        raise WorkbenchError(f"--preset {preset!r} unknown; expected one of: {', '.join(PRESETS)}")
    if obs != "vision+sensors" and encoders is not None:
        raise WorkbenchError(f"--obs {obs} takes no --encoders: that policy has no fingertip tokens")
    out = Path(out)
    ranks = launched()                  # torchrun's processes, or this one alone
    run = RunFolder(out, "train", overwrite=overwrite, resume=resume,     # checks only; refuses another run
                    info={"distributed": ranks.describe()})
    previous = _check_resume(run, data, encoders, obs, preset, seed) if resume else None
    try:   # a resumed run keeps its own config (only --epochs may extend it)
        base = (config_from_json(previous["policy"], str(out / CONFIG)) if previous
                else dataclasses.replace(PRESETS[preset], obs=obs))
        changes = {**({} if previous else overrides or {}), **({"epochs": epochs} if epochs is not None else {})}
        cfg = dataclasses.replace(base, **changes)
    except (ValueError, TypeError) as e:
        raise WorkbenchError(f"policy config: {e}") from None
    ranks.check_batch(cfg.batch, f"--preset {preset}")
    if previous is not None and ranks.main:
        _note_world_size(previous, ranks)
    dev = ranks.device(device)
    run.info["machine"] = machine(dev)

    sensors = sensor_input(encoders, cfg.sensor_preset, seed) if cfg.uses_sensors else None
    ds = load_dataset(data, images=True, image_size=cfg.image_size)
    if sensors is not None:
        _check_channels(ds, sensors, encoders)
    task = _dataset_task(ds)
    pdata = PolicyData.build(ds, cfg, sensors)
    model = build_policy(cfg, pdata, sensors, seed).to(dev)
    steps_per_epoch = math.ceil(len(pdata) / cfg.batch)
    total_steps = cfg.epochs * steps_per_epoch
    opt, sched, ema = optimiser(model, total_steps)
    start_epoch, curve = 0, {"epochs": [], "steps": []}
    if previous is not None:
        start_epoch, curve = _load_checkpoint(out, model, opt, sched, ema, previous, dev)
    loss_fn = wrap(PolicyLoss(model), ranks) if ranks.distributed else None

    meta = {
        "kind": "workbench policy", "software": f"workbench {__version__}", "preset": preset, "seed": seed,
        "obs": obs, "policy": config_to_json(cfg), "shapes": shapes_to_json(model.shapes),
        "task": task, "data": str(Path(data).resolve()),
        "episodes": [{"name": ep.name, "seed": ep.record.get("seed"), "steps": ep.length} for ep in ds.episodes],
        "samples": len(pdata), "steps_per_epoch": steps_per_epoch,
        "render": {"image_size": int(ds.episodes[0].image_sizes[cfg.cameras[0]][1]), "image_format": _image_format(ds)},
        "sensors": None if sensors is None else {"history": sensors.history, "relative": sensors.relative,
                                                 "channels": sensors.channels,
                                                 "encoders": sensors.source},
        "normalizers": {k: v.tolist() for k, v in model.state_dict().items()
                        if k.endswith(("_mean", "_std", "_low", "_high")) and "." not in k},
        "device": str(dev), "parameters": sum(p.numel() for p in model.parameters()),
        "distributed": ranks.describe(),
    }
    autocast = autocast_for(dev)
    from ..data.rerun_log import training_recording
    logger = training_recording(rerun, rerun_save, "workbench-train") if ranks.main else None
    from tqdm import tqdm
    bar = tqdm(total=total_steps, initial=start_epoch * steps_per_epoch, desc=f"train {obs}", unit="step",
               disable=not (progress and ranks.main), dynamic_ncols=True)
    t_start, interrupted = time.perf_counter(), False

    def log_steps(step: int, loss: float) -> None:
        curve["steps"].append({"step": step, "loss": loss})
        if logger is not None:
            logger.set_time("train_step", sequence=step)
            logger.log("train/loss", _rr().Scalars(loss))

    model.train()
    ranks.barrier()                      # every rank has checked the folder before rank 0 takes it
    stopped = None
    with ranks.folder(run):
        try:
            with peers_watched():
                for epoch in range(start_epoch, cfg.epochs):
                    rng, gen = epoch_streams(seed, epoch)
                    ranks.seed_dropout(seed, epoch)
                    losses = train_epoch(model, opt, sched, ema, pdata, rng.permutation(len(pdata)), gen, dev,
                                         autocast, epoch, log_steps, bar, ranks=ranks, loss_fn=loss_fn)
                    curve["epochs"].append({"epoch": epoch + 1, "loss": float(np.mean(losses)),
                                            "lr": sched.get_last_lr()[0]})
                    if ranks.main:
                        _save_checkpoint(out, model, opt, sched, ema, {**meta, "epochs_done": epoch + 1,
                                                                       "complete": epoch + 1 == cfg.epochs}, curve)
                    ranks.barrier()
                    if on_epoch_end is not None:
                        on_epoch_end(epoch + 1)
        except KeyboardInterrupt as e:
            interrupted = True            # the last epoch's checkpoint is on disk
            stopped = str(e) or None      # why, where another rank stopped the job (distributed.PeerStopped)
            release = hold_interrupts()   # until the summary says what is kept
        finally:
            bar.close()
            if logger is not None:
                logger.flush()
        ranks.folder(run).finish("interrupted" if interrupted else "complete")
    if not interrupted:
        ranks.barrier()                  # the folder is complete and unlocked before any rank reads it
    epochs_done = curve["epochs"][-1]["epoch"] if curve["epochs"] else 0
    summary = {"out": str(out), "obs": obs, "task": task, "epochs": epochs_done, "of": cfg.epochs,
               "samples": len(pdata), "loss": curve["epochs"][-1]["loss"] if curve["epochs"] else None,
               "seconds": time.perf_counter() - t_start, "interrupted": interrupted, "device": str(dev),
               "parameters": meta["parameters"], "peak_rss_mib": peak_rss_mib(), "stopped": stopped,
               **ranks.describe()}
    steps = (epochs_done - start_epoch) * steps_per_epoch
    summary["steps_per_s"] = steps / summary["seconds"] if steps > 0 else None
    if interrupted:            # the other ranks stop without a word: rank 0 says what is kept
        release()
        raise TrainingInterrupted(summary) if ranks.main else KeyboardInterrupt
    return summary


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during training: the last epoch's checkpoint is on disk; `summary` says which."""

    def __init__(self, summary: dict):
        super().__init__(summary)
        self.summary = summary


def _check_channels(ds: Dataset, sensors: SensorInput, encoders: Path | None) -> None:
    source = f"--encoders {encoders} was pretrained on" if encoders else "the policy's sensor encoders take"
    for ep in ds.episodes:
        for m, c in sensors.channels.items():
            have = ep.sensors[m][1].shape[1] if m in ep.sensors else 0
            if have != c:
                raise WorkbenchError(f"{source} {c} {m} channels; {ds.root}/{ep.name} has {have}")


def _dataset_task(ds: Dataset) -> str:
    task = dataset_task(ds)
    if not isinstance(task, str) or task == "None":
        raise WorkbenchError(f"dataset {ds.root}: its episodes' task is {task}; a policy is trained on the episodes "
                             "of one task (recorded in each bag's /episode)")
    return task


def _image_format(ds: Dataset) -> str:
    """The codec of the dataset's images, read from its first bag (no summary file is trusted for
    it): a live policy encodes its camera frames the same way before it sees them."""
    fmt = bag_image_format(ds.episodes[0].path)
    if fmt is None:
        raise WorkbenchError(f"dataset {ds.root}: {ds.episodes[0].name} has no camera images; a policy needs "
                             "the hand and front cameras")
    return fmt


def _check_resume(run: RunFolder, data: Path, encoders: Path | None, obs: str, preset: str, seed: int) -> dict:
    """The config of the run --resume continues; it must be the same run (data, condition, seed)."""
    if run.previous is None:
        raise WorkbenchError(f"--resume: {run.path} holds no train run to continue")
    meta = read_policy_config(run.path, flag="--resume")
    asked = {"data": str(Path(data).resolve()), "obs": obs, "preset": preset, "seed": seed,
             "encoders": str(Path(encoders).resolve()) if encoders else None}
    had = {"data": meta["data"], "obs": meta["obs"], "preset": meta["preset"], "seed": meta["seed"],
           "encoders": (meta.get("sensors") or {}).get("encoders", {}).get("run")}
    for key in asked:
        if asked[key] != had[key]:
            raise WorkbenchError(f"--resume: {run.path} was trained with {key} {had[key]!r}, asked for {asked[key]!r}")
    return meta


def _save_checkpoint(out: Path, model, opt, sched, ema: EMA, meta: dict, curve: dict) -> None:
    """Weights, training state, then the config that names them last: a config on disk always
    describes the weights beside it."""
    atomic_save_safetensors(out / RAW, _state_dict(model))
    atomic_save_safetensors(out / EMA_WEIGHTS, _state_dict(ema.shadow))
    state = {"optimizer": opt.state_dict(), "lr_schedule": sched.state_dict(), "ema_step": ema.step,
             "epochs_done": meta["epochs_done"]}
    atomic_write(out / STATE, lambda tmp: torch.save(state, tmp))
    atomic_write_json(out / "curve.json", curve)
    _plot_curve(out, curve)
    atomic_write_json(out / CONFIG, meta)


def _load_checkpoint(out: Path, model, opt, sched, ema: EMA, meta: dict, dev) -> tuple[int, dict]:
    try:
        model.load_state_dict({k: v.to(dev) for k, v in read_safetensors(out / RAW).items()})
        ema.shadow = {k: v.float() for k, v in read_safetensors(out / EMA_WEIGHTS).items()}
        state = torch.load(out / STATE, map_location=dev, weights_only=True)
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["lr_schedule"])
        ema.step = int(state["ema_step"])
        curve = read_json(out / "curve.json", {"epochs": [dict], "steps": [dict]})
    except (OSError, RuntimeError, KeyError, ValueError, pickle.UnpicklingError) as e:
        raise WorkbenchError(f"--resume: the checkpoint in {out} cannot be loaded ({type(e).__name__}: {e})") from None
    if state["epochs_done"] != meta["epochs_done"]:
        raise WorkbenchError(f"--resume: {out}/{STATE} is of epoch {state['epochs_done']}, {CONFIG} of epoch "
                             f"{meta['epochs_done']}")
    return int(meta["epochs_done"]), curve


def _plot_curve(out: Path, curve: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([c["step"] for c in curve["steps"]], [c["loss"] for c in curve["steps"]], label="train (25-step mean)")
    ax.set_yscale("log")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("ε-prediction MSE")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    atomic_savefig(out / "curve.png", fig, dpi=100)
    plt.close(fig)


def _rr():
    import rerun as rr
    return rr


# --- loading -----------------------------------------------------------------------------------

def read_policy_config(run: Path, flag: str = "--policy") -> dict:
    """A train run's config.json, checked: the run is a finished or interrupted `train` run."""
    require_run(run, "train", needs=(CONFIG,), flag=flag)
    meta = read_json(Path(run) / CONFIG, POLICY_CONFIG_FIELDS)
    if meta["kind"] != "workbench policy":
        raise WorkbenchError(f"{flag} {run}: {CONFIG} is not a policy run's (expected the folder of a "
                             "`workbench train` run)")
    return meta


@dataclass
class TrainedPolicy:
    run: Path
    meta: dict
    model: DiffusionPolicy

    @property
    def config(self) -> PolicyConfig:
        return self.model.cfg

    @property
    def train_seeds(self) -> set[int]:
        return {int(e["seed"]) for e in self.meta["episodes"] if e.get("seed") is not None}


def load_policy(run: Path, weights: str = EMA_WEIGHTS, device: str = "cpu") -> TrainedPolicy:
    """A trained policy with its EMA weights (by default), in eval mode."""
    run = Path(run)
    require_run(run, "train", needs=(CONFIG, weights), flag="--policy")
    meta = read_policy_config(run)
    state = read_safetensors(run / weights)
    try:
        source = str(run / CONFIG)
        model = DiffusionPolicy(config_from_json(meta["policy"], source), shapes_from_json(meta["shapes"], source))
        model.load_state_dict(state)
    except (TypeError, ValueError, KeyError, RuntimeError) as e:
        raise WorkbenchError(f"--policy {run}: {weights} does not fit {CONFIG} ({type(e).__name__}: "
                             f"{str(e).splitlines()[0]})") from None
    return TrainedPolicy(run, meta, model.to(device).eval())
