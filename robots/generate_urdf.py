"""Write `ur5e_2f140.urdf`: a UR5e arm with a 2F-140-style parallel gripper and fingertip modules.

The URDF is generated so that the kinematic numbers live in one place (the DH table below) and
every link gets an inertial computed from its primitive geometry. Run it after editing:

    python robots/generate_urdf.py

Geometry is built from primitives (cylinders and boxes) on purpose: TinyRenderer draws them
several times faster than the OBJ meshes of the real robot, and rendering is the simulation's
bottleneck. `tests/test_robot.py` checks that the committed URDF equals this script's output.

Frames follow the DH convention of the UR5e (Universal Robots / ROS-Industrial
`default_kinematics.yaml`): joint i's origin is Tx(a[i-1]) Rx(alpha[i-1]) Tz(d[i]) in link i-1,
so the chain multiplies out to the standard DH product. The base frame is the DH base frame
(unlike the ROS URDF, whose base_link is turned 180 degrees about z).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from workbench.sim.kinematics import DH_A, DH_ALPHA, DH_D  # noqa: E402  (the one copy of the DH table)

# --- UR5e (e-Series) -------------------------------------------------------------------
ARM_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
              "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
ARM_LINKS = ["shoulder_link", "upper_arm_link", "forearm_link",
             "wrist_1_link", "wrist_2_link", "wrist_3_link"]
ARM_MASSES = [3.761, 8.058, 2.846, 1.37, 1.3, 0.365]
ARM_RADII = [0.060, 0.054, 0.040, 0.035, 0.035, 0.032]
ARM_EFFORT = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
ARM_VELOCITY = [math.pi] * 6            # 180 deg/s
ARM_LIMIT = [2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi]

# --- gripper (Robotiq 2F-140 style: 140 mm stroke, two coupled prismatic fingers) --------
COUPLING_LEN = 0.015
BODY = (0.06, 0.16, 0.08)               # x, y, z of the housing below the coupling
FINGER_Z0 = COUPLING_LEN + BODY[2]      # finger joints sit at the bottom of the housing
STROKE = 0.070                          # per finger; opening = left + right in [0, 0.14] m
FINGER_EFFORT = 60.0                    # N
FINGER_VELOCITY = 0.15                  # m/s
PAD_T = 0.0075                          # pad thickness (2F-140 pad ~ 27 x 65 x 7.5 mm)
PAD_W = 0.027
CELL_LEN = 0.018                        # three force-sensing cells along the finger
CELL_PITCH = 0.020
FINGER_T = 0.012                        # finger plate behind the pad
FINGER_LEN = 0.100
TIP_LEN = 0.060                         # distal part of the finger = the fingertip module
CELL_Z = [FINGER_LEN - 0.010 - k * CELL_PITCH for k in range(3)]   # distal, middle, proximal
TCP_Z = FINGER_Z0 + CELL_Z[1]           # tool centre point: between the pads, middle cell

# Proximity emitter/receiver pairs on each fingertip module, in the finger frame
# (y points away from the opposite finger, z along the finger towards its tip).
# name -> (position, viewing direction); positions sit 1 mm outside the module surface.
_tip = FINGER_LEN
PROX_FRAMES = [
    ("inner_distal", (0.0185, -0.0010, CELL_Z[0]), (0.0, -1.0, 0.0)),
    ("inner_middle", (0.0185, -0.0010, CELL_Z[1]), (0.0, -1.0, 0.0)),
    ("inner_proximal", (0.0185, -0.0010, CELL_Z[2]), (0.0, -1.0, 0.0)),
    ("tip_center", (0.0, PAD_T + FINGER_T / 2, _tip + 0.001), (0.0, 0.0, 1.0)),
    ("tip_inward", (0.0, PAD_T / 2, _tip + 0.001), (0.0, -0.5, 0.866)),
    ("outer", (0.0, PAD_T + FINGER_T + 0.001, CELL_Z[1]), (0.0, 1.0, 0.0)),
]
# The inner windows sit beside the cell column, so the module is wider than the pad there.
MODULE_W = 0.040

# Wrist ("hand") camera: on the housing, looking along the approach axis at the fingertips.
HAND_CAM_XYZ = (0.05, 0.0, FINGER_Z0 + 0.006)
HAND_CAM_PITCH = -0.30                  # tilt (rad) of the optical axis towards the fingers

COLORS = {
    "base": "0.20 0.22 0.25 1", "link": "0.62 0.70 0.78 1", "joint": "0.15 0.35 0.65 1",
    "gripper": "0.12 0.12 0.13 1", "finger": "0.30 0.30 0.32 1", "pad": "0.85 0.45 0.10 1",
    "module": "0.10 0.45 0.30 1",
}


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, 0, s], [0, 1, 0], [-s, 0, c]]


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, -s, 0], [s, c, 0], [0, 0, 1]]


def _matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _rpy(m):
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix."""
    pitch = math.asin(max(-1.0, min(1.0, -m[2][0])))
    return (math.atan2(m[2][1], m[2][2]), pitch, math.atan2(m[1][0], m[0][0]))


def _f(v) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def _box_inertia(m, sx, sy, sz):
    return (m * (sy * sy + sz * sz) / 12, m * (sx * sx + sz * sz) / 12, m * (sx * sx + sy * sy) / 12)


def _cyl_inertia(m, r, h):
    """Cylinder along z."""
    i = m * (3 * r * r + h * h) / 12
    return (i, i, m * r * r / 2)


def _inertial(m, com=(0, 0, 0), diag=(1e-6, 1e-6, 1e-6), rpy=(0, 0, 0)) -> str:
    ixx, iyy, izz = diag
    return (f'    <inertial><origin xyz="{_f(com)}" rpy="{_f(rpy)}"/><mass value="{m:.6g}"/>'
            f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>\n')


def _shape(kind, geom, xyz, rpy, color, collide=True) -> str:
    body = f'<origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/><geometry>{geom}</geometry>'
    out = f'    <visual>{body}<material name="{kind}"><color rgba="{COLORS[kind]}"/></material></visual>\n'
    if collide:
        out += f"    <collision>{body}</collision>\n"
    return out


def _cyl(r, h):
    return f'<cylinder radius="{r:.6g}" length="{h:.6g}"/>'


def _box(sx, sy, sz):
    return f'<box size="{_f((sx, sy, sz))}"/>'


def _link(name, body="", inertial=None) -> str:
    inertial = inertial or _inertial(1e-3, diag=(1e-9, 1e-9, 1e-9))
    return f'  <link name="{name}">\n{inertial}{body}  </link>\n'


def _joint(name, kind, parent, child, xyz=(0, 0, 0), rpy=(0, 0, 0), axis=None, limit=None) -> str:
    out = f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/><child link="{child}"/>\n'
    out += f'    <origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>\n'
    if axis is not None:
        out += f'    <axis xyz="{_f(axis)}"/>\n'
    if limit is not None:
        lo, hi, effort, vel = limit
        out += f'    <limit lower="{lo:.6g}" upper="{hi:.6g}" effort="{effort:.6g}" velocity="{vel:.6g}"/>\n'
        out += '    <dynamics damping="0.0" friction="0.0"/>\n'
    return out + "  </joint>\n"


def _segment(p0, p1, r, kind):
    """A cylinder visual+collision between two points of a link frame (axis-aligned segments only)."""
    d = [b - a for a, b in zip(p0, p1)]
    length = math.sqrt(sum(x * x for x in d))
    mid = [(a + b) / 2 for a, b in zip(p0, p1)]
    if abs(d[0]) > 1e-9:
        rpy = (0, math.pi / 2, 0)
    elif abs(d[1]) > 1e-9:
        rpy = (math.pi / 2, 0, 0)
    else:
        rpy = (0, 0, 0)
    return _shape(kind, _cyl(r, length), mid, rpy, kind), length, mid, rpy


def arm() -> str:
    out = _link("world")
    out += _joint("world_to_base", "fixed", "world", "base_link")
    m = 4.0
    out += _link("base_link", _shape("base", _cyl(0.075, 0.09), (0, 0, 0.045), (0, 0, 0), "base"),
                 _inertial(m, (0, 0, 0.045), _cyl_inertia(m, 0.075, 0.09)))
    parent = "base_link"
    for i in range(6):
        a_prev = float(DH_A[i - 1]) if i > 0 else 0.0
        al_prev = float(DH_ALPHA[i - 1]) if i > 0 else 0.0
        xyz = (a_prev, -math.sin(al_prev) * DH_D[i], math.cos(al_prev) * DH_D[i])
        out += _joint(ARM_JOINTS[i], "revolute", parent, ARM_LINKS[i], xyz, (al_prev, 0, 0), (0, 0, 1),
                      (-ARM_LIMIT[i], ARM_LIMIT[i], ARM_EFFORT[i], ARM_VELOCITY[i]))
        # Geometry of link i: a joint housing about z, then the segment(s) to the next joint origin.
        r = ARM_RADII[i]
        body = _shape("joint", _cyl(r * 1.1, 2.2 * r), (0, 0, 0), (0, 0, 0), "joint")
        if i < 5:
            nxt_a, nxt_al, nxt_d = float(DH_A[i]), float(DH_ALPHA[i]), float(DH_D[i + 1])
            corner = (nxt_a, 0.0, 0.0)
            end = (nxt_a, -math.sin(nxt_al) * nxt_d, math.cos(nxt_al) * nxt_d)
            segments = [(s, e) for s, e in [((0, 0, 0), corner), (corner, end)]
                        if math.dist(s, e) > 1e-6]
        else:
            segments = []
        # The shoulder and the last wrist have no offset to the next frame: a short stub.
        segments = segments or [((0, 0, 0), (0, 0, -0.03))]
        com = [0.0, 0.0, 0.0]
        total = sum(math.dist(s, e) for s, e in segments)
        for s, e in segments:
            shape, length, mid, _ = _segment(s, e, r, "link")
            body += shape
            com = [c + x * length / total for c, x in zip(com, mid)]
        # Inertia of a cylinder along the dominant segment, about the centre of mass.
        s, e = max(segments, key=lambda se: math.dist(*se))
        h = max(total, 2 * r)
        _, _, _, rpy = _segment(s, e, r, "link")
        out += _link(ARM_LINKS[i], body, _inertial(ARM_MASSES[i], com, _cyl_inertia(ARM_MASSES[i], r, h), rpy))
        parent = ARM_LINKS[i]
    out += _joint("flange", "fixed", "wrist_3_link", "tool0")
    out += _link("tool0")
    return out


def gripper() -> str:
    m_c, m_b = 0.1, 0.9
    out = _joint("tool0_to_gripper", "fixed", "tool0", "gripper_base")
    body = _shape("gripper", _cyl(0.0375, COUPLING_LEN), (0, 0, COUPLING_LEN / 2), (0, 0, 0), "gripper")
    body += _shape("gripper", _box(*BODY), (0, 0, COUPLING_LEN + BODY[2] / 2), (0, 0, 0), "gripper")
    out += _link("gripper_base", body, _inertial(m_c + m_b, (0, 0, COUPLING_LEN + BODY[2] / 2),
                                                  _box_inertia(m_c + m_b, *BODY)))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        # Each finger's frame is mirrored so that its +y points away from the other finger:
        # the right finger is turned 180 degrees about z. Joint position = distance of the
        # pad surface from the gripper's centre plane; opening = left + right.
        yaw = 0.0 if sign > 0 else math.pi
        out += _joint(f"{side}_finger_joint", "prismatic", "gripper_base", f"{side}_finger",
                      (0, 0, FINGER_Z0), (0, 0, yaw), (0, 1, 0), (0.0, STROKE, FINGER_EFFORT, FINGER_VELOCITY))
        plate_len = FINGER_LEN - TIP_LEN
        m_f = 0.08
        plate = _shape("finger", _box(PAD_W, FINGER_T, plate_len), (0, PAD_T + FINGER_T / 2, plate_len / 2),
                       (0, 0, 0), "finger")
        out += _link(f"{side}_finger", plate,
                     _inertial(m_f, (0, PAD_T + FINGER_T / 2, plate_len / 2), _box_inertia(m_f, PAD_W, FINGER_T, plate_len)))
        # Fingertip module: the distal plate that carries the cells and optical windows.
        tip = f"{side}_fingertip"
        out += _joint(f"{side}_fingertip_mount", "fixed", f"{side}_finger", tip)
        zc = plate_len + TIP_LEN / 2
        m_t = 0.05
        module = _shape("module", _box(MODULE_W, FINGER_T, TIP_LEN), (0, PAD_T + FINGER_T / 2, zc), (0, 0, 0), "module")
        out += _link(tip, module, _inertial(m_t, (0, PAD_T + FINGER_T / 2, zc), _box_inertia(m_t, MODULE_W, FINGER_T, TIP_LEN)))
        for k, z in enumerate(CELL_Z):
            cell = f"{side}_tactile_cell_{k}"
            out += _joint(f"{cell}_mount", "fixed", tip, cell, (0, PAD_T / 2, z))
            m_p = 0.005
            out += _link(cell, _shape("pad", _box(PAD_W, PAD_T, CELL_LEN), (0, 0, 0), (0, 0, 0), "pad"),
                         _inertial(m_p, diag=_box_inertia(m_p, PAD_W, PAD_T, CELL_LEN)))
        for k, (name, pos, direction) in enumerate(PROX_FRAMES):
            frame = f"{side}_proximity_{k}_{name}"
            # The frame's +z is the optical axis.
            dx, dy, dz = direction
            roll = math.atan2(-dy, dz)
            pitch = math.atan2(dx, math.hypot(dy, dz))
            out += _joint(f"{frame}_mount", "fixed", tip, frame, pos, (roll, pitch, 0))
            out += _link(frame)
    out += _joint("tcp_mount", "fixed", "gripper_base", "tcp", (0, 0, TCP_Z))
    out += _link("tcp")
    # Optical frame (ROS convention: z forward, x right, y down): tilt about the gripper's y, then
    # turn 90 degrees so that image "up" points to the camera's side of the housing.
    out += _joint("hand_camera_mount", "fixed", "gripper_base", "hand_camera", HAND_CAM_XYZ,
                  _rpy(_matmul(_rot_y(HAND_CAM_PITCH), _rot_z(math.pi / 2))))
    out += _link("hand_camera", _shape("base", _box(0.025, 0.025, 0.02), (0, 0, -0.02), (0, 0, 0), "base",
                                       collide=False))
    return out


def urdf() -> str:
    return ('<?xml version="1.0"?>\n<!-- Generated by robots/generate_urdf.py; edit that file, not this one. -->\n'
            '<robot name="ur5e_2f140">\n' + arm() + gripper() + "</robot>\n")


OUT = Path(__file__).with_name("ur5e_2f140.urdf")

if __name__ == "__main__":
    OUT.write_text(urdf())
    print(f"wrote {OUT}")
