"""Running a `workbench run`: plan it, do each stage that is not done (timed into stages.json,
one progress bar for the plan), write the results; Ctrl-C stops it with the finished stages kept.
With `--ray` the stages are Ray tasks instead (`raystages`), the rest the same."""

from __future__ import annotations

import time
from pathlib import Path

from .config import RunConfig, RunInterrupted
from .plan import RunPlan, Stage
from .results import build_results, write_results
from .stages import execute
from .timings import book, read_stages

STATUS_NOTE = {"resume": " (resuming its checkpoint)", "redo": " (again: unfinished or stale)", "run": ""}


def run_experiment(cfg: RunConfig) -> dict:
    """Plan, check (nothing is created before the inputs are known good), run the stages that are
    not done, and write the results; returns results.json's content. Ctrl-C raises RunInterrupted
    naming the stage (finished stages are kept; the same call resumes)."""
    from tqdm import tqdm

    if cfg.ray is not None:
        from .raystages import run_on_ray
        return run_on_ray([cfg])[0]
    plan = RunPlan(cfg)
    stages, out = plan.stages, cfg.out
    start = time.perf_counter()
    with plan.run:
        timings = read_stages(out / "stages.json")
        recording = None
        if cfg.rerun or cfg.rerun_save:
            from .recording import RunRecording
            recording = RunRecording(cfg, plan.layout)
        todo = [s for s in stages if s.status != "skip"]
        bar = tqdm(total=max(sum(s.weight for s in todo), 1e-9), desc=f"run {cfg.task}", unit="s", leave=True,
                   disable=not cfg.progress, dynamic_ncols=True,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]{postfix}")
        bar.set_postfix_str(f"{len(todo)} of {len(stages)} stages to do")
        current = "logging the dataset"
        try:
            if recording is not None and not plan.collecting:
                recording.dataset(plan.layout.data)
            for k, stage in enumerate(stages, 1):
                current = stage.name
                if stage.status == "skip":
                    bar.write(f"[{k}/{len(stages)}] {stage.name}: done, skipped")
                else:
                    bar.write(f"[{k}/{len(stages)}] {stage.name}{STATUS_NOTE[stage.status]}")
                    bar.set_postfix_str(f"stage {todo.index(stage) + 1}/{len(todo)}: {stage.name}")
                    _timed(plan, stage, timings, out)
                    bar.update(stage.weight)
                if recording is not None:
                    recording.after(stage)
            current = "writing the results"
            results = build_results(cfg, plan, timings, stages, time.perf_counter() - start)
            write_results(out, results)
            if recording is not None:
                recording.results(out)
        except RunInterrupted:
            raise
        except KeyboardInterrupt:
            raise RunInterrupted(current) from None
        finally:
            bar.close()
            if recording is not None:
                recording.close()
        plan.run.finish()
    return results


def _timed(plan: RunPlan, stage: Stage, timings: dict, out: Path) -> None:
    """Execute one stage and book its seconds, also when it is interrupted."""
    t0 = time.perf_counter()
    try:
        execute(plan, stage)
    except KeyboardInterrupt:
        book(out, timings, stage, time.perf_counter() - t0, complete=False)
        raise RunInterrupted(stage.name) from None
    book(out, timings, stage, time.perf_counter() - t0, complete=True)
