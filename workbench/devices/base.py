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
    def reads_images(self) -> bool:
        """Whether the next `get_action` call reads the observation's camera images (the keyboard,
        the 3D mouse and the experts never do; a policy does when it predicts a chunk). A rollout
        that records nothing renders only those steps, and the teleop window need not wait for a
        frame's images before stepping on: rendering is the simulation's largest cost."""
        return False

    @property
    def done(self) -> bool:
        """True once the device has nothing more to do this episode (a finished expert plan)."""
        return False

    def close(self) -> None:
        """Release the hardware."""
