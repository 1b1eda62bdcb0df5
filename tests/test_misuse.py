"""Misuse: settings that silently mix, fallbacks, interactive modes on a headless machine, task
files, messages that mislead, start-up interrupts and closed streams, refusals before the heavy
imports. Each class is one mechanism at one place; these tests exercise the class."""

import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_bad_input import ROOT, SCRIPTED, assert_one_error, error_lines, in_process, snapshot, workbench

from workbench.cli import main
from workbench.data.dataset import load_dataset
from workbench.utils.errors import WorkbenchError
from workbench.utils.fsio import atomic_write_json, read_json

# --- 6. settings that silently mix ---------------------------------------------------------------

@pytest.mark.parametrize("flags, expected", [
    (["--image-size", "32"], "holds episodes recorded with --image-size 16; asked for 32"),
    (["--image-size", "16", "--image-format", "png"],
     "holds episodes recorded with --image-format 'jpeg'; asked for 'png'"),
])
def test_topping_up_with_other_settings_is_refused(dataset, flags, expected, capsys):
    before = snapshot(dataset)
    rc, err = in_process(capsys, "collect", *SCRIPTED[:-2], *flags, "--episodes", "4", "--out", dataset)
    assert_one_error(rc, err, "collect", expected)
    assert snapshot(dataset) == before


def test_a_recording_folder_holds_each_seed_once_under_one_setting(tiny_policy, dataset, tmp_path, capsys):
    rec = tmp_path / "rollouts"
    argv = ["eval", "--policy", tiny_policy, "--task", "pick_cup", "--trials", "1", "--out", tmp_path / "e",
            "--record", rec]
    assert in_process(capsys, *argv, "--max-steps", "5")[0] == 0
    before = snapshot(rec)
    rc, err = in_process(capsys, *argv, "--max-steps", "5")                        # the same seeds again
    assert_one_error(rc, err, "eval", f"{rec} holds the episodes of seeds 1000 already")
    rc, err = in_process(capsys, *argv, "--max-steps", "6", "--seed", "1001")       # another setting
    assert_one_error(rc, err, "eval", f"{rec} holds episodes recorded with --max-steps 5; asked for 6")
    assert snapshot(rec) == before
    demos = snapshot(dataset)
    rc, err = in_process(capsys, *argv[:-1], dataset, "--max-steps", "5", "--seed", "1001")   # into demonstrations
    assert_one_error(rc, err, "eval", "recorded by `workbench collect`, not `workbench eval`")
    assert snapshot(dataset) == demos


# Class: a verb that falls back or compares unlike things says so (stderr and its output), or refuses.
def test_the_image_codec_comes_from_the_bags_not_from_a_damaged_index(tmp_path):
    import workbench.learn.train as tr
    from workbench.data.dataset import load_dataset
    from workbench.record.collect import CollectConfig, collect_scripted

    png = tmp_path / "png"
    collect_scripted(CollectConfig(task="pick_cup", out=png, episodes=1, image_size=16, image_format="png"))
    (png / "index.json").write_text('{"settings": ')                   # damaged: no codec to read there
    assert tr._image_format(load_dataset(png, images=False, announce=False)) == "png"


def test_a_holdout_of_another_task_is_refused_and_unlike_recordings_are_noted(trained_run, tiny_dataset, tmp_path,
                                                                              capsys):
    from workbench.record.collect import CollectConfig, collect_scripted

    sponge = tmp_path / "sponge"
    collect_scripted(CollectConfig(task="pick_sponge", out=sponge, episodes=1, image_size=16))
    out = tmp_path / "a.json"
    argv = ["analyze", "--encoders", trained_run, "--data", tiny_dataset, "--out", out]
    rc, err = in_process(capsys, *argv, "--holdout", sponge)
    assert_one_error(rc, err, "analyze", f"--holdout {sponge} holds pick_sponge episodes",
                     "the holdout probe applies a regressor to recordings of the same task")
    assert not out.exists()
    rc = main([str(a) for a in argv + ["--holdout", tiny_dataset]])
    captured = capsys.readouterr()
    note = f"--holdout {tiny_dataset} holds recordings by scripted, not (only) policy executions"
    assert rc == 0 and f"workbench analyze: note: {note}" in captured.err.splitlines()
    assert note in json.loads(out.read_text())["notes"] and "Holdout (recordings by scripted)" in captured.out

    for size, cameras, noted in ((24, True, True), (16, False, False)):   # no cameras: nothing to tell apart
        other = tmp_path / f"cup{size}{cameras}"
        collect_scripted(CollectConfig(task="pick_cup", out=other, episodes=2, image_size=size, cameras=cameras))
        assert main([str(a) for a in argv + ["--holdout", other]]) == 0
        notes = json.loads(out.read_text())["notes"]
        assert any(f"--holdout {other} and --data differ in image size" in n for n in notes) == noted, notes


def test_datasets_and_runs_do_not_share_a_folder(run_copy, dataset, capsys):
    before = snapshot(run_copy)
    rc, err = in_process(capsys, "collect", *SCRIPTED, "--episodes", "1", "--out", run_copy)
    assert_one_error(rc, err, "collect", f"{run_copy} is a run folder (it holds run.json), not a dataset folder")
    rc, err = in_process(capsys, "pretrain", "--data", dataset, "--method", "none", "--out", dataset, "--overwrite")
    assert_one_error(rc, err, "pretrain", f"{dataset} is not empty", "holds no workbench run")
    assert snapshot(run_copy) == before and len(list(dataset.glob("episode_*"))) == 3


def test_image_weights_with_a_method_without_images_is_refused(tiny_dataset, tmp_path, capsys):
    (tmp_path / "w.pt").write_bytes(b"x")
    rc, err = in_process(capsys, "pretrain", "--data", tiny_dataset, "--method", "propra", "--out", tmp_path / "r",
                         "--image-weights", tmp_path / "w.pt")
    assert_one_error(rc, err, "pretrain", "--method propra has no image encoder")
    assert not (tmp_path / "r").exists()


def test_run_image_weights_need_an_image_condition_and_a_state_dict(tiny_dataset, tmp_path, capsys):
    (tmp_path / "w.pt").write_bytes(b"x")
    base = ("run", "--task", "pick_cup", "--data", tiny_dataset, "--out", tmp_path / "r", "--image-weights",
            tmp_path / "w.pt", "--conditions")
    rc, err = in_process(capsys, *base, "vision,propra")
    assert_one_error(rc, err, "run", "--image-weights applies to the image-anchor conditions")
    rc, err = in_process(capsys, *base, "image")
    assert_one_error(rc, err, "run", "w.pt: not a weights-only PyTorch state dict")
    assert not (tmp_path / "r").exists()


def test_run_anchor_needs_propra_and_a_run_keeps_its_anchor(tiny_dataset, tmp_path, capsys):
    from workbench.utils.runs import RunFolder
    base = ("run", "--task", "pick_cup", "--data", tiny_dataset, "--anchor", "relative", "--out")
    rc, err = in_process(capsys, *base, tmp_path / "r", "--conditions", "vision,none")
    assert_one_error(rc, err, "run", "--anchor relative applies to PROPRA's pretraining; --conditions has no propra")
    assert not (tmp_path / "r").exists()
    old = tmp_path / "old"              # a run from before --anchor: its PROPRA had the paper's anchor
    settings = {"preset": "quick", "data": str(tiny_dataset.resolve()), "episodes": None, "image_size": None,
                "epochs": 4, "pretrain_epochs": {"propra": 10, "image": 10, "image-pair": 10}}
    with RunFolder(old, "run", resume=True, info={"task": "pick_cup", "settings": settings}) as folder:
        folder.finish()
    rc, err = in_process(capsys, *base, old)
    assert_one_error(rc, err, "run", f"--out {old} holds a run with anchor 'absolute', asked for 'relative'")


def test_analyze_knows_its_data_by_resolved_path_and_names_another_task(run_copy, tiny_dataset, tmp_path, capsys,
                                                                        monkeypatch):
    monkeypatch.chdir(tiny_dataset.parent.parent)                    # --data as a relative path from elsewhere
    rc = main(["analyze", "--encoders", str(run_copy), "--data", os.path.relpath(tiny_dataset),
               "--out", str(tmp_path / "a.json")])
    result = read_json(tmp_path / "a.json")
    assert rc == 0 and result["same_data"] and result["episodes_seen_by_encoder"] == 2     # 2 trained, 1 validated
    assert result["notes"] == ["2 of the 3 episodes of --data trained the encoders: the time-to-contact R² is "
                               "in-sample and retrieval uses the other 1; probe held-out demonstrations (other "
                               "seeds) for held-out figures"]
    assert result["retrieval"]["episodes"] == read_json(run_copy / "config.json")["val_episodes"]
    meta = read_json(run_copy / "config.json")
    atomic_write_json(run_copy / "config.json", {**meta, "task": "pick_sponge"})
    capsys.readouterr()
    assert main(["analyze", "--encoders", str(run_copy), "--data", str(tiny_dataset),
                 "--out", str(tmp_path / "b.json")]) == 0
    assert "note: the encoders were pretrained on pick_sponge data and are probed on pick_cup data" in \
        capsys.readouterr().out


# --- 7. interactive modes on a headless machine --------------------------------------------------

def _headless_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    return {**env, **extra}


@pytest.mark.parametrize("device, env", [("keyboard", _headless_env()),
                                         ("spacemouse", _headless_env(SDL_VIDEODRIVER="dummy", DISPLAY=":0"))])
def test_teleop_without_a_display_is_refused_before_anything_is_made(tmp_path, device, env):
    proc = workbench("collect", "--task", "pick_cup", "--device", device, "--episodes", "1", "--out",
                     tmp_path / "ds", env=env, timeout=20)
    assert_one_error(proc, None, "collect", f"--device {device} needs a window", "use --device scripted --headless")
    assert not (tmp_path / "ds").exists()


def test_a_stale_display_is_refused_not_run_invisibly(tmp_path):
    """A DISPLAY that names no X server (a closed ssh -X session) would make SDL fall back to an
    offscreen window: the session would run invisibly and lock the dataset folder."""
    proc = workbench("collect", "--task", "pick_cup", "--device", "keyboard", "--episodes", "1", "--out",
                     tmp_path / "ds", env=_headless_env(DISPLAY=":87"), timeout=20)
    assert_one_error(proc, None, "collect", "--device keyboard needs a window, but DISPLAY=:87 does not answer",
                     "use --device scripted --headless")
    assert not (tmp_path / "ds").exists()


def test_a_display_that_answers_passes_the_check(monkeypatch):
    import socket

    from workbench.utils.display import missing_display, x_display_answers
    number = 800 + os.getpid() % 100
    os.makedirs("/tmp/.X11-unix", exist_ok=True)
    path = f"/tmp/.X11-unix/X{number}"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        server.bind(path)
        server.listen(1)
        monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
        monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
        monkeypatch.setenv("DISPLAY", f":{number}.0")
        assert x_display_answers(f":{number}") and missing_display() is None
        assert not x_display_answers("not-a-display") and not x_display_answers(f"localhost:{number + 50}")
    finally:
        server.close()
        os.unlink(path)


def test_pygame_prints_no_banner():
    env = {k: v for k, v in os.environ.items() if k != "PYGAME_HIDE_SUPPORT_PROMPT"}    # as a fresh shell has it
    plain = subprocess.run([sys.executable, "-c", "import pygame"], capture_output=True, text=True, env=env, timeout=60)
    assert "pygame" in plain.stdout                                   # the banner this suppresses
    proc = subprocess.run([sys.executable, "-c", "import workbench.teleop.hud"], capture_output=True, text=True,
                          env=env, timeout=60)
    assert proc.returncode == 0 and proc.stdout == "", proc.stdout


def test_replay_without_a_viewer_says_to_save_instead(tiny_dataset):
    proc = workbench("replay", tiny_dataset, "--episode", "0", env=_headless_env(), timeout=20)
    assert_one_error(proc, None, "replay", "needs a window", "use --rerun-save FILE.rrd")


def test_the_viewer_is_found_beside_the_interpreter_not_on_path(monkeypatch):
    from workbench.utils.display import viewer_executable
    monkeypatch.setenv("PATH", "/nonexistent")
    assert viewer_executable() == Path(sys.executable).parent / "rerun"


# --- 8. task files -------------------------------------------------------------------------------

BASE = (ROOT / "tasks" / "pick_cup.toml").read_bytes()


@pytest.mark.parametrize("old, new, expected", [
    (b"time_limit_s = 25.0", b'time_limit_s = "long"', "time_limit_s: expected a number, got str 'long'"),
    (b"time_limit_s = 25.0", b"time_limit_s = [25]", "time_limit_s: expected a number, got list [25]"),
    (b"time_limit_s = 25.0", b"time_limit_s = true", "time_limit_s: expected a number, got bool True"),
    (b"time_limit_s = 25.0", b"time_limit_s = -1", "time_limit_s must be positive"),
    (b'title = "PickCup"', b"title = 3", "title: expected a string, got int 3"),
    (b'kind = "pick"', b"kind = [1]", "kind [1] unknown"),
    (b'summary = "grasp', b'summary = "gr\xe4sp', "not UTF-8 text"),
])
def test_task_meta_values_are_typed_like_the_tables(tmp_path, old, new, expected):
    from workbench.tasks import load_task_file
    path = tmp_path / "broken.toml"
    assert old in BASE
    path.write_bytes(BASE.replace(old, new, 1))
    with pytest.raises(WorkbenchError, match=re.escape(expected)) as e:
        load_task_file(path)
    assert str(e.value).startswith(str(path)) and "\n" not in str(e.value)


# --- 9. messages that mislead ----------------------------------------------------------------

def test_data_naming_a_file_or_a_folder_without_bags(tmp_path, tiny_dataset, capsys):
    (tmp_path / "f.json").write_text("{}")
    (tmp_path / "empty").mkdir()
    rc, err = in_process(capsys, "pretrain", "--data", tmp_path / "f.json", "--method", "none", "--out", tmp_path / "r")
    assert_one_error(rc, err, "pretrain", f"{tmp_path / 'f.json'} is a file, not a dataset folder")
    proc = workbench("replay", tmp_path / "empty", "--episode", "0", "--rerun-save", tmp_path / "x.rrd")
    assert_one_error(proc, None, "replay", f"{tmp_path / 'empty'} is no rosbag2 bag and holds none")
    rc, err = in_process(capsys, "export", tmp_path / "missing", "--out", tmp_path / "lr")
    assert_one_error(rc, err, "export", f"dataset folder {tmp_path / 'missing'} does not exist")
    assert not (tmp_path / "lr").exists()
    assert not (tmp_path / "r").exists()


# --- 10. start-up, streams, folders of another verb, refusals before the heavy imports ------------

def _signal_during_the_torch_import(argv: list, sig: int) -> subprocess.CompletedProcess:
    """Start a verb, wait until torch's library is being loaded (the slowest import), then signal."""
    # A shell's background job inherits SIGINT ignored, and Python then installs no handler for it:
    # give the verb the default disposition, as a terminal's foreground job has.
    proc = subprocess.Popen([sys.executable, "-m", "workbench", *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if "libtorch" in Path(f"/proc/{proc.pid}/maps").read_text():
                break
        except OSError:
            pass
        time.sleep(0.005)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out.decode(), err.decode())


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_while_the_imports_load_is_one_line_and_130(tiny_dataset, tmp_path, sig):
    out = tmp_path / "p"
    proc = _signal_during_the_torch_import(["train", "--data", tiny_dataset, "--out", out, "--no-encoders"], sig)
    assert "Traceback" not in proc.stderr and error_lines(proc.stderr) == ["workbench train: interrupted"]
    assert proc.returncode == 130 and not out.exists()


def test_a_closed_stderr_or_stdout_does_not_fail_the_work(tmp_path):
    ds = tmp_path / "ds"
    cmd = [sys.executable, "-m", "workbench", "collect", *SCRIPTED, "--episodes", "1", "--out", str(ds)]
    closed = subprocess.run(cmd, stderr=subprocess.PIPE, preexec_fn=lambda: os.close(1))     # >&-
    assert closed.returncode == 0 and len(load_dataset(ds, images=False, announce=False)) == 1
    closed = subprocess.run([sys.executable, "-m", "workbench", "info", str(ds)], stdout=subprocess.PIPE,
                            preexec_fn=lambda: os.close(2))                                 # 2>&-
    assert closed.returncode == 0 and "1 bag" in closed.stdout.decode()


def test_a_full_stdout_is_one_line_naming_stdout(tiny_dataset):
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "workbench", "info", str(tiny_dataset)], stdout=full,
                              stderr=subprocess.PIPE)
    assert proc.returncode == 2
    assert error_lines(proc.stderr.decode()) == ["workbench info: error: stdout: No space left on device"]


def test_arguments_no_parser_knows_are_named_by_the_verb(tiny_dataset):
    proc = workbench("info", tiny_dataset, "--bogus")
    assert_one_error(proc, None, "info", "unrecognized arguments: --bogus", "(see workbench info --help)")


def test_symbolic_link_loops_and_broken_links_are_named(tmp_path, capsys):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    (tmp_path / "gone").symlink_to(tmp_path / "missing")
    rc, err = in_process(capsys, "info", tmp_path / "a")
    assert_one_error(rc, err, "info", f"{tmp_path / 'a'} is a symbolic link loop")
    rc, err = in_process(capsys, "collect", *SCRIPTED, "--episodes", "1", "--out", tmp_path / "b")
    assert_one_error(rc, err, "collect", f"{tmp_path / 'b'} is a symbolic link loop")
    rc, err = in_process(capsys, "export", tmp_path / "gone", "--out", tmp_path / "x")
    assert_one_error(rc, err, "export", f"{tmp_path / 'gone'} is a symbolic link to {tmp_path / 'missing'}, which "
                     "no such file or directory")


def test_a_task_name_in_the_wrong_case_is_named_as_such(tiny_policy, tmp_path, capsys):
    rc, err = in_process(capsys, "eval", "--policy", tiny_policy, "--task", "PICK_CUP", "--trials", "1")
    assert_one_error(rc, err, "eval", "unknown task 'PICK_CUP' (names are lower case: pick_cup); expected one of")


def test_overwrite_replaces_a_run_of_its_own_verb_only(tiny_policy, tiny_dataset, tmp_path, capsys):
    policy = tmp_path / "policy"
    shutil.copytree(tiny_policy, policy)
    before = snapshot(policy)
    rc, err = in_process(capsys, "pretrain", "--data", tiny_dataset, "--method", "none", "--out", policy,
                         "--overwrite")
    assert_one_error(rc, err, "pretrain", f"{policy} holds a train run (complete), not a pretrain run")
    assert snapshot(policy) == before
    run = tmp_path / "whole_run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"verb": "run", "state": "complete", "task": "pick_cup"}))
    (run / "results.md").write_text("# tables")
    rc, err = in_process(capsys, "train", "--data", tiny_dataset, "--out", run, "--no-encoders", "--overwrite")
    assert_one_error(rc, err, "train", f"{run} holds a run run (complete), not a train run")
    assert (run / "results.md").read_text() == "# tables"


def test_a_training_interrupted_in_its_first_epoch_is_not_offered_resume(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "p"
    out.mkdir()
    (out / "run.json").write_text(json.dumps({"verb": "train", "state": "interrupted"}))
    rc, err = in_process(capsys, "train", "--data", tiny_dataset, "--out", out, "--no-encoders")
    line = assert_one_error(rc, err, "train", "already holds a train run (interrupted); pass --overwrite to replace it")
    assert "--resume" not in line


def test_junit_is_written_before_it_is_announced(tiny_policy, tmp_path, capsys, monkeypatch):
    import workbench.experiment.evaluate as ev

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "j.xml"))

    monkeypatch.setattr(ev, "write_junit", full)
    rc = main(["eval", "--policy", str(tiny_policy), "--task", "pick_cup", "--trials", "1", "--max-steps", "3",
               "--out", str(tmp_path / "e"), "--junit", str(tmp_path / "j.xml")])
    captured = capsys.readouterr()
    assert_one_error(rc, captured.err, "eval", f"{tmp_path / 'j.xml'}: No space left on device")
    assert "j.xml" not in captured.out


def test_a_multi_line_library_message_is_one_line_everywhere(tmp_path):
    from workbench.utils.errors import WorkbenchError
    assert str(WorkbenchError("bag x: cannot be opened (YAMLError: while parsing\n  in line 3\n  expected ':')")) == (
        "bag x: cannot be opened (YAMLError: while parsing in line 3 expected ':')")


@pytest.mark.parametrize("args", [
    ["eval", "--policy", "MISSING", "--task", "pick_cup", "--trials", "1"],
    ["train", "--data", "MISSING", "--out", "OUT", "--no-encoders"],
    ["analyze", "--encoders", "MISSING", "--data", "MISSING", "--out", "OUT/a.json"],
    ["pretrain", "--data", "MISSING", "--method", "propra", "--out", "OUT"],
])
def test_a_wrong_path_is_refused_before_torch_is_imported(tmp_path, args):
    args = [str(tmp_path / a) if a in ("MISSING", "OUT") else a.replace("OUT", str(tmp_path / "out")) for a in args]
    code = ("import sys\nfrom workbench.cli import main\nrc = main(sys.argv[1:])\n"
            "print(rc, 'torch' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=60)
    assert proc.stdout.split() == ["2", "False"], (proc.stdout, proc.stderr)
    assert len(error_lines(proc.stderr)) == 1 and f"{tmp_path / 'MISSING'}" in proc.stderr
