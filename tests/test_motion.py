"""Context-conditioned hybrid motion model, eq. 3-6 and 35-37."""

import math

import numpy as np
import pytest

from tracker.config import MotionConfig
from tracker.motion import MotionContext, predict, redraw_probability
from tracker.types import InvalidInputError

# Wide height band so that clipping does not bias the moments (all means are >= 4.5 sd inside).
CFG = MotionConfig(context_redraw_time_s=0.01, target_height_range=(-10.0, 10.0))


def gaussian_mixture_moments(weights, means, variances):
    """Mean and covariance of sum_c w_c N(mu_c, s_c^2 I) (isotropic components)."""
    w = np.asarray(weights, dtype=float)
    mu = np.asarray(means, dtype=float)
    mean = w @ mu
    cov = sum(wc * (s2 * np.eye(3) + np.outer(m, m)) for wc, m, s2 in zip(w, mu, variances)) - np.outer(mean, mean)
    return mean, cov


def test_cloud_moments_equal_analytic_mixture_for_long_steps():
    # dt = 1 s >> redraw time 0.01 s: every non-Visible particle is redrawn (rho = 1 - e^-100).
    n = 200_000
    dt = 1.0
    x0 = np.array([1.0, 2.0, 0.8])
    particles = np.tile(x0, (n, 1))
    b = np.array([0.4, 0.3, 0.2, 0.1])
    cam = np.array([0.0, 0.0, 1.0])
    occ = np.array([[2.0, 0.0, 0.7], [0.0, 3.0, 0.9]])
    people = np.array([[-1.0, -1.0, 1.0], [3.0, 1.0, 1.2], [0.5, -2.0, 0.9]])
    v = np.array([0.3, -0.2, 0.0])
    last = np.array([1.5, 1.5, 0.5])
    mctx = MotionContext(velocity=v, occluder_points=occ, camera_position=cam, people=people, last_estimate=last)
    out = predict(particles, b, dt, mctx, CFG, np.random.default_rng(5))

    # Components, computed here: Visible x0 + v dt with sigma_x^2 dt; Occluded behind each occluder
    # point along the horizontal camera->occluder direction; one Gaussian per person; Irrecoverable.
    ws, mus, vs = [b[0]], [x0 + v * dt], [CFG.sigma_x2 * dt]
    for p in occ:
        u = np.array([p[0] - cam[0], p[1] - cam[1], 0.0])
        u /= np.linalg.norm(u)
        ws.append(b[1] / len(occ))
        mus.append(p + CFG.delta_offset * u)
        vs.append(CFG.sigma_occ2)
    for p in people:
        ws.append(b[2] / len(people))
        mus.append(p)
        vs.append(CFG.sigma_human2)
    ws.append(b[3])
    mus.append(last)
    vs.append(CFG.irrecoverable_sigma2)
    mean, cov = gaussian_mixture_moments(ws, mus, vs)

    # Sampling error: sd of the sample mean is sqrt(cov_ii / n) (~ 0.0035 m here); allow 5 sd.
    # The sample covariance has sd ~ sqrt((kurtosis-adjusted) 2 / n) * cov; allow 3 % (> 5 sd).
    sd_mean = np.sqrt(np.diag(cov) / n)
    assert np.all(np.abs(out.mean(axis=0) - mean) < 5 * sd_mean)
    np.testing.assert_allclose(np.cov(out.T), cov, atol=0.03 * np.max(np.diag(cov)))


def test_visible_spread_is_frame_rate_independent():
    n = 100_000
    b = np.array([1.0, 0.0, 0.0, 0.0])
    mctx = MotionContext(velocity=np.array([0.5, 0.0, 0.0]))
    x0 = np.zeros((n, 3))
    x0[:, 2] = 1.0
    fast = x0
    rng = np.random.default_rng(6)
    for _ in range(30):  # 30 steps of 1/30 s
        fast = predict(fast, b, 1.0 / 30.0, mctx, CFG, rng)
    slow = predict(x0, b, 1.0, mctx, CFG, rng)  # one step of 1 s
    for cloud in (fast, slow):
        np.testing.assert_allclose(cloud.mean(axis=0), [0.5, 0.0, 1.0], atol=5 * math.sqrt(CFG.sigma_x2 / n))
        # var = sigma_x^2 * 1 s; sd of a sample variance is var sqrt(2 / n) = 0.45 % of it.
        np.testing.assert_allclose(cloud.var(axis=0), CFG.sigma_x2, rtol=0.025)


def test_redraw_fraction_follows_redraw_time():
    cfg = MotionConfig(context_redraw_time_s=1.0, irrecoverable_sigma2=1e-6, sigma_x2=1e-6, target_height_range=(-10.0, 10.0))
    n = 100_000
    x = np.zeros((n, 3))
    mctx = MotionContext(last_estimate=np.array([5.0, 0.0, 0.0]))
    out = predict(x, np.array([0.0, 0.0, 0.0, 1.0]), 0.5, mctx, cfg, np.random.default_rng(7))
    moved = np.linalg.norm(out - [5.0, 0.0, 0.0], axis=1) < 0.1
    stayed = np.linalg.norm(out, axis=1) < 0.1
    rho = 1.0 - math.exp(-0.5)
    assert redraw_probability(0.5, cfg) == pytest.approx(rho, rel=1e-12)
    assert np.all(moved | stayed)
    assert abs(moved.mean() - rho) < 5 * math.sqrt(rho * (1 - rho) / n)


def test_fallbacks_without_occluder_or_person_are_a_zero_velocity_walk():
    n = 50_000
    x = np.tile([1.0, 1.0, 1.0], (n, 1))
    mctx = MotionContext(velocity=np.array([1.0, 0.0, 0.0]))  # velocity applies to Visible only
    out = predict(x, np.array([0.0, 0.5, 0.5, 0.0]), 1.0, mctx, CFG, np.random.default_rng(8))
    np.testing.assert_allclose(out.mean(axis=0), [1.0, 1.0, 1.0], atol=5 * math.sqrt(CFG.sigma_x2 / n))
    np.testing.assert_allclose(out.var(axis=0), CFG.sigma_x2, rtol=0.04)


def test_heights_are_clipped_and_speed_limited():
    cfg = MotionConfig(target_height_range=(0.5, 1.0), max_target_speed=1.0)
    x = np.tile([0.0, 0.0, 0.75], (10_000, 1))
    mctx = MotionContext(velocity=np.array([3.0, 4.0, 0.0]))  # 5 m/s -> clipped to 1 m/s
    out = predict(x, np.array([1.0, 0.0, 0.0, 0.0]), 2.0, mctx, cfg, np.random.default_rng(9))
    assert out[:, 2].min() >= 0.5 and out[:, 2].max() <= 1.0
    assert np.any(out[:, 2] == 0.5) and np.any(out[:, 2] == 1.0)
    np.testing.assert_allclose(out[:, :2].mean(axis=0), [1.2, 1.6], atol=0.02)


def test_bad_inputs_raise():
    x = np.zeros((4, 3))
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidInputError, match="context belief"):
        predict(x, [np.nan, 1, 0, 0], 0.1, MotionContext(), CFG, rng)
    with pytest.raises(InvalidInputError, match="dt"):
        predict(x, [1, 0, 0, 0], -0.1, MotionContext(), CFG, rng)
    with pytest.raises(InvalidInputError, match="people"):
        predict(x, [1, 0, 0, 0], 0.1, MotionContext(people=np.array([[np.inf, 0, 0]])), CFG, rng)
