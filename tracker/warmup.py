"""Prepare a process for the agent's real-time loop: load the compiled code, exempt the start-up heap
from the garbage collector.

:class:`tracker.AgentRunner` calls both before its loop starts (:meth:`~tracker.AgentRunner.prepare`).

**Compiled code** (:func:`warm_up`).

The per-pair visibility test, ``keep_in_world`` and the context POMDP's step are compiled on
first use and cached next to their modules: the first process after an install compiles them
(about 7 s on a 2-core machine), every later one loads them (about 0.5 s). Either would make the
first agent cycle overrun the watchdog's ``safety.cycle_stall_s``. :func:`warm_up` calls each
compiled function once, on small inputs of the types the agent passes (float64 points and poses,
a float32 depth image).

**The start-up heap** (:func:`freeze_heap`). A full pass of Python's cyclic garbage collector visits
every object it tracks, and one can fall into any cycle. After the imports (numba, numpy, the ROS
client...) the process holds about 120,000 such objects, and a full pass over them took 60-90 ms on
a 2-core machine, on top of a cycle that may already hold a 0.2 s planner decision. The modules,
the configuration, the agent and the world live for the whole run, so they are frozen out of the
collector's passes (:func:`gc.freeze`), which then visit only what the run created since.
"""

from __future__ import annotations

import gc
import time

import numpy as np

from .config import TrackerConfig
from .context_pomdp import ContextPOMDP
from .kinematics import camera_poses
from .motion import keep_in_world
from .sensor import occluded, visible
from .types import BoxOccluder, CameraIntrinsics, SphereOccluder, WorldMap

__all__ = ["freeze_heap", "warm_up"]

_done = False
_frozen = False


def warm_up() -> float:
    """Call every compiled function of the tracker once; returns the seconds it took (0 once done)."""
    global _done
    if _done:
        return 0.0
    t0 = time.perf_counter()
    cfg = TrackerConfig()
    k = CameraIntrinsics.from_fov(32, 24, 58.0, 45.0)
    pts = np.random.default_rng(0).normal((1.5, 0.0, 0.8), 0.5, (64, 3))
    poses = camera_poses(np.zeros((2, 5)))
    occ = [BoxOccluder(center=(1.0, 0.0, 0.5), size=(0.2, 0.2, 0.2)), SphereOccluder(center=(2.0, 0.0, 0.8), radius=0.2)]
    visible(pts, poses, k, cfg.sensor, occ)
    visible(pts, poses[0], k, cfg.sensor, occ, depth=np.ones((24, 32), np.float32))
    occluded(pts, poses[:, :3, 3], occ)
    keep_in_world(pts.copy(), WorldMap(bounds=(-1.0, 1.0, -1.0, 1.0), obstacles=(BoxOccluder(center=(0.0, 0.0, 0.3), size=(0.5, 0.5, 0.6)),)),
                  cfg.motion)
    model = ContextPOMDP(cfg, grid_shape=(4, 4), resolution=0.5, info_gain=np.zeros(3), sight=np.ones((3, 1)), durations=np.ones(3))
    states = np.zeros((2, 7), np.int64)
    model.step(states, np.full(2, 0.5), np.array([0, 1], np.int64))  # one action or one per row: the same kernel
    model.default_policy(states, np.zeros(2, np.int64), 1)
    _done = True
    return time.perf_counter() - t0


def freeze_heap() -> int:
    """Collect, then exempt every object alive now from the collector's later passes; returns how
    many are exempt (0 when done before: it freezes once per process).

    Once per process, so that a process that starts many runners one after another (a test suite)
    freezes only what existed before the first. A frozen object is never collected: garbage among
    them stays, which is bounded by what was alive at that moment.
    """
    global _frozen
    if _frozen:
        return 0
    gc.collect()
    gc.freeze()
    _frozen = True
    return gc.get_freeze_count()
