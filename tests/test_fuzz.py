"""Bad input, fuzzed (hypothesis): every case is accepted or refused with a clear error, none crashes.

Targets: the config loader, the world and scenario loaders, the ROS message decoders, the feature
extractor, the agent's operator-input handlers and ``TrackerAgent.step`` with NaN / inf / huge /
empty / wrong-shape frames. "Refused" means the module's documented error type (ConfigError,
SimulationFileError, DecodeError / InvalidInputError) with a non-empty message; anything else
raised is a failure. After any sequence of bad inputs the agent's belief holds no NaN.

Every failure hypothesis has found is kept as an explicit ``@example`` on its test, so that CI,
which draws the same examples in every run (the ``ci`` profile of ``conftest.py``), checks it too.
"""

from __future__ import annotations

import copy
import math
import tomllib
import warnings
from pathlib import Path
from types import SimpleNamespace as NS

import numpy as np
import tomli_w
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

import tracker
from tracker.config import ConfigError, TrackerConfig
from tracker.features import FeatureExtractor
from tracker.types import CameraIntrinsics, Command, Detection, Frame, InvalidInputError, RobotConfiguration

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

# Values that break naive code.
NASTY_FLOATS = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320, 0.0, -0.0, 1e12, -1e12]),
    st.floats(allow_nan=True, allow_infinity=True),
)
NASTY_SCALARS = st.one_of(
    NASTY_FLOATS,
    st.integers(min_value=-(2**70), max_value=2**70),
    st.booleans(),
    st.text(max_size=8),
    st.none(),
)
NASTY = st.one_of(
    NASTY_SCALARS,
    st.lists(NASTY_SCALARS, max_size=6),
    st.just([]),
    st.just({}),
    st.dictionaries(st.text(max_size=5), NASTY_SCALARS, max_size=3),
)


def _clear(err: BaseException) -> None:
    assert str(err).strip(), f"{type(err).__name__} without a message"


def _built_or_refused(cls):
    """``cls`` as a constructor that returns None where the type refuses its values with a clear
    InvalidInputError (the tracker's input types check themselves); anything else raised fails."""

    def build(*args, **kwargs):
        try:
            return cls(*args, **kwargs)
        except InvalidInputError as err:
            _clear(err)
            return None

    return build


def _accepted(items) -> tuple:
    return tuple(x for x in items if x is not None)


# ----------------------------------------------------------------- nested-dict mutation
def _paths(d, prefix=()):
    """Every path to a leaf (or list element) of a nested dict/list."""
    out = []
    if isinstance(d, dict):
        for k, v in d.items():
            out.append(prefix + (k,))
            out.extend(_paths(v, prefix + (k,)))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.append(prefix + (i,))
            out.extend(_paths(v, prefix + (i,)))
    return out


def _mutate(base: dict, path: tuple, value, op: str) -> dict:
    d = copy.deepcopy(base)
    parent = d
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    if op == "set":
        parent[last] = value
    elif op == "delete":
        del parent[last]
    elif op == "unknown_key" and isinstance(parent, dict):
        parent[f"zz_{last}"] = value
    else:
        parent[last] = value
    return d


def _toml_safe(value):
    """TOML has no null and needs homogeneous-ish values; None becomes a string."""
    if value is None:
        return "null"
    if isinstance(value, list):
        return [_toml_safe(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _toml_safe(v) for k, v in value.items()}
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 2**63:
        return float(value)
    return value


def _all_numbers_finite(obj) -> bool:
    if isinstance(obj, dict):
        return all(_all_numbers_finite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(_all_numbers_finite(v) for v in obj)
    if isinstance(obj, float):
        return math.isfinite(obj)
    return True


# ------------------------------------------------------------------------------ config
CONFIG_BASE = TrackerConfig().to_dict()
CONFIG_PATHS = _paths(CONFIG_BASE)


@FAST
@given(idx=st.integers(0, len(CONFIG_PATHS) - 1), value=NASTY, op=st.sampled_from(["set", "delete", "unknown_key"]))
def test_config_from_dict_accepts_or_refuses(idx, value, op):
    data = _mutate(CONFIG_BASE, CONFIG_PATHS[idx], value, op)
    try:
        cfg = TrackerConfig.from_dict(data)
    except ConfigError as err:
        _clear(err)
        return
    assert _all_numbers_finite(cfg.to_dict())


@FAST
@given(text=st.one_of(st.text(max_size=200), st.sampled_from([
    "[particles]\nnum_particles = nan", "[particles]\nnum_particles = -1", "particles = 3",
    "[sensor]\np_d = inf", "[nope]\nx = 1", "[context]\nobservation_table = []", "= broken",
    "[limits]\npan_min = 2.0\npan_max = 1.0", "[planner]\nmethod = 'magic'",
])))
def test_config_file_loader_accepts_or_refuses(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("cfg") / "c.toml"
    path.write_text(text)
    try:
        cfg = TrackerConfig.load(path)
    except ConfigError as err:
        _clear(err)
        assert str(path) in str(err)  # names the file
        return
    assert _all_numbers_finite(cfg.to_dict())


# ------------------------------------------------------------------- world / scenario files
def _loader_case(tmp_path_factory, loader, base: dict, path: tuple, value, op: str):
    from hsr_bridge.sim import SimulationFileError

    data = _toml_safe(_mutate(base, path, value, op))
    try:
        text = tomli_w.dumps(data)
    except (TypeError, ValueError):
        return  # not representable in TOML at all: nothing a file could contain
    p = tmp_path_factory.mktemp("w") / "fuzzed.toml"
    p.write_text(text)
    try:
        return loader(p)
    except SimulationFileError as err:
        _clear(err)
        assert "fuzzed.toml" in str(err)  # names the file
        return None


def _base_of(kind: str, name: str) -> dict:
    from tracker.assets import asset_path

    return tomllib.loads(asset_path(kind, f"{name}.toml").read_text())


WORLD_BASE = _base_of("worlds", "lab")
WORLD_PATHS = _paths(WORLD_BASE)


@FAST
@given(idx=st.integers(0, len(WORLD_PATHS) - 1), value=NASTY, op=st.sampled_from(["set", "delete", "unknown_key"]))
def test_world_loader_accepts_or_refuses(tmp_path_factory, idx, value, op):
    from hsr_bridge.sim import load_world

    world = _loader_case(tmp_path_factory, load_world, WORLD_BASE, WORLD_PATHS[idx], value, op)
    if world is not None:
        wm = world.world_map()
        assert np.all(np.isfinite(wm.bounds)) and wm.bounds[0] < wm.bounds[1] and wm.bounds[2] < wm.bounds[3]
        assert np.all(np.isfinite(world.robot_start.as_array()))


def _scenario_files():
    from tracker.assets import asset_path

    folder = asset_path("scenarios", "x.toml").parent
    return sorted(folder.glob("*.toml"))


@FAST
@given(data=st.data(), value=NASTY, op=st.sampled_from(["set", "delete", "unknown_key"]))
def test_scenario_loader_accepts_or_refuses(tmp_path_factory, data, value, op):
    from hsr_bridge.sim import load_scenario

    files = _scenario_files()
    assert files, "no scenario files shipped in assets/scenarios"
    f = data.draw(st.sampled_from(files))
    base = tomllib.loads(f.read_text())
    paths = _paths(base)
    idx = data.draw(st.integers(0, len(paths) - 1))
    scen = _loader_case(tmp_path_factory, load_scenario, base, paths[idx], value, op)
    if scen is not None:
        assert scen.duration_s > 0


# --------------------------------------------------------------------------- ROS decoders
def _stamp():
    return st.one_of(
        st.builds(lambda s, n: NS(sec=s, nanosec=n), st.one_of(st.integers(-5, 2**40), NASTY_SCALARS), st.one_of(st.integers(0, 10**9), NASTY_SCALARS)),
        st.none(), st.just(NS()),
    )


def _header():
    return st.one_of(st.builds(lambda s: NS(stamp=s, frame_id="x"), _stamp()), st.none())


_DATA = st.one_of(
    st.binary(max_size=2048),
    st.lists(st.integers(-3, 300), max_size=64),
    st.none(),
    st.text(max_size=10),
    st.just(np.zeros(12, dtype=np.uint8)),
    st.just(np.full(7, np.nan)),
)


def _image():
    from hsr_bridge.ros.decoding import ENCODINGS

    dims = st.one_of(st.integers(-2, 24), NASTY_SCALARS)
    return st.builds(
        lambda h, w, e, s, b, d, hd: NS(height=h, width=w, encoding=e, step=s, is_bigendian=b, data=d, header=hd),
        dims, dims, st.one_of(st.sampled_from(sorted(ENCODINGS)), st.text(max_size=6), st.none()),
        st.one_of(st.integers(-4, 200), NASTY_SCALARS), st.one_of(st.sampled_from([0, 1]), NASTY_SCALARS), _DATA, _header(),
    )


def _decode_or_refuse(fn, msg):
    from hsr_bridge.ros.decoding import DecodeError

    try:
        return fn(msg)
    except DecodeError as err:
        _clear(err)
        return None


@settings(max_examples=150, deadline=None)
@given(msg=_image())
def test_image_decoders_accept_or_refuse(msg):
    from hsr_bridge.ros.decoding import decode_depth, decode_image, decode_rgb

    out = _decode_or_refuse(decode_image, msg)
    if out is not None:
        arr, enc = out
        assert arr.shape[:2] == (msg.height, msg.width)
    rgb = _decode_or_refuse(decode_rgb, msg)
    if rgb is not None:
        assert rgb.dtype == np.uint8 and rgb.shape == (msg.height, msg.width, 3)
    depth = _decode_or_refuse(decode_depth, msg)
    if depth is not None:
        assert depth.dtype == np.float32 and depth.shape == (msg.height, msg.width)
        assert not np.any(np.isinf(depth)) and not np.any(depth[np.isfinite(depth)] <= 0)


@settings(max_examples=100, deadline=None)
@given(k=st.one_of(st.lists(NASTY_FLOATS, min_size=9, max_size=9), st.lists(st.floats(1, 1000), min_size=9, max_size=9), NASTY),
       w=st.one_of(st.integers(-3, 4000), NASTY_SCALARS), h=st.one_of(st.integers(-3, 4000), NASTY_SCALARS))
def test_camera_info_decoder_accepts_or_refuses(k, w, h):
    from hsr_bridge.ros.decoding import decode_camera_info

    intr = _decode_or_refuse(decode_camera_info, NS(k=k, width=w, height=h))
    if intr is not None:
        vals = [intr.fx, intr.fy, intr.cx, intr.cy]
        assert all(math.isfinite(v) for v in vals) and intr.fx > 0 and intr.fy > 0 and intr.width > 0 and intr.height > 0


def _vec(names):
    return st.builds(lambda *v: NS(**dict(zip(names, v))), *[st.one_of(st.floats(-10, 10), NASTY_SCALARS) for _ in names])


@settings(max_examples=100, deadline=None)
@given(header=_header(), pos=st.one_of(_vec("xyz"), st.none()), ori=st.one_of(_vec("xyzw"), st.none()),
       lin=_vec("xyz"), ang=_vec("xyz"))
def test_odometry_decoder_accepts_or_refuses(header, pos, ori, lin, ang):
    from hsr_bridge.ros.decoding import decode_odometry

    msg = NS(header=header, pose=NS(pose=NS(position=pos, orientation=ori)), twist=NS(twist=NS(linear=lin, angular=ang)))
    odo = _decode_or_refuse(decode_odometry, msg)
    if odo is not None:
        assert all(math.isfinite(v) for v in (odo.t, odo.x, odo.y, odo.theta, odo.vx, odo.vy, odo.wz))


@settings(max_examples=100, deadline=None)
@given(header=_header(),
       names=st.one_of(st.lists(st.sampled_from(["head_pan_joint", "head_tilt_joint", "arm_lift_joint", ""]), max_size=5), NASTY),
       positions=st.one_of(st.lists(st.one_of(st.floats(-3, 3), NASTY_SCALARS), max_size=5), NASTY))
def test_joint_state_decoder_accepts_or_refuses(header, names, positions):
    from hsr_bridge.ros.decoding import decode_joint_state

    js = _decode_or_refuse(decode_joint_state, NS(header=header, name=names, position=positions))
    if js is not None:
        assert math.isfinite(js.pan) and math.isfinite(js.tilt) and math.isfinite(js.t)


@settings(max_examples=100, deadline=None)
@given(header=_header(), a0=NASTY_SCALARS, da=st.one_of(st.floats(-0.1, 0.1), NASTY_SCALARS),
       rmin=st.one_of(st.floats(0, 1), NASTY_SCALARS), rmax=st.one_of(st.floats(1, 30), NASTY_SCALARS),
       ranges=st.one_of(st.lists(st.one_of(st.floats(0, 40), NASTY_FLOATS), max_size=50), NASTY))
def test_scan_decoder_accepts_or_refuses(header, a0, da, rmin, rmax, ranges):
    from hsr_bridge.ros.decoding import decode_scan

    out = _decode_or_refuse(decode_scan, NS(header=header, angle_min=a0, angle_increment=da, range_min=rmin,
                                            range_max=rmax, ranges=ranges))
    if out is not None:
        t, angles, r = out
        assert math.isfinite(t) and angles.shape == r.shape and np.all(np.isfinite(angles))
        assert not np.any(np.isnan(r))  # bad returns are inf ("no return"), never NaN


# ------------------------------------------------------------------------- planning grid
FINITE = st.floats(allow_nan=False, allow_infinity=False)


@FAST
@given(x=FINITE, y=FINITE)
@example(x=1e20, y=2.0)  # beyond int64 in cells: the cast gave INT64_MIN, the opposite edge (and a warning)
@example(x=1.7976931348623157e308, y=-1.7976931348623157e308)  # overflows when divided by the resolution
def test_planning_cell_of_any_finite_position_is_in_the_grid_and_nearest_it(x, y):
    from tracker.context_pomdp import ContextPlanner
    from tracker.types import WorldMap

    planner, world = ContextPlanner(TrackerConfig(), np.random.default_rng(0)), WorldMap()
    origin, res, shape = planner.grid(world)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        cell = planner.to_cells(np.array([[x, y]]), world)[0]
    for v, o, n, c in zip((x, y), origin, shape, cell):
        inside = o <= v < o + n * res
        assert c == (min(math.floor((v - o) / res), n - 1) if inside else 0 if v < o else n - 1)


# --------------------------------------------------------------------- feature extractor
INTR = CameraIntrinsics.from_fov(32, 24)
LABELS = st.one_of(st.sampled_from(["target", "person", "object"]), st.text(max_size=6), NASTY_SCALARS)
BBOX = st.one_of(st.tuples(*[st.one_of(st.floats(-10, 40), NASTY_FLOATS)] * 4), NASTY)
POINT = st.one_of(st.none(), st.tuples(*[st.one_of(st.floats(-5, 5), NASTY_FLOATS)] * 3), NASTY)
DETECTION = st.builds(_built_or_refused(Detection), label=LABELS, bbox=BBOX, score=st.one_of(st.floats(0, 1), NASTY_SCALARS), point=POINT)


def _depth(arrays_only: bool = False):
    if arrays_only:  # what the type promises (np.ndarray | None), with any shape and content
        return st.one_of(
            st.none(),
            st.builds(lambda v: np.full((24, 32), v, dtype=np.float64), st.one_of(st.floats(-1, 10), NASTY_FLOATS)),
            st.builds(lambda s: np.ones(s, dtype=np.float32), st.sampled_from([(0,), (0, 0), (24,), (32, 24), (24, 32, 3), (1, 1), (120, 160, 1)])),
            st.just(np.array([[math.nan, math.inf], [-1.0, 1e30]])),
        )
    return st.one_of(
        st.none(),
        st.builds(lambda v: np.full((24, 32), v, dtype=np.float64), st.one_of(st.floats(-1, 10), NASTY_FLOATS)),
        st.builds(lambda s: np.ones(s, dtype=np.float32), st.sampled_from([(0,), (0, 0), (24,), (32, 24), (24, 32, 3), (1, 1)])),
        st.just(np.array([[math.nan, math.inf], [-1.0, 1e30]])),
        st.just("not an image"),
        st.just([[1.0, 2.0], [3.0]]),
    )


def _q():
    return st.one_of(
        st.builds(RobotConfiguration, *[st.floats(-3, 3)] * 5),
        st.builds(_built_or_refused(RobotConfiguration), *[st.one_of(st.floats(-3, 3), NASTY_FLOATS)] * 5),
    )


FRAME = st.builds(
    _built_or_refused(Frame),
    t=st.one_of(st.floats(0, 100), NASTY_FLOATS),
    q=_q(),
    intrinsics=st.just(INTR),
    detections=st.lists(DETECTION, max_size=4).map(_accepted),
    depth=_depth(),
)


@settings(max_examples=150, deadline=None)
@given(frames=st.lists(FRAME, min_size=1, max_size=4))
def test_feature_extractor_never_raises_and_theta_is_binary(frames):
    fx = FeatureExtractor(TrackerConfig().context, TrackerConfig().head)
    for frame in _accepted(frames):
        feats = fx.extract(frame)
        theta = feats.as_array()
        assert theta.shape == (4,) and set(np.unique(theta)) <= {0.0, 1.0}
        assert math.isfinite(feats.overlap_ratio) and math.isfinite(feats.depth_drop_m)
        for p in (feats.target_point, feats.occluder_point):
            assert p is None or (np.shape(p) == (3,) and np.all(np.isfinite(p)))
        assert np.asarray(feats.people).reshape(-1, 3).shape[1] == 3 and np.all(np.isfinite(feats.people))
        assert all(isinstance(r, str) and r for r in feats.rejected)


# ------------------------------------------------------------------------------- the agent
AGENT_CFG = TrackerConfig().replace(particles__num_particles=300, particles__ess_threshold=150.0,
                                    planner__time_budget_s=0.02, planner__max_trials=5,
                                    view_selection__num_candidates=64)
"""A small agent; a fixed trial count per decision, so that an example replays the same run."""
_SIM_FRAMES: list = []


def _sim_frames():
    """A few real frames of the occlusion scenario (the target in view), made once."""
    if not _SIM_FRAMES:
        from hsr_bridge.sim import SimulatedHSR

        sim = SimulatedHSR(None, "occlusion", AGENT_CFG, seed=0)
        _SIM_FRAMES.extend(sim.observe() for _ in range(6))
        _SIM_FRAMES.append(sim.world.world_map())
    return _SIM_FRAMES[:-1], _SIM_FRAMES[-1]


def _new_agent():
    from tracker.agent import TrackerAgent

    frames, world = _sim_frames()
    agent = TrackerAgent(AGENT_CFG, world=world, seed=0)
    for f in frames[:2]:
        agent.step(f)
    return agent, frames


def _assert_sane(agent, snap=None) -> None:
    b = np.asarray(agent.served.context.belief)
    assert b.shape == (4,) and np.all(np.isfinite(b)) and abs(b.sum() - 1.0) < 1e-6, b
    if agent.served.filter is not None:
        pos, w = agent.served.filter.belief.positions, agent.served.filter.belief.weights()
        assert np.all(np.isfinite(pos)) and np.all(np.isfinite(w)) and abs(float(np.sum(w)) - 1.0) < 1e-6
    if snap is not None:
        c = snap.command
        lim = AGENT_CFG.limits
        assert all(math.isfinite(v) for v in (c.vx, c.vy, c.wz))
        assert math.hypot(c.vx, c.vy) <= lim.base_linear_velocity + 1e-9 and abs(c.wz) <= lim.base_angular_velocity + 1e-9
        assert c.pan is None or (math.isfinite(c.pan) and lim.pan_min <= c.pan <= lim.pan_max)
        assert c.tilt is None or (math.isfinite(c.tilt) and lim.tilt_min <= c.tilt <= lim.tilt_max)
        assert np.all(np.isfinite(snap.context_belief)) and np.all(np.isfinite(snap.estimate))


def _scan():
    return st.one_of(
        st.none(),
        st.builds(lambda n, v: (np.linspace(-2, 2, n), np.full(n, v)), st.integers(0, 30), st.one_of(st.floats(0, 5), NASTY_FLOATS)),
        st.builds(lambda a, b: (np.zeros(a), np.zeros(b)), st.integers(0, 5), st.integers(0, 5)),
        st.just((np.zeros((2, 2)), np.zeros((2, 2)))),
        st.just(("a", "b")),
        st.just((np.array([math.nan]), np.array([0.1]))),
    )


FRAME_EDIT = st.fixed_dictionaries({}, optional={
    "t": st.one_of(NASTY_FLOATS, st.floats(-1e6, 1e6)),
    "q": _q(),
    "detections": st.lists(DETECTION, max_size=5).map(_accepted),
    "depth": st.one_of(_depth(arrays_only=True), st.just(np.full((120, 160), math.nan, np.float32)),
                       st.just(np.full((120, 160), 1e30, np.float32)), st.just(np.zeros((120, 160), np.float32))),
    "scan": _scan(),
})
"""The fields of a real frame to replace by nasty values (each one or not)."""


def _bad_frame(edit: dict, base: Frame) -> Frame | None:
    """``base`` with the fields of ``edit`` replaced; None where the frame refuses them at construction."""
    return _built_or_refused(Frame)(**{**base.__dict__, **edit})


FAR_AWAY = RobotConfiguration(1e20, 2.0, 0.3, 0.0, 0.0)
"""A finite robot position whose planning cell, before it was clipped, was an invalid int64 cast."""

TRACKER_DIR = str(Path(tracker.__file__).parent)


def _tracker_warnings(caught: list[warnings.WarningMessage]) -> list[str]:
    """The runtime warnings (invalid value, overflow) raised in the tracker's own code.

    Recorded rather than raised: the agent turns a planner's exception into a fallback, which would
    hide the warning.
    """
    return [f"{w.filename}:{w.lineno}: {w.message}" for w in caught
            if issubclass(w.category, RuntimeWarning) and w.filename.startswith(TRACKER_DIR)]


AGENT_SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                          phases=[Phase.explicit, Phase.reuse, Phase.generate])


@AGENT_SETTINGS
@given(edits=st.lists(FRAME_EDIT, min_size=1, max_size=3))
# The target unseen from a far-away robot until the context changes and the planner decides there.
@example(edits=[{"t": 0.1 * k, "q": FAR_AWAY, "detections": ()} for k in range(2, 24)])
def test_agent_step_accepts_or_refuses_bad_frames_and_keeps_a_sane_belief(edits):
    agent, frames = _new_agent()
    t_last = frames[1].t
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        for i, edit in enumerate(edits):
            bad = _bad_frame(edit, frames[2 + i % 4])
            snap = None
            if bad is not None:  # None: the frame refused its values at construction
                try:
                    snap = agent.step(bad)
                except InvalidInputError as err:
                    _clear(err)
            _assert_sane(agent, snap)
        # A good frame afterwards is processed normally.
        good = Frame(**{**frames[5].__dict__, "t": max(frames[5].t, t_last + 10.0)})
        snap = agent.step(good)
        _assert_sane(agent, snap)
    assert not _tracker_warnings(caught)


OCC_CENTER = st.one_of(st.tuples(st.floats(-6, 6), st.floats(-6, 6), st.floats(-1, 3)),
                       st.tuples(*[st.one_of(st.floats(-6, 6), NASTY_FLOATS)] * 3),
                       st.lists(st.floats(-6, 6), max_size=5).map(tuple))
OCCLUDER = st.one_of(
    st.builds(lambda c, s, n: __import__("tracker.types", fromlist=["BoxOccluder"]).BoxOccluder(c, s, n),
              OCC_CENTER, st.one_of(st.tuples(*[st.floats(0.01, 2)] * 3), st.tuples(*[NASTY_FLOATS] * 3),
                                    st.lists(st.floats(0.01, 2), max_size=5).map(tuple)),
              st.one_of(st.text(max_size=5), st.just("marker1"))),
    st.builds(lambda c, r, n: __import__("tracker.types", fromlist=["SphereOccluder"]).SphereOccluder(c, r, n),
              OCC_CENTER, st.one_of(st.floats(0.01, 2), NASTY_SCALARS), st.one_of(st.text(max_size=5), st.just("marker1"))),
)
NASTY_COMMAND = st.one_of(
    st.none(),
    st.builds(_built_or_refused(Command), *[st.one_of(st.floats(-2, 2), NASTY_SCALARS)] * 3,
              st.one_of(st.none(), st.floats(-5, 5), NASTY_FLOATS), st.one_of(st.none(), st.floats(-5, 5), NASTY_FLOATS)),
)
OPERATOR_CALL = st.one_of(
    st.tuples(st.just("add_occluder"), OCCLUDER),
    st.tuples(st.just("remove_occluder"), st.one_of(st.just("marker1"), NASTY_SCALARS)),
    st.tuples(st.just("move_occluder"), st.one_of(st.just("marker1"), NASTY_SCALARS), OCC_CENTER),
    st.tuples(st.just("set_override"), st.one_of(st.sampled_from(["auto", "track", "search", "active_move", "stop"]), NASTY_SCALARS)),
    st.tuples(st.just("set_command_override"), NASTY_COMMAND),
    st.tuples(st.just("request_stop")),
    st.tuples(st.just("resume")),
    st.tuples(st.just("reset")),
)


@AGENT_SETTINGS
@given(calls=st.lists(OPERATOR_CALL, min_size=1, max_size=6))
# Teleop head goals far beyond the pan range: the safety layer once wrapped them past the limits
# (2.97e16 to -4.0, 1.95e279 to -2.5e263); they are clipped to pan_max.
@example(calls=[("set_command_override", Command(pan=2.97e16))])
@example(calls=[("set_command_override", Command(wz=-0.0708117417211871, pan=1.9536976594381768e279,
                                                 tilt=-3.1036497814890924e16))])
def test_operator_inputs_accept_or_refuse_and_the_agent_goes_on(calls):
    from tracker.types import SphereOccluder

    agent, frames = _new_agent()
    agent.add_occluder(SphereOccluder((1.0, 1.5, 0.8), 0.2, "marker1"))
    for k, (name, *args) in enumerate(calls):
        try:
            getattr(agent, name)(*args)
        except InvalidInputError as err:
            _clear(err)
        snap = agent.step(frames[2 + k % 4])
        _assert_sane(agent, snap)
        names = [o.name for o in agent.occluders]
        assert len(names) == len(set(names))  # marker names stay unique
        for o in agent.occluders:
            assert np.all(np.isfinite(o.center))
