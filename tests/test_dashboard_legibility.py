"""The dashboard read by someone who has never seen it (issue #15 item 3; #13 item 4).

In-process, on the viser handles: the 3D view's legend and labels, the plot legends' values, one
palette for the contexts in the dashboard and the report's figures, an open loss shown as open,
the planner's re-location models beside the context bars, the run log's camera preview and the
demo's tour with its next-event clock. The layout at 1600x900 is checked in a real browser
(``tests/test_browser.py``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import viser  # noqa: E402

from hsr_bridge.palette import CONTEXT_COLORS, CONTEXT_NAMES, hex_to_rgb
from tracker.config import TrackerConfig
from tracker.snapshot import Snapshot
from tracker.types import Action, CameraIntrinsics, Command, Detection, Frame, RobotConfiguration, WorldMap
from webui._panels import relocation_html
from webui._scene import LEGEND_ITEMS, SCENE_COLORS, legend_html
from webui.dashboard import Dashboard

WORLD = WorldMap(bounds=(-5.0, 5.0, -5.0, 5.0))
INTR = CameraIntrinsics.from_fov(160, 120)


@pytest.fixture
def server():
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def make_snapshot(**kw) -> Snapshot:
    base = dict(t=1.0, q=RobotConfiguration(), particles=np.zeros((4, 3), np.float32), weights=np.full(4, 0.25),
                estimate=np.array([2.0, 0.0, 0.8]), context_belief=np.array([0.7, 0.1, 0.15, 0.05]),
                theta=np.array([1.0, 0, 0, 0]), action=Action.TRACK, action_status="running", override="auto",
                q_star=None, candidates=np.zeros((0, 5)), candidate_utility=np.zeros(0), command=Command())
    base.update(kw)
    return Snapshot(**base)


class Truth:
    target_position = np.array([2.5, 0.5, 0.8])
    target_position_odom = np.array([2.5, 0.5, 0.8])
    target_visible = True
    people_positions = np.array([[1.0, 2.0, 0.0]])


def _css(key: str) -> str:
    return "rgb({},{},{})".format(*SCENE_COLORS[key])


# ---------------------------------------------------------------------------------- 3D view
def test_the_legend_lists_every_kind_of_node_in_its_scene_colour():
    text = legend_html(with_truth=True)
    names = [name for _, name, _, _ in LEGEND_ITEMS]
    for name in ("robot", "camera view", "next view q*", "candidate views", "particles", "estimate", "taker",
                 "detections", "occluders", "true target", "people"):
        assert f"<b>{name}</b>" in text and name in names, name
    for key in ("robot", "fov", "q_star", "estimate", "taker", "occluder", "true_target"):
        assert f'data-item="{key}"' in text and _css(key) in text, key
    # Without ground truth (a robot, a replay without truth) the truth rows are left out.
    plain = legend_html(with_truth=False)
    assert "<b>true target</b>" not in plain and "<b>people</b>" not in plain and "<b>taker</b>" in plain


def test_estimate_truth_robot_and_taker_are_distinct_and_labelled(server):
    dash = Dashboard(server, None, config=TrackerConfig(), world_map=WORLD, mode="replay", with_truth=True)
    assert "<b>true target</b>" in dash.legend.content
    snap = make_snapshot(taker=np.array([[1.0, 2.0, 1.0]]))
    dash.update(snap, None, Truth())
    scene = dash.scene
    labels = {h.text: h for h in (scene.robot_label, scene.estimate_label, scene.taker_label, scene.truth_label)}
    assert set(labels) == {"robot", "estimate", "taker (believed)", "true target"}
    names = set(server.scene._handle_from_node_name)
    assert {"/robot/label", "/belief/estimate/label", "/belief/taker/label", "/truth/target_marker/label"} <= names
    # Each sits on what it names: the taker's disc under the believed taker, the truth's marker on the truth.
    assert scene.taker.visible and np.allclose(np.asarray(scene.taker.position)[:2], [1.0, 2.0])
    assert scene.truth_target.visible and np.allclose(scene.truth_target.position, Truth.target_position)
    assert np.allclose(scene.estimate.position, snap.estimate)
    colors = {tuple(int(c) for c in h.color) for h in (scene.estimate, scene.taker, scene.truth_target, scene.robot_body)}
    assert len(colors) == 4 and tuple(SCENE_COLORS["taker"]) in colors
    dash.update(replace(snap, taker=np.zeros((0, 3))), None, Truth())
    assert not scene.taker.visible            # nobody believed to carry the target: no disc, no label
    dash.close()


# ------------------------------------------------------------------------------------ plots
def test_plot_legends_show_the_latest_values_not_dashes(server):
    dash = Dashboard(server, None, config=TrackerConfig(), world_map=WORLD, mode="replay", with_truth=True)
    for k in range(5):
        dash.record(make_snapshot(t=0.1 * k, action=Action.SEARCH), Truth())
    snap = make_snapshot(t=0.5, action=Action.SEARCH)
    dash.update(snap, None, Truth())
    labels = [s["label"] for s in dash.panels.plot_context.series[1:]]
    assert labels == ["Visible 0.70", "Occluded 0.10", "Disappearance 0.15", "Irrecoverable 0.05"]
    assert [s["stroke"] for s in dash.panels.plot_context.series[1:]] == list(CONTEXT_COLORS)
    est, true = (s["label"] for s in dash.panels.plot_distance.series[1:])
    d = float(dash.panels.history[1][-1, 0])
    assert est == f"estimate {d:.2f} m" and true.startswith("true ") and true.endswith(" m")
    assert dash.panels.plot_action.series[1]["label"] == "action Search"
    for plot in (dash.panels.plot_context, dash.panels.plot_distance, dash.panels.plot_action):
        assert plot.legend["live"] is False and "--" not in str([s["label"] for s in plot.series])
    dash.close()


def test_the_report_figure_uses_the_dashboards_context_colours(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from hsr_bridge.evaluation import _report

    figures = []
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: figures.append(self))

    class Result:
        scenario, method, seed = "occlusion", "despot", 0
        timeline = {"t": [0.0, 0.1, 0.2], "distance": [1.0, 1.1, 1.2], "true_distance": [1.0, 1.0, 1.0],
                    "belief": [[0.7, 0.1, 0.1, 0.1]] * 3, "action": [0, 0, 1]}

    _report._plot_time_analysis([Result()], tmp_path / "t.png")
    (fig,) = figures
    lines = fig.axes[1].get_lines()
    assert [ln.get_label() for ln in lines] == list(CONTEXT_NAMES)
    assert [matplotlib.colors.to_hex(ln.get_color()) for ln in lines] == list(CONTEXT_COLORS)
    # ... and the dashboard's bars: the same four colours, in the same order.
    from webui._panels import belief_html

    bars = belief_html(np.full(4, 0.25))
    assert [bars.index(f"background:{c}") for c in CONTEXT_COLORS] == sorted(bars.index(f"background:{c}")
                                                                            for c in CONTEXT_COLORS)
    assert len({hex_to_rgb(c) for c in CONTEXT_COLORS}) == 4


# ---------------------------------------------------------------------------------- metrics
class TruthAtEstimate(Truth):
    target_position = target_position_odom = np.array([2.0, 0.0, 0.8])   # where make_snapshot's estimate is


def test_an_open_loss_shows_as_open_not_as_sr_zero(server):
    Truth = TruthAtEstimate  # noqa: N806 - a confirming detection needs the estimate near the truth
    dash = Dashboard(server, None, config=TrackerConfig(), world_map=WORLD, mode="replay", with_truth=True)
    # Seen for 3 s, then lost from t = 3.0; at t = 7.1 the loss is 4.2 s old and still open.
    for k in range(72):
        t = round(0.1 * k, 1)
        snap = make_snapshot(t=t, theta=np.array([float(t < 3.0), 0, 0, 0]))
        dash.record(snap, Truth())
    dash.render(snap, None, Truth(), force=True)
    text = dash.panels.metrics.content
    assert "loss open 4.2 s" in text and "SR 0.00" not in text and "SR -" in text
    # Re-located: three confirming cycles from t = 7.2; the loss is closed and counts.
    for k in range(72, 80):
        snap = make_snapshot(t=round(0.1 * k, 1))
        dash.record(snap, Truth())
    dash.render(snap, None, Truth(), force=True)
    text = dash.panels.metrics.content
    assert "loss open" not in text and "SR 1.00 (1/1 losses re-located)" in text and "ART 4.20 s" in text
    dash.close()


# ------------------------------------------------------------------------------ relocation
def test_relocation_models_show_beside_the_context_bars(server):
    rel = np.array([[0.62, 3.1], [np.nan, np.nan], [0.4, np.nan]])
    text = relocation_html(rel)
    cell = '<div class="reloc" data-action="{}"><b>{}</b><br>{}</div>'.format
    assert cell("Track", "Track", "p=0.62 in 3.1 s") in text and cell("Search", "Search", "—") in text
    assert cell("ActiveMove", "ActiveMove", "p=0.40") in text
    assert "p=" not in relocation_html(np.full((3, 2), np.nan))      # a method that computes none: dashes only
    dash = Dashboard(server, None, config=TrackerConfig(), world_map=WORLD, mode="replay")
    dash.update(make_snapshot(relocation=rel))
    content = dash.panels.belief.content
    assert content.index("Context belief") < content.index("p=0.62 in 3.1 s")   # in the same panel, after the bars
    dash.close()


def test_an_old_log_without_relocation_reads_as_nan():
    from hsr_bridge.runlog._reader import _snapshot_from

    record = {"cycle": 0, "t": 0.1, "wall_time": 1.0, "q": [0, 0, 0, 0, 0], "estimate": [1, 2, 3],
              "context_belief": [1, 0, 0, 0], "theta": [1, 0, 0, 0], "believed_context": 0, "target_detected": True,
              "action": 0, "action_status": "running", "override": "auto", "q_star": None,
              "command": {"vx": 0, "vy": 0, "wz": 0, "pan": None, "tilt": None}}
    old = _snapshot_from(record)
    assert old.relocation.shape == (3, 2) and np.isnan(old.relocation).all()
    new = _snapshot_from({**record, "relocation": [[0.5, 2.0], [None, None], [0.25, 4.0]]})
    np.testing.assert_array_equal(new.relocation, [[0.5, 2.0], [np.nan, np.nan], [0.25, 4.0]])


# ---------------------------------------------------------------------------- camera preview
def _frames(n: int, width: int = 320, height: int = 240):
    from tracker.types import CameraIntrinsics as Intr

    intr = Intr.from_fov(width, height)
    for k in range(n):
        t = round(0.1 * k, 1)
        rgb = np.zeros((height, width, 3), np.uint8)
        rgb[:, : width // 2] = (200, 8 * k, 40)            # left half red, right half blue; green tells the frame
        rgb[:, width // 2:] = (40, 8 * k, 200)
        snap = make_snapshot(t=t)
        yield snap, Frame(t=t, q=snap.q, intrinsics=intr, detections=(Detection("target", (10, 10, 40, 60), 0.9),),
                          rgb=rgb)


def test_the_run_log_keeps_a_small_jpeg_camera_preview_by_default(tmp_path):
    from hsr_bridge.runlog import RunLogOptions, RunLogWriter, read_run
    from webui.replay import camera_note, load_cycles, replay_notes

    path = tmp_path / "run.mcap"
    opts = RunLogOptions()
    with RunLogWriter(path) as w:
        for snap, frame in _frames(30):                    # 3 s of 10 Hz frames, 320x240
            w.write_cycle(snap, frame)
    run = read_run(path, with_images=True)
    assert not run.rgb and run.metadata["camera_preview"].startswith(f"{opts.preview_hz:g} frames/s")
    times = [r.t for r in run.preview]
    assert len(times) == math.ceil(3.0 * 10 / math.ceil(10 / opts.preview_hz)) and np.all(np.diff(times) > 0.3)
    for r in run.preview:                                 # shrunk to 160 px wide, aspect kept, and still the image
        assert r.pixels.shape == (120, opts.preview_max_width, 3) and r.pixels.dtype == np.uint8
        assert abs(int(r.pixels[60, 20, 0]) - 200) < 25 and abs(int(r.pixels[60, 140, 2]) - 200) < 25
    # JPEG-compressed: a second of preview is a few kB.
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        sizes = [len(m.data) for _, ch, m in make_reader(f).iter_messages() if ch.topic == "/activetrack/camera_preview"]
    assert len(sizes) == len(times) and max(sizes) < 8_000
    # The replay shows them at the frame's size (each held until the next) and says it is the preview.
    cycles = load_cycles(run)
    for k, c in enumerate(cycles):
        held = round(10 * max(t for t in times if t <= c.snapshot.t + 1e-6))   # the frame of the last preview
        assert c.frame.rgb.shape == (240, 320, 3)
        assert abs(float(c.frame.rgb[:, :, 1].mean()) - 8 * held) < 6, (k, held)
    assert camera_note(run).startswith("the camera shows the log's preview") and replay_notes(run) == [camera_note(run)]


def test_the_preview_can_be_turned_off_and_replay_says_no_images(tmp_path, server):
    from hsr_bridge.runlog import RunLogWriter, read_run
    from webui.replay import NO_IMAGES_NOTE, ReplayPlayer, camera_note, load_cycles

    path = tmp_path / "off.mcap"
    with RunLogWriter(path, camera_preview=False) as w:
        for snap, frame in _frames(10):
            w.write_cycle(snap, frame)
    run = read_run(path, with_images=True)
    assert not run.preview and run.metadata["camera_preview"] == "off"
    cycles = load_cycles(run)
    assert all(c.frame.rgb is None for c in cycles)
    dash = Dashboard(server, None, config=TrackerConfig(), world_map=WORLD, mode="replay")
    player = ReplayPlayer(dash, cycles, notes=[NO_IMAGES_NOTE], camera_note=camera_note(run))
    assert NO_IMAGES_NOTE in player.notes_panel.content and NO_IMAGES_NOTE in dash.panels.image_note.content
    player.close()
    dash.close()


def test_demo_log_flag_turns_the_preview_off(tmp_path, capsys):
    from hsr_bridge.runlog import read_run
    from webui.demo import main

    on, off = tmp_path / "on.mcap", tmp_path / "off.mcap"
    assert main(["--port", "0", "--exit-after", "1.5", "--method", "greedy", "--log", str(on)]) == 0
    assert main(["--port", "0", "--exit-after", "1.5", "--method", "greedy", "--log", str(off),
                 "--no-camera-preview"]) == 0
    with_preview, without = read_run(on, with_images=True), read_run(off, with_images=True)
    assert with_preview.preview and with_preview.snapshots
    assert with_preview.preview[0].pixels.shape[1] <= 160
    assert not without.preview and without.snapshots and without.metadata["camera_preview"] == "off"


# -------------------------------------------------------------------------------------- demo
def test_the_demo_tours_its_scenarios_with_a_next_event_clock(tmp_path):
    from hsr_bridge.runlog import metrics_of_run, read_run
    from webui.demo import DEMO_TOUR, build_demo

    log = tmp_path / "tour.mcap"
    app = build_demo(port=0, start=False, realtime=False, method="greedy", slot_s=1.0, log_path=str(log))
    try:
        assert app.sim.scenario.name == DEMO_TOUR[0] and app.simulation.next_scenario == DEMO_TOUR[1]
        app.runner.add_listener(app.simulation.on_cycle)     # what start() does, after the dashboard's listener
        snap = app.runner.cycle()
        app.dashboard.update(snap, None)
        clock = app.dashboard.schedule.content
        assert f"Now: {DEMO_TOUR[0]}** (1/{len(DEMO_TOUR)})" in clock and f"Next event: {DEMO_TOUR[1]} in 1 s" in clock
        app.agent.request_stop("operator stop (test)")     # a Stop must survive the switch
        first = app.agent
        while app.agent is first:
            app.runner.cycle()
        assert app.sim.scenario.name == DEMO_TOUR[1] and app.simulation.next_scenario == DEMO_TOUR[2]
        snap = app.runner.cycle()
        assert snap.stopped and app.agent.safety.stop_reason == "operator stop (test)"
        app.dashboard.update(snap, None)
        assert f"Next event: {DEMO_TOUR[2]} in 1 s" in app.dashboard.schedule.content
        while app.sim.scenario.name != DEMO_TOUR[0]:         # after the last scenario, the first again
            app.runner.cycle()
    finally:
        app.close()
    # The log's clock went on across the switches: in time order, and measurable.
    run = read_run(log)
    t = [s.t for s in run.snapshots]
    assert len(t) >= 30 and np.all(np.diff(t) > 0) and t[-1] > 2.5
    assert metrics_of_run(run).duration_s > 2.0
    assert [e.detail for e in run.operator_events if e.kind == "tour"][:2] == [
        f"next scenario: {DEMO_TOUR[1]}", f"next scenario: {DEMO_TOUR[2]}"]


def test_a_tour_of_one_repeats_it_every_slot_and_slot_zero_runs_once():
    from webui.demo import DEMO_TOUR, build_demo

    app = build_demo(scenario="out_of_fov", port=0, start=False, realtime=False, method="greedy")
    try:   # the tour starts from the scenario named, then goes round
        assert app.simulation.tour == ("out_of_fov", "occlusion", "disappearance") and set(DEMO_TOUR) == set(app.simulation.tour)
    finally:
        app.close()

    app = build_demo(scenario="occlusion", tour=("occlusion",), port=0, start=False, realtime=False, method="greedy",
                     slot_s=0.5)
    try:
        app.runner.add_listener(app.simulation.on_cycle)
        assert "Next event: occlusion again in 1 s" in app.simulation.schedule(0.0)
        first = app.sim
        while app.sim is first:
            app.runner.cycle()
        assert app.sim.scenario.name == "occlusion"
    finally:
        app.close()
    app = build_demo(scenario="occlusion", port=0, start=False, realtime=False, method="greedy", slot_s=0.0)
    try:
        assert "none (the scenario runs until Reset)" in app.simulation.schedule(100.0)
    finally:
        app.close()


def test_a_tour_that_does_not_fit_the_world_is_refused_at_start_in_one_line(capsys):
    from webui import cli

    assert cli.main(["demo", "--world", "open_space", "--port", "0", "--exit-after", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "disappearance.toml" in err and "open_space" in err and "Traceback" not in err
    assert cli.main(["demo", "--tour", "occlusion,nosuch", "--port", "0", "--exit-after", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nosuch" in err and "Traceback" not in err
