"""Running a scenario's script: triggers, and the actions as step-by-step tasks.

Every action is a generator that performs one physics step's worth of change per ``next()``
(people walk ``speed * dt``, a sliding box moves ``speed * dt``, ...) and returns when done.
The :class:`Director` arms events, checks their triggers each physics step, starts their tasks
and logs what fired. Everything random is drawn from the scenario generator when an event
fires, so one seed reproduces the whole run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator, Protocol

import numpy as np

from .scenario import ActionSpec, EventSpec, MixedSpec, Scenario
from .world import SceneState, World

__all__ = ["SimContext", "Director", "run_action", "HAND_CARRIER"]

HAND_CARRIER = -1
"""``carriers`` value while a target is moved by an unseen hand (orbit_target, move_target)."""

_HAND_OFFSET = (0.3, -0.15, 0.95)  # forward, left, height of a carried target's centre (m)
_APPROACH_GAP = 0.15  # gap (m) between a person's body and the target they pick up
_MAX_BLOCKED_S = 3.0  # a person waits at most this long for the robot to get out of the way


class SimContext(Protocol):
    """What tasks may read and change in the simulator."""

    world: World
    state: SceneState
    dt: float
    time: float
    carriers: list[int | None]
    """Per target: the index of the person carrying it, :data:`HAND_CARRIER`, or None."""
    scenario_rng: np.random.Generator
    robot_radius: float

    def robot_xy(self) -> np.ndarray: ...

    def log(self, message: str) -> None: ...


Task = Iterator[None]


def _rv(params, key, rng, default=None) -> float:
    v = params.get(key)
    if v is None:
        return default
    return v.sample(rng)


def hand_position(world: World, state: SceneState, person: int) -> np.ndarray:
    """Centre of a target carried by ``person`` (in front of them, at hand height)."""
    x, y = state.people_xy[person]
    h = state.people_heading[person]
    f, l, z = _HAND_OFFSET
    c, s = math.cos(h), math.sin(h)
    return np.array([x + c * f - s * l, y + s * f + c * l, z])


def _walk_to(ctx: SimContext, person: int, goal, speed: float) -> Task:
    """Walk straight to goal. A person whose next step would bump into the robot waits
    (up to ``_MAX_BLOCKED_S``, then walks on regardless, so a parked robot cannot stall a script)."""
    goal = np.asarray(goal, dtype=np.float64)
    blocked = 0
    min_gap = ctx.world.people[person].radius + ctx.robot_radius + 0.05
    while True:
        pos = ctx.state.people_xy[person]
        d = goal - pos
        dist = float(np.hypot(d[0], d[1]))
        step = speed * ctx.dt
        if dist > 1e-9:
            ctx.state.people_heading[person] = math.atan2(d[1], d[0])
        nxt = goal if dist <= step else pos + d / dist * step
        robot = ctx.robot_xy()
        gap_now, gap_next = np.hypot(*(pos - robot)), np.hypot(*(nxt - robot))
        if gap_next < min_gap and gap_next < gap_now and blocked * ctx.dt < _MAX_BLOCKED_S:
            blocked += 1
            yield
            continue
        ctx.state.people_xy[person] = nxt
        yield
        if dist <= step:
            return


def _wait(ctx: SimContext, seconds: float) -> Task:
    n = int(round(seconds / ctx.dt))
    for _ in range(n):
        yield


def _face(ctx: SimContext, person: int, point) -> None:
    d = np.asarray(point[:2]) - ctx.state.people_xy[person]
    if np.hypot(d[0], d[1]) > 1e-9:
        ctx.state.people_heading[person] = math.atan2(d[1], d[0])


def _target(world: World, params) -> int:
    """The index of the target an action acts on (``target = "<name>"``; the world's first by default)."""
    name = params.get("target")
    return 0 if name is None else world.target_index(name)


def _the(world: World, ti: int) -> str:
    return f"the {world.targets[ti].name}"


def _approach_point(world: World, state: SceneState, person: int, ti: int) -> np.ndarray:
    """Where a person stands to pick up target ``ti``: the free spot nearest to them on rings
    around it (the target may stand well inside a table, within arm's reach of its edge)."""
    spec = world.people[person]
    tgt = state.target_centers[ti, :2]
    here = state.people_xy[person]
    base = math.atan2(here[1] - tgt[1], here[0] - tgt[0])
    r0 = spec.radius + world.targets[ti].radius + _APPROACH_GAP
    for r in r0 + 0.1 * np.arange(10):
        for k in range(16):
            a = base + (k + 1) // 2 * (math.pi / 8) * (1 if k % 2 else -1)
            p = tgt + r * np.array([math.cos(a), math.sin(a)])
            if world.free_for_person(p, spec.radius):
                return p
    return tgt + r0 * np.array([math.cos(base), math.sin(base)])


def _put_down_spot(world: World, state: SceneState, person: int, ti: int) -> np.ndarray:
    """A spot beside the person (left, right, then front) where target ``ti`` can stand; returns its centre."""
    spec = world.people[person]
    target = world.targets[ti]
    x, y = state.people_xy[person]
    h = state.people_heading[person]
    r = spec.radius + target.radius + _APPROACH_GAP
    for da in (math.pi / 2, -math.pi / 2, 0.8, -0.8, 0.0, math.pi):
        p = np.array([x + r * math.cos(h + da), y + r * math.sin(h + da)])
        if not world.blocked_by_tall(p, target.radius + 0.02):
            z = world.support_height(p, state) + 0.5 * target.height
            return np.array([p[0], p[1], z])
    return np.array([x, y, 0.5 * target.height])


def _pick_up(ctx: SimContext, person: int, speed: float, pickup_s: float, ti: int) -> Task:
    goal = _approach_point(ctx.world, ctx.state, person, ti)
    yield from _walk_to(ctx, person, goal, speed)
    _face(ctx, person, ctx.state.target_centers[ti])
    yield from _wait(ctx, pickup_s)
    ctx.carriers[ti] = person
    ctx.log(f"{ctx.world.people[person].name} picked up {_the(ctx.world, ti)}")
    yield


def _put_down(ctx: SimContext, person: int, pause_s: float, ti: int) -> Task:
    yield from _wait(ctx, pause_s)
    spot = _put_down_spot(ctx.world, ctx.state, person, ti)
    ctx.carriers[ti] = None
    ctx.state.target_centers[ti] = spot
    ctx.log(f"{ctx.world.people[person].name} put {_the(ctx.world, ti)} down at ({spot[0]:.2f}, {spot[1]:.2f}, {spot[2]:.2f})")
    yield


def _segment_clear(world: World, a, b, radius: float) -> bool:
    for s in np.linspace(0.0, 1.0, 12):
        if not world.free_for_person(np.asarray(a) + s * (np.asarray(b) - np.asarray(a)), radius):
            return False
    return True


def _carry_destination(ctx: SimContext, person: int, params, start: np.ndarray) -> np.ndarray:
    world, rng = ctx.world, ctx.scenario_rng
    spec = world.people[person]
    robot = ctx.robot_xy()
    tgt_bearing = math.atan2(start[1] - robot[1], start[0] - robot[0])
    region = params.get("region")
    best, best_score = None, -np.inf
    for _ in range(200):
        if region is not None:
            p = np.array([rng.uniform(region[0], region[1]), rng.uniform(region[2], region[3])])
        else:
            dist = params["distance_m"].sample(rng)
            a = rng.uniform(-math.pi, math.pi)
            p = start + dist * np.array([math.cos(a), math.sin(a)])
        if not world.free_for_person(p, spec.radius):
            continue
        if np.hypot(*(p - robot)) < 1.0:
            continue
        score = 0.0 if _segment_clear(world, start, p, 0.8 * spec.radius) else -1.0
        if params.get("away_from_view"):
            off = abs(math.remainder(math.atan2(p[1] - robot[1], p[0] - robot[0]) - tgt_bearing, 2 * math.pi))
            score += min(off, math.radians(60)) / math.radians(60) - 1.0
        if score >= 0.0:
            return p
        if score > best_score:
            best, best_score = p, score
    return best if best is not None else start.copy()


def _carry_away(ctx: SimContext, params) -> Task:
    world, rng = ctx.world, ctx.scenario_rng
    person = world.person_index(params["person"])
    speed = _rv(params, "speed_mps", rng, world.people[person].speed)
    pickup_s = params["pickup_s"].sample(rng)
    putdown_s = params["putdown_s"].sample(rng)
    ti = _target(world, params)
    if ctx.carriers[ti] != person:  # a person already carrying it (after pick_up and a walk) carries it on
        yield from _pick_up(ctx, person, speed, pickup_s, ti)
    start = ctx.state.people_xy[person].copy()
    goal = _carry_destination(ctx, person, params, start)
    ctx.log(f"{world.people[person].name} carries {_the(world, ti)} to ({goal[0]:.2f}, {goal[1]:.2f})")
    yield from _walk_to(ctx, person, goal, speed)
    yield from _put_down(ctx, person, putdown_s, ti)


def _walk(ctx: SimContext, params) -> Task:
    person = ctx.world.person_index(params["person"])
    speed = _rv(params, "speed_mps", ctx.scenario_rng, ctx.world.people[person].speed)
    for wp in params["waypoints"]:
        yield from _walk_to(ctx, person, wp, speed)


def _pass_by(ctx: SimContext, params) -> Task:
    """Passers-by: every ``interval_s`` (start to start) one of ``people`` not walking already,
    drawn at random, walks the lane from the end nearer to them to the other end (both ends moved
    ``offset_m`` sideways, drawn per pass) at ``speed_mps`` (drawn per pass), and stays there until
    drawn again. Several may be under way at once; ``passes`` = 0 goes on until the run ends."""
    world, rng = ctx.world, ctx.scenario_rng
    people = [world.person_index(n) for n in params["people"]]
    a, b = (np.asarray(q, dtype=np.float64) for q in params["lane"])
    along = (b - a) / float(np.hypot(*(b - a)))
    normal = np.array([-along[1], along[0]])
    limit = int(params["passes"])
    walking: dict[int, Task] = {}
    started = 0
    next_at = ctx.time
    while True:
        for i in list(walking):
            try:
                next(walking[i])
            except StopIteration:
                del walking[i]
        if limit and started >= limit and not walking:
            return
        if (not limit or started < limit) and ctx.time >= next_at:
            free = [i for i in people if i not in walking]
            if free:
                person = free[int(rng.integers(len(free)))]
                speed = params["speed_mps"].sample(rng)
                off = params["offset_m"].sample(rng)
                here = ctx.state.people_xy[person]
                start, end = (a, b) if np.hypot(*(here - a)) <= np.hypot(*(here - b)) else (b, a)
                path = [start + off * normal, end + off * normal]
                walking[person] = _walk_path(ctx, person, path, speed)
                started += 1
                ctx.log(f"{world.people[person].name} passes by ({path[0][0]:.2f}, {path[0][1]:.2f}) -> "
                        f"({path[1][0]:.2f}, {path[1][1]:.2f}) at {speed:.2f} m/s")
                next_at = ctx.time + params["interval_s"].sample(rng)
        yield


def _walk_path(ctx: SimContext, person: int, path, speed: float) -> Task:
    for wp in path:
        yield from _walk_to(ctx, person, wp, speed)


def _move_box(ctx: SimContext, index: int, goal: np.ndarray, speed: float) -> Task:
    while True:
        pos = ctx.state.box_centers[index]
        d = goal - pos
        dist = float(np.linalg.norm(d))
        step = speed * ctx.dt
        if dist <= step:
            ctx.state.box_centers[index] = goal
            yield
            return
        ctx.state.box_centers[index] = pos + d / dist * step
        yield


def _slide_box(ctx: SimContext, params) -> Task:
    world, rng, state = ctx.world, ctx.scenario_rng, ctx.state
    i = world.box_index(params["box"])
    gap = params["gap_m"].sample(rng)
    speed = params["speed_mps"].sample(rng)
    robot = ctx.robot_xy()
    ti = _target(world, params)
    tgt = state.target_centers[ti, :2]
    u = robot - tgt
    n = float(np.hypot(u[0], u[1]))
    u = u / n if n > 1e-9 else np.array([1.0, 0.0])
    xy = tgt + gap * u
    size = world.movables[i].size
    z = world.support_height(xy, state, exclude_box=i) + 0.5 * size[2]
    goal = np.array([xy[0], xy[1], z])
    ctx.log(f"box {params['box']} slides to ({goal[0]:.2f}, {goal[1]:.2f}) between robot and {world.targets[ti].name}")
    yield from _move_box(ctx, i, goal, speed)


def _move_target_along(ctx: SimContext, path: np.ndarray, speed: float, ti: int) -> Task:
    """Carry target ``ti`` by hand along a polyline of 3D points at constant speed."""
    ctx.carriers[ti] = HAND_CARRIER
    for goal in path:
        while True:
            pos = ctx.state.target_centers[ti].copy()
            d = goal - pos
            dist = float(np.linalg.norm(d))
            step = speed * ctx.dt
            if dist <= step:
                ctx.state.target_centers[ti] = goal
                yield
                break
            ctx.state.target_centers[ti] = pos + d / dist * step
            yield
    ctx.carriers[ti] = None


def _orbit_target(ctx: SimContext, params) -> Task:
    world, rng, state = ctx.world, ctx.scenario_rng, ctx.state
    ti = _target(world, params)
    target = world.targets[ti]
    robot = ctx.robot_xy()
    tgt = state.target_centers[ti].copy()
    d0 = float(np.hypot(*(tgt[:2] - robot)))
    phi0 = math.atan2(tgt[1] - robot[1], tgt[0] - robot[0])
    speed = params["speed_mps"].sample(rng)
    end = None
    for attempt in range(60):
        ang = math.radians(params["angle_deg"].sample(rng))
        if params["direction"] == "random":
            sign = 1.0 if rng.random() < 0.5 else -1.0
        else:
            sign = 1.0 if params["direction"] == "left" else -1.0
        dist = max(0.6, d0 + rng.uniform(-1.0, 1.0) * params["distance_jitter_m"].sample(rng))
        if attempt >= 30:
            dist = max(0.6, dist * (1.0 - (attempt - 29) / 40))
        p = robot + dist * np.array([math.cos(phi0 + sign * ang), math.sin(phi0 + sign * ang)])
        if not world.blocked_by_tall(p, target.radius + 0.05) and world.free_for_person(p, 0.0):
            end = (p, sign * ang, dist)
            break
    if end is None:
        ctx.log("orbit_target: no free spot found; target stays")
        return
    p, sweep, dist = end
    n = max(2, int(abs(sweep) * dist / 0.1))
    angles = phi0 + np.linspace(0.0, sweep, n + 1)[1:]
    radii = np.linspace(d0, dist, n + 1)[1:]
    path = np.stack([robot[0] + radii * np.cos(angles), robot[1] + radii * np.sin(angles), np.full(n, tgt[2])], axis=1)
    z_end = world.support_height(p, state) + 0.5 * target.height
    path = np.vstack([path, [p[0], p[1], z_end]])
    ctx.log(f"{target.name} moves {math.degrees(sweep):+.0f} deg around the robot to ({p[0]:.2f}, {p[1]:.2f}, {z_end:.2f})")
    yield from _move_target_along(ctx, path, speed, ti)


def run_action(ctx: SimContext, action: ActionSpec) -> Task:
    """The task (generator) performing one action."""
    k, p, rng = action.kind, action.params, ctx.scenario_rng
    world = ctx.world
    if k == "walk":
        return _walk(ctx, p)
    if k == "carry_away":
        return _carry_away(ctx, p)
    if k == "pick_up":
        person = world.person_index(p["person"])
        return _pick_up(ctx, person, _rv(p, "speed_mps", rng, world.people[person].speed), p["pickup_s"].sample(rng),
                        _target(world, p))
    if k == "put_down":
        def gen() -> Task:
            person = world.person_index(p["person"])
            speed = _rv(p, "speed_mps", rng, world.people[person].speed)
            for wp in p["waypoints"]:
                yield from _walk_to(ctx, person, wp, speed)
            ti = _target(world, p)
            if ctx.carriers[ti] == person:
                yield from _put_down(ctx, person, p["putdown_s"].sample(rng), ti)
        return gen()
    if k == "slide_box":
        return _slide_box(ctx, p)
    if k == "move_box":
        return _move_box(ctx, world.box_index(p["box"]), np.asarray(p["to"], dtype=np.float64), p["speed_mps"].sample(rng))
    if k == "orbit_target":
        return _orbit_target(ctx, p)
    if k == "move_target":
        return _move_target_along(ctx, np.asarray([p["to"]], dtype=np.float64), p["speed_mps"].sample(rng), _target(world, p))
    if k == "pass_by":
        return _pass_by(ctx, p)
    if k in ("hide_target", "show_target"):
        def toggle() -> Task:
            ctx.state.target_present[_target(world, p)] = k == "show_target"
            yield
        return toggle()
    raise ValueError(f"unknown action {k!r}")


@dataclass
class _EventRun:
    spec: EventSpec
    armed_at: float | None = None
    delay: float = 0.0
    tracking: float | None = None
    fired: bool = False
    done: bool = False
    task: Task | None = None


class Director:
    """Fires a scenario's events and runs their tasks, one physics step at a time."""

    def __init__(self, scenario: Scenario, ctx: SimContext):
        self.scenario = scenario
        self.ctx = ctx
        self.runs = [_EventRun(e) for e in scenario.events]
        self._by_name = {r.spec.name: r for r in self.runs}
        self._mixed = self._mixed_loop(scenario.mixed) if scenario.mixed is not None else None
        self.disturbances = 0

    def _arm(self, run: _EventRun, t: float) -> None:
        rng = self.ctx.scenario_rng
        run.armed_at = t
        run.delay = run.spec.when.delay_s.sample(rng)
        run.tracking = run.spec.when.tracking_for_s.sample(rng) if run.spec.when.tracking_for_s is not None else None

    def _ready(self, run: _EventRun, t: float, tracking: float) -> bool:
        w = run.spec.when
        waited = t - run.armed_at
        if w.max_wait_s is not None and waited >= w.max_wait_s:
            return True
        if w.at_s is not None and t < w.at_s:
            return False
        if waited < run.delay:
            return False
        if run.tracking is not None and tracking < run.tracking:
            return False
        return True

    def step(self, tracking_s: float) -> None:
        """One physics step: arm, fire, advance tasks (in file order)."""
        t = self.ctx.time
        for run in self.runs:
            if run.done:
                continue
            if run.armed_at is None:
                dep = run.spec.when.after
                if dep is None or self._by_name[dep].done:
                    self._arm(run, t)
                else:
                    continue
            if not run.fired:
                if not self._ready(run, t, tracking_s):
                    continue
                run.fired = True
                self.ctx.log(f"event {run.spec.name!r} fires: {run.spec.action.describe()}")
                run.task = run_action(self.ctx, run.spec.action)
            try:
                next(run.task)
            except StopIteration:
                run.done = True
                self.ctx.log(f"event {run.spec.name!r} done")
        if self._mixed is not None:
            self._tracking_now = tracking_s
            next(self._mixed)

    def _mixed_loop(self, mixed: MixedSpec) -> Iterator[None]:
        ctx = self.ctx
        rng = ctx.scenario_rng
        self._tracking_now = 0.0
        yield from _wait(ctx, mixed.start_after_s.sample(rng))
        weights = np.array([w for _, w, _ in mixed.disturbances])
        weights = weights / weights.sum()
        while True:
            need = mixed.tracking_for_s.sample(rng)
            armed = ctx.time
            while self._tracking_now < need and ctx.time - armed < mixed.max_wait_s:
                yield
            k = int(rng.choice(len(weights), p=weights))
            label, _, action = mixed.disturbances[k]
            self.disturbances += 1
            ctx.log(f"mixed disturbance #{self.disturbances}: {label} ({action.describe()})")
            yield from run_action(ctx, action)
            ctx.log(f"mixed disturbance #{self.disturbances} done")
            yield
