"""`workbench run --tasks`: the grid as one command, locally and with every stage a Ray task (a
local Ray instance of 2 CPUs); the same seeds give the same results either way."""

import dataclasses
import json
from pathlib import Path

import pytest
from test_bad_input import assert_one_error, snapshot
from test_policy import TINY as TINY_POLICY
from test_pretrain import TINY as TINY_PRETRAIN

import workbench.experiment.raystages as raystages
from workbench.cli import main
from workbench.utils.fsio import read_json

TESTS = Path(__file__).resolve().parent
GRID = ["run", "--conditions", "vision,propra", "--episodes", "3", "--probe-episodes", "2", "--trials", "2",
        "--max-steps", "30", "--image-size", "16", "--workers", "2"]


def shrink_presets():
    """The quick presets at test_policy's and test_pretrain's tiny sizes; also Ray's worker setup hook."""
    import workbench.learn.pretrain as pt
    import workbench.learn.train as tr
    tr.PRESETS["quick"] = dataclasses.replace(tr.PRESETS["quick"], **TINY_POLICY, epochs=2)
    pt.PRESETS["quick"] = dataclasses.replace(pt.PRESETS["quick"], **TINY_PRETRAIN)


@pytest.fixture(scope="module")
def tiny_quick():
    import workbench.learn.pretrain as pt
    import workbench.learn.train as tr
    saved = tr.PRESETS["quick"], pt.PRESETS["quick"]
    shrink_presets()
    yield
    tr.PRESETS["quick"], pt.PRESETS["quick"] = saved


@pytest.fixture(scope="module")
def local_grid(tiny_quick, tmp_path_factory):
    out = tmp_path_factory.mktemp("grid") / "g"
    assert main(GRID + ["--tasks", "pick_cup,move_pen", "--out", str(out)]) == 0
    return out


def _outcomes(run: Path) -> dict:
    r = read_json(run / "results.json")
    return {(p["condition"], p["seed"]): p["outcomes"] for p in r["policies"]}


def test_the_grid_runs_every_task_and_tabulates_across_them(local_grid, capsys):
    g = read_json(local_grid / "results.json")
    assert g["tasks"] == ["pick_cup", "move_pen"] and g["conditions"] == ["vision", "propra"] and g["seeds"] == [0]
    assert read_json(local_grid / "run.json")["verb"] == "grid"
    for task in g["tasks"]:                        # each task a whole `workbench run` of its own
        r = read_json(local_grid / task / "results.json")
        assert r["task"] == task and read_json(local_grid / task / "run.json")["state"] == "complete"
        for c in g["conditions"]:
            assert g["success_pct"][c]["tasks"][task]["per_seed"] == r["success_pct"][c]["per_seed"]
    for c, row in g["success_pct"].items():        # the average: the tasks averaged within each seed
        per_task = [row["tasks"][t]["per_seed"][0] for t in g["tasks"]]
        assert row["average"]["per_seed"] == [round(sum(per_task) / 2, 1)]
        assert row["paper_average"] == {"vision": 30.4, "propra": 75.0}[c]
    assert set(g["ttc_r2"]) == {"propra", "untrained", "raw"} and set(g["ttc_r2"]["propra"]["tasks"]) == set(g["tasks"])
    assert g["ttc_r2"]["propra"]["paper"]["pick_cup"] == [0.694, 0.002]
    md = (local_grid / "results.md").read_text()
    assert "# workbench run: PickCup, MovePen" in md and "| | PickCup | MovePen | average |" in md
    assert "| PROPRA |" in md and "(75.0) |" in md and "## Table III" in md and "Not run: it needs the conditions" in md
    for name in ("success.png", "ttc.png"):
        assert (local_grid / "plots" / name).read_bytes()[:4] == b"\x89PNG"

    assert main(GRID + ["--tasks", "pick_cup,move_pen", "--out", str(local_grid)]) == 0     # again: all done
    printed = capsys.readouterr().out
    assert printed.count("done, skipped") == 2 * 8 and "| PROPRA |" in printed
    runs = read_json(local_grid / "results.json")["runs"].values()
    assert all(v["skipped"] == v["stages"] for v in runs)
    assert all(v["stages_s"] > 5 * v["wall_s"] for v in runs)      # the earlier attempt's time, not the re-print's


@pytest.fixture
def grid_ray(tiny_quick):
    """A local Ray instance for one test (one left running would serve a later test's `--ray ADDRESS`)."""
    import ray
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(TESTS)},
                          "worker_process_setup_hook": "test_grid.shrink_presets"})
    yield ray
    ray.shutdown()


def test_the_grid_on_ray_resumes_after_ctrl_c_and_equals_the_local_grid(local_grid, grid_ray, tmp_path, monkeypatch,
                                                                        capsys):
    """Every stage a Ray task: Ctrl-C after the first stage is done stops the others, the same
    command submits only what is left, and the tables equal the local run's, seed for seed."""
    out = tmp_path / "g"
    argv = GRID + ["--tasks", "pick_cup", "--out", str(out), "--ray"]
    real_book, booked = raystages.book, []

    def book_then_stop(*args, **kwargs):
        real_book(*args, **kwargs)
        booked.append(args[2].name)
        raise KeyboardInterrupt

    monkeypatch.setattr(raystages, "book", book_then_stop)
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert "workbench run: interrupted in " in err and "unfinished Ray stages" in err, err
    assert booked == ["collect 3 pick_cup episodes"] or booked == ["collect 2 held-out pick_cup episodes"], booked
    assert read_json(out / "run.json")["state"] == "interrupted"
    monkeypatch.setattr(raystages, "book", real_book)

    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"{booked[0]}: done, skipped" in printed and "stages submitted to Ray" in printed
    mine, local = read_json(out / "pick_cup" / "results.json"), read_json(local_grid / "pick_cup" / "results.json")
    assert mine["ray"] == "" and _outcomes(out / "pick_cup") == _outcomes(local_grid / "pick_cup")
    assert mine["success_pct"] == local["success_pct"]
    assert json.dumps(mine["probes"]["propra"]["ttc_r2"]) == json.dumps(local["probes"]["propra"]["ttc_r2"])
    eval_json = read_json(out / "pick_cup" / "policy" / "propra_s0" / "eval.json")
    assert eval_json["ray"] == ""                  # its rollouts ran in Ray actors
    assert read_json(out / "results.json")["ray"] == ""


def test_grid_bad_input_is_one_line_before_anything_is_created(tiny_dataset, tmp_path, capsys):
    single = tmp_path / "single"
    single.mkdir()
    (single / "run.json").write_text(json.dumps({"verb": "run", "state": "complete", "task": "pick_cup"}))
    before = snapshot(tmp_path)
    for args, expected in [
        (["--tasks", "pick_cup,nope"], "argument --tasks: unknown task 'nope'"),
        (["--tasks", "all-shelff"], "; or a group: all, all-real, ablation, all-sessions, all-shelf"),
        (["--tasks", ","], "argument --tasks: no task given; expected all, all-real, ablation, all-sessions, all-shelf "
                            "or a comma-separated list"),
        (["--tasks", "pick_cup,move_pen", "--data", str(tiny_dataset)], "--data is one task's dataset and --tasks "
                                                                         "names 2: omit --data"),
        (["--tasks", "pick_cup", "--ray", "127.0.0.1:9"], "--ray 127.0.0.1:9: no Ray cluster answers there"),
        (["--task", "pick_cup", "--ray", "--rerun-save", str(tmp_path / "x.rrd")],
         "--ray and --rerun/--rerun-save exclude each other"),
        (["--tasks", "pick_cup", "--conditions", "all,vision"], "unknown condition 'all'"),
        (["--tasks", "pick_cup", "--out", str(single)], f"--out {single} holds the run of one task (`workbench "
                                                        "run --task`), not a grid"),
    ]:
        rc = main(["run", *args] + ([] if "--out" in args else ["--out", str(tmp_path / "g")]))
        assert_one_error(rc, capsys.readouterr().err, "run", expected)
    assert snapshot(tmp_path) == before
