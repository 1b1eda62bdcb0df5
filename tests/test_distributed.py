"""Training under torchrun: 2 gloo processes compute what one process computes; the ranks'
files, errors and failures behave as one run's."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch
from conftest import start_verb, wait_for
from test_policy import TINY
from test_pretrain import TINY as TINY_PRETRAIN

from workbench.learn.pretrain import pretrain
from workbench.learn.train import train
from workbench.utils.fsio import read_safetensors

TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
# Both runs see the same batches in the same order; only the order of float sums differs.
TOLERANCE = 1e-4


def _env() -> dict:
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path(__file__).parent)}


def _max_difference(a: Path, b: Path) -> float:
    x, y = read_safetensors(a), read_safetensors(b)
    assert x.keys() == y.keys()
    return max(float((x[k].float() - y[k].float()).abs().max()) for k in x)


def test_two_gloo_processes_pretrain_and_train_what_one_process_does(tiny_dataset, tmp_path):
    pre = {**TINY_PRETRAIN, "dropout": 0.0}       # dropout masks are per rank (distributed.seed_dropout)
    script = tmp_path / "both.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        from workbench.learn.pretrain import pretrain
        from workbench.learn.train import train
        out = sys.argv[1]
        pretrain({str(tiny_dataset)!r}, "propra", out + "/pre", progress=False, overrides={pre!r})
        train({str(tiny_dataset)!r}, out + "/policy", out + "/pre", epochs=1, progress=False,
              overrides={TINY!r})
    """))
    two = tmp_path / "two"
    done = subprocess.run([*TORCHRUN, "--nproc_per_node=2", str(script), str(two)], env=_env(),
                          capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[:4000]

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        one = tmp_path / "one"
        pretrain(tiny_dataset, "propra", one / "pre", progress=False, overrides=pre)
        s = train(tiny_dataset, one / "policy", one / "pre", epochs=1, progress=False, overrides=TINY)
    finally:
        torch.set_num_threads(threads)
    assert s["world_size"] == 1 and s["samples"] % TINY["batch"], "the last batch should be uneven"

    assert _max_difference(one / "pre" / "encoders.safetensors", two / "pre" / "encoders.safetensors") < TOLERANCE
    assert _max_difference(one / "policy" / "policy.safetensors", two / "policy" / "policy.safetensors") < TOLERANCE
    losses = [json.loads((d / "policy" / "curve.json").read_text())["epochs"][0]["loss"] for d in (one, two)]
    assert losses[0] == pytest.approx(losses[1], abs=TOLERANCE)
    for run in ("pre", "policy"):
        assert json.loads((two / run / "run.json").read_text())["distributed"] == {"world_size": 2, "backend": "gloo"}
        assert json.loads((two / run / "config.json").read_text())["distributed"]["world_size"] == 2
        machine = json.loads((one / run / "run.json").read_text())["machine"]     # what the weights depend on
        assert machine["threads"] == 1 and machine["torch"] == torch.__version__
        assert machine["device"] and machine["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert sorted(p.name for p in (two / "policy").iterdir()) == sorted(p.name for p in (one / "policy").iterdir())

    # --resume with another world size: a note, and the run continues
    s = train(tiny_dataset, two / "policy", two / "pre", epochs=2, resume=True, progress=False)
    assert s["epochs"] == 2


def test_a_world_size_that_does_not_divide_the_batch_is_one_line(tiny_dataset, tmp_path):
    out = tmp_path / "p"
    done = subprocess.run([*TORCHRUN, "--nproc_per_node=3", "-m", "workbench", "train", "--data", str(tiny_dataset),
                           "--obs", "vision", "--out", str(out)], env=_env(), capture_output=True, text=True,
                          timeout=120)
    assert done.returncode != 0
    ours = [line for line in done.stderr.splitlines() if line.startswith(("workbench train", "[rank"))]
    assert ours == ["workbench train: error: --preset quick: the batch of 64 does not divide among 3 torchrun "
                    "processes (WORLD_SIZE=3); use a world size that divides 64"], done.stderr
    assert not out.exists()


def _rank_pid(parent: int, rank: int) -> int | None:
    for proc in Path("/proc").iterdir():
        try:
            env = (proc / "environ").read_bytes().split(b"\0")
            ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent and f"RANK={rank}".encode() in env:
            return int(proc.name)
    return None


def test_a_rank_that_dies_stops_the_job_and_leaves_the_last_checkpoint(tiny_dataset, tmp_path):
    out = tmp_path / "p"
    job = start_verb([*TORCHRUN, "--nproc_per_node=2", "-m", "workbench", "train", "--data", str(tiny_dataset),
                      "--obs", "vision", "--out", str(out), "--epochs", "50"], env=_env())
    try:
        assert wait_for(out / "config.json", 120), "no checkpoint within 2 minutes"
        pid = _rank_pid(job.pid, 1)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        _, err = job.communicate(timeout=120)
    finally:
        job.kill()
    assert job.returncode != 0
    marker = json.loads((out / "run.json").read_text())
    assert marker["state"] in ("failed", "interrupted"), err       # rank 0 either sees its peer go or is stopped
    done = json.loads((out / "config.json").read_text())["epochs_done"]
    assert 1 <= done < 50
    ours = [line for line in err.splitlines() if line.startswith(("workbench train", "[rank"))]
    assert len(ours) == 1 and "checkpoint" in ours[0], err
    s = train(tiny_dataset, out, None, obs="vision", epochs=done + 1, resume=True, progress=False)
    assert s["epochs"] == done + 1


def test_interrupts_are_held_while_what_is_kept_is_recorded():
    """torchrun's SIGTERM to the surviving ranks, or a second Ctrl-C, after a first interrupt."""
    from workbench.learn.distributed import hold_interrupts

    def handler(signum, frame):
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGTERM, handler)
    try:
        release = hold_interrupts()
        os.kill(os.getpid(), signal.SIGTERM)          # ignored while held
        os.kill(os.getpid(), signal.SIGINT)
        release()
        assert signal.getsignal(signal.SIGTERM) is handler
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.1)
    finally:
        signal.signal(signal.SIGTERM, before)
