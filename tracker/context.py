"""Context belief b(s) over (Visible, Occluded, Disappearance, Irrecoverable), paper section 3.3.

The belief follows the POMDP recursion of eq. 22-23:

* prediction (eq. 22) ``b'(s') = sum_s T(s, a, s') b(s)`` with the action-dependent transitions of
  fig. 4, applied as in eq. 27: the full T when the running action completes; while it runs the
  paper applies the identity, here a small leak ``(1 - k) I + k T`` with
  ``k = ContextConfig.per_frame_transition_scale`` so that a loss can be recognised before the action
  ends (k = 0 is the paper's rule);
* correction (eq. 23) ``b(s) = eta p(Theta | s) b'(s)`` with the feature likelihood
  ``p(Theta | s) = prod_i p(theta_i | s)`` that follows eq. 31, whose Visible entry for theta_Target is
  scaled by the depth coefficient xi(d) of eq. 32.

Matrices are indexed [s, s'] (rows: from, columns: to); vectors by :class:`~tracker.types.Context`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .config import ContextConfig, SensorConfig
from .sensor import depth_coefficient
from .types import Action, Context, InvalidInputError

__all__ = ["ContextBelief", "ContextModel", "ContextEstimator"]

NUM_CONTEXTS = len(Context)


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


class ContextModel:
    """Transitions, feature likelihood and the Bayes recursion of the context belief (eq. 22-23, 27, 31-32).

    Args:
        cfg: the context section (observation table, transition matrices, floor, per-frame leak).
        sensor: the sensor section (beta = depth_slope and d_max of eq. 32).
    """

    def __init__(self, cfg: ContextConfig, sensor: SensorConfig) -> None:
        self.cfg = cfg
        # Irrecoverable has no floor: no feature tells it from Disappearance, so it is reached
        # through the transitions of fig. 4 (failed actions) and the failure timeout only.
        self._floor = np.full(NUM_CONTEXTS, cfg.belief_floor)
        self._floor[Context.IRRECOVERABLE] = 0.0
        self.sensor = sensor
        self._p1 = np.asarray(cfg.observation_table, dtype=np.float64)  # [feature i, state s] = p(theta_i=1|s)
        self._transitions = {
            Action.TRACK: np.asarray(cfg.transition_track, dtype=np.float64),
            Action.SEARCH: np.asarray(cfg.transition_search, dtype=np.float64),
            Action.ACTIVE_MOVE: np.asarray(cfg.transition_active_move, dtype=np.float64),
        }

    def transition_matrix(self, action: Action | None) -> np.ndarray:
        """T(s, a, s') as a (4, 4) row-stochastic matrix, rows s and columns s' (fig. 4); identity for None."""
        if action is None:
            return np.eye(NUM_CONTEXTS)
        try:
            return self._transitions[Action(action)].copy()
        except (ValueError, KeyError):
            raise InvalidInputError(f"context transition: unknown action {action!r}") from None

    def depth_coefficient(self, d: float | np.ndarray) -> np.ndarray:
        """xi(d) of eq. 32 with beta = sensor.depth_slope and d_max = sensor.d_max."""
        return depth_coefficient(d, self.sensor)

    def observation_likelihood(self, theta, *, target_distance: float | None = None, in_view: float | None = None) -> np.ndarray:
        """p(Theta | s) = prod_i p(theta_i | s) for each state s (after eq. 31).

        Args:
            theta: (..., 4) features (theta_Target, theta_OR, theta_Depth, theta_Human) in [0, 1]; 0/1
                normally, fractional values interpolate linearly between the two outcomes.
            target_distance: camera-target distance d; when given, p(theta_Target = 1 | Visible) is
                multiplied by xi(d) of eq. 32.
            in_view: share m of the target belief inside the current field of view (occlusion
                aware). As in the sensor model of eq. 13, a Visible target is detected with the
                table's probability only if it is in f(q); outside it detections come at the
                false-detection rate of the other states: p(theta_Target=1 | V) = m p_V + (1 - m) p_O.
                So a miss while the belief lies outside the view is no evidence against Visible.

        Returns:
            (..., 4) likelihood per state (V, O, D, I).

        Raises:
            InvalidInputError: theta has the wrong last dimension, or non-finite or out-of-range values;
                target_distance is non-finite or negative.
        """
        th = np.asarray(theta, dtype=np.float64)
        if th.ndim == 0 or th.shape[-1] != 4:
            raise InvalidInputError(f"context features: expected (..., 4) (target, overlap, depth_drop, human), got shape {th.shape}")
        if not np.all(np.isfinite(th)):
            raise InvalidInputError(f"context features: non-finite value in theta {th.tolist()}")
        if np.any((th < 0.0) | (th > 1.0)):
            raise InvalidInputError(f"context features: values must lie in [0, 1], got {th.tolist()}")
        p1 = self._p1
        if target_distance is not None:
            if not (isinstance(target_distance, (int, float, np.floating, np.integer)) and np.isfinite(target_distance) and target_distance >= 0.0):
                raise InvalidInputError(f"context features: target_distance must be a finite distance >= 0, got {target_distance!r}")
            p1 = p1.copy()
            p1[0, Context.VISIBLE] *= float(self.depth_coefficient(float(target_distance)))
        if in_view is not None:
            if not (isinstance(in_view, (int, float, np.floating, np.integer)) and 0.0 <= in_view <= 1.0):
                raise InvalidInputError(f"context features: in_view must be a fraction in [0, 1], got {in_view!r}")
            p1 = p1.copy()
            m = float(in_view)
            p1[0, Context.VISIBLE] = m * p1[0, Context.VISIBLE] + (1.0 - m) * p1[0, Context.OCCLUDED]
        # p(theta_i | s) = theta_i p1[i, s] + (1 - theta_i) (1 - p1[i, s]); product over features i.
        per_feature = th[..., :, None] * p1 + (1.0 - th[..., :, None]) * (1.0 - p1)
        return np.prod(per_feature, axis=-2)

    def predict(self, belief, action: Action | None, *, completed: bool) -> np.ndarray:
        """Prediction of eq. 22 with the asynchronous transitions of eq. 27.

        ``b'(s') = sum_s M(s, s') b(s)`` where M = T(., a, .) once the action has completed, and
        M = (1 - k) I + k T while it runs (k = cfg.per_frame_transition_scale; the paper's eq. 27 applies I,
        the small leak lets a loss be recognised before the action ends). ``action=None`` keeps b.

        Raises:
            InvalidInputError: the belief is malformed (wrong shape, NaN/inf, negative, all zero).
        """
        b = _check_belief(belief)
        b = b / b.sum()
        t = self.transition_matrix(action)
        if not completed:
            k = self.cfg.per_frame_transition_scale
            t = (1.0 - k) * np.eye(NUM_CONTEXTS) + k * t
        out = b @ t
        return out / out.sum()

    def update(self, belief, theta, *, target_distance: float | None = None, in_view: float | None = None) -> np.ndarray:
        """Correction of eq. 23: b(s) = eta p(Theta | s) b'(s), then floored at cfg.belief_floor.

        Entries below the floor are raised to it and the others rescaled so that the sum stays 1;
        entries above the floor keep their ratios.

        Raises:
            InvalidInputError: a malformed belief or theta (see :meth:`observation_likelihood`).
        """
        b = _check_belief(belief)
        b = b / b.sum()
        lik = self.observation_likelihood(theta, target_distance=target_distance, in_view=in_view)
        if lik.shape != (NUM_CONTEXTS,):
            raise InvalidInputError(f"context features: expected one feature vector of 4, got shape {np.shape(theta)}")
        post = lik * b
        total = post.sum()
        if not (np.isfinite(total) and total > 0.0):
            raise InvalidInputError(f"context update: posterior vanished (likelihood {lik.tolist()}, belief {b.tolist()})")
        return _apply_floor(post / total, self._floor)

    @staticmethod
    def most_likely(belief) -> Context:
        """argmax_s b(s) as a :class:`~tracker.types.Context`."""
        return Context(int(np.argmax(_check_belief(belief))))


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
    """Holds the context belief and advances it one frame at a time (eq. 22-23, 27).

    The initial belief is ``cfg.initial_belief`` (the target in view).
    """

    def __init__(self, cfg: ContextConfig, sensor: SensorConfig) -> None:
        self.model = ContextModel(cfg, sensor)
        self.reset()

    def initial_belief(self) -> np.ndarray:
        return np.array(self.model.cfg.initial_belief, dtype=np.float64)

    @property
    def belief(self) -> np.ndarray:
        """A copy of the current b(s) over (V, O, D, I)."""
        return self._belief.copy()

    @belief.setter
    def belief(self, value) -> None:
        """Replace b(s) (e.g. forced Irrecoverable); validated and normalised, InvalidInputError if malformed."""
        b = _check_belief(value)
        self._belief = b / b.sum()

    def reset(self) -> None:
        self._belief = self.initial_belief()

    def declare(self, context: Context) -> None:
        """b(s) = 1 on ``context`` and ``belief_floor`` on the others, normalised."""
        b = np.full(NUM_CONTEXTS, self.model.cfg.belief_floor)
        b[context] = 1.0
        self.belief = b / b.sum()

    def step(self, theta, action: Action | None, completed: bool, target_distance: float | None = None,
             in_view: float | None = None) -> np.ndarray:
        """Predict with the running action (eq. 22, 27), correct with Theta (eq. 23); returns the new belief.

        On InvalidInputError the belief is left unchanged.
        """
        predicted = self.model.predict(self._belief, action, completed=completed)
        updated = self.model.update(predicted, theta, target_distance=target_distance, in_view=in_view)
        self._belief = updated
        return updated.copy()
