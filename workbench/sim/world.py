"""The simulated cell: PyBullet world, robot, scene, cameras and fingertip sensors.

One `World.step(command)` advances one 30 Hz control step, for every device alike (keyboard,
3D mouse, scripted expert, trained policy), so recording and evaluating run the same loop:

    physics 300 Hz  | | | | | | | | | | | | | | | | | | | | | | | | | | | | | |
    sensors 100 Hz  x     x     x     x     x     x     x     x     x     x     x
    control  30 Hz  S                   S                   S                   S
                    t=0                 t=1                 t=2                 t=3

Each control step runs 10 physics steps; a sensor sample is taken after every 3rd, so three
control steps hold exactly ten samples. The observation returned by `step` carries the samples
taken since the previous observation; `sensor_history(name, L)` gives the latest L.

A task's cell (`cell.py`, applied by its scene builder) may delay the cameras: then a mirror
world renders the capture the frame clock delivers (2-4 steps old, or an earlier one where a
frame was dropped), from the snapshot kept of that step, so the physics never knows.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence, Union

import numpy as np

from ..utils.errors import WorkbenchError
from ..utils.paths import DEFAULT_URDF
from .bullet import pb
from .cameras import Camera, CameraConfig, default_cameras
from .cell import CLEAN_TABLE_COLOR, CellDraw, FrameClock, add_noise
from .kinematics import rotvec_to_matrix, solve_ik, tool_pose
from .robot import Robot
from .sensors import SampleBuffer, SensorModality, default_sensors
from .snapshot import apply_snapshot, snapshot
from . import textures

# Home: TCP 0.5 m in front of the base, 0.3 m above the table, pointing down, fingers along y.
HOME_JOINTS = (2.87172, -1.59276, 1.65092, -1.62896, -1.57079, 1.30093)
GRIPPER_MAX = 0.14   # m, fully open (2F-140 stroke)
TABLE_TOP = 0.0      # m, z of the table surface
# m, z of the floor: a lab bench's top stands 0.72-0.90 m above it (EN 527 desks 0.74 m); 0.75 m here.
# Only what leaves the table reaches it (a rolled-off pen fell for ever before, to z = -76 m).
FLOOR_Z = TABLE_TOP - 0.75
FLOOR_COLOR = (0.35, 0.35, 0.38, 1.0)   # grey linoleum
ROBOT_KEEPOUT = 0.20  # m, radius of the disc around the robot base where nothing starts
DISTRACTOR = "distractor"   # the name the cell's distractors go by (finger contacts, the view from above)


@dataclass
class WorldConfig:
    physics_hz: int = 300
    control_hz: int = 30
    sensor_hz: int = 100
    cameras: dict[str, CameraConfig] = field(default_factory=default_cameras)
    gui: bool = False
    urdf: Path = DEFAULT_URDF
    home: tuple[float, ...] = HOME_JOINTS
    history: int = 50                       # L: sensor samples per history
    max_linear_speed: float = 0.25          # m/s, twist commands are clipped to this
    max_angular_speed: float = 1.5          # rad/s
    finger_force: float = 40.0              # N, grasp force limit of the gripper drive
    settle_s: float = 0.3                   # physics time to let the scene come to rest at reset
    workspace_low: tuple[float, float, float] = (0.20, -0.45, 0.035)   # TCP bounds (m)
    workspace_high: tuple[float, float, float] = (0.85, 0.45, 0.60)
    table_reflectivity: float = 0.35
    robot_reflectivity: float = 0.5

    def __post_init__(self):
        for rate in (self.control_hz, self.sensor_hz):
            if rate <= 0 or self.physics_hz % rate:
                raise WorkbenchError(f"physics_hz {self.physics_hz} must be a multiple of {rate} Hz")
        if len(self.home) != 6:
            raise WorkbenchError(f"home needs 6 arm joint positions, got {len(self.home)}")

    @property
    def dt(self) -> float:
        return 1.0 / self.control_hz


@dataclass(frozen=True)
class TwistCommand:
    """End-effector twist (vx, vy, vz, wx, wy, wz) in the world frame about the TCP [m/s, rad/s],
    and the commanded gripper opening [m, 0 = closed .. 0.14 = open]."""
    twist: np.ndarray
    gripper: float


@dataclass(frozen=True)
class JointCommand:
    """Commanded arm joint positions [rad] and gripper opening [m], as a policy outputs them."""
    joints: np.ndarray
    gripper: float


Command = Union[TwistCommand, JointCommand]


@dataclass(frozen=True)
class Part:
    """A primitive of a compound body: a box (half extents) or a z-axis cylinder (radius, length)."""
    kind: str
    size: tuple[float, ...]
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
SceneBuilder = Callable[["World", np.random.Generator], None]


@dataclass
class Observation:
    step: int                                   # control step index t
    time: float                                 # simulation time [s] since the episode start
    state: np.ndarray                           # q_t (8): TCP position, rotation vector, 2 finger openings
    joints: np.ndarray                          # measured positions: 6 arm joints, 2 finger joints
    joint_velocities: np.ndarray
    images: dict[str, np.ndarray]               # camera name -> HxWx3 uint8
    samples: dict[str, tuple[np.ndarray, np.ndarray]]   # modality -> (times [n], counts [n, C]) since last obs
    frame_step: int = 0                         # the control step whose capture the images show (latency, drops)
    objects: np.ndarray | None = None           # [n, 7] the task objects' true poses (position, quaternion xyzw)


class World:
    """`mirror`: a world that only renders snapshots of another (its cameras' delayed frames, or
    the render worker's); it applies a cell's looks but keeps no frame clock of its own."""

    def __init__(self, config: WorldConfig | None = None, sensors: Sequence[SensorModality] | None = None,
                 mirror: bool = False):
        self.config = config or WorldConfig()
        self.is_mirror = mirror
        self.cell = CellDraw()
        self._mirror: World | None = None
        self._clock: FrameClock | None = None
        c = self.config
        self.client = pb.connect(pb.GUI if c.gui else pb.DIRECT)
        self.sensors = list(default_sensors() if sensors is None else sensors)
        self.cameras = {name: Camera(name, cc) for name, cc in c.cameras.items()}
        self.substeps_per_control = c.physics_hz // c.control_hz
        self.substeps_per_sample = c.physics_hz // c.sensor_hz
        capacity = max(c.history, 2 * c.sensor_hz)
        self.buffers = {s.name: SampleBuffer(s.channels, capacity) for s in self.sensors}
        self.robot: Robot | None = None
        self._reflectivity: dict[int, float] = {}

    # --- episode --------------------------------------------------------------------------
    def reset(self, seed: int, scene: SceneBuilder | None = None) -> Observation:
        """Rebuild the world from scratch so that the same seed gives a bit-identical episode."""
        c = self.config
        scene_rng, sensor_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
        cl = self.client
        pb.resetSimulation(physicsClientId=cl)
        pb.setPhysicsEngineParameter(fixedTimeStep=1.0 / c.physics_hz, numSolverIterations=50,
                                     deterministicOverlappingPairs=1, physicsClientId=cl)
        pb.setGravity(0, 0, -9.81, physicsClientId=cl)
        self._reflectivity = {}
        self.seed = seed
        self.table = self.add_box((0.8, 0.8, 0.025), (0.3, 0.0, TABLE_TOP - 0.025), mass=0.0, color=CLEAN_TABLE_COLOR,
                                  reflectivity=c.table_reflectivity, friction=0.6)
        self.objects: dict[str, int] = {}     # task objects by name, filled by the scene builder
        self.distractors: list[int] = []      # other things on the bench, as the cell places them
        self.apply_cell(CellDraw())
        self.robot = Robot(cl, c.urdf)
        self._reflectivity[self.robot.id] = c.robot_reflectivity
        self.home = np.array(c.home, dtype=float)
        self.robot.reset_joints(self.home, np.full(2, GRIPPER_MAX / 2))
        self.q_cmd = self.home.copy()
        self.gripper_cmd = GRIPPER_MAX
        self.target = tool_pose(self.q_cmd, self.robot.tool_from_flange)
        if scene is not None:
            scene(self, scene_rng)
        # After the scene, so the task objects keep their body ids. No expert episode's camera sees it (checked).
        self.floor = self.add_box((1.5, 1.5, 0.025), (0.3, 0.0, FLOOR_Z - 0.025), mass=0.0, color=FLOOR_COLOR,
                                  friction=0.6)
        self._apply_targets()
        for _ in range(int(round(c.settle_s * c.physics_hz))):
            pb.stepSimulation(physicsClientId=cl)
        self.initial_poses = {name: self.body_pose(body) for name, body in self.objects.items()}
        self.step_index = 0
        self.substep = 0
        for s in self.sensors:
            s.attach(self, sensor_rng)
        for b in self.buffers.values():
            b.clear()
        self._pending = {s.name: 0 for s in self.sensors}
        self._sample()
        self._start_frame_clock(seed, scene)
        return self.observe()

    def step(self, command: Command, render: bool = True) -> Observation:
        """Apply a_t, advance one control step, return the observation at t+1 (without camera
        images when `render` is False)."""
        if self.robot is None:
            raise WorkbenchError("World.step called before World.reset")
        self._set_command(command)
        self._apply_targets()
        for _ in range(self.substeps_per_control):
            pb.stepSimulation(physicsClientId=self.client)
            self.substep += 1
            for s in self.sensors:
                s.on_substep(self)
            if self.substep % self.substeps_per_sample == 0:
                self._sample()
        self.step_index += 1
        return self.observe(render)

    @property
    def action(self) -> np.ndarray:
        """a_t: commanded arm joint positions (6) + commanded gripper opening (1), float32."""
        return np.concatenate([self.q_cmd, [self.gripper_cmd]]).astype(np.float32)

    @property
    def time(self) -> float:
        return self.substep / self.config.physics_hz

    # --- observation ----------------------------------------------------------------------
    def observe(self, render: bool = True) -> Observation:
        frame = self._tick_frames()
        samples = {}
        for name, buf in self.buffers.items():
            n = self._pending[name]
            samples[name] = buf.latest(n) if n else (np.zeros(0), np.zeros((0, buf.values.shape[1]), np.uint16))
            self._pending[name] = 0
        return Observation(
            step=self.step_index, time=self.time, state=self.robot.state_vector(),
            joints=self.robot.joint_positions(), joint_velocities=self.robot.joint_velocities(),
            images={name: self.render(name) for name in self.cameras} if render else {},
            samples=samples, frame_step=frame, objects=self.object_poses())

    def render(self, camera: str) -> np.ndarray:
        """The image `camera` delivers at the current step: the capture the frame clock names,
        with the cell's noise."""
        if camera not in self.cameras:
            raise WorkbenchError(f"unknown camera {camera!r}; expected one of: {', '.join(self.cameras) or '(none)'}")
        if self._clock is None:
            return self.finish_image(camera, self.cameras[camera].render(self), self.step_index)
        frame = self._frame
        if self._mirror_frame != frame:
            apply_snapshot(self._mirror, self._snapshots[frame])
            self._mirror_frame = frame
        return self.finish_image(camera, self._mirror.cameras[camera].render(self._mirror), frame)

    def finish_image(self, camera: str, image: np.ndarray, frame_step: int) -> np.ndarray:
        """The cell's sensor noise on a rendered capture (none in a clean cell)."""
        if not self.cell.image_noise:
            return image
        return add_noise(image, self.cell.image_noise, (abs(self.seed), frame_step, list(self.cameras).index(camera)))

    def frame_snapshot(self) -> list[tuple]:
        """What the cameras show at the current step, for a render worker to draw."""
        return snapshot(self) if self._clock is None else self._snapshots[self._frame]

    # --- the cell -------------------------------------------------------------------------
    def apply_cell(self, cell: CellDraw) -> None:
        """This episode's cell (a task's scene builder calls it, after placing the objects):
        light, camera pose, table colour, textures and distractors now; latency and drops once
        the scene has settled (`reset`)."""
        self.cell = cell
        for cam in self.cameras.values():
            cam.place(cell.eye_offset, cell.target_offset, cell.light, cell.hand_mount, cell.front_pose)
            if cell.hand_mount is not None and cam.config.mount and self.robot is not None:
                # The URDF's camera housing is not there: the camera sits where the cell mounts it.
                pb.changeVisualShape(self.robot.id, self.robot.link_index[cam.config.mount], rgbaColor=[0, 0, 0, 0],
                                     physicsClientId=self.client)
        pb.changeVisualShape(self.table, -1, rgbaColor=list(cell.table_color or CLEAN_TABLE_COLOR),
                             physicsClientId=self.client)
        if cell.table_grain is not None:
            textures.apply(self.client, self.table, textures.grain(cell.table_color or CLEAN_TABLE_COLOR,
                                                                   *cell.table_grain))
        if cell.object_print is not None:
            contrast, seed = cell.object_print
            for k, body in enumerate(self.objects.values()):
                color = pb.getVisualShapeData(body, physicsClientId=self.client)[0][7]
                textures.apply(self.client, body, textures.bands(color, contrast, seed + k))
        for d in cell.distractors:
            part = (Part("box", (d.size, d.size, d.height / 2), (0.0, 0.0, d.height / 2)) if d.shape == "box"
                    else Part("cylinder", (d.size, d.height), (0.0, 0.0, d.height / 2)))
            self.distractors.append(self.add_body([part], (d.x, d.y, TABLE_TOP), (0.0, 0.0, np.sin(d.yaw / 2),
                                                  np.cos(d.yaw / 2)), mass=cell.distractor_mass, color=d.color,
                                                  reflectivity=cell.distractor_reflectivity))

    def footprints(self) -> tuple[tuple[float, float, float], ...]:
        """Discs (x, y, radius; m) that the task's objects and the robot's base stand on: where
        the cell's distractors may not."""
        out = [(0.0, 0.0, ROBOT_KEEPOUT)]
        for body in self.objects.values():
            lo, hi = pb.getAABB(body, physicsClientId=self.client)
            out.append(((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, float(np.hypot(hi[0] - lo[0], hi[1] - lo[1]) / 2)))
        return tuple(out)

    def _start_frame_clock(self, seed: int, scene) -> None:
        self._clock = None
        if self.is_mirror or not self.cell.delays_frames or not self.cameras:
            return
        if self._mirror is None:
            self._mirror = World(dataclasses.replace(self.config, gui=False), sensors=[], mirror=True)
        self._mirror.reset(seed, scene)
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3,)))
        self._clock = FrameClock(self.cell.latency, self.cell.frame_drop, rng)
        self._snapshots, self._frame, self._mirror_frame = {}, 0, None

    def _tick_frames(self) -> int:
        """Once per control step: the step whose capture the cameras deliver now."""
        if self._clock is None:
            return self.step_index
        if len(self._clock.kept) == self.step_index:
            self._snapshots[self.step_index] = snapshot(self)
            self._frame = self._clock.tick()
            for old in [k for k in self._snapshots if k < self._frame]:
                del self._snapshots[old]
        return self._frame

    def sensor_history(self, modality: str, length: int | None = None) -> np.ndarray:
        """The latest L samples of a modality ending at the current step, [L, C] uint16."""
        if modality not in self.buffers:
            raise WorkbenchError(f"unknown sensor {modality!r}; expected one of: {', '.join(self.buffers)}")
        return self.buffers[modality].history(length or self.config.history)

    def sensor(self, name: str) -> SensorModality:
        for s in self.sensors:
            if s.name == name:
                return s
        raise WorkbenchError(f"unknown sensor {name!r}; expected one of: {', '.join(self.buffers)}")

    def _sample(self) -> None:
        for s in self.sensors:
            self.buffers[s.name].push(self.time, s.read(self))
            self._pending[s.name] += 1

    # --- scene helpers --------------------------------------------------------------------
    def add_body(self, parts: Sequence[Part], position, orientation=(0, 0, 0, 1), mass: float = 0.1,
                 color=(0.8, 0.8, 0.8, 1), reflectivity: float = 0.5, friction: float = 0.8,
                 contact_stiffness: float | None = None, contact_damping: float | None = None) -> int:
        """One rigid body made of primitive parts; mass 0 makes it static.

        `contact_stiffness`/`contact_damping` (N/m, N s/m) make its contacts compliant, e.g. a sponge.
        """
        cl = self.client
        kinds = [pb.GEOM_BOX if p.kind == "box" else pb.GEOM_CYLINDER for p in parts]
        half = [list(p.size) if p.kind == "box" else [0, 0, 0] for p in parts]
        radii = [p.size[0] if p.kind == "cylinder" else 0 for p in parts]
        lengths = [p.size[1] if p.kind == "cylinder" else 0 for p in parts]
        pos = [list(p.position) for p in parts]
        orn = [list(p.orientation) for p in parts]
        col = pb.createCollisionShapeArray(kinds, radii=radii, halfExtents=half, lengths=lengths,
                                           collisionFramePositions=pos, collisionFrameOrientations=orn,
                                           physicsClientId=cl)
        vis = pb.createVisualShapeArray(kinds, radii=radii, halfExtents=half, lengths=lengths,
                                        visualFramePositions=pos, visualFrameOrientations=orn, physicsClientId=cl)
        body = pb.createMultiBody(mass, col, vis, position, orientation, physicsClientId=cl)
        pb.changeVisualShape(body, -1, rgbaColor=list(color), physicsClientId=cl)
        dyn = {"lateralFriction": friction, "spinningFriction": 0.002, "rollingFriction": 0.0005}
        if contact_stiffness is not None:
            dyn.update(contactStiffness=contact_stiffness, contactDamping=contact_damping or 0.1 * contact_stiffness)
        pb.changeDynamics(body, -1, physicsClientId=cl, **dyn)
        self.set_reflectivity(body, reflectivity)
        return body

    def add_box(self, half_extents, position, orientation=(0, 0, 0, 1), **kwargs) -> int:
        return self.add_body([Part("box", tuple(half_extents))], position, orientation, **kwargs)

    def object_poses(self) -> np.ndarray:
        """[n, 7] every task object's position and quaternion (xyzw), in `objects` order."""
        return np.array([np.concatenate(self.body_pose(b)) for b in self.objects.values()], dtype=np.float32
                        ).reshape(-1, 7)

    def body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """(position, quaternion xyzw) of a body's base."""
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return np.array(pos), np.array(orn)

    def set_reflectivity(self, body: int, value: float) -> None:
        """Optical reflectivity in [0, 1] seen by the proximity sensors (dark sponge ~0.1, white cup ~0.9)."""
        if not 0.0 <= value <= 1.0:
            raise WorkbenchError(f"reflectivity {value} outside [0, 1]")
        self._reflectivity[body] = value

    def reflectivity(self, body: int, link: int = -1) -> float:
        return self._reflectivity.get(body, 0.5)

    # --- control --------------------------------------------------------------------------
    def _set_command(self, command: Command) -> None:
        lim = self.robot.arm_limits
        gripper = float(command.gripper)
        if not (np.isfinite(gripper) and 0.0 <= gripper <= GRIPPER_MAX):
            raise WorkbenchError(f"gripper command {gripper!r} m outside [0, {GRIPPER_MAX}]")
        if isinstance(command, JointCommand):
            q = np.asarray(command.joints, dtype=float)
            if q.shape != (6,) or not np.all(np.isfinite(q)):
                raise WorkbenchError(f"joint command must be 6 finite arm joint positions, got {q.tolist()}")
            bad = np.flatnonzero((q < lim.lower) | (q > lim.upper))
            if bad.size:
                from .robot import ARM_JOINTS
                j = int(bad[0])
                raise WorkbenchError(f"joint command {ARM_JOINTS[j]} = {q[j]:.4f} rad outside "
                                     f"[{lim.lower[j]:.4f}, {lim.upper[j]:.4f}]")
            self.q_cmd = q
            self.target = tool_pose(q, self.robot.tool_from_flange)
        elif isinstance(command, TwistCommand):
            tw = np.asarray(command.twist, dtype=float)
            if tw.shape != (6,) or not np.all(np.isfinite(tw)):
                raise WorkbenchError(f"twist command must be 6 finite numbers, got {tw.tolist()}")
            self._integrate_twist(tw)
        else:
            raise WorkbenchError(f"unknown command type {type(command).__name__}; expected TwistCommand or JointCommand")
        self.gripper_cmd = gripper

    def _integrate_twist(self, twist: np.ndarray) -> None:
        c, dt = self.config, self.config.dt
        v, w = twist[:3], twist[3:]
        v = v * min(1.0, c.max_linear_speed / max(np.linalg.norm(v), 1e-12))
        w = w * min(1.0, c.max_angular_speed / max(np.linalg.norm(w), 1e-12))
        target = self.target.copy()
        target[:3, 3] = np.clip(target[:3, 3] + v * dt, c.workspace_low, c.workspace_high)
        target[:3, :3] = rotvec_to_matrix(w * dt) @ target[:3, :3]
        lim = self.robot.arm_limits
        q, err = solve_ik(target, self.q_cmd, self.robot.tool_from_flange, lim.lower, lim.upper, iterations=8)
        # Joint speed limit: never command more than one control step's worth of motion.
        self.q_cmd = self.q_cmd + np.clip(q - self.q_cmd, -lim.velocity * dt, lim.velocity * dt)
        # Where the target cannot be reached (singularity, limits, speed), hold what was achieved
        # so that an operator's unreachable request does not wind up.
        reached = err < 1e-4 and np.array_equal(self.q_cmd, q)
        self.target = target if reached else tool_pose(self.q_cmd, self.robot.tool_from_flange)

    def _apply_targets(self) -> None:
        self.robot.command(self.q_cmd, self.gripper_cmd / 2.0, self.config.finger_force)

    def tcp_pose(self) -> np.ndarray:
        return self.robot.tcp_pose()

    def objects_from_above(self) -> list[tuple[str, float, float, float]]:
        """Each task object's name, x and y (m) and the height of its top above the table; then the
        cell's distractors, each named DISTRACTOR."""
        out = []
        for name, body in [*self.objects.items(), *((DISTRACTOR, body) for body in self.distractors)]:
            (x, y, _), _ = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
            top = pb.getAABB(body, physicsClientId=self.client)[1][2]
            out.append((name, x, y, top - TABLE_TOP))
        return out

    def finger_contacts(self) -> dict[str, list[str]]:
        """What each finger ("left", "right") touches now: task objects by name, "table", "floor" or "distractor"."""
        names = ({body: name for name, body in self.objects.items()} | {self.table: "table", self.floor: "floor"}
                 | {body: DISTRACTOR for body in self.distractors})
        contacts = pb.getContactPoints(bodyA=self.robot.id, physicsClientId=self.client)
        out = {}
        for side in ("left", "right"):
            links = self.robot.links_of(f"{side}_")
            out[side] = sorted({names.get(c[2], "object") for c in contacts if c[2] != self.robot.id and c[3] in links})
        return out

    def in_gripper(self, name: str) -> bool:
        """The task object `name` touches both fingers and nothing but the robot: held, resting on
        nothing (read from the simulator for reports, never a policy input)."""
        contacts = pb.getContactPoints(bodyA=self.objects[name], physicsClientId=self.client)
        if not contacts or any(c[2] != self.robot.id for c in contacts):
            return False
        links = {c[4] for c in contacts}
        return all(links & self.robot.links_of(f"{side}_") for side in ("left", "right"))

    def close(self) -> None:
        if self._mirror is not None:
            self._mirror.close()
        if pb.isConnected(self.client):
            pb.disconnect(self.client)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

