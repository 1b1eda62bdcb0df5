"""One episode as one rosbag2, written (MCAP storage) and read (MCAP or sqlite3) with `rosbags`.

Topics, types and rates are the project's bag contract (see the README). The writer logs
simulation time in nanoseconds from the episode's start: control step t at round(t * 1e9 / 30),
each 100 Hz sensor sample at its own time.

The reader takes bags as a robot records them too (`ros2 bag record`: any folder name, sqlite3
or MCAP, wall-clock log times, other topics beside the contract's):

- topics outside the contract are ignored;
- every time is made relative to the episode start, the log time of the first /robot_state
  message (so sensor samples logged before it have negative times);
- /robot_state defines the control steps and /action pairs one-to-one with it; /joint_states
  and the cameras may run at their own rates: each step takes the latest message at or before it;
- a bag without /episode (a robot's recorder need not publish one) reads with task, seed,
  device and success unknown (None), rates measured, no calibration;
- /objects/pose (the true object poses, which only a simulator knows) is optional: without it
  the episode has no `objects`, which only the oracle condition needs.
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

from ..utils.errors import WorkbenchError
from ..utils.fsio import naming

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
    "/objects/pose": "geometry_msgs/msg/PoseArray",     # the simulator's true object poses (the oracle's input)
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
        if obs.objects is not None and len(obs.objects):
            pose = T["geometry_msgs/msg/Pose"]
            point, quat = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
            self._write("/objects/pose", ns, T["geometry_msgs/msg/PoseArray"](header=_header(ns, "world"), poses=[
                pose(position=point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                     orientation=quat(x=float(p[3]), y=float(p[4]), z=float(p[5]), w=float(p[6])))
                for p in obs.objects]))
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
    record: dict                                   # the /episode JSON (or what is known without it)
    step_ns: np.ndarray                            # [T] time of each control step, from the episode start
    state: np.ndarray                              # [T, 8] q_t
    action: np.ndarray                             # [T, A] a_t
    joints: np.ndarray                             # [T, J] measured joint positions
    joint_names: list[str]
    sensors: dict[str, tuple[np.ndarray, np.ndarray]]   # modality -> (times ns [N], counts [N, C])
    image_sizes: dict[str, tuple[int, int]]        # camera -> (height, width) of its images
    images: dict[str, np.ndarray] = field(default_factory=dict)   # camera -> [T, H, W, 3] (if decoded)
    encoded: dict[str, list[bytes]] = field(default_factory=dict)  # camera -> T JPEG/PNG files (if asked)
    objects: np.ndarray | None = None              # [T, n, 7] true object poses, where the bag has them

    @property
    def length(self) -> int:
        return len(self.step_ns)


def rate_hz(times_ns: np.ndarray) -> int | None:
    """A stream's rate to the nearest Hz, from its median interval (robust to a few late messages)."""
    if len(times_ns) < 2:
        return None
    return int(round(1e9 / float(np.median(np.diff(times_ns)))))


def bag_storage(path: Path) -> str:
    """The storage plugin a bag's metadata.yaml names ("mcap", "sqlite3", ...)."""
    for line in (Path(path) / "metadata.yaml").read_text(errors="replace").splitlines():
        key, _, value = line.strip().partition(":")
        if key == "storage_identifier":
            return value.strip().strip("'\"")
    return "unknown"


def bag_overview(path: Path) -> dict:
    """Every topic of a bag with its message count (contract or not) and its first log time, from
    its metadata alone (for `workbench info`)."""
    try:
        with Reader(path) as reader:
            topics: dict[str, int] = {}
            for c in reader.connections:
                topics[c.topic] = topics.get(c.topic, 0) + c.msgcount
            return {"topics": topics, "start_ns": reader.start_time}
    except Exception as e:   # noqa: BLE001 - rosbags raises several types for broken files
        raise WorkbenchError(f"bag {path}: cannot be opened ({type(e).__name__}: {e})") from None


def bag_image_format(path: Path) -> str | None:
    """The codec of a bag's camera images, "jpeg" or "png", from the first image's own bytes (the
    bag is the truth, not a summary beside it); None for a bag without camera images."""
    try:
        with Reader(path) as reader:
            cams = [c for c in reader.connections if c.topic in CAMERA_TOPICS.values() and c.msgcount]
            if not cams:
                return None
            _, _, raw = next(reader.messages(connections=cams[:1]))
            data = bytes(TYPESTORE.deserialize_cdr(raw, cams[0].msgtype).data[:8])
    except Exception as e:   # noqa: BLE001 - rosbags raises several types for broken files
        raise WorkbenchError(f"bag {path}: cannot be read ({type(e).__name__}: {e})") from None
    if data.startswith(b"\x89PNG"):
        return "png"
    if data.startswith(b"\xff\xd8"):
        return "jpeg"
    raise WorkbenchError(f"bag {path}: its images are neither JPEG nor PNG (first bytes {data.hex()})")


def _latest_at(times_ns: np.ndarray, step_ns: np.ndarray) -> np.ndarray:
    """Index of the latest message at or before each step (the first one for steps before it)."""
    return np.clip(np.searchsorted(times_ns, step_ns, side="right") - 1, 0, None)


def read_bag(path: Path, images: bool = True, encoded: bool = False) -> EpisodeData:
    """Read one episode bag; any problem is a WorkbenchError naming the bag and what is wrong.

    Without `images` only each camera's first image is decoded, for its size. `encoded` keeps each
    step's image as the bag holds it (the compressed file's bytes, not decoded)."""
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
        ours = [c for c in reader.connections if c.topic in TOPICS]       # /tf, /rosout, ... are ignored
        for c in ours:
            if c.msgtype != TOPICS[c.topic]:
                raise WorkbenchError(f"{where}: topic {c.topic} has type {c.msgtype}, expected {TOPICS[c.topic]}")
        present = {c.topic for c in ours}
        for topic in ("/robot_state", "/action", "/joint_states", *SENSOR_TOPICS.values()):
            if topic not in present:
                raise WorkbenchError(f"{where}: missing topic {topic}")
        series: dict[str, list] = {t: [] for t in TOPICS}
        try:
            wanted = [c for c in ours if images or encoded or "/camera/" not in c.topic]
            for conn, ns, raw in reader.messages(connections=wanted):
                series[conn.topic].append((ns, TYPESTORE.deserialize_cdr(raw, conn.msgtype)))
            if not images:
                for c in ours:
                    if "/camera/" in c.topic and c.msgcount and not series[c.topic]:
                        ns, raw = next(reader.messages(connections=[c]))[1:]
                        series[c.topic].append((ns, TYPESTORE.deserialize_cdr(raw, c.msgtype)))
        except Exception as e:   # noqa: BLE001
            raise WorkbenchError(f"{where}: truncated or corrupt ({type(e).__name__}: {e})") from None
    finally:
        reader.close()

    steps = series["/robot_state"]
    if not steps:
        raise WorkbenchError(f"{where}: /robot_state has no messages")
    if len(series["/action"]) != len(steps):
        raise WorkbenchError(f"{where}: /robot_state and /action have {len(steps)} and {len(series['/action'])} "
                             "messages; expected one action per control step")
    origin = steps[0][0]                           # the episode start: wall-clock or simulation time alike
    step_ns = np.array([ns for ns, _ in steps], dtype=np.int64) - origin
    state = np.stack([m.data for _, m in steps]).astype(np.float32)
    if state.shape[1] != 8:
        raise WorkbenchError(f"{where}: /robot_state carries {state.shape[1]} values, expected 8")
    action = np.stack([m.data for _, m in series["/action"]]).astype(np.float32)
    joint_msgs = series["/joint_states"]
    if not joint_msgs:
        raise WorkbenchError(f"{where}: /joint_states has no messages")
    joint_idx = _latest_at(np.array([ns for ns, _ in joint_msgs], dtype=np.int64) - origin, step_ns)
    joints = np.stack([joint_msgs[i][1].position for i in joint_idx])
    sensors = {}
    for modality, topic in SENSOR_TOPICS.items():
        msgs = series[topic]
        if not msgs:
            raise WorkbenchError(f"{where}: {topic} has no messages")
        counts = {len(m.data) for _, m in msgs}
        if len(counts) != 1:
            raise WorkbenchError(f"{where}: {topic} messages have differing channel counts {sorted(counts)}")
        sensors[modality] = (np.array([ns for ns, _ in msgs], dtype=np.int64) - origin,
                             np.stack([m.data for _, m in msgs]).astype(np.uint16))

    if series["/episode"]:
        try:
            record = json.loads(series["/episode"][-1][1].data)
        except json.JSONDecodeError as e:
            raise WorkbenchError(f"{where}: /episode is not JSON ({e})") from None
        for modality, topic in SENSOR_TOPICS.items():
            resting = record.get("calibration", {}).get(modality, {}).get("resting")
            channels = sensors[modality][1].shape[1]
            if resting is not None and len(resting) != channels:
                raise WorkbenchError(f"{where}: {topic} carries {channels} channels but its /episode record "
                                     f"calibrates {len(resting)} {modality} channels")
    else:
        record = {"task": None, "seed": None, "device": None, "success": None, "steps": len(steps),
                  "rates": {"control_hz": rate_hz(step_ns), "sensor_hz": rate_hz(sensors["tactile"][0])},
                  "note": "no /episode in the bag: task, seed, device, success and calibration unknown"}

    decoded, sizes, files = {}, {}, {}
    for cam, topic in CAMERA_TOPICS.items():
        msgs = series[topic]
        if not msgs:
            continue
        idx = _latest_at(np.array([ns for ns, _ in msgs], dtype=np.int64) - origin, step_ns)
        if encoded:
            files[cam] = [msgs[i][1].data.tobytes() for i in idx]
        try:
            if images:
                frames = {i: decode_image(msgs[i][1].data) for i in np.unique(idx)}
                decoded[cam] = np.stack([frames[i] for i in idx])
                sizes[cam] = decoded[cam].shape[1:3]
            else:
                sizes[cam] = decode_image(msgs[0][1].data).shape[:2]
        except Exception as e:   # noqa: BLE001
            raise WorkbenchError(f"{where}: {topic} holds an undecodable image ({e})") from None
    objects = None
    if series["/objects/pose"]:
        msgs = series["/objects/pose"]
        idx = _latest_at(np.array([ns for ns, _ in msgs], dtype=np.int64) - origin, step_ns)
        poses = [[[q.position.x, q.position.y, q.position.z, q.orientation.x, q.orientation.y, q.orientation.z,
                   q.orientation.w] for q in msgs[i][1].poses] for i in idx]
        if len({len(p) for p in poses}) != 1:
            raise WorkbenchError(f"{where}: /objects/pose messages hold differing numbers of poses")
        objects = np.asarray(poses, dtype=np.float32)
    return EpisodeData(path=path, record=record, step_ns=step_ns, state=state, action=action, joints=joints,
                       joint_names=list(joint_msgs[0][1].name), sensors=sensors,
                       image_sizes={c: tuple(int(v) for v in hw) for c, hw in sizes.items()}, images=decoded,
                       encoded=files, objects=objects)
