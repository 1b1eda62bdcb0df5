"""Pretraining diagnostics on a `workbench run` folder (README § What PROPRA's pretraining adds
on the variants). Not part of the package: it patches some of its functions for one experiment.

    python docs/pretraining/diagnose.py MODE SEED RUN_DIR OUT_DIR

RUN_DIR holds `data/` (the demonstrations) and `probe_data/` (the 20 held-out ones). MODE:
  best       the `quick` preset as `workbench run` pretrains (checkpoint of the best validation loss)
  last       the same, keeping the last epoch's encoders instead
  log10      counts compressed as sign(x) log(1 + |x| / 10 AD) before the normaliser
  noq        the anchor without q_t (its 11 dimensions zero): the action chunk alone
  delta      the same, with the arm's targets as offsets from a_t's (the gripper's kept): the
             package's relative anchor, as `anchor=relative` (`workbench pretrain --anchor relative`)
  KEY=VALUE  one `PretrainConfig` field replaced, e.g. dropout=0.3, weight_decay=0.05 or
             val_fraction=0.2 (the best epoch chosen on 10 of 50 episodes instead of 2)
Prints the run's best epoch and the probes' TTC R² (proximity embedding, untrained encoder, raw).
"""

import json
import sys
import types
from pathlib import Path

import numpy as np

import workbench.learn.pretrain as P
import workbench.learn.probes as PR
import workbench.learn.samples as S
from workbench.data.state import STATE_DIM
from workbench.utils.errors import WorkbenchError

mode, seed, run_dir, out = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4])
pretrain, overrides = P.pretrain, {}
if mode == "last":                 # save after every epoch: the folder ends with the last one
    src, line = Path(P.__file__).read_text(), "if best is None or v < best:"
    assert line in src, f"{P.__file__} no longer has {line!r}"
    src = src.replace(line, "if True:")
    mod = types.ModuleType("workbench.learn._pretrain_last")
    mod.__package__, mod.__file__ = "workbench.learn", P.__file__
    sys.modules[mod.__name__] = mod
    exec(compile(src, P.__file__, "exec"), mod.__dict__)
    pretrain = mod.pretrain
elif mode.startswith("log"):       # both pretraining's samples and the probes read these histories
    scale, linear = float(mode[3:]), S.sensor_histories

    def compressed(ep, modality, history, relative=True):
        h = linear(ep, modality, history, relative)
        return np.sign(h) * np.log1p(np.abs(h) / scale)
    S.sensor_histories = P.sensor_histories = compressed
elif mode == "noq":               # samples.anchor_vector's h_t without q_t
    full = S.anchor_vector

    def anchor_vector(state, action, t, horizon, action_stride, anchor="absolute"):
        h = full(state, action, t, horizon, action_stride, anchor)
        h[:STATE_DIM] = 0.0
        return h
    S.anchor_vector = anchor_vector
elif mode == "delta":
    overrides = {"anchor": "relative"}
elif "=" in mode:
    key, value = mode.split("=", 1)
    if not hasattr(P.PRESETS["quick"], key):
        sys.exit(f"MODE {mode!r}: {key} is not a PretrainConfig field")
    overrides = {key: type(getattr(P.PRESETS["quick"], key))(value)}
elif mode != "best":
    sys.exit(f"MODE {mode!r}: expected best, last, log<scale>, noq, delta or KEY=VALUE")
try:
    summary = pretrain(run_dir / "data", "propra", out, preset="quick", seed=seed, progress=False, overwrite=True,
                       overrides=overrides)
    if summary["interrupted"]:
        sys.exit(f"interrupted: {out} holds the best epoch so far ({summary['best_epoch']}); not probed")
    probe = PR.analyze(out, run_dir / "probe_data")
except WorkbenchError as e:
    sys.exit(f"diagnose.py: {e}")
print(json.dumps({"mode": mode, "seed": seed, "best_epoch": summary["best_epoch"], "ttc_r2": probe["ttc_r2"]}))
