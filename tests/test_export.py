"""`workbench export DIR --format lerobot`: a LeRobotDataset v3.0 read back frame by frame against
the source bags (a workbench dataset and robot-recorded sqlite3 bags), its refusals, `info` on it,
and (where `lerobot` imports) LeRobot's own loader on it."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from test_robot_bags import SQLITE3, START_NS, write_robot_bag

from workbench.cli import main
from workbench.data.bag import decode_image, read_bag
from workbench.data.dataset import load_dataset
from workbench.data.lerobot import frame_steps


def error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.strip()]


def read_export(out):
    info = json.loads((out / "meta" / "info.json").read_text())
    data = pq.read_table(sorted((out / "data").glob("*/*.parquet"))).to_pydict()
    episodes = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pydict()
    return info, data, episodes


@pytest.fixture(scope="module")
def exported(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "pick_cup_lerobot"
    assert main(["export", str(tiny_dataset), "--format", "lerobot", "--out", str(out)]) == 0
    return out


def test_every_frame_equals_the_source_bags(tiny_dataset, exported):
    info, data, episodes = read_export(exported)
    ds = load_dataset(tiny_dataset, images=False, announce=False)
    assert info["codebase_version"] == "v3.0" and info["fps"] == 30 and info["total_episodes"] == len(ds) == 3
    assert info["total_frames"] == len(data["index"]) == sum(ep.length for ep in ds.episodes)
    assert data["index"] == list(range(info["total_frames"]))
    assert info["features"]["observation.tactile"]["shape"] == [50, 3]
    assert info["features"]["observation.images.hand"] == {"dtype": "image", "shape": [16, 16, 3],
                                                           "names": ["height", "width", "channels"]}
    assert info["splits"] == {"train": "0:3"} and info["video_path"] is None
    ep_index = np.array(data["episode_index"])
    for e, ep in enumerate(ds.episodes):
        rows = np.flatnonzero(ep_index == e)
        assert [episodes[k][e] for k in ("dataset_from_index", "dataset_to_index", "length")] == [
            rows[0], rows[-1] + 1, ep.length]
        assert episodes["success"][e] is True and episodes["source"][e] == ep.name
        bag = read_bag(ep.path, images=True)
        pick = lambda key: np.array([data[key][i] for i in rows])    # noqa: E731
        assert np.array_equal(pick("frame_index"), np.arange(ep.length))
        assert np.allclose(pick("timestamp"), np.arange(ep.length) / 30, atol=1e-5)
        assert np.array_equal(pick("observation.state"), bag.state)
        assert np.array_equal(pick("action"), bag.action)
        for m in ("tactile", "proximity"):
            assert np.array_equal(pick(f"observation.{m}"), ep.history(m, 50))
        for cam in ("hand", "front"):
            frames = np.stack([decode_image(data[f"observation.images.{cam}"][i]["bytes"]) for i in rows])
            assert np.array_equal(frames, bag.images[cam])


def test_the_metadata_describe_the_frames(exported):
    info, data, episodes = read_export(exported)
    stats = json.loads((exported / "meta" / "stats.json").read_text())
    state = np.array(data["observation.state"])
    assert np.allclose(stats["observation.state"]["mean"], state.mean(0), atol=1e-5)
    assert np.allclose(stats["observation.state"]["std"], state.std(0), atol=1e-4)
    assert stats["observation.state"]["count"] == [len(state)]
    tactile = np.array(data["observation.tactile"])
    assert np.allclose(stats["observation.tactile"]["max"], tactile.max((0, 1)))
    assert np.array(stats["observation.images.front"]["mean"]).shape == (3, 1, 1)
    assert 0 < np.array(stats["observation.images.front"]["mean"]).min() < 1
    tasks = pq.read_table(exported / "meta" / "tasks.parquet")
    assert tasks.column("task").to_pylist() == ["grasp the white cup around its wall and lift it by >= 10 cm"]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]
    assert set(data["task_index"]) == {0} and episodes["tasks"] == [[tasks.column("task")[0].as_py()]] * 3
    assert info["features"]["observation.tactile"]["names"]["channel"] == [f"left_tactile_cell_{i}" for i in range(3)]


def test_info_summarises_an_export(exported, capsys):
    assert main(["info", str(exported)]) == 0
    out = capsys.readouterr().out
    assert f"{exported}: LeRobotDataset v3.0, 3 episodes," in out and "success        3 of 3" in out
    assert "observation.proximity                    float32 [50, 6]" in out


def test_robot_bags_with_jittered_stamps_are_put_on_the_frame_grid(tmp_path):
    root = tmp_path / "lab"
    root.mkdir()
    write_robot_bag(root / "rosbag2_a", SQLITE3, steps=9)
    write_robot_bag(root / "rosbag2_b", SQLITE3, steps=9, start_ns=START_NS + 60 * 10**9, record=False)
    for fps, stride in ((30, 1), (15, 2), (10, 3)):
        out = tmp_path / f"lr{fps}"
        assert main(["export", str(root), "--out", str(out), "--fps", str(fps), "--sensor-history", "1"]) == 0
        info, data, episodes = read_export(out)
        frames = 8 // stride + 1                                       # steps 0..8, the last at 8/30 s
        assert info["fps"] == fps and episodes["length"] == [frames] * 2
        state = np.array(data["observation.state"])[:frames, 0]
        assert np.array_equal(state, np.arange(0, 9, stride))         # step t holds t: frame k is step k*stride
        assert np.allclose(data["timestamp"][:frames], np.arange(frames) / fps, atol=1e-5)
        assert info["features"]["observation.proximity"]["shape"] == [6]
        tasks = pq.read_table(out / "meta" / "tasks.parquet").column("task").to_pylist()
        assert tasks == ["grasp the white cup around its wall and lift it by >= 10 cm",
                         "unspecified task (the bag has no /episode record)"]
        assert episodes["success"] == [True, None]


def test_frame_steps_take_the_nearest_step():
    ns = np.array([0, 33_400_000, 66_000_000, 101_000_000, 133_300_000])     # jittered 30 Hz
    assert frame_steps(ns, 30).tolist() == [0, 1, 2, 3, 4]
    assert frame_steps(ns, 15).tolist() == [0, 2, 4]
    assert frame_steps(np.array([0]), 30).tolist() == [0]


def test_refusals_are_one_line_and_leave_nothing_behind(tiny_dataset, exported, tmp_path, capsys):
    before = sorted(p.name for p in exported.rglob("*"))
    assert main(["export", str(tiny_dataset), "--out", str(exported)]) == 2
    assert error_lines(capsys.readouterr().err) == [
        f"workbench export: error: --out {exported} exists and is not empty; give --overwrite to replace an "
        "earlier export, or choose another --out"]
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    assert main(["export", str(tiny_dataset), "--out", str(other), "--overwrite"]) == 2
    assert "holds something other than a LeRobot export" in capsys.readouterr().err
    assert (other / "keep.txt").read_text() == "mine"
    fresh = tmp_path / "fresh"
    assert main(["export", str(tiny_dataset), "--out", str(fresh), "--fps", "7"]) == 2
    assert error_lines(capsys.readouterr().err) == [
        "workbench export: error: --fps 7 does not divide the data's control rate of 30 Hz (frames are control "
        "steps, never interpolated); expected one of 1, 2, 3, 5, 6, 10, 15, 30"]
    assert not fresh.exists() and sorted(p.name for p in exported.rglob("*")) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_episodes_that_differ_are_named(tmp_path, capsys):
    root = tmp_path / "lab"
    root.mkdir()
    write_robot_bag(root / "rosbag2_a", SQLITE3)
    write_robot_bag(root / "rosbag2_b", SQLITE3, start_ns=START_NS + 60 * 10**9)
    write_robot_bag(root / "rosbag2_c", SQLITE3, start_ns=START_NS + 120 * 10**9, image=24)
    out = tmp_path / "lr"
    assert main(["export", str(root), "--out", str(out)]) == 2
    lines = error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "rosbag2_c: hand images 24x24, not 16x16" in lines[0]
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["lab"]


def test_an_interrupted_export_leaves_nothing_and_overwrite_replaces_an_export(tiny_dataset, tmp_path, monkeypatch,
                                                                              capsys):
    import workbench.data.lerobot as lerobot

    out = tmp_path / "lr"
    assert main(["export", str(tiny_dataset), "--out", str(out), "--sensor-history", "1"]) == 0
    calls = []

    def read_then_stop(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return read_bag(*args, **kwargs)

    monkeypatch.setattr(lerobot, "read_bag", read_then_stop)
    assert main(["export", str(tiny_dataset), "--out", str(out), "--overwrite"]) == 130
    assert json.loads((out / "meta" / "info.json").read_text())["features"]["observation.tactile"]["shape"] == [3]
    assert [p.name for p in tmp_path.iterdir()] == ["lr"]              # the old export, whole; no temporary
    monkeypatch.undo()
    assert main(["export", str(tiny_dataset), "--out", str(out), "--overwrite"]) == 0
    assert json.loads((out / "meta" / "info.json").read_text())["features"]["observation.tactile"]["shape"] == [50, 3]
    assert [p.name for p in tmp_path.iterdir()] == ["lr"]


def test_lerobot_loads_the_export_and_iterates_a_batch(exported):
    """Only where LeRobot imports beside the installed torch (it is no dependency of the workbench)."""
    lerobot_dataset = pytest.importorskip("lerobot.datasets.lerobot_dataset")
    import torch

    ds = lerobot_dataset.LeRobotDataset("local/pick_cup_lerobot", root=exported,
                                        delta_timestamps={"action": [k / 30 for k in range(16)]})
    assert len(ds) == json.loads((exported / "meta" / "info.json").read_text())["total_frames"]
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=8)))
    assert batch["action"].shape == (8, 16, 7) and batch["observation.tactile"].shape == (8, 50, 3)
    assert batch["observation.images.hand"].shape == (8, 3, 16, 16)
    assert batch["task"][0].startswith("grasp the white cup")
