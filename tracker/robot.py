"""The small protocol through which the agent talks to any robot (simulated, ROS 2, replayed)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from .types import Command, Frame

__all__ = ["Robot"]


@runtime_checkable
class Robot(Protocol):
    """What the agent needs from a robot.

    ``observe`` returns the newest perception frame, or None when no new frame has arrived
    since the last call. ``command`` sends one command; the robot applies its own limits too.
    """

    def observe(self) -> Frame | None: ...

    def command(self, command: Command) -> None: ...
