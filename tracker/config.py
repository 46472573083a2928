"""One typed configuration for the whole tracker, with the paper's appendix values as defaults.

Every tunable number used by an algorithm lives here, grouped by the concept that uses it.
Defaults follow Kim & Sentis, appendix tables ("Parameters for Particle Filter" and
"Parameters for POMDP") where the paper gives a value; where it gives none, the field's
docstring says where the default comes from.

Load and save as TOML::

    cfg = TrackerConfig.load("assets/config/default.toml")
    cfg.save("my.toml")
    cfg = TrackerConfig.from_dict({"particles": {"num_particles": 5000}})

Unknown keys, keys that have moved (``agent.cycle_stall_s`` is now ``safety.cycle_stall_s``) and
values of the wrong type, shape or range raise :class:`ConfigError` naming the dotted key; the
loader is :func:`tracker.schema.from_mapping`, shared with the ROS parameters.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping

from .schema import Validated, bounds, from_mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "ConfigError",
    "ParticleFilterConfig",
    "SensorConfig",
    "MotionConfig",
    "ContextConfig",
    "PlannerConfig",
    "ViewSelectionConfig",
    "ExecutorConfig",
    "RobotLimits",
    "HeadChain",
    "CameraConfig",
    "AgentConfig",
    "SafetyConfig",
    "TargetsConfig",
    "TrackerConfig",
    "check_target_names",
]


class ConfigError(ValueError):
    """A configuration key is unknown, of the wrong type, or out of range.

    The message always starts with the dotted key, e.g. ``particles.num_particles``.
    """


class _Section(Validated):
    """A section of the configuration: checked at construction, converted to plain dicts for TOML."""

    error_type = ConfigError

    def to_dict(self) -> dict[str, Any]:
        """The section as nested dicts and lists (the TOML layout)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if isinstance(value, _Section) else _to_list(value)
        return out


def _to_list(value):
    if isinstance(value, tuple):
        return [_to_list(v) for v in value]
    return value


def _require_order(key: str, low: float, high_name: str, high: float, *, strict: bool = True) -> None:
    """A rule across two values: ``low`` (the value at ``key``) below ``high`` (at most it, unless ``strict``).

    Raises:
        ConfigError: naming ``key``, both values and the rule.
    """
    if low > high or (strict and low == high):
        raise ConfigError(f"{key}: {low!r} must be {'below' if strict else 'at most'} {high_name} ({high!r})")


@dataclass(frozen=True)
class ParticleFilterConfig(_Section):
    """Particle filter over the target's 3D position (paper section 2.3, appendix table)."""

    num_particles: int = field(default=2000, metadata=bounds(1, 10_000_000))
    """N_total: number of particles (appendix: 2000)."""
    ess_threshold: float = field(default=1000.0, metadata=bounds(0.0))
    """N_ESS: resample when the effective sample size falls below this (appendix: 1000)."""
    resampling: Literal["residual", "systematic"] = "residual"
    """Resampling scheme; the paper uses the residual method."""
    injection_fraction: float = field(default=0.01, metadata=bounds(0.0, 0.5))
    """Share of particles redrawn around the estimate at each resampling, against degeneracy."""
    injection_variance: float = field(default=0.25, metadata=bounds(0.0))
    """Injected particles come from N(estimate, Cov + injection_variance I) (m^2; the detection variance)."""
    relock_gate_sigmas: float = field(default=4.0, metadata=bounds(0.0, lo_open=True))
    """A hit is 'far from the particles' when too few lie within this many detection standard
    deviations of it (4: a true detection falls outside with probability 0.1 %)..."""
    relock_min_fraction: float = field(default=0.01, metadata=bounds(0.0, 1.0))
    """... too few meaning fewer than this share of N (at least one particle)."""
    relock_fraction: float = field(default=0.95, metadata=bounds(0.0, 1.0))
    """Share of particles re-seeded from N(z, Sigma I) around such a detection; the rest are
    resampled from the updated belief."""


@dataclass(frozen=True)
class SensorConfig(_Section):
    """FOV-cone sensor model of eq. 13 and the depth coefficient of eq. 32."""

    fov_horizontal_deg: float = field(default=58.0, metadata=bounds(1.0, 179.0))
    """Horizontal field of view (Xtion: 58 deg)."""
    fov_vertical_deg: float = field(default=45.0, metadata=bounds(1.0, 179.0))
    """Vertical field of view (Xtion: 45 deg)."""
    d_min: float = field(default=0.4, metadata=bounds(0.0))
    """Closest range at which the depth camera sees anything (Xtion: about 0.4 m)."""
    d_max: float = field(default=10.0, metadata=bounds(0.0, lo_open=True))
    """d_max: maximum distance at which targets are recognised (appendix: 10 m)."""
    p_d: float = field(default=0.95, metadata=bounds(0.0, 1.0))
    """p_d: true-positive detection probability inside the FOV (appendix: 0.95)."""
    p_e: float = field(default=0.01, metadata=bounds(0.0, 1.0, hi_open=True))
    """p_e: probability of a (false) detection when the target is outside the FOV (not given)."""
    detection_variance: float = field(default=0.25, metadata=bounds(0.0, lo_open=True))
    """Sigma: isotropic variance (m^2) of a target detection's 3D point (appendix: 0.25)."""
    depth_slope: float = field(default=2.0, metadata=bounds(0.0))
    """beta of eq. 32: slope of the logistic drop of recognition with distance (not given)."""
    occlusion_margin: float = field(default=0.15, metadata=bounds(0.0))
    """A particle counts as hidden when the measured depth at its pixel is this much nearer."""

    def _check(self, key: str) -> None:
        _require_order(f"{key}.d_min", self.d_min, "d_max", self.d_max)  # else the FOV cone is empty


@dataclass(frozen=True)
class MotionConfig(_Section):
    """Context-conditioned hybrid motion model, eq. 3-6 and 35-37."""

    sigma_x2: float = field(default=0.05, metadata=bounds(0.0, lo_open=True))
    """sigma_x^2 of the Visible prediction, eq. 35 (appendix: 0.05)."""
    sigma_occ2: float = field(default=0.15, metadata=bounds(0.0, lo_open=True))
    """sigma_occ^2 of the Occluded prediction, eq. 36 (appendix: 0.15)."""
    sigma_human2: float = field(default=0.5, metadata=bounds(0.0, lo_open=True))
    """sigma_human^2 of the Disappearance prediction, eq. 37 (appendix: 0.5)."""
    delta_offset: float = field(default=0.35, metadata=bounds(0.0))
    """delta_offset: distance behind the occluder where the target is expected (appendix: 0.35 m)."""
    irrecoverable_sigma2: float = field(default=4.0, metadata=bounds(0.0, lo_open=True))
    """Variance (m^2) of the broad Irrecoverable prior around the last estimate (not given)."""
    velocity_decay: float = field(default=0.5, metadata=bounds(0.0, 1.0))
    """Per-second decay of the velocity estimate while the target is unseen (not given)."""
    max_target_speed: float = field(default=2.0, metadata=bounds(0.0))
    """Speeds above this (m/s) in the velocity estimate are clipped (not given)."""
    context_redraw_time_s: float = field(default=1.0, metadata=bounds(0.0, lo_open=True))
    """Mean time (s) after which a particle of a non-Visible component is redrawn from that
    component's Gaussian (eq. 36-37); in between it stays put. The paper redraws every step."""
    surface_clearance: float = field(default=0.12, metadata=bounds(0.0))
    """A particle predicted into a piece of furniture is lifted onto its top, this high above it
    (about half a bottle): objects rest on surfaces, they are not inside tables."""
    target_height_range: tuple[float, float] = field(default=(0.0, 2.0), metadata=bounds(-10.0, 10.0))
    """Heights (m) a target can have; predictions are clipped to this band."""

    def _check(self, key: str) -> None:
        low, high = self.target_height_range
        _require_order(f"{key}.target_height_range", low, "the upper end", high)


@dataclass(frozen=True)
class ContextConfig(_Section):
    """Context model: features (eq. 28-31), observation model and transitions (fig. 4, eq. 22-23, 27).

    States are ordered (Visible, Occluded, Disappearance, Irrecoverable); actions (Track, Search,
    ActiveMove).
    """

    lambda_or: float = field(default=0.2, metadata=bounds(0.0, 1.0))
    """lambda_OR: overlap ratio above which a bbox is taken to occlude the target (eq. 28)."""
    lambda_depth: float = field(default=0.3, metadata=bounds(0.0))
    """lambda_depth: depth drop (m) inside the last target bbox that signals an occluder (eq. 30)."""
    depth_window_s: float = field(default=1.0, metadata=bounds(0.0, lo_open=True))
    """Delta T of eq. 29: window (s) of the average target depth."""
    feature_memory_s: float = field(default=3.0, metadata=bounds(0.0))
    """How long after a loss the last target bbox is still used for overlap/depth features."""
    observation_table: tuple[tuple[float, ...], ...] = field(
        default=(
            # p(theta_i = 1 | s) for s = V, O, D, I
            (0.95, 0.03, 0.03, 0.03),  # theta_Target
            (0.05, 0.70, 0.05, 0.05),  # theta_OR
            (0.05, 0.70, 0.08, 0.08),  # theta_Depth
            (0.40, 0.40, 0.75, 0.75),  # theta_Human
        ),
        metadata=bounds(1e-6, 1.0 - 1e-6),
    )
    """Rows theta_Target, theta_OR, theta_Depth, theta_Human; columns V, O, D, I: p(theta_i=1|s).

    The paper gives no numbers. Irrecoverable has the same column as Disappearance: no feature
    tells the two apart, so only the transitions (and the failure timeout) lead to Irrecoverable."""
    transition_track: tuple[tuple[float, ...], ...] = field(
        default=(
            (0.90, 0.04, 0.05, 0.01),
            (0.10, 0.80, 0.08, 0.02),
            (0.10, 0.08, 0.80, 0.02),
            (0.02, 0.02, 0.02, 0.94),
        ),
        metadata=bounds(0.0, 1.0),
    )
    """T(s, Track, s'): row s, column s'."""
    transition_search: tuple[tuple[float, ...], ...] = field(
        default=(
            (0.85, 0.05, 0.08, 0.02),
            (0.15, 0.70, 0.12, 0.03),
            (0.35, 0.05, 0.55, 0.05),
            (0.10, 0.02, 0.08, 0.80),
        ),
        metadata=bounds(0.0, 1.0),
    )
    """T(s, Search, s'): a search is what recovers a Disappearance."""
    transition_active_move: tuple[tuple[float, ...], ...] = field(
        default=(
            (0.88, 0.06, 0.05, 0.01),
            (0.45, 0.40, 0.12, 0.03),
            (0.10, 0.10, 0.75, 0.05),
            (0.05, 0.02, 0.03, 0.90),
        ),
        metadata=bounds(0.0, 1.0),
    )
    """T(s, ActiveMove, s'): a move to q* is what recovers an Occlusion."""
    min_in_view: float = field(default=0.8, metadata=bounds(0.0, 1.0))
    """Lower bound of the in-view share m used by the observation model (see
    ContextObservationModel.feature_probabilities): even with the belief outside the view a miss counts a
    little against Visible, so that the belief cannot stay Visible while nothing is found."""
    initial_belief: tuple[float, float, float, float] = field(default=(0.97, 0.01, 0.019, 0.001), metadata=bounds(0.0, 1.0))
    """b_0 over (V, O, D, I) at start: the target is in view. Irrecoverable starts far below
    Disappearance, since no feature tells them apart (see observation_table)."""
    per_frame_transition_scale: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    """Fraction of an action's transition applied per frame while the action runs (eq. 27 uses 0)."""
    belief_floor: float = field(default=1e-4, metadata=bounds(0.0, 0.1))
    """Visible, Occluded and Disappearance are kept at least this probable, so none becomes
    impossible; Irrecoverable has no floor (it follows failed actions and the timeout only)."""
    irrecoverable_timeout_s: float = field(default=60.0, metadata=bounds(0.0, lo_open=True))
    """Failure mode: target not re-located within this time -> Irrecoverable (paper: 1 min)."""
    estimator: Literal["bayes", "learned"] = "bayes"
    """Which context belief the agent runs: ``bayes``, the naive-Bayes recursion of eq. 22-23 (the
    paper's); ``learned``, the recurrent network of :mod:`tracker.context_learned` (the paper's
    future work; needs the ``learn`` extra, torch, and the model assets/models/context_gru.pt)."""
    compare: bool = False
    """Also run the other estimator (learned beside bayes, bayes beside learned) on the same inputs,
    for display only: its belief goes into each snapshot and the dashboard shows it beside the
    deciding one, but it never changes the agent's particles, belief or decisions. One of the two
    is the learned belief, so this needs what ``estimator = "learned"`` needs (torch, the model)."""

    def _check(self, key: str) -> None:
        # The field checks have run: every table is a tuple of tuples of finite numbers.
        for name in ("observation_table", "transition_track", "transition_search", "transition_active_move"):
            m = getattr(self, name)
            if len(m) != 4 or any(len(row) != 4 for row in m):
                raise ConfigError(f"{key}.{name}: must be 4 rows x 4 columns")
            if name == "observation_table":
                continue
            for i, row in enumerate(m):
                if abs(sum(row) - 1.0) > 1e-6:
                    raise ConfigError(f"{key}.{name}: row {i} sums to {sum(row):.6f}, not 1")
        if abs(sum(self.initial_belief) - 1.0) > 1e-6:
            raise ConfigError(f"{key}.initial_belief: must be 4 probabilities summing to 1")


@dataclass(frozen=True)
class PlannerConfig(_Section):
    """High-level POMDP (section 3.3) and its online solver (AR-DESPOT, Ye et al. 2017)."""

    method: str = "despot"
    """Which decision method the agent uses, by name: one of :data:`tracker.decision.METHODS`
    (the registry is the only list of methods)."""
    num_scenarios: int = field(default=100, metadata=bounds(1, 100_000))
    """K: sampled scenarios of the determinised sparse tree."""
    max_depth: int = field(default=20, metadata=bounds(1, 1000))
    """D: maximum depth of the search tree."""
    regularization: float = field(default=0.01, metadata=bounds(0.0))
    """lambda: DESPOT's regularisation (pruning) constant."""
    xi: float = field(default=0.95, metadata=bounds(0.0, 1.0))
    """xi: target gap reduction factor of the weighted excess uncertainty."""
    gamma: float = field(default=0.9, metadata=bounds(0.0, 1.0, hi_open=True))
    """gamma: discount factor (appendix: 0.9)."""
    psi: float = field(default=0.1, metadata=bounds(0.0))
    """psi: coefficient normalising information gain in the reward, eq. 34 (appendix: 0.1)."""
    reward_visible: float = field(default=10.0)
    """R: positive reward for re-targeting, eq. 34 (appendix: 10)."""
    time_budget_s: float = field(default=0.2, metadata=bounds(0.0, lo_open=True))
    """Wall-clock budget of one decision."""
    max_trials: int = field(default=0, metadata=bounds(0))
    """If > 0, stop after this many trials (deterministic); 0 means time budget only."""
    evaluation_trials: int = field(default=50, metadata=bounds(1, 1_000_000))
    """Trials per decision that ``activetrack eval`` gives the planner unless ``--budget wall``:
    what ``time_budget_s`` bought in the agent on the reference 2-core machine, calibrated once
    on 2026-12-15 (median 48 trials over the 40 decisions of 60 s despot trials of the five
    committed scenarios, seed 0; 50-53 in other runs) and then frozen, so that evaluation rows
    do not depend on the machine, its load or later speed-ups."""
    rollout_depth: int = field(default=3, metadata=bounds(0, 1000))
    """Default-policy rollouts run this many steps, then add the exact value of repeating one
    fixed action (still a valid lower bound); 0 rolls out to depth D. Short rollouts buy many
    more trials within the budget."""
    search_budget_share: float = field(default=0.9, metadata=bounds(0.0, 1.0, lo_open=True))
    """Share of time_budget_s given to the tree search; the rest covers sampling and the result."""
    grid_resolution: float = field(default=0.5, metadata=bounds(0.05))
    """Cell size (m) of the 2D grid of robot and target cells in the context POMDP states."""
    pomcp_exploration: float = field(default=10.0, metadata=bounds(0.0))
    """UCB exploration constant of the POMCP baseline."""
    discount_time_s: float = field(default=2.0, metadata=bounds(0.0, lo_open=True))
    """Seconds of action that one factor gamma discounts: an action expected to last tau seconds
    discounts its reward and what follows by gamma^(tau / discount_time_s) (a semi-MDP step), so
    a 1 s wait and a 12 s detour are not one step each."""

    def _check(self, key: str) -> None:
        from .decision import METHODS  # the registry imports this module

        if self.method not in METHODS:
            raise ConfigError(f"{key}.method: {self.method!r} is not a decision method; choose one of {', '.join(METHODS)}")


@dataclass(frozen=True)
class ViewSelectionConfig(_Section):
    """Next sensor configuration q* = argmax J = IG - travel - perception (eq. 17-21)."""

    num_candidates: int = field(default=256, metadata=bounds(1, 100_000))
    """Candidate configurations scored in one vectorised pass."""
    base_reach: float = field(default=2.5, metadata=bounds(0.0))
    """Candidate base positions are sampled within this radius (m) of the robot and of the estimate."""
    travel_weight: float = field(default=0.05, metadata=bounds(0.0))
    """beta of eq. 19."""
    travel_q: tuple[float, float, float, float, float] = field(default=(1.0, 1.0, 0.3, 0.05, 0.05), metadata=bounds(0.0))
    """Diagonal of Q in eq. 19, for (x, y, theta, pan, tilt)."""
    perception_weight: float = field(default=0.02, metadata=bounds(0.0))
    """gamma of eq. 20 (the utility's, not the POMDP's discount)."""
    working_distance: float = field(default=1.3, metadata=bounds(0.0))
    """Preferred distance (m) from camera to target; eq. 20 penalises deviation from it."""
    refine_iterations: int = field(default=2, metadata=bounds(0, 100))
    """Greedy refinement rounds around the best samples."""
    refine_samples: int = field(default=32, metadata=bounds(1, 10_000))
    """Samples per refinement round."""
    refine_sigma: tuple[float, float, float] = field(default=(0.3, 0.3, 0.3), metadata=bounds(0.0))
    """Perturbation scale of (x, y, theta) in refinement."""
    robot_radius: float = field(default=0.25, metadata=bounds(0.0))
    """Footprint radius (m) used to keep candidate bases out of furniture (HSR: about 0.22 m)."""


@dataclass(frozen=True)
class ExecutorConfig(_Section):
    """The three actions' executors: Track, ActiveMove, Search."""

    head_gain: float = field(default=3.0, metadata=bounds(0.0))
    """Proportional gain from angular error to head velocity."""
    base_gain: float = field(default=1.0, metadata=bounds(0.0))
    """Proportional gain from position error to base velocity."""
    yaw_gain: float = field(default=1.5, metadata=bounds(0.0))
    """Proportional gain from heading error to base yaw rate."""
    track_distance: float = field(default=1.3, metadata=bounds(0.0))
    """Track keeps the base this far (m) from the target."""
    track_distance_tolerance: float = field(default=0.5, metadata=bounds(0.0))
    """Track moves the base only when off the working distance by more than this."""
    goal_tolerance: float = field(default=0.15, metadata=bounds(0.0))
    """ActiveMove/Search goal reached within this distance (m)."""
    yaw_tolerance: float = field(default=0.15, metadata=bounds(0.0))
    """Goal heading reached within this angle (rad)."""
    look_duration_s: float = field(default=2.0, metadata=bounds(0.0))
    """After arriving, ActiveMove and Search look this long before reporting failure."""
    action_timeout_s: float = field(default=20.0, metadata=bounds(0.0, lo_open=True))
    """An action that has not succeeded after this long reports failure."""
    search_scan_rate: float = field(default=0.4, metadata=bounds(0.0))
    """Yaw rate (rad/s) of the base while scanning for people (below limits.base_angular_velocity)."""
    search_look_first_s: float = field(default=1.5, metadata=bounds(0.0))
    """Search first looks at the estimate this long before it scans."""
    search_scan_tilt: float = field(default=-0.3, metadata=bounds(-1.57, 0.52))
    """Head tilt (rad) while scanning: slightly down, so that the floor beyond ~1 m is in view."""
    search_pan_amplitude: float = field(default=1.2, metadata=bounds(0.0, 3.2))
    """Half-width (rad) of the head pan sweep while Search scans with no person known."""
    search_sweep_period_s: float = field(default=6.0, metadata=bounds(0.0, lo_open=True))
    """Period (s) of one full head sweep (left-right-left) during Search."""
    search_person_sweep: float = field(default=0.5, metadata=bounds(0.0, 3.2))
    """Half-width (rad, seen from the robot) of the sweep around a person."""
    search_floor_height: float = field(default=0.05, metadata=bounds(-1.0, 3.0))
    """Lowest height (m) the head looks at around a person (objects put on the floor)."""
    search_table_height: float = field(default=0.75, metadata=bounds(-1.0, 3.0))
    """Highest height (m) the head looks at around a person (table tops)."""
    search_person_distance: float = field(default=1.0, metadata=bounds(0.0))
    """Search drives to this distance (m) of a detected person, then looks around them."""
    success_frames: int = field(default=3, metadata=bounds(1))
    """Consecutive target detections that make an action succeed."""

    def _check(self, key: str) -> None:
        _require_order(f"{key}.search_floor_height", self.search_floor_height, "search_table_height",
                       self.search_table_height, strict=False)


@dataclass(frozen=True)
class RobotLimits(_Section):
    """Joint, velocity and acceleration limits of the HSR (Toyota's published HSR ROS 2 interfaces and URDF)."""

    pan_min: float = -3.84
    """Lowest head pan angle (rad; HSR URDF head_pan_joint; positive pan turns the head left)."""
    pan_max: float = 1.75
    """Highest head pan angle (rad; HSR URDF head_pan_joint)."""
    tilt_min: float = -1.57
    """Lowest head tilt angle (rad; HSR URDF head_tilt_joint): looking down."""
    tilt_max: float = 0.52
    """Highest head tilt angle (rad; HSR URDF head_tilt_joint). Positive tilt looks up."""
    head_velocity: float = field(default=1.0, metadata=bounds(0.0))
    """rad/s, both head joints."""
    base_linear_velocity: float = field(default=0.22, metadata=bounds(0.0))
    """m/s, design maximum of the omni base."""
    base_angular_velocity: float = field(default=0.5, metadata=bounds(0.0))
    """rad/s (Toyota navigation's value)."""
    base_linear_acceleration: float = field(default=0.5, metadata=bounds(0.0, lo_open=True))
    """m/s^2 (not published; a conservative value)."""
    base_angular_acceleration: float = field(default=1.0, metadata=bounds(0.0, lo_open=True))
    """rad/s^2 (not published; a conservative value)."""

    def _check(self, key: str) -> None:
        _require_order(f"{key}.pan_min", self.pan_min, "pan_max", self.pan_max)
        _require_order(f"{key}.tilt_min", self.tilt_min, "tilt_max", self.tilt_max)


@dataclass(frozen=True)
class HeadChain(_Section):
    """Fixed kinematic chain base_footprint -> head_pan -> head_tilt -> camera (HSR URDF).

    The pan and tilt joint offsets are the HSR's with the torso lift at zero (approximate);
    the camera offset is the URDF's head_tilt_link -> head_rgbd_sensor_link.
    """

    pan_joint_xyz: tuple[float, float, float] = (0.0, 0.0, 0.752)
    """Position (m) of the head pan joint in base_footprint (torso lift at zero)."""
    tilt_joint_xyz: tuple[float, float, float] = (0.02, 0.0, 0.0)
    """Position (m) of the head tilt joint in head_pan_link."""
    camera_xyz: tuple[float, float, float] = (-0.0798, 0.022, 0.2152)
    """Position (m) of the camera (head_rgbd_sensor_link) in head_tilt_link (URDF)."""
    camera_rpy: tuple[float, float, float] = (-math.pi / 2, 0.0, -math.pi / 2)
    """Fixed rotation of the optical frame (z forward, x right, y down) relative to head_tilt_link."""


@dataclass(frozen=True)
class CameraConfig(_Section):
    """Image size the tracker works at; intrinsics follow from the FOV unless given by the robot."""

    width: int = field(default=160, metadata=bounds(8, 8192))
    """Image width (px) the tracker works at (the paper gives none; the Xtion's 640 / 4)."""
    height: int = field(default=120, metadata=bounds(8, 8192))
    """Image height (px) the tracker works at (the Xtion's 480 / 4)."""
    frame_rate: float = field(default=30.0, metadata=bounds(0.0, lo_open=True))
    """Camera frame rate (Xtion: 30 fps)."""
    perception_rate: float = field(default=10.0, metadata=bounds(0.0, lo_open=True))
    """Rate (Hz) at which frames are processed by the agent (one cycle per processed frame)."""

    def _check(self, key: str) -> None:
        # The agent cannot process more frames than the camera delivers.
        _require_order(f"{key}.perception_rate", self.perception_rate, "frame_rate", self.frame_rate, strict=False)


@dataclass(frozen=True)
class AgentConfig(_Section):
    """The agent loop."""

    replan_on_context_change: bool = True
    """Replan as soon as the most likely context changes, not only when the action completes."""
    context_change_confidence: float = field(default=0.7, metadata=bounds(0.0, 1.0))
    """A change of the most likely context triggers a replan once its probability exceeds this."""
    estimated_occluder_radius: float = field(default=0.25, metadata=bounds(0.0, lo_open=True))
    """Radius (m) of the sphere that stands for an occluder found by the overlap or depth feature."""
    velocity_smoothing: float = field(default=0.3, metadata=bounds(0.0, 1.0))
    """Exponential smoothing factor of the target velocity estimate from successive detections."""
    max_cycle_dt: float = field(default=1.0, metadata=bounds(0.0, lo_open=True))
    """Longer gaps between frames are treated as this long in the prediction (after a dropout)."""
    initial_variance: float = field(default=1.0, metadata=bounds(0.0, lo_open=True))
    """Variance (m^2) of the particle cloud seeded before the first detection ..."""
    initial_guess: tuple[float, float] = field(default=(2.0, 0.8), metadata=bounds(0.0, 10.0))
    """... around this point: (distance ahead of the robot, height) in m."""
    gate_mahalanobis: float = field(default=4.0, metadata=bounds(0.0, lo_open=True))
    """A target detection farther than this (Mahalanobis, against the particle cloud inflated by
    the detection variance) is held back until it is confirmed (a guard against false positives)."""
    gate_confirm_frames: int = field(default=2, metadata=bounds(1, 100))
    """Consecutive consistent detections that confirm a held-back detection."""
    gate_confirm_distance: float = field(default=0.3, metadata=bounds(0.0, lo_open=True))
    """Held-back detections within this distance (m) of each other count as consistent."""
    estimate_depth_window_px: int = field(default=2, metadata=bounds(0, 50))
    """Half-size (px) of the depth window read at the estimate's pixel for the occlusion evidence."""
    person_radius: float = field(default=0.2, metadata=bounds(0.0, lo_open=True))
    """A detected person hides what is behind a box this wide (half-width, m) ..."""
    person_height: float = field(default=1.6, metadata=bounds(0.0, lo_open=True))
    """... and this tall (m)."""
    taker_radius: float = field(default=1.5, metadata=bounds(0.0))
    """A person seen within this distance (m) of where the lost target was last seen is taken to
    have it (the Disappearance context's person, eq. 37) ..."""
    taker_speed: float = field(default=1.5, metadata=bounds(0.0))
    """... and is followed by nearest neighbour within a gate growing at this speed (m/s)."""
    taker_memory_s: float = field(default=3.0, metadata=bounds(0.0))
    """After this long unseen, the taker's last position is no longer used (Search scans for
    them again; the next person seen within the gate is taken to be them)."""
    moving_person_speed: float = field(default=0.2, metadata=bounds(0.0, lo_open=True))
    """A person crossing the camera ray faster than this (m/s) is a moving occluder: the planner
    expects the line of sight they block to clear within 2 person_radius / speed."""
    search_view_turn: float = field(default=math.pi / 2, metadata=bounds(-math.pi, math.pi))
    """With no person known, Search's information gain (for the planner) is that of the view this
    far (rad) turned from the current heading."""
    marker_min_robot_distance: float = field(default=0.35, metadata=bounds(0.0))
    """An operator's occlusion marker must keep this far (m) from the robot's base centre."""


@dataclass(frozen=True)
class SafetyConfig(_Section):
    """The safety layer and the watchdog (tracker.safety), and the robot link's last-line stop."""

    cycle_stall_s: float = field(default=0.3, metadata=bounds(0.0, lo_open=True))
    """Watchdog: an agent cycle slower than this (s) stops the base."""
    input_stale_s: float = field(default=0.5, metadata=bounds(0.0, lo_open=True))
    """Watchdog: odometry or camera older than this (s) stops the base; the ROS robot link also
    stops the base when its odometry is older than this (wall time since arrival)."""
    obstacle_stop_distance: float = field(default=0.3, metadata=bounds(0.0))
    """Base motion towards a laser return nearer than this (m, from the base centre) is refused."""
    hold_head_when_stopped: bool = True
    """While stopped, drop head goals too, so that the whole robot stays still."""
    watchdog_period_s: float = field(default=0.01, metadata=bounds(0.0, lo_open=True))
    """How often the watchdog thread checks its clocks (s); bounds its reaction delay."""
    watchdog_repeat_s: float = field(default=0.1, metadata=bounds(0.0, lo_open=True))
    """While a watchdog condition holds, the stop is repeated at this interval (s): the HSR's base
    controller expects commands at >= 10 Hz and a best-effort message may be lost."""
    scan_origin_xy: tuple[float, float] = (0.17, 0.0)
    """Where the laser's rays start in the base frame (m): the HSR's base_range_sensor_link, about
    0.17 m ahead of the base centre (the simulator's laser sits there too)."""


_MOVED_KEYS: dict[str, str] = {
    "agent.cycle_stall_s": "safety.cycle_stall_s",
    "agent.input_stale_s": "safety.input_stale_s",
    "agent.obstacle_stop_distance": "safety.obstacle_stop_distance",
    "agent.relocation_distance": "tracker.metrics.RELOCATION_DISTANCE_M (the judge's constant, not a tracker parameter)",
}
"""Keys of earlier versions (dotted, below ``config``) and where they live now (or what replaced
them outside the configuration); a file that still uses one is refused with a message naming it."""


def check_target_names(names: tuple, key: str) -> None:
    """Target names are one or more distinct non-empty strings.

    Raises:
        ConfigError: naming ``key``.
    """
    if not names or any(not isinstance(n, str) or not n.strip() for n in names) or len(set(names)) != len(names):
        raise ConfigError(f"{key}: target names must be one or more distinct non-empty names, got {list(names)!r}")


@dataclass(frozen=True)
class TargetsConfig(_Section):
    """The targets tracked (the paper's multi-object extension, section 5)."""

    names: tuple[str, ...] = ("target",)
    """Every target by name, the first served first. A detection that names a target goes to it; one
    that names none is placed by position (:mod:`tracker.association`). The default, one target
    called ``target``, is the paper's single-object tracker."""
    priorities: tuple[float, ...] = field(default=(), metadata=bounds(0.0, lo_open=True))
    """w_t: how much each target matters, in the order of ``names`` (empty: 1 each), in the choice
    of the target to serve (:mod:`tracker.attention`)."""
    attention: Literal["value", "turns"] = "value"
    """How the target to serve is chosen: ``value``, the one of highest priority x time unseen x
    discounted re-location chance; ``turns``, each in turn for ``dwell_s`` (the baseline)."""
    min_dwell_s: float = field(default=5.0, metadata=bounds(0.0))
    """``value``: after a switch, and after the served target's first finding since, it is kept at least
    this long unless declared Irrecoverable (against switching at every replanning point, and against
    turning away from a target in the cycle it is found)."""
    dwell_s: float = field(default=10.0, metadata=bounds(0.0, lo_open=True))
    """``turns``: each target is served this long, then the next (skipping Irrecoverable ones)."""

    def _check(self, key: str) -> None:
        check_target_names(self.names, f"{key}.names")
        if self.priorities and len(self.priorities) != len(self.names):
            raise ConfigError(f"{key}.priorities: one per target name ({len(self.names)}), got {len(self.priorities)}")

    def priority(self, name: str) -> float:
        """w_t of target ``name`` (1 for a target not in ``names``, added while running)."""
        if self.priorities and name in self.names:
            return self.priorities[self.names.index(name)]
        return 1.0


@dataclass(frozen=True)
class TrackerConfig(_Section):
    """Every parameter of activetrack, one section per concept."""

    particles: ParticleFilterConfig = field(default_factory=ParticleFilterConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    context: ContextConfig = field(default_factory=ContextConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    view_selection: ViewSelectionConfig = field(default_factory=ViewSelectionConfig)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    limits: RobotLimits = field(default_factory=RobotLimits)
    head: HeadChain = field(default_factory=HeadChain)
    camera: CameraConfig = field(default_factory=CameraConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    targets: TargetsConfig = field(default_factory=TargetsConfig)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "TrackerConfig":
        """Build from nested dicts; missing keys take defaults.

        Raises:
            ConfigError: naming the dotted key (``config.section.field``) of an unknown key, a key
                that has moved (the message names where it is now) or a bad value.
        """
        return from_mapping(cls, data, key="config", error=ConfigError, moved=_MOVED_KEYS)

    @staticmethod
    def migrate(data: Mapping[str, Any]) -> dict[str, Any]:
        """A copy of ``data`` with the keys of earlier versions moved to where they live now.

        For records an earlier version wrote (a run log's configuration); a file a person edits is
        refused instead, so that it gets corrected.
        """
        out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in data.items()}
        sections = {f.name for f in dataclasses.fields(TrackerConfig)}
        for old, new in _MOVED_KEYS.items():
            old_section, old_name = old.split(".")
            new_section, _, new_name = new.partition(".")
            section = out.get(old_section)
            if isinstance(section, dict) and old_name in section:
                value = section.pop(old_name)
                if new_section in sections:  # else it left the configuration: dropped
                    out.setdefault(new_section, {})[new_name] = value
        return out

    @classmethod
    def load(cls, path: str | Path) -> "TrackerConfig":
        """Load a TOML file; errors name the file and the dotted key."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such config file") from None
        except OSError as err:  # a folder, no permission
            raise ConfigError(f"{path}: cannot read: {err.strerror or err}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"{path}: not a text (UTF-8) file") from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"{path}: not valid TOML: {err}") from None
        try:
            return cls.from_dict(data)
        except ConfigError as err:
            raise ConfigError(f"{path}: {err}") from None

    def save(self, path: str | Path) -> None:
        """Write as TOML (round-trips through :meth:`load`)."""
        import tomli_w

        Path(path).write_text(tomli_w.dumps(self.to_dict()))

    def tracking(self, names: tuple[str, ...] | list[str]) -> "TrackerConfig":
        """This configuration tracking the targets ``names`` (a world's, a detector's), when there
        are several and it names none of its own (the default, one target); else itself."""
        if len(names) < 2 or self.targets.names != TargetsConfig().names:
            return self
        return self.replace(targets__names=list(names))

    def replace(self, **sections: Any) -> "TrackerConfig":
        """Copy with whole sections or ``section__field`` values replaced.

        Example: ``cfg.replace(particles__num_particles=500)``.
        """
        data = self.to_dict()
        for key, value in sections.items():
            section, _, name = key.partition("__")
            if name:
                data.setdefault(section, {})[name] = value
            else:
                data[section] = value.to_dict() if isinstance(value, _Section) else value
        return TrackerConfig.from_dict(data)
