"""Episode bags and dataset folders: round trip, plain rosbags reading, resume, crash safety,
bad bags, cache invalidation, replay into Rerun."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from workbench.cli import main
from workbench.data.bag import TOPICS, BagWriter, read_bag
from workbench.data.dataset import DatasetWriter, load_dataset
from workbench.record.collect import CollectConfig, EpisodeRecorder, collect_scripted, make_world
from workbench.record.episode import EpisodeLoop
from workbench.tasks import load_task
from workbench.utils.errors import WorkbenchError


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One PickCup expert episode recorded as PNG, with everything the world produced live."""
    root = tmp_path_factory.mktemp("roundtrip")
    world = make_world(32)
    task = load_task("pick_cup")
    loop = EpisodeLoop(world, task, seed=7)
    rec = EpisodeRecorder(world, root / "bag", "png")
    live = {"state": [], "action": [], "joints": [], "images": [], "tactile_hist": [], "proximity_hist": [],
            "samples": {"tactile": [], "proximity": []}}
    while not loop.finished:
        obs = loop.obs
        live["tactile_hist"].append(world.sensor_history("tactile"))
        live["proximity_hist"].append(world.sensor_history("proximity"))
        obs, action = loop.step()
        rec(obs, action)
        live["state"].append(obs.state)
        live["action"].append(action)
        live["joints"].append(obs.joints)
        live["images"].append(obs.images)
        for m in live["samples"]:
            live["samples"][m].append(obs.samples[m][1])
    record = rec.finish(task, loop.result(), "scripted")
    world.close()
    return root / "bag", live, record


def test_round_trip_reads_back_identical_arrays(recorded):
    bag, live, record = recorded
    ep = read_bag(bag)
    np.testing.assert_array_equal(ep.state, np.array(live["state"]))
    np.testing.assert_array_equal(ep.action, np.array(live["action"]))
    np.testing.assert_array_equal(ep.joints, np.array(live["joints"]))
    for cam in ("hand", "front"):
        np.testing.assert_array_equal(ep.images[cam], np.array([im[cam] for im in live["images"]]))
    for m in ("tactile", "proximity"):
        np.testing.assert_array_equal(ep.sensors[m][1], np.concatenate(live["samples"][m]))
    assert ep.record == json.loads(json.dumps(record))
    assert ep.record["success"] and ep.record["contact_onset"] is not None
    assert ep.step_ns[1] == 33_333_333 and np.all(np.diff(ep.sensors["tactile"][0]) == 10_000_000)


def test_reader_histories_match_the_live_ones(recorded, tmp_path):
    bag, live, _ = recorded
    shutil.copytree(bag, tmp_path / "episode_0000")
    (ep,) = load_dataset(tmp_path).episodes
    np.testing.assert_array_equal(ep.history("tactile", 50), np.array(live["tactile_hist"]))
    np.testing.assert_array_equal(ep.history("proximity", 50), np.array(live["proximity_hist"]))
    rest = np.array(ep.record["calibration"]["tactile"]["resting"], float)
    onset = None                              # independently: the first step whose latest live sample is 150 AD off rest
    for t, samples in enumerate(live["samples"]["tactile"]):
        if onset is None and len(samples) and np.max(np.abs(samples[-1].astype(float) - rest)) > 150:
            onset = t
    assert onset is not None and 100 < onset < len(live["state"]) - 30    # the expert grasps mid-episode
    assert ep.contact_onset == ep.record["contact_onset"] == onset
    assert (ep.phases[ep.contact_onset:] == 2).all() and (ep.phases[ep.contact_onset - 60:ep.contact_onset] == 1).all()


def test_bag_reads_with_plain_rosbags(recorded):
    bag, live, _ = recorded
    assert "storage_identifier: mcap" in (bag / "metadata.yaml").read_text() and (bag / "bag.mcap").is_file()
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(bag) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        counts = {c.topic: c.msgcount for c in reader.connections}
        for conn, ns, raw in reader.messages():
            msg = typestore.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == "/fingertip/proximity":
                assert len(msg.data) == 6
            if conn.topic == "/camera/front/image/compressed":
                assert msg.format == "png"
            if conn.topic == "/episode":
                assert json.loads(msg.data)["task"] == "pick_cup"
    steps = len(live["state"])
    assert counts["/robot_state"] == counts["/action"] == counts["/joint_states"] == steps
    assert counts["/camera/hand/image/compressed"] == steps and counts["/episode"] == 1
    assert counts["/fingertip/tactile"] == sum(len(s) for s in live["samples"]["tactile"])


def test_collect_resumes_and_tops_up(tmp_path):
    cfg = CollectConfig(task="pick_sponge", out=tmp_path / "ds", episodes=1, image_size=16)
    assert collect_scripted(cfg)["added"] == 1
    cfg.episodes = 2
    summary = collect_scripted(cfg)
    assert summary["added"] == 1 and summary["episodes"] == 2
    index = json.loads((tmp_path / "ds" / "index.json").read_text())
    assert [e["seed"] for e in index["episodes"]] == [0, 1] and index["next_seed"] == 2
    assert [e["name"] for e in index["episodes"]] == ["episode_0000", "episode_0001"]
    with pytest.raises(WorkbenchError, match="holds episodes recorded with task 'pick_sponge'; asked for 'pick_cup'"):
        DatasetWriter(tmp_path / "ds", {"task": "pick_cup"})


def test_collect_without_cameras_records_the_same_episode_but_its_images(tmp_path, tiny_dataset, capsys):
    """Held-out demonstrations for the probes: no camera topic, nothing else changed (rendering
    does not touch the physics); a topped-up folder keeps the setting; training refuses it."""
    out = tmp_path / "nc"
    assert main(["collect", "--task", "pick_cup", "--device", "scripted", "--headless", "--episodes", "1",
                 "--no-cameras", "--out", str(out)]) == 0
    bag = next(out.glob("episode_*"))
    with Reader(bag) as r:
        assert not [c.topic for c in r.connections if "/camera/" in c.topic and c.msgcount]
    blind, seen = read_bag(bag), read_bag(next(tiny_dataset.glob("episode_*")))     # both seed 0
    assert blind.images == {} and seen.images
    assert np.array_equal(blind.state, seen.state) and np.array_equal(blind.action, seen.action)
    assert all(np.array_equal(blind.sensors[m][1], seen.sensors[m][1]) for m in seen.sensors)
    assert json.loads((out / "index.json").read_text())["settings"]["cameras"] == []
    with pytest.raises(WorkbenchError, match=r"holds episodes recorded with cameras \[\]; asked for \['hand', 'front'\]"):
        collect_scripted(CollectConfig(task="pick_cup", out=out, episodes=2, image_size=16))
    capsys.readouterr()
    assert main(["train", "--data", str(out), "--no-encoders", "--out", str(tmp_path / "p")]) == 2
    assert "no hand camera images; the policy needs hand, front" in capsys.readouterr().err
    assert main(["collect", "--task", "pick_cup", "--device", "keyboard", "--no-cameras", "--episodes", "1",
                 "--out", str(tmp_path / "k")]) == 2
    assert "--no-cameras needs --device scripted" in capsys.readouterr().err


def test_killed_collection_keeps_every_saved_bag_whole(tmp_path):
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "workbench", "collect", "--task", "pick_cup", "--device", "scripted", "--headless",
           "--episodes", "5", "--image-size", "16", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:           # wait for one saved episode and the next one underway
            if len(list(out.glob("episode_*"))) >= 1 and list(out.glob(".tmp-*/episode/*.mcap")):
                break
            time.sleep(0.05)
        time.sleep(0.3)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    saved = sorted(out.glob("episode_*"))
    assert saved and list(out.glob(".tmp-*"))           # one was cut off mid-episode
    for bag in saved:
        ep = read_bag(bag)
        assert ep.record["success"] and ep.length == ep.record["steps"]
    ds = DatasetWriter(out, {"task": "pick_cup"})       # reopening cleans up and indexes what is there
    assert not list(out.glob(".tmp-*")) and ds.count == len(saved)
    assert len(load_dataset(out, images=False)) == len(saved)


def _bag_without(tmp_path, drop: str = "", channels: int = 6, wrong_type: bool = False) -> Path:
    """A small hand-made bag: 3 steps, optionally missing a topic, with odd channel counts or types."""
    from workbench.data.bag import TYPESTORE, T, _layout
    path = tmp_path / "episode_0000"
    w = BagWriter(path, ["j"] * 8, 30, "jpeg")
    for t in range(3):
        ns = t * 33_333_333
        for topic, n in (("/fingertip/tactile", 3), ("/fingertip/proximity", channels)):
            if topic != drop:
                w._write(topic, ns, T["std_msgs/msg/UInt16MultiArray"](layout=_layout("x", n), data=np.zeros(n, np.uint16)))
        w._write("/robot_state", ns, T["std_msgs/msg/Float32MultiArray"](layout=_layout("q", 8), data=np.zeros(8, np.float32)))
        w._write("/action", ns, T["std_msgs/msg/Float32MultiArray"](layout=_layout("a", 7), data=np.zeros(7, np.float32)))
        w._write("/joint_states", ns, T["sensor_msgs/msg/JointState"](
            header=__import__("workbench.data.bag", fromlist=["_header"])._header(ns, "b"), name=["j"] * 8,
            position=np.zeros(8), velocity=np.zeros(8), effort=np.zeros(8)))
    w.close({"task": "pick_cup", "seed": 0, "steps": 3, "success": True})
    if drop or wrong_type:
        # Rewrite without the dropped topic's connection (rosbags keeps declared-but-empty topics).
        from rosbags.rosbag2 import Reader, StoragePlugin, Writer
        other = tmp_path / "rewritten"
        with Reader(path) as r, Writer(other, version=9, storage_plugin=StoragePlugin.MCAP) as out:
            conns = {}
            for c in r.connections:
                if c.topic == drop:
                    continue
                msgtype = "std_msgs/msg/String" if wrong_type and c.topic == "/robot_state" else c.msgtype
                conns[c.id] = out.add_connection(c.topic, msgtype, typestore=TYPESTORE)
            for c, ns, raw in r.messages():
                if c.id in conns and not (wrong_type and c.topic == "/robot_state"):
                    out.write(conns[c.id], ns, raw)
        shutil.rmtree(path)
        other.rename(path)
    return path


def test_bad_bags_name_the_bag_and_the_problem(tmp_path):
    for case, kwargs, message in [
        ("missing", {"drop": "/fingertip/tactile"}, "missing topic /fingertip/tactile"),
        ("type", {"wrong_type": True}, "topic /robot_state has type std_msgs/msg/String, expected"),
    ]:
        bag = _bag_without(tmp_path / case, **kwargs)
        with pytest.raises(WorkbenchError, match=message) as e:
            read_bag(bag)
        assert str(bag) in str(e.value)
    bag = _bag_without(tmp_path / "channels", channels=4)
    with pytest.raises(WorkbenchError, match="proximity has 4 channels, expected 6"):
        load_dataset(bag.parent, expect_channels={"tactile": 3, "proximity": 6})
    with pytest.raises(WorkbenchError, match="not a rosbag2 folder"):
        read_bag(tmp_path)


def test_truncated_bag_is_reported_and_can_be_skipped(recorded, tmp_path):
    bag, _, _ = recorded
    for k in range(3):
        shutil.copytree(bag, tmp_path / f"episode_{k:04d}")
    mcap = tmp_path / "episode_0001" / "bag.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(WorkbenchError, match=r"bag .*episode_0001: (truncated or corrupt|cannot be opened)"):
        load_dataset(tmp_path, images=False)
    ds = load_dataset(tmp_path, images=False, skip_bad=True)
    assert [e.name for e in ds.episodes] == ["episode_0000", "episode_0002"]
    assert ds.skipped[0][0] == "episode_0001" and "episode_0001" in ds.skipped[0][1]


def test_cache_is_used_and_invalidated_when_a_bag_changes(recorded, tmp_path):
    bag, _, _ = recorded
    shutil.copytree(bag, tmp_path / "episode_0000")
    first = load_dataset(tmp_path, image_size=16)
    cached = list((tmp_path / ".cache").glob("*.npz"))
    assert len(cached) == 1 and first.episodes[0].images["hand"].shape[1:] == (16, 16, 3)
    again = load_dataset(tmp_path, image_size=16)
    np.testing.assert_array_equal(again.episodes[0].state, first.episodes[0].state)
    # Replace the bag by a different recording: the cache must not serve the old arrays.
    other = _bag_without(tmp_path / "other")
    shutil.rmtree(tmp_path / "episode_0000")
    shutil.copytree(other, tmp_path / "episode_0000")
    changed = load_dataset(tmp_path, image_size=16)
    assert changed.episodes[0].length == 3


def test_replay_writes_an_rrd(recorded, tmp_path, capsys):
    bag, _, _ = recorded
    shutil.copytree(bag, tmp_path / "ds" / "episode_0000")
    rrd = tmp_path / "replay.rrd"
    assert main(["replay", str(tmp_path / "ds"), "--episode", "0", "--rerun-save", str(rrd)]) == 0
    assert rrd.stat().st_size > 50_000
    from rerun.chunk import RrdReader
    summary = str(RrdReader(str(rrd)).store().summary())
    paths = set(RrdReader(str(rrd)).store().schema().entity_paths())
    assert {"/camera/hand", "/camera/front", "/sensors/tactile", "/sensors/proximity", "/state", "/action",
            "/phase", "/sensors/tactile/contact_threshold"} <= paths
    assert "frame_index" in summary and "timestamp" in summary
    assert main(["replay", str(tmp_path / "ds"), "--episode", "3", "--rerun-save", str(rrd)]) == 2
    assert "--episode 3 out of range" in capsys.readouterr().err


def test_collect_flags_are_checked(capsys, tmp_path):
    assert main(["collect", "--task", "pick_mug", "--device", "scripted", "--episodes", "1", "--out",
                 str(tmp_path)]) == 2
    assert "unknown task 'pick_mug'; expected one of" in capsys.readouterr().err
    assert main(["collect", "--task", "pick_cup", "--device", "keyboard", "--headless", "--episodes", "1",
                 "--out", str(tmp_path)]) == 2
    assert "--headless needs --device scripted" in capsys.readouterr().err
