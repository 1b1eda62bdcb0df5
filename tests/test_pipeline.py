"""`workbench run` (the one-command pipeline) and `workbench eval`'s CI gate (--min-success, --junit)."""

import dataclasses
import json
import re
import subprocess
import time
import xml.etree.ElementTree as ET

import pytest
from test_bad_input import assert_one_error, error_lines, snapshot
from test_policy import TINY as TINY_POLICY
from test_pretrain import TINY as TINY_PRETRAIN

import workbench.learn.pretrain as pt
import workbench.learn.train as tr
from workbench.cli import main
from workbench.data.dataset import load_dataset
from workbench.experiment.results import failure_summary, mean_sd
from workbench.utils.fsio import read_json
from workbench.utils.runs import RunFolder


@pytest.fixture
def tiny_presets(monkeypatch):
    """The quick presets shrunk to test_policy's and test_pretrain's tiny sizes (epochs included)."""
    monkeypatch.setattr(tr, "PRESETS", {**tr.PRESETS, "quick": dataclasses.replace(tr.PRESETS["quick"],
                                                                                   **TINY_POLICY, epochs=2)})
    monkeypatch.setitem(pt.PRESETS, "quick", dataclasses.replace(pt.PRESETS["quick"], **TINY_PRETRAIN))


def recorded_entities(rrd) -> set[str]:
    """The entity paths an .rrd file holds (`rerun rrd print`, the CLI beside the interpreter)."""
    from workbench.utils.display import viewer_executable
    exe = viewer_executable()
    if exe is None:
        pytest.skip("no rerun executable to read the recording")
    printed = subprocess.run([str(exe), "rrd", "print", str(rrd)], capture_output=True, text=True, check=True).stdout
    return set(re.findall(r" - (/\S+) - data columns", printed))


def _interrupt_first_policy_after_epoch_1(monkeypatch) -> None:
    real_save, saved = tr._save_checkpoint, []

    def save_then_stop(*args, **kwargs):          # Ctrl-C right after the first policy's first epoch
        real_save(*args, **kwargs)
        saved.append(1)
        if len(saved) == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(tr, "_save_checkpoint", save_then_stop)


def test_run_resumes_after_ctrl_c_writes_the_tables_and_skips_what_is_done(tiny_presets, tiny_dataset, tmp_path,
                                                                           monkeypatch, capsys):
    """One condition on the tiny dataset: Ctrl-C in training, the same command resumes it; the
    results, the plots and one recording of every stage; a third run finds every stage done."""
    out, rrd = tmp_path / "run", tmp_path / "run.rrd"
    argv = ["run", "--task", "pick_cup", "--conditions", "none", "--trials", "2", "--max-steps", "30",
            "--validation-trials", "1", "--data", str(tiny_dataset), "--out", str(out)]
    _interrupt_first_policy_after_epoch_1(monkeypatch)
    assert main(argv + ["--rerun-save", str(rrd)]) == 130
    lines = error_lines(capsys.readouterr().err)
    assert lines == [f"workbench run: interrupted in train none s0; finished stages are kept in {out}: "
                     "run the same command again to resume"], lines
    marker = read_json(out / "run.json")
    assert marker["verb"] == "run" and marker["state"] == "interrupted" and marker["task"] == "pick_cup"
    assert read_json(out / "policy" / "none_s0" / "run.json")["state"] == "interrupted"
    assert not (out / "results.json").exists()

    assert main(argv + ["--rerun-save", str(rrd)]) == 0                 # the same command resumes
    printed = capsys.readouterr().out
    r = read_json(out / "results.json")
    assert {s["stage"]: s["status"] for s in r["stages"]} == {"train none s0": "resumed", "eval none s0": "done",
                                                              "validate none s0": "done"}
    assert len(read_json(out / "policy" / "none_s0" / "curve.json")["epochs"]) == 2     # continued, not restarted
    assert r["task"] == "pick_cup" and r["conditions"] == ["none"] and r["seeds"] == [0] and r["epochs"] == 2
    assert r["trials"] == 2 and r["max_steps"] == 30 and r["eval_seeds"] == [2000, 2001]   # the test range
    assert r["eval_split"] == "test"
    assert r["data"] == {"path": str(tiny_dataset), "episodes": 3, "collected": False, "probe": None,
                         "probe_episodes": None}            # a --data outside the run folder: as given
    (p,) = r["policies"]
    assert p["policy"] == "policy/none_s0" and p["rollouts"] == "rollouts/none_s0"     # relative to the run
    assert p["validation"]["trials"] == 1 and p["validation"]["seeds"] == [1000, 1000]
    assert read_json(out / "validation" / "none_s0" / "eval.json")["split"] == "validation"
    lo, hi = p["wilson95_pct"]
    assert 0 <= lo <= 100 * p["success_rate"] <= hi <= 100 and hi - lo > 50     # 2 trials: a wide interval
    assert (p["condition"], p["seed"], p["trials"], p["epochs"]) == ("none", 0, 2, 2)
    assert p["train_s"] > 0 and p["eval_s"] > 0 and p["success_rate"] == p["successes"] / 2
    assert r["success_pct"]["none"]["paper"] == {"mean": 61.7, "sd": 5.8} and r["success_pct"]["none"]["sd"] is None
    assert r["probes"] == {}
    md = (out / "results.md").read_text()
    assert "## Table II" in md and "| None (random encoders) |" in md and "61.7 ± 5.8 | 40.4 |" in md
    assert "on the **test** range (seeds 2000..2001" in md and "pooled [95 % CI]" in md
    assert "Table I: vision only" in md and "Not run: it needs the conditions `vision` and `none`" in md
    assert "Not run: it needs a pretraining condition" in md
    assert (out / "plots" / "success.png").read_bytes()[:4] == b"\x89PNG"
    assert "success none" in printed and f"wrote {out / 'results.json'}" in printed
    paths = recorded_entities(rrd)              # one recording: the dataset, the losses, the rollouts, the tables
    for expected in ("/dataset/camera/hand", "/dataset/sensors/tactile", "/dataset/phase", "/losses/policy/none_s0",
                     "/rollouts/none_s0/camera/front", "/rollouts/none_s0/sensors/proximity",
                     "/rollouts/none_s0/phase", "/results", "/plots/success"):
        assert expected in paths, (expected, sorted(paths))
    assert read_json(out / "run.json")["state"] == "complete"

    t0 = time.perf_counter()                      # a third time: every stage is found done
    assert main(argv) == 0
    assert capsys.readouterr().out.count("done, skipped") == 3 and time.perf_counter() - t0 < 20
    assert all(s["status"] == "skipped" for s in read_json(out / "results.json")["stages"])

    stages = (out / "stages.json").read_text()    # run files of the wrong kind: stages.json is named ...
    (out / "stages.json").write_text(json.dumps({**json.loads(stages), "eval none s0": {"seconds": "3",
                                                                                        "complete": True}}))
    assert main(argv) == 2
    assert error_lines(capsys.readouterr().err) == [
        f"workbench run: error: {out / 'stages.json'}: damaged, 'eval none s0.seconds' is a string \"3\", "
        "expected a number"]
    (out / "stages.json").write_text(stages)       # ... an eval.json that does not fit is evaluated again
    report = out / "policy" / "none_s0" / "eval.json"
    report.write_text(json.dumps({**json.loads(report.read_text()), "trials": "2"}))
    assert main(argv) == 0
    assert "eval none s0 (again: unfinished or stale)" in capsys.readouterr().out
    assert read_json(report)["trials"] == 2


@pytest.mark.slow
def test_run_end_to_end_collects_pretrains_probes_and_redoes_only_what_changed(tiny_presets, tmp_path,
                                                                                monkeypatch, capsys):
    """The whole pipeline: collection, PROPRA pretraining, two conditions, the probes with the
    PROPRA rollouts as holdout; Ctrl-C in the first training resumes; other --trials redo only
    the evaluations and what depends on them."""
    out = tmp_path / "run"
    argv = ["run", "--task", "pick_cup", "--conditions", "vision,propra", "--trials", "2", "--max-steps", "60",
            "--episodes", "3", "--probe-episodes", "2", "--image-size", "16", "--out", str(out)]
    _interrupt_first_policy_after_epoch_1(monkeypatch)
    assert main(argv) == 130
    assert "interrupted in train vision s0" in capsys.readouterr().err
    assert main(argv) == 0
    capsys.readouterr()
    r = read_json(out / "results.json")
    assert {s["stage"]: s["status"] for s in r["stages"]} == {
        "collect 3 pick_cup episodes": "skipped", "collect 2 held-out pick_cup episodes": "skipped",
        "pretrain propra s0": "skipped", "train vision s0": "resumed",
        "eval vision s0": "done", "train propra s0": "done", "eval propra s0": "done", "analyze propra s0": "done"}
    assert r["data"]["episodes"] == 3 and r["data"]["collected"] and len(list((out / "data").glob("episode_*"))) == 3
    assert [(p["condition"], p["seed"]) for p in r["policies"]] == [("vision", 0), ("propra", 0)]
    assert r["success_pct"]["propra"]["paper"] == {"mean": 81.7, "sd": 5.8}
    assert set(r["probes"]["propra"]["ttc_r2"]) == {"proximity_embedding", "tactile_embedding", "raw_proximity",
                                                   "untrained_encoder"}
    holdout = r["probes"]["propra"]["holdout"]             # the PROPRA rollouts, if any reached contact
    assert holdout["episodes"] == [2] if holdout else any("holdout probe skipped" in n for n in r["notes"])
    analyzed = read_json(out / "analyze" / "propra_s0.json")
    assert analyzed["pipeline"]["holdout"]["episodes"] == 2 and analyzed["episodes_seen_by_encoder"] == 0
    probe = load_dataset(out / "probe_data", images=False)             # held out: the probe seed range
    assert [e.record["seed"] for e in probe.episodes] == [3000, 3001] and r["data"]["probe"] == "probe_data"
    md = (out / "results.md").read_text()
    for heading in ("## Table II", "## Table III", "## Retrieval", "## Holdout", "## Policies"):
        assert heading in md, heading
    assert "| PROPRA |" in md and "81.7 ± 5.8" in md and "0.694 ± 0.002" in md
    assert "Vision only: " in md                 # Table I needs `none` too; vision's rate is still given
    for png in ("success.png", "probes.png"):
        assert (out / "plots" / png).read_bytes()[:4] == b"\x89PNG"

    assert main(argv[:-2] + ["--trials", "1", "--out", str(out)]) == 0     # only the evaluations again
    status = {s["stage"]: s["status"] for s in read_json(out / "results.json")["stages"]}
    assert [k for k, v in status.items() if v != "skipped"] == ["eval vision s0", "eval propra s0",
                                                                "analyze propra s0"]
    assert len(read_json(out / "rollouts" / "vision_s0" / "index.json")["episodes"]) == 1


def test_mean_and_sample_sd_as_the_paper_reports_them():
    mean, sd = mean_sd([5.0, 10.0, 20.0])             # the paper's PickCup vision only: 11.7 ± 7.6
    assert round(mean, 1) == 11.7 and round(sd, 1) == 7.6
    assert mean_sd([50.0]) == (50.0, None) and mean_sd([]) == (None, None)


def test_failure_summary_pools_how_the_failures_ended():
    from workbench.experiment.report import _failure_lines
    closed = lambda xy, dz: {"step": 100, "xy_m": xy, "dz_m": dz}   # noqa: E731
    trials = [{"success": True, "contact_onset": 50, "closed": closed(0.0, 0.06), "held_s": 2.0},
              {"success": False, "contact_onset": None, "closed": None, "held_s": 0.0},
              {"success": False, "contact_onset": None, "closed": closed(0.08, 0.20), "held_s": 0.1},
              {"success": False, "contact_onset": 90, "closed": closed(0.02, 0.05), "held_s": 3.0},
              {"success": False, "contact_onset": 95, "closed": closed(0.03, 0.07), "held_s": 0.467}]
    f = failure_summary(trials)                       # the success is not among them
    assert f == {"failures": 4, "without_contact": 2, "never_closed": 1, "closed_xy_cm_median": 3.0,
                 "closed_dz_cm_median": 7.0, "held": 1}
    old = failure_summary([{k: v for k, v in t.items() if k not in ("closed", "held_s")} for t in trials])
    assert old["failures"] == 4 and old["without_contact"] == 2 and old["never_closed"] is None  # an earlier eval.json
    assert old["held"] is None
    r = {"conditions": ["vision", "propra"], "success_pct": {"vision": {"label": "Vision only", "failures": f},
                                                             "propra": {"label": "PROPRA", "failures": old}}}
    lines = _failure_lines(r)
    assert "| Vision only | 4 | 2 | 1 | 3 | 7 | 1 |" in lines and "| PROPRA | 4 | 2 | – | – | – | – |" in lines
    none_failed = {"failures": 0, "without_contact": 0, "never_closed": 0}
    assert _failure_lines({"conditions": ["vision"], "success_pct": {"vision": {"failures": none_failed}}}) == []


# --- bad input: one line, exit 2, nothing created ----------------------------------------------------

def _rc(argv) -> int:
    try:
        return main([str(a) for a in argv])
    except SystemExit as e:                         # refused by the parser
        return e.code


def test_run_trains_and_reports_the_oracle(tiny_presets, tiny_dataset, tmp_path, capsys):
    """`--conditions oracle`: a policy that also sees the true object poses, reported beside the
    paper's conditions without a paper value."""
    out = tmp_path / "oracle"
    assert main(["run", "--task", "pick_cup", "--conditions", "oracle", "--trials", "1", "--max-steps", "20",
                 "--data", str(tiny_dataset), "--out", str(out)]) == 0
    r = read_json(out / "results.json")
    assert r["conditions"] == ["oracle"] and r["success_pct"]["oracle"]["paper_average"] is None
    assert read_json(out / "policy" / "oracle_s0" / "config.json")["policy"]["obs"] == "vision+oracle"
    assert "Oracle (vision + the true object poses, an upper bound)" in (out / "results.md").read_text()
    assert "not the paper's" in capsys.readouterr().out


@pytest.mark.parametrize("extra, expected", [
    (["--conditions", "vision,clip"], "argument --conditions: unknown condition 'clip'; expected all or a "
                                      "comma-separated list of: vision, none, image, image-pair, propra, oracle"),
    (["--seeds", "0"], "argument --seeds: expected an integer >= 1, got '0'"),
    (["--trials", "0"], "argument --trials: expected an integer >= 1"),
    (["--task", "pick_mug"], "pick_mug"),
])
def test_run_bad_arguments(tmp_path, capsys, extra, expected):
    out = tmp_path / "out"
    rc = _rc(["run", "--task", "pick_cup", "--out", out, *extra])
    assert_one_error(rc, capsys.readouterr().err, "run", expected)
    assert not out.exists()


def test_run_refuses_data_of_another_task_and_flags_that_need_collection(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "out"
    rc = _rc(["run", "--task", "pick_sponge", "--data", tiny_dataset, "--out", out])
    assert_one_error(rc, capsys.readouterr().err, "run", f"--data {tiny_dataset} holds pick_cup episodes, not "
                                                         "pick_sponge")
    rc = _rc(["run", "--task", "pick_cup", "--data", tiny_dataset, "--episodes", "5", "--out", out])
    assert_one_error(rc, capsys.readouterr().err, "run", "--episodes applies when `workbench run` collects")
    rc = _rc(["run", "--task", "pick_cup", "--data", tmp_path / "nothing", "--out", out])
    assert_one_error(rc, capsys.readouterr().err, "run", "--data: dataset folder", "does not exist")
    assert not out.exists()


def test_run_refuses_an_out_holding_another_tasks_run_or_another_verbs(tiny_policy, tiny_dataset, tmp_path, capsys):
    other = tmp_path / "sponge"
    with RunFolder(other, "run", resume=True, info={"task": "pick_sponge", "settings": {}}) as folder:
        folder.finish()
    before = snapshot(other)
    rc = _rc(["run", "--task", "pick_cup", "--data", tiny_dataset, "--out", other])
    assert_one_error(rc, capsys.readouterr().err, "run",
                     f"--out {other} holds a `workbench run` of task pick_sponge, asked for --task pick_cup")
    assert snapshot(other) == before
    before = snapshot(tiny_policy)
    rc = _rc(["run", "--task", "pick_cup", "--data", tiny_dataset, "--out", tiny_policy])
    assert_one_error(rc, capsys.readouterr().err, "run", f"--out {tiny_policy} holds a train run, not a `workbench "
                                                         "run`")
    assert snapshot(tiny_policy) == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    rc = _rc(["run", "--task", "pick_cup", "--data", tiny_dataset, "--out", mine])
    assert_one_error(rc, capsys.readouterr().err, "run", "holds no workbench run; choose another folder")
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


def test_run_refuses_other_settings_on_a_finished_run(tmp_path, tiny_dataset, capsys):
    out = tmp_path / "run"
    settings = {"preset": "quick", "data": str(tiny_dataset.resolve()), "episodes": None, "image_size": None,
                "epochs": 10, "pretrain_epochs": {"propra": 10, "image": 10, "image-pair": 10}}
    with RunFolder(out, "run", resume=True, info={"task": "pick_cup", "settings": settings}) as folder:
        folder.finish()
    rc = _rc(["run", "--task", "pick_cup", "--data", tiny_dataset, "--epochs", "3", "--out", out])
    assert_one_error(rc, capsys.readouterr().err, "run", f"--out {out} holds a run with epochs 10, asked for 3")
    rc = _rc(["run", "--task", "pick_cup", "--data", tiny_dataset, "--epochs", "10", "--random-shift", "0",
              "--out", out])            # a run from before --random-shift trained with its preset's shift
    assert_one_error(rc, capsys.readouterr().err, "run", f"--out {out} holds a run with random_shift 4, asked for 0")


def test_run_random_shift_reaches_every_policy_and_the_runs_settings(tiny_dataset, tmp_path, monkeypatch):
    from workbench.experiment import stages
    from workbench.experiment.config import RunConfig
    from workbench.experiment.plan import RunPlan
    seen = []
    monkeypatch.setattr(tr, "train", lambda *a, **kw: seen.append(kw["overrides"]))    # _train imports it
    for shift, expected, recorded in ((None, None, 4), (0, {"random_shift": 0}, 0)):
        plan = RunPlan(RunConfig(task="pick_cup", out=tmp_path / f"r{shift}", data=tiny_dataset,
                                 conditions=("vision",), random_shift=shift))
        stages._train(plan, next(s for s in plan.stages if s.kind == "train"))
        assert seen.pop() == expected and plan.settings["random_shift"] == recorded


# --- eval as a CI gate ------------------------------------------------------------------------------

def test_eval_min_success_and_junit(tiny_policy, tmp_path, capsys):
    xml = tmp_path / "ci" / "eval.xml"
    args = ["eval", "--policy", str(tiny_policy), "--task", "pick_cup", "--trials", "2", "--max-steps", "20",
            "--out", str(tmp_path / "e"), "--junit", str(xml)]
    assert main(args + ["--min-success", "0.5"]) == 1          # an untrained policy: 0 of 2
    err = error_lines(capsys.readouterr().err)
    assert err == ["workbench eval: success rate 0.00 (0/2) below --min-success 0.50"], err
    assert read_json(tmp_path / "e" / "eval.json")["trials"] == 2          # written before the verdict
    suite = ET.parse(xml).getroot().find("testsuite")
    assert suite.get("name") == "workbench eval pick_cup" and suite.get("tests") == "2" and suite.get("failures") == "2"
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ["seed_1000", "seed_1001"] and all(c.get("classname") == "pick_cup"
                                                                                 for c in cases)
    failure = cases[0].find("failure")
    assert failure is not None and failure.get("message").startswith("step limit 20 reached")
    props = {p.get("name"): p.get("value") for p in cases[0].find("properties")}
    assert props["seed"] == "1000" and props["steps"] == "20"
    assert main(args + ["--min-success", "0"]) == 0            # a floor that holds: exit 0
    assert error_lines(capsys.readouterr().err) == []


def test_an_empty_table_iii_says_why():
    from workbench.experiment.report import _probe_lines

    failed = _probe_lines({"probes": {}, "conditions": ["vision", "propra"]}, "pick_cup", "pick_cup")
    assert "Not computed: the probes failed (Notes)." in failed
    none = _probe_lines({"probes": {}, "conditions": ["vision"]}, "pick_cup", "pick_cup")
    assert any(line.startswith("Not run: it needs a pretraining condition") for line in none)
