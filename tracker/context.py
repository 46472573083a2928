"""The context model by role, and the context belief b(s) it drives (paper section 3.3).

The contexts are Visible, Occluded, Disappearance and Irrecoverable. Two models, each one
definition shared by the filter's belief (:class:`ContextEstimator`) and the planner's POMDP
(:class:`tracker.context_pomdp.ContextPOMDP`):

* :class:`ContextTransitionModel`, T(c, a, c') of fig. 4, applied as in eq. 27: the full T when
  the running action completes; while it runs the paper applies the identity, here a small leak
  ``(1 - k) I + k T`` with ``k = ContextConfig.per_frame_transition_scale`` so that a loss can be
  recognised before the action ends (k = 0 is the paper's rule);
* :class:`ContextObservationModel`, p(Theta | c) = prod_i p(theta_i | c) after eq. 31, whose
  Visible entry for theta_Target is scaled by the depth coefficient xi(d) of eq. 32.

The belief follows the POMDP recursion of eq. 22-23: prediction ``b'(s') = sum_s T(s, a, s') b(s)``
(eq. 22), correction ``b(s) = eta p(Theta | s) b'(s)`` (eq. 23). The reward model, which only the
planner needs, is :class:`tracker.context_pomdp.ContextRewardModel`.

Matrices are indexed [s, s'] (rows: from, columns: to); vectors by :class:`~tracker.types.Context`.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from .config import ContextConfig, SensorConfig
from .sensor import depth_coefficient
from .types import Action, Context, InvalidInputError

__all__ = [
    "ContextBelief",
    "ContextTransitionModel",
    "ContextObservationModel",
    "ContextEstimator",
    "OracleContext",
    "encode_theta",
    "decode_theta",
    "NUM_OBSERVATIONS",
]

NUM_CONTEXTS = len(Context)

NUM_OBSERVATIONS = 16
"""|Z|: the four binary features of Theta (eq. 31), as the planner's observation."""


def _check_belief(belief, what: str = "context belief") -> np.ndarray:
    b = np.asarray(belief, dtype=np.float64)
    if b.shape != (NUM_CONTEXTS,):
        raise InvalidInputError(f"{what}: expected shape ({NUM_CONTEXTS},) over (V, O, D, I), got {b.shape}")
    if not np.all(np.isfinite(b)):
        raise InvalidInputError(f"{what}: non-finite value in {b.tolist()}")
    if np.any(b < 0.0):
        raise InvalidInputError(f"{what}: negative probability in {b.tolist()}")
    if b.sum() <= 0.0:
        raise InvalidInputError(f"{what}: all probabilities are zero")
    return b


class ContextTransitionModel:
    """T(c, a, c'), the context transitions of fig. 4 (eq. 22, 27), shared by the filter and the planner.

    Args:
        cfg: the context section (``transition_track/_search/_active_move``, the per-frame leak).

    Attributes:
        matrices: (3, 4, 4) T[a, c, c'] indexed by :class:`~tracker.types.Action`, rows from, columns to.
    """

    def __init__(self, cfg: ContextConfig) -> None:
        self.cfg = cfg
        self.matrices = np.array([cfg.transition_track, cfg.transition_search, cfg.transition_active_move],
                                 dtype=np.float64)

    def matrix(self, action: Action | None) -> np.ndarray:
        """T(c, a, c') as a (4, 4) row-stochastic matrix; the identity for no action."""
        if action is None:
            return np.eye(NUM_CONTEXTS)
        try:
            return self.matrices[Action(action)].copy()
        except ValueError:
            raise InvalidInputError(f"context transition: unknown action {action!r}") from None

    def per_frame(self, action: Action | None, *, completed: bool) -> np.ndarray:
        """The transition of one frame (eq. 27): T once the action has completed, else (1 - k) I + k T.

        The paper applies the identity while an action runs (k = ``per_frame_transition_scale`` = 0);
        a small leak lets a loss be recognised before the action ends.
        """
        t = self.matrix(action)
        if completed:
            return t
        k = self.cfg.per_frame_transition_scale
        return (1.0 - k) * np.eye(NUM_CONTEXTS) + k * t


class ContextObservationModel:
    """p(Theta | c) = prod_i p(theta_i | c) after eq. 31, shared by the filter and the planner.

    ``cfg.observation_table[i][c]`` is p(theta_i = 1 | c). In Visible, p(theta_Target = 1) is
    multiplied by the depth coefficient xi(d) of eq. 32 (:func:`tracker.sensor.depth_coefficient`).
    The two users differ on purpose in what they know: the filter gives d as the measured
    camera-target distance and the in-view share m of the particle belief, the planner gives d as
    its robot-target cell distance and no m (its states carry no view).

    Args:
        cfg: the context section (observation table).
        sensor: the sensor section (beta = depth_slope and d_max of eq. 32).
    """

    def __init__(self, cfg: ContextConfig, sensor: SensorConfig) -> None:
        self.table = np.asarray(cfg.observation_table, dtype=np.float64)  # [feature i, context c]
        self.sensor = sensor

    def feature_probabilities(self, contexts, *, distance=None, in_view: float | None = None) -> np.ndarray:
        """p(theta_i = 1 | c) for each row: (B,) contexts -> (B, 4) over the features of Theta.

        Args:
            contexts: (B,) context indices.
            distance: camera-target distance d (a number, or (B,)); when given, Visible's
                p(theta_Target = 1) is multiplied by xi(d) (eq. 32).
            in_view: share m of the target belief inside the current field of view (occlusion
                aware). As in the sensor model of eq. 13, a Visible target is detected with the
                table's probability only if it is in f(q); outside it, detections come at the false
                detection rate of Occluded: p(theta_Target = 1 | V) = m p_V + (1 - m) p_O. So a miss
                while the belief lies outside the view is no evidence against Visible.
        """
        c = np.asarray(contexts, dtype=np.int64)
        p = self.table[:, c].T.copy()
        visible = c == Context.VISIBLE
        if distance is not None:
            p[:, 0] = np.where(visible, p[:, 0] * depth_coefficient(distance, self.sensor), p[:, 0])
        if in_view is not None:
            m = float(in_view)
            p[:, 0] = np.where(visible, m * p[:, 0] + (1.0 - m) * self.table[0, Context.OCCLUDED], p[:, 0])
        return p

    @staticmethod
    def probability(theta: np.ndarray, feature_probabilities: np.ndarray) -> np.ndarray:
        """p(Theta | c) = prod_i p(theta_i | c): theta (..., 4) in [0, 1] against (..., 4) p(theta_i = 1 | c).

        Fractional features interpolate linearly between the two outcomes.
        """
        return np.prod(theta * feature_probabilities + (1.0 - theta) * (1.0 - feature_probabilities), axis=-1)

    def likelihood(self, theta, *, target_distance: float | None = None, in_view: float | None = None) -> np.ndarray:
        """p(Theta | c) for each context c: the filter's likelihood of a measured Theta (eq. 23).

        Args:
            theta: (..., 4) features (theta_Target, theta_OR, theta_Depth, theta_Human) in [0, 1].
            target_distance: the detection's camera distance d, or None.
            in_view: the in-view share m (see :meth:`feature_probabilities`), or None.

        Returns:
            (..., 4) likelihood per context (V, O, D, I).

        Raises:
            InvalidInputError: theta has the wrong last dimension, or non-finite or out-of-range values;
                target_distance is non-finite or negative; in_view is not a fraction.
        """
        th = np.asarray(theta, dtype=np.float64)
        if th.ndim == 0 or th.shape[-1] != 4:
            raise InvalidInputError(f"context features: expected (..., 4) (target, overlap, depth_drop, human), got shape {th.shape}")
        if not np.all(np.isfinite(th)):
            raise InvalidInputError(f"context features: non-finite value in theta {th.tolist()}")
        if np.any((th < 0.0) | (th > 1.0)):
            raise InvalidInputError(f"context features: values must lie in [0, 1], got {th.tolist()}")
        if target_distance is not None and not (
            isinstance(target_distance, (int, float, np.floating, np.integer)) and np.isfinite(target_distance) and target_distance >= 0.0
        ):
            raise InvalidInputError(f"context features: target_distance must be a finite distance >= 0, got {target_distance!r}")
        if in_view is not None and not (isinstance(in_view, (int, float, np.floating, np.integer)) and 0.0 <= in_view <= 1.0):
            raise InvalidInputError(f"context features: in_view must be a fraction in [0, 1], got {in_view!r}")
        p = self.feature_probabilities(np.arange(NUM_CONTEXTS), distance=target_distance, in_view=in_view)
        return self.probability(th[..., None, :], p)


def encode_theta(target: int, overlap: int, depth: int, human: int) -> int:
    """Theta = (theta_Target, theta_OR, theta_Depth, theta_Human) -> 0..15 (bit i = feature i), the planner's observation."""
    return int(bool(target)) | int(bool(overlap)) << 1 | int(bool(depth)) << 2 | int(bool(human)) << 3


def decode_theta(observation: int | np.ndarray) -> np.ndarray:
    """0..15 -> (..., 4) array of the feature bits (theta_Target, theta_OR, theta_Depth, theta_Human)."""
    o = np.asarray(observation, dtype=np.int64)
    return (o[..., None] >> np.arange(4)) & 1


def _apply_floor(b: np.ndarray, floor: float | np.ndarray) -> np.ndarray:
    """Raise entries below ``floor`` (a scalar or one value per state) to it and rescale the rest
    so that the vector sums to 1."""
    floor = np.broadcast_to(np.asarray(floor, dtype=np.float64), b.shape)
    if not np.any(floor > 0.0):
        return b
    b = b.copy()
    low = np.zeros(b.shape, dtype=bool)
    for _ in range(b.size):
        new_low = low | (b < floor)
        if np.array_equal(new_low, low):
            break
        low = new_low
        rest = b[~low].sum()
        b[low] = floor[low]
        if rest > 0.0:
            b[~low] *= (1.0 - floor[low].sum()) / rest
    return b


class ContextBelief(Protocol):
    """What the agent asks of a context estimator, whatever it is inside.

    The naive-Bayes recursion of eq. 22-23 (:class:`ContextEstimator`) is one implementation; an
    oracle fed the true context, or a learned estimator with a memory, are others.
    """

    @property
    def belief(self) -> np.ndarray:
        """(4,) b(s) over (Visible, Occluded, Disappearance, Irrecoverable), summing to 1."""
        ...

    def step(self, theta, action: Action | None, completed: bool, target_distance: float | None = None,
             in_view: float | None = None) -> np.ndarray:
        """Advance one frame with the features Theta (eq. 31) and the running action; returns b(s)."""
        ...

    def declare(self, context: Context) -> None:
        """Hold the belief at one context (the failure timeout declares Irrecoverable)."""
        ...

    def reset(self) -> None:
        """Back to the initial belief."""
        ...


class ContextEstimator:
    """The naive-Bayes context belief of eq. 22-23, advanced one frame at a time (a :class:`ContextBelief`).

    The initial belief is ``cfg.initial_belief`` (the target in view). Each frame predicts with the
    running action's transitions (eq. 22, 27) and corrects with the features Theta (eq. 23); the
    result is floored at ``cfg.belief_floor`` except on Irrecoverable, which no feature tells from
    Disappearance: it is reached through the transitions of fig. 4 (failed actions) and the
    failure timeout only.

    Args:
        cfg: the context section.
        sensor: the sensor section (eq. 32).
    """

    def __init__(self, cfg: ContextConfig, sensor: SensorConfig) -> None:
        self.cfg = cfg
        self.transitions = ContextTransitionModel(cfg)
        self.observations = ContextObservationModel(cfg, sensor)
        self._floor = np.full(NUM_CONTEXTS, cfg.belief_floor)
        self._floor[Context.IRRECOVERABLE] = 0.0
        self.reset()

    def initial_belief(self) -> np.ndarray:
        return np.array(self.cfg.initial_belief, dtype=np.float64)

    @property
    def belief(self) -> np.ndarray:
        """A copy of the current b(s) over (V, O, D, I)."""
        return self._belief.copy()

    @belief.setter
    def belief(self, value) -> None:
        """Replace b(s); validated and normalised, InvalidInputError if malformed."""
        b = _check_belief(value)
        self._belief = b / b.sum()

    def reset(self) -> None:
        self._belief = self.initial_belief()

    def declare(self, context: Context) -> None:
        """b(s) = 1 on ``context`` and ``belief_floor`` on the others, normalised."""
        b = np.full(NUM_CONTEXTS, self.cfg.belief_floor)
        b[context] = 1.0
        self.belief = b / b.sum()

    def predict(self, belief, action: Action | None, *, completed: bool) -> np.ndarray:
        """b'(s') = sum_s M(s, s') b(s), eq. 22, with M of eq. 27 (:meth:`ContextTransitionModel.per_frame`).

        Raises:
            InvalidInputError: the belief is malformed (wrong shape, NaN/inf, negative, all zero).
        """
        b = _check_belief(belief)
        b = b / b.sum()
        out = b @ self.transitions.per_frame(action, completed=completed)
        return out / out.sum()

    def correct(self, belief, theta, *, target_distance: float | None = None, in_view: float | None = None) -> np.ndarray:
        """b(s) = eta p(Theta | s) b'(s), eq. 23, then floored.

        Entries below the floor are raised to it and the others rescaled so that the sum stays 1;
        entries above the floor keep their ratios.

        Raises:
            InvalidInputError: a malformed belief or theta (see :meth:`ContextObservationModel.likelihood`).
        """
        b = _check_belief(belief)
        b = b / b.sum()
        lik = self.observations.likelihood(theta, target_distance=target_distance, in_view=in_view)
        if lik.shape != (NUM_CONTEXTS,):
            raise InvalidInputError(f"context features: expected one feature vector of 4, got shape {np.shape(theta)}")
        post = lik * b
        total = post.sum()
        if not (np.isfinite(total) and total > 0.0):
            raise InvalidInputError(f"context update: posterior vanished (likelihood {lik.tolist()}, belief {b.tolist()})")
        return _apply_floor(post / total, self._floor)

    def step(self, theta, action: Action | None, completed: bool, target_distance: float | None = None,
             in_view: float | None = None) -> np.ndarray:
        """Predict with the running action (eq. 22, 27), correct with Theta (eq. 23); returns the new belief.

        On InvalidInputError the belief is left unchanged.
        """
        predicted = self.predict(self._belief, action, completed=completed)
        self._belief = self.correct(predicted, theta, target_distance=target_distance, in_view=in_view)
        return self._belief.copy()


class OracleContext:
    """b(s) one-hot on the true context, read from the ground truth each frame (a :class:`ContextBelief`).

    An evaluation baseline: what the tracker would do with perfect context estimation. The
    failure timeout still declares Irrecoverable (:meth:`declare`) until the next frame's truth.

    Args:
        truth: returns the true context of the frame being processed.
    """

    def __init__(self, truth: Callable[[], Context]) -> None:
        self.truth = truth
        self.reset()

    @property
    def belief(self) -> np.ndarray:
        return self._belief.copy()

    def step(self, theta, action: Action | None, completed: bool, target_distance: float | None = None,
             in_view: float | None = None) -> np.ndarray:
        """The true context of this frame, one-hot (the features are not used)."""
        self.declare(self.truth())
        return self.belief

    def declare(self, context: Context) -> None:
        self._belief = np.eye(NUM_CONTEXTS)[Context(context)]

    def reset(self) -> None:
        self.declare(Context.VISIBLE)
