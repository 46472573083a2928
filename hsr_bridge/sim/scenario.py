"""Scenario files: which world, how long, where things start, and the disturbance script.

A scenario (``assets/scenarios/*.toml``, format in ``hsr_bridge/sim/README.md``) lists events.
Each event has a trigger (``when``: absolute time, time after another event, "the robot has
truly seen the target for N s", with an optional maximum wait) and an action (``do``: walk,
carry the target away, slide a box between robot and target, whisk the target around the
robot, ...). Numbers may be randomised with ``{ uniform = [lo, hi] }`` or ``{ choice = [...] }``;
they are drawn from the simulator's seeded generator when the event fires. A ``[mixed]``
section instead draws an endless random sequence of disturbances. A ``[sensing]`` table picks
the sensing profile and overrides its parameters (:mod:`.sensing`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from .files import RandomValue, SimulationFileError, TableReader, read_toml, resolve_asset
from .sensing import SensingSpec
from .world import World, load_world

__all__ = [
    "ActionKind",
    "ACTION_KINDS",
    "ActionSpec",
    "Trigger",
    "EventSpec",
    "MixedSpec",
    "StartSpec",
    "Scenario",
    "load_scenario",
    "parse_action",
    "check_scenario_world",
]

ActionKind = Literal["walk", "pick_up", "put_down", "carry_away", "slide_box", "move_box", "orbit_target",
                     "move_target", "hide_target", "show_target", "pass_by"]
ACTION_KINDS: tuple[str, ...] = ("walk", "pick_up", "put_down", "carry_away", "slide_box", "move_box",
                                 "orbit_target", "move_target", "hide_target", "show_target", "pass_by")
_TARGET_ACTIONS = ("pick_up", "put_down", "carry_away", "slide_box", "orbit_target", "move_target", "hide_target",
                   "show_target")
"""The actions that act on a target (``target = "<name>"``; the world's first by default)."""


@dataclass(frozen=True)
class ActionSpec:
    """One scripted action; ``params`` holds its parsed fields (RandomValue for numbers)."""

    kind: str
    params: dict[str, Any]

    def describe(self) -> str:
        bits = [f"{k}={v}" for k, v in self.params.items() if isinstance(v, str)]
        return f"{self.kind}({', '.join(bits)})"


@dataclass(frozen=True)
class Trigger:
    """When an event fires. All given conditions must hold, measured from when the event is
    armed (at t = 0, or when the ``after`` event has finished); ``max_wait_s`` fires it anyway.

    Attributes:
        at_s: absolute simulation time.
        after: name of an event that must have finished first.
        delay_s: seconds after arming.
        tracking_for_s: the target has been truly visible for this long without a break.
        max_wait_s: fire at most this long after arming even if the conditions do not hold.
    """

    at_s: float | None = None
    after: str | None = None
    delay_s: RandomValue = RandomValue.fixed(0.0)
    tracking_for_s: RandomValue | None = None
    max_wait_s: float | None = None


@dataclass(frozen=True)
class EventSpec:
    name: str
    when: Trigger
    action: ActionSpec


@dataclass(frozen=True)
class MixedSpec:
    """Endless random disturbances: after ``start_after_s``, repeatedly wait until the robot has
    tracked for ``tracking_for_s`` (or ``max_wait_s`` passed), then run one disturbance drawn
    with the given weights."""

    start_after_s: RandomValue
    tracking_for_s: RandomValue
    max_wait_s: float
    disturbances: tuple[tuple[str, float, ActionSpec], ...]  # (label, weight, action)


@dataclass(frozen=True)
class StartSpec:
    """Randomisation of the start state (uniform offsets in [-j, j])."""

    target_jitter_m: float = 0.0
    robot_jitter_m: float = 0.0
    robot_yaw_jitter_deg: float = 0.0
    people_jitter_m: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario file.

    Attributes:
        name: scenario name.
        world: world name or path (resolved like :func:`load_world`).
        duration_s: episode length (``inf`` for endless runs).
        description: one line for reports.
        start: start-state randomisation.
        events: scripted events.
        mixed: random disturbance generator, or None.
        sensing: the ``[sensing]`` table (profile and overrides), or None (the simulator's default).
        source: the file it came from.
    """

    name: str
    world: str
    duration_s: float
    description: str = ""
    start: StartSpec = field(default_factory=StartSpec)
    events: tuple[EventSpec, ...] = ()
    mixed: MixedSpec | None = None
    sensing: SensingSpec | None = None
    source: Path | None = None

    @classmethod
    def empty(cls, world: str = "lab", duration_s: float = math.inf) -> "Scenario":
        """No disturbances (a static world)."""
        return cls(name="static", world=world, duration_s=duration_s)


def _opt_random(t: TableReader, name: str, default: RandomValue | None, **kw) -> RandomValue | None:
    if t.has(name):
        return t.random(name, **kw)
    t.raw(name, None)
    return default


def parse_action(t: TableReader, world: World) -> ActionSpec:
    """Parse the action fields of an event table (``do`` and its parameters)."""
    kind = t.string("do", choices=ACTION_KINDS)
    p: dict[str, Any] = {}

    def person() -> None:
        nm = t.string("person")
        if nm not in [x.name for x in world.people]:
            t.fail("person", f"world {world.name!r} has no person {nm!r} (has {[x.name for x in world.people]})")
        p["person"] = nm
        p["speed_mps"] = _opt_random(t, "speed_mps", None, min=0.05, max=3.0)

    def box() -> None:
        nm = t.string("box")
        if nm not in [x.name for x in world.movables]:
            t.fail("box", f"world {world.name!r} has no movable box {nm!r} (has {[x.name for x in world.movables]})")
        p["box"] = nm

    if kind in _TARGET_ACTIONS and t.has("target"):  # which target it acts on: the world's first unless named
        names = [x.name for x in world.targets]
        nm = t.string("target")
        if nm not in names:
            t.fail("target", f"world {world.name!r} has no target {nm!r} (has {names})")
        p["target"] = nm

    if kind == "walk":
        person()
        p["waypoints"] = t.points("waypoints", 2)
    elif kind == "pick_up":
        person()
        p["pickup_s"] = t.random("pickup_s", 1.0, min=0.0)
    elif kind == "put_down":
        person()
        p["waypoints"] = t.points("waypoints", 2) if t.has("waypoints") else t.raw("waypoints", ())
        p["putdown_s"] = t.random("putdown_s", 1.0, min=0.0)
    elif kind == "carry_away":
        person()
        p["distance_m"] = t.random("distance_m", {"uniform": [2.0, 4.0]}, min=0.3)
        p["region"] = t.vector("region", 4) if t.has("region") else t.raw("region", None)
        p["away_from_view"] = t.boolean("away_from_view", False)
        p["pickup_s"] = t.random("pickup_s", 1.0, min=0.0)
        p["putdown_s"] = t.random("putdown_s", 1.0, min=0.0)
    elif kind == "slide_box":
        box()
        p["gap_m"] = t.random("gap_m", 0.35, min=0.05)
        p["speed_mps"] = t.random("speed_mps", 0.5, min=0.01)
    elif kind == "move_box":
        box()
        p["to"] = t.vector("to", 3)
        p["speed_mps"] = t.random("speed_mps", 0.5, min=0.01)
    elif kind == "orbit_target":
        p["angle_deg"] = t.random("angle_deg", {"uniform": [60.0, 120.0]}, min=0.0, max=180.0)
        p["speed_mps"] = t.random("speed_mps", 1.0, min=0.05)
        p["direction"] = t.string("direction", "random", choices=("random", "left", "right"))
        p["distance_jitter_m"] = t.random("distance_jitter_m", 0.0, min=0.0)
    elif kind == "move_target":
        p["to"] = t.vector("to", 3)
        p["speed_mps"] = t.random("speed_mps", 1.0, min=0.01)
    elif kind == "pass_by":
        names = t.raw("people")
        if not isinstance(names, (list, tuple)) or not names or not all(isinstance(n, str) for n in names):
            t.fail("people", f"expected a non-empty list of person names, got {names!r}")
        known = [x.name for x in world.people]
        for nm in names:
            if nm not in known:
                t.fail("people", f"world {world.name!r} has no person {nm!r} (has {known})")
        if len(set(names)) != len(names):
            t.fail("people", f"names must be unique, got {list(names)}")
        p["people"] = tuple(names)
        lane = t.points("lane", 2)
        if len(lane) != 2:
            t.fail("lane", f"expected the walkway's two ends [[x0, y0], [x1, y1]], got {len(lane)} points")
        if math.hypot(lane[1][0] - lane[0][0], lane[1][1] - lane[0][1]) < 0.5:
            t.fail("lane", f"the walkway's ends must be at least 0.5 m apart, got {[list(q) for q in lane]}")
        p["lane"] = lane
        p["interval_s"] = t.random("interval_s", {"uniform": [4.0, 10.0]}, min=0.1)
        p["speed_mps"] = t.random("speed_mps", {"uniform": [1.0, 1.6]}, min=0.05, max=3.0)
        p["offset_m"] = t.random("offset_m", 0.0, min=-2.0, max=2.0)
        p["passes"] = t.integer("passes", 0, min=0)
    return ActionSpec(kind, p)


def _parse_trigger(t: TableReader, names: set[str]) -> Trigger:
    at = t.number("at_s", None, min=0.0) if t.has("at_s") else t.raw("at_s", None)
    after = t.string("after") if t.has("after") else t.raw("after", None)
    if after is not None and after not in names:
        t.fail("after", f"no earlier event named {after!r} (have {sorted(names)})")
    delay = t.random("delay_s", 0.0, min=0.0)
    tracking = _opt_random(t, "tracking_for_s", None, min=0.0)
    max_wait = t.number("max_wait_s", None, min=0.0) if t.has("max_wait_s") else t.raw("max_wait_s", None)
    t.finish()
    return Trigger(at_s=at, after=after, delay_s=delay, tracking_for_s=tracking, max_wait_s=max_wait)


def _parse_scenario(path: Path, data: dict) -> Scenario:
    top = TableReader(path, data)
    name = top.string("name", path.stem)
    world_name = top.string("world")
    try:
        world = load_world(world_name)
    except SimulationFileError as err:
        top.fail("world", f"cannot load world {world_name!r}: {err}")
    duration = top.duration("duration_s")
    description = top.string("description", "")
    sensing = None
    if top.has("sensing"):
        try:
            sensing = SensingSpec.from_table(top.raw("sensing"))
        except ValueError as err:
            raise SimulationFileError(f"{path.name}: {err}") from None
    else:
        top.raw("sensing", None)

    st = top.table("start", {})
    start = StartSpec(
        target_jitter_m=st.number("target_jitter_m", 0.0, min=0.0),
        robot_jitter_m=st.number("robot_jitter_m", 0.0, min=0.0),
        robot_yaw_jitter_deg=st.number("robot_yaw_jitter_deg", 0.0, min=0.0),
        people_jitter_m=st.number("people_jitter_m", 0.0, min=0.0),
    )
    st.finish()

    events: list[EventSpec] = []
    names: set[str] = set()
    for t in top.tables("events", []):
        nm = t.string("name", f"event{len(events)}")
        if nm in names:
            t.fail("name", f"duplicate event name {nm!r}")
        when = _parse_trigger(t.table("when", {}), names)
        action = parse_action(t, world)
        t.finish()
        names.add(nm)
        events.append(EventSpec(nm, when, action))

    mixed = None
    if top.has("mixed"):
        mt = top.table("mixed")
        dist = []
        for d in mt.tables("disturbances"):
            label = d.string("label", d.data.get("do", "disturbance") if isinstance(d.data.get("do"), str) else "disturbance")
            weight = d.number("weight", 1.0, positive=True)
            dist.append((label, weight, parse_action(d, world)))
            d.finish()
        if not dist:
            mt.fail("disturbances", "needs at least one disturbance")
        mixed = MixedSpec(
            start_after_s=mt.random("start_after_s", 3.0, min=0.0),
            tracking_for_s=mt.random("tracking_for_s", {"uniform": [3.0, 8.0]}, min=0.0),
            max_wait_s=mt.number("max_wait_s", 60.0, positive=True),
            disturbances=tuple(dist),
        )
        mt.finish()
    top.finish()
    return Scenario(name=name, world=world_name, duration_s=duration, description=description, start=start,
                    events=tuple(events), mixed=mixed, sensing=sensing, source=path)


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario file; a bare name like ``"occlusion"`` means ``assets/scenarios/occlusion.toml``.

    The named world is loaded too, to check that every person and box the script names exists.

    Raises:
        SimulationFileError: missing or malformed file; the message names the file and the field.
    """
    p = resolve_asset(path, "scenarios")
    return _parse_scenario(p, read_toml(p))


def check_scenario_world(scenario: Scenario, world: World) -> None:
    """Raise SimulationFileError if the scenario names a person or box the world lacks
    (when a scenario is run in a world other than the one it names)."""
    src = scenario.source.name if scenario.source is not None else scenario.name
    actions = [(f"events[{i}]", e.action) for i, e in enumerate(scenario.events)]
    if scenario.mixed is not None:
        actions += [(f"mixed.disturbances[{i}]", a) for i, (_, _, a) in enumerate(scenario.mixed.disturbances)]
    people = {p.name for p in world.people}
    boxes = {m.name for m in world.movables}
    for where, a in actions:
        if "person" in a.params and a.params["person"] not in people:
            raise SimulationFileError(f"{src}: {where}.person: world {world.name!r} has no person {a.params['person']!r}")
        for nm in a.params.get("people", ()):
            if nm not in people:
                raise SimulationFileError(f"{src}: {where}.people: world {world.name!r} has no person {nm!r}")
        if "box" in a.params and a.params["box"] not in boxes:
            raise SimulationFileError(f"{src}: {where}.box: world {world.name!r} has no movable box {a.params['box']!r}")
