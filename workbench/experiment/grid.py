"""`workbench run --tasks A,B,... --out DIR`: the paper's grid (tasks × --conditions × --seeds) as
one command.

    DIR/run.json                 the grid's marker: verb "grid", its tasks
    DIR/<task>/                  one `workbench run` per task, with its own tables (resumable alone too)
    DIR/results.json, results.md Tables I-III across the tasks: mean ± SD over seeds, the average column
    DIR/plots/success.png        success per task and condition; plots/ttc.png with a pretraining condition

Every task's run is planned and checked before anything is created. Locally the tasks run one
after another, each as `workbench run --task` runs it; with --ray every stage of every task is a
Ray task (`raystages`). Either way the same command again skips what is done and resumes the rest.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from ..utils.errors import WorkbenchError
from ..utils.runs import RunFolder, read_marker
from .config import RunConfig, RunInterrupted
from .grid_results import grid_results, write_grid_results
from .plan import RunPlan
from .run import run_experiment


def _per_task_file(path: Path | None, task: str) -> Path | None:
    """--rerun-save FILE.rrd with several tasks: FILE_<task>.rrd, one recording per task's run."""
    return None if path is None else Path(path).with_name(f"{Path(path).stem}_{task}{Path(path).suffix}")


def task_configs(template: RunConfig, tasks: list[str]) -> list[RunConfig]:
    """Each task's `workbench run`, in DIR/<task>, with the grid's settings."""
    if template.data is not None and len(tasks) > 1:
        raise WorkbenchError(f"--data is one task's dataset and --tasks names {len(tasks)}: omit --data "
                             "(each task collects its own demonstrations)")
    return [dataclasses.replace(template, task=t, out=template.out / t,
                                rerun_save=_per_task_file(template.rerun_save, t)) for t in tasks]


def run_grid(template: RunConfig, tasks: list[str]) -> dict:
    """Run (or resume) every task's `workbench run` and write the tables across them; returns
    DIR/results.json's content. Ctrl-C raises RunInterrupted naming the task and stage."""
    cfgs = task_configs(template, tasks)
    marker = read_marker(template.out) if template.out.is_dir() else None
    if marker is not None and marker["verb"] != "grid":
        held = "the run of one task (`workbench run --task`)" if marker["verb"] == "run" else f"a {marker['verb']} run"
        raise WorkbenchError(f"--out {template.out} holds {held}, not a grid (`workbench run --tasks`); "
                             "choose another --out")
    folder = RunFolder(template.out, "grid", resume=True, info={"tasks": tasks})
    for cfg in cfgs:
        RunPlan(cfg)                     # every task's inputs and folder checked before anything is created
    start = time.perf_counter()
    with folder:
        if template.ray is not None:
            from .raystages import run_on_ray
            results = run_on_ray(cfgs)
        else:
            results = []
            for k, cfg in enumerate(cfgs, 1):
                if cfg.progress:
                    print(f"grid {k}/{len(cfgs)}: {cfg.task}", flush=True)
                try:
                    results.append(run_experiment(cfg))
                except RunInterrupted as e:
                    raise RunInterrupted(f"{cfg.task}: {e.stage}") from None
        r = grid_results(results, time.perf_counter() - start, template.ray)
        write_grid_results(template.out, r)
        folder.finish()
    return r
