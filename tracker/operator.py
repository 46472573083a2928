"""Operator inputs: occlusion markers, action overrides, teleoperation and their log.

Inputs may come from any thread (the dashboard, a ROS callback). Each is validated at once (a
bad one raises :class:`~tracker.types.InvalidInputError` and changes nothing), queued under a
lock, and applied by the agent at the start of its next cycle, where it is also logged.
Occlusion markers are the exception: they are visible to the dashboard at once and used by the
estimator from the next cycle.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .config import AgentConfig
from .snapshot import Override
from .types import Action, BoxOccluder, Command, InvalidInputError, Occluder, SphereOccluder, WorldMap

__all__ = ["OperatorEvent", "OperatorInputs", "OVERRIDE_ACTIONS"]

OVERRIDE_ACTIONS: dict[str, Action] = {"track": Action.TRACK, "search": Action.SEARCH, "active_move": Action.ACTIVE_MOVE}
"""The overrides that replace the planner's action (besides ``auto`` and ``stop``)."""

_OVERRIDES = ("auto", *OVERRIDE_ACTIONS, "stop")


@dataclass(frozen=True)
class OperatorEvent:
    """An operator input as it was applied: wall-clock time, agent time, kind and detail."""

    wall_time: float
    t: float
    kind: str
    detail: str


class OperatorInputs:
    """The operator's markers, override and teleop command, and the queue that applies them.

    Args:
        cfg: the agent section (``marker_min_robot_distance``).
        world: the static world (markers must lie inside its bounds).

    Attributes:
        log: every input applied so far, in order.
        override: the action override in force ("auto" when the planner decides).
        command_override: the teleop command in force, or None.
    """

    def __init__(self, cfg: AgentConfig, world: WorldMap) -> None:
        self.cfg = cfg
        self.world = world
        self.log: list[OperatorEvent] = []
        self.override: Override = "auto"
        self.command_override: Command | None = None
        self._lock = threading.Lock()
        self._pending: list[Callable[[], None]] = []
        self._markers: dict[str, Occluder] = {}
        self._marker_counter = 0
        self._t = 0.0
        self._robot_xy: np.ndarray | None = None

    # ------------------------------------------------------------------ the agent's side
    def begin_cycle(self) -> list[str]:
        """Apply the queued inputs in order, log them; returns the kinds applied."""
        with self._lock:
            pending, self._pending = self._pending, []
        kinds = []
        for apply in pending:
            kinds.append(apply())
        return kinds

    def note_robot(self, t: float | None, q: np.ndarray | None) -> None:
        """The agent's time and the robot's configuration (markers may not land on the robot);
        None for both after a reset, before the next frame."""
        self._t = 0.0 if t is None else t
        self._robot_xy = None if q is None else np.asarray(q[:2], dtype=np.float64)

    @property
    def markers(self) -> tuple[Occluder, ...]:
        """The occlusion markers in force."""
        with self._lock:
            return tuple(self._markers.values())

    # ------------------------------------------------------------------ the operator's side
    def queue(self, kind: str, detail: str, fn: Callable[[], None]) -> None:
        """Run ``fn`` at the start of the next cycle and log it as (kind, detail)."""
        t = self._t

        def apply() -> str:
            fn()
            self.log.append(OperatorEvent(time.time(), t, kind, detail))
            return kind

        with self._lock:
            self._pending.append(apply)

    def add_marker(self, occluder: Occluder) -> str:
        """Add an occlusion marker; returns its (unique) name.

        Raises:
            InvalidInputError: non-finite, outside the world, or on top of the robot.
        """
        self._validate_marker(occluder)
        with self._lock:
            name = occluder.name
            if name in self._markers or not name:
                self._marker_counter += 1
                name = f"marker{self._marker_counter}"
            occ = type(occluder)(**{**occluder.__dict__, "name": name})
            self._markers[name] = occ
        self.queue("add_occluder", f"{name} at {tuple(round(c, 3) for c in occ.center)}", lambda: None)
        return name

    def remove_marker(self, name: str) -> None:
        with self._lock:
            if name not in self._markers:
                raise InvalidInputError(f"no occlusion marker named {name!r}")
            del self._markers[name]
        self.queue("remove_occluder", name, lambda: None)

    def move_marker(self, name: str, center: tuple[float, float, float]) -> None:
        with self._lock:
            if name not in self._markers:
                raise InvalidInputError(f"no occlusion marker named {name!r}")
            old = self._markers[name]
        moved = type(old)(**{**old.__dict__, "center": tuple(float(c) for c in center)})
        self._validate_marker(moved)
        with self._lock:
            self._markers[name] = moved
        self.queue("move_occluder", f"{name} to {tuple(round(float(c), 3) for c in center)}", lambda: None)

    def set_override(self, override: Override) -> None:
        """Replace the planner's action ("track", "search", "active_move"), hold still ("stop"), or "auto"."""
        if override not in _OVERRIDES:
            raise InvalidInputError(f"action override must be auto, track, search, active_move or stop, got {override!r}")

        def apply() -> None:
            self.override = override

        self.queue("override", override, apply)

    def set_command_override(self, command: Command | None) -> None:
        """Teleoperation: send this command instead of the executor's (None gives control back)."""
        if command is not None:
            vals = [command.vx, command.vy, command.wz] + [v for v in (command.pan, command.tilt) if v is not None]
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
                raise InvalidInputError(f"teleop command has a non-finite value: {command!r}")

        def apply() -> None:
            self.command_override = command

        self.queue("teleop", "release" if command is None else f"{command}", apply)

    def _validate_marker(self, occluder: Occluder) -> None:
        center = np.asarray(occluder.center, dtype=np.float64)
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise InvalidInputError(f"occlusion marker: centre must be 3 finite numbers, got {occluder.center!r}")
        if isinstance(occluder, BoxOccluder):
            size = np.asarray(occluder.size, dtype=np.float64)
            if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0) or np.any(size > 10):
                raise InvalidInputError(f"occlusion marker: box size must be 3 positive numbers up to 10 m, got {occluder.size!r}")
            extent = float(np.max(size)) / 2
        elif isinstance(occluder, SphereOccluder):
            r = occluder.radius
            if not (isinstance(r, (int, float)) and math.isfinite(r) and 0 < r <= 5):
                raise InvalidInputError(f"occlusion marker: sphere radius must be in (0, 5] m, got {r!r}")
            extent = float(r)
        else:
            raise InvalidInputError(f"occlusion marker: unsupported type {type(occluder).__name__}")
        x0, x1, y0, y1 = self.world.bounds
        if not (x0 <= center[0] <= x1 and y0 <= center[1] <= y1):
            raise InvalidInputError(
                f"occlusion marker at ({center[0]:.2f}, {center[1]:.2f}) is outside the world "
                f"[{x0}, {x1}] x [{y0}, {y1}]"
            )
        if self._robot_xy is not None:
            d = float(np.hypot(center[0] - self._robot_xy[0], center[1] - self._robot_xy[1]))
            if d < self.cfg.marker_min_robot_distance + extent:
                raise InvalidInputError(f"occlusion marker at ({center[0]:.2f}, {center[1]:.2f}) would overlap the robot")
