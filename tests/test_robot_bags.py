"""Bags as a robot records them (`ros2 bag record` on a UR5e cell): rosbag2_<date> folder names,
sqlite3 (ROS 2 Humble's default) and MCAP storage, wall-clock log times, topics outside the
contract, sensors and joints at their own rates; one bag as a dataset; `workbench info`."""

import json

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from workbench.cli import main
from workbench.data.bag import TOPICS, TYPESTORE, encode_image, read_bag
from workbench.data.dataset import load_dataset
from workbench.utils.errors import WorkbenchError

T = TYPESTORE.types
START_NS = 1_797_264_720 * 10**9            # 2026-12-14 16:12:00 UTC, as the robot's clock logs it
SQLITE3, MCAP = StoragePlugin.SQLITE3, StoragePlugin.MCAP


def _array(kind: str, values):
    dim = T["std_msgs/msg/MultiArrayDimension"](label="", size=len(values), stride=len(values))
    dtype = np.uint16 if kind == "UInt16" else np.float32
    return T[f"std_msgs/msg/{kind}MultiArray"](layout=T["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0),
                                                data=np.asarray(values, dtype))


def _header(ns: int):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id="base")


def write_robot_bag(path, storage=SQLITE3, steps=6, start_ns=START_NS, proximity=6, resting=6, control_hz=30,
                    image=16, record=True):
    """A recording as the robot's `ros2 bag record` leaves it: wall-clock log times with jitter, the
    100 Hz sensors streaming from 50 ms before the first control step, /joint_states at the driver's
    60 Hz, cameras 5 ms after each step, /tf, /rosout and a driver topic beside the contract's.

    Values are counters so that a test can tell which message ended up at which step: state and
    action of step t hold t, the joint message k holds k, the image of step t is grey level 20 t."""
    messages = []                                        # (log time, topic, message)
    period = 10**9 // control_hz
    for k in range(-5, steps * 100 // control_hz + 2):
        ns = start_ns + k * 10_000_000 + 37_000
        messages.append((ns, "/fingertip/tactile", _array("UInt16", [300 + k % 3] * 3)))
        messages.append((ns, "/fingertip/proximity", _array("UInt16", [200 + k] * proximity)))
    for k in range(-1, steps * 60 // control_hz + 2):
        ns = start_ns - 2_000_000 + k * 10**9 // 60
        messages.append((ns, "/joint_states", T["sensor_msgs/msg/JointState"](
            header=_header(ns), name=[f"j{i}" for i in range(8)], position=np.full(8, float(k)),
            velocity=np.zeros(8), effort=np.zeros(8))))
    for t in range(steps):
        ns = start_ns + t * period + 800 * (t % 2)
        messages.append((ns, "/robot_state", _array("Float32", [t] * 8)))
        messages.append((ns, "/action", _array("Float32", [t] * 7)))
        for cam in ("hand", "front"):
            jpeg = encode_image(np.full((image, image, 3), 20 * t, np.uint8), "jpeg")
            messages.append((ns + 5_000_000, f"/camera/{cam}/image/compressed", T["sensor_msgs/msg/CompressedImage"](
                header=_header(ns), format="jpeg", data=np.frombuffer(jpeg, np.uint8))))
    for k in range(steps * 50 // control_hz):
        messages.append((start_ns + k * 20_000_000, "/tf", T["tf2_msgs/msg/TFMessage"](transforms=[])))
    messages.append((start_ns - 10**8, "/rosout", T["rcl_interfaces/msg/Log"](
        stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), level=20, name="ur_robot_driver",
        msg="Robot connected", file="", function="", line=0)))
    messages.append((start_ns, "/speed_scaling_state_broadcaster/speed_scaling", T["std_msgs/msg/Float64"](data=1.0)))
    if record:
        messages.append((start_ns + steps * period, "/episode", T["std_msgs/msg/String"](data=json.dumps({
            "task": "pick_cup", "seed": 3, "device": "spacemouse", "success": True, "steps": steps,
            "calibration": {"tactile": {"resting": [300] * 3}, "proximity": {"resting": [200] * resting}}}))))
    types = {**TOPICS, "/tf": "tf2_msgs/msg/TFMessage", "/rosout": "rcl_interfaces/msg/Log",
             "/speed_scaling_state_broadcaster/speed_scaling": "std_msgs/msg/Float64"}
    with Writer(path, version=8, storage_plugin=storage) as writer:
        conns = {}
        for ns, topic, msg in sorted(messages, key=lambda m: m[0]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, types[topic], typestore=TYPESTORE)
            writer.write(conns[topic], ns, TYPESTORE.serialize_cdr(msg, types[topic]))
    return path


@pytest.fixture
def robot_folder(tmp_path):
    """Two recordings, one sqlite3 and one MCAP, written out of name order, beside a folder that is no bag."""
    root = tmp_path / "ur5e_lab"
    root.mkdir()
    write_robot_bag(root / "rosbag2_2026_12_14-16_20_00", MCAP, start_ns=START_NS + 480 * 10**9)
    write_robot_bag(root / "rosbag2_2026_12_14-16_12_00", SQLITE3)
    (root / "notes").mkdir()
    (root / "notes" / "operator.txt").write_text("cup moved by hand after take 1")
    return root


def test_a_folder_of_robot_bags_reads_in_name_order_from_the_episode_start(robot_folder, capsys):
    ds = load_dataset(robot_folder)
    assert [ep.name for ep in ds.episodes] == ["rosbag2_2026_12_14-16_12_00", "rosbag2_2026_12_14-16_20_00"]
    assert capsys.readouterr().out.strip() == (f"{robot_folder}: 2 bags (mcap, sqlite3): "
                                               "rosbag2_2026_12_14-16_12_00, rosbag2_2026_12_14-16_20_00")
    for ep in ds.episodes:
        assert ep.length == 6 and ep.step_ns[0] == 0
        np.testing.assert_allclose(ep.step_ns, np.arange(6) * 33_333_333, atol=1000)
        np.testing.assert_array_equal(ep.state[:, 0], np.arange(6))
        times, counts = ep.sensors["proximity"]
        assert times[0] == -50_000_000 + 37_000 and counts[0, 0] == 195      # samples before the start are kept
        assert ep.history("proximity", 1)[2, 0, 0] == 206                    # latest at 66.7 ms: the 60 ms sample
        # /joint_states at 60 Hz, 2 ms ahead of the steps: step t takes message k = 2 t.
        np.testing.assert_array_equal(ep.joints[:, 0], 2 * np.arange(6))
        # Each camera image arrives 5 ms after its step, so step t shows the image of step t - 1.
        grey = ep.images["hand"].reshape(6, -1).mean(1)
        np.testing.assert_allclose(grey, 20 * np.array([0, 0, 1, 2, 3, 4]), atol=3)
        assert ep.record["task"] == "pick_cup" and ep.image_sizes == {"hand": (16, 16), "front": (16, 16)}


def test_one_bag_folder_is_a_dataset_wherever_one_is_accepted(robot_folder, tmp_path, capsys):
    bag = robot_folder / "rosbag2_2026_12_14-16_20_00"
    (ep,) = load_dataset(bag, images=False).episodes
    assert ep.name == bag.name and ep.images == {} and ep.image_sizes["front"] == (16, 16)
    assert not (bag / ".cache").exists() and list((robot_folder / ".cache").glob(f"{bag.name}-*.npz"))
    rrd = tmp_path / "one.rrd"
    assert main(["replay", str(bag), "--rerun-save", str(rrd)]) == 0 and rrd.stat().st_size > 1000
    assert main(["replay", str(robot_folder), "--episode", "1", "--rerun-save", str(rrd)]) == 0
    assert "1 bag (mcap): rosbag2_2026_12_14-16_20_00" in capsys.readouterr().out
    assert main(["replay", str(robot_folder / "notes"), "--rerun-save", str(rrd)]) == 2
    assert "notes is no rosbag2 bag and holds none" in capsys.readouterr().err
    assert main(["info", str(bag)]) == 0
    assert capsys.readouterr().out.startswith(f"{bag}: 1 bag, 1 usable (mcap 1), ")


def test_a_bag_without_an_episode_record_reads_with_task_and_success_unknown(tmp_path):
    ep = read_bag(write_robot_bag(tmp_path / "rosbag2_2026_12_14-17_00_00", record=False), images=False)
    assert ep.record["task"] is None and ep.record["success"] is None and ep.record["seed"] is None
    assert ep.record["rates"] == {"control_hz": 30, "sensor_hz": 100} and "no /episode" in ep.record["note"]
    (loaded,) = load_dataset(tmp_path, images=False).episodes
    assert loaded.resting("tactile") is None and loaded.contact_onset is None


def test_a_channel_count_that_disagrees_with_the_episode_record_is_named(tmp_path):
    bag = write_robot_bag(tmp_path / "rosbag2_2026_12_14-17_05_00", proximity=5, resting=6)
    with pytest.raises(WorkbenchError, match=r"bag .*rosbag2_2026_12_14-17_05_00: /fingertip/proximity carries 5 "
                                             r"channels but its /episode record calibrates 6 proximity channels"):
        read_bag(bag)


def test_episodes_that_differ_from_the_others_are_named(tmp_path, capsys):
    write_robot_bag(tmp_path / "rosbag2_2026_12_14-17_10_00", MCAP, record=False)
    write_robot_bag(tmp_path / "rosbag2_2026_12_14-17_11_00", SQLITE3, record=False, proximity=5, control_hz=15,
                    image=8)
    write_robot_bag(tmp_path / "rosbag2_2026_12_14-17_12_00", MCAP, record=False)
    with pytest.raises(WorkbenchError) as e:
        load_dataset(tmp_path)
    message = str(e.value)
    assert message.startswith(f"{tmp_path}: episodes differ from each other: rosbag2_2026_12_14-17_11_00: ")
    for part in ("control rate 15 Hz, not 30 Hz as in 2 of 3 episodes", "proximity channels 5, not 6",
                 "hand images 8x8, not 16x16"):
        assert part in message
    assert "17_10_00" not in message and "17_12_00" not in message
    ds = load_dataset(tmp_path, images=False, skip_bad=True)
    assert [ep.name for ep in ds.episodes] == ["rosbag2_2026_12_14-17_10_00", "rosbag2_2026_12_14-17_12_00"]
    assert ds.skipped[0][0] == "rosbag2_2026_12_14-17_11_00" and "differs from the other episodes" in ds.skipped[0][1]
    assert "left out 1: rosbag2_2026_12_14-17_11_00" in capsys.readouterr().out


def test_info_summarises_robot_bags(robot_folder, capsys):
    write_robot_bag(robot_folder / "rosbag2_2026_12_14-16_30_00", start_ns=START_NS + 1080 * 10**9, record=False)
    assert main(["info", str(robot_folder)]) == 0
    out = capsys.readouterr().out
    for line in ("ur5e_lab: 3 bags, 3 usable (sqlite3 2, mcap 1)", "task           pick_cup 2, unknown 1",
                 "devices        spacemouse 2, unknown 1", "success        yes 2, unknown 1",
                 "steps          median 6 (6 … 6), 18 in all = 0.6 s at 30 Hz", "images         hand 16x16, front 16x16",
                 "tactile 3 channels at 100 Hz, proximity 6 channels at 100 Hz; control 30 Hz, action size 7",
                 "recorded       2026-12-14T16:11:59+00:00 … 2026-12-14T16:29:59+00:00",     # first messages: /rosout
                 "other topics   /rosout, /speed_scaling_state_broadcaster/speed_scaling, /tf (not read)",
                 "note           1 × no /episode in the bag"):
        assert line in out
    table = out.splitlines()[-3:]
    assert table[0].split()[0].endswith("_12_00") and table[2].split()[:4] == ["rosbag2_2026_12_14-16_30_00", "?", "?", "?"]


def test_info_on_a_workbench_dataset(tiny_dataset, capsys):
    assert main(["info", str(tiny_dataset), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    index = json.loads((tiny_dataset / "index.json").read_text())
    assert [e["name"] for e in info["episodes"]] == [e["name"] for e in index["episodes"]]
    assert [e["contact_onset"] for e in info["episodes"]] == [e["contact_onset"] for e in index["episodes"]]
    assert info["tasks"] == {"pick_cup": 3} and info["devices"] == {"scripted": 3} and info["storage"] == {"mcap": 3}
    assert info["success"] == {"True": 3} and info["episodes"][0]["image_sizes"] == {"hand": "16x16", "front": "16x16"}
    assert info["bytes"] == sum(f.stat().st_size for f in tiny_dataset.glob("episode_*/*"))
    assert all(e["recorded_at"] for e in info["episodes"]) and info["other_topics"] == []
