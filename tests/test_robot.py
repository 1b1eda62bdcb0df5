"""The robot model: URDF generated from the DH table, forward kinematics, IK, bad URDFs."""

import importlib.util
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from workbench.sim import kinematics as K
from workbench.sim.bullet import pb
from workbench.sim.robot import ARM_JOINTS, Robot
from workbench.utils.errors import WorkbenchError
from workbench.utils.paths import DEFAULT_URDF, ROBOTS_DIR


def _generator():
    spec = importlib.util.spec_from_file_location("generate_urdf", ROBOTS_DIR / "generate_urdf.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def robot():
    client = pb.connect(pb.DIRECT)
    yield Robot(client, DEFAULT_URDF)
    pb.disconnect(client)


def test_committed_urdf_matches_generator():
    assert DEFAULT_URDF.read_text() == _generator().urdf()


def test_urdf_masses_limits_and_inertials():
    root = ET.parse(DEFAULT_URDF).getroot()
    links = {link.get("name"): link for link in root.iter("link")}
    assert all(link.find("inertial") is not None for link in links.values())
    masses = [float(links[n].find("inertial/mass").get("value")) for n in
              ["shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link"]]
    assert masses == [3.761, 8.058, 2.846, 1.37, 1.3, 0.365]
    joints = {j.get("name"): j for j in root.iter("joint")}
    for name in ARM_JOINTS:
        limit = joints[name].find("limit")
        assert float(limit.get("velocity")) == pytest.approx(np.pi, rel=1e-5)
    stroke = float(joints["left_finger_joint"].find("limit").get("upper"))
    assert 2 * stroke == pytest.approx(0.14)
    names = set(links)
    for side in ("left", "right"):
        assert {f"{side}_tactile_cell_{k}" for k in range(3)} <= names
        assert len([n for n in names if n.startswith(f"{side}_proximity_")]) == 6


def test_forward_kinematics_matches_dh(robot):
    rng = np.random.default_rng(3)
    for q in [np.zeros(6), np.array([0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0])] + \
            list(rng.uniform(-np.pi, np.pi, (6, 6))):
        robot.reset_joints(q, np.zeros(2))
        pose = robot.link_pose("tool0")
        dh = K.flange_pose(q)
        assert np.linalg.norm(pose[:3, 3] - dh[:3, 3]) < 1e-3
        assert np.abs(pose[:3, :3] - dh[:3, :3]).max() < 1e-4


def test_dh_reference_values():
    # All joints at zero: the arm is stretched along -x, flange at (a2 + a3, -(d4 + d6), d1 - d5).
    pose = K.flange_pose(np.zeros(6))
    np.testing.assert_allclose(pose[:3, 3], [-0.425 - 0.3922, -0.1333 - 0.0996, 0.1625 - 0.0997], atol=1e-9)


def test_ik_reaches_a_pose(robot):
    q_goal = np.array([2.6, -1.4, 1.5, -1.7, -1.6, 0.9])
    target = K.tool_pose(q_goal, robot.tool_from_flange)
    q, err = K.solve_ik(target, q_goal + 0.1, robot.tool_from_flange, robot.arm_limits.lower,
                        robot.arm_limits.upper, iterations=50)
    assert err < 1e-5
    np.testing.assert_allclose(K.tool_pose(q, robot.tool_from_flange), target, atol=1e-5)


def test_rotvec_roundtrip():
    rng = np.random.default_rng(0)
    for r in list(rng.normal(size=(20, 3))) + [np.array([np.pi - 1e-6, 0, 0]), np.zeros(3)]:
        r = r if np.linalg.norm(r) <= np.pi else r / np.linalg.norm(r) * (np.linalg.norm(r) % np.pi)
        m = K.rotvec_to_matrix(r)
        np.testing.assert_allclose(K.rotvec_to_matrix(K.matrix_to_rotvec(m)), m, atol=1e-6)
        np.testing.assert_allclose(K.quat_to_matrix(K.matrix_to_quat(m)), m, atol=1e-9)


def test_missing_urdf_is_a_clear_error(tmp_path):
    client = pb.connect(pb.DIRECT)
    try:
        with pytest.raises(WorkbenchError, match="not found: .*nope.urdf"):
            Robot(client, tmp_path / "nope.urdf")
        bad = tmp_path / "bad.urdf"
        bad.write_text("<robot><link name='a'>")
        with pytest.raises(WorkbenchError, match="bad.urdf is not valid XML"):
            Robot(client, bad)
        partial = tmp_path / "partial.urdf"
        partial.write_text("<robot name='x'><link name='a'><inertial/></link></robot>")
        with pytest.raises(WorkbenchError, match="lacks shoulder_pan_joint"):
            Robot(client, partial)
    finally:
        pb.disconnect(client)
