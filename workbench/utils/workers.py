"""Worker processes that die with their parent.

A ProcessPoolExecutor's workers outlive a parent killed with SIGKILL (nothing tells them), each
holding a simulation and ~100 MB for ever. `process_pool` starts workers that ask the kernel to
kill them when their parent ends (Linux `prctl(PR_SET_PDEATHSIG)`), and that leave Ctrl-C to the
parent, which stops them itself (so a Ctrl-C prints one line, not one traceback per worker).
Every verb with `--workers` uses it:

    with worker_pool(args.workers, init, (task, size)) as pool:
        ...pool.submit(...)...
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterator

PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """Make this process receive SIGKILL when its parent (pid `parent`) ends; Linux only, elsewhere
    a no-op. The kernel ties it to the parent's thread that started the process, so start pools
    from the main thread."""
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent:               # the parent died before the prctl took effect
        os._exit(1)


def init_worker(parent: int, initializer: Callable | None = None, initargs: tuple = ()) -> None:
    """Initializer of every worker process (also for multiprocessing pools): die with `parent`,
    leave Ctrl-C to it, then run the caller's own initializer."""
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)       # the parent's SIGTERM handler is not theirs
    if initializer is not None:
        initializer(*initargs)


@contextlib.contextmanager
def worker_pool(workers: int, initializer: Callable | None = None,
                initargs: tuple = ()) -> Iterator[ProcessPoolExecutor]:
    """A ProcessPoolExecutor whose workers die with this process and ignore Ctrl-C. Leaving the
    block normally waits for them; leaving it by an exception (Ctrl-C included) kills them at
    once, so their unfinished work is lost but nothing outlives the verb."""
    pool = ProcessPoolExecutor(workers, initializer=init_worker, initargs=(os.getpid(), initializer, initargs))
    try:
        yield pool
    except BaseException:
        _kill(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _kill(pool: ProcessPoolExecutor) -> None:
    # The executor has no public way to stop running work; its process table is the way in.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.kill()
    for p in processes:
        p.join(timeout=5)
