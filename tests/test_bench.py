"""Every `bench` verb at tiny sizes, so a benchmark can never break silently (`bench policy` once
ended in a KeyError for weeks). Figures are not checked here: speed targets live in the benches."""

import json

import pytest

from workbench.cli import main
from workbench.experiment.bench import bench_experts, bench_policy, bench_pretrain


def test_bench_sim_runs_every_configuration(capsys):
    assert main(["bench", "sim", "--steps", "2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 6 and all(r["steps_per_s"] > 0 for r in rows)        # names: test_cli


def test_bench_sim_expert_take_reaches_contact():
    from workbench.experiment.bench import expert_take
    assert expert_take(16, 400, 0)["steps_in_contact"] > 50


def test_bench_experts_pretrain_and_policy_run_at_tiny_sizes():
    (expert,) = bench_experts(episodes=1, workers=1, tasks=["pick_cup"])
    assert expert["task"] == "pick_cup" and expert["episodes"] == 1
    pretrain = bench_pretrain(steps=1, presets=("quick",))
    assert [r["method"] for r in pretrain] == ["propra", "image"] and all(r["samples_per_s"] > 0 for r in pretrain)
    predict, fit = bench_policy(predictions=1, train_steps=1, presets=("quick",))
    assert predict["median_ms"] > 0 and fit["samples_per_s"] > 0 and predict["parameters"] == fit["parameters"]
    assert fit["samples_per_s"] == pytest.approx(fit["steps_per_s"] * 64, rel=0.02)     # the quick batch


def test_bench_teleop_times_a_whole_take_through_contact():
    from workbench.teleop.bench import bench_teleop
    rows = bench_teleop(sizes=(16,))
    assert [r["name"] for r in rows] == ["teleop 16 px", "teleop 16 px, render process"]
    for row in rows:
        assert row["frames"] > 200 and row["fps_in_contact"] is not None
        assert all(row[f"{part}_ms"] > 0 for part in ("world_step", "bag_write", "hud_draw"))
    assert rows[0]["frames"] == rows[1]["frames"]              # the same take either way


def test_bench_teleop_memory_samples_a_whole_session():
    from workbench.teleop.bench import bench_teleop_memory
    row = bench_teleop_memory(takes=2, size=16, every=20)
    assert row["name"] == "teleop session 16 px, 2 takes" and row["frames"] > 400
    assert min(row["rss_first_tenth_mib"], row["peak_rss_mib"], row["render_process_rss_mib"]) > 0
