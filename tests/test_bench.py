"""Every `bench` verb at tiny sizes, so a benchmark can never break silently (`bench policy` once
ended in a KeyError for weeks). Figures are not checked here: speed targets live in the benches."""

import json

from workbench.cli import main
from workbench.experiment.bench import bench_experts, bench_policy, bench_pretrain


def test_bench_sim_runs_every_configuration(capsys):
    assert main(["bench", "sim", "--steps", "2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 4 and all(r["steps_per_s"] > 0 for r in rows)


def test_bench_experts_pretrain_and_policy_run_at_tiny_sizes():
    (expert,) = bench_experts(episodes=1, workers=1, tasks=["pick_cup"])
    assert expert["task"] == "pick_cup" and expert["episodes"] == 1
    pretrain = bench_pretrain(steps=1, presets=("quick",))
    assert [r["method"] for r in pretrain] == ["propra", "image"] and all(r["samples_per_s"] > 0 for r in pretrain)
    predict, fit = bench_policy(predictions=1, train_steps=1, presets=("quick",))
    assert predict["median_ms"] > 0 and fit["samples_per_s"] > 0 and predict["parameters"] == fit["parameters"]


def test_bench_teleop_times_a_whole_take_through_contact():
    from workbench.teleop.bench import bench_teleop
    (row,) = bench_teleop(sizes=(16,))
    assert row["name"] == "teleop 16 px" and row["frames"] > 200 and row["fps_in_contact"] is not None
    assert all(row[f"{part}_ms"] > 0 for part in ("world_step", "bag_write", "hud_draw"))
