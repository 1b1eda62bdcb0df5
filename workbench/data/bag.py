"""One episode as one rosbag2 (MCAP storage), written and read with `rosbags` (no ROS needed).

Topics, types and rates are the project's bag contract (see the README). Log times are simulation
time in nanoseconds from the episode's start. Control step t is logged at round(t * 1e9 / 30) ns;
each 100 Hz sensor sample at its own time.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ..errors import WorkbenchError
from ..fsio import naming

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
T = TYPESTORE.types

TOPICS = {
    "/fingertip/tactile": "std_msgs/msg/UInt16MultiArray",
    "/fingertip/proximity": "std_msgs/msg/UInt16MultiArray",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/robot_state": "std_msgs/msg/Float32MultiArray",
    "/action": "std_msgs/msg/Float32MultiArray",
    "/camera/hand/image/compressed": "sensor_msgs/msg/CompressedImage",
    "/camera/front/image/compressed": "sensor_msgs/msg/CompressedImage",
    "/episode": "std_msgs/msg/String",
}
SENSOR_TOPICS = {"tactile": "/fingertip/tactile", "proximity": "/fingertip/proximity"}
CAMERA_TOPICS = {"hand": "/camera/hand/image/compressed", "front": "/camera/front/image/compressed"}
IMAGE_FORMATS = ("jpeg", "png")


def _ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


def _header(ns: int, frame: str):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id=frame)


def _layout(label: str, size: int):
    dim = T["std_msgs/msg/MultiArrayDimension"](label=label, size=size, stride=size)
    return T["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0)


def encode_image(rgb: np.ndarray, fmt: str, quality: int = 90) -> bytes:
    buf = io.BytesIO()
    if fmt == "jpeg":
        Image.fromarray(rgb).save(buf, format="JPEG", quality=quality)
    else:
        Image.fromarray(rgb).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def decode_image(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(bytes(data))).convert("RGB"))


class BagWriter:
    """Streams one episode into a rosbag2 folder. `close(record)` writes /episode and finishes."""

    def __init__(self, path: Path, joint_names: list[str], control_hz: int, image_format: str = "jpeg"):
        if image_format not in IMAGE_FORMATS:
            raise WorkbenchError(f"image format {image_format!r} unknown; expected one of: {', '.join(IMAGE_FORMATS)}")
        self.path = Path(path)
        self.joint_names = list(joint_names)
        self.control_hz = control_hz
        self.image_format = image_format
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conn = {topic: self.writer.add_connection(topic, msgtype, typestore=TYPESTORE)
                     for topic, msgtype in TOPICS.items()}
        self.steps = 0
        self.last_ns = 0

    def _write(self, topic: str, ns: int, msg) -> None:
        with naming(self.path):                   # a full disk names the bag being written
            self.writer.write(self.conn[topic], ns, TYPESTORE.serialize_cdr(msg, TOPICS[topic]))
        self.last_ns = max(self.last_ns, ns)

    def write_step(self, obs, action: np.ndarray) -> None:
        """The sensor samples since the previous step, then state, joints, images and a_t of step t."""
        for modality, (times, values) in obs.samples.items():
            topic = SENSOR_TOPICS[modality]
            for t, v in zip(times, values):
                msg = T["std_msgs/msg/UInt16MultiArray"](layout=_layout(modality, len(v)), data=np.asarray(v, np.uint16))
                self._write(topic, _ns(t), msg)
        ns = _ns(obs.step / self.control_hz)
        n = len(self.joint_names)
        self._write("/joint_states", ns, T["sensor_msgs/msg/JointState"](
            header=_header(ns, "base_link"), name=self.joint_names, position=np.asarray(obs.joints, np.float64),
            velocity=np.asarray(obs.joint_velocities, np.float64), effort=np.zeros(n)))
        self._write("/robot_state", ns, T["std_msgs/msg/Float32MultiArray"](
            layout=_layout("q", 8), data=np.asarray(obs.state, np.float32)))
        self._write("/action", ns, T["std_msgs/msg/Float32MultiArray"](
            layout=_layout("a", len(action)), data=np.asarray(action, np.float32)))
        for cam, rgb in obs.images.items():
            self._write(CAMERA_TOPICS[cam], ns, T["sensor_msgs/msg/CompressedImage"](
                header=_header(ns, f"{cam}_camera"), format=self.image_format,
                data=np.frombuffer(encode_image(rgb, self.image_format), np.uint8)))
        self.steps += 1

    def close(self, record: dict) -> None:
        self._write("/episode", self.last_ns, T["std_msgs/msg/String"](data=json.dumps(record, sort_keys=True)))
        with naming(self.path):
            self.writer.close()

    def abort(self) -> None:
        try:
            self.writer.close()
        except Exception:   # noqa: BLE001 - the folder is being thrown away anyway
            pass


@dataclass
class EpisodeData:
    """Everything one bag holds, as arrays. T = control steps, N = sensor samples."""
    path: Path
    record: dict                                   # the /episode JSON
    step_ns: np.ndarray                            # [T] log time of each control step
    state: np.ndarray                              # [T, 8] q_t
    action: np.ndarray                             # [T, A] a_t
    joints: np.ndarray                             # [T, J] measured joint positions
    joint_names: list[str]
    sensors: dict[str, tuple[np.ndarray, np.ndarray]]   # modality -> (times ns [N], counts [N, C])
    images: dict[str, np.ndarray] = field(default_factory=dict)   # camera -> [T, H, W, 3] (if decoded)

    @property
    def length(self) -> int:
        return len(self.step_ns)


def read_bag(path: Path, images: bool = True) -> EpisodeData:
    """Read one episode bag; any problem is a WorkbenchError naming the bag and what is wrong."""
    path = Path(path)
    where = f"bag {path}"
    if not (path / "metadata.yaml").is_file():
        raise WorkbenchError(f"{where}: not a rosbag2 folder (no metadata.yaml)")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as e:   # noqa: BLE001 - rosbags raises several types for broken files
        raise WorkbenchError(f"{where}: cannot be opened ({type(e).__name__}: {e})") from None
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        for topic in ("/robot_state", "/action", "/joint_states", "/episode", *SENSOR_TOPICS.values()):
            if topic not in topics:
                raise WorkbenchError(f"{where}: missing topic {topic}")
            if topics[topic] != TOPICS[topic]:
                raise WorkbenchError(f"{where}: topic {topic} has type {topics[topic]}, expected {TOPICS[topic]}")
        wanted = [c for c in reader.connections if images or "/camera/" not in c.topic]
        series: dict[str, list] = {t: [] for t in topics}
        try:
            for conn, ns, raw in reader.messages(connections=wanted):
                series[conn.topic].append((ns, TYPESTORE.deserialize_cdr(raw, conn.msgtype)))
        except WorkbenchError:
            raise
        except Exception as e:   # noqa: BLE001
            raise WorkbenchError(f"{where}: truncated or corrupt ({type(e).__name__}: {e})") from None
    finally:
        reader.close()

    if not series["/episode"]:
        raise WorkbenchError(f"{where}: no /episode record (the recording did not finish)")
    try:
        record = json.loads(series["/episode"][-1][1].data)
    except json.JSONDecodeError as e:
        raise WorkbenchError(f"{where}: /episode is not JSON ({e})") from None
    steps = series["/robot_state"]
    if not steps:
        raise WorkbenchError(f"{where}: /robot_state has no messages")
    if not (len(series["/action"]) == len(series["/joint_states"]) == len(steps)):
        raise WorkbenchError(f"{where}: /robot_state, /action and /joint_states have {len(steps)}, "
                             f"{len(series['/action'])} and {len(series['/joint_states'])} messages; expected equal counts")
    step_ns = np.array([ns for ns, _ in steps], dtype=np.int64)
    state = np.stack([m.data for _, m in steps]).astype(np.float32)
    if state.shape[1] != 8:
        raise WorkbenchError(f"{where}: /robot_state carries {state.shape[1]} values, expected 8")
    action = np.stack([m.data for _, m in series["/action"]]).astype(np.float32)
    joints = np.stack([m.position for _, m in series["/joint_states"]])
    sensors = {}
    for modality, topic in SENSOR_TOPICS.items():
        msgs = series[topic]
        if not msgs:
            raise WorkbenchError(f"{where}: {topic} has no messages")
        counts = {len(m.data) for _, m in msgs}
        if len(counts) != 1:
            raise WorkbenchError(f"{where}: {topic} messages have differing channel counts {sorted(counts)}")
        sensors[modality] = (np.array([ns for ns, _ in msgs], dtype=np.int64),
                             np.stack([m.data for _, m in msgs]).astype(np.uint16))
    decoded = {}
    if images:
        for cam, topic in CAMERA_TOPICS.items():
            msgs = series.get(topic, [])
            if not msgs:
                continue
            if len(msgs) != len(steps):
                raise WorkbenchError(f"{where}: {topic} has {len(msgs)} images for {len(steps)} steps")
            try:
                decoded[cam] = np.stack([decode_image(m.data) for _, m in msgs])
            except Exception as e:   # noqa: BLE001
                raise WorkbenchError(f"{where}: {topic} holds an undecodable image ({e})") from None
    return EpisodeData(path=path, record=record, step_ns=step_ns, state=state, action=action, joints=joints,
                       joint_names=list(series["/joint_states"][0][1].name), sensors=sensors, images=decoded)
