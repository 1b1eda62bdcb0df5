"""The 30 Hz / 100 Hz loop, the controller, determinism and bad commands."""

import numpy as np
import pytest

from workbench.sim.cameras import default_cameras
from workbench.sim.world import FLOOR_Z, GRIPPER_MAX, JointCommand, TwistCommand, World, WorldConfig
from workbench.utils.errors import WorkbenchError

HOLD = TwistCommand(np.zeros(6), GRIPPER_MAX)


def test_ten_sensor_samples_per_three_control_steps(world):
    obs = world.reset(0)
    assert [len(obs.samples[m][0]) for m in ("tactile", "proximity")] == [1, 1]
    counts = []
    for _ in range(30):
        obs = world.step(HOLD)
        counts.append(len(obs.samples["tactile"][0]))
        assert len(obs.samples["proximity"][0]) == counts[-1]
    assert all(sum(counts[i:i + 3]) == 10 for i in range(0, 30, 3))
    times = obs.samples["tactile"][0]
    assert times[-1] == pytest.approx(30 / 30.0)          # the last sample lands on the control tick
    assert np.allclose(np.diff(times), 0.01)
    assert world.sensor_history("tactile").shape == (50, 3)
    assert world.sensor_history("proximity", 7).shape == (7, 6)


def test_history_pads_with_first_sample_at_episode_start(world):
    world.reset(0)
    hist = world.sensor_history("proximity")
    assert (hist == hist[-1]).all()                       # only one sample so far, repeated


def test_twist_moves_the_tcp(world):
    obs0 = world.reset(0)
    for _ in range(30):
        obs = world.step(TwistCommand(np.array([0.05, 0.0, -0.05, 0, 0, 0]), GRIPPER_MAX))
    for _ in range(10):          # let the position controller catch up with the last target
        obs = world.step(HOLD)
    moved = obs.state[:3] - obs0.state[:3]
    np.testing.assert_allclose(moved, [0.05, 0.0, -0.05], atol=3e-3)
    np.testing.assert_allclose(obs.state[3:6], obs0.state[3:6], atol=1e-2)   # orientation kept


def test_rotation_twist_and_speed_clipping(world):
    world.reset(0)
    start = world.target.copy()
    for _ in range(15):
        world.step(TwistCommand(np.array([0, 0, 0, 0, 0, 0.5]), GRIPPER_MAX))
    rel = world.target[:3, :3] @ start[:3, :3].T
    assert np.arctan2(rel[1, 0], rel[0, 0]) == pytest.approx(0.25, abs=1e-3)
    world.step(TwistCommand(np.array([10.0, 0, 0, 0, 0, 0]), GRIPPER_MAX))      # clipped to 0.25 m/s
    assert world.target[0, 3] - start[0, 3] == pytest.approx(0.25 / 30, abs=1e-4)


def test_action_is_commanded_joints_and_gripper(world):
    world.reset(0)
    q = np.array(world.config.home) + 0.05
    world.step(JointCommand(q, 0.06))
    np.testing.assert_allclose(world.action, np.concatenate([q, [0.06]]).astype(np.float32))
    obs = world.step(JointCommand(q, 0.06))
    for _ in range(20):
        obs = world.step(JointCommand(q, 0.06))
    np.testing.assert_allclose(obs.joints[:6], q, atol=2e-3)
    np.testing.assert_allclose(obs.state[6:], [0.03, 0.03], atol=2e-3)   # both fingers follow one command
    assert obs.state.shape == (8,) and world.action.shape == (7,)


def _box_scene(world, rng):
    world.add_box((0.02, 0.02, 0.03), (0.5 + rng.uniform(-0.01, 0.01), 0.0, 0.03), mass=0.2)


def test_what_leaves_the_table_lands_on_the_floor(world):
    def scene(w, rng):                                    # a box beyond the table's edge
        w.objects["box"] = w.add_box((0.02, 0.02, 0.02), (1.3, 0.0, 0.05), mass=0.05)

    world.reset(0, scene)
    for _ in range(60):                                    # 2 s: the fall takes 0.45 s
        world.step(HOLD)
    (x, _, z), _ = world.body_pose(world.objects["box"])
    assert x > 1.1 and z == pytest.approx(FLOOR_Z + 0.02, abs=0.002)


def test_same_seed_same_episode_bit_for_bit():
    def run(seed):
        with World(WorldConfig(cameras=default_cameras(32))) as w:
            out = [w.reset(seed, _box_scene)]
            for k in range(40):
                out.append(w.step(TwistCommand(np.array([0, 0, -0.08, 0, 0, 0]), GRIPPER_MAX if k < 25 else 0.0)))
            return out

    a, b, c = run(5), run(5), run(6)
    for oa, ob in zip(a, b):
        assert np.array_equal(oa.state, ob.state) and np.array_equal(oa.joints, ob.joints)
        for m in oa.samples:
            assert np.array_equal(oa.samples[m][1], ob.samples[m][1])
        for cam in oa.images:
            assert np.array_equal(oa.images[cam], ob.images[cam])
    assert not all(np.array_equal(x.samples["proximity"][1], y.samples["proximity"][1]) for x, y in zip(a, c))


def test_cameras_render_configured_size():
    with World(WorldConfig(cameras=default_cameras(48))) as w:
        obs = w.reset(0)
        assert set(obs.images) == {"hand", "front"}
        assert obs.images["hand"].shape == (48, 48, 3) and obs.images["hand"].dtype == np.uint8
        assert obs.images["front"].std() > 5                # a scene, not a blank frame
        with pytest.raises(WorkbenchError, match="unknown camera 'top'; expected one of: hand, front"):
            w.render("top")


def test_out_of_range_commands_are_clear_errors(world):
    world.reset(0)
    q = np.array(world.config.home)
    q[2] = 4.0
    with pytest.raises(WorkbenchError, match=r"elbow_joint = 4.0000 rad outside \[-3.1416, 3.1416\]"):
        world.step(JointCommand(q, 0.1))
    with pytest.raises(WorkbenchError, match="gripper command 0.2 m outside"):
        world.step(TwistCommand(np.zeros(6), 0.2))
    with pytest.raises(WorkbenchError, match="6 finite"):
        world.step(TwistCommand(np.array([np.nan, 0, 0, 0, 0, 0]), 0.1))
    with pytest.raises(WorkbenchError, match="6 finite arm joint positions"):
        world.step(JointCommand(np.zeros(5), 0.1))


def test_bad_rates_rejected():
    with pytest.raises(WorkbenchError, match="multiple of 100 Hz"):
        WorldConfig(physics_hz=240)
