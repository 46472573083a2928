"""The safety layer between the executors and the robot, and the watchdog that stops a stalled loop.

Every command the agent sends passes :meth:`SafetyLayer.filter`, which applies, in order (steps 1-4
are :func:`clamp_command`, the one clamp to the robot's limits; the ROS robot calls it too, as the
last line before its twist and head publishers):

1. **non-finite values**: a NaN or infinite base velocity zeroes the whole base twist, a non-finite
   head goal is dropped (the head stays where it is); each with a reason;
2. **joint limits** on the head goals: the pan goal is clipped to ``[pan_min, pan_max]`` and the
   tilt goal to ``[tilt_min, tilt_max]``. A goal is never wrapped (mod 2 pi): which of the
   equivalent angles to look along is the executor's choice (its intent), the limit is ours;
3. **velocity limits** on the base: the planar speed |(vx, vy)| is scaled down to
   ``base_linear_velocity`` (direction kept, the omni base has no preferred axis) and the yaw rate
   clipped to ``base_angular_velocity``;
4. **acceleration limits** on the base against the previous command sent: the change of (vx, vy)
   is limited to ``base_linear_acceleration * dt`` in norm and that of wz to
   ``base_angular_acceleration * dt``. Stopping is never delayed: a command whose linear (or
   angular) part is exactly zero passes that part at once;
5. **obstacle refusal** (when a laser scan is given): the part of (vx, vy) pointing towards any
   laser return nearer than ``safety.obstacle_stop_distance`` is removed, i.e. the velocity is
   projected onto the closest velocity that approaches none of them;
6. **stops**: while the latched operator stop is set (:meth:`SafetyLayer.stop`) or the attached
   :class:`Watchdog` is tripped, the base is zeroed (and, with ``hold_head_when_stopped``, the head
   goals dropped).

The :class:`Watchdog` runs in its own thread and calls ``send_stop`` when the agent cycle stalls or
an input goes stale, so a zero command reaches the robot even if the agent loop itself hangs.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable, Literal, Sequence

import numpy as np

from .config import RobotLimits, SafetyConfig, TrackerConfig
from .types import Command, InvalidInputError

__all__ = ["clamp_command", "refuse_obstacle_motion", "SafetyLayer", "Watchdog", "InputKind"]

InputKind = Literal["odometry", "camera"]

LIMIT_NOTE = " limited to "
"""Marks the notes of routine limit clamps (joint range, speed, yaw rate, acceleration), which
happen every cycle while the robot accelerates or the target lies beyond the head's reach; see
:func:`is_limit_note`."""


def is_limit_note(note: str) -> bool:
    """True for a routine clamp note, False for what an operator should see (stops, refusals, NaN)."""
    return LIMIT_NOTE in note


def clamp_command(
    command: Command,
    previous: Command,
    dt: float,
    limits: RobotLimits,
    *,
    reasons: list[str] | None = None,
) -> Command:
    """Clamp one command to the robot's joint, velocity and acceleration limits (steps 1-4 of the module).

    Args:
        command: what the executor (or the operator) wants to send.
        previous: the command sent last (after clamping): the reference of the acceleration limit.
        dt: seconds since ``previous`` was sent (>= 0; 0 allows no change except stopping).
        limits: the robot's limits.
        reasons: if given, a short note is appended for every change made.

    Returns:
        The clamped command (a new object; ``command`` is not modified).

    Raises:
        InvalidInputError: ``dt`` is negative or not finite.
    """
    notes: list[str] = [] if reasons is None else reasons
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt >= 0.0):
        raise InvalidInputError(f"clamp_command: dt must be a finite number >= 0, got {dt!r}")

    # 1. non-finite values.
    vx, vy, wz = (_as_float(command.vx), _as_float(command.vy), _as_float(command.wz))
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz)):
        notes.append(f"safety: non-finite base velocity ({command.vx!r}, {command.vy!r}, {command.wz!r}) replaced by zero")
        vx = vy = wz = 0.0
    pan, tilt = command.pan, command.tilt
    if pan is not None and not math.isfinite(_as_float(pan)):
        notes.append(f"safety: non-finite pan goal {pan!r} dropped")
        pan = None
    if tilt is not None and not math.isfinite(_as_float(tilt)):
        notes.append(f"safety: non-finite tilt goal {tilt!r} dropped")
        tilt = None

    # 2. joint limits of the head.
    if pan is not None:
        pan = _clip_joint("pan", float(pan), limits.pan_min, limits.pan_max, notes)
    if tilt is not None:
        tilt = _clip_joint("tilt", float(tilt), limits.tilt_min, limits.tilt_max, notes)

    # 3. velocity limits of the base.
    speed = math.hypot(vx, vy)
    if speed > limits.base_linear_velocity:
        notes.append(f"safety: base speed {speed:.3f} limited to {limits.base_linear_velocity:.3f} m/s")
        vx, vy = _scale_to_speed(vx, vy, speed, limits.base_linear_velocity)
    if abs(wz) > limits.base_angular_velocity:
        notes.append(f"safety: yaw rate {wz:.3f} limited to {limits.base_angular_velocity:.3f} rad/s")
        wz = math.copysign(limits.base_angular_velocity, wz)

    # 4. acceleration limits against the previous command; a full stop is never delayed.
    pvx, pvy, pwz = (_finite_or_zero(previous.vx), _finite_or_zero(previous.vy), _finite_or_zero(previous.wz))
    if not (vx == 0.0 and vy == 0.0):
        dvx, dvy = vx - pvx, vy - pvy
        dv = math.hypot(dvx, dvy)
        max_dv = limits.base_linear_acceleration * dt
        if dv > max_dv:
            s = max_dv / dv
            vx, vy = pvx + dvx * s, pvy + dvy * s
            notes.append(f"safety: base acceleration {dv / dt if dt > 0 else math.inf:.2f} limited to "
                         f"{limits.base_linear_acceleration:.2f} m/s^2")
    if wz != 0.0:
        dw = wz - pwz
        max_dw = limits.base_angular_acceleration * dt
        if abs(dw) > max_dw:
            wz = pwz + math.copysign(max_dw, dw)
            notes.append(f"safety: yaw acceleration {abs(dw) / dt if dt > 0 else math.inf:.2f} limited to "
                         f"{limits.base_angular_acceleration:.2f} rad/s^2")
    return Command(vx=float(vx), vy=float(vy), wz=float(wz), pan=pan, tilt=tilt)


def _scale_to_speed(vx: float, vy: float, speed: float, limit: float) -> tuple[float, float]:
    """(vx, vy), of planar speed ``speed`` above ``limit``, scaled down to ``limit``, direction kept.

    The scaled vector's speed can round an ulp above the limit (about one vector in five); it is then
    scaled once more, which brings it within (all but a few vectors in a million). The two passes
    are what the executors' own saturation followed by this clamp computed before the executors
    stopped clamping, so the commands stay bit for bit the same.
    """
    s = limit / speed
    vx, vy = vx * s, vy * s
    rounded = math.hypot(vx, vy)
    if rounded > limit:
        s = limit / rounded
        vx, vy = vx * s, vy * s
    return vx, vy


def _clip_joint(name: str, goal: float, lo: float, hi: float, notes: list[str]) -> float:
    """``goal`` clipped to the joint range [lo, hi], with a note when it was outside."""
    clipped = float(np.clip(goal, lo, hi))
    if clipped != goal:
        notes.append(f"safety: {name} goal {goal:.3f} limited to {clipped:.3f} rad")
    return clipped


def _as_float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _finite_or_zero(v) -> float:
    f = _as_float(v)
    return f if math.isfinite(f) else 0.0


def refuse_obstacle_motion(
    velocity: Sequence[float] | np.ndarray,
    angles: np.ndarray,
    ranges: np.ndarray,
    stop_distance: float,
    *,
    origin_xy: Sequence[float] = (0.0, 0.0),
) -> np.ndarray:
    """Remove from a planar base velocity every component towards laser returns nearer than ``stop_distance``.

    Each near return i (finite range in (0, stop_distance)) gives a unit direction u_i in the base
    frame; the result is the velocity v' closest to v with v'.u_i <= 0 for every i (motion towards
    no near obstacle; motion away from or past them is kept). For one obstacle that is
    v - max(v.u, 0) u. In 2D the feasible set is a cone, so v' is v itself, v projected onto one
    constraint's boundary line, or zero.

    Args:
        velocity: (2,) (vx, vy) in the base frame.
        angles: (N,) beam angles (rad) in the base frame, 0 forward, counter-clockwise positive.
        ranges: (N,) ranges (m); NaN, inf and non-positive values are no return.
        stop_distance: returns nearer than this (m, from the base origin) block motion towards them.
        origin_xy: where the rays start in the base frame; each return is moved to the base origin
            (point = origin + r (cos a, sin a)) before its distance and direction are taken.

    Returns:
        (2,) the permitted velocity.
    """
    v = np.asarray(velocity, dtype=np.float64).reshape(2)
    a = np.asarray(angles, dtype=np.float64).reshape(-1)
    r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    if a.shape != r.shape:
        raise InvalidInputError(f"laser scan: {a.size} angles but {r.size} ranges")
    ok = np.isfinite(r) & np.isfinite(a) & (r > 0.0)
    o = np.asarray(origin_xy, dtype=np.float64).reshape(2)
    pts = o[None, :] + r[ok, None] * np.stack([np.cos(a[ok]), np.sin(a[ok])], axis=1)
    dist = np.linalg.norm(pts, axis=1)
    near = (dist < stop_distance) & (dist > 0.0)
    if not np.any(near) or not np.any(v):
        return v
    u = pts[near] / dist[near, None]  # (K, 2) unit directions from the base origin
    tol = 1e-12
    if np.all(u @ v <= tol):
        return v
    # Candidates: v projected on each boundary line u_i . x = 0, and the origin.
    cand = v[None, :] - (u @ v)[:, None] * u  # (K, 2)
    cand = np.concatenate([cand, np.zeros((1, 2))], axis=0)
    feasible = np.all(cand @ u.T <= 1e-9, axis=1)
    cand = cand[feasible]
    best = cand[np.argmin(np.sum((cand - v) ** 2, axis=1))]
    return best


# ---------------------------------------------------------------------------- the layer
class SafetyLayer:
    """Clamps every command, holds a latched stop, refuses motion into near obstacles.

    Thread-safe: :meth:`stop` and :meth:`resume` may be called from any thread (the dashboard's).

    Args:
        config: the tracker configuration (``limits``, ``safety``, ``camera.perception_rate``).
        options: the safety parameters to use instead of ``config.safety``.
        send_stop: optional callable that sends a zero command to the robot at once; :meth:`stop`
            calls it so that the operator's Stop does not wait for the next cycle.
        watchdog: an optional :class:`Watchdog`; while it is tripped, :meth:`filter` zeroes the base.
    """

    def __init__(
        self,
        config: TrackerConfig,
        *,
        options: SafetyConfig | None = None,
        send_stop: Callable[[], None] | None = None,
        watchdog: "Watchdog | None" = None,
    ) -> None:
        self.config = config
        self.options = options or config.safety
        self.send_stop = send_stop
        self.watchdog = watchdog
        self._lock = threading.Lock()
        self._stop_reason: str | None = None
        self._previous = Command()
        self._last_t: float | None = None

    # -- latched stop
    @property
    def stopped(self) -> bool:
        """True while the latched stop holds (or the attached watchdog is tripped)."""
        return self._stop_reason is not None or (self.watchdog is not None and self.watchdog.tripped)

    @property
    def stop_reason(self) -> str | None:
        """Why the latched stop was set, or None."""
        return self._stop_reason

    def stop(self, reason: str = "operator stop") -> None:
        """Latch a stop: the base stays zeroed until :meth:`resume`. Sends a zero command at once if it can."""
        with self._lock:
            self._stop_reason = str(reason) or "stop"
            self._previous = Command()
        if self.send_stop is not None:
            self.send_stop()

    def resume(self) -> None:
        """Release the latched stop (an operator's decision); the base restarts from rest."""
        with self._lock:
            self._stop_reason = None
            self._previous = Command()

    def reset(self) -> None:
        """Forget the previous command and time (a new episode); a latched stop is kept."""
        with self._lock:
            self._previous = Command()
            self._last_t = None

    # -- the filter
    def _dt(self, t: float, reasons: list[str]) -> tuple[float, bool]:
        """Seconds since the last command, and whether the previous command no longer applies."""
        nominal = 1.0 / self.config.camera.perception_rate
        if self._last_t is None:
            return nominal, True
        if not math.isfinite(t):
            reasons.append(f"safety: command time {t!r} is not finite; assuming the nominal cycle")
            return nominal, False
        dt = t - self._last_t
        if dt <= 0.0:
            # Time went back (a reset or a replay) or stood still: restart from rest.
            return nominal, True
        if dt > self.config.safety.input_stale_s:
            # The robot has stopped by itself (and the watchdog has stopped it): restart from rest.
            return nominal, True
        return dt, False

    def filter(
        self,
        command: Command,
        *,
        t: float,
        q: Sequence[float] | np.ndarray,
        scan: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[Command, list[str]]:
        """Make ``command`` safe to send at time ``t`` from configuration ``q``.

        Never raises: a command that cannot be made safe (a ``q`` that is not 5 values, a malformed
        scan) becomes a stop, with the reason.

        Args:
            command: the intended command (an executor's or the operator's).
            t: the time of the frame the command answers (s); the acceleration limit's ``dt``.
            q: (5,) the configuration (x, y, theta, pan, tilt) the command was computed from; the
                clamp does not depend on it (the limits are absolute), only its shape is checked.
            scan: the frame's laser scan (angles, ranges) in the base frame, or None.

        Returns:
            (the command to send, notes on every change made).
        """
        reasons: list[str] = []
        t_f = _as_float(t)
        with self._lock:
            dt, from_rest = self._dt(t_f, reasons)
            previous = Command() if from_rest else self._previous
            try:
                n = np.asarray(q, dtype=np.float64).size
                if n != 5:
                    raise InvalidInputError(f"q must have 5 values (x, y, theta, pan, tilt), got {n}")
                out = clamp_command(command, previous, dt, self.config.limits, reasons=reasons)
            except (InvalidInputError, TypeError, ValueError) as err:
                reasons.append(f"safety: command refused ({err}); stopping the base")
                out = Command()
            if scan is not None and not (out.vx == 0.0 and out.vy == 0.0):
                try:
                    angles, ranges = scan
                    v = refuse_obstacle_motion((out.vx, out.vy), angles, ranges, self.config.safety.obstacle_stop_distance,
                                               origin_xy=self.options.scan_origin_xy)
                except (InvalidInputError, TypeError, ValueError) as err:
                    reasons.append(f"safety: laser scan unusable ({err}); stopping the base")
                    v = np.zeros(2)
                if v[0] != out.vx or v[1] != out.vy:
                    reasons.append(f"safety: obstacle within {self.config.safety.obstacle_stop_distance:.2f} m; "
                                   f"base velocity ({out.vx:.3f}, {out.vy:.3f}) reduced to ({v[0]:.3f}, {v[1]:.3f})")
                    out = Command(vx=float(v[0]), vy=float(v[1]), wz=out.wz, pan=out.pan, tilt=out.tilt)
            hold = self._stop_reason
            if hold is None and self.watchdog is not None and self.watchdog.tripped:
                hold = f"watchdog: {self.watchdog.reason}"
            if hold is not None:
                if not out.is_base_zero or (self.options.hold_head_when_stopped and (out.pan is not None or out.tilt is not None)):
                    reasons.append(f"safety: stopped ({hold})")
                out = Command(pan=None if self.options.hold_head_when_stopped else out.pan,
                              tilt=None if self.options.hold_head_when_stopped else out.tilt)
            self._previous = out
            if math.isfinite(t_f):
                self._last_t = t_f
        return out, reasons


# ------------------------------------------------------------------------- the watchdog
class Watchdog:
    """Calls ``send_stop`` when the agent cycle stalls or an input goes stale.

    Conditions (checked every ``options.watchdog_period_s`` in a daemon thread):

    * the agent cycle stalled: more than ``config.safety.cycle_stall_s`` since the last
      :meth:`cycle_done` (or since construction);
    * an input is stale: more than ``config.safety.input_stale_s`` since the last
      :meth:`input_seen` of a kind ("odometry", "camera"); a kind is watched from its first report.

    ``send_stop`` is called when a condition starts and repeated every ``options.watchdog_repeat_s``
    while it holds. The watchdog does not latch: it clears as soon as cycles and inputs resume
    (an operator's Stop is the latched one, :meth:`SafetyLayer.stop`).

    Args:
        config: the tracker configuration (``safety.cycle_stall_s``, ``safety.input_stale_s``).
        send_stop: sends a zero command to the robot; called from the watchdog thread, so it must be
            thread-safe. Exceptions from it are counted in :attr:`errors` and do not kill the thread.
        options: check period and repeat interval.
        clock: monotonic clock (seconds); injectable for tests.
    """

    def __init__(
        self,
        config: TrackerConfig,
        send_stop: Callable[[], None],
        *,
        options: SafetyConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cycle_stall_s = config.safety.cycle_stall_s
        self.input_stale_s = config.safety.input_stale_s
        self.options = options or config.safety
        self.send_stop = send_stop
        self._clock = clock
        self._lock = threading.Lock()
        now = clock()
        self._last_cycle = now
        self._last_input: dict[str, float] = {}
        self._reason: str | None = None
        self._last_sent = -math.inf
        self.stops_sent = 0
        """How many times ``send_stop`` has been called."""
        self.errors = 0
        """How many calls of ``send_stop`` raised."""
        self.trips: list[tuple[float, str]] = []
        """(clock time, reason) of every time a condition started."""
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="activetrack-watchdog", daemon=True)
        self._thread.start()

    # -- inputs from the loop
    def cycle_done(self) -> None:
        """The agent finished a cycle."""
        with self._lock:
            self._last_cycle = self._clock()

    def input_seen(self, kind: InputKind | str) -> None:
        """An input of ``kind`` ("odometry", "camera") arrived."""
        with self._lock:
            self._last_input[str(kind)] = self._clock()

    # -- state
    @property
    def tripped(self) -> bool:
        """A condition holds now (the base must stay stopped)."""
        return self._reason is not None

    @property
    def reason(self) -> str | None:
        """What tripped the watchdog, or None."""
        return self._reason

    def check(self) -> str | None:
        """Evaluate the conditions now; returns the reason if one holds (also done by the thread)."""
        now = self._clock()
        with self._lock:
            reason = None
            stall = now - self._last_cycle
            if stall > self.cycle_stall_s:
                reason = f"agent cycle stalled ({stall:.2f} s > {self.cycle_stall_s:.2f} s)"
            else:
                for kind, seen in self._last_input.items():
                    age = now - seen
                    if age > self.input_stale_s:
                        reason = f"{kind} stale ({age:.2f} s > {self.input_stale_s:.2f} s)"
                        break
            started = reason is not None and self._reason is None
            self._reason = reason
            if started:
                self.trips.append((now, reason))
            send = reason is not None and (started or now - self._last_sent >= self.options.watchdog_repeat_s)
            if send:
                self._last_sent = now
                self.stops_sent += 1
        if send:
            try:
                self.send_stop()
            except Exception:  # the watchdog must survive a failing robot link
                with self._lock:
                    self.errors += 1
        return reason

    def _run(self) -> None:
        while not self._closed.wait(self.options.watchdog_period_s):
            self.check()

    def close(self) -> None:
        """Stop the thread (idempotent)."""
        self._closed.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    def __enter__(self) -> "Watchdog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
