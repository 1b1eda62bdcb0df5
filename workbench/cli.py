"""The `workbench` command line: one short function per verb; the library never parses argv."""

from __future__ import annotations

import argparse
import json
import sys

from .errors import WorkbenchError

NOT_BUILT = {
    "tasks": 3, "collect": 4, "replay": 4, "pretrain": 5, "analyze": 5,
    "train": 6, "eval": 6, "run": 7,
}


def _cmd_bench(args) -> int:
    from .bench import bench_sim

    if args.what in ("pretrain", "policy"):
        return _not_built(f"bench {args.what}", 5 if args.what == "pretrain" else 6)
    results = bench_sim(steps=args.steps)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(f"{'configuration':32s} {'steps/s':>9s} {'x real time':>12s}")
        for r in results:
            print(f"{r['name']:32s} {r['steps_per_s']:9.1f} {r['realtime_factor']:12.2f}")
    return 0


def _not_built(verb: str, issue: int) -> int:
    print(f"workbench {verb}: not built yet (planned in issue {issue})", file=sys.stderr)
    return 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="workbench",
        description="Teleoperation, data collection, PROPRA pretraining, diffusion-policy training and "
                    "rollout evaluation for a simulated UR5e with fingertip tactile and proximity sensors.")
    sub = parser.add_subparsers(dest="verb", metavar="COMMAND", required=True)
    sub.add_parser("tasks", help="list the tasks with one line each")
    sub.add_parser("collect", help="collect demonstrations (keyboard, 3D mouse or scripted expert)")
    sub.add_parser("replay", help="replay a recorded episode into Rerun")
    sub.add_parser("pretrain", help="pretrain fingertip sensor encoders (PROPRA or a baseline)")
    sub.add_parser("train", help="train a diffusion policy")
    sub.add_parser("eval", help="evaluate a policy by rollouts")
    sub.add_parser("analyze", help="representation probes: time to contact, retrieval, holdout")
    sub.add_parser("run", help="train and evaluate every condition for a task, print the paper's tables")
    bench = sub.add_parser("bench", help="speed benchmarks")
    bench.add_argument("what", choices=["sim", "pretrain", "policy", "all"])
    bench.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    bench.add_argument("--steps", type=int, default=300, help="control steps per configuration (default 300)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.verb == "bench":
            return _cmd_bench(args)
        return _not_built(args.verb, NOT_BUILT[args.verb])
    except WorkbenchError as e:
        print(f"workbench {args.verb}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"workbench {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
