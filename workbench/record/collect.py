"""Collecting demonstrations into a dataset folder: scripted experts (headless, both cores) or a
person at the teleop window. Both record through the same episode loop and bag writer.

    reset (randomised placement) ─► operate / record ─► success from the task (or the operator)
          ─► save or discard ─► next, until N episodes are saved; reopening a folder resumes it
"""

from __future__ import annotations

import datetime
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..data.bag import BagWriter
from ..data.dataset import DatasetWriter
from ..data.rerun_log import RerunLogger, log_live_step
from ..sim.cameras import default_cameras
from ..sim.phases import contact_onset
from ..sim.robot import ARM_JOINTS, FINGER_JOINTS
from ..sim.world import World, WorldConfig
from ..tasks import Task, load_task
from ..utils.errors import WorkbenchError
from ..utils.raypool import check as check_ray
from ..utils.raypool import pack, ray_pool, unpack
from ..utils.workers import worker_pool
from .episode import EpisodeLoop, EpisodeResult


@dataclass
class CollectConfig:
    task: str
    out: Path
    episodes: int
    device: str = "scripted"
    seed: int = 0
    image_size: int = 224
    image_format: str = "jpeg"
    workers: int = 1                   # scripted only: processes recording episodes side by side
    keep_failures: bool = False        # scripted only: also save episodes the expert failed
    rerun: bool = False
    rerun_save: Path | None = None
    ray: str | None = None             # scripted only: the workers are Ray actors; "" Ray's default address
    cameras: bool = True               # scripted only: False records no camera images (fingertip probes)

    def __post_init__(self):
        if self.episodes < 1:
            raise WorkbenchError(f"--episodes must be at least 1, got {self.episodes}")
        if self.workers < 1:
            raise WorkbenchError(f"--workers must be at least 1, got {self.workers}")
        if self.ray is not None and (self.rerun or self.rerun_save):
            raise WorkbenchError("--ray and --rerun/--rerun-save exclude each other: Ray's actors log nowhere")
        if not self.cameras and self.device != "scripted":
            raise WorkbenchError(f"--no-cameras needs --device scripted; --device {self.device} is operated in "
                                 "the window, from the cameras")

    def settings(self) -> dict:
        return {"task": self.task, "seed": self.seed, "image_size": self.image_size if self.cameras else None,
                "image_format": self.image_format, "recorded_by": "collect",
                "cameras": list(default_cameras()) if self.cameras else []}


def make_world(image_size: int, gui: bool = False, cameras: bool = True) -> World:
    """The cell with its two cameras at `image_size` px, or none (`cameras` False: nothing renders)."""
    return World(WorldConfig(cameras=default_cameras(image_size) if cameras else {}, gui=gui))


def episode_record(world: World, task: Task, result: EpisodeResult, device: str, onset: int | None) -> dict:
    """The /episode JSON: what is needed to interpret and reproduce the episode."""
    c = world.config
    return {
        "task": task.name, "seed": result.seed, "device": device, "steps": result.steps,
        "success": result.success, "success_detected": result.success, "success_step": result.success_step,
        "contact_onset": onset,
        "objects": task.describe_objects(world),
        **({"variant": variant} if (variant := task.describe_variant(world)) else {}),
        "rates": {"control_hz": c.control_hz, "sensor_hz": c.sensor_hz, "physics_hz": c.physics_hz},
        "calibration": {s.name: s.calibration() for s in world.sensors},
        "cameras": {name: {"width": cc.width, "height": cc.height, "fov_deg": cc.fov_deg}
                    for name, cc in c.cameras.items()},
        "joint_names": list(ARM_JOINTS + FINGER_JOINTS),
        "state": "tcp position (3), tcp rotation vector (3), finger openings left/right (2); measured",
        "action": "commanded arm joint positions (6, rad) + commanded gripper opening (1, m)",
        "software": f"workbench {__version__}",
        "recorded_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


class EpisodeRecorder:
    """Writes the (obs_t, a_t) pairs of one episode into a bag; `finish` adds /episode and closes."""

    def __init__(self, world: World, path: Path, image_format: str, logger: RerunLogger | None = None,
                 episode_index: int = 0):
        shutil.rmtree(path, ignore_errors=True)
        self.world, self.path, self.logger, self.episode_index = world, path, logger, episode_index
        self.writer = BagWriter(path, list(ARM_JOINTS + FINGER_JOINTS), world.config.control_hz, image_format)
        self.tactile: list[np.ndarray] = []        # latest tactile sample per step, for the contact onset
        self.resting = {s.name: s.resting() for s in world.sensors}

    def __call__(self, obs, action) -> None:
        self.writer.write_step(obs, action)
        if "tactile" in obs.samples:
            self.tactile.append(obs.samples["tactile"][1][-1])
        if self.logger is not None:
            log_live_step(self.logger, self.episode_index, obs, action, self.resting)

    def finish(self, task: Task, result: EpisodeResult, device: str, success: bool | None = None) -> dict:
        """Close the bag. `success` overrides the task's verdict (an operator's mark)."""
        onset = contact_onset(np.array(self.tactile), self.resting["tactile"]) if self.tactile else None
        record = episode_record(self.world, task, result, device, onset)
        if success is not None:
            record["success"] = bool(success)
        self.writer.close(record)
        return record

    def abort(self) -> None:
        self.writer.abort()
        shutil.rmtree(self.path, ignore_errors=True)


def record_episode(world: World, task: Task, seed: int, path: Path, image_format: str,
                   logger: RerunLogger | None = None, episode_index: int = 0) -> tuple[dict, EpisodeResult]:
    """Run the task's expert for one episode and record it into a bag at `path`."""
    recorder = None
    try:
        loop = EpisodeLoop(world, task, seed)
        recorder = EpisodeRecorder(world, path, image_format, logger, episode_index)
        while not loop.finished:
            recorder(*loop.step())
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    result = loop.result()
    return recorder.finish(task, result, "scripted"), result


# --- scripted collection, optionally in worker processes --------------------------------------

_worker: dict = {}


def _init_worker(task_name: str, image_size: int, cameras: bool = True) -> None:
    _worker["task"] = load_task(task_name)
    _worker["world"] = make_world(image_size, cameras=cameras)


def _record_seed(args: tuple[int, str, str]) -> tuple[int, dict, bool]:
    seed, path, image_format = args
    record, result = record_episode(_worker["world"], _worker["task"], seed, Path(path), image_format)
    return seed, record, result.success


def _record_seed_packed(args: tuple[int, str]) -> tuple[int, dict, bool, dict[str, bytes]]:
    """`_record_seed` in a Ray actor: the bag comes back as bytes (a cluster shares no disk)."""
    seed, image_format = args
    with tempfile.TemporaryDirectory(prefix="workbench-episode-") as tmp:
        _, record, success = _record_seed((seed, str(Path(tmp) / "episode"), image_format))
        return seed, record, success, pack(Path(tmp) / "episode")


def _progress(total: int, initial: int, desc: str):
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, desc=desc, unit="ep", dynamic_ncols=True)


def collect_scripted(cfg: CollectConfig) -> dict:
    """Record expert episodes until the folder holds `cfg.episodes`; returns a summary."""
    task = load_task(cfg.task)
    if cfg.ray is not None:
        check_ray(cfg.ray or None)
    with DatasetWriter(cfg.out, cfg.settings()) as ds:
        start = ds.count
        attempts, failures = 0, 0
        bar = _progress(cfg.episodes, start, f"collect {cfg.task}")
        logger = None

        def handle(seed: int, record: dict, success: bool, path: Path) -> None:
            nonlocal attempts, failures
            attempts += 1
            if success or cfg.keep_failures:
                ds.add(path, record)
                bar.update(1)
            else:
                failures += 1
                ds.discard(path)
                ds.skip_seed(seed)
            bar.set_postfix(failed=failures)

        try:
            logger = RerunLogger(spawn=cfg.rerun, save=cfg.rerun_save) if (cfg.rerun or cfg.rerun_save) else None
            if cfg.ray is not None:
                _collect_on_ray(cfg, ds, handle)
            elif cfg.workers == 1 or cfg.episodes - start <= 1 or logger is not None:
                world = make_world(cfg.image_size, cameras=cfg.cameras)
                try:
                    while ds.count < cfg.episodes:
                        seed = ds.next_seed
                        path = ds.tmp_path(seed)
                        record, result = record_episode(world, task, seed, path, cfg.image_format, logger=logger,
                                                        episode_index=ds.count)
                        handle(seed, record, result.success, path)
                finally:
                    world.close()
            else:
                _collect_parallel(cfg, ds, handle)
        finally:
            bar.close()
            if logger is not None:
                logger.close()
        return {"out": str(cfg.out), "task": cfg.task, "episodes": ds.count, "added": ds.count - start,
                "attempts": attempts, "failures": failures}


def _collect_parallel(cfg: CollectConfig, ds: DatasetWriter, handle) -> None:
    """Seeds go to worker processes in order; results are saved in seed order, so the dataset is
    the same whatever the number of workers. Only as many seeds as episodes still missing are in
    flight, so no finished work is thrown away at the end. The workers die with this process;
    on Ctrl-C or an error they are stopped at once (their episodes in progress are lost)."""
    next_seed = ds.next_seed
    pending: dict[int, tuple] = {}
    with worker_pool(cfg.workers, _init_worker, (cfg.task, cfg.image_size, cfg.cameras)) as pool:
        while ds.count < cfg.episodes:
            while len(pending) < min(2 * cfg.workers, cfg.episodes - ds.count):
                path = ds.tmp_path(next_seed)
                pending[next_seed] = (pool.submit(_record_seed, (next_seed, str(path), cfg.image_format)), path)
                next_seed += 1
            seed = min(pending)
            future, path = pending.pop(seed)
            _, record, success = future.result()
            handle(seed, record, success, path)


def _collect_on_ray(cfg: CollectConfig, ds: DatasetWriter, handle) -> None:
    """`_collect_parallel` with Ray actors (`--ray`): the same seeds in flight, saved in seed
    order, so the dataset is the same as the serial run's."""
    next_seed, in_flight = ds.next_seed, 0
    with ray_pool(cfg.ray or None, cfg.workers, _init_worker, (cfg.task, cfg.image_size, cfg.cameras)) as pool:
        while ds.count < cfg.episodes:
            while in_flight < min(2 * cfg.workers, cfg.episodes - ds.count):
                pool.submit(_record_seed_packed, (next_seed, cfg.image_format))
                in_flight, next_seed = in_flight + 1, next_seed + 1
            seed, record, success, files = pool.next()            # in submission order
            in_flight -= 1
            path = ds.tmp_path(seed)
            unpack(files, path)
            handle(seed, record, success, path)
