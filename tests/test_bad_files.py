"""Damaged and mistyped files: a cache is rebuilt, a primary file or run file is named (the file, the
field, what was expected), never a traceback."""

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from test_bad_input import SCRIPTED, assert_one_error, error_lines, in_process, workbench
from test_policy import TINY as TINY_POLICY

from workbench.cli import main
from workbench.data.dataset import load_dataset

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
