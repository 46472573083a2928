"""Structured-light depth errors: sigma_z = k z^2, dropouts at depth edges and on dark or shiny surfaces, range."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hsr_bridge.sim import IDEAL, REALISTIC, DepthNoise, SimulatedHSR, TargetSpec, World
from hsr_bridge.sim.camera import DepthCamera
from hsr_bridge.sim.depth_noise import depth_edges
from hsr_bridge.sim.geometry import Box
from hsr_bridge.sim.sensing import CameraSensing, DepthNoiseParams, stream
from hsr_bridge.sim.world import StaticObject
from tracker.config import TrackerConfig
from tracker.types import CameraIntrinsics, RobotConfiguration

from test_sim_geometry import pose_looking

INTR = CameraIntrinsics.from_fov(160, 120, 58.0, 45.0)
POSE = pose_looking((0.0, 0.0, 5.0), (1.0, 0.0, 0.0))  # high up: the floor lies beyond the image's range
CAMERA = CameraSensing(depth_min_m=0.3, depth_max_m=10.0, image_range_m=10.0)


def wall_world(distance: float, surface: str = "matte", target=(-5.0, 0.0, 5.0)) -> World:
    """A wall facing the camera at x = distance that fills the view, and the target (behind the camera by default)."""
    wall = StaticObject("wall", Box((distance + 0.05, 0.0, 5.0), (0.1, 40.0, 40.0)), (200, 200, 200), surface)  # type: ignore[arg-type]
    return World(name="w", bounds=(-9.0, 20.0, -9.0, 9.0), statics=(wall,), movables=(), targets=(TargetSpec(position=target),),
                 people=(), robot_start=RobotConfiguration())


def render(world: World):
    return DepthCamera(INTR, d_min=CAMERA.depth_min_m, d_max=CAMERA.image_range_m).render(POSE, world.primitives(), world.num_ids)


def noise_model(params: DepthNoiseParams, world: World, seed: int = 0, camera: CameraSensing = CAMERA) -> DepthNoise:
    return DepthNoise(params, camera, world.instances, noise_rng=stream(seed, "depth_noise"), dropout_rng=stream(seed, "depth_dropout"))


def test_depth_noise_grows_with_the_square_of_the_range():
    k = 0.0016
    stds = {}
    for z in (1.0, 3.0):
        world = wall_world(z)
        r = render(world)
        assert np.allclose(r.depth, z, atol=1e-5)  # a wall perpendicular to the optical axis: one depth
        model = noise_model(DepthNoiseParams(noise_k=k), world)
        err = np.concatenate([(model.apply(r) - r.depth).ravel() for _ in range(10)])
        n = err.size
        stds[z] = float(np.std(err))
        # the std of a normal sample has relative standard error 1 / sqrt(2 n)
        assert stds[z] == pytest.approx(k * z * z, rel=4.0 / math.sqrt(2 * n))
        assert abs(float(np.mean(err))) < 4 * k * z * z / math.sqrt(n)
    ratio_tol = 4.0 * math.sqrt(2.0) / math.sqrt(2 * n)
    assert stds[3.0] / stds[1.0] == pytest.approx((3.0 / 1.0) ** 2, rel=ratio_tol)


def test_dropouts_hit_the_far_side_of_depth_edges():
    world = wall_world(3.0, target=(1.5, 0.0, 5.0))  # the bottle 1.5 m in front of the wall
    r = render(world)
    edges = depth_edges(r.depth, 0.05)
    target = r.labels == world.target_id
    assert edges.any() and not (edges & target).any()  # only wall pixels next to the bottle's silhouette
    ring = np.zeros_like(target)
    ring[:, 1:] |= target[:, :-1]
    ring[:, :-1] |= target[:, 1:]
    ring[1:, :] |= target[:-1, :]
    ring[:-1, :] |= target[1:, :]
    assert np.array_equal(edges, ring & ~target)
    model = noise_model(DepthNoiseParams(edge_dropout=0.5), world)
    lost = np.array([np.isnan(model.apply(r)) for _ in range(200)])
    assert lost[:, edges].mean() == pytest.approx(0.5, abs=4 * math.sqrt(0.25 / lost[:, edges].size))
    assert not lost[:, ~edges].any()


@pytest.mark.parametrize("surface, p", [("dark", 0.4), ("shiny", 0.6), ("matte", 0.0)])
def test_dark_and_shiny_surfaces_lose_depth_pixels(surface, p):
    world = wall_world(2.0, surface)
    r = render(world)
    model = noise_model(DepthNoiseParams(dark_dropout=0.4, shiny_dropout=0.6), world)
    lost = np.mean([np.isnan(model.apply(r)).mean() for _ in range(20)])
    n = 20 * r.depth.size
    assert lost == pytest.approx(p, abs=4 * math.sqrt(max(p * (1 - p), 1e-12) / n) + 1e-12)


def test_realistic_depth_ends_at_its_range_and_ideal_depth_is_the_render():
    world = wall_world(7.0)
    r = render(world)
    realistic = noise_model(REALISTIC.depth, world, camera=REALISTIC.camera)
    assert REALISTIC.camera.depth_max_m < 7.0 and np.isnan(realistic.apply(r)).all()
    ideal = noise_model(IDEAL.depth, world, camera=IDEAL.camera)
    assert ideal.apply(r) is r.depth  # untouched, nothing drawn


def test_simulated_frames_carry_the_measured_depth():
    cfg = TrackerConfig()
    sim = SimulatedHSR("lab", None, cfg, seed=2)  # realistic
    frame = sim.observe()
    true_depth = sim._last_render.depth
    valid = np.isfinite(frame.depth) & np.isfinite(true_depth)
    z = true_depth[valid]
    err = frame.depth[valid] - z
    # the noise at each pixel is k z^2 standard normal: normalised errors have unit spread
    assert np.std(err / (REALISTIC.depth.noise_k * z * z)) == pytest.approx(1.0, rel=0.05)
    assert np.isnan(frame.depth[np.isfinite(true_depth)]).any()  # some pixels lost (edges, dark bin, range)
