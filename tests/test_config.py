"""Configuration: paper defaults, TOML round trip, and errors that name the key."""

import dataclasses
import inspect
import math

import pytest

from tracker import config_cli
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


def test_the_shipped_default_file_is_what_activetrack_config_prints(capsys):
    assert config_cli.main([]) == 0
    assert capsys.readouterr().out == asset_path("config", "default.toml").read_text()


def test_every_field_has_a_docstring():
    config = TrackerConfig()
    for section in dataclasses.fields(config):
        value = getattr(config, section.name)
        docs = config_cli.field_docs(type(value))
        assert [f.name for f in dataclasses.fields(value) if not docs.get(f.name)] == [], section.name


def test_the_printed_configuration_loads_back_with_a_comment_above_every_key(tmp_path):
    config = TrackerConfig()
    text = config_cli.commented_toml(config)
    (tmp_path / "c.toml").write_text(text)
    assert TrackerConfig.load(tmp_path / "c.toml") == config
    lines = text.splitlines()

    def comments_above(i: int) -> list[str]:
        block = []
        for above in reversed(lines[:i]):
            if not above.startswith("#"):
                return block
            block.insert(0, above[2:])
        return block

    def doc_lines(doc: str) -> list[str]:
        return [d.rstrip() for d in inspect.cleandoc(doc).splitlines()]

    keys = set()
    for i, line in enumerate(lines):
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
            cls = type(getattr(config, section))
            assert comments_above(i) == doc_lines(cls.__doc__), section
        elif " = " in line and not line.startswith(("#", " ")):
            name, block = line.split(" = ")[0], comments_above(i)
            doc = doc_lines(config_cli.field_docs(cls)[name])
            assert block[:len(doc)] == doc and block[len(doc):] in ([], [block[-1]]), name  # then "Allowed: ..."
            keys.add((section, name))
    assert keys == {(s.name, f.name) for s in dataclasses.fields(config) for f in dataclasses.fields(getattr(config, s.name))}
    assert "# Allowed: >= 1 and <= 10000000.\nnum_particles = 2000" in text
    assert "# Allowed: residual or systematic.\nresampling = " in text


@pytest.mark.parametrize("data, says", [
    ({"sensor": {"d_min": 11.0}}, "config.sensor.d_min: 11.0 must be below d_max (10.0)"),
    ({"sensor": {"d_min": 3.0, "d_max": 3.0}}, "config.sensor.d_min: 3.0 must be below d_max (3.0)"),
    ({"limits": {"pan_min": 2.0}}, "config.limits.pan_min: 2.0 must be below pan_max (1.75)"),
    ({"limits": {"tilt_max": -1.6}}, "config.limits.tilt_min: -1.57 must be below tilt_max (-1.6)"),
    ({"motion": {"target_height_range": [2.0, 1.0]}}, "config.motion.target_height_range: 2.0 must be below the upper end (1.0)"),
    ({"executor": {"search_floor_height": 1.0}},
     "config.executor.search_floor_height: 1.0 must be at most search_table_height (0.75)"),
    ({"camera": {"perception_rate": 60.0}}, "config.camera.perception_rate: 60.0 must be at most frame_rate (30.0)"),
])
def test_rules_across_keys_name_the_key_and_both_values(data, says):
    with pytest.raises(ConfigError) as err:
        TrackerConfig.from_dict(data)
    assert str(err.value) == says


def test_rules_across_keys_allow_the_edge_they_allow():
    c = TrackerConfig.from_dict({"camera": {"perception_rate": 30.0}, "executor": {"search_floor_height": 0.75}})
    assert c.camera.perception_rate == c.camera.frame_rate and c.executor.search_floor_height == c.executor.search_table_height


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
    with pytest.raises(ConfigError, match=f"{tmp_path}: cannot read: Is a directory"):
        TrackerConfig.load(tmp_path)
    p.write_bytes(b"\xff\xfe\x00[sensor]")
    with pytest.raises(ConfigError, match=r"bad\.toml: not a text \(UTF-8\) file"):
        TrackerConfig.load(p)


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
