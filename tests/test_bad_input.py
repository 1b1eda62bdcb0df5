"""Bad input, faults and concurrent use: every verb answers with its exit code and exactly one
stderr line naming the thing, no traceback, and loses nothing (issue 10's nine classes).

Most cases run the verb as a subprocess (`python -m workbench ...`), as a user would; the cases
that need a fault injected at an exact moment (Ctrl-C in the first epoch, a full disk inside one
write) run `main()` in-process. New verbs add their rows to the tables below.
"""

import dataclasses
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

import numpy as np
import pytest
from test_policy import TINY as TINY_POLICY
from test_pretrain import TINY

import workbench.learn.pretrain as pt
from workbench.cli import main
from workbench.data.bag import read_bag
from workbench.data.dataset import DatasetWriter, load_dataset
from workbench.utils import fsio
from workbench.utils.errors import WorkbenchError
from workbench.utils.fsio import FolderLock, atomic_write_json, read_json
from workbench.utils.runs import RunFolder, require_run

ROOT = Path(__file__).resolve().parent.parent
SCRIPTED = ["--task", "pick_cup", "--device", "scripted", "--headless", "--image-size", "16"]


def workbench(*args, cwd=None, env=None, timeout=120) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "workbench", *map(str, args)], capture_output=True, cwd=cwd,
                          env=env, timeout=timeout)
    # Decoded by hand: text mode would turn tqdm's carriage returns into line breaks.
    return subprocess.CompletedProcess(proc.args, proc.returncode, proc.stdout.decode(), proc.stderr.decode())


def in_process(capsys, *args) -> tuple[int, str]:
    """main() in this process (fast: nothing to import again); returns (exit code, stderr)."""
    capsys.readouterr()
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr().err


def error_lines(stderr: str) -> list[str]:
    """stderr without tqdm's progress lines (which redraw with carriage returns)."""
    return [line for line in stderr.split("\n") if line.strip() and "\r" not in line]


def assert_one_error(proc_or_rc, stderr: str | None = None, verb: str = "", *needles: str, code: int = 2) -> str:
    rc = proc_or_rc if isinstance(proc_or_rc, int) else proc_or_rc.returncode
    stderr = proc_or_rc.stderr if stderr is None else stderr
    assert "Traceback" not in stderr, stderr
    lines = error_lines(stderr)
    assert rc == code and len(lines) == 1, (rc, stderr)
    assert lines[0].startswith(f"workbench {verb}: error: " if verb else "workbench"), lines[0]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and ".cache" not in p.parts and p.name != ".lock"}


@pytest.fixture
def dataset(tiny_dataset, tmp_path) -> Path:
    """A private copy of the 3-episode, 16 px PickCup dataset."""
    out = tmp_path / "ds"
    shutil.copytree(tiny_dataset, out, ignore=shutil.ignore_patterns(".cache", ".lock"))
    return out


@pytest.fixture(scope="module")
def trained_run(tiny_dataset, tmp_path_factory) -> Path:
    from workbench.learn.pretrain import pretrain
    out = tmp_path_factory.mktemp("runs") / "propra"
    pretrain(tiny_dataset, "propra", out, progress=False, overrides=TINY)
    return out


@pytest.fixture
def run_copy(trained_run, tmp_path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(trained_run, out)
    return out


# --- 1. numbers the CLI accepts but nothing can use: refused at parse time -----------------------

@pytest.mark.parametrize("args, flag, expected", [
    (["collect", *SCRIPTED[:-2], "--episodes", "1", "--image-size", "7"], "--image-size", "integer in 8..2048"),
    (["collect", *SCRIPTED, "--episodes", "1", "--seed", "-1"], "--seed", "integer in 0..2147483647"),
    (["collect", *SCRIPTED, "--episodes", "0"], "--episodes", "integer >= 1"),
    (["collect", *SCRIPTED, "--episodes", "1", "--workers", "0"], "--workers", "integer in 1..64"),
    (["collect", *SCRIPTED, "--episodes", "two"], "--episodes", "got 'two'"),
    (["pretrain", "--data", "DATA", "--method", "propra", "--epochs", "0"], "--epochs", "integer >= 1"),
    (["pretrain", "--data", "DATA", "--method", "propra", "--epochs", "-1"], "--epochs", "integer >= 1"),
    (["pretrain", "--data", "DATA", "--method", "propra", "--seed", "-1"], "--seed", "integer in 0.."),
    (["replay", "DATA", "--episode", "-1"], "--episode", "integer >= 0"),
    (["bench", "sim", "--steps", "-5"], "--steps", "integer >= 1"),
    (["bench", "experts", "--episodes", "0"], "--episodes", "integer >= 1"),
    (["bench", "experts", "--workers", "0"], "--workers", "integer in 1..64"),
    (["train", "--data", "DATA", "--no-encoders", "--epochs", "0"], "--epochs", "integer >= 1"),
    (["train", "--data", "DATA", "--no-encoders", "--seed", "-3"], "--seed", "integer in 0.."),
    (["eval", "--policy", "DATA", "--task", "pick_cup", "--trials", "0"], "--trials", "integer >= 1"),
    (["eval", "--policy", "DATA", "--task", "pick_cup", "--trials", "2", "--workers", "0"], "--workers",
     "integer in 1..64"),
    (["eval", "--policy", "DATA", "--task", "pick_cup", "--trials", "2", "--action-steps", "0"], "--action-steps",
     "integer >= 1"),
    (["eval", "--policy", "DATA", "--task", "pick_cup", "--trials", "2", "--max-steps", "-1"], "--max-steps",
     "integer >= 1"),
    (["eval", "--policy", "DATA", "--task", "pick_cup", "--trials", "2", "--min-success", "1.5"], "--min-success",
     "a number in 0.0..1.0, got '1.5'"),
    (["export", "DATA", "--fps", "0"], "--fps", "integer in 1..1000, got '0'"),
    (["export", "DATA", "--sensor-history", "0"], "--sensor-history", "integer in 1..1000, got '0'"),
    (["export", "DATA", "--format", "hdf5"], "--format", "invalid choice: 'hdf5'"),
    (["run", "--task", "pick_cup", "--seeds", "0"], "--seeds", "integer >= 1, got '0'"),
    (["run", "--task", "pick_cup", "--conditions", "propra,clip"], "--conditions",
     "unknown condition 'clip'; expected a comma-separated list of: vision, none, image, image-pair, propra"),
])
def test_numeric_flags_are_checked_before_anything_is_created(tiny_dataset, tmp_path, args, flag, expected):
    args = [str(tiny_dataset) if a == "DATA" else a for a in args]
    if args[0] in ("collect", "pretrain", "train", "eval", "run", "export"):
        args += ["--out", tmp_path / "out"]
    assert_one_error(workbench(*args), None, args[0], f"argument {flag}: ", expected)
    assert not (tmp_path / "out").exists()


def test_range_types_say_the_range():
    import argparse

    from workbench.utils.cliargs import float_range, int_range
    assert int_range(1, 3)("3") == 3 and float_range(0.0, 1.0)("0.5") == 0.5
    for parse, text, expected in [(float_range(0.0, 1.0), "1.5", "a number in 0.0..1.0, got '1.5'"),
                                  (float_range(0.0), "nan", "a number >= 0.0, got 'nan'"),
                                  (int_range(hi=9), "1e3", "an integer <= 9, got '1e3'")]:
        with pytest.raises(argparse.ArgumentTypeError, match=re.escape(expected)):
            parse(text)


def test_argparse_errors_are_one_line_for_every_parser(tmp_path):
    assert_one_error(workbench("frob"), None, "", "invalid choice: 'frob'")
    assert_one_error(workbench("collect", "--task", "pick_cup"), None, "collect", "required: --device")
    assert_one_error(workbench("pretrain", "--data", tmp_path, "--method", "clip", "--out", tmp_path / "r"),
                     None, "pretrain", "invalid choice: 'clip'")


# --- 2. operating-system errors: one line naming the path and the OS's reason --------------------

def test_out_under_a_regular_file_is_named(tmp_path, tiny_dataset):
    (tmp_path / "file").write_text("x")
    proc = workbench("collect", *SCRIPTED, "--episodes", "1", "--out", tmp_path / "file" / "ds")
    assert_one_error(proc, None, "collect", f"{tmp_path / 'file'} is a file, not a folder")
    proc = workbench("analyze", "--encoders", tmp_path, "--data", tiny_dataset, "--out", tmp_path)
    assert_one_error(proc, None, "analyze", f"{tmp_path} is a folder, expected a file name")
    proc = workbench("replay", tiny_dataset, "--rerun-save", tmp_path / "file" / "x.rrd")
    assert_one_error(proc, None, "replay", "is a file, not a folder")
    proc = workbench("export", tiny_dataset, "--out", tmp_path / "file" / "lr")
    assert_one_error(proc, None, "export", f"{tmp_path / 'file'} is a file, not a folder")


def test_os_errors_after_parsing_meet_the_cli_boundary(dataset):
    (dataset / "index.json").unlink()
    (dataset / "index.json").mkdir()                   # the index cannot be written: a folder is in the way
    proc = workbench("collect", *SCRIPTED, "--episodes", "4", "--out", dataset)
    assert_one_error(proc, None, "collect", f"{dataset / 'index.json'}: Is a directory")
    assert len(list(dataset.glob("episode_*"))) == 3 and not list(dataset.glob(".tmp-*"))


@pytest.fixture
def read_only(tmp_path):
    """read_only(src) -> a read-only copy of the folder `src` (None: an empty one). Root writes
    through chmod, so as root it is a tmpfs remounted read-only (skipped where mounting is not
    allowed); otherwise chmod 555."""
    ro, mounted = tmp_path / "ro", []

    def make(src: Path | None = None) -> Path:
        ro.mkdir()
        if os.geteuid() == 0:
            mount = ["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(ro)]
            if subprocess.run(mount, capture_output=True).returncode:
                pytest.skip("root ignores chmod and cannot mount a read-only tmpfs here")
            mounted.append(ro)
        if src is not None:
            shutil.copytree(src, ro, dirs_exist_ok=True, ignore=shutil.ignore_patterns(".cache", ".lock"))
        if mounted:
            subprocess.run(["mount", "-o", "remount,ro", str(ro)], check=True)
        else:
            ro.chmod(0o555)
        return ro
    yield make
    if mounted:
        subprocess.run(["umount", str(ro)], check=False)
    elif ro.exists():
        ro.chmod(0o755)


def test_read_only_out_is_refused(read_only, tiny_dataset):
    ro = read_only()
    assert_one_error(workbench("collect", *SCRIPTED, "--episodes", "1", "--out", ro / "ds"), None, "collect",
                     f"{ro} is not writable")
    assert_one_error(workbench("replay", tiny_dataset, "--rerun-save", ro / "x.rrd"), None, "replay",
                     f"{ro} is not writable")
    assert_one_error(workbench("export", tiny_dataset, "--out", ro / "lr"), None, "export", f"{ro} is not writable")


def test_read_only_dataset_is_read_without_a_cache(read_only, dataset):
    ro = read_only(dataset)
    assert len(load_dataset(ro, images=False)) == 3 and not (ro / ".cache").exists()
    assert_one_error(workbench("collect", *SCRIPTED, "--episodes", "4", "--out", ro), None, "collect",
                     f"{ro} is not writable")


def test_cache_that_cannot_be_made_falls_back_to_the_bags(dataset):
    (dataset / ".cache").write_text("not a folder")    # mkdir fails as it would on a read-only dataset
    assert len(load_dataset(dataset, images=False)) == 3


def test_full_disk_inside_an_atomic_write_keeps_the_old_file(tmp_path, monkeypatch, capsys):
    path = tmp_path / "index.json"
    atomic_write_json(path, {"old": True})

    def full_disk(tmp):
        tmp.write_bytes(b'{"new": tr')                 # half written, then the disk is full
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OSError) as e:
        fsio.atomic_write(path, full_disk)
    assert e.value.filename == str(path)
    assert json.loads(path.read_text()) == {"old": True} and os.listdir(tmp_path) == ["index.json"]
    # ... and at the CLI boundary it is one line naming the file.
    monkeypatch.setattr("workbench.cli._cmd_tasks", lambda args: fsio.atomic_write(path, full_disk))
    assert_one_error(main(["tasks"]), capsys.readouterr().err, "tasks", f"{path}: No space left on device")


@pytest.fixture
def small_tmpfs(tmp_path):
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1800k", "tmpfs", str(mnt)], capture_output=True)
    if proc.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root in a mount namespace); "
                    "test_full_disk_inside_an_atomic_write covers ENOSPC in-process")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_full_disk_during_collection_loses_nothing_saved(tiny_dataset, small_tmpfs):
    ds = small_tmpfs / "ds"
    ds.mkdir()
    shutil.copytree(tiny_dataset / "episode_0000", ds / "episode_0000")      # ~1.2 MB of 1.8 MB
    proc = workbench("collect", *SCRIPTED, "--episodes", "2", "--out", ds)
    line = assert_one_error(proc, None, "collect", "No space left on device")
    assert str(small_tmpfs) in line
    assert read_bag(ds / "episode_0000").record["success"]
    index = read_json(ds / "index.json", ("episodes",))            # whole, and only the saved episode
    assert [e["name"] for e in index["episodes"]] == ["episode_0000"] and not list(ds.glob(".tmp-*"))
    before = (ds / "index.json").read_bytes()
    with pytest.raises(OSError):                                     # the disk is full: a big index cannot
        atomic_write_json(ds / "index.json", {"pad": "x" * 2_000_000})   # replace the old one
    assert (ds / "index.json").read_bytes() == before


# --- 3. run folders: atomic, one run per folder, interrupted runs exit 130 ------------------------

def test_a_run_folder_is_complete_and_holds_no_temporaries(trained_run):
    assert require_run(trained_run, "pretrain")["state"] == "complete"
    assert not [p.name for p in trained_run.iterdir() if ".tmp-" in p.name]
    assert {"encoders.safetensors", "config.json", "normalizer.json", "curve.json", "curve.png", "run.json"} <= {
        p.name for p in trained_run.iterdir()}


def test_reusing_a_run_folder_is_refused_unless_overwrite(tiny_dataset, run_copy, tmp_path, capsys):
    before = snapshot(run_copy)
    proc = workbench("pretrain", "--data", tiny_dataset, "--method", "none", "--out", run_copy)
    assert_one_error(proc, None, "pretrain", f"{run_copy} already holds a pretrain run (complete); pass --overwrite")
    assert snapshot(run_copy) == before
    (run_copy / "analyze.json").write_text("{}")                     # a stale result of the old run
    rc, err = in_process(capsys, "pretrain", "--data", tiny_dataset, "--method", "none", "--out", run_copy,
                         "--overwrite")
    assert rc == 0, err
    assert not (run_copy / "analyze.json").exists() and not (run_copy / "curve.json").exists()
    assert read_json(run_copy / "config.json")["method"] == "none"
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    rc, err = in_process(capsys, "pretrain", "--data", tiny_dataset, "--method", "none", "--out", other, "--overwrite")
    assert_one_error(rc, err, "pretrain", "holds no workbench run; choose another folder")
    assert (other / "notes.txt").read_text() == "keep me"


def _interrupt_training(monkeypatch, after_checkpoint: bool) -> None:
    """Ctrl-C at the first training step (or at the first one after the first checkpoint)."""
    real_step, real_save, saved = pt.train_step, pt.atomic_save_safetensors, []

    def step(*args):
        if saved or not after_checkpoint:
            raise KeyboardInterrupt
        return real_step(*args)

    def save(*args, **kwargs):
        real_save(*args, **kwargs)
        saved.append(True)
    monkeypatch.setattr(pt, "train_step", step)
    monkeypatch.setattr(pt, "atomic_save_safetensors", save)


def test_ctrl_c_in_the_first_epoch_saves_no_encoders_and_says_so(tiny_dataset, tmp_path, monkeypatch, capsys):
    _interrupt_training(monkeypatch, after_checkpoint=False)
    run = tmp_path / "run"
    assert main(["pretrain", "--data", str(tiny_dataset), "--method", "propra", "--out", str(run)]) == 130
    out = capsys.readouterr()
    assert "before the first checkpoint: no encoders saved" in out.out and "untrained" not in out.out
    assert error_lines(out.err) == ["workbench pretrain: interrupted"]
    assert read_json(run / "run.json")["state"] == "interrupted" and not (run / "encoders.safetensors").exists()
    rc, err = in_process(capsys, "analyze", "--encoders", run, "--data", tiny_dataset, "--out", tmp_path / "a.json")
    assert_one_error(rc, err, "analyze", "was interrupted before it wrote encoders.safetensors")
    assert not (tmp_path / "a.json").exists()


def test_ctrl_c_later_keeps_the_best_checkpoint_and_exits_130(tiny_dataset, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(pt.PRESETS, "quick", dataclasses.replace(pt.PRESETS["quick"], **TINY))
    _interrupt_training(monkeypatch, after_checkpoint=True)
    run = tmp_path / "run"
    assert main(["pretrain", "--data", str(tiny_dataset), "--method", "propra", "--out", str(run)]) == 130
    assert "(interrupted; best checkpoint kept)" in capsys.readouterr().out
    meta = read_json(run / "config.json")
    assert meta["interrupted"] and meta["best_epoch"] == 1 and read_json(run / "run.json")["state"] == "interrupted"
    assert pt.load_encoders(run).meta["best_epoch"] == 1


def test_a_run_cut_off_or_still_written_says_so(tmp_path):
    folder = RunFolder(tmp_path / "run", "pretrain")
    folder.__enter__()                                               # a run underway, in this process
    with pytest.raises(WorkbenchError, match=rf"still being written \(pid {os.getpid()}\)"):
        require_run(tmp_path / "run", "pretrain")
    folder.lock.release()                                            # as kill -9 would: no final state
    with pytest.raises(WorkbenchError, match="did not finish .*killed or crashed"):
        require_run(tmp_path / "run", "pretrain")
    with pytest.raises(WorkbenchError, match="holds a pretrain run"):
        require_run(tmp_path / "run", "train")


# --- 4. damaged files: a cache is rebuilt, a primary file is named -----------------------------

@pytest.mark.parametrize("damage", ["truncate", "bitflip"])
def test_damaged_cache_is_rebuilt_silently(dataset, damage):
    first = load_dataset(dataset, images=False)
    (npz,) = [p for p in (dataset / ".cache").glob("episode_0001-*.npz")]
    data = bytearray(npz.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    else:
        data[len(data) // 2] ^= 0xFF
    npz.write_bytes(bytes(data))
    again = load_dataset(dataset, images=False)
    np.testing.assert_array_equal(again.episodes[1].state, first.episodes[1].state)
    with np.load(npz) as z:                                          # rewritten whole
        assert "state" in z.files


@pytest.mark.parametrize("name, content, expected", [
    ("encoders.safetensors", b"\x10\x00\x00\x00\x00\x00\x00\x00{", "not a readable safetensors file"),
    ("config.json", b"{}", "damaged, missing key 'method'"),
    ("config.json", b'{"method": "propra", "seed": 0, "config": ', "not valid JSON"),
    ("normalizer.json", b'"mean"', "expected a JSON object, got str"),
    ("normalizer.json", b'{"mean": 1, "std": 2}', "damaged, 'mean' is an integer 1, expected an object"),
    ("normalizer.json", b'{"mean": {"tactile": "x"}, "std": {}}', "unexpected content"),
    ("run.json", b"[]", "expected a JSON object, got list"),
])
def test_damaged_run_files_are_named(run_copy, tiny_dataset, tmp_path, name, content, expected, capsys):
    (run_copy / name).write_bytes(content)
    rc = main(["analyze", "--encoders", str(run_copy), "--data", str(tiny_dataset), "--out", str(tmp_path / "a.json")])
    assert_one_error(rc, capsys.readouterr().err, "analyze", f"{run_copy / name}: damaged", expected)


@pytest.mark.parametrize("name, content, expected", [
    ("policy_ema.safetensors", b"\x10\x00\x00\x00\x00\x00\x00\x00{", "not a readable safetensors file"),
    ("config.json", b"{}", "damaged, missing key 'kind'"),
    ("config.json", b'{"kind": "workbench policy", "policy": ', "not valid JSON"),
    ("run.json", b'"done"', "expected a JSON object, got str"),
])
def test_damaged_policy_files_are_named(tiny_policy, tmp_path, name, content, expected, capsys):
    run = tmp_path / "policy"
    shutil.copytree(tiny_policy, run)
    (run / name).write_bytes(content)
    rc = main(["eval", "--policy", str(run), "--task", "pick_cup", "--trials", "1", "--out", str(tmp_path / "e")])
    assert_one_error(rc, capsys.readouterr().err, "eval", f"{run / name}: damaged", expected)
    assert not (tmp_path / "e" / "eval.json").exists()


def test_interrupted_training_exits_130_and_resumes(tiny_dataset, tmp_path, monkeypatch, capsys):
    import workbench.learn.train as tr

    real = tr._save_checkpoint
    calls = []

    def save_then_stop(*args, **kwargs):         # Ctrl-C right after the first epoch's checkpoint
        real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(tr, "_save_checkpoint", save_then_stop)
    monkeypatch.setattr(tr, "PRESETS", {"quick": dataclasses.replace(tr.PRESETS["quick"], **TINY_POLICY)})
    argv = ["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "p"), "--obs", "vision", "--epochs", "2"]
    rc = main(argv)
    lines = error_lines(capsys.readouterr().err)
    assert rc == 130 and len(lines) == 1 and "keeps the checkpoint of epoch 1 of 2 (--resume continues it)" in lines[0]
    assert json.loads((tmp_path / "p" / "run.json").read_text())["state"] == "interrupted"
    assert json.loads((tmp_path / "p" / "config.json").read_text())["epochs_done"] == 1
    rc = main(argv)                                   # the same command again is refused ...
    assert rc == 2 and "--resume to continue it" in capsys.readouterr().err
    assert main(argv + ["--resume"]) == 0             # ... and continues with --resume
    assert json.loads((tmp_path / "p" / "config.json").read_text())["epochs_done"] == 2
    assert json.loads((tmp_path / "p" / "run.json").read_text())["state"] == "complete"


# Class: run files that parse but do not fit their schema name the file and the field.
def _set(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("name, edit, expected", [
    ("config.json", lambda d: d.update(seed="0"), "'seed' is a string \"0\", expected an integer"),
    ("config.json", lambda d: d.update(config=[]), "'config' is a list, expected an object"),
    ("normalizer.json", lambda d: d.update(std=None), "'std' is null, expected an object"),
    ("run.json", lambda d: d.update(verb=["pretrain"]), "'verb' is a list, expected a string"),
])
def test_pretrain_run_files_of_the_wrong_kind_are_named(run_copy, tiny_dataset, tmp_path, name, edit, expected,
                                                        capsys):
    _set(run_copy / name, edit)
    rc = main(["analyze", "--encoders", str(run_copy), "--data", str(tiny_dataset), "--out", str(tmp_path / "a.json")])
    assert_one_error(rc, capsys.readouterr().err, "analyze", f"{run_copy / name}: damaged", expected)
    assert not (tmp_path / "a.json").exists()


@pytest.mark.parametrize("edit, expected", [
    (lambda d: d.update(policy="quick"), "'policy' is a string \"quick\", expected an object"),
    (lambda d: d["policy"].update(horizon="16"), "policy.horizon: expected an integer, got str '16'"),
    (lambda d: d["policy"].update(betas=[0.9]), "policy.betas: expected 2 values, got 1"),
    (lambda d: d["shapes"].update(state_dim=8.5), "'shapes.state_dim' is a number 8.5, expected an integer"),
    (lambda d: d["render"].update(image_format=None), "'render.image_format' is null, expected a string"),
    (lambda d: d.update(episodes=[{"seed": "3"}]), "'episodes[0].seed' is a string \"3\", expected an integer or null"),
    (lambda d: d.update(epochs_done=True), "'epochs_done' is a boolean true, expected an integer"),
])
def test_policy_config_of_the_wrong_kind_is_named(tiny_policy, tmp_path, edit, expected, capsys):
    run = tmp_path / "policy"
    shutil.copytree(tiny_policy, run)
    _set(run / "config.json", edit)
    rc = main(["eval", "--policy", str(run), "--task", "pick_cup", "--trials", "1", "--out", str(tmp_path / "e")])
    assert_one_error(rc, capsys.readouterr().err, "eval", f"{run / 'config.json'}", expected)
    assert not (tmp_path / "e").exists()


def test_a_curve_of_the_wrong_kind_is_named_by_resume(tiny_policy, tiny_dataset, tmp_path, capsys):
    run = tmp_path / "policy"
    shutil.copytree(tiny_policy, run)
    _set(run / "run.json", lambda d: d.update(state="interrupted"))
    _set(run / "curve.json", lambda d: d.update(steps={"0": 1.0}))
    rc = main(["train", "--data", str(tiny_dataset), "--out", str(run), "--obs", "vision+sensors", "--no-encoders",
               "--resume", "--epochs", "3"])
    assert_one_error(rc, capsys.readouterr().err, "train", f"{run / 'curve.json'}: damaged",
                     "'steps' is an object, expected a list")


def test_damaged_run_file_is_one_line_from_a_subprocess(run_copy, tiny_dataset, tmp_path):
    data = (run_copy / "encoders.safetensors").read_bytes()
    (run_copy / "encoders.safetensors").write_bytes(data[: len(data) // 3])
    proc = workbench("analyze", "--encoders", run_copy, "--data", tiny_dataset, "--out", tmp_path / "a.json")
    assert_one_error(proc, None, "analyze", f"{run_copy / 'encoders.safetensors'}: damaged")


@pytest.mark.parametrize("content, expected", [
    (b'{"settings": {"task": "pick_cup"}, "epi', "not valid JSON"),
    (b"{}", "missing key(s) 'settings', 'episodes'"),
    (b'"pick_cup"', "expected a JSON object, got str"),
    (b'{"settings": [], "episodes": 3}', "do not have the expected form"),
    (b"\xff\xfe", "not UTF-8"),
])
def test_damaged_index_is_named_and_left_alone(dataset, content, expected, capsys):
    (dataset / "index.json").write_bytes(content)
    rc, err = in_process(capsys, "collect", *SCRIPTED, "--episodes", "4", "--out", dataset)
    assert_one_error(rc, err, "collect", f"{dataset / 'index.json'}: damaged", expected, "delete it to rebuild")
    assert (dataset / "index.json").read_bytes() == content and len(list(dataset.glob("episode_*"))) == 3


def test_damaged_index_is_one_line_from_a_subprocess(dataset):
    (dataset / "index.json").write_text("{}")
    proc = workbench("collect", *SCRIPTED, "--episodes", "4", "--out", dataset)
    assert_one_error(proc, None, "collect", f"{dataset / 'index.json'}: damaged")


def test_garbage_image_weights_are_one_line_without_torch_advice(tiny_dataset, tmp_path, capsys):
    (tmp_path / "w.pt").write_bytes(b"garbage, not a checkpoint")
    rc, err = in_process(capsys, "pretrain", "--data", tiny_dataset, "--method", "image", "--out", tmp_path / "r",
                         "--image-weights", tmp_path / "w.pt")
    line = assert_one_error(rc, err, "pretrain", f"--image-weights {tmp_path / 'w.pt'}: not a")
    assert "weights_only" not in line and not (tmp_path / "r").exists()


# --- 5. concurrent use and orphans ---------------------------------------------------------------

def test_a_second_writer_is_refused_and_takes_nothing(dataset):
    with FolderLock(dataset):                                        # this process is collecting into it
        (dataset / ".tmp-3").mkdir()                                 # ... with an episode underway
        proc = workbench("collect", *SCRIPTED, "--episodes", "4", "--out", dataset)
        assert_one_error(proc, None, "collect", f"{dataset} is being written by another workbench process "
                                                f"(pid {os.getpid()})")
        assert (dataset / ".tmp-3").is_dir() and len(list(dataset.glob("episode_*"))) == 3


def test_a_run_folder_being_written_is_refused(tiny_dataset, tmp_path, capsys):
    with RunFolder(tmp_path / "run", "pretrain"):                   # flock: a second open file is refused
        rc, err = in_process(capsys, "pretrain", "--data", tiny_dataset, "--method", "none", "--out",
                             tmp_path / "run", "--overwrite")         # ... even within one process
        assert_one_error(rc, err, "pretrain", f"being written by another workbench process (pid {os.getpid()})")


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; the parent-death signal is Linux's")
def test_workers_die_with_a_killed_collection(tmp_path):
    out = tmp_path / "ds"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "collect", *SCRIPTED, "--episodes", "4",
                             "--workers", "2", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while len(_children(proc.pid)) < 2 and time.time() < deadline:
            time.sleep(0.05)
        workers = _children(proc.pid)
        assert len(workers) >= 2
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    deadline = time.time() + 5
    while any(_alive(w) for w in workers) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers)
    DatasetWriter(out, {"task": "pick_cup"}).close()                 # the lock died with them


@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_ctrl_c_with_workers_is_one_line_and_exits_130(tmp_path, how):
    """Ctrl-C in a terminal signals the whole group; a scheduler's SIGTERM (preemption) the verb."""
    out = tmp_path / "ds"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "collect", *SCRIPTED, "--episodes", "4",
                             "--workers", "2", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 60
    while len(_children(proc.pid)) < 2 and time.time() < deadline:
        time.sleep(0.05)
    workers = _children(proc.pid)
    time.sleep(0.5)                                                  # both workers are recording
    if how == "ctrl-c":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        os.kill(proc.pid, signal.SIGTERM)
    err = proc.communicate(timeout=30)[1].decode()
    assert proc.returncode == 130 and error_lines(err) == ["workbench collect: interrupted"], err
    assert not any(_alive(w) for w in workers) and not list(out.glob(".tmp-*"))
    assert all(read_bag(bag).record["success"] for bag in out.glob("episode_*"))


# --- 6. settings that silently mix ---------------------------------------------------------------

@pytest.mark.parametrize("flags, expected", [
    (["--image-size", "32"], "holds episodes recorded with --image-size 16; asked for 32"),
    (["--image-size", "16", "--image-format", "png"], "holds episodes recorded with --image-format 'jpeg'; asked for 'png'"),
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


def test_a_holdout_of_another_task_is_refused_and_one_of_demonstrations_is_noted(trained_run, tiny_dataset, tmp_path,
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


def test_analyze_knows_its_data_by_resolved_path_and_names_another_task(run_copy, tiny_dataset, tmp_path, capsys,
                                                                        monkeypatch):
    monkeypatch.chdir(tiny_dataset.parent.parent)                    # --data as a relative path from elsewhere
    rc = main(["analyze", "--encoders", str(run_copy), "--data", os.path.relpath(tiny_dataset),
               "--out", str(tmp_path / "a.json")])
    result = read_json(tmp_path / "a.json")
    assert rc == 0 and result["same_data"] and result["notes"] == []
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
    proc = subprocess.Popen([sys.executable, "-m", "workbench", *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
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
