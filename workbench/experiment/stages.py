"""What each stage of a `workbench run` does: the verbs' library functions on the plan's folders.

A stage's `status` says how: "resume" continues a train run from its checkpoint, "redo"
replaces what an unfinished or stale attempt left.
"""

from __future__ import annotations

import shutil

from ..utils.errors import WorkbenchError
from ..utils.fsio import atomic_write_json
from .config import CONDITIONS
from .plan import RunPlan, Stage


def execute(plan: RunPlan, stage: Stage) -> None:
    """Do one stage; KeyboardInterrupt when it was stopped (its finished work is kept)."""
    {"collect": _collect, "pretrain": _pretrain, "train": _train, "eval": _eval, "validate": _eval,
     "analyze": _analyze}[stage.kind](plan, stage)


def _collect(plan: RunPlan, stage: Stage) -> None:
    from ..record.collect import CollectConfig, collect_scripted
    from ..tasks.seeds import SPLITS
    if stage.subject == "probe":          # held-out demonstrations: the probe range, never trained on
        cfg = CollectConfig(task=plan.cfg.task, out=plan.layout.probe_data, episodes=plan.cfg.probe_episodes,
                            seed=SPLITS["probe"].start, image_size=plan.image_size, workers=plan.cfg.workers,
                            ray=plan.cfg.ray, cameras=False)       # the probes read the fingertips alone
    else:
        cfg = CollectConfig(task=plan.cfg.task, out=plan.layout.data, episodes=plan.episodes,
                            image_size=plan.image_size, workers=plan.cfg.workers, ray=plan.cfg.ray)
    collect_scripted(cfg)


def _pretrain(plan: RunPlan, stage: Stage) -> None:
    from ..learn.pretrain import pretrain
    method, seed = stage.subject, stage.seed
    weights = plan.cfg.image_weights if method in ("image", "image-pair") else None
    s = pretrain(plan.layout.data, method, plan.layout.pretrain(method, seed), preset=plan.cfg.preset,
                 seed=seed, image_weights=weights, progress=plan.cfg.progress,
                 overrides=plan.pretrain_overrides[method], overwrite=stage.status == "redo")
    if s["interrupted"]:
        raise KeyboardInterrupt


def _train(plan: RunPlan, stage: Stage) -> None:
    from ..learn.train import train
    condition, seed = stage.subject, stage.seed
    cond = CONDITIONS[condition]
    encoders = plan.layout.pretrain(cond.method, seed) if cond.method else None
    train(plan.layout.data, plan.layout.policy(condition, seed), encoders, obs=cond.obs,
          preset=plan.cfg.preset, seed=seed, epochs=plan.cfg.epochs, resume=stage.status == "resume",
          overwrite=stage.status == "redo", progress=plan.cfg.progress,
          overrides=None if plan.cfg.random_shift is None else {"random_shift": plan.cfg.random_shift})


def _eval(plan: RunPlan, stage: Stage) -> None:
    """Test-range rollouts, recorded (kind "eval"), or validation-range ones ("validate")."""
    from .evaluate import EvalConfig, evaluate
    policy = plan.layout.policy(stage.subject, stage.seed)
    validation = stage.kind == "validate"
    if validation:
        out, rollouts, trials = plan.layout.validation(stage.subject, stage.seed), None, plan.cfg.validation_trials
        shutil.rmtree(out, ignore_errors=True)
    else:
        out, rollouts, trials = policy, plan.layout.rollouts(stage.subject, stage.seed), plan.cfg.trials
        (policy / "eval.json").unlink(missing_ok=True)       # a cut-short evaluation leaves neither behind
        if rollouts.exists():
            shutil.rmtree(rollouts)
    evaluate(EvalConfig(policy=policy, task=plan.cfg.task, trials=trials, split="validation" if validation else "test",
                        workers=plan.cfg.workers, record=rollouts, out=out, max_steps=plan.cfg.max_steps,
                        ray=plan.cfg.ray),
             progress=plan.cfg.progress)


def _analyze(plan: RunPlan, stage: Stage) -> None:
    from ..learn.probes import analyze
    method, seed = stage.subject, stage.seed
    holdout = plan.layout.holdout(method, seed, plan.cfg.ordered)
    inputs = plan.analyze_inputs(method, seed)
    spec = inputs["holdout"]
    # The holdout probe's refit is cross-validated by rollout: it needs two that reached contact.
    use = holdout if spec["in_contact"] >= 2 else None
    try:
        result = analyze(plan.layout.pretrain(method, seed), plan.layout.probe_data, use)
    except WorkbenchError as e:     # the probes need what some data lacks; the success tables do not
        plan.notes.append(f"analyze {method} s{seed} not possible: {e}")
        return
    if use is None:
        result["notes"].append(f"holdout probe skipped: {spec['in_contact']} of the {spec['episodes']} rollouts "
                               f"in {holdout} reached contact (it needs 2)")
    result["pipeline"] = inputs
    path = plan.layout.analyze(method, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, result)
