"""01: the estimator alone. A target sits 2 m in front of the camera; we feed detections, then
misses, and watch the belief (paper section 2: eq. 13's sensor model learns from misses too).

Run: python examples/01_particle_filter.py
"""

import numpy as np

from tracker import CameraIntrinsics, TrackerConfig, camera_pose
from tracker.motion import MotionContext
from tracker.particles import ParticleFilter

config = TrackerConfig()
rng = np.random.default_rng(0)
intrinsics = CameraIntrinsics.from_fov(160, 120)
q = np.zeros(5)  # robot at the origin, head straight ahead
pose = camera_pose(q)
target = np.array([2.0, 0.0, 0.9])

pf = ParticleFilter(config, rng, initial_mean=target + [0.5, 0.5, 0.0], initial_cov=1.0)
visible_only = np.array([1.0, 0.0, 0.0, 0.0])  # context belief b(s): Visible
still = MotionContext(velocity=np.zeros(3), occluder_points=np.zeros((0, 3)), camera_position=pose[:3, 3],
                      people=np.zeros((0, 3)), last_estimate=pf.estimate())

for k in range(20):
    pf.predict(visible_only, 0.1, still)
    z = target + rng.normal(0.0, 0.05, 3)  # a detection's 3D point
    pf.update(pose, intrinsics, target_point=z)
print("after 20 hits: estimate", pf.estimate().round(3), "entropy", round(pf.entropy(), 2))

for k in range(10):  # the target is gone: the detector sees nothing, in-view particles lose weight
    pf.predict(visible_only, 0.1, still)
    pf.update(pose, intrinsics, target_point=None)
b = pf.belief
print("after 10 misses: ESS", round(b.ess(), 1), "of", len(b.weights()), "particles; estimate", pf.estimate().round(3))
