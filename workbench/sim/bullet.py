"""PyBullet, imported without its banner.

The extension prints its build time to stderr on import; every CLI call would show it.
"""

import os
import sys

sys.stderr.flush()
_saved = os.dup(2)
_null = os.open(os.devnull, os.O_WRONLY)
try:
    os.dup2(_null, 2)
    import pybullet as pb  # noqa: E402
finally:
    os.dup2(_saved, 2)
    os.close(_null)
    os.close(_saved)

__all__ = ["pb"]
