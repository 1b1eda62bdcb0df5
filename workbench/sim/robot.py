"""The UR5e + gripper inside a PyBullet client: joint/link lookup, commands and measured state.

`Robot` knows names and indices; it holds no controller state. The controller (twist -> IK ->
joint targets) lives in `world.py`, so that every device drives the robot the same way.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..utils.errors import WorkbenchError
from .bullet import pb
from .kinematics import matrix_to_rotvec, quat_to_matrix

ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
              "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
FINGER_JOINTS = ("left_finger_joint", "right_finger_joint")
PAD_STIFFNESS = 2.0e4     # N/m per contact, rubber pad over the FSR
PAD_DAMPING = 150.0       # N s/m
REQUIRED_LINKS = ("tool0", "tcp", "hand_camera", "left_fingertip", "right_fingertip")


def check_urdf(path: Path) -> None:
    """Fail with one clear line if the URDF is missing, not XML, or lacks a joint/link we drive."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"robot URDF not found: {path} (expected robots/ur5e_2f140.urdf; "
                             "regenerate it with `python robots/generate_urdf.py`)")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise WorkbenchError(f"robot URDF {path} is not valid XML: {e}") from None
    if root.tag != "robot":
        raise WorkbenchError(f"robot URDF {path}: root element is <{root.tag}>, expected <robot>")
    joints = {j.get("name") for j in root.iter("joint")}
    links = {link.get("name") for link in root.iter("link")}
    missing = [j for j in ARM_JOINTS + FINGER_JOINTS if j not in joints]
    missing += [f"link {n}" for n in REQUIRED_LINKS if n not in links]
    if missing:
        raise WorkbenchError(f"robot URDF {path} lacks {', '.join(missing)}")
    for link in root.iter("link"):
        if link.find("inertial") is None:
            raise WorkbenchError(f"robot URDF {path}: link {link.get('name')!r} has no <inertial>")


@dataclass(frozen=True)
class JointLimits:
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class Robot:
    """Handles of one loaded robot; `client` is the PyBullet physics client id."""

    def __init__(self, client: int, urdf: Path, base_position=(0.0, 0.0, 0.0)):
        check_urdf(urdf)
        self.client = client
        self.id = pb.loadURDF(str(urdf), basePosition=base_position, useFixedBase=True,
                              flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        lower, upper, vel, eff = [], [], [], []
        for i in range(pb.getNumJoints(self.id, physicsClientId=client)):
            info = pb.getJointInfo(self.id, i, physicsClientId=client)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        for name in ARM_JOINTS + FINGER_JOINTS:
            info = pb.getJointInfo(self.id, self.joint_index[name], physicsClientId=client)
            lower.append(info[8]); upper.append(info[9]); eff.append(info[10]); vel.append(info[11])
        self.arm = [self.joint_index[n] for n in ARM_JOINTS]
        self.fingers = [self.joint_index[n] for n in FINGER_JOINTS]
        self.arm_limits = JointLimits(*(np.array(x[:6]) for x in (lower, upper, vel, eff)))
        self.finger_limits = JointLimits(*(np.array(x[6:]) for x in (lower, upper, vel, eff)))
        self.base_position = np.array(base_position, dtype=float)
        # All motors off except the ones we drive: PyBullet enables velocity motors by default.
        for i in range(pb.getNumJoints(self.id, physicsClientId=client)):
            pb.setJointMotorControl2(self.id, i, pb.VELOCITY_CONTROL, force=0.0, physicsClientId=client)
        # Rubber-like pads grip, and are compliant: with rigid contacts the solver may put a whole
        # grasp's force on any one of several touching cells; a stiff spring spreads it as a
        # rubber pad does. The rest of the robot is smooth and rigid.
        for name, i in self.link_index.items():
            if "tactile_cell" in name:
                pb.changeDynamics(self.id, i, lateralFriction=1.5, spinningFriction=0.01,
                                  contactStiffness=PAD_STIFFNESS, contactDamping=PAD_DAMPING, physicsClientId=client)
            elif name.endswith("fingertip"):
                pb.changeDynamics(self.id, i, lateralFriction=1.5, spinningFriction=0.01, physicsClientId=client)
        self.tool_from_flange = self._relative(self.link_index["tool0"], self.link_index["tcp"])
        # PyBullet ignores <mimic>: couple the fingers with a gear constraint, as the 2F-140's
        # linkage does, and drive only the left one. Both then close symmetrically.
        left, right = self.fingers
        gear = pb.createConstraint(self.id, left, self.id, right, pb.JOINT_GEAR, [0, 1, 0], [0, 0, 0], [0, 0, 0],
                                   physicsClientId=client)
        pb.changeConstraint(gear, gearRatio=-1, maxForce=500, erp=0.2, physicsClientId=client)

    # --- geometry -------------------------------------------------------------------------
    def link_pose(self, link: str | int) -> np.ndarray:
        """4x4 world pose of a link frame (URDF frame, not its centre of mass)."""
        idx = self.link_index[link] if isinstance(link, str) else link
        st = pb.getLinkState(self.id, idx, computeForwardKinematics=True, physicsClientId=self.client)
        pose = np.eye(4)
        pose[:3, :3] = quat_to_matrix(st[5])
        pose[:3, 3] = st[4]
        return pose

    def _relative(self, a: int, b: int) -> np.ndarray:
        return np.linalg.inv(self.link_pose(a)) @ self.link_pose(b)

    def links_of(self, prefix: str) -> set[int]:
        return {i for name, i in self.link_index.items() if name.startswith(prefix)}

    # --- state ----------------------------------------------------------------------------
    def reset_joints(self, arm: np.ndarray, fingers: np.ndarray) -> None:
        for j, v in zip(self.arm + self.fingers, np.concatenate([arm, fingers])):
            pb.resetJointState(self.id, j, float(v), 0.0, physicsClientId=self.client)

    def joint_positions(self) -> np.ndarray:
        """Measured positions of the 6 arm joints then the 2 finger joints."""
        states = pb.getJointStates(self.id, self.arm + self.fingers, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> np.ndarray:
        states = pb.getJointStates(self.id, self.arm + self.fingers, physicsClientId=self.client)
        return np.array([s[1] for s in states])

    def tcp_pose(self) -> np.ndarray:
        return self.link_pose("tcp")

    def state_vector(self) -> np.ndarray:
        """q_t (P = 8): TCP position (3), TCP rotation vector (3), finger openings (2), measured."""
        pose = self.tcp_pose()
        fingers = self.joint_positions()[6:]
        return np.concatenate([pose[:3, 3], matrix_to_rotvec(pose[:3, :3]), fingers]).astype(np.float32)

    # --- commands -------------------------------------------------------------------------
    def command(self, arm: np.ndarray, finger: float, finger_force: float) -> None:
        """Joint-position targets for the arm and for the (driven, left) finger."""
        pb.setJointMotorControlArray(
            self.id, self.arm, pb.POSITION_CONTROL, targetPositions=list(arm),
            forces=list(self.arm_limits.effort), positionGains=[0.3] * 6, velocityGains=[1.0] * 6,
            physicsClientId=self.client)
        pb.setJointMotorControl2(self.id, self.fingers[0], pb.POSITION_CONTROL, targetPosition=float(finger),
                                 force=finger_force, maxVelocity=float(self.finger_limits.velocity[0]),
                                 positionGain=0.2, velocityGain=1.0, physicsClientId=self.client)
