"""How high the held-then-failed rollouts raised their grasp object (docs/sponge_budget/README.md).

    python docs/sponge_budget/rise.py RECORDED_DATASET EVAL_JSON [RECORDED_DATASET EVAL_JSON ...]

RECORDED_DATASET is an `eval --record` folder, EVAL_JSON the eval.json of the same rollouts. A
failure counts as held where its `held_s` is at least results.py's 0.5 s; its rise is the grasp
object's highest point over the episode minus its start, from the recorded true poses. The grasp
object is the pose that starts where the episode's record puts "object".
"""

import json
import sys

import numpy as np

from workbench.data.dataset import load_dataset
from workbench.experiment.evaluate import HELD_S

if not sys.argv[1:] or len(sys.argv[1:]) % 2:
    sys.exit("usage: rise.py RECORDED_DATASET EVAL_JSON [RECORDED_DATASET EVAL_JSON ...]")
rises = []
for rec, evf in zip(sys.argv[1::2], sys.argv[2::2]):
    trials = {t["seed"]: t for t in json.loads(open(evf).read())["per_trial"]}
    for ep in load_dataset(rec, images=False, announce=False).episodes:
        t = trials[ep.record["seed"]]
        if t["success"] or t["held_s"] < HELD_S:
            continue
        poses = np.asarray(ep.objects)
        start = np.asarray(ep.record["objects"]["object"]["position"])
        z = poses[:, np.argmin(np.linalg.norm(poses[0, :, :3] - start, axis=1)), 2]
        rises.append(100 * (z.max() - z[0]))
r = np.sort(rises)
print(f"{len(r)} held failures; rise [cm]: median {np.median(r):.1f}, below 3 cm {int((r < 3).sum())}, "
      f"below 10 cm {int((r < 10).sum())}; each: {' '.join(f'{x:.1f}' for x in r)}")
