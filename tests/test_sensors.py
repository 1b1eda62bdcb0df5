"""Fingertip sensors from real PyBullet contacts and ray casts."""

import numpy as np
import pytest

from workbench.sim.bullet import pb
from workbench.sim.kinematics import matrix_to_quat
from workbench.sim.phases import APPROACH, CONTACT, PRE, contact_onset, phase_labels
from workbench.sim.sensors import ProximityConfig, ProximitySensor, SampleBuffer, TactileConfig, TactileSensor
from workbench.sim.world import GRIPPER_MAX, TwistCommand, World, WorldConfig


def _quiet_world():
    """Noise-free sensors, so monotonicity can be checked exactly."""
    sensors = [TactileSensor(TactileConfig(noise_std=0.0)), ProximitySensor(ProximityConfig(noise_std=0.0))]
    return World(WorldConfig(cameras={}), sensors=sensors)


def test_proximity_rises_monotonically_as_a_plate_approaches():
    with _quiet_world() as w:
        w.reset(0)
        prox = w.sensors[1]
        frame = w.robot.link_pose("left_proximity_0_inner_distal")
        axis, origin = frame[:3, 2], frame[:3, 3]
        plate = w.add_box((0.03, 0.03, 0.002), (0, 0, 2.0), mass=0.0, reflectivity=0.8)
        # The plate's normal (its z) faces the sensor.
        rot = np.stack([frame[:3, 0], -frame[:3, 1], -axis], 1)
        readings = []
        distances = [0.12, 0.09, 0.07, 0.055, 0.045, 0.035, 0.025, 0.018, 0.012, 0.008, 0.005]
        for d in distances:
            pb.resetBasePositionAndOrientation(plate, origin + axis * (d + 0.002), matrix_to_quat(rot),
                                               physicsClientId=w.client)
            readings.append(prox.read(w)[0])
        rest = np.rint(prox.resting()[0])
        assert abs(int(readings[0]) - rest) <= 1 and abs(int(readings[1]) - rest) <= 1   # beyond range
        inside = np.array(readings[2:], dtype=int)
        assert np.all(np.diff(inside) > 0), readings
        assert inside[-1] > rest + 1500                                                  # strong up close


def test_proximity_dark_objects_reflect_less():
    readings = []
    for refl in (0.9, 0.1):
        with _quiet_world() as w:
            w.reset(0)
            frame = w.robot.link_pose("left_proximity_0_inner_distal")
            w.add_box((0.03, 0.03, 0.002), frame[:3, 3] + frame[:3, 2] * 0.022, matrix_to_quat(frame[:3, :3]),
                      mass=0.0, reflectivity=refl)
            readings.append(int(w.sensors[1].read(w)[0]) - w.sensors[1].resting()[0])
    assert readings[0] > 5 * readings[1] > 0


def test_tactile_rests_without_contact_and_rises_on_a_grip():
    with World(WorldConfig(cameras={})) as w:
        boxes = []
        w.reset(1, lambda world, rng: boxes.append(
            world.add_box((0.025, 0.025, 0.04), (0.5, 0.0, 0.04), mass=0.2, reflectivity=0.9, friction=1.0)))
        tac = w.sensors[0]
        for _ in range(60):
            w.step(TwistCommand(np.array([0, 0, -0.1, 0, 0, 0]), GRIPPER_MAX))
        free = w.sensor_history("tactile").astype(float)
        assert np.all(np.abs(free - tac.resting()) < 5 * tac.config.noise_std + 1)
        for _ in range(40):
            w.step(TwistCommand(np.zeros(6), 0.0))
        grip = w.sensor_history("tactile", 10).astype(float)
        assert (grip - tac.resting()).max(axis=1).min() > 150
        # The grip holds while lifting: the box leaves the table.
        for _ in range(30):
            w.step(TwistCommand(np.array([0, 0, 0.1, 0, 0, 0]), 0.0))
        z = pb.getBasePositionAndOrientation(boxes[0], physicsClientId=w.client)[0][2]
        assert z > 0.04 + 0.05


def test_fsr_chain_is_monotonic_with_activation_and_saturation():
    tac = TactileSensor()
    tac.offset = np.array(tac.config.resting)
    forces = np.array([0.0, 0.1, 0.25, 1.0, 5.0, 20.0, 200.0])
    counts = np.array([tac.counts_from_force(np.full(3, f))[0] for f in forces])
    assert counts[0] == counts[1] == tac.config.resting[0]          # below activation: resting
    assert np.all(np.diff(counts[1:]) > 0)
    assert counts[2] - counts[0] > 150                              # a light touch crosses the threshold
    assert counts[-1] <= 4095


def test_sample_buffer_ring_and_padding():
    buf = SampleBuffer(2, capacity=4)
    for k in range(6):
        buf.push(k * 0.01, np.array([k, 10 * k]))
    times, values = buf.latest(3)
    assert times.tolist() == pytest.approx([0.03, 0.04, 0.05]) and values[:, 0].tolist() == [3, 4, 5]
    buf.clear()
    buf.push(0.0, np.array([7, 8]))
    buf.push(0.01, np.array([9, 9]))
    assert buf.history(4)[:, 0].tolist() == [7, 7, 7, 9]
    with pytest.raises(ValueError):
        buf.latest(3)


def test_contact_onset_and_phases():
    tac = np.full((200, 3), 300)
    tac[120:, 1] = 460          # deviates by 160 > 150 from step 120
    tac[100:110, 0] = 440       # 140: below threshold
    assert contact_onset(tac, np.array([300, 300, 300])) == 120
    assert contact_onset(tac) == 120
    labels = phase_labels(200, 120)
    assert (labels[:60] == PRE).all() and (labels[60:120] == APPROACH).all() and (labels[120:] == CONTACT).all()
    assert contact_onset(np.full((50, 3), 300)) is None
    assert (phase_labels(50, None) == PRE).all()
    assert (phase_labels(100, 30)[:30] == APPROACH).all()
