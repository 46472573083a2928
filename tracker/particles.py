"""Particle filter over the target's 3D position, weights in log space (paper section 2.3, eq. 7-12).

The proposal is the context motion model (eq. 3-6, :mod:`tracker.motion`), so the weight update
is w_k^i proportional to w_{k-1}^i p(z_k | x_k^i, q_k) (eq. 12) with the sensor model of eq. 13
(:mod:`tracker.sensor`). Weights are kept as normalised log-weights; when the effective sample
size 1 / sum w^2 falls below ``particles.ess_threshold`` the set is resampled (residual or
systematic) and a small share of fresh particles is injected around the estimate against
degeneracy.

Guards: a non-finite pose or target point raises :class:`InvalidInputError` before the state is
touched; an update that would leave no particle with a finite weight is rejected (a miss) or
re-seeds the cloud around the detection (a hit); a hit far from every particle (a re-detection
after a loss) re-seeds most particles around the detection so the filter re-locks. The reason is
kept in :attr:`ParticleFilter.last_warning`. Weights are never NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import motion
from .config import TrackerConfig
from .information import entropy as _entropy
from .motion import MotionContext
from .sensor import SensorModel
from .types import CameraIntrinsics, InvalidInputError, Occluder

__all__ = [
    "ParticleBelief",
    "ParticleFilter",
    "residual_resample",
    "systematic_resample",
    "logsumexp",
]


def logsumexp(a: np.ndarray) -> float:
    """log(sum(exp(a))) without overflow; -inf for an empty or all -inf array."""
    a = np.asarray(a, dtype=np.float64)
    if a.size == 0:
        return -math.inf
    m = float(np.max(a))
    if m == -math.inf:
        return -math.inf
    if m == math.inf:
        return math.inf
    return m + math.log(float(np.sum(np.exp(a - m))))


@dataclass
class ParticleBelief:
    """Weighted particle approximation of p(x_k | z_1:k), eq. 7.

    Attributes:
        positions: (N, 3) float64 particle positions x^i in ``map``.
        log_weights: (N,) log-weights (need not be normalised; :meth:`weights` normalises).
    """

    positions: np.ndarray
    log_weights: np.ndarray

    def weights(self) -> np.ndarray:
        """Normalised weights w^i (sum 1); uniform if every log-weight is -inf."""
        lz = logsumexp(self.log_weights)
        n = self.log_weights.shape[0]
        if not math.isfinite(lz):
            return np.full(n, 1.0 / n)
        return np.exp(self.log_weights - lz)

    def ess(self) -> float:
        """Effective sample size 1 / sum w_i^2."""
        w = self.weights()
        return float(1.0 / np.dot(w, w))

    def mean(self) -> np.ndarray:
        """Weighted mean (3,)."""
        return self.weights() @ self.positions

    def covariance(self) -> np.ndarray:
        """Weighted covariance (3, 3) of the empirical distribution sum_i w_i delta(x - x^i)."""
        w = self.weights()
        d = self.positions - w @ self.positions
        return (d * w[:, None]).T @ d

    def mahalanobis2(self, point: np.ndarray, variance: float) -> float:
        """Squared Mahalanobis distance of ``point`` (3,) to the belief, its covariance inflated by
        ``variance`` (m^2) on each axis (a detection's); inf where that matrix is singular."""
        cov = self.covariance() + variance * np.eye(3)
        diff = np.asarray(point, dtype=np.float64) - self.mean()
        try:
            return float(diff @ np.linalg.solve(cov, diff))
        except np.linalg.LinAlgError:
            return math.inf

    def copy(self) -> "ParticleBelief":
        return ParticleBelief(self.positions.copy(), self.log_weights.copy())

    def __len__(self) -> int:
        return self.positions.shape[0]


def _check_weights(weights: np.ndarray) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or w.size == 0:
        raise InvalidInputError(f"weights: expected a non-empty 1-D array, got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0.0) or w.sum() <= 0.0:
        raise InvalidInputError("weights: must be finite, non-negative and not all zero")
    return w / w.sum()


def residual_resample(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Residual resampling: floor(n w_i) copies of particle i, the remainder drawn multinomially.

    Args:
        weights: (N,) non-negative weights (normalised here).
        rng: random generator.
        n: number of indices to draw (default N).

    Returns:
        (n,) int indices, sorted.
    """
    w = _check_weights(weights)
    n = w.size if n is None else int(n)
    nw = n * w
    counts = np.floor(nw).astype(np.int64)
    rest = n - int(counts.sum())
    if rest > 0:
        residual = nw - counts
        counts += rng.multinomial(rest, residual / residual.sum())
    return np.repeat(np.arange(w.size), counts)


def systematic_resample(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Systematic resampling: one uniform offset, n evenly spaced pointers into the weight CDF.

    Particle i receives floor(n w_i) or ceil(n w_i) copies.

    Returns:
        (n,) int indices, sorted.
    """
    w = _check_weights(weights)
    n = w.size if n is None else int(n)
    cdf = np.cumsum(w)
    cdf[-1] = 1.0
    u = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cdf, u, side="right"), w.size - 1)


def _check_mean_cov(mean, cov) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(mean, dtype=np.float64)
    if m.shape != (3,) or not np.all(np.isfinite(m)):
        raise InvalidInputError(f"initial_mean: expected 3 finite numbers, got {mean!r}")
    c = np.asarray(cov, dtype=np.float64)
    if c.ndim == 0:
        c = float(c) * np.eye(3)
    if c.shape != (3, 3) or not np.all(np.isfinite(c)):
        raise InvalidInputError(f"initial_cov: expected a positive scalar or a finite (3, 3) matrix, got {cov!r}")
    c = 0.5 * (c + c.T)
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise InvalidInputError("initial_cov: not positive definite") from None
    return m, c


class ParticleFilter:
    """Sequential importance resampling filter of the target position (eq. 7-13).

    Attributes:
        config: the tracker configuration (particles, sensor, motion sections are used).
        belief: the current :class:`ParticleBelief`, log-weights normalised.
        last_warning: why the last update was rejected or re-seeded, else None.
        resampled: whether the last update resampled.
    """

    def __init__(
        self,
        config: TrackerConfig,
        rng: np.random.Generator,
        *,
        initial_mean: Sequence[float] | np.ndarray,
        initial_cov: float | np.ndarray,
    ) -> None:
        self.config = config
        self.rng = rng
        self.sensor = SensorModel(config.sensor)
        self.last_warning: str | None = None
        self.resampled = False
        self.belief = ParticleBelief(np.zeros((0, 3)), np.zeros(0))
        self.reset(initial_mean, initial_cov)

    @property
    def num_particles(self) -> int:
        return self.config.particles.num_particles

    def reset(self, mean: Sequence[float] | np.ndarray, cov: float | np.ndarray) -> None:
        """Re-initialise N equally weighted particles from N(mean, cov) (cov scalar = isotropic)."""
        m, c = _check_mean_cov(mean, cov)
        n = self.num_particles
        x = self.rng.multivariate_normal(m, c, size=n, method="cholesky")
        lo, hi = self.config.motion.target_height_range
        np.clip(x[:, 2], lo, hi, out=x[:, 2])
        self.belief = ParticleBelief(x, np.full(n, -math.log(n)))

    def predict(self, context_belief: np.ndarray, dt: float, mctx: MotionContext) -> None:
        """Move the particles with the context GMM proposal (eq. 6, 35-37); weights unchanged."""
        self.belief.positions = motion.predict(self.belief.positions, context_belief, dt, mctx, self.config.motion, self.rng)

    def estimate(self) -> np.ndarray:
        """Weighted mean of the particles, (3,)."""
        return self.belief.mean()

    def entropy(self) -> float:
        """Entropy of the weights, eq. 15."""
        return _entropy(self.belief.weights())

    def update(
        self,
        pose: np.ndarray,
        intrinsics: CameraIntrinsics,
        *,
        target_point: Sequence[float] | np.ndarray | None = None,
        occluders: Sequence[Occluder] = (),
        depth: np.ndarray | None = None,
    ) -> float:
        """Weight update with the sensor model (eq. 12-13), then resample if ESS is low.

        Args:
            pose: (4, 4) camera pose T_map_camera of the frame.
            intrinsics: camera intrinsics.
            target_point: (3,) detected target position in ``map``, or None (a miss).
            occluders: boxes and spheres hiding the target.
            depth: optional (H, W) depth image (m, NaN unknown).

        Returns:
            The log evidence log sum_i w_{k-1}^i p(z_k | x_k^i, q_k); -inf when a miss was
            rejected because it would have left no particle with a finite weight.

        Raises:
            InvalidInputError: non-finite or malformed pose, target point or depth image
            (raised before the belief is touched).
        """
        t = np.asarray(pose, dtype=np.float64)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise InvalidInputError(f"pose: expected a finite (4, 4) camera pose, got shape {t.shape}")
        z = None
        if target_point is not None:
            z = np.asarray(target_point, dtype=np.float64)
            if z.shape != (3,) or not np.all(np.isfinite(z)):
                raise InvalidInputError(f"target_point: expected 3 finite numbers, got {target_point!r}")
        self.last_warning = None
        self.resampled = False
        b = self.belief
        ll = self.sensor.log_likelihood(b.positions, t, intrinsics, target_point=z, occluders=occluders, depth=depth)
        if np.any(np.isnan(ll)):  # pragma: no cover - the sensor model never returns NaN
            self.last_warning = "update rejected: sensor model returned NaN"
            return -math.inf
        prior_lz = logsumexp(b.log_weights)
        new = b.log_weights + ll
        lz = logsumexp(new)
        log_evidence = lz - prior_lz

        if z is not None:
            gate = self.config.particles.relock_gate_sigmas * math.sqrt(self.config.sensor.detection_variance)
            diff = b.positions - z
            d2 = np.einsum("ni,ni->n", diff, diff)
            inside = d2 <= gate * gate
            min_count = max(1, int(math.ceil(self.config.particles.relock_min_fraction * len(b))))
            if not math.isfinite(lz) or int(inside.sum()) < min_count:
                nearest = float(np.sqrt(d2.min()))
                self._relock(z, new if math.isfinite(lz) else None)
                self.last_warning = (
                    f"re-seeded around the detection: {int(inside.sum())} particles within {gate:.2f} m of it "
                    f"(nearest {nearest:.2f} m, need {min_count})"
                )
                return log_evidence
        elif not math.isfinite(lz):
            self.last_warning = "miss rejected: it would leave no particle with a finite weight (p_d xi(d) = 1 for every particle)"
            return log_evidence

        b.log_weights = new - lz
        if b.ess() < self.config.particles.ess_threshold:
            self._resample()
        return log_evidence

    def _resample(self) -> None:
        b = self.belief
        n = len(b)
        w = b.weights()
        mean = w @ b.positions
        d = b.positions - mean
        cov = (d * w[:, None]).T @ d
        scheme = self.config.particles.resampling
        idx = residual_resample(w, self.rng) if scheme == "residual" else systematic_resample(w, self.rng)
        x = b.positions[idx]
        n_inj = int(round(self.config.particles.injection_fraction * n))
        if n_inj:
            slots = self.rng.choice(n, size=n_inj, replace=False)
            x[slots] = self._gaussian(mean, cov + self.config.particles.injection_variance * np.eye(3), n_inj)
        b.positions = x
        b.log_weights = np.full(n, -math.log(n))
        self.resampled = True

    def _gaussian(self, mean: np.ndarray, cov: np.ndarray, n: int) -> np.ndarray:
        x = self.rng.multivariate_normal(mean, 0.5 * (cov + cov.T), size=n, method="eigh")
        lo, hi = self.config.motion.target_height_range
        np.clip(x[:, 2], lo, hi, out=x[:, 2])
        return x

    def _relock(self, z: np.ndarray, log_weights: np.ndarray | None) -> None:
        """Re-seed relock_fraction of the particles around the detection z, resample the rest."""
        b = self.belief
        n = len(b)
        n_seed = n if log_weights is None else int(round(self.config.particles.relock_fraction * n))
        keep = n - n_seed
        parts = [self._gaussian(z, self.config.sensor.detection_variance * np.eye(3), n_seed)]
        if keep > 0:
            w = np.exp(log_weights - logsumexp(log_weights))
            idx = systematic_resample(w, self.rng, keep)
            parts.append(b.positions[idx])
        b.positions = np.concatenate(parts)
        b.log_weights = np.full(n, -math.log(n))
        self.resampled = True
