"""People around the target: the person who took it, and people as occluders.

"Objects cannot move by themselves but only by nearby people" (section 1): while the target is
lost, the person seen near where it was last seen is taken as the one who has it
(:class:`TakerTracker`). The Disappearance prediction (eq. 37), the Search executor and the
planner use this person only; people elsewhere in the room had nothing to do with it. Every
person seen also hides what stands behind them (:func:`person_occluders`).
"""

from __future__ import annotations

import numpy as np

from .config import AgentConfig
from .types import BoxOccluder

__all__ = ["TakerTracker", "person_occluders"]


def person_occluders(people: np.ndarray, cfg: AgentConfig) -> tuple[BoxOccluder, ...]:
    """One upright box per person seen (``person_radius`` x ``person_height``), standing on the floor."""
    r, h = cfg.person_radius, cfg.person_height
    return tuple(
        BoxOccluder(center=(float(p[0]), float(p[1]), h / 2), size=(2 * r, 2 * r, h), name="person") for p in people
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
