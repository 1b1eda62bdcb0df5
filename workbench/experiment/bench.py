"""Speed benchmarks: `workbench bench sim` measures control steps per second of the World.

Figures are printed, never asserted in tests: they depend on the machine.
"""

from __future__ import annotations

import time

import numpy as np

from ..sim.cameras import default_cameras
from ..sim.world import GRIPPER_MAX, TwistCommand, World, WorldConfig


def _bench_scene(world: World, rng: np.random.Generator) -> None:
    world.add_box((0.025, 0.025, 0.04), (0.5, 0.0, 0.04), mass=0.2, color=(0.9, 0.9, 0.9, 1), reflectivity=0.9)


def _grasp_motion(step: int) -> TwistCommand:
    """Descend onto the box, close, lift, open and rise back: contacts and proximity returns included."""
    phase = step % 150
    if phase < 60:
        return TwistCommand(np.array([0, 0, -0.1, 0, 0, 0.0]), GRIPPER_MAX)
    if phase < 90:
        return TwistCommand(np.zeros(6), 0.0)
    if phase < 120:
        return TwistCommand(np.array([0, 0, 0.1, 0, 0, 0.0]), 0.0)
    return TwistCommand(np.array([0, 0, 0.1, 0, 0, 0.0]), GRIPPER_MAX)


def bench_sim(steps: int = 300, seed: int = 0) -> list[dict]:
    """Control steps per second for growing configurations of the simulation, one core."""
    configs = [
        ("physics", {}, []),
        ("physics+sensors", {}, None),
        ("physics+sensors+cameras96", default_cameras(96), None),
        ("physics+sensors+cameras224", default_cameras(224), None),
    ]
    results = []
    for name, cameras, sensors in configs:
        config = WorldConfig(cameras=cameras)
        with World(config, sensors=sensors) as world:
            world.reset(seed, _bench_scene)
            start = time.perf_counter()
            for k in range(steps):
                world.step(_grasp_motion(k))
            elapsed = time.perf_counter() - start
        rate = steps / elapsed
        results.append({"name": name, "steps_per_s": round(rate, 1),
                        "realtime_factor": round(rate / config.control_hz, 2)})
    return results + [expert_take(size, steps, seed) for size in (96, 224)]


def expert_take(size: int, steps: int, seed: int) -> dict:
    """The PickCup expert from its reset on, `steps` steps at most (a whole take is about 400):
    free space, then the fingers on the cup, which the free-space rows above never reach and where
    the hand camera's render costs most (the cup fills its view)."""
    from ..record.episode import EpisodeLoop
    from ..sim.phases import CONTACT_THRESHOLD_AD
    from ..tasks import load_task

    config = WorldConfig(cameras=default_cameras(size))
    with World(config) as world:
        loop = EpisodeLoop(world, load_task("pick_cup"), seed)
        rest, touching, start = world.sensors[0].resting(), 0, time.perf_counter()
        while not loop.finished and loop.t < steps:
            obs, _ = loop.step()
            touching += bool(np.max(np.abs(obs.samples["tactile"][1][-1] - rest)) > CONTACT_THRESHOLD_AD)
        rate = loop.t / (time.perf_counter() - start)
    return {"name": f"pick_cup expert take, cameras{size}", "steps_per_s": round(rate, 1),
            "realtime_factor": round(rate / config.control_hz, 2), "steps_in_contact": touching}


def _expert_stats(args: tuple[str, list[int]]) -> list[dict]:
    """Run the expert on some seeds of one task; per episode: success, length, contact onset,
    and how much the sensors move in the approach interval (the 60 steps before contact)."""
    from ..record.episode import run_episode
    from ..sim.phases import APPROACH_STEPS, contact_onset
    from ..tasks import load_task

    name, seeds = args
    task = load_task(name)
    out = []
    with World(WorldConfig(cameras={})) as world:
        for seed in seeds:
            tac, prox = [], []

            def record(obs, action):
                tac.append(world.sensor_history("tactile", 1)[0])
                prox.append(world.sensor_history("proximity", 1)[0])

            result = run_episode(world, task, seed, on_step=record)
            tac, prox = np.array(tac, dtype=float), np.array(prox, dtype=float)
            onset = contact_onset(tac, world.sensors[0].resting())
            row = {"seed": seed, "success": result.success, "steps": result.steps, "contact_onset": onset}
            if onset is not None and onset >= APPROACH_STEPS:
                window = slice(onset - APPROACH_STEPS, onset)
                row["approach_proximity_range"] = float((prox[window].max(0) - prox[window].min(0)).max())
                row["approach_tactile_deviation"] = float(np.abs(tac[window] - world.sensors[0].resting()).max())
            out.append(row)
    return out


def bench_experts(episodes: int = 50, workers: int = 2, tasks: list[str] | None = None) -> list[dict]:
    """Scripted-expert success rate and episode statistics per task (both cores by default)."""
    from ..tasks import task_names
    from ..utils.workers import worker_pool

    names = tasks or task_names()
    jobs = [(n, list(range(k, episodes, workers))) for n in names for k in range(workers)]
    with worker_pool(workers) as pool:
        rows = list(pool.map(_expert_stats, jobs))
    summary = []
    for name in names:
        eps = [r for (n, _), part in zip(jobs, rows) if n == name for r in part]
        onsets = [r["contact_onset"] for r in eps if r["contact_onset"] is not None]
        ranges = [r["approach_proximity_range"] for r in eps if "approach_proximity_range" in r]
        devs = [r["approach_tactile_deviation"] for r in eps if "approach_tactile_deviation" in r]
        summary.append({
            "task": name, "episodes": len(eps),
            "success_rate": round(float(np.mean([r["success"] for r in eps])), 3),
            "median_steps": float(np.median([r["steps"] for r in eps])),
            "median_contact_onset": float(np.median(onsets)) if onsets else None,
            "median_approach_proximity_range_ad": round(float(np.median(ranges)), 1) if ranges else None,
            "max_approach_tactile_deviation_ad": round(float(np.max(devs)), 1) if devs else None,
        })
    return summary


def _pretrain_throughput(args: tuple[str, str, int, int]) -> dict:
    """Training samples/s of one preset's model on synthetic samples with the real shapes, the
    share of step time spent assembling batches, and the process' peak memory."""
    import dataclasses
    import resource

    import torch

    from ..learn.contrastive import BatchSampler, Objective, propra_weights
    from ..learn.distributed import autocast_for
    from ..learn.pretrain import PRESETS, Batcher, build_models, train_step
    from ..learn.samples import Normalizer, Samples

    preset, method, steps, seed = args
    torch.set_num_threads(2)
    cfg = PRESETS[preset]
    rng = np.random.default_rng(seed)
    n_ep, per_ep = 48, 80                         # ~ a 50-episode dataset, one sample every 5 steps
    n = n_ep * per_ep
    episode = np.repeat(np.arange(n_ep), per_ep)
    step = np.tile(np.arange(0, 5 * per_ep, 5), n_ep)
    size = cfg.image_size
    images = [{c: rng.integers(0, 255, (5 * per_ep, size, size, 3), dtype=np.uint8) for c in cfg.cameras}
              for _ in range(n_ep)] if method != "propra" else [{} for _ in range(n_ep)]
    samples = Samples(episode, step, {"tactile": rng.normal(300, 50, (n, cfg.history, 3)).astype(np.float32),
                                      "proximity": rng.normal(400, 300, (n, cfg.history, 6)).astype(np.float32)},
                      rng.normal(size=(n, 78)).astype(np.float32), [f"e{k}" for k in range(n_ep)], images,
                      {"tactile": np.full((n, 3), 300.0, np.float32), "proximity": np.full((n, 6), 200.0, np.float32)})
    norm = Normalizer.fit(samples, np.arange(n))
    dev = present_device()
    batcher = Batcher(samples, norm, method, cfg.cameras, dev)
    models = {name: m.to(dev) for name, m in build_models(cfg, method, 78, seed).items()}
    obj = Objective(cfg.temperature, 1.0 if method == "image-pair" else 0.0).to(dev)
    opt = torch.optim.AdamW([p for m in models.values() for p in m.parameters()] + list(obj.parameters()), lr=cfg.lr)
    weights = propra_weights(samples.sensors["tactile"][:, -1], samples.resting["tactile"],
                             samples.sensors["proximity"][:, -1], episode) if method == "propra" else None
    sampler = BatchSampler(episode, step, cfg.batch, rng, weights, cfg.hard_fraction if method == "propra" else 0.0)
    load = total = 0.0
    for k in range(steps + 1):
        t0 = time.perf_counter()
        batch = batcher(sampler.sample())
        t1 = time.perf_counter()
        train_step(models, obj, opt, batch, autocast=autocast_for(dev))     # returns a float: waits for the device
        t2 = time.perf_counter()
        if k:                                     # the first step warms up allocators
            load += t1 - t0
            total += t2 - t0
    params = sum(p.numel() for m in models.values() for p in m.parameters())
    return {"preset": preset, "method": method, "device": dev.type, "batch": sampler.batch, "parameters": params,
            "samples_per_s": round(steps * sampler.batch / total, 1), "load_share": round(load / total, 4),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            "config": {k: v for k, v in dataclasses.asdict(cfg).items() if k in ("d_model", "layers", "ff", "image_size")}}


def bench_pretrain(steps: int = 5, presets: tuple[str, ...] = ("quick", "paper")) -> list[dict]:
    """Each configuration in a fresh process, so peak memory is its own."""
    import multiprocessing as mp
    import os

    from ..utils.workers import init_worker

    jobs = [("quick", "propra", steps, 0), ("paper", "propra", max(2, steps // 2), 0),
            ("quick", "image", min(2, steps), 0)]
    jobs = [j for j in jobs if j[0] in presets]
    ctx = mp.get_context("spawn")
    out = []
    for job in jobs:
        with ctx.Pool(1, initializer=init_worker, initargs=(os.getpid(),)) as pool:
            out.append(pool.apply(_pretrain_throughput, (job,)))
    return out


def _policy_figures(args: tuple[str, int, int]) -> list[dict]:
    """One preset's policy with random weights: the latency of one chunk prediction (observation
    encoding + 8 DDIM steps) on one core, and training steps/s and samples/s on the machine's threads."""
    import torch

    from ..learn.policy import PRESETS, DiffusionPolicy, PolicyShapes
    from ..data.state import STATE_DIM
    from ..learn.pretrain import PRESETS as PRETRAIN

    preset, predictions, train_steps = args
    cfg = PRESETS[preset]
    sensors = PRETRAIN[cfg.sensor_preset]
    torch.manual_seed(0)
    model = DiffusionPolicy(cfg, PolicyShapes(STATE_DIM, 7, {m: sensors.sensor_encoder(m)
                                                             for m in ("tactile", "proximity")}))
    params = sum(p.numel() for p in model.parameters())

    def obs(b: int) -> dict:
        s = cfg.image_size
        return {"images": {c: torch.randint(0, 255, (b, s, s, 3), dtype=torch.uint8) for c in cfg.cameras},
                "state": torch.randn(b, STATE_DIM), "joints": torch.randn(b, 8), "tactile": torch.randn(b, sensors.history, 3),
                "proximity": torch.randn(b, sensors.history, 6)}

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    model.eval()
    x, gen, times = obs(1), torch.Generator().manual_seed(0), []
    for k in range(predictions + 2):
        start = time.perf_counter()
        model.predict_chunk(x, gen)
        if k >= 2:                                # two warm-up calls
            times.append(time.perf_counter() - start)
    torch.set_num_threads(threads)
    elapsed, steps = _train_figures(model, train_steps, sensors.history)
    on = "CUDA, bf16 autocast" if present_device().type == "cuda" else f"{threads} threads"
    ms = np.array(times) * 1000
    return [{"name": f"policy {preset} predict (1 core, {cfg.inference_steps} DDIM steps)",
             "median_ms": round(float(np.median(ms)), 1), "p95_ms": round(float(np.percentile(ms, 95)), 1),
             "parameters": params},
            {"name": f"policy {preset} train ({on}, batch {cfg.batch})",
             "steps_per_s": round(steps / elapsed, 2), "samples_per_s": round(steps * cfg.batch / elapsed, 1),
             "parameters": params, "device": present_device().type}]


def _train_figures(model, steps: int, history: int) -> tuple[float, int]:
    """Seconds for `steps` optimiser steps of `workbench train`'s own step (batch assembly with the
    random shift, loss, backward, AdamW, LR schedule, EMA) on synthetic data, after one warm-up."""
    import torch

    from ..learn.distributed import autocast_for
    from ..learn.steps import optimiser, train_step
    from ..learn.train import PolicyData

    cfg, shapes = model.cfg, model.shapes
    n, s, rng = 4 * cfg.batch, cfg.image_size, np.random.default_rng(0)
    data = PolicyData(images={c: rng.integers(0, 255, (n, s, s, 3), dtype=np.uint8) for c in cfg.cameras},
                      state=rng.standard_normal((n, shapes.state_dim), dtype=np.float32),
                      joints=rng.standard_normal((n, 8), dtype=np.float32),
                      sensors={m: rng.standard_normal((n, history, sc.channels), dtype=np.float32)
                               for m, sc in shapes.sensors.items()},
                      action=rng.standard_normal((n, shapes.action_dim), dtype=np.float32),
                      chunks=np.minimum(np.arange(n)[:, None] + np.arange(cfg.horizon), n - 1),
                      episode=np.zeros(n, int))
    dev, gen = present_device(), torch.Generator().manual_seed(0)
    model.to(dev).train()
    opt, sched, ema = optimiser(model, steps + 1)
    autocast, elapsed = autocast_for(dev), 0.0
    for k in range(steps + 1):
        idx = rng.choice(n, cfg.batch, replace=False)
        start = time.perf_counter()
        float(train_step(model, opt, sched, ema, data, idx, gen, dev, autocast))    # float(): waits for the device
        if k:
            elapsed += time.perf_counter() - start
    return elapsed, steps


def present_device():
    """What `train` and `pretrain` choose by default (--device auto): CUDA when present, else CPU."""
    import torch
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def bench_policy(predictions: int = 30, train_steps: int = 10, presets: tuple[str, ...] = ("quick", "paper")) -> list[dict]:
    """`workbench bench policy`: the quick and paper policies, each in a fresh process."""
    import multiprocessing as mp

    out = []
    jobs = [("quick", predictions, train_steps), ("paper", max(5, predictions // 3), min(2, train_steps))]
    for job in (j for j in jobs if j[0] in presets):
        with mp.get_context("spawn").Pool(1) as pool:
            out += pool.apply(_policy_figures, (job,))
    return out
