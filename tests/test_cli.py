"""The command line: verbs of the contract, one-line errors, benchmark JSON."""

import json
import subprocess
import sys

import pytest

from workbench.cli import main


def test_help_lists_every_verb(capsys):
    assert main(["--help"]) == 0                       # main returns the parser's exit code, it does not exit
    out = capsys.readouterr().out
    for verb in ["tasks", "collect", "replay", "info", "pretrain", "train", "eval", "analyze", "run", "bench"]:
        assert verb in out


def test_bench_sim_json_is_parseable():
    out = subprocess.run([sys.executable, "-m", "workbench", "bench", "sim", "--json", "--steps", "3"],
                         capture_output=True, text=True, check=True).stdout
    rows = json.loads(out)
    assert [r["name"] for r in rows] == ["physics", "physics+sensors", "physics+sensors+cameras96",
                                         "physics+sensors+cameras224", "pick_cup expert take, cameras96",
                                         "pick_cup expert take, cameras224"]
    assert all(r["steps_per_s"] > 0 and r["realtime_factor"] == pytest.approx(r["steps_per_s"] / 30, abs=0.01)
               for r in rows)
