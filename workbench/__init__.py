"""workbench: teleoperation, data collection and training for imitation learning with fingertip sensing."""

import os

__version__ = "0.1.0"

# pygame prints a banner on import; a CLI's output is its own (collect printed it on every run).
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
