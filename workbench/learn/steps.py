"""The policy's optimiser step and epoch, shared by `train` and `bench policy`: AdamW with
warm-up and a cosine schedule, the EMA, and each epoch's random streams seeded by (seed, epoch).
Under torchrun (`distributed`) a step works on this rank's rows of the global batch."""

from __future__ import annotations

import math

import numpy as np
import torch

from .distributed import SINGLE, Ranks
from .policy import EMA, DiffusionPolicy


def _lr_lambda(warmup: int, total: int):
    def f(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warmup) / max(1, total - warmup))))
    return f


def epoch_streams(seed: int, epoch: int) -> tuple[np.random.Generator, torch.Generator]:
    """The epoch's sample order stream and its torch stream (shifts, noise, timesteps); dropout
    draws from torch's global stream, seeded here too."""
    key = np.random.SeedSequence([seed, epoch])
    torch.manual_seed(int(key.generate_state(1)[0]))          # dropout
    gen = torch.Generator().manual_seed(int(key.generate_state(2)[1]))
    return np.random.default_rng(key), gen


def optimiser(model: DiffusionPolicy, total_steps: int):
    """AdamW, warm-up + cosine LR schedule and the EMA of the weights, as the config gives them."""
    cfg = model.cfg
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay,
                            fused=True)       # one kernel over every tensor, CPU and CUDA
    sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(cfg.warmup_steps, total_steps))
    return opt, sched, EMA(model, cfg.ema_power, cfg.ema_max)


class PolicyLoss(torch.nn.Module):
    """The policy's training loss as a module's forward, which DistributedDataParallel wraps."""

    def __init__(self, policy: DiffusionPolicy):
        super().__init__()
        self.policy = policy

    def forward(self, obs: dict, actions: torch.Tensor, generator: torch.Generator,
                draws: tuple[int, int]) -> torch.Tensor:
        return self.policy.loss(obs, actions, generator, draws)


def train_step(model, opt, sched, ema: EMA, pdata, idx: np.ndarray, gen: torch.Generator, dev,
               autocast, ranks: Ranks = SINGLE, loss_fn=None) -> torch.Tensor:
    """One optimiser step on the global batch `idx`: batch, loss, backward, AdamW, LR, EMA.
    `loss_fn` is the DDP-wrapped `PolicyLoss` under torchrun. Returns the batch's mean loss,
    still on the device (reading it forces a sync)."""
    rows, weight = ranks.rows(len(idx))
    draws = (rows.start, len(idx))
    obs, actions = pdata.batch(idx, dev, model.cfg.random_shift, gen, rows)
    with autocast:
        loss = (loss_fn or model.loss)(obs, actions, gen, draws)
    opt.zero_grad(set_to_none=True)
    (loss * weight if ranks.distributed else loss).backward()
    opt.step()
    sched.step()
    ema.update(model)
    return ranks.total(loss.detach() * (weight / ranks.world)) if ranks.distributed else loss.detach()


def train_epoch(model, opt, sched, ema: EMA, pdata, order: np.ndarray, gen: torch.Generator, dev,
                autocast, epoch: int, log_steps, bar, window: int = 25, ranks: Ranks = SINGLE,
                loss_fn=None) -> list[float]:
    """One pass over `order` in batches; every `window` steps the mean loss goes to `log_steps`."""
    cfg = model.cfg
    step0 = epoch * math.ceil(len(order) / cfg.batch)
    losses = []
    for k in range(0, len(order), cfg.batch):
        losses.append(float(train_step(model, opt, sched, ema, pdata, order[k:k + cfg.batch], gen, dev, autocast,
                                       ranks, loss_fn)))
        if len(losses) % window == 0 or k + cfg.batch >= len(order):
            log_steps(step0 + len(losses), float(np.mean(losses[-window:])))
        bar.update(1)
        bar.set_postfix(epoch=epoch + 1, loss=f"{np.mean(losses[-window:]):.4f}")
    return losses
