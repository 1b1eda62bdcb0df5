"""Process memory: the resident set now and at its peak, in MiB."""

from __future__ import annotations

import os
import resource
import sys


def peak_rss_mib() -> float:
    """This process' peak resident memory (ru_maxrss: KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(peak / (2**20 if sys.platform == "darwin" else 2**10), 1)


def rss_mib(pid: int | None = None) -> float | None:
    """A process' resident memory now (Linux /proc; None where there is none)."""
    try:
        with open(f"/proc/{pid or os.getpid()}/statm") as f:
            pages = int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return round(pages * os.sysconf("SC_PAGE_SIZE") / 2**20, 1)
