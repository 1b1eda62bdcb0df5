"""Ray actors for the verbs that fan out over seeds (`eval`, scripted `collect`): `--ray [ADDRESS]`.

    with ray_pool(address, workers, init, initargs) as pool:
        pool.submit(fn, item)           # fn(item) runs in an actor, after its init(*initargs)
        result = pool.next()            # results in the order they were submitted

ADDRESS follows Ray's own conventions (`ray.init`): none starts a local instance, or joins the
cluster that RAY_ADDRESS names; "auto" joins the cluster started on this machine (`ray start`);
"HOST:PORT" or "ray://HOST:PORT" joins that one. Each actor declares num_cpus=1, runs torch on
one thread and owns what `init` builds (its PyBullet DIRECT client, the policy). An actor that
dies is restarted and its task retried by Ray (`max_restarts`, `max_task_retries`), so each
item's result arrives exactly once. A cluster's workers do not share the driver's disk, so files
travel as bytes (`pack`, `unpack`) and a shared input goes to the object store once (`shared`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
from pathlib import Path
from typing import Callable, Iterator

from .errors import WorkbenchError

RETRIES = 3              # restarts of a dead actor, and retries of the task it was running
PROBE_S = 5.0            # how long an address may take to answer before it is called unreachable


def _ray():
    try:
        import ray
    except ImportError:
        raise WorkbenchError("--ray needs Ray, an optional extra: pip install -e '.[ray]'") from None
    return ray


def _probe(address: str) -> None:
    """ray.init waits for minutes on an address nobody answers at; one TCP connect says at once."""
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise WorkbenchError(f"--ray {address}: expected HOST:PORT, ray://HOST:PORT or auto")
    try:
        socket.create_connection((host, int(port)), timeout=PROBE_S).close()
    except OSError as e:
        raise WorkbenchError(f"--ray {address}: no Ray cluster answers there ({e.strerror or e}); start one with "
                             "`ray start --head` or give its address") from None


def _target(address: str | None) -> str | None:
    return address or os.environ.get("RAY_ADDRESS") or None


def check(address: str | None) -> None:
    """What can be known before anything is created: Ray is installed, and an address answers."""
    ray = _ray()
    target = _target(address)
    if not ray.is_initialized() and target and target != "auto":
        _probe(target)


def connect(address: str | None):
    """ray.init by Ray's conventions; returns ray and whether this call started it."""
    check(address)
    ray = _ray()
    if ray.is_initialized():
        return ray, False
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        ray.init(address=_target(address), include_dashboard=False, log_to_driver=False, configure_logging=False)
    except ConnectionError as e:
        raise WorkbenchError(f"--ray {_target(address)}: {e}") from None
    finally:                 # Ray's own SIGTERM handler exits at once: the verb's handling (Ctrl-C) stays
        for s, h in handlers.items():
            if h is not None:
                signal.signal(s, h)
    return ray, True


class _Actor:
    """Starts (`init`) on its first item, so a restarted actor starts again by itself; `shared`
    comes with every item as an object-store reference (Ray resolves it, from a local copy)."""

    def __init__(self, init: Callable | None, initargs: tuple):
        self.init, self.initargs, self.started = init, initargs, False

    def run(self, fn: Callable, item, shared=None):
        if not self.started:
            import torch
            torch.set_num_threads(1)
            if self.init is not None:
                self.init(*((shared,) if shared is not None else ()), *self.initargs)
            self.started = True
        return fn(item)


class RayPool:
    """The actors' CPUs are one placement group, reserved whole or not yet: two pools that each
    held some of their actors' CPUs while waiting for the rest would wait for ever (an item
    handed to an actor that cannot start never returns). More workers than the cluster has CPUs
    are fewer actors."""

    def __init__(self, ray, workers: int, init: Callable | None, initargs: tuple, shared=None):
        from ray.util import ActorPool
        from ray.util.placement_group import placement_group, remove_placement_group
        from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy
        workers = max(1, min(workers, int(ray.cluster_resources().get("CPU", 1))))
        self.group, self.actors = placement_group([{"CPU": 1}] * workers), []
        try:
            ray.get(self.group.ready())
        except BaseException:               # Ctrl-C while waiting for the CPUs: nothing is left reserved
            remove_placement_group(self.group)
            raise
        actor = ray.remote(num_cpus=1, max_restarts=RETRIES, max_task_retries=RETRIES)(_Actor).options(
            scheduling_strategy=PlacementGroupSchedulingStrategy(self.group))
        self.shared = ray.put(shared) if shared is not None else None      # once, whatever the number of actors
        self.actors = [actor.remote(init, initargs) for _ in range(workers)]
        self.pool = ActorPool(self.actors)

    def _call(self, fn: Callable):
        return lambda a, v: a.run.remote(fn, v, self.shared)

    def submit(self, fn: Callable, item) -> None:
        self.pool.submit(self._call(fn), item)

    def next(self):
        """The result of the earliest submitted item not yet returned."""
        return self.pool.get_next()

    def map(self, fn: Callable, items) -> Iterator:
        """fn over items, results in their order."""
        return self.pool.map(self._call(fn), items)


@contextlib.contextmanager
def ray_pool(address: str | None, workers: int, init: Callable | None = None, initargs: tuple = (),
             shared=None) -> Iterator[RayPool]:
    """`workers` actors on the cluster (a local instance without one), each starting with
    `init(shared, *initargs)` (`shared` from the object store, put there once) or
    `init(*initargs)`. The actors are ended with the block, by an error or Ctrl-C too (their
    work in flight is dropped), and a Ray instance this call started is shut down."""
    from ray.util.placement_group import remove_placement_group
    ray, started = connect(address)
    pool = None
    try:
        pool = RayPool(ray, workers, init, initargs, shared)
        yield pool
    finally:
        if pool is not None:
            for a in pool.actors:
                ray.kill(a, no_restart=True)
            remove_placement_group(pool.group)
        if started:
            ray.shutdown()


def pack(folder: Path) -> dict[str, bytes]:
    """Every file under `folder`, by relative path."""
    folder = Path(folder)
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def unpack(files: dict[str, bytes], folder: Path) -> Path:
    """`pack`'s files written under `folder` (created; emptied first)."""
    folder = Path(folder)
    shutil.rmtree(folder, ignore_errors=True)
    for name, data in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return folder
