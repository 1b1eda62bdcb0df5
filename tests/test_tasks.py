"""The four tasks: deterministic resets, success predicates, experts, clear errors for bad task files."""

import itertools
import re

import numpy as np
import pytest

from workbench.cli import main
from workbench.devices.base import Device
from workbench.record.episode import run_episode
from workbench.sim.bullet import pb
from workbench.sim.world import GRIPPER_MAX, TwistCommand
from workbench.tasks import load_task, load_task_file, task_names
from workbench.utils.errors import WorkbenchError
from workbench.utils.paths import TASKS_DIR

CLEAN = ["move_pen", "open_lid", "pick_cup", "pick_sponge"]
REALISTIC = ["move_pen_overhead", "move_pen_real", "move_pen_shelf", "open_lid_overhead", "open_lid_real",
             "open_lid_shelf", "pick_cup_distractors", "pick_cup_flange", "pick_cup_overhead",
             "pick_cup_overhead_sessions", "pick_cup_real", "pick_cup_shelf", "pick_cup_textures",
             "pick_sponge_overhead", "pick_sponge_high_stand", "pick_sponge_real",
             "pick_sponge_shelf", "pick_sponge_wide_stand"]
TASKS = sorted(CLEAN + REALISTIC)
ABLATION = [f"pick_cup_only_{m}" for m in ("cameras", "height", "hold", "looks", "objects")]
SESSIONS = [f"{t}_sessions" for t in CLEAN]          # derived, like the ablation: the variants, demonstrations on one day


class DoNothing(Device):
    """Holds the home pose with the gripper open for a fixed number of steps."""

    def __init__(self, steps):
        self.steps, self.t = steps, 0

    def get_action(self, obs):
        self.t += 1
        return TwistCommand(np.zeros(6), GRIPPER_MAX)

    @property
    def done(self):
        return self.t >= self.steps


def test_the_four_tasks_their_realistic_variants_and_the_ablation_are_listed(capsys):
    every = sorted(TASKS + ABLATION + SESSIONS)
    assert task_names() == every
    assert all(load_task(n).realistic for n in REALISTIC + SESSIONS) and not any(load_task(n).realistic for n in CLEAN)
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in every) and len(out.strip().splitlines()) == len(every)


def test_unknown_task_name_lists_the_valid_ones(capsys):
    assert main(["tasks", "pick_cupp"]) == 2
    err = capsys.readouterr().err
    assert f"unknown task 'pick_cupp'; expected one of: {', '.join(sorted(TASKS + ABLATION + SESSIONS))}" in err


@pytest.mark.parametrize("name", TASKS)
def test_reset_is_deterministic_and_seed_dependent(world, name):
    task = load_task(name)
    poses = []
    for seed in (3, 3, 4):
        world.reset(seed, task.build)
        poses.append({k: np.concatenate(v) for k, v in world.initial_poses.items()})
    assert poses[0].keys() == poses[1].keys() and all(np.array_equal(poses[0][k], poses[1][k]) for k in poses[0])
    assert not all(np.allclose(poses[0][k], poses[2][k]) for k in poses[0])


@pytest.mark.parametrize("name", TASKS)
def test_objects_start_clear_of_each_other_and_the_robot(world, name):
    task = load_task(name)
    for seed in range(12):
        world.reset(seed, task.build)
        bodies = list(world.objects.values()) + world.distractors
        for body in bodies:
            assert not pb.getClosestPoints(body, world.robot.id, 0.01, physicsClientId=world.client)
        for a, b in itertools.combinations(bodies, 2):
            # Touching is allowed (a lid rests on its container); overlapping is not.
            gaps = [p[8] for p in pb.getClosestPoints(a, b, 0.0, physicsClientId=world.client)]
            assert min(gaps, default=1.0) > -0.002
        for body in bodies:           # resting on the table, not sunk into it or floating
            pos, _ = world.body_pose(body)
            assert -0.001 < pos[2] < 0.2


@pytest.mark.parametrize("name", TASKS)
def test_expert_succeeds_and_doing_nothing_fails(world, name):
    task = load_task(name)
    result = run_episode(world, task, seed=1)
    assert result.success and task.success(world)
    assert 250 <= result.steps <= task.max_steps(world.config.control_hz)
    idle = run_episode(world, task, seed=1, device=DoNothing(90))
    assert not idle.success and idle.steps == 90 and idle.success_step is None


@pytest.mark.parametrize("name", ["pick_cup", "move_pen", "open_lid"])
def test_the_expert_closes_the_gripper_on_the_grasp_object(world, name):
    """eval's closing offset, on the scripted expert (it lines up within its few mm): small, and
    the object is the one grasped (the pen, not the container; the lid's handle, above the box).
    And eval's `held_s`: the object is in the gripper only after the close, for a while."""
    from workbench.experiment.evaluate import closing_offset
    from workbench.record.episode import EpisodeLoop
    task = load_task(name)
    loop = EpisodeLoop(world, task, 3)
    closed, held = None, []
    while not loop.finished:
        _, action = loop.step()
        held.append(world.in_gripper(task.grasp_object))
        if closed is None and action[6] < GRIPPER_MAX / 2:
            closed = closing_offset(world, task, loop.t - 1)
    assert closed is not None and closed["xy_m"] < 0.015 and 0.0 < closed["dz_m"] < 0.1
    assert not any(held[:closed["step"] + 1]) and sum(held) >= world.config.control_hz


def test_evaluation_stops_once_success_has_held(world):
    task = load_task("pick_cup")
    full = run_episode(world, task, seed=2)
    early = run_episode(world, task, seed=2, stop_after_success_s=0.5)
    assert early.success and early.steps == early.success_step + 14 < full.steps


def _write(tmp_path, name, text):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


BASE = (TASKS_DIR / "pick_cup.toml").read_text()


@pytest.mark.parametrize("text, message", [
    ("kind = 'pick'\ntitle = \n", "not valid TOML"),
    ("kind = 'grasp'\n", "kind 'grasp' unknown; expected one of: pick, move_pen, open_lid"),
    (BASE.replace("mass = 0.15", "mass = 'heavy'"), "object.mass: expected a number, got str 'heavy'"),
    (BASE.replace("mass = 0.15", "mass = 0.15\ncolour = 1"), "object: unknown key 'colour'"),
    (BASE.replace('shape = "cup"', 'shape = "mug"'), "object: shape 'mug' unknown; expected one of: cup, block"),
    (BASE.replace("x = [0.42, 0.60]", "x = [0.60, 0.42]"),
     "region.x: expected [low, high] with low <= high, got [0.6, 0.42] (empty)"),
    (BASE.replace("start_wait = [10, 30]", "start_wait = [30, 10]"),
     "expert.start_wait: expected [low, high] with low <= high, got [30, 10] (empty)"),
    (BASE.replace("color = [0.92, 0.92, 0.90, 1.0]", "color = [0.92, 1.2, 0.90, 1.0]"),
     "object.color: expected values in [0, 1], got [0.92, 1.2, 0.9, 1]"),
    (BASE.replace("reflectivity = 0.85", "reflectivity = 85"), "object.reflectivity: expected a value in [0, 1], got 85"),
    ((TASKS_DIR / "move_pen.toml").read_text().replace("reflectivity = 0.55", "reflectivity = -0.5"),
     "pen.reflectivity: expected a value in [0, 1], got -0.5"),
    (BASE.replace("time_limit_s = 25.0\n", ""), "missing key 'time_limit_s'"),
    (BASE.replace("size = [0.040, 0.100, 0.006]", "size = [0.04, 0.1]"), "object: size needs 3 positive numbers"),
])
def test_malformed_task_files_name_the_file_and_problem(tmp_path, text, message):
    path = _write(tmp_path, "broken", text)
    with pytest.raises(WorkbenchError, match=re.escape(message)) as e:
        load_task_file(path)
    assert str(path) in str(e.value)


def test_unplaceable_region_is_a_clear_error(world, tmp_path):
    # A region inside the robot's base keep-out can never be sampled.
    text = BASE.replace("x = [0.42, 0.60]", "x = [0.0, 0.05]").replace("y = [-0.15, 0.15]", "y = [0.0, 0.05]")
    task = load_task_file(_write(tmp_path, "cramped", text))
    with pytest.raises(WorkbenchError, match="task cramped: could not place object apart and clear of the robot"):
        world.reset(0, task.build)


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS + ABLATION + SESSIONS)
def test_expert_success_rate_over_50_seeds(name):
    from workbench.experiment.bench import bench_experts

    (row,) = bench_experts(episodes=50, workers=2, tasks=[name])
    assert row["success_rate"] >= 0.9
    assert 300 <= row["median_steps"] <= 470         # "~300-450" (MovePen's transfer makes it the longest)
