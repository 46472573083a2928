"""The one dataclass-from-mapping loader behind the tracker configuration and the ROS parameters."""

from __future__ import annotations

from pathlib import Path

import pytest

import tracker.schema
from hsr_bridge.ros.params import CommandParams, ParamsError, load_params, params_from_dict
from tracker.config import ConfigError, SensorConfig, TrackerConfig

SCHEMA = Path(tracker.schema.__file__)

# (loader, its error, a bad table, the dotted key, what the message says)
CASES = [
    (TrackerConfig.from_dict, ConfigError, {"particles": {"bogus": 1}}, "config.particles.bogus", "unknown key (known: "),
    (params_from_dict, ParamsError, {"topics": {"bogus": "/x"}}, "topics.bogus", "unknown key (known: "),
    (TrackerConfig.from_dict, ConfigError, {"sensor": {"p_d": 1.5}}, "config.sensor.p_d", "1.5 is above the allowed maximum <= 1.0"),
    (params_from_dict, ParamsError, {"command": {"rate_hz": 0.0}}, "command.rate_hz", "0.0 is below the allowed minimum > 0.0"),
    (params_from_dict, ParamsError, {"qos": {"sensor_depth": 0}}, "qos.sensor_depth", "0 is below the allowed minimum >= 1"),
    (TrackerConfig.from_dict, ConfigError, {"motion": {"target_height_range": [0.0, 1.0, 2.0]}},
     "config.motion.target_height_range", "expected 2 values, got 3"),
    (params_from_dict, ParamsError, {"world_bounds": [-1.0, 1.0, -1.0]}, "world_bounds", "expected 4 values, got 3"),
    (params_from_dict, ParamsError, {"map_from_odom": [0.0, 0.0, float("nan")]}, "map_from_odom[2]", "must be finite, got nan"),
    (TrackerConfig.from_dict, ConfigError, {"context": {"transition_track": [[1, 0, 0, "x"]] * 4}},
     "config.context.transition_track[0][3]", "expected a number, got 'x'"),
    (params_from_dict, ParamsError, {"detector": {"aruco": {"person_ids": [1, "x"]}}}, "detector.aruco.person_ids[1]",
     "expected an integer, got 'x'"),
    (params_from_dict, ParamsError, {"detector": {"onnx": {"input_size": 6.4}}}, "detector.onnx.input_size",
     "expected an integer, got 6.4"),
    (TrackerConfig.from_dict, ConfigError, {"safety": 3}, "config.safety", "expected a table, got int"),
    (params_from_dict, ParamsError, {"sync": [1]}, "sync", "expected a table, got list"),
]


@pytest.mark.parametrize("load, error, data, key, what", CASES)
def test_both_loaders_refuse_with_the_dotted_key_from_the_shared_loader(load, error, data, key, what):
    with pytest.raises(error) as err:
        load(data)
    assert str(err.value).startswith(f"{key}: {what}"), str(err.value)
    assert Path(err.traceback[-1].path) == SCHEMA  # raised by tracker.schema, not by a loader of its own


def test_a_moved_ros_parameter_names_its_new_place(tmp_path):
    f = tmp_path / "old.yaml"
    f.write_text("activetrack:\n  ros__parameters:\n    command:\n      odom_stale_s: 0.5\n")
    with pytest.raises(ParamsError) as err:
        load_params(f)
    assert str(err.value) == f"{f}: command.odom_stale_s moved to the tracker configuration's safety.input_stale_s"
    with pytest.raises(ParamsError, match="^command.odom_stale_s moved to"):
        params_from_dict({"command.odom_stale_s": 0.5})


def test_direct_construction_is_checked_too_and_named_by_the_class():
    with pytest.raises(ConfigError, match=r"^SensorConfig\.d_max: -1 is below the allowed minimum > 0\.0"):
        SensorConfig(d_max=-1)
    with pytest.raises(ParamsError, match=r"^CommandParams\.hold_s: must be finite"):
        CommandParams(hold_s=float("inf"))


def test_tables_become_tuples_and_integers_floats_where_the_hint_says_float():
    p = params_from_dict({"map_from_odom": [1, 2, 3], "detector": {"color": {"target_hsv": [[1, 2, 3], [4, 5, 6]]}}})
    assert p.map_from_odom == (1.0, 2.0, 3.0) and all(type(v) is float for v in p.map_from_odom)
    assert p.detector.color.target_hsv == ((1, 2, 3), (4, 5, 6)) and type(p.detector.color.target_hsv[0][0]) is int
    assert params_from_dict({"detector": {"color": {"target_hsv": []}}}).detector.color.target_hsv == ()  # label off
    c = TrackerConfig.from_dict({"motion": {"target_height_range": [0, 3]}, "particles": {"ess_threshold": 10}})
    assert c.motion.target_height_range == (0.0, 3.0) and type(c.motion.target_height_range[0]) is float
    assert type(c.particles.ess_threshold) is float
