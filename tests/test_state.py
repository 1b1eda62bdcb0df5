"""q_t as the learners read it: the orientation as the continuous 6-D rotation."""

import json
import shutil

import numpy as np
import pytest

from workbench.data.state import STATE_DIM, state_features
from workbench.experiment.config import RunConfig
from workbench.experiment.plan import RunPlan
from workbench.learn import pretrain as pt
from workbench.sim.kinematics import matrix_to_rotvec, rotvec_to_matrix
from workbench.utils.errors import WorkbenchError


def _down(tilt: float) -> np.ndarray:
    """The TCP pointing down (a rotation of pi about x), tilted by `tilt` rad about y."""
    return rotvec_to_matrix(np.array([0.0, tilt, 0.0])) @ rotvec_to_matrix(np.array([np.pi, 0.0, 0.0]))


def test_a_small_tilt_near_pi_flips_the_rotation_vector_but_not_the_6d_state():
    rv = [matrix_to_rotvec(_down(t) @ rotvec_to_matrix(np.array([0.0, 0.0, 0.3]))) for t in (-0.001, 0.001)]
    assert np.linalg.norm(rv[0] - rv[1]) > 6.0                       # (3.11, 0.47, 0) -> (-3.11, -0.47, 0)
    q = np.array([np.r_[0.5, 0.0, 0.2, r, 0.07, 0.07] for r in rv])
    f = state_features(q)
    assert f.shape == (2, STATE_DIM) == (2, 11) and np.abs(f[0] - f[1]).max() < 0.005
    m = _down(0.001) @ rotvec_to_matrix(np.array([0.0, 0.0, 0.3]))
    np.testing.assert_allclose(f[1, 3:9], np.r_[m[:, 0], m[:, 1]], atol=1e-6)     # the matrix's first columns
    np.testing.assert_array_equal(f[:, :3], q[:, :3].astype(np.float32))
    np.testing.assert_array_equal(f[:, 9:], q[:, 6:].astype(np.float32))


def test_a_policy_trained_on_the_rotation_vector_is_refused(tiny_policy, tmp_path):
    from workbench.learn.train import load_policy
    run = tmp_path / "old"
    shutil.copytree(tiny_policy, run)
    meta = json.loads((run / "config.json").read_text())
    assert meta["shapes"]["state_dim"] == 11
    del meta["shapes"]["state"]
    meta["shapes"]["state_dim"] = 8
    (run / "config.json").write_text(json.dumps(meta))
    with pytest.raises(WorkbenchError, match=r"rotation vector \(state_dim 8\).*retrain it"):
        load_policy(run)


def test_every_pretraining_method_gets_the_same_budget_and_the_image_init_is_named(tmp_path):
    for preset in pt.PRESETS.values():
        assert not hasattr(preset, "image_epochs")
    cfg = RunConfig(task="pick_cup", out=tmp_path, conditions=("image", "propra"))
    assert cfg.label("image") == "Image anchor (random init)" and cfg.label("propra") == "PROPRA"
    assert RunConfig(task="pick_cup", out=tmp_path, image_weights=tmp_path / "w.pt").label(
        "image-pair") == "Image anchor + pair (ImageNet init)"
    rel = RunPlan(RunConfig(task="pick_cup", out=tmp_path / "rel", conditions=("image", "propra"), anchor="relative"))
    assert rel.cfg.label("propra") == "PROPRA (relative anchor)" and rel.settings["anchor"] == "relative"
    assert rel.pretrain_overrides == {"propra": {"anchor": "relative"}, "image": {}, "image-pair": {}, "none": {}}
