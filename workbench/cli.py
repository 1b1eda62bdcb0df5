"""The `workbench` command line: one short function per verb; the library never parses argv."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from .utils.cliargs import (MAX_WORKERS, Parser, add_anchor_flag, add_random_shift_flag, add_ray_flag, add_rerun_flags,
                             dataset_dir, exit_code, float_range, int_range, out_dir, out_file, run_of, seed_int)
from .utils.errors import WorkbenchError
from .utils.streams import guard_streams


def _print_table(rows: list[dict]) -> None:
    keys = list(rows[0])
    widths = [max(len(k), *(len(str(r[k])) for r in rows)) for k in keys]
    print("  ".join(k.rjust(w) for k, w in zip(keys, widths)))
    for r in rows:
        print("  ".join(str(r[k]).rjust(w) for k, w in zip(keys, widths)))


def _cmd_tasks(args) -> int:
    from .tasks import load_task, task_names

    if args.name:
        task = load_task(args.name)
        print(f"{task.name} ({task.title}): {task.summary}; time limit {task.time_limit_s:g} s; defined in {task.path}")
        print(task.path.read_text())
        return 0
    tasks = {name: load_task(name) for name in task_names()}
    width = max(map(len, tasks), default=0)
    for name, task in tasks.items():
        print(f"{name:{width}s}  {task.title}: {task.summary} (time limit {task.time_limit_s:g} s)")
    return 0


def _cmd_collect(args) -> int:
    from .record.collect import CollectConfig, collect_scripted
    from .tasks import load_task
    from .tasks.seeds import split_of
    from .utils.display import require_display, require_viewer

    load_task(args.task)                      # unknown task: list the valid ones, exit 2
    if args.headless and args.device != "scripted":
        raise WorkbenchError(f"--headless needs --device scripted; --device {args.device} is operated in the window")
    if args.ray is not None and not args.headless:
        raise WorkbenchError("--ray records on Ray actors, headless: it needs --device scripted --headless")
    cfg = CollectConfig(task=args.task, out=args.out, episodes=args.episodes, device=args.device,
                        seed=args.seed, image_size=args.image_size, image_format=args.image_format,
                        workers=args.workers, keep_failures=args.keep_failures, rerun=args.rerun,
                        rerun_save=args.rerun_save, ray=args.ray, cameras=not args.no_cameras)
    if args.device != "scripted":
        require_display(f"--device {args.device}", "use --device scripted --headless")
    elif not args.headless:
        require_display("--device scripted without --headless", "add --headless")
    if args.rerun:
        require_viewer()
    first = split_of(args.seed)
    if first != "demonstrations":            # allowed (probe sets, studies), but never silently
        print(f"workbench collect: note: --seed {args.seed} lies in the {first} range (tasks/seeds.py); "
              "policies trained on these episodes cannot be evaluated on those placements", file=sys.stderr)
    if args.device == "scripted" and args.headless:
        summary = collect_scripted(cfg)
    else:
        from .teleop.session import collect_teleop
        summary = collect_teleop(cfg)
    print(collect_summary_line(summary))
    return 0


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def collect_summary_line(summary: dict) -> str:
    """What a collection left: episodes, and the takes not saved counted by why."""
    parts = [f"{summary['added']} added"]
    for key, noun, why in (("failures", "failed expert attempt", "discarded"),
                           ("discarded", "take", "discarded by the operator"),
                           ("aborted", "unsaved take", "aborted at exit")):
        if summary.get(key):
            parts.append(f"{_plural(summary[key], noun)} {why}")
    if summary.get("peak_rss_mib"):                  # a teleop session: what its two processes held
        parts.append(f"peak memory {summary['peak_rss_mib']:.0f} MiB + {summary['render_rss_mib'] or 0:.0f} MiB "
                     "render process")
    return f"{summary['out']}: {_plural(summary['episodes'], summary['task'] + ' episode')} ({', '.join(parts)})"


def _cmd_replay(args) -> int:
    from .data.replay import replay
    from .utils.display import require_viewer

    if args.png is not None:
        from .data.dataset import find_bags, load_dataset
        from .data.figure import episode_figure

        bags = find_bags(Path(args.dir))
        k = args.episode or 0
        if not 0 <= k < len(bags):
            raise WorkbenchError(f"--episode {k} out of range: {args.dir} holds episodes 0..{len(bags) - 1}")
        print(episode_figure(load_dataset(bags[k], images=True).episodes[0], args.png))
        return 0
    if args.rerun_save is None:
        require_viewer()
    replay(Path(args.dir), episode=args.episode, spawn=args.rerun_save is None, save=args.rerun_save)
    return 0


def _cmd_info(args) -> int:
    from .data.info import dataset_info, episode_rows, format_info, format_lerobot_info
    from .data.lerobot import is_lerobot_export, lerobot_info

    if is_lerobot_export(Path(args.dir)):
        info = lerobot_info(Path(args.dir))
        print(json.dumps(info, indent=1) if args.json else "\n".join(format_lerobot_info(info)))
        return 0
    info = dataset_info(Path(args.dir))
    if args.json:
        print(json.dumps(info, indent=1))
        return 0
    print("\n".join(format_info(info)))
    print()
    _print_table(episode_rows(info))
    return 0


def _cmd_export(args) -> int:
    from .data.info import human_bytes
    from .data.lerobot import ExportConfig, export_lerobot
    from .tasks import load_task, task_names

    known, summaries = set(task_names()), {}

    def task_text(name: str | None) -> str:
        """The task file's summary (each file read once); a task name no task file holds as it is;
        none: said so."""
        if name in known and name not in summaries:
            summaries[name] = load_task(name).summary
        return summaries.get(name) or name or "unspecified task (the bag has no /episode record)"

    s = export_lerobot(ExportConfig(source=Path(args.dir), out=args.out, fps=args.fps, repo_id=args.repo_id,
                                    sensor_history=args.sensor_history, overwrite=args.overwrite), task_text)
    left = f"; left out {len(s['skipped'])} bags (`workbench info {args.dir}` says why)" if s["skipped"] else ""
    print(f"{s['out']}: LeRobotDataset v3.0, {_plural(s['episodes'], 'episode')}, {s['frames']} frames at "
          f"{s['fps']} fps, {human_bytes(s['bytes'])}{left}; load it with "
          f"LeRobotDataset({s['repo_id']!r}, root={s['out']!r})")
    return 0


def _cmd_pretrain(args) -> int:
    from .learn.pretrain import pretrain
    from .utils.display import require_viewer

    if args.rerun:
        require_viewer()
    overrides = {"epochs": args.epochs} if args.epochs is not None else {}
    if args.anchor != "absolute":
        overrides["anchor"] = args.anchor
    s = pretrain(Path(args.data), args.method, args.out, preset=args.preset, seed=args.seed,
                 image_weights=Path(args.image_weights) if args.image_weights else None, rerun=args.rerun,
                 rerun_save=args.rerun_save, overrides=overrides, overwrite=args.overwrite, device=args.device)
    if s["method"] == "none":
        print(f"{s['out']}: untrained encoders saved (method none)")
    elif not s["checkpoint"]:
        print(f"{s['out']}: interrupted in epoch 1, before the first checkpoint: no encoders saved")
    else:
        print(f"{s['out']}: {s['method']} pretrained {s['epochs']} epochs; validation InfoNCE "
              f"{s['initial_val_loss']:.3f} at init (log batch = {s['log_val_batch']:.3f}) -> {s['best_val_loss']:.3f} "
              f"best at epoch {s['best_epoch']}" + (" (interrupted; best checkpoint kept)" if s["interrupted"] else ""))
    if s.get("image_encoder", "none") != "none":
        print(f"image encoder: {s['image_encoder']}")
    if s["interrupted"]:
        print(f"workbench pretrain: {s.get('stopped') or 'interrupted'}", file=sys.stderr)
        return 130
    return 0


def _cmd_train(args) -> int:
    from .learn.train import TrainingInterrupted, train
    from .utils.display import require_viewer

    if args.no_encoders and args.encoders:
        raise WorkbenchError("--encoders and --no-encoders exclude each other")
    if args.no_encoders and args.obs != "vision+sensors":
        raise WorkbenchError(f"--no-encoders applies to --obs vision+sensors; --obs {args.obs} has no fingertip tokens")
    if args.obs == "vision+sensors" and not (args.encoders or args.no_encoders):
        raise WorkbenchError("--obs vision+sensors needs --encoders RUN (a `workbench pretrain` run) or "
                             "--no-encoders (randomly initialised sensor encoders)")
    if args.resume and args.random_shift is not None:
        raise WorkbenchError("--random-shift applies to a new run; --resume continues with the run's own config")
    if args.rerun:
        require_viewer()
    overrides = {"random_shift": args.random_shift} if args.random_shift is not None else None
    try:
        s = train(Path(args.data), args.out, Path(args.encoders) if args.encoders else None, obs=args.obs,
                  preset=args.preset, seed=args.seed, epochs=args.epochs, resume=args.resume,
                  overwrite=args.overwrite, device=args.device, rerun=args.rerun, rerun_save=args.rerun_save,
                  overrides=overrides)
    except TrainingInterrupted as e:
        s = e.summary
        kept = (f"keeps the checkpoint of epoch {s['epochs']} of {s['of']} (--resume continues it)" if s["epochs"]
                else "has no checkpoint yet (interrupted in the first epoch)")
        print(f"workbench train: {s['stopped'] or 'interrupted'}; {s['out']} {kept}", file=sys.stderr)
        return 130
    speed = f", {s['steps_per_s']:.2f} steps/s" if s["steps_per_s"] else ""
    ranks = f" x {s['world_size']} {s['backend']} processes" if s["world_size"] > 1 else ""
    print(f"{s['out']}: {s['obs']} policy for {s['task']}, {s['epochs']} epochs on {s['samples']} samples "
          f"({s['parameters'] / 1e6:.2f} M parameters, {s['device']}{ranks}) in {s['seconds']:.0f} s{speed}, "
          f"peak memory {s['peak_rss_mib']:.0f} MiB; final loss {s['loss']:.4f}")
    return 0


def _cmd_eval(args) -> int:
    from .experiment.evaluate import EvalConfig, below_floor, evaluate, write_junit
    from .experiment.statistics import wilson_interval
    from .tasks.seeds import describe
    from .utils.display import require_viewer

    if args.rerun:
        require_viewer()
    cfg = EvalConfig(policy=Path(args.policy), task=args.task, trials=args.trials, seed=args.seed,
                     split=args.split, workers=args.workers, record=args.record, out=args.out, action_steps=args.action_steps,
                     max_steps=args.max_steps, rerun=args.rerun, rerun_save=args.rerun_save, ray=args.ray)
    r = evaluate(cfg)
    rows = [{"seed": t["seed"], "success": "yes" if t["success"] else "no", "steps": t["steps"],
             "contact": "-" if t["contact_onset"] is None else t["contact_onset"],
             "closed_cm": "-" if not t.get("closed") else f"{100 * t['closed']['xy_m']:.1f}",
             "held_s": t["held_s"],
             "t_success_s": "-" if t["time_to_success_s"] is None else t["time_to_success_s"],
             "infer_ms": t["inference_ms_median"]} for t in r["per_trial"]]
    if args.junit:                          # written before it is announced
        write_junit(args.junit, r, args.min_success)
    _print_table(rows)
    lo, hi = wilson_interval(r["successes"], r["trials"])
    print(f"{r['task']}: {r['successes']}/{r['trials']} successful ({100 * r['success_rate']:.0f} %, 95 % CI "
          f"{100 * lo:.0f}–{100 * hi:.0f} %), {describe(list(range(r['seeds'][0], r['seeds'][1] + 1)))}, inference median {r['inference_ms_median']:.1f} ms / p95 "
          f"{r['inference_ms_p95']:.1f} ms per chunk; wrote {Path(args.out or args.policy) / 'eval.json'}"
          + (f" and {args.junit}" if args.junit else ""))
    short = below_floor(r, args.min_success)
    if short:                              # a check that failed, not bad input: exit 1
        print(f"workbench eval: {short}", file=sys.stderr)
        return 1
    return 0


def _cmd_analyze(args) -> int:
    from .learn.probes import analyze, format_rows

    result = analyze(Path(args.encoders), Path(args.data), Path(args.holdout) if args.holdout else None, args.out)
    for note in result["notes"]:           # also in the output file and the table
        print(f"workbench analyze: note: {note}", file=sys.stderr)
    print(format_rows(result))
    print(f"wrote {args.out}")
    return 0


def _cmd_bench(args) -> int:
    from .experiment.bench import bench_experts, bench_policy, bench_pretrain, bench_sim

    if args.display:
        from .utils.display import require_display
        require_display("bench teleop --display", "run it without --display (SDL's dummy driver)")
    results = []
    if args.what in ("sim", "all"):
        results += bench_sim(steps=args.steps)
    if args.what in ("experts", "all"):
        results += bench_experts(episodes=args.episodes, workers=args.workers, tasks=args.tasks)
    if args.what in ("pretrain", "all"):
        results += bench_pretrain()
    if args.what in ("policy", "all"):
        results += bench_policy()
    if args.what in ("teleop", "all"):
        from .teleop.bench import bench_teleop, bench_teleop_memory
        results += bench_teleop(display=args.display) + [bench_teleop_memory(args.takes)]
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        sims = [r for r in results if "steps_per_s" in r and not r["name"].startswith("policy")]
        experts = [r for r in results if "success_rate" in r]
        learn = [{k: v for k, v in r.items() if k != "config"} for r in results if "samples_per_s" in r and "preset" in r]
        columns = ("name", "median_ms", "p95_ms", "steps_per_s", "samples_per_s", "parameters")
        policy = [{k: r.get(k, "") for k in columns} for r in results if r.get("name", "").startswith("policy")]
        teleop = [r for r in results if r.get("name", "").startswith("teleop ") and "fps" in r]
        memory = [r for r in results if r.get("name", "").startswith("teleop session")]
        for rows in (sims, experts, learn, policy, teleop, memory):
            if rows:
                _print_table(rows)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .experiment.command import add_run_parser
    from .sim.cameras import SIZE_RANGE
    from .tasks import task_list, task_name

    parser = Parser(
        prog="workbench",
        description="Teleoperation, data collection, PROPRA pretraining, diffusion-policy training and "
                    "rollout evaluation for a simulated UR5e with fingertip tactile and proximity sensors.")
    sub = parser.add_subparsers(dest="verb", metavar="COMMAND", required=True)
    tasks = sub.add_parser("tasks", help="list the tasks with one line each")
    tasks.add_argument("name", nargs="?", help="show one task's definition (objects, regions, thresholds)")
    collect = sub.add_parser("collect", help="collect demonstrations (keyboard, 3D mouse or scripted expert)")
    collect.add_argument("--task", type=task_name, required=True, help="task name (see `workbench tasks`)")
    collect.add_argument("--device", required=True, choices=["keyboard", "spacemouse", "scripted"])
    collect.add_argument("--episodes", type=int_range(1), required=True, help="episodes the folder should hold")
    collect.add_argument("--out", type=out_dir, required=True,
                         help="dataset folder (created, or topped up if it exists)")
    collect.add_argument("--seed", type=seed_int, default=0, help="seed of the first episode (default 0)")
    collect.add_argument("--headless", action="store_true",
                         help="no window (scripted device only; without it the window shows the expert at work)")
    collect.add_argument("--image-size", type=int_range(*SIZE_RANGE), default=224,
                         help=f"camera resolution, square, {SIZE_RANGE[0]}..{SIZE_RANGE[1]} (default 224)")
    collect.add_argument("--image-format", choices=["jpeg", "png"], default="jpeg")
    collect.add_argument("--workers", type=int_range(1, MAX_WORKERS), default=1,
                         help="scripted: parallel processes (default 1)")
    collect.add_argument("--keep-failures", action="store_true", help="scripted: also save failed episodes")
    collect.add_argument("--no-cameras", action="store_true",
                         help="scripted: record no camera images, only q_t, joints, actions and the fingertip "
                              "sensors (held-out demonstrations for `analyze`, whose probes read the fingertips "
                              "alone; half the time)")
    add_ray_flag(collect)
    add_rerun_flags(collect)
    replay = sub.add_parser("replay", help="replay a recorded episode into Rerun")
    replay.add_argument("dir", type=dataset_dir, help="dataset folder, folder of rosbag2 bags, or one bag")
    replay.add_argument("--episode", type=int_range(0), help="episode index (default: all)")
    replay.add_argument("--rerun-save", metavar="FILE.rrd", type=out_file,
                        help="write an .rrd file instead of spawning a viewer")
    replay.add_argument("--png", metavar="FILE.png", type=out_file,
                        help="instead of Rerun: a picture of one episode (--episode, default 0): both cameras "
                             "1 s before contact and at contact, and the tactile and proximity traces")
    info = sub.add_parser("info", help="summary of a dataset, a folder of robot bags or one bag")
    info.add_argument("dir", type=dataset_dir, help="dataset folder, folder of rosbag2 bags, one bag, or an export")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    exp = sub.add_parser("export", help="export a dataset or robot bags as a LeRobotDataset (format v3.0)")
    exp.add_argument("dir", type=dataset_dir, help="dataset folder, folder of rosbag2 bags, or one bag")
    exp.add_argument("--format", choices=["lerobot"], default="lerobot", help="the format to write (default lerobot)")
    exp.add_argument("--out", type=out_dir, required=True, help="the LeRobotDataset folder to write (new or empty)")
    exp.add_argument("--fps", type=int_range(1, 1000),
                     help="frame rate, a divisor of the data's control rate (default: the control rate)")
    exp.add_argument("--repo-id", help="the name to load it by, LeRobotDataset(REPO_ID, root=OUT) (default local/OUT)")
    exp.add_argument("--sensor-history", type=int_range(1, 1000), default=50,
                     help="fingertip samples per frame, the latest L at 100 Hz (default 50, the paper's; 1: latest)")
    exp.add_argument("--overwrite", action="store_true", help="replace the earlier export that --out holds")
    pre = sub.add_parser("pretrain", help="pretrain fingertip sensor encoders (PROPRA or a baseline)")
    pre.add_argument("--data", type=dataset_dir, required=True, help="dataset folder")
    pre.add_argument("--method", required=True, choices=["propra", "image", "image-pair", "none"])
    pre.add_argument("--out", type=out_dir, required=True, help="run folder to write (new or empty)")
    pre.add_argument("--overwrite", action="store_true", help="replace the run that --out holds")
    pre.add_argument("--preset", choices=["quick", "paper"], default="quick")
    pre.add_argument("--seed", type=seed_int, default=0)
    pre.add_argument("--epochs", type=int_range(1), help="override the preset's number of epochs")
    pre.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                     help="auto: CUDA (bf16 autocast) when present, else CPU")
    add_anchor_flag(pre)
    pre.add_argument("--image-weights", help="ImageNet ResNet-18 weights (torchvision names; .safetensors or .pt)")
    add_rerun_flags(pre)
    tr = sub.add_parser("train", help="train a diffusion policy")
    tr.add_argument("--data", type=dataset_dir, required=True, help="dataset folder (demonstrations)")
    tr.add_argument("--out", type=out_dir, required=True, help="run folder to write (new or empty)")
    tr.add_argument("--overwrite", action="store_true", help="replace the run that --out holds")
    enc = tr.add_mutually_exclusive_group()
    enc.add_argument("--encoders", type=run_of("pretrain"),
                     help="a `workbench pretrain` run: its sensor encoders and normaliser, fine-tuned")
    enc.add_argument("--no-encoders", action="store_true", help="randomly initialised sensor encoders")
    tr.add_argument("--obs", choices=["vision", "vision+sensors", "vision+oracle"], default="vision+sensors",
                    help="vision: cameras + q_t; vision+sensors: + tactile and proximity tokens (default); "
                         "vision+oracle: q_t with the true object poses (bags recorded with /objects/pose)")
    tr.add_argument("--preset", choices=["quick", "paper"], default="quick")
    tr.add_argument("--seed", type=seed_int, default=0)
    tr.add_argument("--epochs", type=int_range(1), help="override the preset's number of epochs")
    add_random_shift_flag(tr)
    tr.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    tr.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                    help="auto: CUDA (bf16 autocast) when present, else CPU")
    add_rerun_flags(tr)
    ev = sub.add_parser("eval", help="evaluate a policy by rollouts")
    ev.add_argument("--policy", type=run_of("train"), required=True, help="a `workbench train` run folder")
    ev.add_argument("--task", type=task_name, required=True, help="task name (the policy's own)")
    ev.add_argument("--trials", type=int_range(1), required=True, help="rollouts, one seed each")
    ev.add_argument("--split", choices=["validation", "test"], default="validation",
                    help="the protocol's seed range the trials come from: validation (1000-1999, for every "
                         "design and tuning decision; default) or test (2000-2999, for reported numbers)")
    ev.add_argument("--seed", type=seed_int, help="first trial seed (default: the start of --split's range)")
    ev.add_argument("--workers", type=int_range(1, MAX_WORKERS), default=1,
                    help="parallel processes (results identical to serial)")
    add_ray_flag(ev)
    ev.add_argument("--record", type=out_dir, help="write each rollout as an episode bag into this dataset folder")
    ev.add_argument("--out", type=out_dir, help="folder for eval.json (default: the policy's run folder)")
    ev.add_argument("--action-steps", type=int_range(1), help="actions executed per prediction (default: the run's, 8)")
    ev.add_argument("--max-steps", type=int_range(1), help="cap each trial at this many control steps (default: the "
                                                          "task's time limit)")
    ev.add_argument("--min-success", type=float_range(0.0, 1.0), metavar="R",
                    help="exit 1 (after writing eval.json) when the success rate is below R, 0..1: a CI gate")
    ev.add_argument("--junit", type=out_file, metavar="FILE.xml",
                    help="also write JUnit XML, one test case per trial (failed rollouts as failures)")
    add_rerun_flags(ev)
    ana = sub.add_parser("analyze", help="representation probes: time to contact, retrieval, holdout")
    ana.add_argument("--encoders", type=run_of("pretrain"), required=True, help="a `workbench pretrain` run folder")
    ana.add_argument("--data", type=dataset_dir, required=True, help="demonstration dataset folder")
    ana.add_argument("--holdout", type=dataset_dir, help="recordings of policy execution, probed without refitting")
    ana.add_argument("--out", type=out_file, required=True, help="JSON file to write")
    add_run_parser(sub)
    bench = sub.add_parser("bench", help="speed benchmarks")
    bench.add_argument("what", choices=["sim", "experts", "pretrain", "policy", "teleop", "all"],
                       help="sim: control steps/s; experts: scripted-expert success and episode statistics; "
                            "pretrain: training samples/s, loading share and peak memory; "
                            "policy: prediction latency (one core) and training samples/s; "
                            "teleop: the window's loop per image size, part by part, through a scripted take, "
                            "and a session's memory over --takes takes")
    bench.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    bench.add_argument("--steps", type=int_range(1), default=300,
                       help="sim: control steps per configuration (default 300)")
    bench.add_argument("--episodes", type=int_range(1), default=50, help="experts: seeds per task (default 50)")
    bench.add_argument("--workers", type=int_range(1, MAX_WORKERS), default=2, help="experts: processes (default 2)")
    bench.add_argument("--tasks", type=task_list, metavar="T[,T...]",
                       help="experts: all, all-real, ablation, all-sessions, all-shelf or comma-separated task names "
                            "(default: every task file)")
    bench.add_argument("--takes", type=int_range(1), default=50,
                       help="teleop: saved takes of the memory session (default 50)")
    bench.add_argument("--display", action="store_true",
                       help="teleop: draw into a window on $DISPLAY (e.g. under Xvfb), not SDL's dummy driver")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Exit codes: 0 done; 1 a check failed; 2 bad input or a fault, named on one stderr line;
    130 interrupted (finished work kept). Every verb's errors meet here: a WorkbenchError or an
    OSError (read-only, not a folder, full disk, a full stdout ...) is one line, never a traceback.
    SIGTERM (a cluster scheduler's preemption, `kill`) is handled as Ctrl-C from the first line on,
    so a killed `train` keeps a resumable checkpoint and its run folder says "interrupted", and an
    interrupt while the parser or a verb's imports load is the same one line. A closed stdout or
    stderr is replaced by /dev/null (`utils.streams`)."""
    guard_streams()
    signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    verb = None
    try:
        args = build_parser().parse_args(argv)
        verb = args.verb
        from .experiment.command import cmd_run
        commands = {"tasks": _cmd_tasks, "collect": _cmd_collect, "replay": _cmd_replay, "info": _cmd_info,
                    "export": _cmd_export, "pretrain": _cmd_pretrain, "train": _cmd_train, "eval": _cmd_eval,
                    "analyze": _cmd_analyze, "run": cmd_run, "bench": _cmd_bench}
        rc = commands[verb](args)
        sys.stdout.flush()                 # a full stdout is reported here, not by the interpreter at exit
        return rc
    except SystemExit as e:                # the parser's own exit: --help, or its one error line
        return e.code if isinstance(e.code, int) else 0
    except (WorkbenchError, OSError, KeyboardInterrupt) as e:
        return exit_code(verb, e)


def _terminate_as_interrupt(signum, frame):
    raise KeyboardInterrupt


if __name__ == "__main__":
    sys.exit(main())
