"""Encoders, in dependency order: positional encoding -> Transformer layer -> sensor encoder ->
anchor MLP -> ResNet-18 (GroupNorm) -> image encoder.

Sensor encoder g_m (paper IV-B): linear projection of each of the L samples to d_model,
sinusoidal positional encoding, a pre-norm Transformer encoder, mean pooling over time, a linear
projection to the embedding size. One per modality, no shared weights. All embeddings leave the
encoders unnormalised; the objective L2-normalises them.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
from torch import nn


@dataclass
class SensorEncoderConfig:
    channels: int
    d_model: int = 128
    layers: int = 4
    heads: int = 4
    ff: int = 512
    dropout: float = 0.0
    embed: int = 512
    max_len: int = 512


class SinusoidalPositions(nn.Module):
    def __init__(self, d_model: int, max_len: int):
        super().__init__()
        pos = torch.arange(max_len).float()[:, None]
        div = torch.exp(torch.arange(0, d_model, 2).float() * (-math.log(10000.0) / d_model))
        pe = torch.zeros(max_len, d_model)
        pe[:, 0::2] = torch.sin(pos * div)
        pe[:, 1::2] = torch.cos(pos * div)
        self.register_buffer("pe", pe, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:      # x: [B, L, d]
        return x + self.pe[: x.shape[1]]


def attention(attn: nn.MultiheadAttention, x: torch.Tensor, training: bool) -> torch.Tensor:
    """Self-attention over [B, L, d] with `attn`'s weights, as nn.MultiheadAttention computes it
    (bit for bit without dropout), without its [3, L, B, d] copies: a quarter of a small layer's
    CPU time in training."""
    b, n, d = x.shape
    heads = attn.num_heads
    qkv = nn.functional.linear(x, attn.in_proj_weight, attn.in_proj_bias).view(b, n, 3, heads, d // heads)
    q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)                         # [B, heads, L, d / heads] each
    out = nn.functional.scaled_dot_product_attention(q, k, v, dropout_p=attn.dropout if training else 0.0)
    return attn.out_proj(out.transpose(1, 2).reshape(b, n, d))


class EncoderLayer(nn.Module):
    """Pre-norm Transformer encoder layer with GELU: the parameters (names included) and function of
    nn.TransformerEncoderLayer(norm_first=True, activation="gelu", batch_first=True), whose
    checkpoints it loads, computed through `attention`."""

    def __init__(self, d_model: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, heads, dropout=dropout, batch_first=True)
        self.linear1, self.linear2 = nn.Linear(d_model, ff), nn.Linear(ff, d_model)
        self.norm1, self.norm2 = nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.dropout, self.dropout1, self.dropout2 = nn.Dropout(dropout), nn.Dropout(dropout), nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.dropout1(attention(self.self_attn, self.norm1(x), self.training))
        h = self.linear2(self.dropout(nn.functional.gelu(self.linear1(self.norm2(x)))))
        return x + self.dropout2(h)


class SensorEncoder(nn.Module):
    """[B, L, C] normalised sensor history -> [B, embed]."""

    def __init__(self, cfg: SensorEncoderConfig):
        super().__init__()
        self.cfg = cfg
        self.input = nn.Linear(cfg.channels, cfg.d_model)
        self.positions = SinusoidalPositions(cfg.d_model, cfg.max_len)
        # `transformer.layers.*`: nn.TransformerEncoder's names; its layers start as copies of one,
        # as nn.TransformerEncoder's do, so that a seed initialises the weights it always did.
        layer = EncoderLayer(cfg.d_model, cfg.heads, cfg.ff, cfg.dropout)
        self.transformer = nn.Module()
        self.transformer.layers = nn.ModuleList(copy.deepcopy(layer) for _ in range(cfg.layers))
        self.norm = nn.LayerNorm(cfg.d_model)          # pre-norm stacks need a final norm
        self.project = nn.Linear(cfg.d_model, cfg.embed)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Mean-pooled d_model features before the projection."""
        h = self.positions(self.input(x))
        for layer in self.transformer.layers:
            h = layer(h)
        return self.norm(h).mean(dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.project(self.features(x))


class AnchorEncoder(nn.Module):
    """MLP g_a: [B, P + H*A] normalised anchor -> [B, embed]."""

    def __init__(self, dim: int, hidden: int = 512, embed: int = 512, layers: int = 3):
        super().__init__()
        blocks, width = [], dim
        for _ in range(layers - 1):
            blocks += [nn.Linear(width, hidden), nn.LayerNorm(hidden), nn.GELU()]
            width = hidden
        blocks.append(nn.Linear(width, embed))
        self.net = nn.Sequential(*blocks)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.net(h)


# --- ResNet-18 with GroupNorm(16), torchvision's parameter names (so its weights load) ----------

def _gn(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(16, channels)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = _gn(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = _gn(cout)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), _gn(cout))

    def forward(self, x):
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + (x if self.downsample is None else self.downsample(x)))


class ResNet18GN(nn.Module):
    """[B, 3, H, W] in ImageNet normalisation -> [B, 512] (global average pool)."""

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = _gn(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        widths = [64, 128, 256, 512]
        cin = 64
        for k, w in enumerate(widths):
            stride = 1 if k == 0 else 2
            setattr(self, f"layer{k + 1}", nn.Sequential(BasicBlock(cin, w, stride), BasicBlock(w, w, 1)))
            cin = w
        self.out_dim = 512

    def feature_map(self, x):
        """[B, 3, H, W] -> [B, 512, H/32, W/32], before pooling."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))

    def forward(self, x):
        return self.feature_map(x).mean(dim=(2, 3))

    def load_pretrained(self, weights, source: str = "") -> int:
        """Load ImageNet weights saved from torchvision's resnet18 (a path, see
        `read_resnet18_weights`, or the tensors it read from `source`). BatchNorm affine parameters initialise
        the GroupNorm ones; running statistics and the classifier are ignored. Returns the number
        of tensors loaded."""
        from ..utils.errors import WorkbenchError
        if not isinstance(weights, dict):
            weights, source = read_resnet18_weights(weights), source or str(weights)
        own = self.state_dict()
        usable = {k: v for k, v in weights.items() if k in own and own[k].shape == v.shape}
        if len(usable) < len(own) // 2:
            raise WorkbenchError(f"--image-weights {source}: only {len(usable)} of {len(own)} tensors match a "
                                 "torchvision resnet18 state dict")
        self.load_state_dict(usable, strict=False)
        return len(usable)


def read_resnet18_weights(path) -> dict[str, torch.Tensor]:
    """The tensors of an `--image-weights` file (.safetensors, or a weights-only torch file);
    anything else is one WorkbenchError line (not torch's advice to unpickle)."""
    from pathlib import Path

    from ..utils.errors import WorkbenchError
    from ..utils.fsio import read_safetensors
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError(f"--image-weights {path}: file not found")
    if path.suffix == ".safetensors":
        return read_safetensors(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:   # noqa: BLE001 - torch's own message is six lines of advice to unpickle
        state = None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise WorkbenchError(f"--image-weights {path}: not a weights-only PyTorch state dict "
                             "(expected torchvision resnet18 weights, .safetensors or .pt/.pth)")
    return state


IMAGENET_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
IMAGENET_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


class ImageEncoder(nn.Module):
    """uint8 [B, H, W, 3] -> [B, embed]: ResNet-18 (GroupNorm) + linear projection."""

    def __init__(self, embed: int = 512):
        super().__init__()
        self.backbone = ResNet18GN()
        self.project = nn.Linear(self.backbone.out_dim, embed)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = images.permute(0, 3, 1, 2).float() / 255.0
        x = (x - IMAGENET_MEAN.to(x.device)) / IMAGENET_STD.to(x.device)
        return self.project(self.backbone(x))
