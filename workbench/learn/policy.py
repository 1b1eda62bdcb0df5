"""The diffusion policy (paper IV-C), DiT-style, in dependency order:
config -> image encoders -> observation tokenizer -> observation encoder -> noise network -> policy.

    cameras (1 token each) ─┐
    q_t (1 token)          ─┼─► self-attention encoder, layer i ─► mean ─► c_i ─┐
    tactile, proximity     ─┘    (L = 50 histories, sensor encoders g_m)        │ + time embedding
                                                                                 ▼
    noisy actions a_t..a_{t+15} ─► 16 action tokens ─► decoder block i (self-attention + MLP,
                                                        adaLN from c_i, zero-initialised gates)
                                                     ─► predicted noise ε [16, A]

The encoder runs once per prediction; only the decoder runs at each of the 8 DDIM steps.
Observation steps: one. The policy sees the cameras and q_t of the current step only; the
fingertip tokens carry their own 0.5 s of 100 Hz history, which is where the fast dynamics live
(contact transients). A second camera frame would double the image cost, and adding q_t's change
since the previous step (velocity) was measured to hurt: PickCup fell from 10/20 to 4/20
successes, the policy leaning on "still stays still" (the copycat effect of proprioceptive
history).

Relative actions (the quick preset): the arm's targets a_{t+k} are predicted as offsets from the
measured joints at t and added back at inference. Min/max normalisation then spans one chunk's
motion rather than the workspace, so the network's relative error is millimetres, not the
centimetre that left the absolute-target policy hovering short of the cup (PickCup 10/20 -> 19/20).

All normalisers are buffers of the module, so the weights file alone rebuilds a usable policy:
images uint8 -> ImageNet normalisation, q_t -> mean/std, sensor counts (relative to the
episode's zero point) -> the encoder run's mean/std, actions (or offsets) <-> [-1, 1] by min/max.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from ..utils.config import from_dict
from .encoders import (IMAGENET_MEAN, IMAGENET_STD, EncoderLayer, ResNet18GN, SensorEncoder, SensorEncoderConfig,
                       attention)

OBS_KINDS = ("vision", "vision+sensors", "vision+oracle")


@dataclass
class PolicyConfig:
    obs: str = "vision+sensors"                   # "vision": cameras + q_t only; "vision+oracle": + true object poses
    cameras: tuple[str, ...] = ("hand", "front")
    image_size: int = 224                         # the image encoder's input (the dataset's is resized to it)
    image_encoder: str = "resnet18"               # "resnet18" (GroupNorm 16) or "cnn" (small, for CPUs)
    image_pool: str = "mean"                      # "mean" (DiT-Policy's pooled token) or "keypoints" (spatial softmax)
    random_shift: int = 0                         # training augmentation: shift images by up to this many pixels
    hidden: int = 512
    heads: int = 8
    ff: int = 2048
    layers: int = 6                               # encoder layers = decoder blocks (block i reads layer i)
    dropout: float = 0.1
    horizon: int = 16                             # predicted actions per chunk
    action_steps: int = 8                         # executed per prediction (receding horizon)
    relative_actions: bool = False                # arm targets as offsets from the measured joints at t
    train_timesteps: int = 100
    inference_steps: int = 8
    noise_per_obs: int = 1                        # noise draws per encoded observation in training
    epochs: int = 1000
    batch: int = 64
    lr: float = 3e-4
    betas: tuple[float, float] = (0.95, 0.999)
    weight_decay: float = 1e-6
    warmup_steps: int = 2000
    ema_power: float = 0.75                       # EMA decay 1 - (1 + step)^-power, at most ema_max
    ema_max: float = 0.9999
    sensor_preset: str = "paper"                  # sensor encoder size when none is transferred (--no-encoders)

    def __post_init__(self):
        if self.obs not in OBS_KINDS:
            raise ValueError(f"obs {self.obs!r} unknown; expected one of: {', '.join(OBS_KINDS)}")
        if self.image_encoder not in ("resnet18", "cnn"):
            raise ValueError(f"image_encoder {self.image_encoder!r} unknown; expected resnet18 or cnn")
        if self.image_pool not in ("mean", "keypoints"):
            raise ValueError(f"image_pool {self.image_pool!r} unknown; expected mean or keypoints")
        if not 1 <= self.action_steps <= self.horizon:
            raise ValueError(f"action_steps {self.action_steps} outside 1..horizon ({self.horizon})")

    @property
    def uses_sensors(self) -> bool:
        return self.obs == "vision+sensors"

    @property
    def uses_objects(self) -> bool:
        """The oracle: q_t's token also carries the simulator's true object poses (an upper bound)."""
        return self.obs == "vision+oracle"


PRESETS = {
    # The paper's numbers: DiT-style policy, ResNet-18-GN per camera at 224 px, batch 64, 1000 epochs.
    "paper": PolicyConfig(),
    # Sized for a 2-core CPU (README lists every deviation).
    # No dropout and one noise draw per observation: with EncoderLayer, 2.2x the steps/s of dropout
    # 0.1 and two draws, 98 / 100 as before on validation seeds 1000-1099 (batch 128: 94 and 92 / 100;
    # README § Policy training). 4 epochs (1,148 steps): 49 / 50 on validation seeds 1000-1049, as
    # many as 7 epochs (48 / 50 with 5), in 57 % of the steps.
    "quick": PolicyConfig(image_size=64, image_encoder="cnn", image_pool="keypoints", random_shift=4, hidden=128,
                          heads=4, ff=256, layers=3, dropout=0.0, epochs=4, batch=64, lr=1e-3, betas=(0.9, 0.999),
                          warmup_steps=200, noise_per_obs=1, relative_actions=True, sensor_preset="quick"),
}


def config_to_json(cfg: PolicyConfig) -> dict:
    return asdict(cfg)


def config_from_json(data: dict, source: str = "policy config") -> PolicyConfig:
    """A PolicyConfig from config.json's "policy" object; a field of the wrong kind or value is a
    WorkbenchError naming `source` and the field."""
    return from_dict(PolicyConfig, data, source, "policy")


# --- image encoders ----------------------------------------------------------------------------

class SpatialKeypoints(nn.Module):
    """[B, C, H, W] -> [B, 2K]: the expected image coordinates of K learned feature maps
    (spatial softmax): image features as positions, which suits locating an object."""

    def __init__(self, channels: int, keypoints: int = 32):
        super().__init__()
        self.conv = nn.Conv2d(channels, keypoints, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        attn = torch.softmax(self.conv(x).flatten(2), dim=-1)                   # [B, K, HW]
        ys = torch.linspace(-1, 1, h, device=x.device, dtype=attn.dtype)
        xs = torch.linspace(-1, 1, w, device=x.device, dtype=attn.dtype)
        grid = torch.stack(torch.meshgrid(ys, xs, indexing="ij"), -1).reshape(h * w, 2)
        return (attn @ grid).reshape(b, -1)


class SmallCNN(nn.Module):
    """Four 3x3 convolutions with GroupNorm: [B, 3, S, S] -> [B, 128, S/8, S/8]."""

    def __init__(self, widths=(16, 32, 64, 64)):
        super().__init__()
        layers, cin = [], 3
        for k, w in enumerate(widths):
            layers += [nn.Conv2d(cin, w, 3, 2 if k < 3 else 1, 1, bias=False), nn.GroupNorm(8, w), nn.ReLU(inplace=True)]
            cin = w
        self.net = nn.Sequential(*layers)
        self.out_dim = cin

    def forward(self, x):
        return self.net(x)


class CameraEncoder(nn.Module):
    """uint8 [B, S, S, 3] -> one [B, hidden] token."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        # channels-last: oneDNN's convolutions skip a layout conversion (a third faster on CPU here)
        self.backbone = (ResNet18GN() if cfg.image_encoder == "resnet18" else SmallCNN()).to(
            memory_format=torch.channels_last)
        width = self.backbone.out_dim
        self.pool = SpatialKeypoints(width) if cfg.image_pool == "keypoints" else None
        self.project = nn.Linear(64 if self.pool is not None else width, cfg.hidden)
        self.register_buffer("mean", IMAGENET_MEAN.clone(), persistent=False)
        self.register_buffer("std", IMAGENET_STD.clone(), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = ((images.permute(0, 3, 1, 2).float() / 255.0 - self.mean) / self.std).contiguous(
            memory_format=torch.channels_last)
        if isinstance(self.backbone, ResNet18GN):
            features = self.backbone.feature_map(x)
        else:
            features = self.backbone(x)
        pooled = self.pool(features) if self.pool is not None else features.mean(dim=(2, 3))
        return self.project(pooled)


def random_shift(images: torch.Tensor, pad: int, generator: torch.Generator,
                 draws: tuple[int, int] | None = None) -> torch.Tensor:
    """[B, S, S, 3] uint8: each image shifted by up to `pad` pixels (edge-replicated), as DrQ and
    Diffusion Policy's crops do, so 50 demonstrations do not pin the policy to exact pixels.
    One row gather for the whole batch (an edge-replicated pad is a clamped index). `draws`
    (first row, global batch size): the images are those rows of a larger batch, whose shifts
    are drawn whole (`distributed`)."""
    if pad <= 0:
        return images
    b, s = images.shape[0], images.shape[1]
    first, total = draws or (0, b)
    offsets = (torch.randint(0, 2 * pad + 1, (total, 2), generator=generator) - pad)[first:first + b]
    span = torch.arange(s)
    rows = (offsets[:, :1] + span).clamp_(0, s - 1)                          # [B, S]
    cols = (offsets[:, 1:] + span).clamp_(0, s - 1)
    pixel = torch.arange(b)[:, None, None] * (s * s) + rows[:, :, None] * s + cols[:, None, :]
    return images.reshape(b * s * s, 3).index_select(0, pixel.reshape(-1)).reshape(b, s, s, 3)


# --- observation tokenizer and encoder ---------------------------------------------------------

class ObservationEncoder(nn.Module):
    """Tokens (one per camera, one for q_t, one per fingertip modality) -> a self-attention stack;
    returns the mean of every layer's output, the condition of the matching decoder block."""

    def __init__(self, cfg: PolicyConfig, state_dim: int, sensors: dict[str, SensorEncoderConfig]):
        super().__init__()
        self.cameras = nn.ModuleDict({c: CameraEncoder(cfg) for c in cfg.cameras})
        self.state = nn.Sequential(nn.Dropout(cfg.dropout), nn.Linear(state_dim, cfg.hidden))
        # The policy's dropout also rules the transferred encoders while they are fine-tuned: it is
        # a training choice, not part of their weights.
        self.sensors = nn.ModuleDict({m: SensorEncoder(dataclasses.replace(sc, dropout=cfg.dropout))
                                      for m, sc in sensors.items()})
        self.sensor_project = nn.ModuleDict({m: nn.Linear(sc.embed, cfg.hidden) for m, sc in sensors.items()})
        n_tokens = len(cfg.cameras) + 1 + len(sensors)
        self.token_type = nn.Parameter(torch.randn(n_tokens, cfg.hidden) * 0.02)
        self.layers = nn.ModuleList(
            EncoderLayer(cfg.hidden, cfg.heads, cfg.ff, cfg.dropout) for _ in range(cfg.layers))

    def forward(self, obs: dict) -> list[torch.Tensor]:
        tokens = [enc(obs["images"][c]) for c, enc in self.cameras.items()]
        tokens.append(self.state(obs["state"]))
        tokens += [self.sensor_project[m](enc(obs[m])) for m, enc in self.sensors.items()]
        x = torch.stack(tokens, dim=1) + self.token_type
        conds = []
        for layer in self.layers:
            x = layer(x)
            conds.append(x.mean(dim=1))
        return conds


# --- noise-prediction network ------------------------------------------------------------------

def timestep_embedding(t: torch.Tensor, dim: int = 256) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class DecoderBlock(nn.Module):
    """Self-attention + MLP over the action tokens, both modulated by adaptive LayerNorm from the
    condition vector; the gates start at zero, so the block starts as the identity."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        d = cfg.hidden
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.attn = nn.MultiheadAttention(d, cfg.heads, dropout=cfg.dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(d, cfg.ff), nn.GELU(), nn.Dropout(cfg.dropout), nn.Linear(cfg.ff, d))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 6 * d))
        nn.init.zeros_(self.ada[1].weight)
        nn.init.zeros_(self.ada[1].bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.ada(c).chunk(6, dim=-1)
        h = modulate(self.norm1(x), shift1, scale1)
        x = x + gate1[:, None] * attention(self.attn, h, self.training)
        return x + gate2[:, None] * self.mlp(modulate(self.norm2(x), shift2, scale2))


class NoiseNet(nn.Module):
    """(noisy normalised actions [B, H, A], diffusion step [B], conditions) -> ε [B, H, A]."""

    def __init__(self, cfg: PolicyConfig, action_dim: int):
        super().__init__()
        d = cfg.hidden
        self.action_in = nn.Sequential(nn.Linear(action_dim, d), nn.GELU(), nn.Linear(d, d))
        self.positions = nn.Parameter(torch.randn(cfg.horizon, d) * 0.02)
        self.time = nn.Sequential(nn.Linear(256, d), nn.SiLU(), nn.Linear(d, d))
        self.blocks = nn.ModuleList(DecoderBlock(cfg) for _ in range(cfg.layers))
        self.final_norm = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.final_ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))
        self.out = nn.Linear(d, action_dim)
        for layer in (self.final_ada[1], self.out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, actions: torch.Tensor, t: torch.Tensor, conds: list[torch.Tensor]) -> torch.Tensor:
        temb = self.time(timestep_embedding(t))
        x = self.action_in(actions) + self.positions
        for block, c in zip(self.blocks, conds):
            x = block(x, c + temb)
        shift, scale = self.final_ada(conds[-1] + temb).chunk(2, dim=-1)
        return self.out(modulate(self.final_norm(x), shift, scale))


# --- the policy --------------------------------------------------------------------------------

@dataclass
class PolicyShapes:
    """What the data fixes: dimensions and the sensor encoders' architecture."""
    state_dim: int
    action_dim: int
    sensors: dict[str, SensorEncoderConfig] = field(default_factory=dict)   # empty for obs = vision


def schedulers(cfg: PolicyConfig):
    """diffusers' DDPM (training) and DDIM (sampling) with the same squared-cosine betas.
    'trailing' spacing makes the 8 DDIM steps start at t = 99, the noisiest step seen in
    training, rather than at 84 with the default 'leading' spacing. Sampling takes the DDIM
    schedule's timesteps and alphas but steps with `ddim_walk`, not `DDIMScheduler.step`."""
    from diffusers import DDIMScheduler, DDPMScheduler

    common = dict(num_train_timesteps=cfg.train_timesteps, beta_schedule="squaredcos_cap_v2", clip_sample=True,
                  prediction_type="epsilon")
    ddim = DDIMScheduler(**common, timestep_spacing="trailing")
    ddim.set_timesteps(cfg.inference_steps)
    return DDPMScheduler(**common), ddim


def ddim_walk(sched) -> list[tuple[int, float, float]]:
    """(t, ᾱ_t, ᾱ_next) for each sampling step: each update lands on the next timestep in the list,
    the last on ᾱ = 1 (the clean sample). `DDIMScheduler.step` steps back by a fixed
    train_timesteps // inference_steps instead (12 for 100 // 8), which with trailing spacing
    ([99, 87, 74, 61, 49, 37, 24, 11]) lands beside the next timestep on four of the eight updates."""
    ts = [int(t) for t in sched.timesteps]
    alphas = sched.alphas_cumprod
    nxt = [float(alphas[t]) for t in ts[1:]] + [float(sched.final_alpha_cumprod)]
    return [(t, float(alphas[t]), a_next) for t, a_next in zip(ts, nxt)]


def ddim_sample(eps_fn, x: torch.Tensor, sched) -> torch.Tensor:
    """Deterministic DDIM (eta = 0) from the noise x along `ddim_walk`; `eps_fn(x, t)` predicts
    the noise. The clean estimate is clipped to [-1, 1] at every step (clip_sample, as diffusers')."""
    for t, a_t, a_next in ddim_walk(sched):
        eps = eps_fn(x, t)
        x0 = ((x - math.sqrt(1 - a_t) * eps) / math.sqrt(a_t)).clamp(-1, 1)
        x = math.sqrt(a_next) * x0 + math.sqrt(1 - a_next) * eps
    return x


class DiffusionPolicy(nn.Module):
    """obs (raw units) -> a chunk of `horizon` actions (raw units). See the module docstring."""

    def __init__(self, cfg: PolicyConfig, shapes: PolicyShapes):
        super().__init__()
        self.cfg, self.shapes = cfg, shapes
        self.encoder = ObservationEncoder(cfg, shapes.state_dim, shapes.sensors)
        self.noise_net = NoiseNet(cfg, shapes.action_dim)
        self.register_buffer("state_mean", torch.zeros(shapes.state_dim))
        self.register_buffer("state_std", torch.ones(shapes.state_dim))
        self.register_buffer("action_low", -torch.ones(shapes.action_dim))
        self.register_buffer("action_high", torch.ones(shapes.action_dim))
        for m, sc in shapes.sensors.items():
            self.register_buffer(f"{m}_mean", torch.zeros(sc.channels))
            self.register_buffer(f"{m}_std", torch.ones(sc.channels))
        self.train_scheduler, self.sample_scheduler = schedulers(cfg)

    # normalisation
    def normalize_obs(self, obs: dict) -> dict:
        out = {"images": obs["images"], "state": (obs["state"] - self.state_mean) / self.state_std}
        for m in self.shapes.sensors:
            out[m] = (obs[m] - getattr(self, f"{m}_mean")) / getattr(self, f"{m}_std")
        return out

    def normalize_actions(self, a: torch.Tensor) -> torch.Tensor:
        return 2 * (a - self.action_low) / (self.action_high - self.action_low) - 1

    def unnormalize_actions(self, a: torch.Tensor) -> torch.Tensor:
        return (a + 1) / 2 * (self.action_high - self.action_low) + self.action_low

    def action_reference(self, obs: dict) -> torch.Tensor | None:
        """[B, 1, A]: what relative actions are offsets from (the measured arm joints at t; the
        gripper opening stays absolute), or None for absolute actions."""
        if not self.cfg.relative_actions:
            return None
        arm = obs["joints"][:, :6]
        return torch.cat([arm, arm.new_zeros(arm.shape[0], self.shapes.action_dim - 6)], dim=1)[:, None]

    # training
    def loss(self, obs: dict, actions: torch.Tensor, generator: torch.Generator | None = None,
             draws: tuple[int, int] | None = None) -> torch.Tensor:
        """ε-prediction MSE; `noise_per_obs` noise draws share one observation encoding. `draws`
        (first row, global batch size): the samples are those rows of a larger batch, whose noise
        and timesteps are drawn whole (`distributed`)."""
        conds = self.encoder(self.normalize_obs(obs))
        k = self.cfg.noise_per_obs
        ref = self.action_reference(obs)
        if ref is not None:
            actions = actions - ref
        x0 = self.normalize_actions(actions).repeat_interleave(k, 0)
        conds = [c.repeat_interleave(k, 0) for c in conds]
        first, total = draws or (0, actions.shape[0])
        keep = slice(first * k, first * k + x0.shape[0])
        noise = torch.randn((total * k, *x0.shape[1:]), generator=generator, device="cpu")[keep].to(x0.device)
        t = torch.randint(0, self.cfg.train_timesteps, (total * k,), generator=generator, device="cpu")[keep]
        t = t.to(x0.device)
        noisy = self.train_scheduler.add_noise(x0, noise, t)
        return nn.functional.mse_loss(self.noise_net(noisy, t, conds), noise)

    # inference
    @torch.no_grad()
    def predict_chunk(self, obs: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """[B, horizon, A] actions in raw units, by `inference_steps` DDIM steps from noise drawn
        from `generator` (a fresh draw per chunk: one draw reused for a whole episode was measured
        to lock the arm in place, 1/20 successes on PickCup against 10/20)."""
        conds = self.encoder(self.normalize_obs(obs))
        b = conds[0].shape[0]
        x = torch.randn((b, self.cfg.horizon, self.shapes.action_dim), generator=generator, device="cpu")
        x = x.to(conds[0].device)
        x = ddim_sample(lambda x, t: self.noise_net(x, torch.full((b,), t, dtype=torch.long, device=x.device), conds),
                        x, self.sample_scheduler)
        actions = self.unnormalize_actions(x.clamp(-1, 1))
        ref = self.action_reference(obs)
        return actions if ref is None else actions + ref


class EMA:
    """Exponential moving average of a module's weights; decay 1 - (1 + step)^-power, capped,
    so that the average follows the early, fast-changing weights closely (as Diffusion Policy's)."""

    def __init__(self, model: nn.Module, power: float, max_decay: float):
        self.power, self.max_decay, self.step = power, max_decay, 0
        self.shadow = {k: v.detach().clone().float() for k, v in model.state_dict().items()}

    def decay(self) -> float:
        return min(self.max_decay, max(0.0, 1 - (1 + self.step) ** -self.power))

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """One fused lerp over every floating tensor (a per-tensor loop cost ~10 % of a CPU step)."""
        self.step += 1
        state = model.state_dict()
        floats = [k for k, v in state.items() if v.dtype.is_floating_point]
        torch._foreach_lerp_([self.shadow[k] for k in floats], [state[k].float() for k in floats],
                             1 - self.decay())
        for k, v in state.items():
            if not v.dtype.is_floating_point:
                self.shadow[k].copy_(v)
