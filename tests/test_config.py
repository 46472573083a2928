"""Configuration: paper defaults, TOML round trip, and errors that name the key."""

import math

import pytest

from tracker.assets import asset_path
from tracker.config import ConfigError, TrackerConfig


def test_defaults_are_the_papers_appendix_values():
    c = TrackerConfig()
    assert (c.particles.num_particles, c.particles.ess_threshold, c.particles.resampling) == (2000, 1000, "residual")
    assert (c.sensor.p_d, c.sensor.detection_variance, c.sensor.d_max) == (0.95, 0.25, 10.0)
    assert (c.sensor.fov_horizontal_deg, c.sensor.fov_vertical_deg) == (58.0, 45.0)
    assert (c.planner.psi, c.planner.reward_visible, c.planner.gamma) == (0.1, 10.0, 0.9)
    assert (c.motion.delta_offset, c.motion.sigma_x2, c.motion.sigma_occ2, c.motion.sigma_human2) == (0.35, 0.05, 0.15, 0.5)
    assert c.context.irrecoverable_timeout_s == 60.0
    assert (c.limits.pan_min, c.limits.pan_max, c.limits.tilt_min, c.limits.tilt_max) == (-3.84, 1.75, -1.57, 0.52)


def test_shipped_default_file_equals_the_defaults():
    assert TrackerConfig.load(asset_path("config", "default.toml")) == TrackerConfig()


def test_toml_round_trip(tmp_path):
    c = TrackerConfig().replace(particles__num_particles=5000, sensor__p_e=0.01, planner__method="pomcp")
    p = tmp_path / "c.toml"
    c.save(p)
    back = TrackerConfig.load(p)
    assert back == c and back.particles.num_particles == 5000 and back.planner.method == "pomcp"


@pytest.mark.parametrize(
    "data, key",
    [
        ({"particles": {"num_particles": 0}}, "config.particles.num_particles"),
        ({"particles": {"bogus": 1}}, "config.particles.bogus"),
        ({"nope": {}}, "config.nope"),
        ({"sensor": {"p_d": 1.5}}, "config.sensor.p_d"),
        ({"sensor": {"d_max": math.inf}}, "config.sensor.d_max"),
        ({"planner": {"method": "magic"}}, "config.planner.method"),
        ({"particles": {"num_particles": "many"}}, "config.particles.num_particles"),
        ({"context": {"transition_track": [[1, 0, 0, 0]] * 3}}, "config.context.transition_track"),
        ({"context": {"transition_search": [[0.5, 0, 0, 0]] * 4}}, "config.context.transition_search"),
        ({"limits": {"pan_min": 2.0}}, "config.limits.pan_min"),
        ({"safety": {"cycle_stall_s": 0.0}}, "config.safety.cycle_stall_s"),
        ({"safety": {"obstacle_stop_distance": -0.1}}, "config.safety.obstacle_stop_distance"),
        ({"motion": {"target_height_range": [0.0, 1.0, 2.0]}}, "config.motion.target_height_range"),
        ({"safety": {"scan_origin_xy": [0.17]}}, "config.safety.scan_origin_xy"),
        ({"context": {"initial_belief": [0.5, 0.5]}}, "config.context.initial_belief"),
    ],
)
def test_bad_values_name_the_key(data, key):
    with pytest.raises(ConfigError) as err:
        TrackerConfig.from_dict(data)
    assert str(err.value).startswith(key), str(err.value)


def test_file_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[sensor]\np_d = 2.0\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: config\.sensor\.p_d"):
        TrackerConfig.load(p)
    p.write_text("[sensor\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        TrackerConfig.load(p)
    with pytest.raises(ConfigError, match="no such config file"):
        TrackerConfig.load(tmp_path / "missing.toml")


def test_safety_thresholds_live_in_the_safety_section():
    c = TrackerConfig.from_dict({"safety": {"cycle_stall_s": 0.25, "input_stale_s": 0.75, "obstacle_stop_distance": 0.4}})
    assert (c.safety.cycle_stall_s, c.safety.input_stale_s, c.safety.obstacle_stop_distance) == (0.25, 0.75, 0.4)
    defaults = TrackerConfig().safety
    assert (defaults.cycle_stall_s, defaults.input_stale_s, defaults.obstacle_stop_distance) == (0.3, 0.5, 0.3)
    assert not {"cycle_stall_s", "input_stale_s", "obstacle_stop_distance"} & set(TrackerConfig().to_dict()["agent"])


@pytest.mark.parametrize("name", ["cycle_stall_s", "input_stale_s", "obstacle_stop_distance"])
def test_a_moved_key_names_its_new_place(tmp_path, name):
    p = tmp_path / "old.toml"
    p.write_text(f"[agent]\n{name} = 0.3\n")
    with pytest.raises(ConfigError) as err:
        TrackerConfig.load(p)
    assert str(err.value) == f"{p}: config.agent.{name} moved to safety.{name}"
    with pytest.raises(ConfigError, match=rf"^config\.agent\.{name} moved to safety\.{name}$"):
        TrackerConfig().replace(**{f"agent__{name}": 0.3})


def test_records_of_earlier_versions_are_migrated_while_files_are_refused():
    old = TrackerConfig().to_dict()
    old["agent"]["obstacle_stop_distance"] = 0.45  # where an earlier version kept it (a run log's record)
    del old["safety"]["obstacle_stop_distance"]
    with pytest.raises(ConfigError, match="config.agent.obstacle_stop_distance moved to safety.obstacle_stop_distance"):
        TrackerConfig.from_dict(old)
    migrated = TrackerConfig.from_dict(TrackerConfig.migrate(old))
    assert migrated.safety.obstacle_stop_distance == 0.45
    assert migrated.replace(safety__obstacle_stop_distance=0.3) == TrackerConfig()
