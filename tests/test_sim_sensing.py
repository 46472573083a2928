"""Sensing profiles: how they are chosen and written, seeding, and independence from the tracker's model."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import hsr_bridge.sim as sim_pkg
from hsr_bridge.sim import (IDEAL, REALISTIC, IdealDetectorParams, RealisticDetectorParams, SimulatedHSR, SimulationFileError,
                            detect, load_scenario, load_world)
from hsr_bridge.sim.sensing import STREAMS, stream
from tracker.config import TrackerConfig
from tracker.kinematics import camera_pose, look_at_angles
from tracker.types import Command

CFG = TrackerConfig()


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def scripted_run(sim: SimulatedHSR, frames: int):
    """Drive in a slow curve with the head on the true target; return the frames."""
    out = []
    for k in range(frames):
        pan, tilt = look_at_angles(sim.robot.q, sim.state.target_center, CFG.head)
        sim.command(Command(vx=0.15 * np.sin(0.05 * k), wz=0.25 * np.cos(0.04 * k), pan=float(pan), tilt=float(tilt)))
        out.append(sim.observe())
    return out


def same_frames(a, b) -> bool:
    return all(x.q == y.q and x.detections == y.detections and np.array_equal(x.depth, y.depth, equal_nan=True)
               for x, y in zip(a, b, strict=True))


SCENARIO = """
name = "sensing_demo"
world = "lab"
duration_s = 30.0
[sensing]
profile = "{profile}"
[sensing.detector]
{detector}
[sensing.depth]
noise_k = 0.003
"""


def test_the_default_profile_is_realistic_and_a_name_or_object_overrides_the_scenario(tmp_path):
    assert SimulatedHSR(None, "occlusion", CFG, seed=0).sensing == REALISTIC
    scen = load_scenario(write(tmp_path, "s.toml", SCENARIO.format(profile="realistic", detector="latency_frames = 4")))
    assert scen.sensing is not None and scen.sensing.profile == "realistic"
    # no argument: the scenario's table, overrides applied on top of its profile
    own = SimulatedHSR(None, scen, CFG, seed=0).sensing
    assert own.detector.latency_frames == 4 and own.depth.noise_k == 0.003
    assert own.odometry == REALISTIC.odometry
    # the same name keeps the scenario's overrides; another name is that profile as it is
    assert SimulatedHSR(None, scen, CFG, seed=0, sensing="realistic").sensing == own
    assert SimulatedHSR(None, scen, CFG, seed=0, sensing="ideal").sensing == IDEAL
    # a parameter object is used as given
    custom = IDEAL.with_overrides({"detector": {"p_d": 0.5}})
    assert SimulatedHSR(None, scen, CFG, seed=0, sensing=custom).sensing.detector.p_d == 0.5
    with pytest.raises(ValueError, match="'perfect' is not one of"):
        SimulatedHSR(None, scen, CFG, seed=0, sensing="perfect")


def test_an_ideal_scenario_table_overrides_the_ideal_detector(tmp_path):
    scen = load_scenario(write(tmp_path, "s.toml", SCENARIO.format(profile="ideal", detector="p_d = 0.5\npoint_noise_std_m = 0.0")))
    s = SimulatedHSR(None, scen, CFG, seed=0).sensing
    assert s.profile == "ideal" and isinstance(s.detector, IdealDetectorParams)
    assert s.detector.p_d == 0.5 and s.detector.point_noise_std_m == 0.0 and s.detector.p_e == IDEAL.detector.p_e


@pytest.mark.parametrize("profile, detector, field", [
    ("realistic", "p_d = 0.5", "sensing.detector.p_d: unknown key"),  # an ideal-detector parameter
    ("realistic", "recall_max = 1.5", "sensing.detector.recall_max"),
    ("realistic", "latency_frames = 1.5", "sensing.detector.latency_frames: expected an integer"),
    ("realistic", "min_visible_fraction = 0.9", "sensing.detector: need min_visible_fraction < full_visible_fraction"),
    ("ideal", "recall_max = 0.5", "sensing.detector.recall_max: unknown key"),
    ("perfect", "", "sensing.profile"),
])
def test_a_bad_sensing_table_is_rejected_naming_file_and_key(tmp_path, profile, detector, field):
    p = write(tmp_path, "bad.toml", SCENARIO.format(profile=profile, detector=detector))
    with pytest.raises(SimulationFileError) as err:
        load_scenario(p)
    assert str(err.value).startswith("bad.toml: ") and field in str(err.value)


def test_an_unknown_section_is_rejected(tmp_path):
    p = write(tmp_path, "bad.toml", SCENARIO.format(profile="realistic", detector="") + "[sensing.lidar]\nrange = 3.0\n")
    with pytest.raises(SimulationFileError, match=r"bad.toml: sensing.lidar: unknown section"):
        load_scenario(p)


def test_profiles_hold_their_detector_kind():
    assert isinstance(REALISTIC.detector, RealisticDetectorParams) and isinstance(IDEAL.detector, IdealDetectorParams)
    with pytest.raises(ValueError, match="needs RealisticDetectorParams"):
        dataclasses.replace(REALISTIC, detector=IdealDetectorParams())
    assert REALISTIC.to_dict()["depth"]["noise_k"] == REALISTIC.depth.noise_k


@pytest.mark.parametrize("profile", ["realistic", "ideal"])
def test_the_same_seed_gives_the_same_frames_and_another_seed_does_not(profile):
    a = scripted_run(SimulatedHSR(None, "mixed", CFG, seed=21, sensing=profile), 40)
    b = scripted_run(SimulatedHSR(None, "mixed", CFG, seed=21, sensing=profile), 40)
    c = scripted_run(SimulatedHSR(None, "mixed", CFG, seed=22, sensing=profile), 40)
    assert same_frames(a, b)
    assert not same_frames(a, c)


@pytest.mark.parametrize("profile", ["realistic", "ideal"])
def test_the_tracker_sensor_model_does_not_change_the_frames(profile):
    other = CFG.replace(sensor__p_d=0.3, sensor__p_e=0.4, sensor__d_max=3.0, sensor__d_min=1.0, sensor__depth_slope=9.0,
                        sensor__fov_horizontal_deg=40.0, sensor__fov_vertical_deg=30.0, sensor__detection_variance=2.0)
    a = scripted_run(SimulatedHSR(None, "occlusion", CFG, seed=5, sensing=profile), 40)
    b = scripted_run(SimulatedHSR(None, "occlusion", other, seed=5, sensing=profile), 40)
    assert same_frames(a, b)
    assert sum(len(f.detections_of("target")) for f in a) > 10  # the run does see the target


def test_the_simulator_sources_never_read_the_tracker_sensor_model():
    folder = Path(sim_pkg.__file__).parent
    for path in folder.glob("*.py"):
        text = path.read_text()
        assert "config.sensor" not in text and "SensorConfig" not in text and ".sensor." not in text, path.name


def test_ideal_frames_are_the_ideal_detector_on_the_true_render_with_the_detector_stream():
    """The ideal profile: exact configuration and depth, and detections drawn exactly as before
    the profiles (the filter's rule on the stream that was the detector's)."""
    sim = SimulatedHSR(None, "occlusion", CFG, seed=8, sensing="ideal")
    rng = stream(8, "detector")
    assert STREAMS["detector"] == 2  # the third child of SeedSequence(seed), as before the profiles
    for k in range(60):
        pan, tilt = look_at_angles(sim.robot.q, sim.state.target_center, CFG.head)
        sim.command(Command(vx=0.1, pan=float(pan), tilt=float(tilt)))
        f = sim.observe()
        r = sim._last_render
        assert f.q == sim.robot.configuration == sim.ground_truth().q_true
        assert f.depth is r.depth
        expected = detect(r, sim.world.instances, camera_pose(sim.robot.q, CFG.head), sim.intrinsics, IDEAL.detector, rng)
        assert list(f.detections) == expected, k
    gt = sim.ground_truth()
    assert np.array_equal(gt.target_position_odom, gt.target_position)


def test_a_noise_source_changed_leaves_the_other_sources_draws_alone():
    """Odometry and depth noise draw from their own streams: switching them off changes the
    believed poses and the points, never which objects are detected, their labels or scores
    (scores carry the box stream's noise; a clutter box's size follows the measured depth)."""
    quiet = REALISTIC.with_overrides({"odometry": {"translation_noise": 0.0, "heading_noise_per_translation": 0.0,
                                                   "heading_noise_per_rotation": 0.0, "scale_error_std": 0.0,
                                                   "rotation_scale_error_std": 0.0},
                                      "depth": {"noise_k": 0.0}})
    a = scripted_run(SimulatedHSR(None, "mixed", CFG, seed=4), 80)
    b = scripted_run(SimulatedHSR(None, "mixed", CFG, seed=4, sensing=quiet), 80)
    boxes = lambda f: [(d.label, d.score) for d in f.detections]  # noqa: E731
    assert [boxes(f) for f in a] == [boxes(f) for f in b]
    assert any(x.q != y.q for x, y in zip(a, b))
    assert any(x.detections != y.detections for x, y in zip(a, b))  # the points moved


def test_every_shipped_world_has_lookalikes_and_lossy_surfaces():
    for name in ("lab", "kitchen", "open_space"):
        w = load_world(name)
        assert w.lookalikes and any(i.kind == "lookalike" and i.similarity == 1.0 for i in w.instances), name
        assert {"dark", "shiny"} <= {i.surface for i in w.instances}, name
        # a look-alike has the target's label "object" and is placed on furniture, not on the map
        assert all(i.label == "object" for i in w.instances if i.kind == "lookalike")
        assert len(w.world_map().obstacles) == len(w.statics)
