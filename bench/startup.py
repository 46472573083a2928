"""Start-up cost of the compiled code (numba): import, and the first call of each compiled group.

The per-pair visibility test (``tracker._visibility``), ``keep_in_world`` and the simulator's ray
casting and depth noise are compiled on first use and cached next to their modules (``cache=True``):
the first process after an install compiles them, every later one loads them. Prints the import of
numba and of the packages, then the first call of the tracker's and of the simulator's compiled
functions, from the cache as it is or, with ``--cold``, compiled from scratch into an empty cache
directory (what the first run after ``pip install`` pays).

    python bench/startup.py
    python bench/startup.py --cold
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cold", action="store_true", help="compile from scratch into an empty cache directory")
    args = p.parse_args(argv)
    if "numba" in sys.modules:
        print("startup: numba is already imported; run this script in a fresh process", file=sys.stderr)
        return 2
    if args.cold:
        os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="activetrack-numba-")

    t0 = time.perf_counter()
    import numba  # noqa: F401
    t1 = time.perf_counter()
    import numpy as np

    from hsr_bridge.sim import SimulatedHSR, load_world
    from tracker.config import TrackerConfig
    from tracker.kinematics import camera_poses
    from tracker.motion import keep_in_world
    from tracker.sensor import occluded, visible
    from tracker.types import BoxOccluder, CameraIntrinsics, SphereOccluder, WorldMap
    t2 = time.perf_counter()

    cfg = TrackerConfig()
    k = CameraIntrinsics.from_fov(160, 120, 58.0, 45.0)
    pts = np.random.default_rng(0).normal(size=(100, 3))
    poses = camera_poses(np.zeros((2, 5)))
    occ = [BoxOccluder(center=(1.0, 0.0, 0.0), size=(1.0, 1.0, 1.0)), SphereOccluder(center=(2.0, 0.0, 0.0), radius=0.3)]
    visible(pts, poses, k, cfg.sensor, occ)
    visible(pts, poses[0], k, cfg.sensor, depth=np.ones((120, 160), np.float32))
    occluded(pts, poses[:, :3, 3], occ)
    keep_in_world(pts.copy(), WorldMap(bounds=(-1.0, 1.0, -1.0, 1.0), obstacles=()), cfg.motion)
    t3 = time.perf_counter()
    sim = SimulatedHSR(load_world("lab"), None, cfg, seed=0, sensing="realistic")
    sim.observe()
    t4 = time.perf_counter()

    where = "compiled from scratch" if args.cold else "from the cache (compiled if it was empty)"
    print(f"import numba {t1 - t0:.2f} s; import tracker and hsr_bridge.sim {t2 - t1:.2f} s")
    print(f"first calls, {where}: tracker (visibility, depth test, keep_in_world) {t3 - t2:.2f} s; "
          f"simulator (one frame: ray casting, depth noise, laser) {t4 - t3:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
