"""In-process tests of the dashboard on its viser handles (no browser).

The agent and runner are the real ones; the robot is a small scripted double of the Robot protocol
(a target standing 2 m in front of the robot, detected whenever it projects into the image).
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, replace

import numpy as np
import pytest

import viser  # noqa: E402
from viser._gui_handles import GuiEvent  # noqa: E402

from tracker.agent import TrackerAgent
from tracker.config import TrackerConfig
from tracker.kinematics import camera_pose, project, world_to_camera
from tracker.runner import AgentRunner
from tracker.snapshot import Snapshot
from tracker.types import (Action, CameraIntrinsics, Command, Detection, Frame, RobotConfiguration, SphereOccluder,
                           WorldMap)
from webui._controls import ray_floor_point
from webui._panels import CONTEXT_NAMES, belief_html, draw_camera_image
from webui._scene import DETECTION_COLORS, SCENE_COLORS, UTILITY_ANCHORS, colormap, utility_colors, weight_colors
from webui.dashboard import Dashboard, DashboardOptions, cycle_record

TARGET = np.array([2.0, 0.0, 0.8])
WORLD = WorldMap(bounds=(-5.0, 5.0, -5.0, 5.0))


class ScriptedRobot:
    """Robot double: static target at TARGET, perfect detector, constant 5 m depth; records commands."""

    def __init__(self, config: TrackerConfig, q: RobotConfiguration = RobotConfiguration()) -> None:
        self.t = 0.0
        self.q = q
        self.intr = CameraIntrinsics.from_fov(config.camera.width, config.camera.height)
        self.commands: list[Command] = []
        self.visible = True

    def observe(self) -> Frame:
        self.t += 0.1
        dets: tuple[Detection, ...] = ()
        if self.visible:
            u, v, z = project(world_to_camera(TARGET[None], camera_pose(self.q)), self.intr)
            if np.isfinite(u[0]) and 0 <= u[0] < self.intr.width and 0 <= v[0] < self.intr.height:
                dets = (Detection("target", (u[0] - 3, v[0] - 6, u[0] + 3, v[0] + 6), 0.9, tuple(TARGET)),)
        depth = np.full((self.intr.height, self.intr.width), 5.0, np.float32)
        return Frame(self.t, self.q, self.intr, dets, depth)

    def command(self, command: Command) -> None:
        self.commands.append(command)


class FakeClient:
    """Stands in for viser's ClientHandle where a callback sends a notification."""

    def __init__(self) -> None:
        self.notifications: list[tuple[str, str]] = []

    def add_notification(self, title: str, body: str, **_: object) -> None:
        self.notifications.append((title, body))


@dataclass
class Event:
    client: object = None
    target: object = None
    phase: str = "end"
    ray_origin: tuple = (0.0, 0.0, 1.0)
    ray_direction: tuple = (0.0, 0.0, -1.0)


@pytest.fixture
def server():
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


@pytest.fixture
def rig(server):
    config = TrackerConfig()
    robot = ScriptedRobot(config)
    agent = TrackerAgent(config, world=WORLD, seed=0, method="greedy")
    runner = AgentRunner(robot, agent)
    dash = Dashboard(server, runner, config=config, world_map=WORLD, mode="ros")
    yield dash, runner, robot
    dash.close()


def cycle(dash: Dashboard, runner: AgentRunner) -> Snapshot:
    snap = runner.cycle()
    dash.update(snap, None)
    return snap


def make_snapshot(**kw) -> Snapshot:
    base = dict(t=1.0, q=RobotConfiguration(), particles=np.zeros((4, 3), np.float32), weights=np.full(4, 0.25),
                estimate=np.array([2.0, 0.0, 0.8]), context_belief=np.array([0.7, 0.1, 0.1, 0.1]),
                theta=np.array([1.0, 0, 0, 0]), action=Action.TRACK, action_status="running", override="auto",
                q_star=None, candidates=np.zeros((0, 5)), candidate_utility=np.zeros(0), command=Command())
    base.update(kw)
    return Snapshot(**base)


# --------------------------------------------------------------------------- colours and panels
def test_weight_colours_follow_the_colour_map_by_relative_weight():
    w = np.array([0.0, 1.0, 3.0, 6.0]) / 10.0  # relative to the max: 0, 1/6, 1/2, 1
    c = weight_colors(w)
    assert c.dtype == np.uint8
    assert c[0].tolist() == [250, 215, 60]           # zero weight: first anchor (yellow)
    assert c[3].tolist() == [120, 0, 20]             # heaviest: last anchor (dark red)
    assert c[2].tolist() == [228, 90, 35]            # half way between anchors 1 and 2
    assert c[1].tolist() == [248, 178, 50]           # half way between anchors 0 and 1
    assert weight_colors(np.full(3, 1 / 3)).tolist() == [[120, 0, 20]] * 3
    u = utility_colors(np.array([-2.0, 5.0, 1.5]))
    assert u[0].tolist() == [200, 230, 200] and u[1].tolist() == [0, 68, 27]   # light green -> dark green
    assert u[2].tolist() == colormap(np.array([0.5]), UTILITY_ANCHORS)[0].tolist()


def test_particle_and_candidate_colour_maps_cannot_be_confused():
    """No colour of the particles' map is within 100 (RGB distance) of any colour of the candidates' map."""
    x = np.linspace(0.0, 1.0, 256)
    particles = weight_colors(x).astype(float)
    candidates = utility_colors(x).astype(float)
    gap = np.linalg.norm(particles[:, None] - candidates[None], axis=2).min()
    assert gap > 100.0, gap
    # Neither map runs through the estimate's, the taker's or the true target's colour.
    for key in ("estimate", "taker", "true_target"):
        c = np.array(SCENE_COLORS[key], float)
        assert np.linalg.norm(particles - c, axis=1).min() > 60 and np.linalg.norm(candidates - c, axis=1).min() > 60, key


def test_belief_bars_mark_the_argmax_with_bar_widths():
    text = belief_html(np.array([0.1, 0.6, 0.2, 0.1]))
    assert text.count("ctx-argmax") == 1
    assert 'ctx-row ctx-argmax" data-context="Occluded"' in text
    assert "width:60.0%" in text and "width:20.0%" in text


def _bar_values(text: str) -> dict[tuple[str, str], float]:
    """(estimator, context) -> the probability written in that cell of the side-by-side belief bars."""
    cells = re.findall(r'class="ctx-cell[^"]*" data-estimator="(\w+)" data-role="\w+" data-context="(\w+)".*?'
                       r'class="ctx-p">([0-9.]+)<', text)
    return {(e, c): float(p) for e, c, p in cells}


def test_belief_bars_show_the_compared_estimator_beside_the_deciding_one():
    deciding, shadow = np.array([0.1, 0.6, 0.2, 0.1]), np.array([0.7, 0.05, 0.2, 0.05])
    text = belief_html(deciding, "bayes", shadow=shadow, shadow_estimator="learned")
    values = _bar_values(text)
    assert values == {**{("bayes", c): float(f"{p:.2f}") for c, p in zip(CONTEXT_NAMES, deciding)},
                      **{("learned", c): float(f"{p:.2f}") for c, p in zip(CONTEXT_NAMES, shadow)}}
    # each set headed by its estimator, the running one marked as deciding
    assert re.search(r'data-estimator="bayes" data-role="deciding"><b>naive Bayes[^<]*</b><br>[^\n]*?deciding', text)
    assert re.search(r'data-estimator="learned" data-role="shadow"><b>learned GRU</b><br>[^\n]*?shadow', text)
    assert text.count('data-role="deciding"') == 5 and text.count('data-role="shadow"') == 5  # header + 4 bars
    # each set's own argmax, with its bar widths
    assert 'ctx-cell ctx-argmax" data-estimator="bayes" data-role="deciding" data-context="Occluded"' in text
    assert 'ctx-cell ctx-argmax" data-estimator="learned" data-role="shadow" data-context="Visible"' in text
    assert text.count("ctx-argmax") == 2 and "width:70.0%" in text and "width:60.0%" in text
    # no comparison: the single set, as before
    assert "context-compare" not in belief_html(deciding, "bayes") and "ctx-cell" not in belief_html(deciding, "bayes")


def test_the_belief_panel_shows_both_sets_only_when_the_snapshot_carries_a_comparison(server):
    dash = Dashboard(server, None, config=TrackerConfig().replace(context__estimator="learned"), world_map=WORLD,
                     mode="replay")
    dash.render(make_snapshot(shadow_context_belief=np.array([0.2, 0.5, 0.2, 0.1]), shadow_context_estimator="bayes"),
                None, None, force=True)
    text = dash.panels.belief.content
    assert "context-compare" in text and 'data-estimator="learned" data-role="deciding"' in text
    values = _bar_values(text)
    assert values[("learned", "Visible")] == 0.7 and values[("bayes", "Occluded")] == 0.5
    assert "Re-locates the target" in text  # the planner's models stay under the bars
    dash.render(make_snapshot(), None, None, force=True)
    text = dash.panels.belief.content
    assert "context-compare" not in text and "(learned GRU)" in text and 'ctx-row ctx-argmax" data-context="Visible"' in text
    dash.close()


def test_camera_image_draws_detection_boxes_scaled_up():
    intr = CameraIntrinsics.from_fov(160, 120)
    rgb = np.zeros((120, 160, 3), np.uint8)
    frame = Frame(0.0, RobotConfiguration(), intr, (Detection("target", (10, 20, 30, 40)),), rgb=rgb)
    img = draw_camera_image(frame, min_width=320)
    assert img.shape == (240, 320, 3)
    # Box (10,20)-(30,40) at scale 2 -> left edge at x = 20, from y = 40 to 79; the target colour is green.
    green = list(DETECTION_COLORS["target"])
    assert img[60, 20].tolist() == green
    assert img[60, 40].tolist() == [0, 0, 0]  # inside the box stays the image
    # The label sits above the box: black text on a filled patch of the box's colour (readable on any image).
    strip = img[40 - 14:40, 20:60].reshape(-1, 3)
    is_green = (strip == green).all(axis=1)
    assert is_green.mean() > 0.5 and ((strip < 60).all(axis=1) & ~is_green).sum() > 10
    # A frame without any image says so.
    blank = draw_camera_image(Frame(0.0, RobotConfiguration(), intr, ()), min_width=320)
    assert blank.shape == (240, 320, 3) and (blank > 200).all(axis=2).sum() > 50   # white text on black


# ------------------------------------------------------------------------------- scene handles
def test_scene_holds_the_expected_nodes_and_updates_them_in_place(rig, server):
    dash, runner, robot = rig
    snap = cycle(dash, runner)
    names = set(server.scene._handle_from_node_name)
    for n in ("/robot", "/robot/head", "/camera", "/camera/fov", "/plan/q_star", "/plan/candidates",
              "/belief/particles", "/belief/estimate", "/detections", "/world/floor_grid"):
        assert n in names, n
    particles = dash.scene.particles
    assert particles.precision == "float32" and particles.points.dtype == np.float32
    np.testing.assert_array_equal(particles.points, snap.particles)
    # Camera of q = 0 by hand: pan joint (0, 0, 0.752) + tilt joint (0.02, 0, 0) + camera (-0.0798, 0.022, 0.2152).
    np.testing.assert_allclose(dash.scene.camera.position, [-0.0598, 0.022, 0.9672], atol=1e-9)
    import viser.transforms as vtf
    r = vtf.SO3(np.asarray(dash.scene.camera.wxyz)).as_matrix()
    np.testing.assert_allclose(r[:, 2], [1, 0, 0], atol=1e-9)   # optical z looks along map x
    np.testing.assert_allclose(r[:, 1], [0, 0, -1], atol=1e-9)  # optical y points down
    n_nodes = len(server.scene._handle_from_node_name)
    for _ in range(4):
        snap = cycle(dash, runner)
    assert len(server.scene._handle_from_node_name) == n_nodes   # nothing re-created
    assert dash.scene.particles is particles
    # Colours of the drawn cloud follow this cycle's weights.
    w = snap.weights
    np.testing.assert_array_equal(particles.colors, weight_colors(w))
    assert particles.colors[int(np.argmax(w))].tolist() == [120, 0, 20]
    np.testing.assert_allclose(dash.scene.estimate.position, snap.estimate)
    # The target detection's 3D point is drawn (green).
    assert dash.scene.detections.visible
    np.testing.assert_allclose(dash.scene.detections.points[0], TARGET, atol=1e-6)
    assert dash.scene.detections.colors[0].tolist() == [30, 200, 60]


def test_q_star_ghost_and_candidates_coloured_by_utility(server):
    config = TrackerConfig()
    dash = Dashboard(server, None, config=config, world_map=WORLD, mode="replay")
    cands = np.array([[1.0, 1.0, 0, 0, 0], [1.0, -1.0, 0, 0, 0], [0.5, 0.0, 0, 0, 0]])
    q_star = np.array([1.0, 1.0, -np.pi / 2, 0.0, 0.0])
    snap = make_snapshot(q_star=q_star, candidates=cands, candidate_utility=np.array([3.0, -1.0, 1.0]))
    dash.update(snap)
    assert dash.scene.q_star.visible and dash.scene.q_star_arrow.visible
    np.testing.assert_allclose(dash.scene.q_star.position, camera_pose(q_star)[:3, 3])
    import viser.transforms as vtf
    r = vtf.SO3(np.asarray(dash.scene.q_star.wxyz)).as_matrix()
    np.testing.assert_allclose(r[:, 2], [0, -1, 0], atol=1e-9)  # theta = -90 deg: looks along -y
    np.testing.assert_allclose(dash.scene.candidates.points[:, :2], cands[:, :2])
    assert dash.scene.candidates.colors[0].tolist() == [0, 68, 27]     # best utility: dark green
    assert dash.scene.candidates.colors[1].tolist() == [200, 230, 200]  # worst: light green
    dash.update(replace(snap, q_star=None, candidates=np.zeros((0, 5)), candidate_utility=np.zeros(0)))
    assert not dash.scene.q_star.visible and not dash.scene.candidates.visible
    dash.close()


# ------------------------------------------------------------------------------- operator input
def test_override_dropdown_changes_the_agents_action_and_is_marked(rig):
    dash, runner, robot = rig
    snap = cycle(dash, runner)
    assert snap.action == Action.TRACK and snap.override == "auto"
    dash.controls.override.value = "ActiveMove"          # what a browser's choice does
    snap = cycle(dash, runner)
    assert snap.override == "active_move" and snap.action == Action.ACTIVE_MOVE
    assert "OVERRIDE: ACTIVE_MOVE" in dash.panels.action.content
    dash.controls.override.value = "Auto"
    snap = cycle(dash, runner)
    assert snap.override == "auto" and snap.action == Action.TRACK
    assert "OVERRIDE" not in dash.panels.action.content
    kinds = [(e.kind, e.detail) for e in runner.agent.operator_log]
    assert ("override", "active_move") in kinds and ("override", "auto") in kinds


def test_stop_zeroes_the_command_at_once_and_latches_until_resume(rig):
    dash, runner, robot = rig
    dash.controls.hold_teleop(Command(vx=0.2))
    snap = cycle(dash, runner)
    assert snap.command.vx > 0
    n = len(robot.commands)
    dash.controls.stop_button.value = True               # a click
    assert len(robot.commands) == n + 1 and robot.commands[-1] == Command.stop()   # before any cycle
    for _ in range(3):
        snap = cycle(dash, runner)
        assert snap.stopped and snap.command.is_base_zero
    assert "STOPPED" in dash.panels.action.content
    dash.controls.resume_button.value = True
    snap = cycle(dash, runner)
    assert not snap.stopped
    kinds = [e.kind for e in runner.agent.operator_log]
    assert "stop" in kinds and "resume" in kinds


def test_teleop_hold_drives_and_release_gives_control_back(rig):
    dash, runner, robot = rig
    cycle(dash, runner)
    # What the browser does while "Turn left" is held: the button's hold callbacks fire at hold_hz.
    button = dash.controls.teleop_buttons["Turn left"]
    (hold,) = button._button_impl.hold_cbs_from_freq[dash.controls._opt.hold_hz]
    hold(Event())
    hold(Event())
    snap = cycle(dash, runner)
    assert snap.command.wz > 0 and snap.command.vx == 0.0
    assert dash.controls.teleop_active
    deadline = time.monotonic() + 2.0
    while dash.controls.teleop_active and time.monotonic() < deadline:   # no more hold ticks: released
        time.sleep(0.02)
    assert not dash.controls.teleop_active
    cycle(dash, runner)
    teleop = [e.detail for e in runner.agent.operator_log if e.kind == "teleop"]
    assert teleop[-1] == "release" and len(teleop) == 2


def test_markers_place_drag_delete_reach_the_agent(rig, server):
    dash, runner, robot = rig
    cycle(dash, runner)
    c = dash.controls
    c.marker_shape.value = "sphere"
    name = c.place_marker((2.5, 1.0))
    assert name is not None
    (occ,) = runner.agent.occluders
    assert isinstance(occ, SphereOccluder) and occ.center == (2.5, 1.0, 0.6) and occ.radius == pytest.approx(0.3)
    gizmo, shape = c.markers[name]
    assert f"/markers/{name}" in server.scene._handle_from_node_name
    snap = cycle(dash, runner)
    assert any(o.name == name for o in snap.occluders)       # the tracker uses it
    gizmo.position = (3.0, -1.0, 0.5)                         # a drag ends here
    c._on_drag(name)(Event(target=gizmo))
    assert runner.agent.occluders[0].center == (3.0, -1.0, 0.5)
    # A click on the floor places a box under the ray.
    c.marker_shape.value = "box"
    c._on_scene_click(Event(ray_origin=(1.0, 2.0, 3.0), ray_direction=(0.0, 0.0, -1.0)))
    boxes = [o for o in runner.agent.occluders if o.name != name]
    assert len(boxes) == 1 and boxes[0].center == (1.0, 2.0, 0.6) and boxes[0].size == pytest.approx((0.6, 0.6, 0.6))
    c.delete_marker(name)
    assert [o.name for o in runner.agent.occluders] == [boxes[0].name]
    assert f"/markers/{name}" not in server.scene._handle_from_node_name
    cycle(dash, runner)
    kinds = [e.kind for e in runner.agent.operator_log]
    assert kinds.count("add_occluder") == 2 and "move_occluder" in kinds and "remove_occluder" in kinds


def test_bad_markers_are_refused_with_a_notification_not_a_crash(rig):
    dash, runner, robot = rig
    cycle(dash, runner)
    client = FakeClient()
    assert dash.controls.place_marker((9.0, 0.0), client=client) is None           # outside the world
    assert dash.controls.place_marker((0.1, 0.0), client=client) is None           # on the robot
    dash.controls._on_scene_click(Event(client=client, ray_direction=(0.0, 1.0, 0.5)))  # at the sky
    assert len(client.notifications) == 3
    assert "outside the world" in client.notifications[0][1]
    assert "overlap the robot" in client.notifications[1][1]
    assert runner.agent.occluders == ()
    snap = cycle(dash, runner)                                 # the agent carries on
    assert snap.t > 0 and np.all(np.isfinite(snap.context_belief))


def test_ray_floor_point_is_the_plane_intersection():
    np.testing.assert_allclose(ray_floor_point((0, 0, 2), (1, 0, -1)), [2, 0, 0])
    np.testing.assert_allclose(ray_floor_point((1, 1, 3), (0, 0.5, -1.5)), [1, 2, 0])
    assert ray_floor_point((0, 0, 2), (1, 0, 0)) is None and ray_floor_point((0, 0, 2), (0, 0, 1)) is None


# ------------------------------------------------------------------------------ plots, metrics
def test_time_plots_keep_the_last_minute_and_metrics_follow_known_answer(server):
    config = TrackerConfig()
    dash = Dashboard(server, None, config=config, world_map=WORLD, mode="replay", with_truth=True)
    rng = np.random.default_rng(0)

    class Truth:
        target_position = TARGET
        target_position_odom = TARGET
        target_visible = True

    # 70 s at 10 Hz: detected except from t = 61.0 to 62.9 (2 s loss), then relocated at 63.0.
    for k in range(700):
        t = round(0.1 * k, 1)
        seen = not (61.0 <= t < 63.0)
        b = rng.dirichlet(np.ones(4))
        snap = make_snapshot(t=t, theta=np.array([float(seen), 0, 0, 0]), context_belief=b,
                             action=Action.TRACK if seen else Action.ACTIVE_MOVE)
        dash.record(snap, Truth())
    dash.render(snap, None, Truth(), force=True)
    x, d_est, d_true = (np.asarray(a) for a in dash.panels.plot_distance.data)
    assert x[0] == pytest.approx(-60.0) and x[-1] == 0.0 and len(x) == 601
    cam = camera_pose(RobotConfiguration())[:3, 3]
    np.testing.assert_allclose(d_true, np.linalg.norm(TARGET - cam))
    ctx = dash.panels.plot_context.data
    np.testing.assert_allclose([ctx[1][-1], ctx[4][-1]], [b[0], b[3]])
    act = np.asarray(dash.panels.plot_action.data[1])
    assert act[-1] == 0.0 and 2.0 in act
    assert dash.panels.plot_targets is None  # one target: no per-target plot
    text = dash.panels.metrics.content
    assert "SR 1.00" in text and "ART 2.00 s" in text
    assert len(dash.records) == 700 and cycle_record(snap, Truth()).truth_visible is True
    dash.close()


def test_the_metrics_window_bounds_the_records_and_scores_only_its_cycles(server):
    """A run of hours keeps at most metrics_window_s of cycles: 70 s at 10 Hz with a 60 s window keeps the
    last 60 s (600 or 601 cycles, as 69.9 - 9.9 rounds), and the one loss, at t = 5.0-6.9 before the
    window, is not scored."""
    dash = Dashboard(server, None, config=TrackerConfig(), world_map=WORLD, mode="replay", with_truth=True,
                     options=DashboardOptions(metrics_window_s=60.0))

    class Truth:
        target_position = target_position_odom = TARGET
        target_visible = True

    for k in range(700):
        t = round(0.1 * k, 1)
        seen = not (5.0 <= t < 7.0)
        dash.record(make_snapshot(t=t, theta=np.array([float(seen), 0, 0, 0]),
                                  action=Action.TRACK if seen else Action.ACTIVE_MOVE), Truth())
    n = len(dash.records)
    assert n in (600, 601) and dash.records[-1].t - dash.records[0].t <= 60.0 and dash.records[0].t > 7.0
    text = dash._metrics()
    assert "of the last 1 min" in text and f"({n} cycles)" in text and "(0/0 losses" in text and "TR 1.00" in text


def test_runner_listener_renders_newest_cycle_in_the_render_thread(rig):
    dash, runner, robot = rig
    dash.attach()
    for _ in range(3):
        runner.cycle()
    deadline = time.monotonic() + 3.0
    while dash.renders == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert dash.renders >= 1 and len(dash.records) == 3
    assert "Track" in dash.panels.action.content


# ------------------------------------------------------------------------------------- replay
def test_replay_rebuilds_logged_cycles_and_seeks(tmp_path, server):
    from hsr_bridge.runlog import RunLogWriter, make_listener, read_run
    from webui.replay import ReplayPlayer, load_cycles

    config = TrackerConfig()
    robot = ScriptedRobot(config)
    agent = TrackerAgent(config, world=WORLD, seed=1, method="greedy")
    runner = AgentRunner(robot, agent)

    @dataclass
    class Truth:  # the fields of the simulator's GroundTruth the dashboard draws
        target_position: tuple = tuple(TARGET)
        target_visible: bool = True
        people_positions: tuple = ((1.0, 2.0, 0.0),)

    path = tmp_path / "run.mcap"
    writer = RunLogWriter(path, config=config, metadata={"scenario": "scripted"})
    runner.add_listener(make_listener(writer, agent=agent, ground_truth=Truth))
    logged = [runner.cycle() for _ in range(30)]
    writer.close()
    cycles = load_cycles(read_run(path, with_particles=True))
    assert len(cycles) == 30
    for got, want in zip(cycles, logged):
        assert got.snapshot.t == pytest.approx(want.t)
        np.testing.assert_allclose(got.snapshot.context_belief, want.context_belief, atol=1e-9)
        assert got.snapshot.action == want.action
    np.testing.assert_allclose(cycles[5].truth.target_position, TARGET)
    np.testing.assert_allclose(cycles[5].truth.people_positions, [[1.0, 2.0, 0.0]])

    dash = Dashboard(server, None, config=config, world_map=WORLD, mode="replay", with_truth=True)
    player = ReplayPlayer(dash, cycles)
    player.seek(19)
    t_hist, _ = dash.panels.history
    assert len(t_hist) == 20 and t_hist[-1] == pytest.approx(logged[19].t)   # plots rebuilt up to the seek
    assert "cycle 20 / 30" in player.position.content
    assert player.slider.value == pytest.approx(round(logged[19].t, 1))
    assert player.step() and player.index == 20
    player.seek_time(logged[3].t + 0.01)
    assert player.index == 3 and len(dash.panels.history[0]) == 4
    player.set_speed(float("inf"))
    player.set_playing(True)
    deadline = time.monotonic() + 10
    while player.playing and time.monotonic() < deadline:
        time.sleep(0.02)
    assert player.index == 29 and not player.playing
    player.close()
    dash.close()


# --------------------------------------------------------------------------------------- demo
@pytest.fixture
def demo_app():
    from webui.demo import build_demo

    app = build_demo(scenario="occlusion", seed=2, port=0, start=False, realtime=False, method="greedy")
    yield app
    app.close()


def test_demo_draws_simulator_meshes_and_toggleable_truth(demo_app):
    app = demo_app
    snap = app.runner.cycle()
    truth = app.sim.ground_truth()
    app.dashboard.update(snap, None, truth)
    names = set(app.server.scene._handle_from_node_name)
    assert "/world/static_table" in names and "/world/movable_crate" in names and "/truth/target" in names
    scene = app.dashboard.scene
    # Dynamic meshes are drawn where the world file puts them and shifted to the truth.
    (crate, c0), = scene._movables
    np.testing.assert_allclose(np.asarray(crate.position) + c0, truth.box_centers[0], atol=1e-9)
    target, t0 = scene._truth_meshes["target"]
    np.testing.assert_allclose(np.asarray(target.position) + t0, truth.target_position, atol=1e-9)
    people = {n for n in names if n.startswith("/truth/person_")}
    assert len(people) == len(truth.people_positions) >= 1
    assert target.visible
    app.dashboard.controls.show_truth.value = False       # the "Show ground truth" checkbox
    assert not target.visible and not any(h.visible for h, _ in scene._people_meshes)
    app.dashboard.update(app.runner.cycle(), None, app.sim.ground_truth())
    assert not target.visible                              # stays hidden while unticked
    app.dashboard.controls.show_truth.value = True
    assert target.visible


def test_demo_run_controls_pause_speed_and_switch_world(demo_app):
    app = demo_app
    c = app.dashboard.controls
    app.runner.cycle()
    c.speed.value = "5x"
    assert app.sim.speed == 5.0
    c.pause.value = True
    assert app.runner.paused
    c.pause.value = False
    assert not app.runner.paused
    app.runner.paused = True                               # (not via the box: no log entry)
    app.runner.start()
    time.sleep(0.1)
    cycles = app.runner.cycles
    c.step_button.value = True                             # Single step: pauses, runs exactly one cycle
    assert c.pause.value and app.runner.paused
    deadline = time.monotonic() + 5
    while app.runner.cycles < cycles + 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)
    assert app.runner.cycles == cycles + 1
    app.runner.stop()
    c.pause.value = False
    name = c.place_marker((1.0, -2.0))
    old_agent, old_sim = app.agent, app.sim
    c.world_select.value = c.world_select.options[0]       # the scenario's own world
    c.scenario_select.value = "people_open_space"
    c.load_button.value = True                             # a click: new simulator + agent swapped in
    assert app.agent is not old_agent and app.sim is not old_sim and app.sim.world.name == "open_space"
    assert app.sim.speed == 5.0
    assert [o.name for o in app.agent.occluders] == [name]  # markers carried over
    names = set(app.server.scene._handle_from_node_name)
    assert not any(n.startswith("/world/static_table") for n in names)
    snap = app.runner.cycle()
    assert snap.t > 0
    kinds = [k for _, k, _ in c.operator_log]
    assert kinds == ["speed", "pause", "pause", "pause", "step", "pause", "load"]
    assert any(e.kind == "add_occluder" for e in app.dashboard.operator_log)   # the old agent's log is kept


def test_demo_command_prints_the_url_and_exits(capsys):
    from webui.demo import main

    assert main(["--port", "0", "--exit-after", "0.5", "--method", "greedy"]) == 0
    out = capsys.readouterr().out
    assert "activetrack demo: dashboard at http://127.0.0.1:" in out


def test_target_colours_are_far_from_the_particle_and_candidate_colour_maps():
    from webui._scene import TARGET_COLORS

    x = np.linspace(0.0, 1.0, 256)
    for c in TARGET_COLORS:
        c = np.array(c, float)
        assert np.linalg.norm(weight_colors(x) - c, axis=1).min() > 60, c
        assert np.linalg.norm(utility_colors(x) - c, axis=1).min() > 60, c


def test_demo_with_two_targets_draws_each_in_its_colour_and_the_operator_pins_one():
    from webui._scene import target_color
    from webui.demo import build_demo

    app = build_demo(scenario="two_targets", seed=1, port=0, start=False, realtime=False, method="greedy")
    try:
        for _ in range(5):
            snap = app.runner.cycle()
        truth = app.sim.ground_truth()
        app.dashboard.update(snap, None, truth)  # recorded (the plots' history) and rendered
        scene, names = app.dashboard.scene, set(app.server.scene._handle_from_node_name)
        assert {"/truth/target_bottle", "/truth/target_mug"} <= names
        for part in truth.targets:  # each target's mesh where its truth is
            h, c0 = scene._truth_meshes[f"target/{part.name}"]
            np.testing.assert_allclose(np.asarray(h.position) + c0, part.position_odom, atol=1e-9)
        served = app.runner.agent.served.name
        other = next(p for p in snap.targets if not p.served)
        cloud, sphere, label = scene.target_nodes[other.name]
        k = [p.name for p in snap.targets].index(other.name)
        assert cloud.visible and sphere.visible and label.text == other.name
        assert cloud.colors[0].tolist() == list(target_color(k))
        np.testing.assert_array_equal(cloud.points, other.particles)
        np.testing.assert_allclose(sphere.position, other.estimate)
        assert not scene.target_nodes[served][0].visible and scene.estimate_label.text == f"{served} (served)"
        rows = re.findall(r'data-target="(\w+)"', app.dashboard.panels.targets.content)
        assert rows == ["bottle", "mug"] and "&#9664; served" in app.dashboard.panels.targets.content
        plot = app.dashboard.panels.plot_targets  # each target's b(Visible) in its colour, the served one marked
        assert [s["label"].split(" ")[0] for s in plot.series[1:]] == ["bottle", "mug"]
        assert [s["stroke"] for s in plot.series[1:]] == ["#%02x%02x%02x" % target_color(k) for k in range(2)]
        assert [("(served)" in s["label"]) for s in plot.series[1:]] == [p.served for p in snap.targets]
        np.testing.assert_allclose([col[-1] for col in plot.data[1:]], [p.context_belief[0] for p in snap.targets])
        assert plot.data[0][-1] == 0.0  # the cycle rendered last, at the right edge
        serve = app.dashboard.controls.serve
        assert serve.visible and tuple(serve.options) == ("Auto", "bottle", "mug")
        serve.value = other.name  # the operator pins the other target
        app.runner.cycle()
        assert app.runner.agent.pinned == other.name and app.runner.agent.served.name == other.name
        serve.value = "Auto"
        app.runner.cycle()
        assert app.runner.agent.pinned is None
        c = app.dashboard.controls  # the Targets folder: add, prioritise, remove; a bad name is refused, not raised
        client = FakeClient()

        def click(button):
            for cb in list(button._impl.update_cb):
                cb(GuiEvent(client, None, button))

        c.target_name.value = "keys"
        click(c.add_target_button)
        app.runner.cycle()
        c.target_priority.value = 3.0
        click(c.priority_button)
        app.runner.cycle()
        assert list(app.runner.agent.targets) == ["bottle", "mug", "keys"] and app.runner.agent.priority("keys") == 3.0
        click(c.add_target_button)  # keys again: refused in a notification
        assert client.notifications and "add target refused" in client.notifications[-1][0]
        c.target_name.value = "mug"
        click(c.remove_target_button)
        snap = app.runner.cycle()
        app.dashboard.update(snap, None, app.sim.ground_truth())
        assert list(app.runner.agent.targets) == ["bottle", "keys"] and tuple(serve.options) == ("Auto", "bottle", "keys")
        assert "mug" not in app.dashboard.scene.target_nodes
        plot = app.dashboard.panels.plot_targets  # the plot made anew for the targets now tracked
        assert [s["label"].split(" ")[0] for s in plot.series[1:]] == ["bottle", "keys"] and len(plot.data) == 3
    finally:
        app.close()
