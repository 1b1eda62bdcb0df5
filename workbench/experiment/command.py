"""The `workbench run` verb: its arguments and what it prints. `--task T` runs one task's
experiment (`run`); `--tasks A,B,...` the grid across tasks (`grid`); `--ray` puts the stages on
Ray (`raystages`)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..tasks import task_list, task_name
from ..utils.cliargs import (MAX_WORKERS, add_anchor_flag, add_random_shift_flag, add_ray_flag, add_rerun_flags,
                              dataset_dir, int_range, out_dir)
from .config import EXTRA, ORDER, PROBE_EPISODES, TRIALS, RunConfig, RunInterrupted, parse_conditions


def add_run_parser(sub) -> None:
    from ..sim.cameras import SIZE_RANGE
    run = sub.add_parser("run", help="collect, pretrain, train and evaluate every condition for a task, or for "
                                     "several (the grid); the paper's tables (resumable)")
    which = run.add_mutually_exclusive_group(required=True)
    which.add_argument("--task", type=task_name, help="task name (see `workbench tasks`)")
    which.add_argument("--tasks", type=task_list, metavar="T[,T...]",
                       help="the grid: all (the paper's four clean scenes), all-real (their realistic variants), "
                            "ablation (the variants' mechanisms one at a time), all-sessions (the variants with "
                            "their demonstrations recorded on one day), all-shelf (the variants seen from above, the "
                            "object on a stand), or comma-separated task names; "
                            "each task's run in OUT/<task>, the tables across tasks in OUT")
    run.add_argument("--out", type=out_dir, required=True,
                     help="the run's folder (created; the same command on it again resumes it)")
    run.add_argument("--preset", choices=["quick", "paper"], default="quick")
    run.add_argument("--conditions", type=parse_conditions, default=("propra",), metavar="C[,C...]",
                     help=f"all (the paper's five), or comma-separated, of: {', '.join(ORDER + EXTRA)} (default "
                          "propra; oracle: the policy also sees the true object poses, an upper bound)")
    run.add_argument("--seeds", type=int_range(1), default=1,
                     help="seeds 0..N-1, each pretraining and policy (default 1; the paper: 3)")
    run.add_argument("--trials", type=int_range(1), default=TRIALS,
                     help=f"rollouts per policy on the test range, seeds 2000.. (default {TRIALS}: resolves a "
                          "20-point paired difference with 80 %% power)")
    run.add_argument("--validation-trials", type=int_range(0), default=0,
                     help="also this many rollouts per policy on the validation range, seeds 1000.. (default 0)")
    run.add_argument("--probe-episodes", type=int_range(2), default=PROBE_EPISODES,
                     help=f"held-out demonstrations (seeds 3000..) the probes are fitted and scored on "
                          f"(default {PROBE_EPISODES})")
    run.add_argument("--image-weights",
                     help="ImageNet ResNet-18 weights for the image-anchor conditions (default: random init)")
    run.add_argument("--data", type=dataset_dir,
                     help="a dataset of --task to use (default: collect --episodes scripted ones into OUT/data)")
    run.add_argument("--episodes", type=int_range(1), help="demonstrations to collect (default 50)")
    run.add_argument("--image-size", type=int_range(*SIZE_RANGE),
                     help="camera resolution of the collected data (default 96 with --preset quick, 224 with paper)")
    run.add_argument("--epochs", type=int_range(1), help="policy epochs (default: the preset's)")
    run.add_argument("--pretrain-epochs", type=int_range(1), help="pretraining epochs (default: the preset's)")
    add_random_shift_flag(run)
    add_anchor_flag(run)
    run.add_argument("--max-steps", type=int_range(1), help="cap each rollout at this many control steps")
    run.add_argument("--workers", type=int_range(1, MAX_WORKERS), default=2,
                     help="processes (Ray actors with --ray) for collection and rollouts (default 2)")
    add_ray_flag(run, "every stage a Ray task, the episodes Ray actors")
    add_rerun_flags(run)


def cmd_run(args) -> int:
    from ..utils.display import require_viewer
    from ..utils.raypool import check as check_ray
    from .report import summary_lines

    if args.rerun:
        require_viewer()
    cfg = RunConfig(task=args.task or args.tasks[0], out=args.out, preset=args.preset, conditions=args.conditions,
                    seeds=args.seeds, trials=args.trials, validation_trials=args.validation_trials,
                    probe_episodes=args.probe_episodes, image_weights=Path(args.image_weights) if args.image_weights
                    else None, data=Path(args.data) if args.data else None, episodes=args.episodes,
                    image_size=args.image_size, epochs=args.epochs, pretrain_epochs=args.pretrain_epochs,
                    random_shift=args.random_shift,
                    anchor=args.anchor, max_steps=args.max_steps, workers=args.workers, rerun=args.rerun,
                    rerun_save=args.rerun_save, ray=args.ray)
    if cfg.ray is not None:
        check_ray(cfg.ray or None)             # the extra and the address, before anything is created
    try:
        if args.tasks:
            from .grid import run_grid
            g = run_grid(cfg, args.tasks)
        else:
            from .run import run_experiment
            results = run_experiment(cfg)
    except RunInterrupted as e:
        print(f"workbench run: interrupted in {e.stage}; finished stages are kept in {args.out}: "
              "run the same command again to resume", file=sys.stderr)
        return 130
    if args.tasks:
        from .grid_results import success_table
        m, sec = divmod(int(round(g["wall_s"])), 60)
        print(f"workbench run {', '.join(args.tasks)} ({cfg.preset}) in {m} min {sec} s; success in %, mean ± SD "
              "over seeds (the paper's real robot):")
        print("\n".join(success_table(g)))
    else:
        print("\n".join(summary_lines(results)))
    print(f"wrote {args.out / 'results.json'}, {args.out / 'results.md'} and {args.out / 'plots'}/")
    return 0
