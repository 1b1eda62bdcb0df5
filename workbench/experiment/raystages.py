"""`workbench run --ray [ADDRESS]`: every stage of one or more runs (a grid's tasks) is a Ray task,
started when the stages it depends on are done (their results are its arguments), so stages that
do not depend on each other, and different tasks' stages, run side by side on the cluster.

    collect, eval, validate   a coordinating task (no CPU of its own) whose episodes are Ray
                              actors of one CPU each, as `collect --ray` and `eval --ray` run them
    pretrain, train, analyze  the driver's torch thread count in CPUs (at most the largest
                              node's), so the arithmetic is the local run's; one GPU each for
                              pretrain and train where the cluster has GPUs

The plan, the checks and the markers are `workbench run`'s: a stage found done is not submitted,
and after any interruption the same command submits what is left. The stages read and write
--out themselves, so on a cluster it must be a folder every node mounts; a stage that does not
find it says so. Ctrl-C cancels the submitted stages (a training stage keeps its last checkpoint
and is resumed next time); a stage that fails stops the run with its error.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import socket
import time
from pathlib import Path

from ..utils.errors import WorkbenchError, one_line
from ..utils.raypool import connect
from .config import RunConfig, RunInterrupted
from .plan import RunPlan, Stage
from .results import build_results, write_results
from .timings import book, read_stages

CANCEL_WAIT_S = 60.0      # how long cancelled stages may take to stop (a training stage saves its checkpoint)
FANNED_OUT = ("collect", "eval", "validate")     # their episodes are Ray actors of their own


def _execute(plan: RunPlan, index: int, threads: int, *done_before) -> dict:
    """One stage of `plan`, in a Ray worker; `done_before` are the results of the stages it needs."""
    import torch

    from .stages import execute
    if not (plan.cfg.out / "run.json").is_file():
        raise WorkbenchError(f"--out {plan.cfg.out} is not visible on Ray node {socket.gethostname()}: the stages "
                             "of `run --ray` write it themselves, so it must be a folder every node mounts")
    torch.set_num_threads(threads)
    t0 = time.perf_counter()
    execute(plan, plan.stages[index])
    return {"seconds": time.perf_counter() - t0, "notes": plan.notes}


def _resources(stage: Stage, threads: int, gpus: bool) -> dict:
    if stage.kind in FANNED_OUT:
        return {"num_cpus": 0}
    return {"num_cpus": threads, "num_gpus": 1 if gpus and stage.kind in ("pretrain", "train") else 0}


def _shipped(plan: RunPlan) -> RunPlan:
    """The plan as the workers get it: no folder lock, no progress bars (their output goes nowhere)."""
    shipped = copy.copy(plan)
    shipped.cfg = dataclasses.replace(plan.cfg, progress=False)
    return shipped


def _label(plan: RunPlan, stage: Stage, several: bool) -> str:
    return f"{plan.cfg.task}: {stage.name}" if several else stage.name


def run_on_ray(cfgs: list[RunConfig]) -> list[dict]:
    """Every stage of every run in `cfgs` (their --out folders distinct) on the Ray cluster of
    cfgs[0].ray; returns each run's results.json content, in order."""
    from tqdm import tqdm

    def absolute(p):              # a Ray worker's working folder is not the driver's
        return None if p is None else Path(p).resolve()
    cfgs = [dataclasses.replace(c, out=absolute(c.out), data=absolute(c.data), image_weights=absolute(c.image_weights))
            for c in cfgs]
    plans = [RunPlan(cfg) for cfg in cfgs]            # every check before anything is created
    ray, started = connect(cfgs[0].ray or None)
    several = len(plans) > 1
    try:
        with contextlib.ExitStack() as stack:
            for plan in plans:
                stack.enter_context(plan.run)
            start = time.perf_counter()
            timings = [read_stages(plan.cfg.out / "stages.json") for plan in plans]
            pending = _submit(ray, plans)
            total = sum(stage.weight for _, _, stage in pending.values())
            bar = tqdm(total=max(total, 1e-9), desc="run on Ray", unit="s", disable=not cfgs[0].progress,
                       dynamic_ncols=True, bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]{postfix}")
            for plan in plans:
                for stage in plan.stages:
                    if stage.status == "skip":
                        bar.write(f"{_label(plan, stage, several)}: done, skipped")
            bar.write(f"{len(pending)} of {sum(len(p.stages) for p in plans)} stages submitted to Ray")
            try:
                _wait(ray, pending, plans, timings, bar, several)
            except KeyboardInterrupt:
                unfinished = [_label(plans[k], s, several) for k, _, s in pending.values()]
                _cancel(ray, list(pending))
                shown = ", ".join(unfinished[:3]) + (", ..." if len(unfinished) > 3 else "")
                raise RunInterrupted(f"{len(unfinished)} unfinished Ray stages ({shown})") from None
            except BaseException:
                _cancel(ray, list(pending))
                raise
            finally:
                bar.close()
            results = []
            for plan, t in zip(plans, timings):
                r = build_results(plan.cfg, plan, t, plan.stages, time.perf_counter() - start)
                r["ray"] = cfgs[0].ray
                write_results(plan.cfg.out, r)
                plan.run.finish()
                results.append(r)
            return results
    finally:
        if started:
            ray.shutdown()


def _submit(ray, plans: list[RunPlan]) -> dict:
    """Each stage to do as a Ray task, its dependencies' results as its arguments; returns
    {ref: (plan index, plan, stage)}."""
    import torch
    nodes = [n["Resources"].get("CPU", 0) for n in ray.nodes() if n.get("Alive")]
    threads = max(1, min(torch.get_num_threads(), int(max(nodes, default=1))))
    gpus = ray.cluster_resources().get("GPU", 0) >= 1
    remote = ray.remote(max_retries=0)(_execute)       # a lost stage is found unfinished by the next run
    refs, pending = {}, {}
    for k, plan in enumerate(plans):
        shipped = ray.put(_shipped(plan))
        for index, stage in enumerate(plan.stages):
            if stage.status == "skip":
                continue
            needs = [refs[id(d)] for d in stage.deps if d is not None and id(d) in refs]
            ref = remote.options(name=f"{plan.cfg.task} {stage.name}", **_resources(stage, threads, gpus)).remote(
                shipped, index, threads, *needs)
            refs[id(stage)] = ref
            pending[ref] = (k, plan, stage)
    return pending


def _wait(ray, pending: dict, plans: list[RunPlan], timings: list[dict], bar, several: bool) -> None:
    """Book each stage as it finishes; the first that fails is raised (a WorkbenchError naming it)."""
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
        for ref in done:
            k, plan, stage = pending.pop(ref)
            try:
                result = ray.get(ref)
            except ray.exceptions.RayTaskError as e:
                cause = e.cause if isinstance(e.cause, BaseException) else None
                if isinstance(cause, KeyboardInterrupt):
                    raise KeyboardInterrupt from None
                if isinstance(cause, (WorkbenchError, OSError)):
                    raise WorkbenchError(f"{_label(plan, stage, several)}: {one_line(str(cause))}") from None
                raise
            except ray.exceptions.RayError as e:        # a worker or node lost: what finished is kept
                raise WorkbenchError(f"{_label(plan, stage, several)}: Ray lost the stage ({type(e).__name__}: "
                                     f"{one_line(str(e))[:200]}); run the same command again to resume") from None
            book(plan.cfg.out, timings[k], stage, result["seconds"], complete=True)
            plan.notes += result["notes"]
            bar.update(min(stage.weight, bar.total - bar.n))     # float sums in another order: never past 100 %
            bar.write(f"{_label(plan, stage, several)}: done in {result['seconds']:.0f} s")


def _cancel(ray, refs: list) -> None:
    """Stop submitted stages: a running one gets a KeyboardInterrupt (as Ctrl-C would), then, if
    it has not stopped within CANCEL_WAIT_S, its worker is killed."""
    if not refs:
        return
    for ref in refs:
        ray.cancel(ref)
    _, left = ray.wait(refs, num_returns=len(refs), timeout=CANCEL_WAIT_S)
    for ref in left:
        ray.cancel(ref, force=True)
