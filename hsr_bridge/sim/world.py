"""World model of the built-in simulator: a room of boxes and cylinders, targets, people, a robot.

A world file (``assets/worlds/*.toml``, format in ``hsr_bridge/sim/README.md``) describes the
initial state: one ``[target]``, or several named ``[[targets]]`` (the first is the one the
scenario scripts act on unless an action names another). The mutable part of the world
(movable boxes, the targets, people) lives in a
:class:`SceneState`; :meth:`World.primitives` turns a state into the list of geometric
primitives that the camera casts rays against, the base collides with, and
:meth:`World.meshes` draws.

Instance ids (the values of the label image):

* 0: nothing (no hit, or beyond range)
* 1: the floor
* 2 .. 1+S: static objects (room walls first, then ``[[static]]`` entries in file order)
* then one id per movable box, then one per target, then one per person (body and head share it)
* then one id per look-alike (a distractor that a detector may take for the target)

Every object has a ``surface`` (``"matte"``, ``"dark"`` or ``"shiny"``) that the depth camera's
dropout model reads (:mod:`.depth_noise`).

:attr:`World.instances` lists them with their name, kind and detector label.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from tracker.config import TrackerConfig
from tracker.types import BoxOccluder, RobotConfiguration, WorldMap

from .files import SimulationFileError, TableReader, read_toml, resolve_asset
from .geometry import Box, Cylinder, Primitive, Sphere, aabb, primitive_mesh

__all__ = [
    "InstanceKind",
    "Instance",
    "StaticObject",
    "MovableBox",
    "TargetSpec",
    "PersonSpec",
    "Lookalike",
    "Surface",
    "SURFACES",
    "SceneState",
    "World",
    "load_world",
    "track_world_targets",
    "NO_HIT_ID",
    "FLOOR_ID",
]

NO_HIT_ID = 0
FLOOR_ID = 1

InstanceKind = Literal["floor", "static", "movable", "target", "person", "lookalike"]

Surface = Literal["matte", "dark", "shiny"]
SURFACES: tuple[str, ...] = ("matte", "dark", "shiny")
"""Surface kinds: matte returns depth; dark (IR-absorbing) and shiny (specular) surfaces lose pixels."""

_KIND_LABEL: dict[str, str | None] = {"floor": None, "static": None, "movable": "object", "target": "target", "person": "person",
                                      "lookalike": "object"}
_DEFAULT_COLORS = {
    "floor": (150, 150, 140),
    "wall": (205, 200, 190),
    "static": (140, 110, 80),
    "movable": (190, 140, 60),
    "target": (30, 140, 220),
    "person": (200, 80, 70),
    "lookalike": (40, 130, 205),
}

_HEAD_CENTER_ABOVE_BODY = 0.9
"""A person's head centre sits this many head radii above the body's top (the head overlaps the body)."""

BASE_BLOCK_HEIGHT = 1.0
"""Objects whose bottom is below this height (m) block the base; higher ones (shelves) it passes under."""


@dataclass(frozen=True)
class Instance:
    """One entry of the label image.

    Attributes:
        id: its value in the label image.
        name: the world file's name.
        kind: what it is.
        label: the detector label it gets when detected and not confused (None = never detected).
        color: RGB.
        surface: depth-camera surface kind.
        height: physical height (m) of the whole object (a detector's apparent size); 0 for
            the floor and nothing.
        similarity: how much a look-alike resembles the target, in [0, 1]; 0 for anything else.
        target: the name a detector that tells targets apart gives a target (worlds of several
            targets); None for everything else and in a one-target world.
    """

    id: int
    name: str
    kind: InstanceKind
    label: str | None
    color: tuple[int, int, int]
    surface: Surface = "matte"
    height: float = 0.0
    similarity: float = 0.0
    target: str | None = None


@dataclass(frozen=True)
class StaticObject:
    """A wall or piece of furniture: a box or vertical cylinder that never moves."""

    name: str
    shape: Box | Cylinder
    color: tuple[int, int, int]
    surface: Surface = "matte"


@dataclass(frozen=True)
class MovableBox:
    """A box a scenario may slide around (an occluder)."""

    name: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    color: tuple[int, int, int]
    surface: Surface = "matte"


@dataclass(frozen=True)
class Lookalike:
    """A static distractor that resembles the target (a second bottle of a similar colour).

    The ideal detector never reports it; the realistic one reports it as ``"object"`` or, for a
    share of the time that grows with ``similarity``, as ``"target"`` (see :mod:`.realistic_detector`).
    """

    name: str
    shape: Box | Cylinder
    color: tuple[int, int, int]
    similarity: float = 1.0
    """How much it resembles the target, in [0, 1] (scales the detector's confusion probability)."""
    surface: Surface = "matte"


@dataclass(frozen=True)
class TargetSpec:
    """A tracked object, a bottle-sized vertical cylinder; ``position`` is its centre."""

    position: tuple[float, float, float]
    name: str = "target"
    radius: float = 0.035
    height: float = 0.25
    color: tuple[int, int, int] = _DEFAULT_COLORS["target"]
    surface: Surface = "matte"


@dataclass(frozen=True)
class PersonSpec:
    """A person: body cylinder from the floor to ``body_height`` with a head sphere on top."""

    name: str
    position: tuple[float, float]
    heading: float = 0.0
    radius: float = 0.2
    body_height: float = 1.5
    head_radius: float = 0.11
    speed: float = 0.8
    """Walking speed (m/s)."""
    color: tuple[int, int, int] = _DEFAULT_COLORS["person"]
    surface: Surface = "matte"

    @property
    def height(self) -> float:
        """Floor to the top of the head (m)."""
        return self.body_height + (1.0 + _HEAD_CENTER_ABOVE_BODY) * self.head_radius

    def primitives(self, xy) -> tuple[Cylinder, Sphere]:
        x, y = float(xy[0]), float(xy[1])
        body = Cylinder((x, y, 0.5 * self.body_height), self.radius, self.body_height)
        head = Sphere((x, y, self.body_height + _HEAD_CENTER_ABOVE_BODY * self.head_radius), self.head_radius)
        return body, head


@dataclass
class SceneState:
    """The mutable part of a world.

    Attributes:
        box_centers: (B, 3) centres of the movable boxes.
        target_centers: (T, 3) centres of the target cylinders, in the world's order.
        target_present: (T,) False while a scenario has hidden a target (it renders nowhere).
        people_xy: (P, 2) positions of the people.
        people_heading: (P,) headings (rad) of the people.
    """

    box_centers: np.ndarray
    target_centers: np.ndarray
    target_present: np.ndarray
    people_xy: np.ndarray
    people_heading: np.ndarray

    @property
    def target_center(self) -> np.ndarray:
        """(3,) centre of the first target (a view: writing into it moves the target)."""
        return self.target_centers[0]

    def copy(self) -> "SceneState":
        return SceneState(self.box_centers.copy(), self.target_centers.copy(), self.target_present.copy(),
                          self.people_xy.copy(), self.people_heading.copy())


@dataclass(frozen=True)
class World:
    """A simulated world as loaded from a world file (its initial state).

    Attributes:
        name: world name.
        bounds: (x_min, x_max, y_min, y_max) of the free floor (m); room walls lie just outside.
        statics: walls and furniture.
        movables: boxes scenarios may move.
        targets: the tracked objects (one, or several with distinct names).
        people: people (their start positions).
        robot_start: the robot's start configuration.
        lookalikes: distractors that resemble the target.
        look_at_target: start with the head pointed at the target.
        floor_color: RGB of the floor.
        source: the file it came from, if any.
    """

    name: str
    bounds: tuple[float, float, float, float]
    statics: tuple[StaticObject, ...]
    movables: tuple[MovableBox, ...]
    targets: tuple[TargetSpec, ...]
    people: tuple[PersonSpec, ...]
    robot_start: RobotConfiguration
    lookalikes: tuple[Lookalike, ...] = ()
    look_at_target: bool = True
    floor_color: tuple[int, int, int] = _DEFAULT_COLORS["floor"]
    source: Path | None = None
    instances: tuple[Instance, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        inst = [Instance(NO_HIT_ID, "none", "floor", None, (0, 0, 0)), Instance(FLOOR_ID, "floor", "floor", None, self.floor_color)]
        for s in self.statics:
            inst.append(Instance(len(inst), s.name, "static", None, s.color, s.surface, _shape_height(s.shape)))
        for m in self.movables:
            inst.append(Instance(len(inst), m.name, "movable", _KIND_LABEL["movable"], m.color, m.surface, float(m.size[2])))
        named = len(self.targets) > 1
        for t in self.targets:
            inst.append(Instance(len(inst), t.name, "target", "target", t.color, t.surface, float(t.height),
                                 target=t.name if named else None))
        for p in self.people:
            inst.append(Instance(len(inst), p.name, "person", "person", p.color, p.surface, p.height))
        for a in self.lookalikes:
            inst.append(Instance(len(inst), a.name, "lookalike", _KIND_LABEL["lookalike"], a.color, a.surface,
                                 _shape_height(a.shape), float(a.similarity)))
        object.__setattr__(self, "instances", tuple(inst))

    # -- ids -----------------------------------------------------------------------------------
    @property
    def first_movable_id(self) -> int:
        return 2 + len(self.statics)

    @property
    def target(self) -> TargetSpec:
        """The first target (the one of a one-target world)."""
        return self.targets[0]

    @property
    def target_id(self) -> int:
        """The first target's id; the others follow it."""
        return self.first_movable_id + len(self.movables)

    @property
    def first_person_id(self) -> int:
        return self.target_id + len(self.targets)

    def target_index(self, name: str) -> int:
        return self._index(self.targets, name, "target")

    @property
    def first_lookalike_id(self) -> int:
        return self.first_person_id + len(self.people)

    @property
    def num_ids(self) -> int:
        return len(self.instances)

    def box_index(self, name: str) -> int:
        return self._index(self.movables, name, "movable box")

    def person_index(self, name: str) -> int:
        return self._index(self.people, name, "person")

    def _index(self, items: tuple, name: str, what: str) -> int:
        """The position of the item called ``name``; KeyError naming the world's ``what`` names otherwise."""
        for i, item in enumerate(items):
            if item.name == name:
                return i
        raise KeyError(f"world {self.name!r} has no {what} {name!r} (has {[item.name for item in items]})")

    # -- state and primitives ------------------------------------------------------------------
    def initial_state(self) -> SceneState:
        return SceneState(
            box_centers=np.array([m.center for m in self.movables], dtype=np.float64).reshape(-1, 3),
            target_centers=np.array([t.position for t in self.targets], dtype=np.float64).reshape(-1, 3),
            target_present=np.ones(len(self.targets), dtype=bool),
            people_xy=np.array([p.position for p in self.people], dtype=np.float64).reshape(-1, 2),
            people_heading=np.array([p.heading for p in self.people], dtype=np.float64),
        )

    def static_primitives(self) -> list[tuple[int, Primitive]]:
        """Walls, furniture and look-alikes: everything that never moves."""
        out: list[tuple[int, Primitive]] = [(2 + i, s.shape) for i, s in enumerate(self.statics)]
        return out + [(self.first_lookalike_id + i, a.shape) for i, a in enumerate(self.lookalikes)]

    def dynamic_primitives(self, state: SceneState) -> list[tuple[int, Primitive]]:
        out: list[tuple[int, Primitive]] = []
        for i, m in enumerate(self.movables):
            out.append((self.first_movable_id + i, Box(tuple(map(float, state.box_centers[i])), m.size)))
        for i, t in enumerate(self.targets):
            if state.target_present[i]:
                out.append((self.target_id + i, Cylinder(tuple(map(float, state.target_centers[i])), t.radius, t.height)))
        for i, p in enumerate(self.people):
            body, head = p.primitives(state.people_xy[i])
            out.append((self.first_person_id + i, body))
            out.append((self.first_person_id + i, head))
        return out

    def primitives(self, state: SceneState | None = None) -> list[tuple[int, Primitive]]:
        """(instance id, primitive) for everything but the floor, in the given (or initial) state."""
        state = state or self.initial_state()
        return self.static_primitives() + self.dynamic_primitives(state)

    def meshes(self, state: SceneState | None = None) -> list[tuple[str, object, tuple[int, int, int]]]:
        """(name, trimesh.Trimesh, rgb) per instance, built from :meth:`primitives` (same source
        as the ray caster). Names: ``floor``, ``static/<n>``, ``movable/<n>``, ``target`` (or ``target/<n>``
        for each of several), ``person/<n>``,
        ``lookalike/<n>``.
        """
        import trimesh

        x0, x1, y0, y1 = self.bounds
        floor = trimesh.creation.box(extents=(x1 - x0, y1 - y0, 0.01))
        floor.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, -0.005))
        out: list[tuple[str, object, tuple[int, int, int]]] = [("floor", floor, self.floor_color)]
        by_id: dict[int, list] = {}
        for iid, prim in self.primitives(state):
            by_id.setdefault(iid, []).append(primitive_mesh(prim))
        for iid, meshes in by_id.items():
            inst = self.instances[iid]
            prefix = {"static": "static/", "movable": "movable/", "person": "person/",
                      "target": "target/" if inst.target is not None else "", "lookalike": "lookalike/"}[inst.kind]
            mesh = meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
            out.append((f"{prefix}{inst.name}", mesh, inst.color))
        return out

    def world_map(self) -> WorldMap:
        """What the tracker may know: the floor bounds and the static obstacles as boxes
        (cylinders as their bounding boxes); look-alikes are not on the map."""
        obstacles = []
        for s in self.statics:
            lo, hi = aabb(s.shape)
            obstacles.append(BoxOccluder(center=tuple(map(float, (lo + hi) / 2)), size=tuple(map(float, hi - lo)), name=s.name))
        return WorldMap(bounds=self.bounds, obstacles=tuple(obstacles))

    def static_footprints(self, *, max_bottom: float = BASE_BLOCK_HEIGHT) -> tuple[np.ndarray, np.ndarray]:
        """2D obstacles of the static world (furniture and look-alikes): (R, 4) rectangles and (C, 3) circles."""
        rects, circles = [], []
        for shape in [s.shape for s in self.statics] + [a.shape for a in self.lookalikes]:
            lo, hi = aabb(shape)
            if lo[2] >= max_bottom:
                continue
            if isinstance(shape, Cylinder):
                circles.append((shape.center[0], shape.center[1], shape.radius))
            else:
                rects.append((lo[0], hi[0], lo[1], hi[1]))
        return np.array(rects, dtype=np.float64).reshape(-1, 4), np.array(circles, dtype=np.float64).reshape(-1, 3)

    def support_height(self, xy, state: SceneState | None = None, *, reach: float = 1.3, exclude_box: int | None = None) -> float:
        """Height (m) of the highest surface below ``reach`` under point xy: a table top, a box
        top, or the floor (0)."""
        x, y = float(xy[0]), float(xy[1])
        best = 0.0
        prims: list[Primitive] = [s.shape for s in self.statics]
        if state is not None:
            prims += [Box(tuple(state.box_centers[i]), m.size) for i, m in enumerate(self.movables) if i != exclude_box]
        for p in prims:
            lo, hi = aabb(p)
            if hi[2] > reach:
                continue
            if isinstance(p, Cylinder):
                inside = (x - p.center[0]) ** 2 + (y - p.center[1]) ** 2 <= p.radius ** 2
            else:
                inside = lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]
            if inside:
                best = max(best, float(hi[2]))
        return best

    def blocked_by_tall(self, xy, margin: float, *, reach: float = 1.3) -> bool:
        """True if a disc of radius ``margin`` at xy overlaps something taller than ``reach``
        (a wall, a shelf) or leaves the floor bounds."""
        x, y = float(xy[0]), float(xy[1])
        x0, x1, y0, y1 = self.bounds
        if not (x0 + margin <= x <= x1 - margin and y0 + margin <= y <= y1 - margin):
            return True
        for s in self.statics:
            lo, hi = aabb(s.shape)
            if hi[2] <= reach:
                continue
            if lo[0] - margin <= x <= hi[0] + margin and lo[1] - margin <= y <= hi[1] + margin:
                return True
        return False

    def free_for_person(self, xy, radius: float) -> bool:
        """True if a person of this radius can stand at xy (inside bounds, clear of furniture)."""
        x0, x1, y0, y1 = self.bounds
        if not (x0 + radius <= xy[0] <= x1 - radius and y0 + radius <= xy[1] <= y1 - radius):
            return False
        from .geometry import footprint_clearance

        rects, circles = self.static_footprints()
        return footprint_clearance(xy, radius, rects, circles) >= 0.0

    def with_robot_start(self, q: RobotConfiguration) -> "World":
        return replace(self, robot_start=q)


def track_world_targets(config: TrackerConfig, world: World) -> TrackerConfig:
    """``config`` tracking ``world``'s targets by their names (see :meth:`TrackerConfig.tracking`)."""
    return config.tracking([t.name for t in world.targets])


def _shape_height(shape: Primitive) -> float:
    lo, hi = aabb(shape)
    return float(hi[2] - lo[2])


# ---------------------------------------------------------------------------------------------
# Loading


def _room_walls(bounds, height: float, thickness: float, color) -> list[StaticObject]:
    x0, x1, y0, y1 = bounds
    t = thickness
    w, d = x1 - x0, y1 - y0
    return [
        StaticObject("wall_south", Box(((x0 + x1) / 2, y0 - t / 2, height / 2), (w + 2 * t, t, height)), color),
        StaticObject("wall_north", Box(((x0 + x1) / 2, y1 + t / 2, height / 2), (w + 2 * t, t, height)), color),
        StaticObject("wall_west", Box((x0 - t / 2, (y0 + y1) / 2, height / 2), (t, d, height)), color),
        StaticObject("wall_east", Box((x1 + t / 2, (y0 + y1) / 2, height / 2), (t, d, height)), color),
    ]


def _parse_world(path: Path, data: dict) -> World:
    top = TableReader(path, data)
    name = top.string("name", path.stem)
    bounds = top.vector("bounds", 4)
    if not (bounds[0] < bounds[1] and bounds[2] < bounds[3]):
        top.fail("bounds", f"expected [x_min, x_max, y_min, y_max] with min < max, got {list(bounds)}")
    floor_color = top.color("floor_color", _DEFAULT_COLORS["floor"])

    statics: list[StaticObject] = []
    room = top.table("room", {})
    if room.boolean("walls", True):
        statics += _room_walls(bounds, room.number("wall_height", 2.5, positive=True),
                               room.number("wall_thickness", 0.1, positive=True), room.color("wall_color", _DEFAULT_COLORS["wall"]))
    else:
        for k in ("wall_height", "wall_thickness", "wall_color"):
            room.raw(k, None)
    room.finish()

    names: set[str] = {s.name for s in statics}

    def unique_name(t: TableReader) -> str:
        nm = t.string("name")
        if nm in names:
            t.fail("name", f"duplicate name {nm!r}")
        names.add(nm)
        return nm

    def shape_of(t: TableReader, default: str | None = None) -> Box | Cylinder:
        shapes = ("box", "cylinder")
        shape_kind = t.string("shape", choices=shapes) if default is None else t.string("shape", default, choices=shapes)
        center = t.vector("center", 3)
        if shape_kind == "box":
            return Box(center, t.vector("size", 3, positive=True))
        return Cylinder(center, t.number("radius", positive=True), t.number("height", positive=True))

    def surface_of(t: TableReader) -> Surface:
        return t.string("surface", "matte", choices=SURFACES)  # type: ignore[return-value]

    for t in top.tables("static", []):
        nm = unique_name(t)
        statics.append(StaticObject(nm, shape_of(t), t.color("color", _DEFAULT_COLORS["static"]), surface_of(t)))
        t.finish()

    movables: list[MovableBox] = []
    for t in top.tables("movable", []):
        nm = unique_name(t)
        movables.append(MovableBox(nm, t.vector("center", 3), t.vector("size", 3, positive=True),
                                   t.color("color", _DEFAULT_COLORS["movable"]), surface_of(t)))
        t.finish()

    def target_of(tt: TableReader, name: str) -> TargetSpec:
        spec = TargetSpec(
            position=tt.vector("position", 3),
            name=name,
            radius=tt.number("radius", 0.035, positive=True),
            height=tt.number("height", 0.25, positive=True),
            color=tt.color("color", _DEFAULT_COLORS["target"]),
            surface=surface_of(tt),
        )
        tt.finish()
        return spec

    if top.has("targets"):
        if top.has("target"):
            top.fail("target", "give one [target] or several [[targets]], not both")
        targets = [target_of(t, unique_name(t)) for t in top.tables("targets")]
        if not targets:
            top.fail("targets", "expected at least one [[targets]] entry")
    else:
        targets = [target_of(top.table("target"), "target")]

    people: list[PersonSpec] = []
    for t in top.tables("people", []):
        nm = unique_name(t)
        people.append(PersonSpec(
            name=nm,
            position=t.vector("position", 2),
            heading=t.number("heading", 0.0),
            radius=t.number("radius", 0.2, positive=True),
            body_height=t.number("body_height", 1.5, positive=True),
            head_radius=t.number("head_radius", 0.11, positive=True),
            speed=t.number("speed", 0.8, positive=True),
            color=t.color("color", _DEFAULT_COLORS["person"]),
            surface=surface_of(t),
        ))
        t.finish()

    lookalikes: list[Lookalike] = []
    for t in top.tables("lookalikes", []):
        nm = unique_name(t)
        lookalikes.append(Lookalike(nm, shape_of(t, "cylinder"), t.color("color", _DEFAULT_COLORS["lookalike"]),
                                    similarity=t.number("similarity", 1.0, min=0.0, max=1.0), surface=surface_of(t)))
        t.finish()

    rt = top.table("robot")
    q = rt.vector("start", 5, None) if rt.has("start") else None
    if q is None:
        xyth = rt.vector("pose", 3)
        q = (*xyth, 0.0, 0.0)
    x0, x1, y0, y1 = bounds
    if not (x0 <= q[0] <= x1 and y0 <= q[1] <= y1):
        rt.fail("start" if rt.has("start") else "pose", f"robot start ({q[0]}, {q[1]}) lies outside bounds {list(bounds)}")
    look = rt.boolean("look_at_target", True)
    rt.finish()
    top.finish()
    return World(name=name, bounds=bounds, statics=tuple(statics), movables=tuple(movables), targets=tuple(targets),
                 people=tuple(people), robot_start=RobotConfiguration(*q), lookalikes=tuple(lookalikes), look_at_target=look,
                 floor_color=floor_color, source=path)


def load_world(path: str | Path) -> World:
    """Load a world file; a bare name like ``"lab"`` means ``assets/worlds/lab.toml``.

    Raises:
        SimulationFileError: the file is missing or malformed; the message names file and field.
    """
    p = resolve_asset(path, "worlds")
    data = read_toml(p)
    try:
        return _parse_world(p, data)
    except SimulationFileError:
        raise
    except (TypeError, ValueError) as err:  # pragma: no cover - defensive
        raise SimulationFileError(f"{p.name}: {err}") from None
