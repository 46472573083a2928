"""Benchmark of the built-in HSR simulator.

Prints, for each sensing profile (``realistic`` and ``ideal``, or the one given by --sensing):
* frames per second of render + sense (depth + labels, then the profile's sensors: depth noise,
  detector, encoders; no RGB) at 160x120 and 320x240 in the default world (lab), over views
  swept around the room by the head, measured as process CPU time on one core (numpy threads
  pinned to 1) and as wall time, each with its ratio to the goal of issue #16 (1,000 frames/s at
  160x120, 400 at 320x240), and the render alone (depth + labels) beside it; RGB shading
  separately;
* the real-time factor of a headless run (simulated seconds per wall second) of a scenario
  with a scripted, non-planning robot whose head looks at the true target.

The ``ideal`` profile's figures are the simulator's cost before the sensing profiles (the same
render and detector). The machine is shared with other work, so figures are noisy; repeat with
--repeat.

Examples::

    python bench/simulator.py
    python bench/simulator.py --frames 2000 --scenario mixed --sim-seconds 300 --sensing realistic
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from hsr_bridge.sim import PROFILE_NAMES, SimulatedHSR, load_world  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.kinematics import camera_pose, look_at_angles  # noqa: E402
from tracker.types import Command  # noqa: E402

GOAL_FPS = {(160, 120): 1000.0, (320, 240): 400.0}
"""Issue #16: render + detect frames/s per resolution."""


def views(sim: SimulatedHSR, n: int) -> np.ndarray:
    """n configurations: the start base pose with the head panned across its range (and some tilt)."""
    q = np.repeat(sim.robot.q[None], n, axis=0)
    lim = sim.config.limits
    q[:, 3] = np.linspace(lim.pan_min, lim.pan_max, n)
    q[:, 4] = -0.15 + 0.15 * np.sin(np.linspace(0, 6 * np.pi, n))
    q[0, 3:5] = look_at_angles(q[0], sim.state.target_center, sim.config.head)
    return q


def bench_render(width: int, height: int, frames: int, sensing: str, *, rgb: bool = False, sense: bool = True) -> tuple[float, float]:
    cfg = TrackerConfig().replace(camera__width=width, camera__height=height)
    sim = SimulatedHSR(load_world("lab"), None, cfg, seed=0, sensing=sensing)
    qs = views(sim, 64)
    poses = [camera_pose(q, cfg.head) for q in qs]
    prims = sim.primitives()
    r = sim.camera.render(poses[0], prims, sim.world.num_ids, colors=sim._colors, rgb=rgb)  # warm-up: loads the compiled code
    if sense:
        sim.sensors.measure(r, qs[0])
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for i in range(frames):
        pose = poses[i % len(poses)]
        r = sim.camera.render(pose, prims, sim.world.num_ids, colors=sim._colors, rgb=rgb)
        if sense:
            sim.sensors.measure(r, qs[i % len(qs)])
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    return frames / cpu, frames / wall


def bench_headless(scenario: str, sim_seconds: float, sensing: str) -> tuple[float, float, int]:
    sim = SimulatedHSR(None, scenario, TrackerConfig(), seed=0, sensing=sensing)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    frames = 0
    while sim.time < sim_seconds:
        pan, tilt = look_at_angles(sim.robot.q, sim.state.target_center, sim.config.head)
        sim.command(Command(pan=float(pan), tilt=float(tilt)))
        sim.observe()
        frames += 1
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    return sim.time / cpu, sim.time / wall, frames


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1000, help="frames per resolution")
    ap.add_argument("--scenario", default="mixed", help="scenario of the headless run")
    ap.add_argument("--sim-seconds", type=float, default=120.0, help="simulated seconds of the headless run")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--sensing", choices=PROFILE_NAMES, default=None, help="one sensing profile (default: both)")
    args = ap.parse_args(argv)
    profiles = [args.sensing] if args.sensing else list(PROFILE_NAMES)
    print("render + sense, world 'lab', views swept by the head (one core; CPU time and wall time)")
    for _ in range(args.repeat):
        for sensing in profiles:
            for (w, h) in ((160, 120), (320, 240)):
                cpu_fps, wall_fps = bench_render(w, h, args.frames, sensing)
                render_fps, _ = bench_render(w, h, args.frames, sensing, sense=False)
                goal = GOAL_FPS[(w, h)]
                print(f"  {sensing:9s} {w}x{h}: {cpu_fps:7.0f} frames/s CPU, {wall_fps:7.0f} frames/s wall   "
                      f"ratio to the {goal:.0f} frames/s goal: {cpu_fps / goal:5.2f}   (render alone {render_fps:6.0f} frames/s CPU)")
            cpu_fps, wall_fps = bench_render(160, 120, max(100, args.frames // 4), sensing, rgb=True)
            print(f"  {sensing:9s} 160x120 with RGB shading: {cpu_fps:7.0f} frames/s CPU, {wall_fps:7.0f} frames/s wall")
    cfg = TrackerConfig()
    print(f"headless run of '{args.scenario}' ({args.sim_seconds:.0f} simulated s; physics {cfg.camera.frame_rate:.0f} Hz, "
          f"perception {cfg.camera.perception_rate:.0f} Hz, {cfg.camera.width}x{cfg.camera.height}, laser on, "
          "scripted head looking at the true target)")
    for _ in range(args.repeat):
        for sensing in profiles:
            rtf_cpu, rtf_wall, frames = bench_headless(args.scenario, args.sim_seconds, sensing)
            print(f"  {sensing:9s} real-time factor: {rtf_cpu:6.1f} x (CPU), {rtf_wall:6.1f} x (wall)   [{frames} frames]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
