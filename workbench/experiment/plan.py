"""`workbench run`: the paper's experiment (section VI) as one resumable command.

    collect   50 scripted demonstrations into DIR/data (unless --data)
      └► pretrain  one run per pretraining method the conditions need, per seed
           └► train  one policy per condition and seed
                └► eval  --trials rollouts of each policy, recorded as episode bags
                     └► analyze  each pretraining run on the demonstrations, the PROPRA rollouts as holdout
                          └► results.json, results.md (Tables I-III, retrieval, holdout), plots/*.png

Conditions are configs of the same stages, not code paths:

    condition    train --obs       sensor encoders                          pretraining run
    vision       vision            -                                        -
    none         vision+sensors    seeded random (train's --no-encoders)    -
    image        vision+sensors    pretrain/image_s<seed>                   pretrain --method image
    image-pair   vision+sensors    pretrain/image-pair_s<seed>              pretrain --method image-pair
    propra       vision+sensors    pretrain/propra_s<seed>                  pretrain --method propra

Seeds: seed s seeds the whole row — the pretraining run whose encoders the policy fine-tunes (the
paper's three pretraining seeds pair with its three policy seeds) and the policy's weights and
batches. Shared by every row: the demonstrations (one dataset) and the evaluation placements (the
same unseen seeds for every policy, so conditions are compared on the same trials).

Layout of --out DIR:

    run.json                        the run marker: verb "run", state, task, settings
    data/                           the collected dataset (absent with --data)
    pretrain/<method>_s<seed>/      `workbench pretrain` runs
    policy/<condition>_s<seed>/     `workbench train` runs, each with its eval.json
    rollouts/<condition>_s<seed>/   the evaluation rollouts as episode bags (`eval --record`)
    analyze/<method>_s<seed>.json   `workbench analyze` of each pretraining run
    stages.json                     seconds spent in each stage (summed over resumed attempts)
    results.json, results.md        the tables; plots/success.png, plots/probes.png

Resuming: a stage is done when its output says so — a pretrain or train run folder whose run.json
is complete; an eval.json of the same trials and step cap beside a policy of the same epochs, with
every rollout recorded; an analyze file made with the same holdout — and is then skipped, as long
as the stages it depends on are skipped too. A train run that was interrupted after its first
epoch continues from its last checkpoint (`train --resume`); anything else unfinished (a
pretraining stopped early, a run that crashed, an evaluation cut short) is done again from its
start. The settings that finished stages depend on (preset, data, epochs, image size, episodes)
are kept in run.json, and a rerun that asks for others is refused; conditions and seeds may be
added, and --trials or --max-steps changes redo only the evaluations.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..utils.errors import WorkbenchError
from ..utils.fsio import atomic_savefig, atomic_write_json, atomic_write_text, read_json
from ..utils.runs import RunFolder, read_marker

ORDER = ("vision", "none", "image", "image-pair", "propra")      # the paper's order, tables and plots


@dataclass(frozen=True)
class Condition:
    obs: str                      # train --obs
    method: str | None            # the pretraining method whose encoders the policy fine-tunes
    label: str                    # as the paper's tables name it


CONDITIONS = {
    "vision": Condition("vision", None, "Vision only"),
    "none": Condition("vision+sensors", None, "None (random encoders)"),
    "image": Condition("vision+sensors", "image", "Image anchor"),
    "image-pair": Condition("vision+sensors", "image-pair", "Image anchor + pair"),
    "propra": Condition("vision+sensors", "propra", "PROPRA"),
}

# The paper's numbers (real robot, 3 seeds x 20 trials; Tables I-III), printed beside ours for scale.
PAPER_TASKS = {"pick_cup": "PickCup", "pick_sponge": "PickSponge", "move_pen": "MovePen", "open_lid": "OpenLid"}
PAPER_SUCCESS = {        # [%] mean, SD over seeds
    "pick_cup": {"vision": (11.7, 7.6), "none": (61.7, 5.8), "image": (75.0, 13.2), "image-pair": (76.7, 7.6),
                 "propra": (81.7, 5.8)},
    "pick_sponge": {"vision": (35.0, 5.0), "none": (51.7, 12.6), "image": (75.0, 13.2), "image-pair": (71.7, 2.9),
                    "propra": (81.7, 7.6)},
    "move_pen": {"vision": (31.7, 10.4), "none": (20.0, 8.7), "image": (60.0, 14.1), "image-pair": (63.3, 2.9),
                 "propra": (63.3, 5.8)},
    "open_lid": {"vision": (43.3, 7.6), "none": (28.3, 15.3), "image": (76.7, 12.6), "image-pair": (76.7, 7.6),
                 "propra": (73.3, 5.8)},
}
PAPER_SUCCESS_AVG = {"vision": 30.4, "none": 40.4, "image": 71.7, "image-pair": 72.1, "propra": 75.0}
PAPER_TTC = {            # R² of the time to contact from the frozen proximity embedding, mean, SD
    "pick_cup": {"propra": (0.694, 0.002), "image": (0.675, 0.011), "image-pair": (0.664, 0.005),
                 "untrained": (0.535, 0.010), "raw": (0.511, None)},
    "pick_sponge": {"propra": (0.440, 0.015), "image": (0.377, 0.034), "image-pair": (0.372, 0.035),
                    "untrained": (0.145, 0.016), "raw": (0.327, None)},
    "move_pen": {"propra": (0.544, 0.008), "image": (0.545, 0.010), "image-pair": (0.554, 0.007),
                 "untrained": (0.500, 0.015), "raw": (0.347, None)},
    "open_lid": {"propra": (0.680, 0.026), "image": (0.652, 0.006), "image-pair": (0.643, 0.005),
                 "untrained": (0.622, 0.009), "raw": (0.400, None)},
}

# Rough seconds of each stage on a 2-core CPU with the quick preset (README's measurements); only
# their ratios matter: they weight the plan bar, whose ETA then follows the measured pace.
COST = {"collect_episode": 4.7, "pretrain_epoch_episode": {"propra": 0.105, "image": 0.83, "image-pair": 0.83},
        "train_epoch_episode": 1.4, "eval_step": 0.0123, "analyze": 10.0}
PAPER_SLOWDOWN = {"pretrain": 6.0, "train": 50.0, "eval": 20.0}


def parse_conditions(text: str) -> tuple[str, ...]:
    """argparse type of --conditions: a comma-separated list of known conditions."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONDITIONS]
    if unknown or not names:
        what = f"unknown condition {unknown[0]!r}" if unknown else "no condition given"
        raise argparse.ArgumentTypeError(f"{what}; expected a comma-separated list of: {', '.join(ORDER)}")
    return tuple(dict.fromkeys(names))


@dataclass
class RunConfig:
    task: str
    out: Path
    preset: str = "quick"
    conditions: tuple[str, ...] = ("propra",)
    seeds: int = 1                          # seeds 0 .. seeds-1
    trials: int = 20
    data: Path | None = None                # None: collect `episodes` scripted demonstrations into out/data
    episodes: int | None = None             # when collecting (default 50)
    image_size: int | None = None           # when collecting (default 96 for quick, 224 for paper)
    epochs: int | None = None               # policy epochs (default: the preset's)
    pretrain_epochs: int | None = None      # pretraining epochs, every method (default: the preset's)
    max_steps: int | None = None            # cap on each rollout (default: the task's time limit)
    workers: int = 2                        # collection and evaluation processes
    rerun: bool = False
    rerun_save: Path | None = None
    progress: bool = True

    def __post_init__(self):
        self.out = Path(self.out)
        unknown = [c for c in self.conditions if c not in CONDITIONS]
        if unknown:
            raise WorkbenchError(f"--conditions: unknown condition {unknown[0]!r}; expected a comma-separated list "
                                 f"of: {', '.join(ORDER)}")
        if self.seeds < 1:
            raise WorkbenchError(f"--seeds must be at least 1, got {self.seeds}")
        if self.data is not None and (self.episodes is not None or self.image_size is not None):
            flag = "--episodes" if self.episodes is not None else "--image-size"
            raise WorkbenchError(f"{flag} applies when `workbench run` collects the demonstrations; "
                                 f"--data {self.data} is used as it is")

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds))

    @property
    def ordered(self) -> list[str]:
        return [c for c in ORDER if c in self.conditions]

    @property
    def methods(self) -> list[str]:
        return [CONDITIONS[c].method for c in self.ordered if CONDITIONS[c].method]


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (or a stage's own interruption) during `stage`; finished stages are kept."""

    def __init__(self, stage: str):
        super().__init__(stage)
        self.stage = stage


# --- folders ---------------------------------------------------------------------------------------

def _key(name: str, seed: int) -> str:
    return f"{name}_s{seed}"


@dataclass
class Layout:
    out: Path
    data: Path

    def pretrain(self, method: str, seed: int) -> Path:
        return self.out / "pretrain" / _key(method, seed)

    def policy(self, condition: str, seed: int) -> Path:
        return self.out / "policy" / _key(condition, seed)

    def rollouts(self, condition: str, seed: int) -> Path:
        return self.out / "rollouts" / _key(condition, seed)

    def analyze(self, method: str, seed: int) -> Path:
        return self.out / "analyze" / f"{_key(method, seed)}.json"

    def holdout(self, method: str, seed: int, conditions: list[str]) -> Path:
        """The recordings of policy execution a pretraining run is probed on: the PROPRA policy's
        rollouts of the same seed (the paper's holdout), else the method's own policy's."""
        return self.rollouts("propra" if "propra" in conditions else method, seed)


def _state(folder: Path) -> str | None:
    """A run folder's state (None: no run there)."""
    try:
        marker = read_marker(folder)
    except WorkbenchError:
        return "damaged"
    return None if marker is None else marker["state"]


def _index_rows(dataset: Path) -> list[dict] | None:
    """A dataset folder's index rows (None: no readable index)."""
    try:
        return read_json(dataset / "index.json", ("episodes",))["episodes"]
    except (OSError, WorkbenchError):
        return None


def _read(path: Path) -> dict | None:
    try:
        return read_json(path)
    except (OSError, WorkbenchError):
        return None


# --- the plan ----------------------------------------------------------------------------------------

@dataclass
class Stage:
    kind: str                          # collect | pretrain | train | eval | analyze
    name: str                          # "train propra s0"
    weight: float                      # estimated seconds (plan bar)
    status: str = "run"                # skip (done) | run (nothing there) | resume | redo (replace what is there)
    subject: str | None = None         # the method (pretrain, analyze) or condition (train, eval)
    seed: int | None = None
    deps: list["Stage"] = field(default_factory=list)
    execute: Callable[["Stage"], None] | None = None
    seconds: float = 0.0               # spent in this invocation


class Pipeline:
    """Plans the stages of one `workbench run` from what --out already holds, then runs them."""

    def __init__(self, cfg: RunConfig):
        from ..learn import pretrain as pt
        from ..learn import train as tr
        from ..tasks import load_task
        from ..sim.world import WorldConfig

        self.cfg = cfg
        self.task = load_task(cfg.task)                         # unknown task: lists the valid ones
        if cfg.preset not in tr.PRESETS:
            raise WorkbenchError(f"--preset {cfg.preset!r} unknown; expected one of: {', '.join(tr.PRESETS)}")
        self.limit = self.task.max_steps(WorldConfig().control_hz)
        self.policy_epochs = cfg.epochs or tr.PRESETS[cfg.preset].epochs
        pcfg = pt.PRESETS[cfg.preset]
        self.pretrain_overrides = ({"epochs": cfg.pretrain_epochs, "image_epochs": cfg.pretrain_epochs}
                                   if cfg.pretrain_epochs else {})
        self.pretrain_epochs = {m: cfg.pretrain_epochs or pcfg.epochs_for(m) for m in pt.METHODS if m != "none"}
        self.collecting = cfg.data is None
        self.episodes = cfg.episodes or 50
        self.image_size = cfg.image_size or (96 if cfg.preset == "quick" else 224)
        self.layout = Layout(cfg.out, cfg.out / "data" if self.collecting else Path(cfg.data))
        self.settings = {
            "preset": cfg.preset, "data": "collected" if self.collecting else str(Path(cfg.data).resolve()),
            "episodes": self.episodes if self.collecting else None,
            "image_size": self.image_size if self.collecting else None,
            "epochs": self.policy_epochs, "pretrain_epochs": self.pretrain_epochs,
        }
        self._check_out()
        self.data_episodes = self.episodes if self.collecting else self._check_data()
        self.run = RunFolder(cfg.out, "run", resume=True, info={"task": cfg.task, "settings": self.settings})
        self.notes: list[str] = []
        self.stages = self._plan()

    # --- checks: all before anything is created ---

    def _check_out(self) -> None:
        out = self.cfg.out
        marker = read_marker(out) if out.is_dir() else None
        if marker is None:
            return
        if marker["verb"] != "run":
            raise WorkbenchError(f"--out {out} holds a {marker['verb']} run, not a `workbench run`; "
                                 "choose another --out")
        if marker.get("task") != self.cfg.task:
            raise WorkbenchError(f"--out {out} holds a `workbench run` of task {marker.get('task')}, "
                                 f"asked for --task {self.cfg.task}; choose another --out")
        old = marker.get("settings") or {}
        for key, value in self.settings.items():
            if key in old and old[key] != value:
                raise WorkbenchError(f"--out {out} holds a run with {key} {old[key]!r}, asked for {value!r}; its "
                                     "finished stages would not match: choose another --out (or the same settings)")

    def _check_data(self) -> int:
        from ..data.dataset import load_dataset
        from ..learn.pretrain import dataset_task
        try:
            ds = load_dataset(self.cfg.data, images=False, announce=False)
        except WorkbenchError as e:
            raise WorkbenchError(f"--data: {e}") from None
        task = dataset_task(ds)
        if task != self.cfg.task:
            held = f"episodes of several tasks ({', '.join(task)})" if isinstance(task, list) else f"{task} episodes"
            raise WorkbenchError(f"--data {self.cfg.data} holds {held}, not {self.cfg.task} (--task "
                                 f"{self.cfg.task}); give a {self.cfg.task} dataset, or omit --data to collect one")
        return len(ds)

    # --- stages and their state on disk ---

    def _plan(self) -> list[Stage]:
        cfg, lay = self.cfg, self.layout
        stages: list[Stage] = []
        slow = (lambda kind: PAPER_SLOWDOWN[kind]) if cfg.preset == "paper" else (lambda kind: 1.0)  # noqa: E731
        collect = None
        if self.collecting:
            rows = _index_rows(lay.data) or []
            missing = max(0, self.episodes - len(rows))
            collect = Stage("collect", f"collect {self.episodes} {cfg.task} episodes",
                            COST["collect_episode"] * missing / cfg.workers, "skip" if not missing else "run",
                            execute=self._collect)
            stages.append(collect)
        base = [collect] if collect else []
        pretrain = {}
        for seed in cfg.seed_list:
            for m in cfg.methods:
                folder = lay.pretrain(m, seed)
                s = Stage("pretrain", f"pretrain {m} s{seed}",
                          COST["pretrain_epoch_episode"][m] * self.pretrain_epochs[m] * self.data_episodes
                          * slow("pretrain"), subject=m, seed=seed, deps=base, execute=self._pretrain(m, seed))
                s.status = self._run_status(folder, s.deps, resumable=False)
                pretrain[m, seed] = s
                stages.append(s)
        evals = {}
        for seed in cfg.seed_list:
            for c in cfg.ordered:
                method = CONDITIONS[c].method
                folder = lay.policy(c, seed)
                t = Stage("train", f"train {c} s{seed}",
                          COST["train_epoch_episode"] * self.policy_epochs * self.data_episodes * slow("train"),
                          subject=c, seed=seed, deps=base + ([pretrain[method, seed]] if method else []),
                          execute=self._train(c, seed))
                t.status = self._run_status(folder, t.deps, resumable=True)
                steps = min(cfg.max_steps or self.limit, self.limit)
                e = Stage("eval", f"eval {c} s{seed}",
                          COST["eval_step"] * cfg.trials * 0.8 * steps / min(cfg.workers, cfg.trials) * slow("eval"),
                          subject=c, seed=seed, deps=[t], execute=self._eval(c, seed))
                e.status = "skip" if self._eval_done(c, seed) and _all_skipped(e.deps) else (
                    "redo" if (folder / "eval.json").exists() or lay.rollouts(c, seed).exists() else "run")
                evals[c, seed] = e
                stages += [t, e]
        for seed in cfg.seed_list:
            for m in cfg.methods:
                holdout = lay.holdout(m, seed, cfg.ordered)
                c = "propra" if "propra" in cfg.conditions else m
                a = Stage("analyze", f"analyze {m} s{seed}", COST["analyze"], subject=m, seed=seed,
                          deps=[pretrain[m, seed], evals[c, seed]], execute=self._analyze(m, seed, holdout))
                a.status = "skip" if self._analyze_done(m, seed, holdout) and _all_skipped(a.deps) else "run"
                stages.append(a)
        return stages

    def _run_status(self, folder: Path, deps: list[Stage], resumable: bool) -> str:
        state = _state(folder)
        if state is None:
            return "redo" if folder.exists() and any(folder.iterdir()) else "run"
        if not _all_skipped(deps):
            return "redo"                      # what it was made from is made again
        if state == "complete":
            return "skip"
        if resumable and state == "interrupted" and (folder / "config.json").is_file():
            return "resume"
        return "redo"

    def _eval_expected(self, seed_condition: tuple[str, int]) -> dict:
        c, seed = seed_condition
        meta = _read(self.layout.policy(c, seed) / "config.json") or {}
        return {"trials": self.cfg.trials, "max_steps": min(self.cfg.max_steps or self.limit, self.limit),
                "epochs": meta.get("epochs_done"),
                "policy": str(self.layout.policy(c, seed).resolve())}

    def _eval_done(self, c: str, seed: int) -> bool:
        report = _read(self.layout.policy(c, seed) / "eval.json")
        if report is None:
            return False
        expected = self._eval_expected((c, seed))
        rows = _index_rows(self.layout.rollouts(c, seed))
        return all(report.get(k) == v for k, v in expected.items()) and rows is not None and len(rows) == len(
            report.get("per_trial", ())) == self.cfg.trials

    def _holdout_spec(self, holdout: Path) -> dict:
        rows = _index_rows(holdout) or []
        return {"data": str(holdout.resolve()), "episodes": len(rows),
                "in_contact": sum(1 for r in rows if (r.get("contact_onset") or 0) >= 2)}

    def _analyze_done(self, method: str, seed: int, holdout: Path) -> bool:
        result = _read(self.layout.analyze(method, seed))
        return result is not None and result.get("pipeline", {}).get("holdout") == self._holdout_spec(holdout)

    # --- what each stage does ---

    def _collect(self, stage: Stage) -> None:
        from ..record.collect import CollectConfig, collect_scripted
        collect_scripted(CollectConfig(task=self.cfg.task, out=self.layout.data, episodes=self.episodes,
                                       image_size=self.image_size, workers=self.cfg.workers))

    def _pretrain(self, method: str, seed: int):
        def execute(stage: Stage) -> None:
            from ..learn.pretrain import pretrain
            s = pretrain(self.layout.data, method, self.layout.pretrain(method, seed), preset=self.cfg.preset,
                         seed=seed, progress=self.cfg.progress, overrides=self.pretrain_overrides,
                         overwrite=stage.status == "redo")
            if s["interrupted"]:
                raise KeyboardInterrupt
        return execute

    def _train(self, condition: str, seed: int):
        def execute(stage: Stage) -> None:
            from ..learn.train import train
            cond = CONDITIONS[condition]
            encoders = self.layout.pretrain(cond.method, seed) if cond.method else None
            train(self.layout.data, self.layout.policy(condition, seed), encoders, obs=cond.obs,
                  preset=self.cfg.preset, seed=seed, epochs=self.cfg.epochs, resume=stage.status == "resume",
                  overwrite=stage.status == "redo", progress=self.cfg.progress)
        return execute

    def _eval(self, condition: str, seed: int):
        def execute(stage: Stage) -> None:
            from .evaluate import EvalConfig, evaluate
            policy, rollouts = self.layout.policy(condition, seed), self.layout.rollouts(condition, seed)
            (policy / "eval.json").unlink(missing_ok=True)       # a cut-short evaluation leaves neither behind
            if rollouts.exists():
                shutil.rmtree(rollouts)
            evaluate(EvalConfig(policy=policy, task=self.cfg.task, trials=self.cfg.trials, workers=self.cfg.workers,
                                record=rollouts, max_steps=self.cfg.max_steps), progress=self.cfg.progress)
        return execute

    def _analyze(self, method: str, seed: int, holdout: Path):
        def execute(stage: Stage) -> None:
            from ..learn.probes import analyze
            spec = self._holdout_spec(holdout)
            use = holdout if spec["in_contact"] else None       # the probe needs rollouts that reached contact
            try:
                result = analyze(self.layout.pretrain(method, seed), self.layout.data, use)
            except WorkbenchError as e:     # the probes need what some data lacks; the success tables do not
                self.notes.append(f"analyze {method} s{seed} not possible: {e}")
                return
            if use is None:
                result["notes"].append(f"holdout probe skipped: none of the {spec['episodes']} rollouts in "
                                       f"{holdout} reached contact")
            result["pipeline"] = {"holdout": spec}
            path = self.layout.analyze(method, seed)
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_json(path, result)
        return execute


def _all_skipped(stages: list[Stage]) -> bool:
    return all(s.status == "skip" for s in stages)


# --- running --------------------------------------------------------------------------------------

def run_pipeline(cfg: RunConfig) -> dict:
    """Plan, check (nothing is created before the inputs are known good), run the stages that are
    not done, and write the results; returns results.json's content. Ctrl-C raises RunInterrupted
    naming the stage (finished stages are kept; the same call resumes)."""
    from tqdm import tqdm

    pipe = Pipeline(cfg)
    stages, out = pipe.stages, cfg.out
    start = time.perf_counter()
    with pipe.run:
        timings = _read(out / "stages.json") or {}
        recording = RunRecording(cfg, pipe) if (cfg.rerun or cfg.rerun_save) else None
        todo = [s for s in stages if s.status != "skip"]
        plan = tqdm(total=max(sum(s.weight for s in todo), 1e-9), desc=f"run {cfg.task}", unit="s", leave=True,
                    disable=not cfg.progress, dynamic_ncols=True,
                    bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]{postfix}")
        plan.set_postfix_str(f"{len(todo)} of {len(stages)} stages to do")
        current = "logging the dataset"
        try:
            if recording is not None and not pipe.collecting:
                recording.dataset(pipe.layout.data)
            for k, stage in enumerate(stages, 1):
                current = stage.name
                if stage.status == "skip":
                    plan.write(f"[{k}/{len(stages)}] {stage.name}: done, skipped")
                else:
                    plan.write(f"[{k}/{len(stages)}] {stage.name}" + {"resume": " (resuming its checkpoint)",
                                                                     "redo": " (again: unfinished or stale)",
                                                                     "run": ""}[stage.status])
                    plan.set_postfix_str(f"stage {todo.index(stage) + 1}/{len(todo)}: {stage.name}")
                    entry = timings.get(stage.name, {}) if stage.status == "resume" else {}
                    t0 = time.perf_counter()
                    try:
                        stage.execute(stage)
                    except KeyboardInterrupt:
                        stage.seconds = time.perf_counter() - t0
                        timings[stage.name] = {"seconds": round(entry.get("seconds", 0) + stage.seconds, 1),
                                               "complete": False}
                        atomic_write_json(out / "stages.json", timings)
                        raise RunInterrupted(stage.name) from None
                    stage.seconds = time.perf_counter() - t0
                    timings[stage.name] = {"seconds": round(entry.get("seconds", 0) + stage.seconds, 1),
                                           "complete": True}
                    atomic_write_json(out / "stages.json", timings)
                    plan.update(stage.weight)
                if recording is not None:
                    recording.after(stage)
            current = "writing the results"
            results = build_results(cfg, pipe, timings, stages, time.perf_counter() - start)
            write_results(out, results)
            if recording is not None:
                recording.results(out)
        except RunInterrupted:
            raise
        except KeyboardInterrupt:
            raise RunInterrupted(current) from None
        finally:
            plan.close()
            if recording is not None:
                recording.close()
        pipe.run.finish()
    return results


# --- results ----------------------------------------------------------------------------------------

def mean_sd(values: list[float]) -> tuple[float | None, float | None]:
    """Mean and the sample standard deviation (n - 1, as the paper's ± over 3 seeds); SD None
    below two values."""
    if not values:
        return None, None
    mean = sum(values) / len(values)
    if len(values) < 2:
        return mean, None
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))


def _stat(values: list[float], digits: int) -> dict:
    mean, sd = mean_sd(values)
    return {"mean": None if mean is None else round(mean, digits), "sd": None if sd is None else round(sd, digits),
            "per_seed": [round(v, digits) for v in values], "n": len(values)}


def build_results(cfg: RunConfig, pipe: Pipeline, timings: dict, stages: list[Stage], wall_s: float) -> dict:
    lay = pipe.layout
    policies, first_report = [], None
    for seed in cfg.seed_list:
        for c in cfg.ordered:
            report = read_json(lay.policy(c, seed) / "eval.json", ("trials", "successes", "success_rate"))
            first_report = first_report or report
            policies.append({
                "condition": c, "seed": seed, "success_rate": report["success_rate"], "successes": report["successes"],
                "trials": report["trials"], "epochs": report.get("epochs"),
                "train_s": timings.get(f"train {c} s{seed}", {}).get("seconds"), "eval_s": report.get("wall_s"),
                "policy": str(lay.policy(c, seed)), "rollouts": str(lay.rollouts(c, seed)),
            })
    success = {}
    for c in cfg.ordered:
        rates = [100 * p["success_rate"] for p in policies if p["condition"] == c]
        paper = PAPER_SUCCESS.get(cfg.task, {}).get(c)
        success[c] = {**_stat(rates, 1), "label": CONDITIONS[c].label,
                      "paper": None if paper is None else {"mean": paper[0], "sd": paper[1]},
                      "paper_average": PAPER_SUCCESS_AVG[c]}
    probes, notes = {}, list(pipe.notes)
    for m in cfg.methods:
        rows = []
        for seed in cfg.seed_list:
            r = _read(lay.analyze(m, seed))
            if r is None:
                continue
            rows.append(r)
            notes += [f"analyze {m} s{seed}: {n}" for n in r.get("notes", [])]
        if not rows:
            continue
        ttc = {k: _stat([r["ttc_r2"][k] for r in rows], 3) for k in rows[0]["ttc_r2"]}
        ret = [r["retrieval"] for r in rows]
        hold = [r["holdout"] for r in rows if r.get("holdout")]
        probes[m] = {
            "seeds": len(rows), "ttc_r2": ttc,
            "retrieval_ratio": _stat([x["ratio"] for x in ret if x.get("ratio") is not None], 2),
            "retrieval_ratio_untrained": _stat([x["untrained"]["ratio"] for x in ret
                                                if x["untrained"].get("ratio") is not None], 2),
            "holdout": None if not hold else {
                "data": [h["data"] for h in hold], "episodes": [h["episodes"] for h in hold],
                "r2_without_refit": _stat([h["r2_without_refit"] for h in hold], 3),
                "r2_refit": _stat([h["r2_refit"] for h in hold], 3)},
        }
    report = first_report or {}
    return {
        "task": cfg.task, "preset": cfg.preset, "conditions": cfg.ordered, "seeds": cfg.seed_list,
        "trials": cfg.trials, "eval_seeds": report.get("seeds"), "max_steps": report.get("max_steps"),
        "data": {"path": str(lay.data.resolve()), "episodes": pipe.data_episodes, "collected": pipe.collecting},
        "epochs": pipe.policy_epochs, "pretrain_epochs": {m: pipe.pretrain_epochs[m] for m in cfg.methods},
        "sd": "sample standard deviation over seeds (n - 1, as the paper's); null with one seed",
        "policies": policies, "success_pct": success, "probes": probes, "notes": notes,
        "paper": {"task": PAPER_TASKS.get(cfg.task), "source": "PROPRA paper, Tables I-III (real robot, 3 seeds "
                  "x 20 trials)", "success_pct": PAPER_SUCCESS.get(cfg.task), "success_pct_average": PAPER_SUCCESS_AVG,
                  "ttc_r2": PAPER_TTC.get(cfg.task)},
        "stages": [{"stage": s.name, "status": "skipped" if s.status == "skip" else
                    {"run": "done", "redo": "redone", "resume": "resumed"}[s.status],
                    "seconds": timings.get(s.name, {}).get("seconds")} for s in stages],
        "wall_s": round(wall_s, 1),
    }


def _pm(stat: dict | None, digits: int = 1) -> str:
    if stat is None or stat.get("mean") is None:
        return "–"
    text = f"{stat['mean']:.{digits}f}"
    return text + (f" ± {stat['sd']:.{digits}f}" if stat.get("sd") is not None else "")


def _paper_pm(pair: tuple | dict | None, digits: int = 1) -> str:
    if pair is None:
        return "–"
    mean, sd = (pair["mean"], pair["sd"]) if isinstance(pair, dict) else pair
    return f"{mean:.{digits}f}" + (f" ± {sd:.{digits}f}" if sd is not None else "")


def results_markdown(r: dict) -> str:
    """results.md: the paper's tables for the conditions that ran, ours beside the paper's."""
    task, paper_task = r["task"], r["paper"]["task"] or r["task"]
    s, probes = r["success_pct"], r["probes"]
    seeds = r["seeds"]
    ev = r["eval_seeds"]
    lines = [f"# workbench run: {task}", "",
             f"`{r['preset']}` preset, {len(seeds)} seed{'s' if len(seeds) > 1 else ''} "
             f"({', '.join(map(str, seeds))}), "
             f"{r['trials']} rollouts per policy on unseen placements (seeds {ev[0]}..{ev[1]}, the same for every "
             f"policy), capped at {r['max_steps']} steps; data {r['data']['path']} ({r['data']['episodes']} "
             f"episodes); policies trained {r['epochs']} epochs.", "",
             "Success in %, mean ± SD over seeds (sample SD, n − 1; no SD with one seed). The paper's numbers are "
             f"from the real robot (3 seeds × 20 trials), its {paper_task} column and its average over the four "
             "tasks, for scale.", ""]

    lines += ["## Table I: vision only vs + tactile & proximity (no pretraining)", ""]
    if "vision" in s and "none" in s:
        delta = lambda a, b: "–" if a is None or b is None else f"{b - a:+.1f}"   # noqa: E731
        pv, pn = (s["vision"]["paper"] or {}), (s["none"]["paper"] or {})
        lines += ["| | vision only | + tactile & proximity | Δ |", "|---|---:|---:|---:|",
                  f"| ours ({task}) | {_pm(s['vision'])} | {_pm(s['none'])} | "
                  f"{delta(s['vision']['mean'], s['none']['mean'])} |",
                  f"| paper ({paper_task}) | {_paper_pm(s['vision']['paper'])} | {_paper_pm(s['none']['paper'])} | "
                  f"{delta(pv.get('mean'), pn.get('mean'))} |",
                  f"| paper (average) | {PAPER_SUCCESS_AVG['vision']:.1f} | {PAPER_SUCCESS_AVG['none']:.1f} | "
                  f"{PAPER_SUCCESS_AVG['none'] - PAPER_SUCCESS_AVG['vision']:+.1f} |", ""]
    else:
        lines += ["Not run: it needs the conditions `vision` and `none`.", ""]

    lines += ["## Table II: success by pretraining condition", ""]
    rows = [c for c in ("none", "image", "image-pair", "propra") if c in s]
    if rows:
        lines += ["| pretraining | ours | per seed | paper " + paper_task + " | paper average |",
                  "|---|---:|---|---:|---:|"]
        for c in rows:
            lines.append(f"| {s[c]['label']} | {_pm(s[c])} | {', '.join(f'{v:.0f}' for v in s[c]['per_seed'])} | "
                         f"{_paper_pm(s[c]['paper'])} | {s[c]['paper_average']:.1f} |")
        lines.append("")
    else:
        lines += ["Not run: it needs one of the conditions `none`, `image`, `image-pair`, `propra`.", ""]
    if "vision" in s and "none" not in s:
        lines += [f"Vision only: {_pm(s['vision'])} (paper {paper_task} {_paper_pm(s['vision']['paper'])}, "
                  f"average {PAPER_SUCCESS_AVG['vision']:.1f}).", ""]

    lines += ["## Table III: time to contact before contact, R² from the frozen proximity embedding", ""]
    paper_ttc = r["paper"]["ttc_r2"] or {}
    if probes:
        first = next(iter(probes.values()))["ttc_r2"]
        cols = list(probes) + ["untrained", "raw"]
        names = {"propra": "PROPRA", "image": "Image", "image-pair": "Image + pair", "untrained": "No pretr.",
                 "raw": "Raw"}
        ours = [_pm(probes[m]["ttc_r2"]["proximity_embedding"], 3) for m in probes] + [
            _pm(first["untrained_encoder"], 3), _pm(first["raw_proximity"], 3)]
        lines += ["| | " + " | ".join(names[c] for c in cols) + " |", "|---|" + "---:|" * len(cols),
                  f"| ours ({task}) | " + " | ".join(ours) + " |",
                  f"| paper ({paper_task}) | " + " | ".join(_paper_pm(paper_ttc.get(c), 3) for c in cols) + " |", "",
                  "Tactile embedding (ours): " + ", ".join(
                      f"{names[m]} {_pm(probes[m]['ttc_r2']['tactile_embedding'], 3)}" for m in probes)
                  + " (the paper: R² ≤ 0.02). No pretr. and Raw come from the first method's run (the same seeded "
                  "initial weights for every method).", ""]
        lines += ["## Retrieval: Recall@1 / chance, tactile → proximity during contact (held-out episodes)", "",
                  "| method | ours | untrained encoder |", "|---|---:|---:|"]
        lines += [f"| {names[m]} | {_pm(p['retrieval_ratio'], 2)} | {_pm(p['retrieval_ratio_untrained'], 2)} |"
                  for m, p in probes.items()]
        lines += ["", "(the paper, as a figure: PROPRA 6–12× chance on PickCup, MovePen and OpenLid, 3.6× on "
                  "PickSponge; untrained 1–2×)", "",
                  "## Holdout: TTC R² on recorded policy rollouts, the demonstration-fitted regressor without refit",
                  ""]
        held = {m: p["holdout"] for m, p in probes.items() if p["holdout"]}
        if held:
            lines += ["| method | without refit | refit | rollouts |", "|---|---:|---:|---|"]
            lines += [f"| {names[m]} | {_pm(h['r2_without_refit'], 3)} | {_pm(h['r2_refit'], 3)} | "
                      f"{', '.join(map(str, h['episodes']))} from {', '.join(Path(d).name for d in h['data'])} |"
                      for m, h in held.items()]
            lines.append("")
        else:
            lines += ["Not available: no recorded rollout reached contact (see the notes).", ""]
    else:
        lines += ["Not run: it needs a pretraining condition (`image`, `image-pair` or `propra`).", ""]

    lines += ["## Policies", "", "| condition | seed | success | train [s] | eval [s] | epochs |",
              "|---|---:|---:|---:|---:|---:|"]
    fmt_s = lambda v: "–" if v is None else f"{v:.0f}"   # noqa: E731
    lines += [f"| {p['condition']} | {p['seed']} | {p['successes']}/{p['trials']} ({100 * p['success_rate']:.0f} %) | "
              f"{fmt_s(p['train_s'])} | {fmt_s(p['eval_s'])} | {p['epochs']} |" for p in r["policies"]]
    if r["notes"]:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in r["notes"]]
    lines += ["", "Plots: `plots/success.png`" + (", `plots/probes.png`" if probes else "") + "."]
    return "\n".join(lines) + "\n"


def write_results(out: Path, r: dict) -> list[Path]:
    atomic_write_json(out / "results.json", r)
    atomic_write_text(out / "results.md", results_markdown(r))
    return plot_results(out, r)


def plot_results(out: Path, r: dict) -> list[Path]:
    """plots/success.png (success bars, SD error bars, seeds as dots, the paper's value as a
    marker) and, with probes, plots/probes.png (TTC R², retrieval / chance, holdout R²)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    written = []

    def bars(ax, labels, stats, paper=None, ylabel="", chance=None):
        x = range(len(labels))
        means = [st["mean"] if st and st["mean"] is not None else 0.0 for st in stats]
        errs = [st["sd"] if st and st.get("sd") is not None else 0.0 for st in stats]
        ax.bar(x, means, yerr=errs, capsize=4, color="#4c78a8", label="ours (mean ± SD)")
        for i, st in enumerate(stats):
            if st:
                ax.scatter([i] * len(st["per_seed"]), st["per_seed"], color="black", s=12, zorder=3)
        if paper and any(p is not None for p in paper):
            ax.scatter([i for i, p in enumerate(paper) if p is not None], [p for p in paper if p is not None],
                       marker="D", color="#e45756", zorder=4, label="paper")
        if chance is not None:
            ax.axhline(chance, color="gray", lw=1, ls="--")
        ax.set_xticks(list(x), labels, rotation=20, ha="right")
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)

    s = r["success_pct"]
    conds = list(s)
    fig, ax = plt.subplots(figsize=(1.2 * len(conds) + 2.5, 3.6))
    bars(ax, [s[c]["label"] for c in conds], [s[c] for c in conds],
         [s[c]["paper"]["mean"] if s[c]["paper"] else None for c in conds], "success [%]")
    ax.set_ylim(0, 100)
    ax.set_title(f"{r['task']}: success over {r['trials']} rollouts per policy")
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(plots / "success.png", fig, dpi=100)
    plt.close(fig)
    written.append(plots / "success.png")

    probes = r["probes"]
    if probes:
        names = {"propra": "PROPRA", "image": "Image", "image-pair": "Image+pair"}
        first = next(iter(probes.values()))["ttc_r2"]
        paper = r["paper"]["ttc_r2"] or {}
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
        labels = [names[m] for m in probes] + ["No pretr.", "Raw"]
        stats = [probes[m]["ttc_r2"]["proximity_embedding"] for m in probes] + [first["untrained_encoder"],
                                                                               first["raw_proximity"]]
        bars(axes[0], labels, stats, [(paper.get(k) or (None,))[0] for k in list(probes) + ["untrained", "raw"]],
             "R²")
        axes[0].set_title("time to contact (Table III)")
        axes[0].legend(fontsize=8)
        bars(axes[1], [names[m] for m in probes] + ["untrained"],
             [probes[m]["retrieval_ratio"] for m in probes]
             + [next(iter(probes.values()))["retrieval_ratio_untrained"]],
             ylabel="Recall@1 / chance", chance=1.0)
        axes[1].set_title("cross-sensor retrieval")
        held = [m for m in probes if probes[m]["holdout"]]
        if held:
            bars(axes[2], [names[m] for m in held], [probes[m]["holdout"]["r2_without_refit"] for m in held],
                 ylabel="R² without refit")
        else:
            axes[2].text(0.5, 0.5, "no rollout reached contact", ha="center", va="center", transform=axes[2].transAxes)
        axes[2].set_title("holdout: policy rollouts")
        fig.tight_layout()
        atomic_savefig(plots / "probes.png", fig, dpi=100)
        plt.close(fig)
        written.append(plots / "probes.png")
    return written


def summary_lines(r: dict) -> list[str]:
    """What `workbench run` prints at the end."""
    counts = {}
    for st in r["stages"]:
        counts[st["status"]] = counts.get(st["status"], 0) + 1
    done = ", ".join(f"{n} {k}" for k, n in counts.items())
    m, sec = divmod(int(round(r["wall_s"])), 60)
    lines = [f"workbench run {r['task']} ({r['preset']}): {len(r['stages'])} stages ({done}) in {m} min {sec} s", ""]
    rows = [("condition", "seed", "success", "train_s", "eval_s")] + [
        (p["condition"], str(p["seed"]), f"{p['successes']}/{p['trials']} {100 * p['success_rate']:.0f} %",
         "-" if p["train_s"] is None else f"{p['train_s']:.0f}", "-" if p["eval_s"] is None else f"{p['eval_s']:.0f}")
        for p in r["policies"]]
    widths = [max(len(row[i]) for row in rows) for i in range(5)]
    lines += ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in rows]
    lines.append("")
    paper_task = r["paper"]["task"] or r["task"]
    for c, st in r["success_pct"].items():
        lines.append(f"success {c:11s} {_pm(st):>13s} %   (paper {paper_task} {_paper_pm(st['paper'])}, "
                     f"average {st['paper_average']:.1f})")
    for method, p in r["probes"].items():
        paper = (r["paper"]["ttc_r2"] or {}).get(method)
        lines.append(f"TTC R² {method:12s} {_pm(p['ttc_r2']['proximity_embedding'], 3):>13s}     "
                     f"(paper {_paper_pm(paper, 3)}; untrained {_pm(p['ttc_r2']['untrained_encoder'], 3)}, "
                     f"raw {_pm(p['ttc_r2']['raw_proximity'], 3)})")
    return lines


# --- one recording for the whole run ---------------------------------------------------------------

class RunRecording:
    """--rerun / --rerun-save: the whole run in one recording, logged from each stage's artifacts
    when it is done or found done (so a resumed run's recording is whole too): the dataset's
    episodes under `dataset/`, pretraining and policy losses under `losses/`, each policy's
    rollouts (cameras, sensor traces, state, action, phases) under `rollouts/<condition>_s<seed>/`,
    and the final tables and plots under `results`."""

    JPEG_QUALITY = 85               # camera frames JPEG-compressed: a tenth of the raw size

    def __init__(self, cfg: RunConfig, pipe: Pipeline):
        import rerun as rr
        import rerun.blueprint as rrb

        from ..data.rerun_log import episode_views, spawn_viewer
        self.rr, self.pipe = rr, pipe
        self.rec = rr.RecordingStream("workbench-run")
        tabs = [episode_views(prefix="dataset", name="dataset"),
                rrb.Vertical(rrb.TimeSeriesView(origin="losses/pretrain", name="pretraining InfoNCE (per epoch)"),
                             rrb.TimeSeriesView(origin="losses/policy", name="policy loss (25-step mean)"),
                             name="losses")]
        tabs += [episode_views(policy=False, prefix=f"rollouts/{_key(c, s)}", name=f"rollouts {c} s{s}")
                 for s in cfg.seed_list for c in cfg.ordered]
        tabs.append(rrb.TextDocumentView(origin="results", name="results"))
        layout = rrb.Blueprint(rrb.Tabs(*tabs))
        if cfg.rerun_save is not None:
            Path(cfg.rerun_save).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(cfg.rerun_save), default_blueprint=layout)
        if cfg.rerun:
            spawn_viewer(self.rec, default_blueprint=layout)

    def _episodes(self, root: Path, prefix: str) -> None:
        from ..data.bag import read_bag
        from ..data.dataset import Episode, find_bags
        from ..data.rerun_log import RerunLogger, log_recorded_episode
        logger = RerunLogger(rec=self.rec, prefix=prefix, jpeg_quality=self.JPEG_QUALITY)
        for k, bag in enumerate(find_bags(root)):
            d = read_bag(bag, images=True)          # not through the dataset cache: no native-size copy on disk
            ep = Episode(bag, d.record, d.state, d.action, d.joints, d.step_ns, d.sensors, d.images, d.image_sizes)
            logger.log_text(f"{ep.name}: seed {ep.record.get('seed')}, {ep.length} steps, success "
                            f"{ep.record.get('success')}, contact onset {ep.contact_onset}")
            log_recorded_episode(logger, k, ep)
        logger.close()

    def dataset(self, root: Path) -> None:
        self._episodes(root, "dataset")

    def after(self, stage: Stage) -> None:
        rr, lay = self.rr, self.pipe.layout
        kind, name, seed = stage.kind, stage.subject, stage.seed
        if kind == "collect":
            self.dataset(lay.data)
        elif kind == "pretrain":
            curve = json.loads((lay.pretrain(name, seed) / "curve.json").read_text()) \
                if (lay.pretrain(name, seed) / "curve.json").is_file() else []
            for row in curve:
                self.rec.set_time("epoch", sequence=row["epoch"])
                for part in ("train", "val"):
                    if row.get(f"{part}_loss") is not None:
                        self.rec.log(f"losses/pretrain/{_key(name, seed)}/{part}", rr.Scalars(row[f"{part}_loss"]))
        elif kind == "train":
            path = lay.policy(name, seed) / "curve.json"
            curve = json.loads(path.read_text()) if path.is_file() else {"steps": []}
            for row in curve["steps"]:
                self.rec.set_time("train_step", sequence=row["step"])
                self.rec.log(f"losses/policy/{_key(name, seed)}", rr.Scalars(row["loss"]))
        elif kind == "eval":
            self._episodes(lay.rollouts(name, seed), f"rollouts/{_key(name, seed)}")
        self.rec.reset_time()

    def results(self, out: Path) -> None:
        rr = self.rr
        self.rec.log("results", rr.TextDocument((out / "results.md").read_text(), media_type=rr.MediaType.MARKDOWN),
                     static=True)
        for png in sorted((out / "plots").glob("*.png")):
            self.rec.log(f"plots/{png.stem}", rr.EncodedImage(path=png), static=True)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
