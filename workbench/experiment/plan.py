"""`workbench run`'s plan: the stages of the paper's experiment (section VI), each marked done,
to run, to resume or to redo from what --out already holds.

    collect   50 scripted demonstrations into DIR/data (unless --data); --probe-episodes held-out
      │       ones (probe seed range) into DIR/probe_data
      └► pretrain  one run per pretraining method the conditions need, per seed
           └► train  one policy per condition and seed
                └► eval  --trials test-range rollouts of each policy, recorded as episode bags
                     │   (+ --validation-trials validation-range ones, not recorded)
                     └► analyze  each pretraining run on the held-out demonstrations, the PROPRA
                                 rollouts as holdout
                          └► results.json, results.md (Tables I-III, retrieval, holdout), plots/*.png

Resuming: a stage is done when its output says so — a pretrain or train run folder whose run.json
is complete; an eval.json of the same trials and step cap beside a policy of the same epochs, with
every rollout recorded; an analyze file made with the same holdout — and is then skipped, as long
as the stages it depends on are skipped too. A train run that was interrupted after its first
epoch continues from its last checkpoint (`train --resume`); anything else unfinished (a
pretraining stopped early, a run that crashed, an evaluation cut short) is done again from its
start. The settings that finished stages depend on (preset, data, epochs, image shift, image size, episodes)
are kept in run.json, and a rerun that asks for others is refused; conditions and seeds may be
added, and --trials or --max-steps changes redo only the evaluations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..learn.probes import ANALYZE_FIELDS
from ..utils.errors import WorkbenchError
from ..utils.runs import RunFolder, read_marker
from .config import CONDITIONS, RunConfig
from .evaluate import EVAL_FIELDS
from .layout import Layout, index_rows, read_or_none, run_state

# Rough seconds of each stage on a 2-core CPU with the quick preset (README's measurements); only
# their ratios matter: they weight the plan bar, whose ETA then follows the measured pace.
COST = {"collect_episode": 4.8, "collect_episode_no_cameras": 2.1,
        "pretrain_epoch_episode": {"propra": 0.13, "image": 0.83, "image-pair": 0.83},
        "train_epoch_episode": 1.0, "eval_step": 0.0086, "analyze": 10.0}
PAPER_SLOWDOWN = {"pretrain": 6.0, "train": 50.0, "eval": 20.0}


@dataclass
class Stage:
    kind: str                          # collect | pretrain | train | eval | validate | analyze
    name: str                          # "train propra s0"
    weight: float                      # estimated seconds (plan bar)
    status: str = "run"                # skip (done) | run (nothing there) | resume | redo (replace what is there)
    subject: str | None = None         # the method (pretrain, analyze) or condition (train, eval)
    seed: int | None = None
    deps: list["Stage"] = field(default_factory=list)
    seconds: float = 0.0               # spent in this invocation


class RunPlan:
    """The stages of one `workbench run`, planned from what --out already holds after every input
    is checked (nothing is created before); `experiment.run` runs them."""

    def __init__(self, cfg: RunConfig):
        from ..learn import pretrain as pt
        from ..learn import train as tr
        from ..sim.world import WorldConfig
        from ..tasks import load_task

        self.cfg = cfg
        self.task = load_task(cfg.task)                         # unknown task: lists the valid ones
        if cfg.preset not in tr.PRESETS:
            raise WorkbenchError(f"--preset {cfg.preset!r} unknown; expected one of: {', '.join(tr.PRESETS)}")
        self.limit = self.task.max_steps(WorldConfig().control_hz)
        self.policy_epochs = cfg.epochs or tr.PRESETS[cfg.preset].epochs
        pcfg = pt.PRESETS[cfg.preset]
        epochs = {"epochs": cfg.pretrain_epochs} if cfg.pretrain_epochs else {}
        anchor = {"anchor": cfg.anchor} if cfg.anchor != "absolute" else {}      # PROPRA's; the baselines have none
        self.pretrain_overrides = {m: {**epochs, **(anchor if m == "propra" else {})} for m in pt.METHODS}
        self.pretrain_epochs = {m: cfg.pretrain_epochs or pcfg.epochs for m in pt.METHODS if m != "none"}
        self.collecting = cfg.data is None
        self.episodes = cfg.episodes or 50
        self.image_size = cfg.image_size or (96 if cfg.preset == "quick" else 224)
        self.layout = Layout(cfg.out, cfg.out / "data" if self.collecting else Path(cfg.data))
        self.settings = {
            "preset": cfg.preset, "data": "collected" if self.collecting else str(Path(cfg.data).resolve()),
            "episodes": self.episodes if self.collecting else None,
            "image_size": self.image_size if self.collecting else None,
            "epochs": self.policy_epochs, "pretrain_epochs": self.pretrain_epochs,
            "image_weights": str(Path(cfg.image_weights).resolve()) if cfg.image_weights else None,
            "anchor": cfg.anchor,
            "random_shift": tr.PRESETS[cfg.preset].random_shift if cfg.random_shift is None else cfg.random_shift,
        }
        self._check_out()
        self.data_episodes = self.episodes if self.collecting else self._check_data()
        if cfg.image_weights is not None:
            if not any(m in pt.IMAGE_METHODS for m in cfg.methods):
                raise WorkbenchError(f"--image-weights applies to the image-anchor conditions "
                                     f"({', '.join(pt.IMAGE_METHODS)}); --conditions has none of them")
            from ..learn.encoders import read_resnet18_weights
            read_resnet18_weights(Path(cfg.image_weights))          # a file that is no state dict: refused now
        self.run = RunFolder(cfg.out, "run", resume=True, info={"task": cfg.task, "settings": self.settings})
        self.notes: list[str] = []
        self.stages = self._plan()

    def __getstate__(self) -> dict:
        """What a Ray stage task receives: the plan without its folder's lock (the driver's)."""
        return {k: v for k, v in self.__dict__.items() if k != "run"}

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
        from ..learn.train import PRESETS
        old = {"anchor": "absolute", **(marker.get("settings") or {})}     # runs from before --anchor
        if old.get("preset") in PRESETS:                                    # and from before --random-shift
            old.setdefault("random_shift", PRESETS[old["preset"]].random_shift)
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
            rows = index_rows(lay.data) or []
            missing = max(0, self.episodes - len(rows))
            collect = Stage("collect", f"collect {self.episodes} {cfg.task} episodes",
                            COST["collect_episode"] * missing / cfg.workers, "skip" if not missing else "run")
            stages.append(collect)
        base = [collect] if collect else []
        probe = None
        if cfg.methods:                    # held-out demonstrations for the probes
            rows = index_rows(lay.probe_data) or []
            missing = max(0, cfg.probe_episodes - len(rows))
            probe = Stage("collect", f"collect {cfg.probe_episodes} held-out {cfg.task} episodes",
                          COST["collect_episode_no_cameras"] * missing / cfg.workers, "skip" if not missing else "run",
                          subject="probe")
            stages.append(probe)
        pretrain = {}
        for seed in cfg.seed_list:
            for m in cfg.methods:
                folder = lay.pretrain(m, seed)
                s = Stage("pretrain", f"pretrain {m} s{seed}",
                          COST["pretrain_epoch_episode"][m] * self.pretrain_epochs[m] * self.data_episodes
                          * slow("pretrain"), subject=m, seed=seed, deps=base)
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
                          subject=c, seed=seed, deps=base + ([pretrain[method, seed]] if method else []))
                t.status = self._run_status(folder, t.deps, resumable=True)
                steps = min(cfg.max_steps or self.limit, self.limit)
                e = Stage("eval", f"eval {c} s{seed}",
                          COST["eval_step"] * cfg.trials * 0.8 * steps / min(cfg.workers, cfg.trials) * slow("eval"),
                          subject=c, seed=seed, deps=[t])
                e.status = "skip" if self._eval_done(c, seed) and _all_skipped(e.deps) else (
                    "redo" if (folder / "eval.json").exists() or lay.rollouts(c, seed).exists() else "run")
                evals[c, seed] = e
                stages += [t, e]
                if cfg.validation_trials:
                    v = Stage("validate", f"validate {c} s{seed}", e.weight * cfg.validation_trials / cfg.trials,
                              subject=c, seed=seed, deps=[t])
                    v.status = "skip" if self._eval_done(c, seed, validation=True) and _all_skipped(v.deps) else (
                        "redo" if lay.validation(c, seed).exists() else "run")
                    stages.append(v)
        for seed in cfg.seed_list:
            for m in cfg.methods:
                c = "propra" if "propra" in cfg.conditions else m
                a = Stage("analyze", f"analyze {m} s{seed}", COST["analyze"], subject=m, seed=seed,
                          deps=[pretrain[m, seed], evals[c, seed], probe])
                a.status = "skip" if self._analyze_done(m, seed) and _all_skipped(a.deps) else "run"
                stages.append(a)
        return stages

    def _run_status(self, folder: Path, deps: list[Stage], resumable: bool) -> str:
        state = run_state(folder)
        if state is None:
            return "redo" if folder.exists() and any(folder.iterdir()) else "run"
        if not _all_skipped(deps):
            return "redo"                      # what it was made from is made again
        if state == "complete":
            return "skip"
        if resumable and state == "interrupted" and (folder / "config.json").is_file():
            return "resume"
        return "redo"

    def eval_report(self, c: str, seed: int, validation: bool = False) -> Path:
        return (self.layout.validation(c, seed) if validation else self.layout.policy(c, seed)) / "eval.json"

    def _eval_expected(self, c: str, seed: int, validation: bool) -> dict:
        meta = read_or_none(self.layout.policy(c, seed) / "config.json", {"epochs_done": int}) or {}
        return {"trials": self.cfg.validation_trials if validation else self.cfg.trials,
                "split": "validation" if validation else "test",
                "max_steps": min(self.cfg.max_steps or self.limit, self.limit),
                "epochs": meta.get("epochs_done"),
                "policy": str(self.layout.policy(c, seed).resolve())}

    def _eval_done(self, c: str, seed: int, validation: bool = False) -> bool:
        report = read_or_none(self.eval_report(c, seed, validation), EVAL_FIELDS)
        if report is None:
            return False
        expected = self._eval_expected(c, seed, validation)
        if validation:
            return all(report.get(k) == v for k, v in expected.items())
        rows = index_rows(self.layout.rollouts(c, seed))
        return all(report.get(k) == v for k, v in expected.items()) and rows is not None and len(rows) == len(
            report.get("per_trial", ())) == self.cfg.trials

    @staticmethod
    def folder_spec(folder: Path) -> dict:
        rows = index_rows(folder) or []
        return {"data": str(folder.resolve()), "episodes": len(rows),
                "in_contact": sum(1 for r in rows if (r.get("contact_onset") or 0) >= 2)}

    def analyze_inputs(self, method: str, seed: int) -> dict:
        """What an analyze stage reads, as its output records it: the rollouts it probes as holdout
        and the held-out demonstrations; an output that records other inputs is redone."""
        return {"holdout": self.folder_spec(self.layout.holdout(method, seed, self.cfg.ordered)),
                "data": self.folder_spec(self.layout.probe_data)}

    def _analyze_done(self, method: str, seed: int) -> bool:
        result = read_or_none(self.layout.analyze(method, seed), {**ANALYZE_FIELDS, "pipeline": {"holdout": dict}})
        return result is not None and result.get("pipeline", {}) == self.analyze_inputs(method, seed)

def _all_skipped(stages: list[Stage]) -> bool:
    return all(s.status == "skip" for s in stages)

