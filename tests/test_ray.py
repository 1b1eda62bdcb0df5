"""`eval --ray` and `collect --ray`: Ray actors give what the serial run gives, seed for seed, and a
dead actor's work is retried and counted once (a local Ray instance, 2 CPUs)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import start_verb, wait_for

from workbench.experiment.evaluate import EvalConfig, evaluate
from workbench.record.collect import CollectConfig, collect_scripted
from workbench.data.bag import read_bag
from workbench.utils.raypool import ray_pool

TIMING = {"wall_s", "inference_ms_median", "inference_ms_p95"}


@pytest.fixture(scope="module")
def local_ray():
    import ray
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def _bags(folder: Path) -> dict[str, tuple]:
    """Each bag's content (its record without the time it was recorded at)."""
    out = {}
    for p in sorted(folder.glob("episode_*")):
        ep = read_bag(p, encoded=True)
        record = {k: v for k, v in ep.record.items() if k != "recorded_at"}
        out[p.name] = (record, ep.state.tobytes(), ep.action.tobytes(), ep.joints.tobytes(),
                       {m: (t.tobytes(), c.tobytes()) for m, (t, c) in ep.sensors.items()}, ep.encoded)
    return out


def test_a_dead_actor_has_its_item_retried_and_counted_once(local_ray, tmp_path):
    died = tmp_path / "died"

    def work(x: int) -> int:        # defined here, so Ray ships it by value
        if x == 3 and not died.exists():
            died.write_text("once")
            os._exit(1)             # the actor's process ends mid-task
        return x * x

    with ray_pool(None, 2) as pool:
        assert list(pool.map(work, range(6))) == [0, 1, 4, 9, 16, 25]
    assert died.exists()


def test_pools_that_compete_for_the_cpus_take_them_whole_and_finish(local_ray):
    """Two stages' pools of 2 actors on 2 CPUs (`run --ray` fans out eval stages side by side):
    each reserves its CPUs as one placement group, so neither waits for ever on half of them;
    more workers than CPUs are fewer actors."""
    import ray

    def square(x: int) -> int:      # defined here, so Ray ships it by value
        return x * x

    @ray.remote(num_cpus=0)
    def stage(n: int) -> list[int]:
        with ray_pool(None, 2) as pool:
            return list(pool.map(square, range(n)))

    assert ray.get([stage.remote(6), stage.remote(6)], timeout=120) == [[0, 1, 4, 9, 16, 25]] * 2
    with ray_pool(None, 5) as pool:
        assert len(pool.actors) == 2 and list(pool.map(square, range(3))) == [0, 1, 4]


def test_eval_on_ray_equals_the_serial_run(local_ray, tiny_policy, tmp_path):
    reports = {}
    for name, kw in {"serial": {}, "ray": {"ray": "", "workers": 2}}.items():
        r = evaluate(EvalConfig(policy=tiny_policy, task="pick_cup", trials=3, max_steps=40, record=tmp_path / name,
                                out=tmp_path / f"{name}_out", **kw), progress=False)
        reports[name] = [{k: v for k, v in row.items() if k not in TIMING} for row in r["per_trial"]]
    assert reports["ray"] == reports["serial"]
    assert [row["seed"] for row in reports["ray"]] == sorted(row["seed"] for row in reports["ray"])
    assert _bags(tmp_path / "ray") == _bags(tmp_path / "serial") and len(_bags(tmp_path / "ray")) == 3
    assert json.loads((tmp_path / "ray_out" / "eval.json").read_text())["ray"] == ""


def test_collect_on_ray_equals_the_serial_run(local_ray, tmp_path):
    for name, kw in {"serial": {}, "ray": {"ray": "", "workers": 2}}.items():
        collect_scripted(CollectConfig(task="pick_cup", out=tmp_path / name, episodes=2, image_size=16, **kw))
    assert _bags(tmp_path / "ray") == _bags(tmp_path / "serial") and len(_bags(tmp_path / "ray")) == 2
    index = [json.loads((tmp_path / n / "index.json").read_text()) for n in ("serial", "ray")]
    assert [e["seed"] for e in index[0]["episodes"]] == [e["seed"] for e in index[1]["episodes"]] == [0, 1]


def _workbench(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, **(env or {})})


def test_ray_bad_input_is_one_line_before_anything_is_created(tiny_policy, tmp_path):
    out = tmp_path / "rec"
    done = _workbench("eval", "--policy", str(tiny_policy), "--task", "pick_cup", "--trials", "1", "--ray",
                      "127.0.0.1:9", "--record", str(out))
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith("workbench eval: error: --ray 127.0.0.1:9: no Ray cluster answers there")

    fake = tmp_path / "no_ray" / "ray"            # an environment without the extra
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('No module named ray')\n")
    done = _workbench("collect", "--task", "pick_cup", "--device", "scripted", "--headless", "--episodes", "1",
                      "--ray", "--out", str(tmp_path / "data"), env={"PYTHONPATH": str(fake.parent)})
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "--ray needs Ray, an optional extra: pip install -e '.[ray]'" in done.stderr

    done = _workbench("collect", "--task", "pick_cup", "--device", "keyboard", "--episodes", "1", "--ray", "--out",
                      str(tmp_path / "d2"))
    assert done.returncode == 2 and "--ray records on Ray actors, headless" in done.stderr, done.stderr
    assert not (tmp_path / "data").exists() and not (tmp_path / "d2").exists() and not out.exists()


def test_sigterm_during_eval_on_ray_is_an_interrupt_that_keeps_the_finished_rollouts(tiny_policy, tmp_path):
    """Ray's driver installs its own SIGTERM handler (it exits at once with a C++ trace); the
    verb's own handling (SIGTERM as Ctrl-C) must survive ray.init."""
    import signal
    out = tmp_path / "rec"
    job = start_verb([sys.executable, "-m", "workbench", "eval", "--policy", str(tiny_policy), "--task", "pick_cup",
                      "--trials", "30", "--max-steps", "40", "--workers", "2", "--ray", "--record", str(out),
                      "--out", str(tmp_path / "o")])
    try:
        assert wait_for(out / "episode_0000", 180), "no rollout recorded within 180 s"
        job.send_signal(signal.SIGTERM)
        _, err = job.communicate(timeout=60)
    finally:
        job.kill()
    assert job.returncode == 130, err
    assert err.strip().replace("\r", "\n").splitlines()[-1] == "workbench eval: interrupted", err
    assert (out / "episode_0000").is_dir() and not list(out.glob(".tmp-*/episode/*.tmp"))
