"""The occluders the tracker knows in one cycle, by where they come from.

Four sources hide the target from a view (fig. 3's S1 minus S2): the static world's obstacles,
the operator's occlusion markers, the occluders the context features found (x_occ of eq. 28-30)
and the people seen this cycle (a person hides what stands behind them). The sensor model, the
view selection and the planner use all of them; the Occluded prediction (eq. 36) is about the
markers and the found occluders.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .people import PERSON_OCCLUDER
from .types import BoxOccluder, Occluder, SphereOccluder

__all__ = ["SceneOccluders"]


@dataclass(frozen=True)
class SceneOccluders:
    """The occluders of one cycle.

    Attributes:
        world: the static world's obstacles.
        markers: the operator's occlusion markers.
        estimated: occluders found by the context features.
        people: one box per person seen this cycle.
    """

    world: tuple[BoxOccluder, ...]
    markers: tuple[Occluder, ...] = ()
    estimated: tuple[SphereOccluder, ...] = ()
    people: tuple[BoxOccluder, ...] = ()

    @property
    def all(self) -> tuple[Occluder, ...]:
        """World obstacles, then markers, then found occluders, then people."""
        return self.world + self.markers + self.estimated + self.people

    def for_view(self, *, with_depth_image: bool) -> tuple[Occluder, ...]:
        """Occluders for judging the current view. With a depth image the static world is left
        out: the image itself shows every wall and piece of furniture in view (and testing them
        is most of the sensor model's cost)."""
        return self.markers + self.estimated + self.people if with_depth_image else self.all

    def occluder_points(self) -> np.ndarray:
        """(K, 3) x_occ of eq. 36: the centres of the markers and of the found occluders."""
        points = [np.asarray(o.center) for o in self.markers + self.estimated + self.people if o.name != PERSON_OCCLUDER]
        return np.array(points).reshape(-1, 3)
