"""Estimator benchmark: predict+update per frame and IG of 256 candidate views.

Prints wall time (median of repeated runs) at 2,000, 20,000 and 100,000 particles, each with its
ratio to the 33.3 ms frame period of a 30 fps camera. Runs on one core (BLAS threads pinned to
1 before numpy is imported) and takes well under a minute. Figures are noisy on a shared
machine; compare ratios from the same run.

    python bench/estimator.py [--quick]

Cases:
  step hit       predict (mixed context belief, occluder point, person) + update with a detection
  step miss      predict + update without a detection, one box and one sphere occluder and a
                 160 x 120 depth image (the occlusion-aware branch of eq. 13)
  IG 256         information_gain for 256 candidate poses, no occluders
  IG 256 + occ   the same with a box and a sphere occluder (the goal of issue #16: <= 10 ms at
                 2,000 particles); the belief is broad (variance 0.3 m^2), as after a loss
  IG 256 + lab   the same poses and occluders plus the lab world's ten obstacles (walls and
                 furniture, as the view selection passes them), a tracked belief (0.02 m^2)
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from tracker.config import TrackerConfig  # noqa: E402
from tracker.information import information_gain  # noqa: E402
from tracker.kinematics import camera_poses, look_at_angles  # noqa: E402
from tracker.motion import MotionContext  # noqa: E402
from tracker.particles import ParticleFilter  # noqa: E402
from hsr_bridge.sim import load_world  # noqa: E402
from tracker.types import BoxOccluder, CameraIntrinsics, SphereOccluder  # noqa: E402

FRAME_S = 1.0 / 30.0


def timed(fn, *, budget_s: float, min_reps: int = 3, max_reps: int = 500) -> tuple[float, float]:
    """Median wall time and median CPU time (s) of fn() over repetitions filling about budget_s.

    The CPU time (this process) is the steadier figure on a machine shared with other work.
    """
    fn()  # warm-up
    wall: list[float] = []
    cpu: list[float] = []
    start = time.perf_counter()
    while len(wall) < max_reps and (len(wall) < min_reps or time.perf_counter() - start < budget_s):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter timing budget per case")
    ap.add_argument("--sizes", type=int, nargs="*", default=[2000, 20000, 100000])
    args = ap.parse_args(argv)
    budget = 0.3 if args.quick else 1.0

    k = CameraIntrinsics.from_fov(160, 120, 58.0, 45.0)
    target = np.array([2.0, 0.0, 0.7])
    q_now = np.zeros(5)
    q_now[3:5] = look_at_angles(q_now, target)
    pose = camera_poses(q_now)
    occ = [BoxOccluder(center=(1.2, 0.4, 0.5), size=(0.4, 0.6, 1.0)), SphereOccluder(center=(1.5, -0.4, 0.9), radius=0.25)]
    lab = tuple(load_world("lab").world_map().obstacles) + tuple(occ)
    depth = np.full((120, 160), 3.0, dtype=np.float32)
    depth[40:80, 60:100] = np.nan
    mctx = MotionContext(
        velocity=np.array([0.1, 0.0, 0.0]),
        occluder_points=np.array([[1.2, 0.4, 0.7]]),
        camera_position=pose[:3, 3],
        people=np.array([[3.0, 1.0, 1.0]]),
        last_estimate=target,
    )
    b_ctx = np.array([0.7, 0.2, 0.08, 0.02])
    rng = np.random.default_rng(0)
    m = 256
    qc = np.column_stack([rng.uniform(-1.0, 4.0, m), rng.uniform(-2.0, 2.0, m), np.zeros((m, 3))])
    qc[:, 2] = np.arctan2(target[1] - qc[:, 1], target[0] - qc[:, 0]) + rng.normal(0.0, 0.3, m)
    qc[:, 3:5] = look_at_angles(qc, target)
    poses = camera_poses(qc)

    print(f"estimator benchmark, one core, ratios to the {FRAME_S * 1e3:.1f} ms frame of a 30 fps camera")
    print(f"{'particles':>10} {'case':<14} {'wall ms':>10} {'x frame':>9} {'cpu ms':>10} {'x frame':>9}")
    for n in args.sizes:
        cfg = TrackerConfig().replace(particles__num_particles=n, particles__ess_threshold=n / 2)
        pf = ParticleFilter(cfg, np.random.default_rng(1), initial_mean=target, initial_cov=0.05)
        det = target + 0.05

        def step_hit() -> None:
            pf.predict(b_ctx, FRAME_S, mctx)
            pf.update(pose, k, target_point=det)

        def step_miss() -> None:
            pf.predict(b_ctx, FRAME_S, mctx)
            pf.update(pose, k, occluders=occ, depth=depth)

        rows = [("step hit", timed(step_hit, budget_s=budget)), ("step miss", timed(step_miss, budget_s=budget))]
        pf.reset(target, 0.3)
        belief = pf.belief
        rows.append(("IG 256", timed(lambda: information_gain(belief, poses, k, cfg.sensor), budget_s=budget)))
        rows.append(("IG 256 + occ", timed(lambda: information_gain(belief, poses, k, cfg.sensor, occ), budget_s=budget)))
        pf.reset(target, 0.02)
        tracked = pf.belief
        rows.append(("IG 256 + lab", timed(lambda: information_gain(tracked, poses, k, cfg.sensor, lab), budget_s=budget)))
        for name, (t, c) in rows:
            print(f"{n:>10} {name:<14} {t * 1e3:>10.3f} {t / FRAME_S:>9.3f} {c * 1e3:>10.3f} {c / FRAME_S:>9.3f}")
    print("targets (one core): step at 2,000 < 1 ms; IG 256 + occ at 2,000 <= 10 ms; step at 100,000 <= 20 ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
