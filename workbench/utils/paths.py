"""Where the project's data folders live (robots/, tasks/), next to the package in the checkout."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ROBOTS_DIR = ROOT / "robots"
TASKS_DIR = ROOT / "tasks"
DEFAULT_URDF = ROBOTS_DIR / "ur5e_2f140.urdf"
