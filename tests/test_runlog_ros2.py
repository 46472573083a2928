"""The run log's standard channels, decoded by an independent reader: ``rosbags`` (pure Python, its own
CDR deserialiser and its own copy of the ROS 2 Jazzy message definitions) on a logged simulated run.

rosbags' high-level ``Reader`` refuses a file that also holds JSON-schema channels (the tracker's own
records), so the raw messages come from the ``mcap`` reader and everything after that is rosbags.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from hsr_bridge.runlog import RunLogWriter, make_listener
from hsr_bridge.runlog._format import FRAMES, ROS_TYPES, TOPICS
from tracker.config import TrackerConfig

rosbags_typesys = pytest.importorskip("rosbags.typesys")
PIL_Image = pytest.importorskip("PIL.Image")


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory):
    """A 3 s occlusion run of the simulator, with images, through the runner listener; what it logged and what was
    handed to the writer (snapshot, frame) per cycle."""
    from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
    from tracker.agent import TrackerAgent
    from tracker.runner import AgentRunner

    cfg = TrackerConfig().replace(particles__num_particles=400, particles__ess_threshold=200.0,
                                  planner__time_budget_s=0.02, view_selection__num_candidates=64)
    scenario = load_scenario("occlusion")
    world = load_world(scenario.world)
    sim = SimulatedHSR(world, scenario, cfg, seed=3, realtime=False, render_rgb=True)
    agent = TrackerAgent(cfg, world=world.world_map(), seed=3)
    runner = AgentRunner(sim, agent)
    written: list = []
    path = tmp_path_factory.mktemp("ros2") / "sim.mcap"
    with RunLogWriter(path, include_images=True, config=cfg) as w:
        runner.add_listener(make_listener(w, agent=agent, ground_truth=sim.ground_truth))
        runner.add_listener(lambda snap, frame: written.append((snap, frame)))
        runner.run(until_t=3.0)
    return path, written


def _messages(path):
    """{topic: [(schema, data)...]} of the CDR channels, in log order, read with the plain ``mcap`` reader."""
    from mcap.reader import make_reader

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.message_encoding == "cdr":
                out.setdefault(channel.topic, []).append((schema, bytes(message.data)))
    return out


def _yaw(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def _t(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def test_every_standard_channel_decodes_with_rosbags_and_holds_what_was_written(logged_run):
    path, written = logged_run
    n = len(written)
    assert n >= 25
    assert any(s.q_star is not None for s, _ in written) and any(s.occluders for s, _ in written)
    assert any(np.isnan(f.depth).any() for _, f in written)  # the realistic depth has holes
    msgs = _messages(path)
    assert set(msgs) == {TOPICS[k] for k in ROS_TYPES}
    store = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
    for topic, items in msgs.items():
        schema = items[0][0]
        # The shipped definitions parse with rosbags and are the Jazzy ones, field for field.
        ours = rosbags_typesys.get_types_from_msg(schema.data.decode(), schema.name)
        assert schema.encoding == "ros2msg" and schema.name in ours
        for name, (_, fields) in ours.items():
            assert fields == store.fielddefs[name][1], name

    def decoded(key):
        return [store.deserialize_cdr(data, ROS_TYPES[key]) for _, data in msgs[TOPICS[key]]]

    for key in ROS_TYPES:
        assert len(msgs[TOPICS[key]]) == n, key  # every cycle has a frame, particles and images
    for (snap, frame), cmd, odom, js, est, cloud, info, rgb, depth, markers in zip(
            written, decoded("command"), decoded("odometry"), decoded("joint_states"), decoded("estimate"),
            decoded("particles"), decoded("camera_info"), decoded("rgb"), decoded("depth"), decoded("markers")):
        c, q = snap.command, snap.q
        assert (cmd.linear.x, cmd.linear.y, cmd.angular.z) == (c.vx, c.vy, c.wz)
        assert odom.header.frame_id == FRAMES["odom"] == "odom" and odom.child_frame_id == "base_footprint"
        assert _t(odom.header.stamp) == pytest.approx(snap.t, abs=1e-9)
        p = odom.pose.pose
        assert (p.position.x, p.position.y) == (q.x, q.y)
        assert math.isclose(math.remainder(_yaw(p.orientation) - q.theta, math.tau), 0.0, abs_tol=1e-12)
        assert list(js.name) == ["head_pan_joint", "head_tilt_joint"] and list(js.position) == [q.pan, q.tilt]
        # The estimate's pose is the snapshot's estimate; its covariance that of the weighted particles.
        assert est.header.frame_id == "odom"
        pos = est.pose.pose.position
        assert (pos.x, pos.y, pos.z) == tuple(snap.estimate)
        cov = np.asarray(est.pose.covariance).reshape(6, 6)
        want = np.cov(np.asarray(snap.particles, np.float64).T, aweights=snap.weights, bias=True)
        np.testing.assert_allclose(cov[:3, :3], want, rtol=1e-6, atol=1e-9)
        assert not cov[3:].any() and not cov[:, 3:].any()
        # The cloud's points and weights are the (decimated) particles, as float32, by field name.
        assert cloud.header.frame_id == "odom" and [f.name for f in cloud.fields] == ["x", "y", "z", "weight"]
        offsets = {f.name: f.offset for f in cloud.fields}
        raw = np.asarray(cloud.data, np.uint8).tobytes()
        pts = np.frombuffer(raw, "<f4").reshape(cloud.width, cloud.point_step // 4)
        stride = math.ceil(len(snap.particles) / 500)
        np.testing.assert_array_equal(pts[:, [offsets[k] // 4 for k in "xyz"]], np.asarray(snap.particles, "<f4")[::stride])
        np.testing.assert_array_equal(pts[:, offsets["weight"] // 4], np.asarray(snap.weights, "<f4")[::stride])
        # Camera: intrinsics, then the image's pixels equal the frame's (PNG decoded by Pillow).
        intr = frame.intrinsics
        assert info.header.frame_id == "head_rgbd_sensor_rgb_frame" and (info.width, info.height) == (intr.width, intr.height)
        assert list(info.k) == [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
        assert rgb.format == "png" and _t(rgb.header.stamp) == pytest.approx(frame.t, abs=1e-9)
        assert np.array_equal(np.asarray(PIL_Image.open(io.BytesIO(np.asarray(rgb.data, np.uint8).tobytes())).convert("RGB")),
                              frame.rgb)
        # Depth in REP 118's 16UC1: millimetres, 0 where the frame's depth is unknown.
        assert depth.encoding == "16UC1" and (depth.width, depth.height, depth.step) == (intr.width, intr.height, 2 * intr.width)
        mm = np.frombuffer(np.asarray(depth.data, np.uint8).tobytes(), "<u2").reshape(depth.height, depth.width)
        known = np.isfinite(frame.depth)
        assert not mm[~known].any()
        np.testing.assert_array_equal(mm[known], np.round(frame.depth[known].astype(np.float64) * 1000))
        # Markers: a DELETEALL, one per box/sphere occluder, and q* as an arrow.
        ms = markers.markers
        assert ms[0].action == 3
        occ = [m for m in ms if m.ns == "occluders"]
        assert len(occ) == len(snap.occluders)
        for m, o in zip(occ, snap.occluders):
            assert (m.pose.position.x, m.pose.position.y, m.pose.position.z) == tuple(o.center)
        arrows = [m for m in ms if m.ns == "q_star"]
        if snap.q_star is None:
            assert arrows == []
        else:
            assert arrows[0].type == 0 and (arrows[0].pose.position.x, arrows[0].pose.position.y) == tuple(snap.q_star[:2])


NO_ROS = """
import sys
BLOCKED = {{"rclpy", "std_msgs", "builtin_interfaces", "geometry_msgs", "sensor_msgs", "nav_msgs", "visualization_msgs"}}

class NoRos:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError("blocked: " + name)

sys.meta_path.insert(0, NoRos())
sys.path.insert(0, {repo!r})
import numpy as np
from tests.test_runlog import INTR, make_snapshot
from hsr_bridge.runlog import RunLogWriter
from tracker.types import Frame
s = make_snapshot(0, np.random.default_rng(0))
with RunLogWriter({path!r}, include_images=True) as w:
    w.write_cycle(s, Frame(t=s.t, q=s.q, intrinsics=INTR, rgb=np.zeros((120, 160, 3), np.uint8)))
from mcap.reader import make_reader
with open({path!r}, "rb") as f:
    print(sorted({{(c.topic, c.message_encoding) for _, c, _ in make_reader(f).iter_messages()}}))
"""


def test_the_writer_needs_no_ros_installation(tmp_path):
    """The definitions ship with the package: with rclpy and every ROS message package unimportable, the
    writer still writes the standard channels as CDR (as ``activetrack demo`` does without the ``ros`` extra)."""
    import ast
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    path = tmp_path / "noros.mcap"
    out = subprocess.run([sys.executable, "-c", NO_ROS.format(repo=str(repo), path=str(path))], cwd=repo,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    channels = dict(ast.literal_eval(out.stdout))
    assert all(channels[TOPICS[k]] == "cdr" for k in ROS_TYPES if k != "depth")  # no depth in that frame
    assert channels[TOPICS["snapshot"]] == "json"
