"""`workbench eval`: headless rollouts of a trained policy in the simulated cell.

    for each trial seed s (disjoint from the training data's seeds; by default the protocol's
    validation range, `--split test` for reported numbers, see `tasks.seeds`):
        reset(s) ─► PolicyDevice ─► World.step ... until success has held 1 s or the time limit
                 └► optionally recorded as an episode bag (device "policy"), logged to Rerun

Trials fan out over worker processes; each trial depends only on its seed (the world is rebuilt
from it, the diffusion noise is seeded by it, torch runs on one thread), so the results are the
same for any number of workers. Nothing the policy sees comes from simulator state; the report
reads it for the task's success predicate and for where the gripper first closed against the
object (beside it, above it: how a rollout failed) and how long the gripper held it, besides
the contact onset from the tactile stream.
"""

from __future__ import annotations

import dataclasses
import itertools
import shutil
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data.dataset import DatasetWriter
from ..record.collect import EpisodeRecorder, make_world
from ..record.episode import EpisodeLoop
from ..sim.phases import contact_onset, phase_labels
from ..sim.world import GRIPPER_MAX, WorldConfig
from ..tasks import load_task
from ..tasks.seeds import SPLITS, splits_of
from ..utils.errors import WorkbenchError
from ..utils.fsio import NUMBER, atomic_write_bytes, atomic_write_json
from ..utils.raypool import check as check_ray
from ..utils.raypool import pack, ray_pool, unpack
from ..utils.workers import worker_pool

SUCCESS_HOLD_S = 1.0
HELD_S = 0.5        # a failure that held the grasp object this long had it in the gripper


@dataclass
class EvalConfig:
    policy: Path
    task: str
    trials: int = 20
    seed: int | None = None              # first trial seed; None: the start of `split`'s range
    split: str = "validation"            # the protocol's range the default seeds come from (tasks.seeds)
    workers: int = 1
    record: Path | None = None
    out: Path | None = None              # eval.json goes here (default: the policy's run folder)
    action_steps: int | None = None      # override the run's receding horizon (executed steps per chunk)
    max_steps: int | None = None         # cap on a trial's length (default: the task's time limit)
    rerun: bool = False
    rerun_save: Path | None = None
    ray: str | None = None               # the workers are Ray actors; "" Ray's default address

    def __post_init__(self):
        if self.trials < 1:
            raise WorkbenchError(f"--trials must be at least 1, got {self.trials}")
        if self.workers < 1:
            raise WorkbenchError(f"--workers must be at least 1, got {self.workers}")
        if self.split not in ("validation", "test"):
            raise WorkbenchError(f"--split must be validation or test, got {self.split!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise WorkbenchError(f"--max-steps must be at least 1, got {self.max_steps}")
        if self.ray is not None and (self.rerun or self.rerun_save):
            raise WorkbenchError("--ray and --rerun/--rerun-save exclude each other: Ray's actors log nowhere")


# eval.json, as `evaluate` writes it and `workbench run` reads it back.
EVAL_FIELDS = {"task": str, "trials": int, "successes": int, "success_rate": NUMBER, "policy": str,
               "epochs": (int, type(None)), "max_steps": int, "seeds": [int], "split": str, "wall_s": NUMBER,
               "per_trial": [{"seed": int, "success": bool}]}


def trial_seeds(cfg: EvalConfig, train_seeds: set[int]) -> list[int]:
    first = cfg.seed if cfg.seed is not None else SPLITS[cfg.split].start
    seeds = list(range(first, first + cfg.trials))
    overlap = sorted(train_seeds.intersection(seeds))
    if overlap:
        raise WorkbenchError(f"--seed {first} with --trials {cfg.trials}: seeds {first}..{seeds[-1]} overlap the "
                             f"training data's seeds ({', '.join(map(str, overlap[:5]))}"
                             f"{' …' if len(overlap) > 5 else ''}); choose a --seed of at least {max(train_seeds) + 1}")
    return seeds


def run_trial(world, task, policy, seed: int, action_steps: int | None = None, max_steps: int | None = None,
              record: Path | None = None, logger=None, index: int = 0) -> tuple[dict, dict | None]:
    """One rollout; returns its report row and, when recorded, the bag's /episode record."""
    from ..data.rerun_log import log_live_step
    from ..devices.policy import PolicyDevice

    started = time.perf_counter()
    on_chunk = _chunk_logger(logger, index, world) if logger is not None else None
    device = PolicyDevice(policy, seed, action_steps, on_chunk)
    loop = EpisodeLoop(world, task, seed, device, stop_after_success_s=SUCCESS_HOLD_S,
                       render_all=logger is not None)
    device.limits = world.robot.arm_limits          # the robot is loaded by the loop's reset
    if max_steps is not None:
        loop.limit = min(loop.limit, max_steps)
    recorder = EpisodeRecorder(world, record, policy.meta["render"]["image_format"]) if record else None
    resting = {s.name: s.resting() for s in world.sensors}
    tactile, closed, held = [], None, []
    try:
        while not loop.finished:
            obs, action = loop.step()
            tactile.append(obs.samples["tactile"][1][-1])
            held.append(world.in_gripper(task.grasp_object))
            if closed is None and action[6] < GRIPPER_MAX / 2:
                closed = closing_offset(world, task, loop.t - 1)
            if recorder is not None:
                recorder(obs, action)
            if logger is not None:
                log_live_step(logger, index, obs, action, resting)
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    result = loop.result()
    # A trial succeeds when success has held for SUCCESS_HOLD_S, not when the predicate happens to
    # hold at the last step (a cup knocked into the air at a --max-steps cap is not a success).
    result = dataclasses.replace(result, success=loop.held >= loop.hold)
    onset = contact_onset(np.array(tactile), resting["tactile"])
    if logger is not None:
        for t, phase in enumerate(phase_labels(result.steps, onset)):
            logger.set_time(index, t, t / world.config.control_hz)
            logger.rec.log("phase", _rr().Scalars(float(phase)))
        logger.log_text(f"trial {index} (seed {seed}): {'success' if result.success else 'failure'} "
                        f"after {result.steps} steps")
    inference_ms = np.array(device.inference_s) * 1000
    hz = world.config.control_hz
    row = {"seed": seed, "success": bool(result.success), "steps": result.steps, "timed_out": result.timed_out,
           "success_step": result.success_step,
           "time_to_success_s": round(result.success_step / hz, 3) if result.success else None,
           "contact_onset": onset, "closed": closed, "held_s": round(_longest_run(held) / hz, 3),
           "predictions": len(inference_ms),
           "inference_ms_median": round(float(np.median(inference_ms)), 2),
           "inference_ms_p95": round(float(np.percentile(inference_ms, 95)), 2),
           "wall_s": round(time.perf_counter() - started, 2),
           "inference_ms": inference_ms}               # pooled over trials by `evaluate`, then dropped
    if not result.success:
        lost = "" if result.success_step is None else f", success at step {result.success_step} not held"
        where = "never closed" if closed is None else (f"closed {100 * closed['xy_m']:.1f} cm from the "
                                                       f"{task.grasp_object}, {100 * closed['dz_m']:.1f} cm above it")
        row["failure"] = f"step limit {result.steps} reached{lost}, " + \
                         ("no contact" if onset is None else f"contact at step {onset}") + f", {where}" + \
                         f", held it {row['held_s']:.1f} s at most"
    record_json = recorder.finish(task, result, "policy") if recorder is not None else None
    return row, record_json


def _longest_run(held: list[bool]) -> int:
    """The most consecutive control steps the gripper held the grasp object (`World.in_gripper`):
    it tells a failure that never had the object from one that had it and then lost it or missed
    the goal."""
    return max((sum(1 for _ in run) for holding, run in itertools.groupby(held) if holding), default=0)


def closing_offset(world, task, step: int) -> dict:
    """Where the TCP was when the gripper was first commanded below half its stroke: its
    horizontal distance from the task's grasp object (`Task.grasp_object`, its frame's origin)
    and its height above that origin, in m, at control step `step`."""
    tcp = world.tcp_pose()[:3, 3]
    target, _ = world.body_pose(world.objects[task.grasp_object])
    return {"step": step, "xy_m": round(float(np.hypot(*(tcp[:2] - target[:2]))), 4),
            "dz_m": round(float(tcp[2] - target[2]), 4)}


def _rr():
    import rerun as rr
    return rr


def _chunk_logger(logger, index: int, world):
    """Each predicted chunk: its joint targets as a tensor and the TCP path they trace (the robot's
    kinematic model, no simulator state)."""
    from ..sim.kinematics import tool_pose
    rr = _rr()
    tool = world.robot.tool_from_flange

    def log(step: int, chunk: np.ndarray) -> None:
        logger.set_time(index, step, step / world.config.control_hz)
        logger.rec.log("policy/chunk", rr.Tensor(chunk, dim_names=["step", "action"]))
        path = np.array([tool_pose(q[:6].astype(float), tool)[:3, 3] for q in chunk])
        logger.rec.log("policy/tcp_plan", rr.LineStrips3D([path]), rr.Points3D(path[:1]))
        logger.rec.log("policy/gripper_plan", rr.Scalars(float(chunk[0, 6])))
    return log


# --- workers -------------------------------------------------------------------------------------

_worker: dict = {}


def _init_worker(run: str, task: str, image_size: int) -> None:
    import torch

    from ..learn.train import load_policy
    torch.set_num_threads(1)
    _worker.update(policy=load_policy(Path(run)), task=load_task(task), world=make_world(image_size))


def _worker_trial(args: tuple[int, int | None, int | None, str | None]) -> tuple[dict, dict | None]:
    seed, action_steps, max_steps, record = args
    return run_trial(_worker["world"], _worker["task"], _worker["policy"], seed, action_steps, max_steps,
                     Path(record) if record else None)


# Ray actors (`--ray`): the policy's files go to the object store once; a recorded bag comes back
# as bytes, since a cluster's workers share no disk with this process.
POLICY_FILES = ("run.json", "config.json", "policy_ema.safetensors")


def _init_ray_worker(files: dict[str, bytes], task: str, image_size: int) -> None:
    folder = unpack(files, Path(tempfile.mkdtemp(prefix="workbench-policy-")))
    try:
        _init_worker(str(folder), task, image_size)        # the policy is in memory once loaded
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _ray_trial(args: tuple[int, int | None, int | None, bool]) -> tuple[dict, dict | None, dict | None]:
    seed, action_steps, max_steps, record = args
    if not record:
        return (*_worker_trial((seed, action_steps, max_steps, None)), None)
    with tempfile.TemporaryDirectory(prefix="workbench-rollout-") as tmp:
        row, record_json = _worker_trial((seed, action_steps, max_steps, str(Path(tmp) / "episode")))
        return row, record_json, pack(Path(tmp) / "episode")


def _evaluate_on_ray(cfg: EvalConfig, seeds: list[int], paths: dict, size: int, done) -> None:
    files = {name: (Path(cfg.policy) / name).read_bytes() for name in POLICY_FILES
             if (Path(cfg.policy) / name).is_file()}
    with ray_pool(cfg.ray or None, min(cfg.workers, len(seeds)), _init_ray_worker, (cfg.task, size),
                  shared=files) as pool:
        jobs = [(s, cfg.action_steps, cfg.max_steps, paths[s] is not None) for s in seeds]
        for s, (row, record_json, bag) in zip(seeds, pool.map(_ray_trial, jobs)):     # in seed order
            if bag is not None:
                unpack(bag, paths[s])
            done(row, record_json, paths[s])


def evaluate(cfg: EvalConfig, progress: bool = True) -> dict:
    """Roll the policy out `cfg.trials` times; writes and returns the eval.json report."""
    from tqdm import tqdm

    from ..learn.train import load_policy
    policy = load_policy(cfg.policy)
    trained_on = policy.meta["task"]
    if trained_on != cfg.task:
        raise WorkbenchError(f"--task {cfg.task}: the policy {cfg.policy} was trained on {trained_on} data")
    task = load_task(cfg.task)
    if cfg.action_steps is not None and not 1 <= cfg.action_steps <= policy.config.horizon:
        raise WorkbenchError(f"--action-steps {cfg.action_steps} outside 1..{policy.config.horizon} (the horizon)")
    seeds = trial_seeds(cfg, policy.train_seeds)
    size = int(policy.meta["render"]["image_size"])
    limit = task.max_steps(WorldConfig().control_hz)
    if cfg.ray is not None:
        check_ray(cfg.ray or None)
    writer = None
    if cfg.record is not None:               # a recording folder: one policy, one setting, each seed once
        writer = DatasetWriter(cfg.record, {
            "task": cfg.task, "seed": seeds[0], "image_size": size,
            "image_format": policy.meta["render"]["image_format"], "recorded_by": "eval",
            "policy": str(Path(cfg.policy).resolve()), "policy_epochs": policy.meta["epochs_done"],
            "max_steps": min(cfg.max_steps or limit, limit),
            "action_steps": cfg.action_steps or policy.config.action_steps})
        try:
            writer.require_new_seeds(seeds)
        except WorkbenchError:
            writer.close()
            raise
    out = Path(cfg.out) if cfg.out is not None else Path(cfg.policy)
    out.mkdir(parents=True, exist_ok=True)
    logger = None
    if cfg.rerun or cfg.rerun_save:
        from ..data.rerun_log import RerunLogger
        logger = RerunLogger(spawn=cfg.rerun, save=cfg.rerun_save, app_id="workbench-eval", policy_views=True)
    rows: list[dict] = []
    bar = tqdm(total=len(seeds), desc=f"eval {cfg.task}", unit="trial", disable=not progress, dynamic_ncols=True)
    start = time.perf_counter()

    def done(row: dict, record_json: dict | None, path: Path | None) -> None:
        rows.append(row)
        if writer is not None:
            writer.add(path, record_json)
        bar.update(1)
        bar.set_postfix(success=f"{sum(r['success'] for r in rows)}/{len(rows)}")

    try:
        paths = {s: writer.tmp_path(s) if writer else None for s in seeds}
        if cfg.ray is not None:
            _evaluate_on_ray(cfg, seeds, paths, size, done)
        elif cfg.workers == 1 or len(seeds) == 1 or logger is not None:
            import torch
            threads = torch.get_num_threads()
            torch.set_num_threads(1)            # the same arithmetic as in the workers
            world = make_world(size)
            try:
                for k, s in enumerate(seeds):
                    done(*run_trial(world, task, policy, s, cfg.action_steps, cfg.max_steps, paths[s], logger, k),
                         paths[s])
            finally:
                world.close()
                torch.set_num_threads(threads)
        else:
            with worker_pool(min(cfg.workers, len(seeds)), _init_worker, (str(cfg.policy), cfg.task, size)) as pool:
                jobs = [(s, cfg.action_steps, cfg.max_steps, str(paths[s]) if paths[s] else None) for s in seeds]
                for s, (row, record_json) in zip(seeds, pool.map(_worker_trial, jobs)):
                    done(row, record_json, paths[s])
    finally:
        bar.close()
        if writer is not None:
            writer.close()
        if logger is not None:
            logger.close()
    inference = np.concatenate([r.pop("inference_ms") for r in rows])     # every prediction of every trial
    successes = sum(r["success"] for r in rows)
    report = {
        "task": cfg.task, "trials": len(rows), "successes": successes,
        "success_rate": round(successes / len(rows), 4), "policy": str(Path(cfg.policy).resolve()),
        "policy_obs": policy.meta["obs"], "epochs": policy.meta["epochs_done"],
        "action_steps": cfg.action_steps or policy.config.action_steps, "horizon": policy.config.horizon,
        "max_steps": min(cfg.max_steps or limit, limit), "seeds": [seeds[0], seeds[-1]], "split": splits_of(seeds),
        "workers": cfg.workers, "ray": cfg.ray,
        "wall_s": round(time.perf_counter() - start, 1),
        "inference_ms_median": round(float(np.median(inference)), 2),
        "inference_ms_p95": round(float(np.percentile(inference, 95)), 2),
        "recorded": str(cfg.record) if cfg.record else None,
        "per_trial": rows,
    }
    atomic_write_json(out / "eval.json", report)
    return report


# --- CI gate: a success floor and JUnit XML ---------------------------------------------------------

def below_floor(report: dict, min_success: float | None) -> str | None:
    """The line `eval --min-success` prints when the success rate is below the floor (else None)."""
    if min_success is None or report["success_rate"] >= min_success:
        return None
    return (f"success rate {report['success_rate']:.2f} ({report['successes']}/{report['trials']}) "
            f"below --min-success {min_success:.2f}")


def junit_xml(report: dict, min_success: float | None = None) -> bytes:
    """eval.json as JUnit XML: one test case per trial (a failed rollout is a failed test case
    carrying the trial's failure message), which CI systems show as test results."""
    failures = report["trials"] - report["successes"]
    suites = ET.Element("testsuites", name="workbench eval", tests=str(report["trials"]), failures=str(failures),
                        errors="0", time=f"{report['wall_s']:.2f}")
    suite = ET.SubElement(suites, "testsuite", name=f"workbench eval {report['task']}", tests=str(report["trials"]),
                          failures=str(failures), errors="0", skipped="0", time=f"{report['wall_s']:.2f}")
    props = ET.SubElement(suite, "properties")
    for name, value in (("policy", report["policy"]), ("task", report["task"]),
                        ("success_rate", report["success_rate"]), ("min_success", min_success),
                        ("seeds", f"{report['seeds'][0]}..{report['seeds'][1]}"), ("max_steps", report["max_steps"]),
                        ("action_steps", report["action_steps"])):
        if value is not None:
            ET.SubElement(props, "property", name=name, value=str(value))
    for t in report["per_trial"]:
        case = ET.SubElement(suite, "testcase", classname=report["task"], name=f"seed_{t['seed']}",
                             time=f"{t.get('wall_s', 0.0):.2f}")
        cprops = ET.SubElement(case, "properties")
        for key in ("seed", "steps", "success_step", "time_to_success_s", "contact_onset"):
            ET.SubElement(cprops, "property", name=key, value="-" if t.get(key) is None else str(t[key]))
        if not t["success"]:
            message = t.get("failure", "no success")
            failure = ET.SubElement(case, "failure", message=message, type="RolloutFailure")
            failure.text = f"{report['task']} seed {t['seed']}: {message}"
    ET.indent(suites)
    return ET.tostring(suites, encoding="utf-8", xml_declaration=True)


def write_junit(path: Path, report: dict, min_success: float | None = None) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(Path(path), junit_xml(report, min_success) + b"\n")
