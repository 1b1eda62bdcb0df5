"""Rollouts as a regression test: a committed PickCup policy, rolled out headless on fixed seeds,
must keep its success rate (README § Rollouts as a CI gate says how the checkpoint is made).

    tests/data/pick_cup_policy/   config.json + policy_ema.safetensors + run.json of a `workbench train` run
                                  regression.json: {"seeds": [first, last], "min_success": R,
                                                    "max_steps": N (optional),
                                                    "slow": {"seeds": [...], "min_success": R} (optional)}

Each trial depends only on its seed (world, placement and diffusion noise), so on one machine the
rate is the same every time; the floor sits a little below the rate measured when the checkpoint
was made, to absorb floating-point differences between CPUs. Without the folder the tests skip.
"""

import json
from pathlib import Path

import pytest

from workbench.experiment.evaluate import HELD_S, EvalConfig, below_floor, evaluate

CHECKPOINT = Path(__file__).parent / "data" / "pick_cup_policy"
SPEC = CHECKPOINT / "regression.json"
DEFAULT = {"seeds": [1000, 1007], "min_success": 0.5}         # until regression.json says otherwise

pytestmark = pytest.mark.skipif(not (CHECKPOINT / "policy_ema.safetensors").is_file(),
                                reason=f"no committed regression checkpoint in {CHECKPOINT} (README: Rollouts as a CI "
                                       "gate, TODO(checkpoint))")


def _spec() -> dict:
    return {**DEFAULT, **json.loads(SPEC.read_text())} if SPEC.is_file() else dict(DEFAULT)


def _roll_out(case: dict, tmp_path) -> dict:
    first, last = case["seeds"]
    cfg = EvalConfig(policy=CHECKPOINT, task="pick_cup", trials=last - first + 1, seed=first, workers=2,
                     out=tmp_path, max_steps=case.get("max_steps"))     # eval.json into tmp, never into tests/data
    return evaluate(cfg, progress=False)


def _assert_floor(report: dict, floor: float) -> None:
    failed = [f"seed {t['seed']}: {t['failure']}" for t in report["per_trial"] if not t["success"]]
    assert below_floor(report, floor) is None, f"{below_floor(report, floor)}; failed trials: {'; '.join(failed)}"


def test_committed_policy_keeps_its_success_rate_on_fixed_seeds(tmp_path):
    """The policy device drives in closed loop: trials succeed and hold (the rollout ends once
    success has held 30 steps = 1 s, before the task's time limit), and the rate counts them."""
    case = _spec()
    report = _roll_out(case, tmp_path)
    _assert_floor(report, case["min_success"])
    held = [t for t in report["per_trial"] if t["success"]]
    assert held and report["successes"] == len(held) and report["success_rate"] == round(len(held) / len(
        report["per_trial"]), 4)
    for t in held:
        assert t["success_step"] is not None and t["steps"] >= t["success_step"] + 29 and not t["timed_out"]
        assert t["contact_onset"] is not None and t["contact_onset"] < t["success_step"]      # it grasped the cup
        assert t["held_s"] >= HELD_S                                                          # and held it


@pytest.mark.slow
def test_committed_policy_over_20_trials(tmp_path):
    case = {"seeds": [1000, 1019], "min_success": 0.7, **_spec().get("slow", {})}
    _assert_floor(_roll_out(case, tmp_path), case["min_success"])


def test_a_rollout_that_records_nothing_renders_only_where_the_policy_predicts(monkeypatch):
    """The same actions with every step rendered and with only the prediction steps rendered."""
    from workbench.devices.policy import PolicyDevice
    from workbench.learn.train import load_policy
    from workbench.record.collect import make_world
    from workbench.record.episode import EpisodeLoop
    from workbench.sim.cameras import Camera
    from workbench.tasks import load_task

    policy, task = load_policy(CHECKPOINT), load_task("pick_cup")
    renders = []
    real_render = Camera.render
    monkeypatch.setattr(Camera, "render", lambda cam, world: renders.append(world.step_index) or real_render(cam, world))
    actions = {}
    for render_all in (True, False):
        renders.clear()
        world = make_world(int(policy.meta["render"]["image_size"]))
        try:
            device = PolicyDevice(policy, 1000)
            loop = EpisodeLoop(world, task, 1000, device, render_all=render_all)
            actions[render_all] = [loop.step()[1] for _ in range(40)]
        finally:
            world.close()
        counted = sorted(set(renders))
        if render_all:
            assert counted == list(range(41))
        else:
            assert counted == [0, 8, 16, 24, 32, 40] and len(device.inference_s) == 5   # reset + every 8th step
    assert all((a == b).all() for a, b in zip(actions[True], actions[False]))
