"""A real cell's realism in task files: `[vary]`, `[cell]` and `hold_s`; each checked on its own."""

import itertools
import re

import numpy as np
import pytest

from workbench.record.collect import make_world, record_episode
from workbench.record.episode import EpisodeLoop, run_episode
from workbench.sim.cell import FrameClock
from workbench.tasks import load_task, load_task_file
from workbench.utils.config import load_toml
from workbench.utils.errors import WorkbenchError
from workbench.utils.paths import TASKS_DIR

BASE = (TASKS_DIR / "pick_cup.toml").read_text()


def _task(tmp_path, extra: str, name: str = "variant", base: str = BASE):
    path = tmp_path / f"{name}.toml"
    path.write_text(base + "\n" + extra)
    return load_task_file(path)


def test_vary_draws_each_setting_in_its_range_per_episode_and_seed(world, tmp_path):
    task = _task(tmp_path, '[vary]\n"object.size.0" = [0.034, 0.046]\n"object.mass" = [0.15, 0.40]\n'
                           '"riser" = [0.01, 0.04]\n"object.color" = [[0.4, 0.3, 0.2, 1], [0.9, 0.9, 0.9, 1]]\n')
    drawn = []
    for seed in (1, 1, 2):
        world.reset(seed, task.build)
        drawn.append(dict(task.drawn))
        radius, _, _ = task.config.object.size
        assert 0.034 <= radius <= 0.046 and 0.15 <= task.config.object.mass <= 0.40
        assert task.config.object.size == (radius, 0.100, 0.006)           # the other elements as in the file
        # the cup stands on the drawn coaster
        assert world.initial_poses["object"][0][2] == pytest.approx(task.config.riser, abs=0.002)
        lo, hi = np.array([0.4, 0.3, 0.2, 1]), np.array([0.9, 0.9, 0.9, 1])
        shade = (np.array(task.config.object.color) - lo) / np.where(hi > lo, hi - lo, 1)
        assert np.allclose(shade[:3], shade[0])                          # one shade between the two colours
    assert drawn[0] == drawn[1] != drawn[2]
    assert task.file_config.object.mass == 0.15                          # the file's own config is kept
    assert load_task("pick_cup").variation is None and not load_task("pick_cup").realistic


@pytest.mark.parametrize("name, grasped", [("pick_cup", "object"), ("move_pen", "pen"), ("open_lid", "lid")])
def test_every_task_kind_stands_its_object_on_the_riser(world, tmp_path, name, grasped):
    """`riser` (objects.Stand) raises what the gripper grasps, on every kind, and the expert still succeeds."""
    text = (TASKS_DIR / f"{name}.toml").read_text()
    world.reset(3, load_task(name).build)
    on_table = world.initial_poses[grasped][0][2]
    result = run_episode(world, _task(tmp_path, "", name=f"{name}_stand", base="riser = 0.08\n" + text), seed=3)
    assert result.success and "riser" in world.objects
    assert world.initial_poses[grasped][0][2] - on_table == pytest.approx(0.08, abs=0.002)


def test_the_stand_reaches_riser_margin_beyond_the_objects_footprint(world, tmp_path):
    """`riser_margin` sets how far the stand reaches beyond the object (a coaster's 1.5 cm by default)."""
    import pybullet as pb

    for margin in (None, 0.08):
        extra = "" if margin is None else f"riser_margin = {margin}\n"
        task = _task(tmp_path, "", name=f"stand_{margin}", base="riser = 0.05\n" + extra + BASE)
        world.reset(3, task.build)
        (shape,) = pb.getCollisionShapeData(world.objects["riser"], -1, physicsClientId=world.client)
        height, radius = shape[3][:2]
        assert height == pytest.approx(0.05)
        assert radius == pytest.approx(task.config.object.footprint_radius + (margin or 0.015))


def test_a_clean_scene_is_what_it_was(world):
    """pick_cup draws nothing more than before: its episode is the committed one's (regression bag
    figures would change otherwise); here: the expert's outcome and length on seed 1."""
    result = run_episode(world, load_task("pick_cup"), seed=1)
    assert (result.success, result.steps, result.success_step) == (True, 384, 301)


@pytest.mark.parametrize("extra, message", [
    ('[vary]\n"object.mass" = [0.4, 0.1]\n', "vary.object.mass: expected [low, high] with low <= high"),
    ('[vary]\n"object.mass" = [-0.1, 0.2]\n', "vary.object.mass: at -0.1: mass must be positive"),
    ('[vary]\n"object.reflectivity" = [0.5, 1.5]\n', "vary.object.reflectivity: expected a value in [0, 1], got 1.5"),
    ('[vary]\n"object.color" = [[0, 0, 0, 1], [1.2, 1, 1, 1]]\n', "vary.object.color[1]: expected values in [0, 1]"),
    ('[vary]\n"object.color" = [[0.9, 0, 0, 1], [0.1, 1, 1, 1]]\n', "every channel of low <= high's"),
    ('[vary]\n"object.weight" = [0.1, 0.2]\n', "vary.object.weight: no setting 'weight' to vary"),
    ('[vary]\n"object.size.5" = [0.1, 0.2]\n', "vary.object.size.5: size has no element 5"),
    ('[vary]\n"object.shape" = [0.1, 0.2]\n', "only numbers and colours can vary"),
    ("[cell]\ncamera_latency = [4, 2]\n", "cell.camera_latency: expected [low, high] with low <= high"),
    ("[cell]\ncamera_latency = [2, 900]\n", "cell.camera_latency: expected control steps in [0, 749] (the episode "
                                            "is 750 steps at 30 Hz), got [2, 900]"),
    ("[cell]\nframe_drop = 1.5\n", "cell.frame_drop: expected a value in [0, 1], got 1.5"),
    ("[cell]\ntable_color = [[0.5, 0.4, 0.3, 1], [0.6, 0.5, 1.4, 1]]\n", "cell.table_color[1]: expected values in [0, 1]"),
    ("[cell]\nlight_ambient = [0.5, 3]\n", "light_ambient: expected [low, high] within [0, 2]"),
    ("[cell]\nexposure = 2\n", "cell: unknown key 'exposure'"),
    ("[cell]\nhand_camera_pitch = 0.3\n", "hand_camera_xyz, hand_camera_pitch: expected both"),
    ("[cell]\nhand_camera_xyz = [0.07, 0, 0.5]\nhand_camera_pitch = 0.3\n",
     "cell.hand_camera_xyz: expected values in [-0.3, 0.3], got [0.07, 0, 0.5]"),
    ("[cell]\nfront_camera_eye = [0.6, 0, 0.9]\n", "front_camera_eye, front_camera_target: expected both"),
    ("[cell]\nfront_camera_eye = [0.6, 0, 0.9]\nfront_camera_target = [0.6, 0, 0.9]\n",
     "front_camera_target: expected a point other than front_camera_eye"),
    ("[cell]\nfront_camera_eye = [0.6, 0, 9]\nfront_camera_target = [0.5, 0, 0]\n",
     "cell.front_camera_eye: expected values in [-3, 3], got [0.6, 0, 9]"),
    ("[cell]\ndistractors = [4, 1]\n", "cell.distractors: expected [low, high] with low <= high, got [4, 1]"),
    ("[cell]\ndistractors = [0, 20]\n", "cell.distractors: expected values in [0, 8], got [0, 20]"),
    ("[cell]\ndistractors = [1, 2.5]\n", "cell.distractors[1]: expected an integer, got float 2.5"),
    ("[cell]\ndistractor_size = [0.02, 0.5]\n", "cell.distractor_size: expected values in [0.01, 0.1]"),
    ("[cell]\ntable_grain = [0.5, 1.5]\n", "cell.table_grain: expected values in [0, 1], got [0.5, 1.5]"),
    ("[cell]\nobject_print = [0.8, 0.2]\n", "cell.object_print: expected [low, high] with low <= high"),
])
def test_bad_realism_settings_name_the_file_key_and_expected_range(tmp_path, extra, message):
    with pytest.raises(WorkbenchError, match=re.escape(message)) as e:
        _task(tmp_path, extra, "broken")
    assert str(tmp_path / "broken.toml") in str(e.value)


def test_hold_longer_than_the_episode_is_refused(tmp_path):
    with pytest.raises(WorkbenchError, match=re.escape("hold_s: expected less than time_limit_s (25), got 30")):
        _task(tmp_path, "", "broken", BASE.replace("time_limit_s = 25.0", "time_limit_s = 25.0\nhold_s = 30.0"))


def test_frame_clock_delivers_the_newest_kept_capture_at_least_latency_old():
    clock = FrameClock(2, 0.0, np.random.default_rng(0))
    assert [clock.tick() for _ in range(6)] == [0, 0, 0, 1, 2, 3]
    clock = FrameClock(1, 0.5, np.random.default_rng(0))
    frames = [clock.tick() for _ in range(200)]
    assert all(b >= a for a, b in zip(frames, frames[1:])) and all(f <= max(t - 1, 0) for t, f in enumerate(frames))
    kept = [t for t, k in enumerate(clock.kept) if k]
    assert set(frames[1:]) <= set(kept) and 60 < len(kept) < 140


def _images(task, seed, steps, render_at=None):
    world = make_world(32)
    try:
        loop = EpisodeLoop(world, task, seed, render_all=render_at is None)
        out = {}
        for t in range(steps):
            if render_at is not None and t in render_at:
                loop.obs.images = {c: world.render(c) for c in world.cameras}   # what a reading device triggers
            obs, _ = loop.step()
            if obs.images:
                out[t] = (obs.frame_step, obs.images)
        return out, world.cell
    finally:
        world.close()


def test_latency_delivers_the_capture_of_latency_steps_before(tmp_path):
    clean, _ = _images(load_task("pick_cup"), 4, 60)
    late, cell = _images(_task(tmp_path, "[cell]\ncamera_latency = [3, 3]\n"), 4, 60)
    assert cell.latency == 3
    for t in range(60):
        frame, images = late[t]
        assert frame == max(t - 3, 0)
        for cam in images:
            assert np.array_equal(images[cam], clean[frame][1][cam]), (t, cam)
    assert not np.array_equal(late[40][1]["hand"], clean[40][1]["hand"])     # the arm moves meanwhile


def test_latency_delays_the_distractors_and_textures_with_the_scene(tmp_path):
    """The mirror world that renders delayed frames holds the same distractors, where they stand,
    and the same textures; the same seed paints the same ones."""
    clutter = "[cell]\ndistractors = [3, 3]\ntable_grain = [0.2, 0.4]\nobject_print = [0.5, 0.8]\n"
    now, _ = _images(_task(tmp_path, clutter, "now"), 5, 12)
    late, cell = _images(_task(tmp_path, clutter + "camera_latency = [2, 2]\n", "late"), 5, 12)
    assert len(cell.distractors) == 3 and 0.2 <= cell.table_grain[0] <= 0.4 and 0.5 <= cell.object_print[0] <= 0.8
    for t in range(2, 12):
        assert all(np.array_equal(late[t][1][cam], now[t - 2][1][cam]) for cam in now[0][1]), t
    plain, _ = _images(load_task("pick_cup"), 5, 1)
    grain, _ = _images(_task(tmp_path, "[cell]\ntable_grain = [0.3, 0.3]\n", "grain"), 5, 1)
    printed, _ = _images(_task(tmp_path, "[cell]\nobject_print = [0.8, 0.8]\n", "printed"), 5, 1)
    for seen in (now, grain, printed):                                          # each is seen
        assert not np.array_equal(plain[0][1]["front"], seen[0][1]["front"])
    table = np.abs(grain[0][1]["hand"].astype(int) - plain[0][1]["hand"]).max(axis=2) > 8
    assert table.mean() > 0.3                                                    # the grain is on the table


def test_distractors_stand_on_the_bench_clear_of_the_task_and_of_each_other(world, tmp_path):
    from workbench.sim.bullet import pb

    task = _task(tmp_path, "[cell]\ndistractors = [2, 4]\ndistractor_clearance = 0.08\n")
    drawn = []
    for seed in (5, 5, 6, 7, 8):
        world.reset(seed, task.build)
        record = world.cell.describe()["distractors"]
        drawn.append(record)
        assert 2 <= len(world.distractors) == len(record) <= 4
        for body, d in zip(world.distractors, record):
            pos, _ = world.body_pose(body)
            assert np.allclose(pos[:2], d["xy_m"], atol=2e-3) and abs(pos[2]) < 2e-3       # standing, not knocked
            assert not pb.getClosestPoints(body, world.objects["object"], 0.079, physicsClientId=world.client)
            assert not pb.getClosestPoints(body, world.robot.id, 0.05, physicsClientId=world.client)
            assert 0.02 <= d["size_m"] <= 0.045 and 0.03 <= d["height_m"] <= 0.10
        for a, b in itertools.combinations(world.distractors, 2):
            assert not pb.getClosestPoints(a, b, 0.005, physicsClientId=world.client)
    assert drawn[0] == drawn[1] != drawn[2]
    world.reset(5, load_task("pick_cup").build)
    assert world.distractors == [] and "distractors" not in world.cell.describe()


def test_delayed_noisy_frames_do_not_depend_on_when_they_are_rendered(tmp_path):
    """A rollout renders only when the policy reads; a recording renders every step: same images."""
    task = _task(tmp_path, "[cell]\ncamera_latency = [2, 4]\nframe_drop = 0.3\nimage_noise = 3.0\n"
                           "front_jitter = 0.01\nlight_azimuth = [0, 3]\nlight_specular = [0.1, 0.5]\n"
                           "table_color = [[0.45, 0.36, 0.27, 1.0], [0.65, 0.55, 0.45, 1.0]]\n"
                           "hand_camera_xyz = [0.07, 0, 0.02]\nhand_camera_pitch = 0.38\n")
    every, _ = _images(task, 7, 50)
    some, _ = _images(task, 7, 50, render_at={8, 16, 17, 33})
    assert set(some) == {0, 8, 16, 17, 33}            # the reset's observation always renders
    for t, (frame, images) in some.items():
        assert frame == every[t][0]
        for cam in images:
            assert np.array_equal(images[cam], every[t][1][cam]), (t, cam)
    frames = [every[t][0] for t in range(50)]
    assert len(set(frames)) < 45 and any(b == a for a, b in zip(frames, frames[1:]))   # drops repeat a frame
    again, _ = _images(task, 7, 50)
    assert all(np.array_equal(again[t][1]["front"], every[t][1]["front"]) for t in range(50))


def test_the_fixed_camera_goes_where_the_cell_mounts_it(tmp_path):
    """Mounted at the clean cell's own pose it sees what that camera sees; above the bench it
    sees another image, from the pose it was given, and the episode record says where."""
    clean, _ = _images(load_task("pick_cup"), 3, 5)
    same, _ = _images(_task(tmp_path, "[cell]\nfront_camera_eye = [1.05, -0.45, 0.50]\n"
                                      "front_camera_target = [0.48, 0.0, 0.06]\n"), 3, 5)
    overhead = _task(tmp_path, "[cell]\nfront_camera_eye = [0.62, 0, 0.95]\nfront_camera_target = [0.5, 0, 0]\n", "top")
    moved, cell = _images(overhead, 3, 5)
    assert cell.describe()["front_camera_eye_m"] == [0.62, 0.0, 0.95]
    assert np.array_equal(same[4][1]["front"], clean[4][1]["front"])
    assert np.array_equal(moved[4][1]["hand"], clean[4][1]["hand"])
    assert np.any(moved[4][1]["front"] != clean[4][1]["front"], axis=2).mean() > 0.2
    world = make_world(32)
    try:
        world.reset(3, overhead.build)
        view = np.asarray(world.cameras["front"].view_matrix(world)).reshape(4, 4).T
        assert np.allclose(-view[:3, :3].T @ view[:3, 3], [0.62, 0.0, 0.95], atol=1e-6)
    finally:
        world.close()


def test_the_wrist_camera_goes_where_the_cell_mounts_it(tmp_path):
    """At the URDF camera's own pose the mount sees what that camera sees; on the flange, behind
    the housing, it sees another image, from the pose it was given, and the URDF's housing is gone."""
    from workbench.sim.bullet import pb
    from workbench.sim.cameras import HAND_BASE

    clean, _ = _images(load_task("pick_cup"), 3, 30)
    same, _ = _images(_task(tmp_path, "[cell]\nhand_camera_xyz = [0.05, 0, 0.101]\nhand_camera_pitch = 0.30\n"), 3, 30)
    flange = _task(tmp_path, "[cell]\nhand_camera_xyz = [0.07, 0, 0.02]\nhand_camera_pitch = 0.38\n", "flange")
    moved, cell = _images(flange, 3, 30)
    assert cell.describe()["hand_camera_xyz_m"] == [0.07, 0.0, 0.02] and cell.hand_mount[1] == 0.38
    for t in (0, 29):
        differ = np.any(same[t][1]["hand"] != clean[t][1]["hand"], axis=2).mean()
        assert differ < 0.01, (t, differ)       # rounding of a pose rebuilt from the URDF's numbers
        assert np.any(moved[t][1]["hand"] != clean[t][1]["hand"], axis=2).mean() > 0.2
    world = make_world(32)
    try:
        world.reset(3, flange.build)
        view = np.asarray(world.cameras["hand"].view_matrix(world)).reshape(4, 4).T
        eye = -view[:3, :3].T @ view[:3, 3]
        base = world.robot.link_pose(HAND_BASE)
        assert np.allclose(eye, base[:3, :3] @ [0.07, 0, 0.02] + base[:3, 3], atol=1e-6)
        shapes = pb.getVisualShapeData(world.robot.id, physicsClientId=world.client)
        housing = [v for v in shapes if v[1] == world.robot.link_index["hand_camera"]]
        assert housing and all(v[7][3] == 0.0 for v in housing)
    finally:
        world.close()


def test_noise_has_the_set_spread(tmp_path):
    clean, _ = _images(load_task("pick_cup"), 2, 3)
    noisy, _ = _images(_task(tmp_path, "[cell]\nimage_noise = 4.0\n"), 2, 3)
    diff = noisy[1][1]["front"].astype(float) - clean[1][1]["front"]
    assert 3.5 < diff.std() < 4.5 and abs(diff.mean()) < 0.5


def test_hold_s_fails_a_grasp_that_was_not_held_long_enough(world, tmp_path):
    short = BASE.replace("time_limit_s = 25.0", "time_limit_s = 25.0\nhold_s = 3.0") + "hold_steps = [20, 20]\n"
    assert not run_episode(world, _task(tmp_path, "", "short", short), seed=1).success
    held = BASE.replace("time_limit_s = 25.0", "time_limit_s = 25.0\nhold_s = 1.0") + "hold_steps = [45, 45]\n"
    assert run_episode(world, _task(tmp_path, "", "held", held), seed=1).success


def test_the_episode_record_names_the_variant_and_what_it_drew(world, tmp_path):
    task = load_task("pick_cup_real")
    record, result = record_episode(world, task, 0, tmp_path / "ep", "jpeg")
    assert record["task"] == "pick_cup_real" and result.success
    variant = record["variant"]
    assert variant["hold_s"] == 2.0 and set(variant["vary"]) == set(task.variation and
                                                                    [e.key for e in task.variation.entries])
    assert 2 <= variant["cell"]["camera_latency_steps"] <= 4
    clean, _ = record_episode(world, load_task("pick_cup"), 0, tmp_path / "clean", "jpeg")
    assert "variant" not in clean


def test_a_shared_cell_is_named_and_its_errors_name_its_file(tmp_path):
    (tmp_path / "cells").mkdir()
    (tmp_path / "cells" / "bright.toml").write_text("light_specular = [0.2, 0.1]\n")
    with pytest.raises(WorkbenchError, match=re.escape("no cell file")):
        _task(tmp_path, "", "broken", 'cell = "dim"\n' + BASE)
    with pytest.raises(WorkbenchError, match=re.escape(f"{tmp_path / 'cells' / 'bright.toml'} (the cell of")):
        _task(tmp_path, "", "broken", 'cell = "bright"\n' + BASE)
    assert load_task("pick_cup_real").cell.camera_latency == (2, 4)


def test_replay_png_draws_an_episode_and_refuses_a_bag_without_images(tiny_dataset, tmp_path, capsys):
    from workbench.cli import main

    assert main(["replay", str(tiny_dataset), "--episode", "1", "--png", str(tmp_path / "ep.png")]) == 0
    assert (tmp_path / "ep.png").stat().st_size > 10_000
    assert main(["collect", "--task", "pick_cup", "--episodes", "1", "--device", "scripted", "--headless",
                 "--no-cameras", "--out", str(tmp_path / "blind")]) == 0
    assert main(["replay", str(tmp_path / "blind"), "--png", str(tmp_path / "b.png")]) == 2
    assert "holds no camera images" in capsys.readouterr().err


def test_the_oracle_sees_the_true_object_poses_in_training_and_in_rollouts(tiny_dataset, tmp_path, capsys):
    """Bags carry /objects/pose; the oracle policy's q_t token carries them, the same in training
    and in a rollout; bags without them are refused for the oracle with the bag named."""
    import json

    from test_policy import TINY

    from workbench.cli import main
    from workbench.data.dataset import load_dataset
    from workbench.devices.policy import PolicyDevice
    from workbench.learn.train import PolicyData, load_policy, train

    ds = load_dataset(tiny_dataset, image_size=16)
    ep = ds.episodes[0]
    assert ep.objects.shape == (ep.length, 1, 7)            # PickCup: the cup
    train(tiny_dataset, tmp_path / "oracle", None, obs="vision+oracle", epochs=1, progress=False, overrides=TINY)
    policy = load_policy(tmp_path / "oracle")
    data = PolicyData.build(ds, policy.config, None)
    assert data.state.shape[1] == 11 + 9
    world = make_world(16)
    try:
        loop = EpisodeLoop(world, load_task("pick_cup"), ep.record["seed"])
        device = PolicyDevice(policy, seed=0)
        for t in range(5):
            obs, _ = loop.step()
            assert np.allclose(device._model_input(obs)["state"][0].numpy(), data.state[t], atol=1e-5)
    finally:
        world.close()
    assert main(["eval", "--policy", str(tmp_path / "oracle"), "--task", "pick_cup", "--trials", "1",
                 "--max-steps", "20", "--out", str(tmp_path / "ev")]) == 0
    assert json.loads((tmp_path / "ev" / "eval.json").read_text())["trials"] == 1
    ep.objects = None
    with pytest.raises(WorkbenchError, match=re.escape(f"{ep.name}: no true object poses (/objects/pose)")):
        PolicyData.build(ds, policy.config, None)


def test_tasks_all_is_the_papers_four_and_all_real_their_variants():
    from workbench.tasks import task_list

    assert task_list("all") == ["move_pen", "open_lid", "pick_cup", "pick_sponge"]
    assert task_list("all-real") == ["move_pen_real", "open_lid_real", "pick_cup_real", "pick_sponge_real"]
    assert task_list("ablation") == [f"pick_cup_only_{m}" for m in ("cameras", "height", "hold", "looks", "objects")]
    assert task_list("all-shelf") == [f"{t}_shelf" for t in ("move_pen", "open_lid", "pick_cup", "pick_sponge")]


def _settings(task) -> dict:
    """A task's realism as {mechanism key: its setting}, in `only`'s spelling."""
    from workbench.sim.cell import CellConfig

    out = {f"vary.{e.key}": e.span for e in (task.variation.entries if task.variation else [])}
    clean = CellConfig()
    out |= {f"cell.{k}": v for k, v in vars(task.cell or clean).items() if v != getattr(clean, k)}
    return out | ({"hold_s": task.hold_s} if task.hold_s else {})


def test_the_ablation_keeps_each_mechanism_of_pick_cup_real_once_with_its_magnitude():
    from workbench.tasks import task_list

    variant = load_task("pick_cup_real")
    whole, seen = _settings(variant), []
    for name in task_list("ablation"):
        task = load_task(name)
        kept = _settings(task)
        assert kept and all(whole[k] == v for k, v in kept.items()), name      # the variant's magnitudes
        assert set(kept) == set(task.derived["only"]) and task.derived["base"] == "pick_cup_real"
        assert task.file_config.object == variant.file_config.object and task.time_limit_s == variant.time_limit_s
        seen += list(kept)
    assert sorted(seen) == sorted(whole)                     # every mechanism in exactly one file


def test_a_derived_task_records_what_it_keeps(world):
    task = load_task("pick_cup_only_height")
    world.reset(5, task.build)
    record = task.describe_variant(world)
    assert list(record["vary"]) == ["riser"] and record["hold_s"] == 0.0
    assert record["derived"] == {"base": "pick_cup_real", "only": ["vary.riser"]}
    assert record["cell"]["camera_latency_steps"] == 0 and "light" not in record["cell"]


def test_a_derived_file_adds_its_own_mechanisms_to_what_it_keeps(tmp_path):
    """Its own settings join the kept ones and replace a kept one of the same key; the rest is the base's."""
    import shutil

    shutil.copy(TASKS_DIR / "pick_cup_real.toml", tmp_path)
    shutil.copytree(TASKS_DIR / "cells", tmp_path / "cells")
    path = tmp_path / "top.toml"
    path.write_text('base = "pick_cup_real"\nonly = ["cell.camera_latency", "hold_s"]\nhold_s = 3.0\n'
                    '[vary]\n"object.mass" = [0.2, 0.3]\n[cell]\ncamera_latency = [1, 1]\n'
                    'front_camera_eye = [0.62, 0, 0.95]\nfront_camera_target = [0.5, 0, 0]\n')
    task, base = load_task_file(path), load_task("pick_cup_real")
    assert task.derived == {"base": "pick_cup_real", "only": ["cell.camera_latency", "hold_s"],
                            "adds": ["vary.object.mass", "cell.camera_latency", "cell.front_camera_eye",
                                     "cell.front_camera_target", "hold_s"]}
    assert task.hold_s == 3.0 and task.cell.camera_latency == (1, 1) and task.cell.frame_drop == 0.0
    assert task.cell.front_camera_eye == (0.62, 0, 0.95)
    assert [e.key for e in task.variation.entries] == ["object.mass"]
    assert task.file_config.object == base.file_config.object and task.time_limit_s == base.time_limit_s


def test_a_derived_file_adds_a_named_mount_as_its_own_cell_settings():
    """`cell = "overhead"` in a derived file adds tasks/cells/overhead.toml's settings, as a `[cell]`
    table of the same lines would: the files that share the mount hold it once."""
    mount = load_toml(TASKS_DIR / "cells" / "overhead.toml")
    for name in ("pick_cup_overhead", "pick_cup_shelf", "move_pen_shelf"):
        task = load_task(name)
        assert task.cell.front_camera_eye == tuple(mount["front_camera_eye"])
        assert task.cell.front_camera_target == tuple(mount["front_camera_target"])
        assert {"cell.front_camera_eye", "cell.front_camera_target"} <= set(task.derived["adds"])
        assert task.cell.camera_latency == load_task(task.derived["base"]).cell.camera_latency   # the base's lab cell


@pytest.mark.parametrize("text, message", [
    ('only = ["hold_s"]\n', 'only: needs base = "<task>"'),
    ('base = "pick_cupp"\nonly = ["hold_s"]\n', "base: expected the name of another task file beside it, one of: "),
    ('base = "pick_cup_real"\nonly = []\n', "only: expected a non-empty list of the base's mechanism keys, "
                                             "some of: vary.object.size.0, "),
    ('base = "pick_cup_real"\nonly = ["vary.object.mass", "cell.blur"]\n',
     "only: cell.blur not among pick_cup_real.toml's mechanisms; expected some of: "),
    ('base = "pick_cup_only_hold"\nonly = ["hold_s"]\n', "derives from another file itself"),
    ('base = "pick_cup_real"\nvary = 3\n', "vary: expected a table of settings to add, got int"),
    ('base = "pick_cup_real"\ncell = "attic"\n', "cell: no cell file "),
    ('base = "pick_cup_real"\n[cell]\nframe_drop = 2.0\n', "cell.frame_drop: expected a value in [0, 1], got 2"),
])
def test_bad_derived_files_name_the_file_and_the_key(tmp_path, text, message):
    import shutil

    for name in ("pick_cup_real", "pick_cup_only_hold"):
        shutil.copy(TASKS_DIR / f"{name}.toml", tmp_path)
    shutil.copytree(TASKS_DIR / "cells", tmp_path / "cells")
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(WorkbenchError, match=re.escape(message)) as e:
        load_task_file(path)
    assert str(path) in str(e.value)


def test_the_variants_and_the_ablation_stand_beside_the_papers_task():
    from workbench.experiment.paper import PAPER_SUCCESS, paper_task
    from workbench.tasks import task_list

    for name in task_list("all") + task_list("all-real") + task_list("ablation"):
        assert paper_task(name) in PAPER_SUCCESS and paper_task(name) == name.split("_real")[0].split("_only")[0]
    assert paper_task("not_a_task") == "not_a_task"
