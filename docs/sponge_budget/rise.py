"""How high the held-then-failed rollouts raised their grasp object (docs/sponge_budget/README.md).

    python docs/sponge_budget/rise.py RECORDED_DATASET EVAL_JSON [RECORDED_DATASET EVAL_JSON ...]

RECORDED_DATASET is an `eval --record` folder (or a run's `rollouts/<policy>`), EVAL_JSON the
eval.json of the same rollouts. A failure counts as held where its `held_s` is at least results.py's
0.5 s; its rise is the grasp object's highest point over the episode minus its start, from the
recorded true poses. The grasp object is the recorded task's `Task.grasp_object`; each failure's
line also gives how far every other object had moved from its start at that highest point (on
OpenLid, the container, whose tolerance the task checks).
"""

import sys
from functools import cache

from workbench.utils.cliargs import exit_code
from workbench.utils.errors import WorkbenchError
from workbench.utils.fsio import NUMBER, read_json


def held_failures(pairs) -> list[tuple[float, str]]:
    """(rise [cm], how far the other objects had moved then) of every held failure, lowest first."""
    grasp_object = cache(lambda task: load_task(task).grasp_object)
    schema = {**EVAL_FIELDS, "per_trial": [{"seed": int, "success": bool, "held_s": NUMBER}]}   # + held_s
    held = []
    for rec, evf in pairs:
        trials = {t["seed"]: t for t in read_json(evf, schema)["per_trial"]}
        for ep in load_dataset(rec, images=False, announce=False).episodes:
            if ep.record["seed"] not in trials:
                raise WorkbenchError(f"{evf}: no trial of seed {ep.record['seed']}, which {rec} holds "
                                     "(expected the eval.json of the same rollouts)")
            t = trials[ep.record["seed"]]
            if t["success"] or t["held_s"] < HELD_S:
                continue
            poses = np.asarray(ep.objects)[:, :, :3]
            index = {name: int(np.argmin(np.linalg.norm(poses[0] - o["position"], axis=1)))
                     for name, o in ep.record["objects"].items()}
            z = poses[:, index.pop(grasp_object(ep.record["task"])), 2]
            top = int(np.argmax(z))
            moved = ", ".join(f"{name} {100 * np.linalg.norm(poses[top, i] - poses[0, i]):.1f}"
                              for name, i in index.items())
            held.append((100 * (z[top] - z[0]), moved or "no other object"))
    return sorted(held)


def report(pairs) -> None:
    held = held_failures(pairs)
    r = np.array([rise for rise, _ in held])
    print(f"{len(r)} held failures; rise [cm]: median {np.median(r):.1f}, below 3 cm {int((r < 3).sum())}, "
          f"below 10 cm {int((r < 10).sum())}; each: {' '.join(f'{x:.1f}' for x in r)}")
    for rise, moved in held:
        print(f"  rise {rise:.1f}; moved [cm]: {moved}")


if not sys.argv[1:] or len(sys.argv[1:]) % 2:
    sys.exit("usage: rise.py RECORDED_DATASET EVAL_JSON [RECORDED_DATASET EVAL_JSON ...]")
try:                                    # a missing or damaged path, or Ctrl-C: the verbs' one stderr line and exit code
    # imported inside the handler (they take a second or two: torch, pybullet), as the verbs import theirs
    import numpy as np

    from workbench.data.dataset import load_dataset
    from workbench.experiment.evaluate import EVAL_FIELDS, HELD_S
    from workbench.tasks import load_task
    report(zip(sys.argv[1::2], sys.argv[2::2]))
except (WorkbenchError, OSError, KeyboardInterrupt) as e:
    sys.exit(exit_code("rise.py", e))
