"""People around the target: the person who took it, and people as occluders.

"Objects cannot move by themselves but only by nearby people" (section 1): while the target is
lost, the person seen near where it was last seen is taken as the one who has it
(:class:`TakerTracker`). The Disappearance prediction (eq. 37), the Search executor and the
planner use this person only; people elsewhere in the room had nothing to do with it. Every
person seen also hides what stands behind them (:func:`person_occluders`), for as long as they
stand in the line of sight: :class:`PersonTracks` gives each person seen a velocity, from which
the planner's action models (:mod:`tracker.action_models`) tell a passer-by from furniture.
"""

from __future__ import annotations

import numpy as np

from .config import AgentConfig
from .types import BoxOccluder

__all__ = ["TakerTracker", "PersonTracks", "person_occluders", "PERSON_OCCLUDER"]

PERSON_OCCLUDER = "person"
"""The name of the occluder boxes of :func:`person_occluders`: people move, the rest of a scene does not."""


def person_occluders(people: np.ndarray, cfg: AgentConfig) -> tuple[BoxOccluder, ...]:
    """One upright box per person seen (``person_radius`` x ``person_height``), standing on the floor."""
    r, h = cfg.person_radius, cfg.person_height
    return tuple(
        BoxOccluder(center=(float(p[0]), float(p[1]), h / 2), size=(2 * r, 2 * r, h), name=PERSON_OCCLUDER) for p in people
    )


class TakerTracker:
    """The person who may have taken the target, followed by nearest neighbour while it is lost.

    A person seen within ``taker_radius`` of where the target was last seen (confirmed by
    ``success_frames`` detections in a row) is taken as the one who has it, and followed from frame
    to frame by nearest neighbour, the gate growing at ``taker_speed``; unseen for more than
    ``taker_memory_s``, they are looked for (and re-associated) again.

    Args:
        cfg: the agent section (taker_radius, taker_speed, taker_memory_s).
    """

    def __init__(self, cfg: AgentConfig) -> None:
        self.cfg = cfg
        self._taker: np.ndarray | None = None
        self._taker_t = 0.0

    def update(self, people: np.ndarray, t: float, *, last_seen_point: np.ndarray | None, confirmed: bool) -> np.ndarray:
        """The taker after this frame's people: (1, 3), or (0, 3) when there is none.

        Args:
            people: (P, 3) persons detected this frame.
            t: frame time (s).
            last_seen_point: (3,) where the target was last seen (confirmed), or None.
            confirmed: the target is back (a confirmed re-detection): nobody has it.
        """
        cfg = self.cfg
        people = np.asarray(people, dtype=np.float64).reshape(-1, 3)
        if confirmed or last_seen_point is None:
            self._taker = None  # the target is back (a single, possibly false, detection is not enough)
            return np.zeros((0, 3))
        if len(people):
            if self._taker is None:
                d = np.hypot(*(people[:, :2] - last_seen_point[:2]).T)
                if d.min() <= cfg.taker_radius:
                    self._taker, self._taker_t = people[int(np.argmin(d))].copy(), t
            else:
                d = np.hypot(*(people[:, :2] - self._taker[:2]).T)
                gate = cfg.taker_radius + cfg.taker_speed * (t - self._taker_t)
                if d.min() <= gate:
                    self._taker, self._taker_t = people[int(np.argmin(d))].copy(), t
        if self._taker is None or t - self._taker_t > cfg.taker_memory_s:
            return np.zeros((0, 3))  # unseen for a while: scan for them again (and re-associate)
        return self._taker[None].copy()


class PersonTracks:
    """A velocity for every person seen, by nearest-neighbour association between frames.

    A person seen this frame is the one of the previous frame nearest to them within
    ``person_radius + taker_speed dt``; their velocity is the finite difference blended with
    weight ``velocity_smoothing`` into the previous one (zero for a new person).

    Args:
        cfg: the agent section (person_radius, taker_speed, velocity_smoothing).
    """

    def __init__(self, cfg: AgentConfig) -> None:
        self.cfg = cfg
        self._last = np.zeros((0, 6))
        self._last_t: float | None = None

    def update(self, people: np.ndarray, t: float) -> np.ndarray:
        """(P, 6) this frame's people: position (x, y, z) and velocity (vx, vy, vz) in ``map``."""
        cfg = self.cfg
        people = np.asarray(people, dtype=np.float64).reshape(-1, 3)
        out = np.zeros((len(people), 6))
        out[:, :3] = people
        dt = 0.0 if self._last_t is None else t - self._last_t
        if dt > 0.0 and len(people) and len(self._last):
            d = np.hypot(people[:, None, 0] - self._last[None, :, 0], people[:, None, 1] - self._last[None, :, 1])
            near = np.argmin(d, axis=1)
            match = d[np.arange(len(people)), near] <= cfg.person_radius + cfg.taker_speed * dt
            prev = self._last[near]
            a = cfg.velocity_smoothing
            v = (1.0 - a) * prev[:, 3:] + a * (people - prev[:, :3]) / dt
            out[:, 3:] = np.where(match[:, None], v, 0.0)
        self._last, self._last_t = out, t
        return out.copy()
