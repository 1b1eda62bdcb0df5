"""Bad input, faults and concurrent use: every verb answers with its exit code and exactly one
stderr line naming the thing, no traceback, and loses nothing (issue 10's nine classes;
damaged and mistyped files are in test_bad_files.py, misuse that mixes, misleads or
starts oddly in test_misuse.py).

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

import pytest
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
     "unknown condition 'clip'; expected all or a comma-separated list of: vision, none, image, image-pair, propra"),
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


def test_device_cuda_without_a_cuda_device_is_one_line_before_anything_is_created(tiny_dataset, tmp_path):
    import torch
    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present")
    for verb, extra in (("pretrain", ["--method", "propra"]), ("train", ["--no-encoders"])):
        proc = workbench(verb, "--data", tiny_dataset, *extra, "--out", tmp_path / verb, "--device", "cuda")
        assert_one_error(proc, None, verb, "--device cuda: no CUDA device is available")
        assert not (tmp_path / verb).exists()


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
