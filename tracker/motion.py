"""Context-conditioned hybrid motion model of the target, eq. 3-6 and 35-37.

The prediction p(x_k | c_{k-1}) is the Gaussian mixture of eq. 6, one component per context
state with the context belief b(s) as mixture weights. Each particle draws its component, then:

* Visible (eq. 35): x + v dt + N(0, sigma_x^2 dt I);
* Occluded (eq. 36): N(x_occ + delta_offset u, sigma_occ^2 I) behind a uniformly chosen occluder
  point, u the unit horizontal direction from the camera to that point;
* Disappearance (eq. 37): N(x_human, sigma_human^2 I) around a uniformly chosen known person;
* Irrecoverable: N(last_estimate, irrecoverable_sigma2 I), a broad prior around the last estimate.

Frame-rate independence: sigma_x^2 is a variance *per second*, so the random walk adds
sigma_x^2 dt per step and the spread after one second is the same at 10 or 30 Hz. Likewise a
particle of a non-Visible component is redrawn from its component's Gaussian only with
probability rho = 1 - exp(-dt / context_redraw_time_s) per step (a Poisson redraw with that mean
time); otherwise it stays put plus the random walk. The paper redraws every step, which is the
limit of a redraw time much shorter than dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from .config import MotionConfig
from .types import Context, InvalidInputError, WorldMap

__all__ = ["MotionContext", "VelocityEstimate", "predict", "keep_in_world", "redraw_probability", "check_context_belief"]


def _empty3() -> np.ndarray:
    return np.zeros((0, 3))


@dataclass
class MotionContext:
    """What the context predictions condition on (eq. 35-37).

    Attributes:
        velocity: (3,) target velocity estimate v_{k-1} (m/s), used by the Visible prediction.
        occluder_points: (K, 3) estimated occluder positions x_occ (may be empty).
        camera_position: (3,) camera centre in ``map``; "behind an occluder" is seen from here.
        people: (P, 3) known person positions x_human (may be empty).
        last_estimate: (3,) last target estimate, centre of the Irrecoverable prior.
    """

    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    occluder_points: np.ndarray = field(default_factory=_empty3)
    camera_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    people: np.ndarray = field(default_factory=_empty3)
    last_estimate: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def validated(self) -> "MotionContext":
        """Arrays as float64 of the right shapes, all finite, or InvalidInputError naming the field."""
        out = {}
        for name in ("velocity", "camera_position", "last_estimate"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise InvalidInputError(f"motion context: {name} must be 3 finite numbers, got {getattr(self, name)!r}")
            out[name] = a
        for name in ("occluder_points", "people"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.size == 0:
                a = np.zeros((0, 3))
            if a.ndim == 1 and a.shape == (3,):
                a = a[None]
            if a.ndim != 2 or a.shape[1] != 3 or not np.all(np.isfinite(a)):
                raise InvalidInputError(f"motion context: {name} must be a (K, 3) array of finite numbers, got shape {a.shape}")
            out[name] = a
        return MotionContext(**out)


class VelocityEstimate:
    """The target velocity v_{k-1} of the Visible prediction (eq. 35), from successive detections.

    Each detected point after an earlier one blends the finite difference in with weight
    ``smoothing`` (an exponential average); while the target is unseen the estimate decays by
    ``velocity_decay`` per second; its speed never exceeds ``max_target_speed``.

    Args:
        cfg: the motion section (velocity_decay, max_target_speed).
        smoothing: weight of the newest finite difference (``agent.velocity_smoothing``).
    """

    def __init__(self, cfg: MotionConfig, smoothing: float) -> None:
        self.cfg = cfg
        self.smoothing = smoothing
        self._velocity = np.zeros(3)
        self._last_point: np.ndarray | None = None
        self._last_t: float | None = None

    @property
    def velocity(self) -> np.ndarray:
        """(3,) a copy of the current estimate (m/s)."""
        return self._velocity.copy()

    def update(self, point: np.ndarray | None, t: float, dt: float, *, seen: bool) -> None:
        """Fold in this frame's detected point (None without one); decay when the target is unseen."""
        a = self.smoothing
        if point is not None:
            p = np.asarray(point, dtype=np.float64)
            if self._last_point is not None and self._last_t is not None and t > self._last_t:
                v = (p - self._last_point) / (t - self._last_t)
                self._velocity = (1 - a) * self._velocity + a * v
            self._last_point, self._last_t = p, t
        speed = float(np.linalg.norm(self._velocity))
        vmax = self.cfg.max_target_speed
        if speed > vmax:
            self._velocity *= vmax / speed
        if not seen:
            self._velocity *= self.cfg.velocity_decay ** dt


@numba.njit(cache=True, nogil=True)
def _keep_in_world(positions, bounds, boxes, lift) -> None:
    """:func:`keep_in_world` for (N, 3) positions, bounds (x0, x1, y0, y1) and the (B, 6) boxes
    (lower, upper) a target can rest on, particle by particle."""
    x0, x1, y0, y1 = bounds[0], bounds[1], bounds[2], bounds[3]
    for i in range(positions.shape[0]):
        x, y = positions[i, 0], positions[i, 1]
        x = x0 if x < x0 else (x1 if x > x1 else x)
        y = y0 if y < y0 else (y1 if y > y1 else y)
        positions[i, 0], positions[i, 1] = x, y
        for b in range(boxes.shape[0]):
            if boxes[b, 0] <= x <= boxes[b, 3] and boxes[b, 1] <= y <= boxes[b, 4] and boxes[b, 2] <= positions[i, 2] <= boxes[b, 5]:
                positions[i, 2] = boxes[b, 5] + lift


def keep_in_world(positions: np.ndarray, world: WorldMap, cfg: MotionConfig) -> None:
    """Put particles back in the world (in place): the target is in the room, never inside furniture.

    Particles outside the world's bounds go back on its edge; those inside a static obstacle whose
    top is below ``target_height_range[1]`` go on its top surface, ``surface_clearance`` above it
    (walls and tall cabinets are left alone: nothing rests inside or on them). The obstacles are
    taken in order (a particle lifted onto one may land inside the next). Compiled (numba): one
    pass over the particles.
    """
    global _resting
    if positions.dtype != np.float64 or positions.ndim != 2 or positions.shape[1] != 3:
        raise InvalidInputError(f"positions: expected a float64 (N, 3) array, got {positions.dtype} {positions.shape}")
    lift = float(cfg.surface_clearance)
    z_max = float(cfg.target_height_range[1])
    cached = _resting  # one tuple, read and replaced whole (threads may share it)
    if cached is None or cached[0] is not world or cached[1] != z_max or cached[2] != lift:
        boxes = [np.concatenate([box.lower, box.upper]) for box in world.obstacles if not box.upper[2] + lift > z_max]
        cached = _resting = (world, z_max, lift, np.asarray(world.bounds, dtype=np.float64), np.array(boxes, dtype=np.float64).reshape(-1, 6))
    _keep_in_world(positions, cached[3], cached[4], lift)


_resting: tuple | None = None
"""(world, z_max, lift, bounds, resting boxes) of the last call of :func:`keep_in_world`: a world
is immutable and the agent passes the same one every cycle (the reference held here keeps its
identity from being reused)."""


def check_context_belief(context_belief: np.ndarray) -> np.ndarray:
    """The context belief b(s) as a normalised (4,) float64 array, or InvalidInputError."""
    b = np.asarray(context_belief, dtype=np.float64)
    if b.shape != (4,) or not np.all(np.isfinite(b)) or np.any(b < 0.0) or b.sum() <= 0.0:
        raise InvalidInputError(f"context belief: expected 4 finite non-negative numbers with a positive sum, got {context_belief!r}")
    return b / b.sum()


def redraw_probability(dt: float, cfg: MotionConfig) -> float:
    """rho = 1 - exp(-dt / context_redraw_time_s): chance that a non-Visible particle is redrawn this step."""
    return -math.expm1(-dt / cfg.context_redraw_time_s)


def predict(
    particles: np.ndarray,
    context_belief: np.ndarray,
    dt: float,
    mctx: MotionContext,
    cfg: MotionConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Draw x_k ~ p(x_k | x_{k-1}, c) for every particle, the GMM proposal of eq. 6.

    Args:
        particles: (N, 3) positions x_{k-1}.
        context_belief: (4,) b(s) over (Visible, Occluded, Disappearance, Irrecoverable): the
            mixture weights p(c_k^i) of eq. 6.
        dt: time step (s), >= 0.
        mctx: velocity, occluder points, camera position, people, last estimate.
        cfg: motion section.
        rng: random generator.

    Returns:
        (N, 3) predicted positions, heights clipped to ``cfg.target_height_range``.

    Falls back to the Visible random walk with zero velocity for Occluded without an occluder
    point and for Disappearance without a known person. The velocity is clipped to
    ``cfg.max_target_speed``.
    """
    x = np.asarray(particles, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise InvalidInputError(f"particles: expected shape (N, 3), got {x.shape}")
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt >= 0.0):
        raise InvalidInputError(f"dt: expected a finite time step >= 0, got {dt!r}")
    b = check_context_belief(context_belief)
    m = mctx.validated()
    n = x.shape[0]

    v = m.velocity
    speed = float(np.linalg.norm(v))
    if speed > cfg.max_target_speed:
        v = v * (cfg.max_target_speed / speed)

    # Component c ~ b(s) per particle: count the cumulative thresholds below a uniform draw.
    u = rng.random(n)
    cum = np.cumsum(b)
    comp = (u >= cum[0]).astype(np.int8)
    comp += u >= cum[1]
    comp += u >= cum[2]
    # Every particle gets the random walk; Visible ones also the drift v dt.
    out = rng.standard_normal((n, 3))
    out *= math.sqrt(cfg.sigma_x2 * dt)
    out += x
    vis = comp == Context.VISIBLE
    if np.any(v != 0.0):
        out += vis[:, None] * (v * dt)

    rho = redraw_probability(dt, cfg)
    redraw = (comp != Context.VISIBLE) & (rng.random(n) < rho)

    occ = np.nonzero(redraw & (comp == Context.OCCLUDED))[0]
    if occ.size and m.occluder_points.shape[0]:
        pts = m.occluder_points
        horiz = pts - m.camera_position
        horiz[:, 2] = 0.0
        norm = np.linalg.norm(horiz, axis=1, keepdims=True)
        u = np.divide(horiz, norm, out=np.zeros_like(horiz), where=norm > 1e-9)
        means = pts + cfg.delta_offset * u
        pick = rng.integers(0, pts.shape[0], size=occ.size)
        out[occ] = means[pick] + rng.normal(0.0, math.sqrt(cfg.sigma_occ2), size=(occ.size, 3))

    dis = np.nonzero(redraw & (comp == Context.DISAPPEARANCE))[0]
    if dis.size and m.people.shape[0]:
        pick = rng.integers(0, m.people.shape[0], size=dis.size)
        out[dis] = m.people[pick] + rng.normal(0.0, math.sqrt(cfg.sigma_human2), size=(dis.size, 3))

    irr = np.nonzero(redraw & (comp == Context.IRRECOVERABLE))[0]
    if irr.size:
        out[irr] = m.last_estimate + rng.normal(0.0, math.sqrt(cfg.irrecoverable_sigma2), size=(irr.size, 3))

    lo, hi = cfg.target_height_range
    np.clip(out[:, 2], lo, hi, out=out[:, 2])
    return out
