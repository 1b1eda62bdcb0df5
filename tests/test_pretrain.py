"""PROPRA pretraining, the baselines and the probes."""

import json

import numpy as np
import pytest
import torch

from workbench.cli import main
from workbench.learn.contrastive import BatchSampler, Objective, info_nce, propra_weights
from workbench.learn.encoders import ResNet18GN, SensorEncoder, SensorEncoderConfig
from workbench.learn.pretrain import load_encoders, pretrain
from workbench.learn.probes import Ridge, cv_r2, r2
from workbench.learn.samples import anchor_vector, split_episodes
from workbench.utils.errors import WorkbenchError

TINY = {"epochs": 2, "batch": 32, "d_model": 16, "layers": 1, "heads": 2, "ff": 32,
        "embed": 32, "image_size": 16, "val_fraction": 0.34}


def test_info_nce_matches_a_brute_force_reference():
    torch.manual_seed(0)
    a = torch.nn.functional.normalize(torch.randn(7, 5), dim=1)
    b = torch.nn.functional.normalize(torch.randn(7, 5), dim=1)
    tau = torch.tensor(0.07)
    total = 0.0
    for i in range(7):
        sims_ab = [float(a[i] @ b[j]) / 0.07 for j in range(7)]
        sims_ba = [float(a[j] @ b[i]) / 0.07 for j in range(7)]
        total += -(sims_ab[i] - np.log(np.sum(np.exp(sims_ab)))) - (sims_ba[i] - np.log(np.sum(np.exp(sims_ba))))
    assert float(info_nce(a, b, tau)) == pytest.approx(total / 14, rel=1e-5)
    # Perfectly aligned, well separated pairs give a loss near zero; random ones near log(B).
    eye = torch.eye(7)
    assert float(info_nce(eye, eye, tau)) < 1e-3


def test_temperature_is_learned():
    obj = Objective(0.07)
    assert float(obj.tau.detach()) == pytest.approx(0.07)
    opt = torch.optim.SGD(obj.parameters(), lr=0.1)
    a, b = torch.randn(16, 8), torch.randn(16, 8)
    loss, _ = obj(a, {"tactile": b, "proximity": b.clone()})
    loss.backward()
    assert obj.log_tau.grad is not None and obj.log_tau.grad.abs() > 0
    opt.step()
    assert float(obj.tau.detach()) != pytest.approx(0.07)


def _encoders():
    torch.manual_seed(1)
    cfg = lambda c: SensorEncoderConfig(c, 16, 1, 2, 32, 0.0, 16)   # noqa: E731
    return SensorEncoder(cfg(3)), SensorEncoder(cfg(6))


def test_no_gradient_crosses_modalities_without_the_direct_term():
    tac_enc, prox_enc = _encoders()
    x_t, x_p, anchor = torch.randn(8, 10, 3), torch.randn(8, 10, 6), torch.randn(8, 16)

    def prox_grads(pair_weight, only_prox_term=False):
        prox_enc.zero_grad()
        tac_enc.zero_grad()
        obj = Objective(0.07, pair_weight)
        sensors = {"proximity": prox_enc(x_p)} if only_prox_term else {"tactile": tac_enc(x_t), "proximity": prox_enc(x_p)}
        loss, _ = obj(anchor, sensors)
        (loss * (1.0 if only_prox_term else 2.0)).backward()     # mean over 2 terms vs 1 term
        return [p.grad.clone() for p in prox_enc.parameters()], [p.grad for p in tac_enc.parameters()]

    g0, _ = prox_grads(0.0)
    g_alone, tac_untouched = prox_grads(0.0, only_prox_term=True)
    assert all(t is None or t.abs().max() == 0 for t in tac_untouched)
    assert all(torch.allclose(a, b, atol=1e-6) for a, b in zip(g0, g_alone))   # cw = 0: own term only
    g1, _ = prox_grads(1.0)
    assert not all(torch.allclose(a, b, atol=1e-6) for a, b in zip(g1, g_alone))  # cw = 1: the pair term


def test_propra_weights_match_hand_computed_ones():
    """Two episodes of 10 samples. Episode 0: mean proximity 10 and 20 at samples 3 and 4 (0
    elsewhere), tactile amplitude 9 at samples 8 and 9; episode 1 reads rest throughout.
    Over the 20 samples the 80th percentile of proximity is 0 (numpy's linear interpolation
    between the 16th and 17th smallest, both 0), so 3 and 4 are near; the 75th percentile of
    the amplitude is 0, so 8 and 9 are above it and the amplitude crosses it at 8 (rising) and,
    from 9 to 10, only across the episode boundary, which does not count."""
    episode = np.repeat([0, 1], 10)
    prox = np.full((20, 6), 200.0)
    prox[3], prox[4] = 210.0, 220.0
    prox -= 200.0
    rest = np.full((20, 3), 300.0)
    tac = rest.copy()
    tac[8:10, 1] = 309.0
    w = propra_weights(tac, rest, prox, episode, factor=4.0)
    expected = [1, 1, 1, 4, 4, 1, 1, 1, 4, 1] + [1] * 10
    np.testing.assert_array_equal(w, expected)
    low = propra_weights(tac, rest, -prox, episode, proximity_near_is_low=True)
    np.testing.assert_array_equal(low, expected)                  # the paper's polarity: near reads low


def test_sampler_draws_weighted_batches_with_a_quarter_hard_negatives():
    rng = np.random.default_rng(0)
    episode = np.repeat(np.arange(8), 50)
    step = np.tile(np.arange(0, 250, 5), 8)
    weights = np.where(step > 200, 4.0, 1.0)
    sampler = BatchSampler(episode, step, 64, rng, weights, hard_fraction=0.25, window=10)
    hi = 0
    for _ in range(200):
        idx = sampler.sample()
        assert len(idx) == 64 and len(set(idx.tolist())) == 64
        base, hard = idx[:48], idx[48:]
        for j in hard:       # each hard negative: another episode, within 10 steps of a batch member
            others = idx[(episode[idx] != episode[j])]
            assert np.min(np.abs(step[others] - step[j])) <= 10
        hi += np.mean(step[base] > 200)
    expected = (9 * 4) / (9 * 4 + 41)              # per episode: 9 samples at weight 4, 41 at weight 1
    assert hi / 200 == pytest.approx(expected, abs=0.05)


def test_anchor_pads_with_the_last_action():
    state = np.zeros((12, 8))
    action = np.arange(12)[:, None] * np.ones((1, 7))
    h = anchor_vector(state, action, t=5, horizon=3, action_stride=5)
    assert h.shape == (11 + 21,) and h[11] == 5 and h[18] == 10 and h[25] == 11
    np.testing.assert_array_equal(h[3:9], [1, 0, 0, 0, 1, 0])      # no rotation: the identity's two columns


def test_the_relative_anchor_says_the_motion_not_the_placement():
    rng = np.random.default_rng(0)
    state, action = rng.normal(size=(40, 8)), rng.normal(size=(40, 7)).astype(np.float32)
    shifted = action.copy()
    shifted[:, :6] += rng.normal(size=6).astype(np.float32)      # the same motion from another placement
    absolute = anchor_vector(state, action, 7, horizon=4, action_stride=5)
    h = anchor_vector(state, action, 7, horizon=4, action_stride=5, anchor="relative")
    np.testing.assert_array_equal(h[:11], 0)                       # q_t withheld
    chunk = h[11:].reshape(4, 7)
    np.testing.assert_allclose(chunk[:, :6], action[[7, 12, 17, 22], :6] - action[7, :6], atol=1e-6)
    np.testing.assert_array_equal(chunk[:, 6], action[[7, 12, 17, 22], 6])     # the gripper's commands as they are
    other = anchor_vector(rng.normal(size=(40, 8)), shifted, 7, horizon=4, action_stride=5, anchor="relative")
    np.testing.assert_allclose(other, h, atol=1e-5)
    assert not np.allclose(anchor_vector(state, shifted, 7, 4, 5), absolute)
    assert h.shape == absolute.shape                                # the encoder's shape is the paper's


def test_zero_point_removes_the_per_episode_resting_offset(tiny_dataset):
    from workbench.data.dataset import load_dataset
    from workbench.learn.samples import sensor_histories
    eps = load_dataset(tiny_dataset, images=False).episodes
    for m in ("tactile", "proximity"):
        raw = [sensor_histories(ep, m, 50, relative=False)[:30].mean((0, 1)) for ep in eps]
        rel = [sensor_histories(ep, m, 50)[:30] for ep in eps]
        assert max(np.abs(raw[0] - raw[1]).max(), np.abs(raw[0] - raw[2]).max()) > 3    # offsets differ...
        assert all(np.abs(r.mean((0, 1))).max() < 4 for r in rel)      # ...and are gone (10-sample mean of noise)


def test_split_needs_two_episodes():
    train, val = split_episodes(50, 0.04, 0)
    assert len(val) == 2 and len(train) == 48 and not set(train) & set(val)
    with pytest.raises(WorkbenchError, match="1 episode\\(s\\) are too few"):
        split_episodes(1, 0.04, 0)


def test_ridge_and_r2():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 3))
    y = x @ np.array([1.0, -2.0, 0.5]) + 0.01 * rng.normal(size=200)
    assert r2(y, Ridge().fit(x, y).predict(x)) > 0.99
    groups = np.repeat(np.arange(10), 20)
    assert cv_r2(x, y, groups) > 0.99
    assert cv_r2(rng.normal(size=(200, 3)), y, groups) < 0.1
    # Many nearly constant, uninformative dimensions (an embedding of resting noise) must not be
    # blown up into a wild out-of-fold fit: R² stays near zero.
    flat = 1e-4 * rng.normal(size=(200, 150))
    assert -0.1 < cv_r2(flat, y, groups) < 0.1


def test_resnet_loads_torchvision_style_weights(tmp_path):
    from safetensors.torch import save_file
    src = ResNet18GN()
    state = {k: v.clone() + 1.0 for k, v in src.state_dict().items()}
    state["bn1.running_mean"] = torch.zeros(64)                    # BatchNorm extras are ignored
    save_file(state, str(tmp_path / "r18.safetensors"))
    dst = ResNet18GN()
    assert dst.load_pretrained(tmp_path / "r18.safetensors") == len(src.state_dict())
    assert torch.equal(dst.conv1.weight, state["conv1.weight"])
    save_file({"fc.weight": torch.zeros(3)}, str(tmp_path / "bad.safetensors"))
    with pytest.raises(WorkbenchError, match="only 0 of"):
        ResNet18GN().load_pretrained(tmp_path / "bad.safetensors")


@pytest.mark.parametrize("method", ["propra", "image-pair"])
def test_tiny_pretrain_and_analyze_end_to_end(tiny_dataset, tmp_path, method, capsys):
    summary = pretrain(tiny_dataset, method, tmp_path / "run", preset="quick", seed=0, progress=False,
                       overrides=TINY)
    assert summary["epochs"] == TINY["epochs"]
    assert np.isfinite(summary["best_val_loss"]) and summary["load_share"] < 0.5
    for name in ("encoders.safetensors", "config.json", "normalizer.json", "curve.json", "curve.png"):
        assert (tmp_path / "run" / name).is_file()
    meta = json.loads((tmp_path / "run" / "config.json").read_text())
    assert meta["method"] == method and len(meta["val_episodes"]) == 1 and meta["anchor_dim"] == 81
    enc = load_encoders(tmp_path / "run")
    assert enc.encode("proximity", np.full((4, 50, 6), 200.0, np.float32)).shape == (4, 32)
    out = tmp_path / "analysis.json"
    assert main(["analyze", "--encoders", str(tmp_path / "run"), "--data", str(tiny_dataset),
                 "--holdout", str(tiny_dataset), "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["holdout"]) >= {"r2_without_refit", "r2_refit"}
    assert set(result["ttc_r2"]) == {"proximity_embedding", "tactile_embedding", "raw_proximity", "untrained_encoder"}
    assert result["retrieval"]["queries"] > 0 and result["retrieval"]["episodes"] == meta["val_episodes"]
    assert "Table III" in capsys.readouterr().out


def test_a_relative_anchor_run_records_it_and_its_encoders_load(tiny_dataset, tmp_path):
    summary = pretrain(tiny_dataset, "propra", tmp_path / "rel", progress=False, overrides={**TINY, "anchor": "relative"})
    assert np.isfinite(summary["best_val_loss"])
    meta = json.loads((tmp_path / "rel" / "config.json").read_text())
    assert meta["config"]["anchor"] == "relative" and meta["anchor_dim"] == 81
    assert load_encoders(tmp_path / "rel").config.anchor == "relative"
    for method in ("image", "none"):
        with pytest.raises(WorkbenchError, match=f"--anchor relative applies to --method propra; the {method} method"):
            pretrain(tiny_dataset, method, tmp_path / method, overrides={"anchor": "relative"})
    with pytest.raises(WorkbenchError, match="anchor must be one of absolute, relative, got 'delta'"):
        pretrain(tiny_dataset, "propra", tmp_path / "bad", overrides={"anchor": "delta"})
    assert not any((tmp_path / d).exists() for d in ("image", "none", "bad"))


def test_none_saves_untrained_encoders_equal_to_the_untrained_reference(tiny_dataset, tmp_path):
    pretrain(tiny_dataset, "none", tmp_path / "none", progress=False, overrides=TINY)
    enc = load_encoders(tmp_path / "none")
    ref = enc.untrained()
    x = np.random.default_rng(0).normal(300, 50, (3, 50, 3)).astype(np.float32)
    np.testing.assert_allclose(enc.encode("tactile", x), ref.encode("tactile", x), atol=1e-6)


def test_pretrain_bad_input(tiny_dataset, tmp_path, capsys):
    with pytest.raises(WorkbenchError, match="--method 'clip' unknown; expected one of: propra, image, image-pair, none"):
        pretrain(tiny_dataset, "clip", tmp_path / "x")
    assert main(["pretrain", "--data", str(tiny_dataset), "--method", "clip", "--out", str(tmp_path / "x")]) == 2
    assert "invalid choice: 'clip'" in capsys.readouterr().err
    single = tmp_path / "single"
    single.mkdir()
    import shutil
    shutil.copytree(tiny_dataset / "episode_0000", single / "episode_0000")
    assert main(["pretrain", "--data", str(single), "--method", "propra", "--out", str(tmp_path / "y")]) == 2
    assert "1 episode(s) are too few for a train/validation split" in capsys.readouterr().err
    (tmp_path / "nothing").mkdir()
    assert main(["analyze", "--encoders", str(tmp_path / "nothing"), "--data", str(tiny_dataset),
                 "--out", str(tmp_path / "a.json")]) == 2
    assert "no config.json" in capsys.readouterr().err


def test_dataset_without_sensor_topics_or_with_wrong_channels(tmp_path, capsys):
    from test_data import _bag_without
    bag = _bag_without(tmp_path / "a", drop="/fingertip/proximity")
    assert main(["pretrain", "--data", str(bag.parent), "--method", "propra", "--out", str(tmp_path / "r")]) == 2
    assert "missing topic /fingertip/proximity" in capsys.readouterr().err
    bag = _bag_without(tmp_path / "b", channels=5)
    assert main(["pretrain", "--data", str(bag.parent), "--method", "propra", "--out", str(tmp_path / "r")]) == 2
    assert "proximity has 5 channels, expected 6" in capsys.readouterr().err
