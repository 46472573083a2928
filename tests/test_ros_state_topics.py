"""The tracker's state on ROS 2 topics (``hsr_bridge.ros.state_topics``) for rviz2 and Foxglove.

The conversions from a Snapshot, the rviz2 config against the topics, the parameters; then over
real DDS: a publisher in this process under a configured namespace and frame, and
``activetrack run --ros`` against ``activetrack fake-hsr`` (two more processes) whose topics this
process subscribes to and checks against the agent's run log.

Every test runs on a test-unique ROS_DOMAIN_ID with discovery limited to this machine.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace as NS

import numpy as np
import pytest

pytestmark = pytest.mark.ros

DOMAIN_ID = str(1 + (os.getpid() + 25) % 100)  # not test_ros_e2e's (pid % 100) nor its silent run's (pid + 50)
ROS_ENV = {"ROS_DOMAIN_ID": DOMAIN_ID, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
os.environ.update(ROS_ENV)

import rclpy  # noqa: E402  (after the environment is set)
import yaml  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import PointField  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from hsr_bridge.ros.decoding import stamp_to_seconds  # noqa: E402
from hsr_bridge.ros.params import FrameNames, ParamsError, StateTopicParams, params_from_dict  # noqa: E402
from hsr_bridge.ros.state_topics import (  # noqa: E402
    CONTEXT_LABEL,
    PARTICLE_DTYPE,
    STATE_TOPICS,
    StatePublisher,
    action_msg,
    belief_msg,
    estimate_msg,
    markers_msg,
    particle_covariance,
    particles_msg,
    state_topic_names,
)
from tracker.assets import asset_path  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.kinematics import camera_pose  # noqa: E402
from tracker.snapshot import Snapshot  # noqa: E402
from tracker.types import Action, BoxOccluder, Command, RobotConfiguration, SphereOccluder, WorldMap  # noqa: E402
from processes import activetrack, stop  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
RVIZ = REPO / "assets" / "rviz" / "activetrack.rviz"
CONFIG = TrackerConfig()
WALL = BoxOccluder(center=(3.0, 0.0, 0.5), size=(0.2, 4.0, 1.0), name="wall")
WORLD = WorldMap(bounds=(-5.0, 5.0, -5.0, 5.0), obstacles=(WALL,))


def _snapshot(rng: np.random.Generator, *, n: int = 500, action: Action | None = Action.SEARCH) -> Snapshot:
    particles = rng.normal([1.5, -0.5, 0.8], [0.3, 0.2, 0.1], size=(n, 3)).astype(np.float32)
    w = rng.random(n)
    w /= w.sum()
    q = RobotConfiguration(x=0.4, y=-0.2, theta=0.3, pan=0.2, tilt=-0.1)
    return Snapshot(
        t=12.345, q=q, particles=particles, weights=w, estimate=w @ particles.astype(np.float64),
        context_belief=np.array([0.1, 0.2, 0.6, 0.1]), theta=np.zeros(4), action=action, action_status="running",
        override="auto", q_star=np.array([1.0, 0.5, 0.0, 0.1, -0.2]),
        candidates=np.column_stack([rng.uniform(-2, 2, (6, 2)), np.zeros((6, 3))]),
        candidate_utility=np.array([0.1, 0.7, np.nan, 0.3, 0.9, 0.2]), command=Command(),
        occluders=(WALL, SphereOccluder(center=(1.0, 1.0, 0.5), radius=0.3, name="marker1"),
                   SphereOccluder(center=(2.0, -1.0, 0.4), radius=0.2, name="found"),
                   BoxOccluder(center=(2.0, 1.0, 0.8), size=(0.4, 0.4, 1.6), name="person")),
    )


def _cloud(msg) -> np.ndarray:
    """A PointCloud2 decoded from its own field table (as rviz2 and Foxglove do)."""
    assert msg.height == 1 and not msg.is_bigendian and msg.row_step == msg.point_step * msg.width
    assert all(f.datatype == PointField.FLOAT32 and f.count == 1 for f in msg.fields)
    dtype = np.dtype({"names": [f.name for f in msg.fields], "formats": ["<f4"] * len(msg.fields),
                      "offsets": [f.offset for f in msg.fields], "itemsize": msg.point_step})
    return np.frombuffer(bytes(msg.data), dtype=dtype, count=msg.width)


def _in_camera(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return (np.asarray(points) - pose[:3, 3]) @ pose[:3, :3]


# -- conversions ------------------------------------------------------------------------------------

def test_particle_covariance_is_the_weighted_spread_about_the_estimate():
    pts = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    w = np.array([0.25, 0.25, 0.5])
    np.testing.assert_allclose(particle_covariance(pts, w, w @ pts), np.diag([0.5, 1.0, 0.0]), atol=1e-12)
    rng = np.random.default_rng(1)
    pts, w = rng.normal(size=(200, 3)), rng.random(200)
    w /= w.sum()
    np.testing.assert_allclose(particle_covariance(pts, w, w @ pts), np.cov(pts.T, aweights=w, bias=True), rtol=1e-10)


def test_estimate_particles_belief_and_action_messages_hold_the_snapshot():
    snap = _snapshot(np.random.default_rng(2))
    header = Header(frame_id="odom")
    est = estimate_msg(snap, header)
    assert est.header.frame_id == "odom"
    pos = est.pose.pose.position
    assert (pos.x, pos.y, pos.z) == tuple(snap.estimate)
    cov = np.asarray(est.pose.covariance).reshape(6, 6)
    np.testing.assert_allclose(cov[:3, :3], particle_covariance(snap.particles, snap.weights, snap.estimate), rtol=1e-12)
    assert not cov[3:].any() and not cov[:, 3:].any()
    assert cov[0, 0] == pytest.approx(0.09, rel=0.2) and cov[2, 2] == pytest.approx(0.01, rel=0.2)  # the drawn spread

    cloud = particles_msg(snap, header)
    assert [f.name for f in cloud.fields] == list(PARTICLE_DTYPE.names) == ["x", "y", "z", "weight"]
    points = _cloud(cloud)
    assert len(points) == len(snap.particles) and cloud.point_step == 16 and cloud.is_dense
    np.testing.assert_array_equal(np.column_stack([points["x"], points["y"], points["z"]]), snap.particles)
    np.testing.assert_array_equal(points["weight"], snap.weights.astype(np.float32))

    belief = belief_msg(snap)
    (dim,) = belief.layout.dim
    assert (dim.label, dim.size, dim.stride) == (CONTEXT_LABEL, 4, 4) == ("visible,occluded,disappearance,irrecoverable", 4, 4)
    np.testing.assert_array_equal(np.asarray(belief.data), snap.context_belief.astype(np.float32))
    assert action_msg(snap).data == "search"
    assert action_msg(_snapshot(np.random.default_rng(2), action=Action.ACTIVE_MOVE)).data == "active_move"
    assert action_msg(_snapshot(np.random.default_rng(2), action=None)).data == "none"


def test_marker_array_draws_the_fov_cone_q_star_candidates_and_occluders_by_source():
    snap = _snapshot(np.random.default_rng(3))
    markers = markers_msg(snap, Header(), CONFIG, WORLD, fov_depth=1.5, operator_names=frozenset({"marker1"})).markers
    assert markers[0].action == Marker.DELETEALL  # markers of an earlier cycle never linger
    by_ns: dict[str, list[Marker]] = {}
    for m in markers[1:]:
        by_ns.setdefault(m.ns, []).append(m)
        assert m.action == Marker.ADD
    assert {ns: len(ms) for ns, ms in by_ns.items()} == {"fov": 1, "q_star": 2, "candidates": 1, "world": 1,
                                                          "operator_markers": 1, "occluders": 1, "people": 1}
    # The FOV cone: apex at the camera of q, corners at the sensor's half-angles, 1.5 m along the optical axis.
    for cone, q in ((by_ns["fov"][0], snap.q.as_array()), (by_ns["q_star"][0], snap.q_star)):
        assert cone.type == Marker.LINE_LIST and len(cone.points) == 16
        pose = camera_pose(q, CONFIG.head)
        local = _in_camera([(p.x, p.y, p.z) for p in cone.points], pose)
        np.testing.assert_allclose(local[0:8:2], 0.0, atol=1e-9)  # the four edges start at the camera centre
        corners = local[1:8:2]
        np.testing.assert_allclose(corners[:, 2], 1.5, atol=1e-9)
        np.testing.assert_allclose(np.abs(corners[:, 0]), 1.5 * np.tan(np.radians(CONFIG.sensor.fov_horizontal_deg / 2)), atol=1e-9)
        np.testing.assert_allclose(np.abs(corners[:, 1]), 1.5 * np.tan(np.radians(CONFIG.sensor.fov_vertical_deg / 2)), atol=1e-9)
    arrow = by_ns["q_star"][1]
    assert arrow.type == Marker.ARROW and [(p.x, p.y) for p in arrow.points] == [(0.4, -0.2), (1.0, 0.5)]
    # Candidates at their bases, the best green, a NaN utility drawn as the worst.
    (cand,) = by_ns["candidates"]
    assert [(p.x, p.y) for p in cand.points] == [tuple(c) for c in snap.candidates[:, :2]]
    g = np.array([c.g for c in cand.colors])
    assert np.argmax(g) == 4 and g[2] == g.min() and g[0] == pytest.approx(g.min(), abs=0.1)
    (world,) = by_ns["world"]
    assert world.type == Marker.CUBE and (world.pose.position.x, world.scale.y) == (3.0, 4.0)
    (operator,) = by_ns["operator_markers"]
    assert operator.type == Marker.SPHERE and operator.scale.x == pytest.approx(0.6) and operator.pose.position.y == 1.0
    assert by_ns["occluders"][0].pose.position.x == 2.0 and by_ns["people"][0].scale.z == pytest.approx(1.6)
    # No q*, no candidates: neither is drawn.
    bare = Snapshot(**{**snap.__dict__, "q_star": None, "candidates": np.zeros((0, 5)), "candidate_utility": np.zeros(0)})
    assert {m.ns for m in markers_msg(bare, Header(), CONFIG, WORLD, fov_depth=1.0).markers[1:]} == {"fov", "world", "occluders", "people"}



def test_the_person_believed_to_carry_the_target_is_drawn_where_the_tracker_believes_them():
    snap = _snapshot(np.random.default_rng(4))
    assert "taker" not in {m.ns for m in markers_msg(snap, Header(), CONFIG, WORLD, fov_depth=1.0).markers[1:]}
    carried = Snapshot(**{**snap.__dict__, "taker": np.array([[2.5, -1.0, 0.0]])})
    (taker,) = [m for m in markers_msg(carried, Header(), CONFIG, WORLD, fov_depth=1.0).markers if m.ns == "taker"]
    h = CONFIG.agent.person_height
    assert taker.type == Marker.CYLINDER
    assert (taker.pose.position.x, taker.pose.position.y, taker.pose.position.z) == (2.5, -1.0, h / 2)
    assert (taker.scale.x, taker.scale.z) == (2 * CONFIG.agent.person_radius, h)

# -- the rviz2 config and the parameters ------------------------------------------------------------

_RVIZ_CLASSES = {"rviz_default_plugins/PoseWithCovariance": "estimate", "rviz_default_plugins/PointCloud2": "particles",
                 "rviz_default_plugins/MarkerArray": "markers"}


def _rviz_topics() -> dict[str, str]:
    """Topic -> display class of every display of the shipped rviz2 config that subscribes to one."""
    doc = yaml.safe_load(RVIZ.read_text())
    return {d["Topic"]["Value"]: d["Class"] for d in doc["Visualization Manager"]["Displays"] if "Topic" in d}


def test_rviz_config_shows_every_stamped_topic_in_the_default_frame():
    doc = yaml.safe_load(RVIZ.read_text())
    names = state_topic_names(StateTopicParams().namespace)
    shown = _rviz_topics()
    # each display subscribes to the state topic of its kind; the three stamped ones are all shown
    assert shown == {names[key]: cls for cls, key in _RVIZ_CLASSES.items()}
    assert doc["Visualization Manager"]["Global Options"]["Fixed Frame"] == (StateTopicParams().frame_id or FrameNames().odom)
    (cloud,) = [d for d in doc["Visualization Manager"]["Displays"] if d["Class"].endswith("PointCloud2")]
    assert cloud["Color Transformer"] == "Intensity" and cloud["Channel Name"] in PARTICLE_DTYPE.names
    assert all(d["Topic"]["Reliability Policy"] == "Reliable" for d in doc["Visualization Manager"]["Displays"] if "Topic" in d)


def test_state_topic_parameters_default_in_the_parameter_file_and_are_checked():
    shipped = yaml.safe_load(asset_path("hsr_params.yaml").read_text())["activetrack"]["ros__parameters"]["state_topics"]
    assert shipped == dataclasses.asdict(StateTopicParams())  # the file spells out every key with its default
    p = params_from_dict({"state_topics": {"namespace": "/robot1/tracker", "rate_hz": 2, "frame_id": "map"}}).state_topics
    assert (p.namespace, p.rate_hz, p.frame_id) == ("/robot1/tracker", 2.0, "map")
    assert state_topic_names(p.namespace)["estimate"] == "/robot1/tracker/estimate"
    for bad, key in (({"namespace": "activetrack"}, "state_topics.namespace"), ({"namespace": "/a/"}, "state_topics.namespace"),
                     ({"rate_hz": 0}, "state_topics.rate_hz"), ({"fov_depth_m": -1}, "state_topics.fov_depth_m")):
        with pytest.raises(ParamsError, match=f"^{key}: "):
            params_from_dict({"state_topics": bad})


# -- over DDS --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ros():
    rclpy.init(domain_id=int(DOMAIN_ID))  # this module's domain, whichever test module set the environment last
    yield
    rclpy.shutdown()


def _subscribe(node, topics: dict[str, str]) -> dict[str, list]:
    """Subscribe to ``topics`` (key -> name) the way rviz2 does (reliable); returns key -> [(arrival, msg)]."""
    received: dict[str, list] = {key: [] for key in topics}
    for key, name in topics.items():
        node.create_subscription(STATE_TOPICS[key], name, lambda m, k=key: received[k].append((time.monotonic(), m)), 10)
    return received


def _spin(executor, until, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not until():
        executor.spin_once(timeout_sec=0.05)


def test_publisher_under_a_configured_namespace_and_frame_sends_the_newest_cycle_once(ros):
    params = params_from_dict({"state_topics": {"namespace": f"/st_{os.getpid()}/tracker", "frame_id": "map", "rate_hz": 50.0}})
    node = rclpy.create_node(f"state_pub_{os.getpid()}")
    listener = rclpy.create_node(f"state_sub_{os.getpid()}")
    robot = NS(node=node, params=params, time_origin=1_700_000_000.0)
    ex = SingleThreadedExecutor()
    try:
        pub = StatePublisher(robot, CONFIG, WORLD, operator_markers=lambda: (SphereOccluder((1.0, 1.0, 0.5), 0.3, "marker1"),))
        assert pub.topics == {k: f"/st_{os.getpid()}/tracker/{k}" for k in STATE_TOPICS} and pub.frame_id == "map"
        got = _subscribe(listener, pub.topics)
        ex.add_node(listener)
        _spin(ex, lambda: all(node.count_subscribers(t) for t in pub.topics.values()), 10.0)
        ex.add_node(node)  # the publisher's timer runs from here on
        old, snap = _snapshot(np.random.default_rng(4)), _snapshot(np.random.default_rng(5))
        pub.offer(old, None)
        pub.offer(snap, None)  # only the newest of the cycles offered between two ticks goes out
        _spin(ex, lambda: all(got.values()), 10.0)
        _spin(ex, lambda: False, 0.5)  # 25 more ticks: nothing new was offered, so nothing more is sent
        assert pub.published == 1 and {k: len(v) for k, v in got.items()} == dict.fromkeys(STATE_TOPICS, 1)
        est = got["estimate"][0][1]
        assert est.header.frame_id == "map"
        assert stamp_to_seconds(est.header.stamp) == pytest.approx(1_700_000_000.0 + 12.345, abs=1e-6)
        assert (est.pose.pose.position.x, est.pose.pose.position.y, est.pose.pose.position.z) == tuple(snap.estimate)
        assert got["particles"][0][1].header == est.header
        markers = got["markers"][0][1].markers
        assert "operator_markers" in {m.ns for m in markers} and all(m.header == est.header for m in markers)
        assert got["action"][0][1].data == "search"
    finally:
        ex.shutdown()
        listener.destroy_node()
        node.destroy_node()


def _env() -> dict[str, str]:
    return {**os.environ, **ROS_ENV, "PYTHONUNBUFFERED": "1"}


def test_run_ros_publishes_the_agents_state_that_a_second_process_reads(ros, tmp_path):
    """``activetrack run --ros`` against the fake HSR; this process subscribes and checks every topic
    against the agent's run log: the same estimates and beliefs, the particles behind the estimate,
    the FOV cone at the logged robot's camera, at most ``rate_hz`` updates a second."""
    from hsr_bridge.runlog import read_run
    from hsr_bridge.sim import load_world

    rate = 2.0
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"activetrack": {"ros__parameters": {
        **yaml.safe_load(asset_path("fake_hsr_params.yaml").read_text())["activetrack"]["ros__parameters"],
        "state_topics": {"rate_hz": rate}}}}))
    log = tmp_path / "run.mcap"
    env = _env()
    fake = subprocess.Popen(activetrack("fake-hsr", "--world", "lab", "--scenario", "occlusion", "--seed", "4", "--wait-for-subscriber"),
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    agent = subprocess.Popen(activetrack("run", "--ros", "--params", str(params), "--world", "lab", "--no-dashboard",
                                  "--log", str(log), "--duration", "90", "--seed", "4"),
                             cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    node = rclpy.create_node(f"state_watcher_{os.getpid()}")
    namespace = StateTopicParams().namespace
    names = state_topic_names(namespace)
    ex = SingleThreadedExecutor()
    try:
        got = _subscribe(node, names)
        ex.add_node(node)
        _spin(ex, lambda: len(got["estimate"]) >= 10 and all(got.values()), 80.0)
        agent_pubs = dict(node.get_publisher_names_and_types_by_node("activetrack", "/"))
        agent_out = stop(agent, timeout=20)
    finally:
        ex.shutdown()
        node.destroy_node()
        stop(agent, timeout=5)
        stop(fake, timeout=10)
    assert agent.returncode == 0, agent_out[-3000:]
    assert len(got["estimate"]) >= 10, ({k: len(v) for k, v in got.items()}, agent_out[-3000:])
    assert f"tracker state on {names['estimate']}" in agent_out
    # The agent publishes the state topics with their types under the namespace, and the rviz2 config shows them.
    ours = {t: types for t, types in agent_pubs.items() if t.startswith(namespace + "/")}
    assert ours == {names[k]: [f"{t.__module__.split('.')[0]}/msg/{t.__name__}"] for k, t in STATE_TOPICS.items()}
    assert set(_rviz_topics()) <= set(ours)

    run = read_run(log)
    cycles = run.snapshots
    times = np.array([s.t for s in cycles])
    # Each published estimate is a logged cycle's, stamped time_origin + t with one whole-second origin.
    matched = {}
    for _, est in got["estimate"]:
        assert est.header.frame_id == "odom"
        e = np.array([est.pose.pose.position.x, est.pose.pose.position.y, est.pose.pose.position.z])
        stamp = stamp_to_seconds(est.header.stamp)
        (js,) = np.nonzero(np.all(np.abs(np.array([c.estimate for c in cycles]) - e) <= 1e-6 * (1 + np.abs(e)), axis=1)
                           & (np.abs(stamp - times - np.round(stamp - times)) < 1e-5))
        assert len(js), f"no logged cycle has the estimate {e} stamped {stamp}"
        matched[(est.header.stamp.sec, est.header.stamp.nanosec)] = (cycles[js[0]], est)
    origins = {round(stamp_to_seconds(e.header.stamp) - c.t) for c, e in matched.values()}
    assert len(origins) == 1 and len(matched) == len(got["estimate"])
    # Rate-limited: at most rate_hz a second, while the agent ran more cycles than that.
    arrivals = [a for a, _ in got["estimate"]]
    assert len(arrivals) <= rate * (arrivals[-1] - arrivals[0]) + 2
    span = [min(c.t for c, _ in matched.values()), max(c.t for c, _ in matched.values())]
    assert np.count_nonzero((times >= span[0]) & (times <= span[1])) > len(matched)
    # The particles behind each estimate: all of them, weights summing to 1, their weighted mean the estimate.
    n_checked = 0
    for _, cloud in got["particles"]:
        key = (cloud.header.stamp.sec, cloud.header.stamp.nanosec)
        if key not in matched:
            continue
        cycle, est = matched[key]
        pts = _cloud(cloud)
        xyz = np.column_stack([pts["x"], pts["y"], pts["z"]]).astype(np.float64)
        w = pts["weight"].astype(np.float64)
        assert cloud.width == cycle.num_particles == CONFIG.particles.num_particles and cloud.header.frame_id == "odom"
        assert w.sum() == pytest.approx(1.0, abs=1e-4) and (w >= 0).all()
        np.testing.assert_allclose((w / w.sum()) @ xyz, cycle.estimate, atol=1e-4)
        cov = np.asarray(est.pose.covariance).reshape(6, 6)[:3, :3]
        np.testing.assert_allclose(cov, particle_covariance(xyz, w / w.sum(), cycle.estimate), rtol=1e-3, atol=1e-9)
        n_checked += 1
    assert n_checked >= 5
    # The FOV cone at the logged robot's camera; the lab's obstacles drawn.
    n_world = len(load_world("lab").world_map().obstacles)
    for _, msg in got["markers"]:
        key = (msg.markers[0].header.stamp.sec, msg.markers[0].header.stamp.nanosec)
        if key not in matched:
            continue
        cycle, _ = matched[key]
        assert msg.markers[0].action == Marker.DELETEALL
        (cone,) = [m for m in msg.markers if m.ns == "fov"]
        np.testing.assert_allclose([cone.points[0].x, cone.points[0].y, cone.points[0].z],
                                   camera_pose(cycle.q, CONFIG.head)[:3, 3], atol=1e-6)
        assert sum(m.ns == "world" for m in msg.markers) == n_world
    # Beliefs and actions are logged cycles'; each belief sums to 1.
    for _, b in got["context_belief"]:
        data = np.asarray(b.data, dtype=np.float64)
        assert b.layout.dim[0].label == CONTEXT_LABEL and data.sum() == pytest.approx(1.0, abs=1e-5)
        assert min(np.abs(data - c.context_belief).max() for c in cycles) <= 1e-6
    logged_actions = {"none" if c.action is None else Action(c.action).name.lower() for c in cycles}
    assert {a.data for _, a in got["action"]} <= logged_actions


def test_with_several_targets_each_one_has_its_estimate_and_belief_topics_and_the_served_one_is_named(ros):
    from std_msgs.msg import Float32MultiArray, String

    from hsr_bridge.ros.state_topics import target_topic
    from tracker.snapshot import TargetSnapshot

    assert target_topic("cell phone") == "cell_phone" and target_topic("7up") == "t7up"
    ns = f"/mt_{os.getpid()}"
    params = params_from_dict({"state_topics": {"namespace": ns, "rate_hz": 50.0}})
    node = rclpy.create_node(f"mt_pub_{os.getpid()}")
    listener = rclpy.create_node(f"mt_sub_{os.getpid()}")
    ex = SingleThreadedExecutor()
    rng = np.random.default_rng(7)
    base = _snapshot(rng)
    parts = []
    for k, (name, center) in enumerate((("bottle", [1.7, 0.0, 0.85]), ("cell phone", [1.6, -0.5, 0.78]))):
        pts = rng.normal(center, 0.05, size=(200, 3)).astype(np.float32)
        w = np.full(200, 1 / 200)
        parts.append(TargetSnapshot(name=name, t=base.t, estimate=w @ pts.astype(np.float64), context_belief=np.eye(4)[k + 1],
                                    theta=np.zeros(4), action=None, failed=False, served=k == 1, particles=pts, weights=w))
    snap = dataclasses.replace(base, targets=tuple(parts))
    got: dict[str, list] = {"served": [], "bottle": [], "cell_phone": [], "belief": []}
    listener.create_subscription(String, f"{ns}/served", lambda m: got["served"].append(m), 10)
    for token in ("bottle", "cell_phone"):
        listener.create_subscription(STATE_TOPICS["estimate"], f"{ns}/targets/{token}/estimate",
                                     lambda m, t=token: got[t].append(m), 10)
    listener.create_subscription(Float32MultiArray, f"{ns}/targets/bottle/context_belief", lambda m: got["belief"].append(m), 10)
    try:
        pub = StatePublisher(NS(node=node, params=params, time_origin=0.0), CONFIG, WORLD)
        ex.add_node(listener)
        ex.add_node(node)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not all(got.values()):
            pub.offer(snap, None)  # the per-target publishers appear with the first cycle: offer until heard
            _spin(ex, lambda: all(got.values()), 0.2)
        assert got["served"][-1].data == "cell phone"
        for token, part in (("bottle", parts[0]), ("cell_phone", parts[1])):
            p = got[token][-1].pose.pose.position
            np.testing.assert_allclose([p.x, p.y, p.z], part.estimate)
            cov = np.asarray(got[token][-1].pose.covariance).reshape(6, 6)[:3, :3]
            np.testing.assert_allclose(cov, particle_covariance(part.particles, part.weights, part.estimate), rtol=1e-9)
        np.testing.assert_allclose(got["belief"][-1].data, [0.0, 1.0, 0.0, 0.0])
    finally:
        ex.shutdown()
        listener.destroy_node()
        node.destroy_node()
