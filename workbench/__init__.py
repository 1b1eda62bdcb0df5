"""workbench: teleoperation, data collection and training for imitation learning with fingertip sensing."""

__version__ = "0.1.0"
