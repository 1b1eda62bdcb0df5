"""Fingertip sensors: the modality interface, the two modalities of the paper, and their buffers."""

from .base import AD_MAX, SampleBuffer, SensorModality
from .proximity import ProximityConfig, ProximitySensor
from .tactile import TactileConfig, TactileSensor


def default_sensors() -> list[SensorModality]:
    """The paper's fingertip module: 3 FSR cells and 6 reflective optical channels."""
    return [TactileSensor(), ProximitySensor()]


__all__ = ["AD_MAX", "SampleBuffer", "SensorModality", "TactileConfig", "TactileSensor",
           "ProximityConfig", "ProximitySensor", "default_sensors"]
