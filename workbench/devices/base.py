"""The one interface every source of commands implements: keyboard, 3D mouse, expert, policy.

A device never holds the simulation: it sees the observation and answers with a command.
"""

from __future__ import annotations

import abc

from ..sim.world import Command, Observation


class Device(abc.ABC):
    name: str = "device"

    def connect(self) -> None:
        """Open the hardware (if any). Called once before the first episode."""

    def reset(self) -> None:
        """A new episode starts."""

    @abc.abstractmethod
    def get_action(self, obs: Observation) -> Command:
        """The command for this control step."""

    @property
    def wants_images(self) -> bool:
        """Whether the next observation's camera images will be read. A device that reads them
        only now and then (a policy predicting a chunk every k steps) says so, and a rollout
        that records nothing renders only those steps: rendering is the simulation's largest cost."""
        return True

    @property
    def done(self) -> bool:
        """True once the device has nothing more to do this episode (a finished expert plan)."""
        return False

    def close(self) -> None:
        """Release the hardware."""
