"""The diffusion policy, `workbench train`, the policy as a device and `workbench eval`."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from workbench.cli import main
from workbench.learn.policy import (PRESETS, DecoderBlock, DiffusionPolicy, PolicyShapes, ddim_sample, ddim_walk,
                                    schedulers)
from workbench.learn.train import PolicyData, load_policy, train
from workbench.utils.errors import WorkbenchError

# A policy small enough to train in seconds on three 16 px episodes.
TINY = {"image_size": 16, "hidden": 32, "heads": 2, "ff": 64, "layers": 1, "warmup_steps": 5, "batch": 128,
        "noise_per_obs": 2, "random_shift": 1}


def test_decoder_blocks_start_as_the_identity():
    block = DecoderBlock(PRESETS["quick"])
    x, c = torch.randn(2, 16, 128), torch.randn(2, 128)
    assert torch.equal(block(x, c), x)


def test_ddim_samples_start_at_the_noisiest_training_step():
    ddpm, ddim = schedulers(PRESETS["paper"])
    assert ddpm.config.num_train_timesteps == 100 and ddpm.config.beta_schedule == "squaredcos_cap_v2"
    assert ddim.timesteps.tolist()[0] == 99 and len(ddim.timesteps) == 8


def test_ddim_walk_lands_on_every_timestep_of_its_list():
    """Each update steps to the next timestep in the list (the last to the clean sample), and with
    the true noise the walk stays on the forward process's line, so it returns x0 exactly."""
    _, ddim = schedulers(PRESETS["quick"])
    walk = ddim_walk(ddim)
    ts = [t for t, _, _ in walk]
    assert ts == [99, 87, 74, 61, 49, 37, 24, 11]
    alphas = ddim.alphas_cumprod
    for (t, a_t, a_next), t_next in zip(walk, ts[1:] + [None]):
        assert a_t == pytest.approx(float(alphas[t]))
        assert a_next == (1.0 if t_next is None else pytest.approx(float(alphas[t_next])))
    x0 = torch.linspace(-0.9, 0.9, 16 * 7, dtype=torch.float64).reshape(1, 16, 7)
    eps = torch.randn(1, 16, 7, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    a99 = float(alphas[99])
    x = a99 ** 0.5 * x0 + (1 - a99) ** 0.5 * eps
    seen = []
    out = ddim_sample(lambda x, t: (seen.append(t), eps)[1], x, ddim)
    assert seen == ts and torch.allclose(out, x0, atol=1e-9)
    y = x.clone()                 # diffusers' own step, back by 100 // 8 = 12, lands beside 74, 61, 24, 11
    for t in ddim.timesteps:
        y = ddim.step(eps, t, y).prev_sample
    assert (y - x0).abs().max() > 0.1


def test_actions_normalise_to_the_unit_interval_and_back():
    model = DiffusionPolicy(PRESETS["quick"], PolicyShapes(8, 7))
    model.action_low.copy_(torch.arange(7.0))
    model.action_high.copy_(torch.arange(7.0) * 2 + 1)
    a = model.action_low + torch.rand(5, 16, 7) * (model.action_high - model.action_low)
    n = model.normalize_actions(a)
    assert n.min() >= -1 and n.max() <= 1
    assert torch.allclose(model.unnormalize_actions(n), a, atol=1e-5)


def test_action_chunks_repeat_the_last_action_past_the_end(tiny_dataset):
    from workbench.data.dataset import load_dataset
    ds = load_dataset(tiny_dataset, image_size=16)
    cfg = PRESETS["quick"]
    data = PolicyData.build(ds, cfg, None)
    first = ds.episodes[0]
    last = first.length - 1
    assert data.chunks[0].tolist() == list(range(16))
    assert data.chunks[last].tolist() == [last] * 16
    assert data.chunks[first.length].tolist() == [first.length + k for k in range(16)]   # 2nd episode's own


def test_train_writes_a_complete_run(tiny_policy, tiny_dataset):
    files = {p.name for p in tiny_policy.iterdir()}
    assert {"policy.safetensors", "policy_ema.safetensors", "train_state.pt", "config.json", "curve.json",
            "curve.png"} <= files
    meta = json.loads((tiny_policy / "config.json").read_text())
    assert meta["task"] == "pick_cup" and meta["epochs_done"] == 2 and meta["complete"]
    assert [e["seed"] for e in meta["episodes"]] == [0, 1, 2]
    assert meta["data"] == str(tiny_dataset.resolve())
    assert meta["sensors"]["history"] == 50 and meta["sensors"]["channels"] == {"tactile": 3, "proximity": 6}
    assert meta["sensors"]["encoders"]["run"] is None
    assert meta["policy"]["horizon"] == 16 and meta["policy"]["inference_steps"] == 8
    assert meta["render"] == {"image_size": 16, "image_format": "jpeg"}
    assert set(meta["normalizers"]) >= {"action_low", "action_high", "state_mean", "tactile_mean", "proximity_std"}
    raw, ema = load_file(str(tiny_policy / "policy.safetensors")), load_file(str(tiny_policy / "policy_ema.safetensors"))
    assert raw.keys() == ema.keys()
    assert any(not torch.equal(raw[k], ema[k]) for k in raw)          # EMA weights differ from the raw ones
    curve = json.loads((tiny_policy / "curve.json").read_text())
    assert len(curve["epochs"]) == 2 and all(np.isfinite(c["loss"]) for c in curve["steps"])


def test_a_resumed_run_ends_where_an_uninterrupted_one_does(tiny_dataset, tmp_path):
    def run(out, **kw):
        return train(tiny_dataset, out, None, obs="vision", preset="quick", seed=3, epochs=2, progress=False,
                     overrides=TINY, **kw)

    run(tmp_path / "whole")

    def stop(epoch):
        if epoch == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "cut", on_epoch_end=stop)
    assert json.loads((tmp_path / "cut" / "config.json").read_text())["epochs_done"] == 1
    run(tmp_path / "cut", resume=True)
    for name in ("policy.safetensors", "policy_ema.safetensors"):
        a, b = load_file(str(tmp_path / "whole" / name)), load_file(str(tmp_path / "cut" / name))
        assert all(torch.equal(a[k], b[k]) for k in a), name


def test_policy_device_input_matches_training_input(tiny_policy, tiny_dataset):
    """Replaying a recorded episode's observations, the device builds the q_t, sensor histories
    and images that training built for the same steps (zero point, codec and resize included)."""
    from workbench.data.dataset import load_dataset
    from workbench.devices.policy import PolicyDevice
    from workbench.record.collect import make_world
    from workbench.record.episode import EpisodeLoop
    from workbench.tasks import load_task

    policy = load_policy(tiny_policy)
    ds = load_dataset(tiny_dataset, image_size=16)
    ep = ds.episodes[0]
    cfg = policy.config
    from workbench.learn.train import sensor_input
    data = PolicyData.build(ds, cfg, sensor_input(None, cfg.sensor_preset, 0))
    world = make_world(16)
    try:
        loop = EpisodeLoop(world, load_task("pick_cup"), ep.record["seed"])   # the expert re-records seed 0
        device = PolicyDevice(policy, seed=0)
        for t in range(40):
            obs, _ = loop.step()
            device._remember(obs)
            x = device._model_input(obs)
            assert np.allclose(x["state"][0].numpy(), data.state[t], atol=1e-6)
            assert np.allclose(x["joints"][0].numpy(), data.joints[t], atol=1e-6)   # relative actions' reference
            if t >= 3:                   # from the 10th sample on, the zero point is the dataset's
                for m in ("tactile", "proximity"):
                    assert np.allclose(x[m][0].numpy(), data.sensors[m][t], atol=1e-4), (m, t)
            for cam in cfg.cameras:
                assert np.abs(x["images"][cam][0].numpy().astype(int) - ep.images[cam][t].astype(int)).max() <= 1
    finally:
        world.close()


def test_policy_images_at_96_px_resized_to_64_match_the_training_arrays(tiny_policy, tmp_path):
    """The reported runs record 96 px and train at 64 px: live frames go through the dataset's
    codec and the same bilinear resize as the training arrays (a nearest-neighbour resize, say,
    would differ by far more than the 1-count tolerance)."""
    import dataclasses

    from PIL import Image

    from workbench.data.dataset import load_dataset
    from workbench.devices.policy import PolicyDevice
    from workbench.record.collect import CollectConfig, collect_scripted, make_world
    from workbench.record.episode import EpisodeLoop
    from workbench.tasks import load_task

    collect_scripted(CollectConfig(task="pick_cup", out=tmp_path / "d96", episodes=1, image_size=96))
    (ep,) = load_dataset(tmp_path / "d96", image_size=64).episodes
    policy = load_policy(tiny_policy)
    policy.model.cfg = dataclasses.replace(policy.model.cfg, image_size=64)
    world = make_world(96)
    try:
        loop = EpisodeLoop(world, load_task("pick_cup"), ep.record["seed"])
        device = PolicyDevice(policy, seed=0)
        for t in range(25):
            obs, _ = loop.step()
            device._remember(obs)
            x = device._model_input(obs)
            for cam in policy.config.cameras:
                live = x["images"][cam][0].numpy()
                assert obs.images[cam].shape == (96, 96, 3) and live.shape == (64, 64, 3)
                assert np.abs(live.astype(int) - ep.images[cam][t].astype(int)).max() <= 1, (cam, t)
        nearest = np.asarray(Image.fromarray(obs.images["hand"]).resize((64, 64), Image.NEAREST))
        assert np.abs(nearest.astype(int) - ep.images["hand"][24].astype(int)).max() > 10
    finally:
        world.close()


def test_relative_actions_are_offsets_from_the_measured_joints_and_targets_stay_in_limits(tiny_policy):
    """A relative policy's chunk is its denoised offsets plus the measured arm joints at t; the
    device clips targets that land past a joint limit, as a robot driver would."""
    from types import SimpleNamespace

    from workbench.devices.policy import PolicyDevice

    policy = load_policy(tiny_policy)
    model = policy.model
    assert model.cfg.relative_actions
    obs = {"joints": torch.tensor([[0.1, -1.0, 1.5, -0.5, 0.2, 3.0, 0.0, 0.0]])}
    ref = model.action_reference(obs)
    assert ref.shape == (1, 1, 7) and torch.equal(ref[0, 0, :6], obs["joints"][0, :6]) and ref[0, 0, 6] == 0
    limits = SimpleNamespace(lower=np.full(6, -3.1416), upper=np.full(6, 3.1416))
    device = PolicyDevice(policy, seed=0, limits=limits)
    device.queue.append(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.2, 0.05], np.float32))
    device._remember = lambda obs: None
    command = device.get_action(None)
    assert command.joints[5] == 3.1416 and command.gripper == pytest.approx(0.05)


def test_eval_reports_every_trial_and_workers_match_serial(tiny_policy, tmp_path, capsys):
    args = ["eval", "--policy", str(tiny_policy), "--task", "pick_cup", "--trials", "2", "--max-steps", "40"]
    assert main(args + ["--out", str(tmp_path / "serial"), "--record", str(tmp_path / "rollouts")]) == 0
    assert main(args + ["--out", str(tmp_path / "parallel"), "--workers", "2"]) == 0
    serial = json.loads((tmp_path / "serial" / "eval.json").read_text())
    parallel = json.loads((tmp_path / "parallel" / "eval.json").read_text())
    assert serial["task"] == "pick_cup" and serial["trials"] == 2 and serial["successes"] == 0
    assert serial["success_rate"] == 0.0
    keys = ("seed", "success", "steps", "contact_onset", "time_to_success_s", "inference_ms_median", "inference_ms_p95")
    assert all(k in t for t in serial["per_trial"] for k in keys)
    assert [t["seed"] for t in serial["per_trial"]] == [1000, 1001]           # past the training seeds 0..2
    assert all(t["steps"] == 40 and t["predictions"] == 5 for t in serial["per_trial"])
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith(("inference", "wall"))}   # noqa: E731
                          for r in rows]                                     # timings differ, nothing else
    assert strip(serial["per_trial"]) == strip(parallel["per_trial"])
    # the recorded rollouts are episode bags by the same contract, device "policy"
    from workbench.data.dataset import load_dataset
    rec = load_dataset(tmp_path / "rollouts", images=False)
    assert [e.record["device"] for e in rec.episodes] == ["policy", "policy"]
    assert [e.record["seed"] for e in rec.episodes] == [1000, 1001] and all(e.length == 40 for e in rec.episodes)
    # their camera topics hold the frames the policy saw, one per prediction (what it read, rendered once)
    from rosbags.rosbag2 import Reader

    from workbench.data.bag import CAMERA_TOPICS
    with Reader(rec.episodes[0].path) as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
    assert {counts[t] for t in CAMERA_TOPICS.values()} == {5} and counts["/action"] == 40
    assert "0/2 successful" in capsys.readouterr().out


def test_eval_seeds_must_be_disjoint_from_the_training_seeds(tiny_policy, tmp_path, capsys):
    assert main(["eval", "--policy", str(tiny_policy), "--task", "pick_cup", "--trials", "3", "--seed", "1",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "overlap the training data's seeds (1, 2)" in err and "at least 3" in err
    assert not (tmp_path / "eval.json").exists()


def test_train_and_eval_bad_input(tiny_policy, tiny_dataset, tmp_path, capsys):
    from workbench.learn.pretrain import pretrain
    enc = tmp_path / "enc"
    pretrain(tiny_dataset, "none", enc, progress=False)
    capsys.readouterr()
    cases = [
        (["eval", "--policy", str(enc), "--task", "pick_cup", "--trials", "1"], "holds a pretrain run (expected"),
        (["eval", "--policy", str(tmp_path / "nothing"), "--task", "pick_cup", "--trials", "1"], "no such folder"),
        (["eval", "--policy", str(tiny_policy), "--task", "pick_sponge", "--trials", "1"],
         "trained on pick_cup data"),
        (["eval", "--policy", str(tiny_policy), "--task", "pick_cup", "--trials", "0"], "--trials"),
        (["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "p"), "--obs", "vision", "--encoders",
          str(enc)], "--obs vision takes no --encoders"),
        (["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "p"), "--obs", "vision+oracle",
          "--no-encoders"], "--no-encoders applies to --obs vision+sensors; --obs vision+oracle has no fingertip"),
        (["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "p"), "--seed", "-1", "--no-encoders"],
         "--seed"),
        (["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "p")], "needs --encoders RUN"),
        (["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "p"), "--no-encoders", "--random-shift",
          "33"], "--random-shift: expected an integer in 0..32"),
        (["train", "--data", str(tiny_dataset), "--out", str(tiny_policy), "--no-encoders", "--resume",
          "--random-shift", "0"], "--random-shift applies to a new run"),
        (["train", "--data", str(tiny_dataset), "--out", str(tiny_policy), "--no-encoders"], "already holds a train run (complete); pass --overwrite"),
        (["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "p"), "--encoders", str(tiny_policy)],
         "holds a train run (expected the folder of a `workbench pretrain` run)"),
    ]
    for argv, expected in cases:
        try:
            rc = main(argv)
        except SystemExit as e:          # refused by the parser
            rc = e.code
        assert rc == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and expected in err, (argv, err)
    assert not (tmp_path / "p").exists()
    # an incomplete policy folder: its config without weights
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "config.json").write_text((tiny_policy / "config.json").read_text())
    with pytest.raises(WorkbenchError, match="no policy_ema.safetensors"):
        load_policy(broken)


def test_random_shift_flag_overrides_the_presets_augmentation(tiny_dataset, tmp_path, monkeypatch):
    import workbench.learn.train as learn_train
    seen = []

    class Called(Exception):
        pass

    def stub(*args, **kw):
        seen.append(kw["overrides"])
        raise Called

    monkeypatch.setattr(learn_train, "train", stub)          # the verb imports it when it runs
    for extra, expected in (([], None), (["--random-shift", "0"], {"random_shift": 0})):
        with pytest.raises(Called):
            main(["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "p"), "--no-encoders", *extra])
        assert seen.pop() == expected
    assert PRESETS["quick"].random_shift == 4 and PRESETS["paper"].random_shift == 0


def test_encoder_channels_must_match_the_dataset(tiny_dataset, tmp_path):
    from workbench.learn.pretrain import pretrain
    enc = tmp_path / "enc"
    pretrain(tiny_dataset, "none", enc, progress=False)
    meta = json.loads((enc / "config.json").read_text())
    meta["channels"]["proximity"] = 5
    (enc / "config.json").write_text(json.dumps(meta))
    with pytest.raises(WorkbenchError, match="5 proximity channels.*6"):
        train(tiny_dataset, tmp_path / "p", enc, progress=False, overrides=TINY, epochs=1)


def test_encoder_layer_is_pytorchs_layer_bit_for_bit():
    """EncoderLayer loads nn.TransformerEncoderLayer's weights and computes what it computes
    without dropout: the same outputs and input gradients bit for bit; the weight gradients to
    float32 rounding (a matrix product summed in another order)."""
    import torch
    from torch import nn

    from workbench.learn.encoders import EncoderLayer

    torch.manual_seed(0)
    ref = nn.TransformerEncoderLayer(32, 4, 64, 0.0, activation="gelu", batch_first=True, norm_first=True)
    ours = EncoderLayer(32, 4, 64, 0.0)
    assert list(ours.state_dict()) == list(ref.state_dict())
    ours.load_state_dict(ref.state_dict())
    x1 = torch.randn(3, 10, 32, requires_grad=True)
    x2 = x1.detach().clone().requires_grad_(True)
    y1, y2 = ref(x1), ours(x2)
    assert torch.equal(y1, y2)
    y1.square().sum().backward()
    y2.square().sum().backward()
    assert torch.equal(x1.grad, x2.grad)
    for (name, p), q in zip(ref.named_parameters(), ours.parameters()):
        assert torch.allclose(p.grad, q.grad, rtol=1e-5, atol=1e-6), name


def test_random_shift_is_an_edge_replicated_crop_per_image():
    """The batched gather against the definition: pad by replicating the edge, crop at each
    image's own offset (drawn from the generator as before)."""
    import torch
    from torch import nn

    from workbench.learn.policy import random_shift

    images = torch.randint(0, 255, (6, 9, 9, 3), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    pad, gen = 2, torch.Generator().manual_seed(4)
    offsets = torch.randint(0, 2 * pad + 1, (6, 2), generator=gen)
    padded = nn.functional.pad(images.permute(0, 3, 1, 2).float(), (pad,) * 4, mode="replicate")
    expected = torch.stack([padded[i, :, dy:dy + 9, dx:dx + 9] for i, (dy, dx) in enumerate(offsets.tolist())])
    got = random_shift(images, pad, torch.Generator().manual_seed(4))
    assert got.dtype == torch.uint8 and torch.equal(got, expected.permute(0, 2, 3, 1).to(torch.uint8))
    assert random_shift(images, 0, gen) is images
