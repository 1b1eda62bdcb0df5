"""Data-parallel training under torchrun: one code path for one process and for N.

    torchrun --standalone --nproc_per_node=N -m workbench train …      (or pretrain; multi-node
    torchrun --nnodes=M --node_rank=K --rdzv_endpoint=HOST:PORT …     torchrun works the same way)

Every rank builds the same data and model from the same seed and walks the same global batches
in the same order (a pure function of seed and epoch, as `set_epoch` makes it for a
DistributedSampler). Each rank keeps a contiguous share of every global batch, but the random
numbers of the whole batch (image shifts, diffusion noise and timesteps) are drawn on every rank
before it keeps its rows, so N processes compute what one process computes up to the order of
float sums. DistributedDataParallel averages the gradients; a rank's loss is weighted by its
share, so an uneven last batch still gives the global batch's mean. NCCL on CUDA, gloo on CPU;
on CPU each rank takes `cores // local world size` threads. Rank 0 alone writes files, draws
progress and logs to Rerun, with a barrier after each write.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import platform
import signal
import threading
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist

from ..utils.errors import WorkbenchError


@dataclass(frozen=True)
class Ranks:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    local_world: int = 1
    backend: str | None = None           # "nccl" | "gloo"; None in one process

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1

    def describe(self) -> dict:
        """What run.json and config.json record."""
        return {"world_size": self.world, "backend": self.backend}

    def rows(self, n: int) -> tuple[slice, float]:
        """This rank's contiguous rows of a global batch of `n`, and the weight of its mean loss
        that makes DDP's average of the ranks' gradients the gradient of the batch's mean. A
        rank left without rows (n < world) takes one with weight 0, as every rank must join the
        gradient reduction."""
        lo, hi = self.rank * n // self.world, (self.rank + 1) * n // self.world
        if hi == lo:
            return slice(0, 1), 0.0
        return slice(lo, hi), (hi - lo) * self.world / n

    def check_batch(self, batch: int, what: str) -> None:
        if batch % self.world:
            raise WorkbenchError(f"{what}: the batch of {batch} does not divide among {self.world} torchrun "
                                 f"processes (WORLD_SIZE={self.world}); use a world size that divides {batch}")

    def seed_dropout(self, *key: int) -> None:
        """Ranks other than 0 draw their own dropout masks, seeded by `key` and the rank (rank 0
        keeps one process's stream): masks of the same distribution as one process's, not the
        same numbers, so only dropout-free training matches one process closely."""
        if self.distributed and self.rank:
            torch.manual_seed(int(np.random.SeedSequence([*key, self.rank]).generate_state(1)[0]))

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()

    def total(self, value: torch.Tensor) -> torch.Tensor:
        """The sum of `value` over the ranks (itself in one process)."""
        if self.distributed:
            value = value.clone()
            dist.all_reduce(value)
        return value

    def device(self, name: str | None) -> torch.device:
        """The rank's device: its local GPU where CUDA is asked for or present, else the CPU."""
        cuda = torch.cuda.is_available() and name in (None, "auto", "cuda")
        if name == "cuda" and not torch.cuda.is_available():
            raise WorkbenchError("--device cuda: no CUDA device is available (use --device cpu or auto)")
        if cuda:
            torch.cuda.set_device(self.local_rank)
            return torch.device("cuda", self.local_rank)
        return torch.device("cpu" if name in (None, "auto") else name)

    def folder(self, run):
        """The run folder on rank 0; on the others a stand-in that writes nothing."""
        return run if self.main else _NoFolder()


class _NoFolder(contextlib.nullcontext):
    def finish(self, state: str = "complete") -> None:
        pass


SINGLE = Ranks()


class PeerStopped(KeyboardInterrupt):
    """Another rank of the job died (a killed process, a lost node): this rank stops as if
    interrupted, so its run keeps the last checkpoint and `--resume` continues it."""


@contextlib.contextmanager
def peers_watched():
    """A collective that fails because another rank died becomes `PeerStopped`, whose message
    is one line, not the backend's traceback."""
    try:
        yield
    except RuntimeError as e:     # gloo's lost peer reaches DDP's backward as a plain RuntimeError
        if not (isinstance(e, dist.DistError) or any(w in str(e) for w in ("gloo", "NCCL", "c10d"))):
            raise
        reason = str(e).split("] ", 1)[-1].split(". ")[0]
        raise PeerStopped(f"another process of this torchrun job stopped ({reason})") from None


def hold_interrupts():
    """Ignore Ctrl-C and SIGTERM until the returned function is called. After a first interrupt,
    recording what is kept must not be cut short by a second one: torchrun's SIGTERM to the ranks
    that survive one that died, or a repeated Ctrl-C. Outside the main thread nothing is held."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in saved:
        signal.signal(s, signal.SIG_IGN)

    def restore() -> None:
        for s, handler in saved.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
    return restore


def launched() -> Ranks:
    """The ranks torchrun started (its WORLD_SIZE, RANK, LOCAL_RANK and LOCAL_WORLD_SIZE), with
    the process group joined; one process when WORLD_SIZE is unset or 1."""
    world = int(os.environ.get("WORLD_SIZE", "1") or 1)
    if world <= 1:
        return SINGLE
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", str(world)))
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    if not dist.is_initialized():
        try:
            dist.init_process_group(backend, timeout=datetime.timedelta(minutes=10))
        except (RuntimeError, ValueError) as e:
            raise WorkbenchError(f"torchrun: the process group did not form ({type(e).__name__}: {e})") from None
    ranks = Ranks(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")), local_world,
                  backend)
    if backend == "gloo":
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // local_world))
    return ranks


def autocast_for(dev: torch.device):
    """bf16 on CUDA. Not on CPU: measured slower here on AMX-capable Xeons at the quick sizes."""
    return torch.autocast("cuda", dtype=torch.bfloat16) if dev.type == "cuda" else torch.autocast("cpu", enabled=False)


def wrap(module: torch.nn.Module, ranks: Ranks) -> torch.nn.Module:
    """`module` under DistributedDataParallel when there are several ranks; itself otherwise."""
    if not ranks.distributed:
        return module
    import warnings

    from torch.nn.parallel import DistributedDataParallel
    # Channels-last convolution weights give gradients whose strides differ from DDP's flat
    # buckets: one copy per step, no error.
    warnings.filterwarnings("ignore", message="Grad strides do not match bucket view strides")
    ids = [ranks.local_rank] if ranks.backend == "nccl" else None
    return DistributedDataParallel(module, device_ids=ids)


def gather(x: torch.Tensor, ranks: Ranks) -> torch.Tensor:
    """Every rank's rows of `x`, concatenated in rank order, with gradients flowing back to each
    rank's own rows (a contrastive loss over the global batch needs every rank's embeddings)."""
    if not ranks.distributed:
        return x
    # torch.distributed.nn's all_gather is deprecated in favour of this one
    from torch.distributed._functional_collectives import all_gather_single
    return all_gather_single(x, 0, dist.group.WORLD)


def machine(dev: torch.device) -> dict:
    """What trained weights depend on besides the data, the config and the seed: the kernels torch
    picks for this processor, and its thread count, round differently (README § Determinism), so
    a figure is reproduced on the same kind of processor with the same threads. run.json keeps it."""
    return {"device": torch.cuda.get_device_name(dev) if dev.type == "cuda" else _cpu_model(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(), "threads": torch.get_num_threads(),
            "torch": torch.__version__}


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
    except OSError:
        names = []
    return names[0] if names else (platform.processor() or platform.machine() or "unknown")
