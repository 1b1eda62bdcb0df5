"""Where a `workbench run` keeps each stage's output under --out DIR, and reading what is there.

    run.json                        the run marker: verb "run", state, task, settings
    data/                           the collected dataset (absent with --data)
    probe_data/                     held-out demonstrations (probe seed range) the probes use
    pretrain/<method>_s<seed>/      `workbench pretrain` runs
    policy/<condition>_s<seed>/     `workbench train` runs, each with its eval.json
    rollouts/<condition>_s<seed>/   the test-range rollouts as episode bags (`eval --record`)
    validation/<condition>_s<seed>/ eval.json of the validation-range rollouts (--validation-trials)
    analyze/<method>_s<seed>.json   `workbench analyze` of each pretraining run
    stages.json                     seconds spent in each stage (summed over resumed attempts)
    results.json, results.md        the tables; plots/success.png, plots/probes.png
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..utils.errors import WorkbenchError
from ..utils.fsio import read_json
from ..utils.runs import read_marker


def run_key(name: str, seed: int) -> str:
    return f"{name}_s{seed}"


@dataclass
class Layout:
    out: Path
    data: Path

    @property
    def probe_data(self) -> Path:
        return self.out / "probe_data"

    def pretrain(self, method: str, seed: int) -> Path:
        return self.out / "pretrain" / run_key(method, seed)

    def policy(self, condition: str, seed: int) -> Path:
        return self.out / "policy" / run_key(condition, seed)

    def rollouts(self, condition: str, seed: int) -> Path:
        return self.out / "rollouts" / run_key(condition, seed)

    def validation(self, condition: str, seed: int) -> Path:
        return self.out / "validation" / run_key(condition, seed)

    def analyze(self, method: str, seed: int) -> Path:
        return self.out / "analyze" / f"{run_key(method, seed)}.json"

    def holdout(self, method: str, seed: int, conditions: list[str]) -> Path:
        """The recordings of policy execution a pretraining run is probed on: the PROPRA policy's
        rollouts of the same seed (the paper's holdout), else the method's own policy's."""
        return self.rollouts("propra" if "propra" in conditions else method, seed)


def run_state(folder: Path) -> str | None:
    """A run folder's state (None: no run there)."""
    try:
        marker = read_marker(folder)
    except WorkbenchError:
        return "damaged"
    return None if marker is None else marker["state"]


def index_rows(dataset: Path) -> list[dict] | None:
    """A dataset folder's index rows (None: no readable index)."""
    try:
        return read_json(dataset / "index.json", ("episodes",))["episodes"]
    except (OSError, WorkbenchError):
        return None


def read_or_none(path: Path, schema: dict | tuple = ()) -> dict | None:
    """A stage's output file, or None where it is missing or damaged (the stage is then redone)."""
    try:
        return read_json(path, schema)
    except (OSError, WorkbenchError):
        return None

