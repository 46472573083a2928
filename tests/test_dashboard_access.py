"""Dashboard access control (issue 8 item 4): operator token, read-only viewers, STOP for everyone.

In-process: real agent and runner, viser servers on port 0, and browser doubles. A browser's action
is simulated the way viser delivers it: the shared value changes, then every update callback runs
with a ``GuiEvent`` whose ``client`` is the acting browser.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import pytest
import viser
from viser._gui_handles import GuiEvent

from test_dashboard import WORLD, Event, ScriptedRobot
from tracker.agent import TrackerAgent
from tracker.config import TrackerConfig
from tracker.runner import AgentRunner
from tracker.types import Command
from webui._controls import READ_ONLY
from webui.dashboard import Dashboard, bind_error, is_loopback

TOKEN = "s3cret-token"


class Browser:
    """A connected browser: an id, its notifications, and its own (client-specific) GUI."""

    _next = 100
    connected: dict[int, "Browser"] = {}
    """The doubles connected now, by id: the ``server`` fixture's ``get_clients`` lists them."""

    def __init__(self, server: viser.ViserServer | None = None) -> None:
        Browser._next += 1
        self.client_id = Browser._next
        Browser.connected[self.client_id] = self
        self.notifications: list[tuple[str, str]] = []
        self._server = server
        self.fields: dict[str, object] = {}

    def add_notification(self, title: str, body: str, **_: object) -> None:
        self.notifications.append((title, body))

    @property
    def gui(self) -> "Browser":
        return self

    def add_text(self, label: str, initial_value: str, **kw: object):  # client.gui.add_text
        handle = self._server.gui.add_text(label, initial_value, **kw)
        self.fields[label] = handle
        return handle

    def add_markdown(self, content: str, **kw: object):  # client.gui.add_markdown
        handle = self._server.gui.add_markdown(content, **kw)
        self.fields["access"] = handle
        return handle

    @property
    def read_only_notes(self) -> int:
        return sum(READ_ONLY in title for title, _ in self.notifications)


@dataclass
class TransformEvent:
    client: object
    client_id: object
    target: object
    phase: str = "end"


def browser_sets(handle, value, client) -> None:
    """What viser does when a browser changes a shared input: new value, then the callbacks."""
    if not handle._impl.is_button:
        handle._impl.value = type(handle._impl.value)(value)
    for cb in list(handle._impl.update_cb):
        cb(GuiEvent(client, getattr(client, "client_id", None), handle))


def browser_clicks(button, client) -> None:
    browser_sets(button, True, client)


@pytest.fixture
def server():
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    real = srv.get_clients
    srv.get_clients = lambda: {**real(), **Browser.connected}  # the doubles count as connected browsers
    yield srv
    Browser.connected.clear()
    srv.stop()


def make_rig(server, token):
    config = TrackerConfig()
    robot = ScriptedRobot(config)
    agent = TrackerAgent(config, world=WORLD, seed=0, method="greedy")
    runner = AgentRunner(robot, agent)
    dash = Dashboard(server, runner, config=config, world_map=WORLD, mode="ros", operator_token=token)
    return dash, runner, robot


@pytest.fixture
def locked(server):
    dash, runner, robot = make_rig(server, TOKEN)
    yield dash, runner, robot
    dash.close()


def hold(controls, label, client, ticks=2):
    (cb,) = controls.teleop_buttons[label]._button_impl.hold_cbs_from_freq[controls._opt.hold_hz]
    for _ in range(ticks):
        cb(GuiEvent(client, client.client_id, controls.teleop_buttons[label]))


# ------------------------------------------------------------------------------ bind check
def test_loopback_addresses_and_the_bind_check():
    for host in ("127.0.0.1", "127.1.2.3", "localhost", "::1", "[::1]"):
        assert is_loopback(host), host
        assert bind_error(host, None, False) is None
    for host in ("0.0.0.0", "192.168.1.20", "::", "", "robot.local", "128.0.0.1"):
        assert not is_loopback(host), host
        msg = bind_error(host, None, False)
        assert msg is not None and "--token" in msg and "--insecure" in msg
        assert bind_error(host, "t", False) is None and bind_error(host, None, True) is None
    assert bind_error("0.0.0.0", "", False) is not None   # an empty token is no token


# --------------------------------------------------------------------------- viewer: read-only
def test_unauthorized_viewer_changes_nothing_and_is_told(locked):
    dash, runner, robot = locked
    c, agent = dash.controls, runner.agent
    runner.cycle()
    viewer = Browser()
    log0 = list(agent.operator_log)

    browser_sets(c.override, "ActiveMove", viewer)
    assert c.override.value == "Auto"                     # the shared dropdown is set back for everyone
    hold(c, "Turn left", viewer)
    assert not c.teleop_active
    c.marker_shape.value = "sphere"
    browser_clicks(c.place_button, viewer)
    c._on_scene_click(Event(client=viewer, ray_origin=(1.0, 2.0, 3.0), ray_direction=(0.0, 0.0, -1.0)))
    browser_sets(c.marker_shape, "box", viewer)
    assert c.marker_shape.value == "sphere"
    browser_clicks(c.resume_button, viewer)
    browser_clicks(c.teleop_release, viewer)

    for _ in range(2):
        snap = runner.cycle()
    assert agent.override == "auto" and snap.override == "auto"
    assert snap.command.wz == 0.0 and snap.command.vx > 0      # the tracker's own command, not the turn
    assert agent.occluders == () and snap.occluders == ()
    assert list(agent.operator_log) == log0               # nothing reached the agent
    # One read-only notification per refused action: override, teleop, place, click, shape, resume, release.
    assert viewer.read_only_notes == 7
    assert all(n[0].endswith(READ_ONLY) for n in viewer.notifications)


def test_stop_works_for_everyone_resume_needs_the_token(locked):
    dash, runner, robot = locked
    c, agent = dash.controls, runner.agent
    runner.cycle()
    viewer = Browser()
    n = len(robot.commands)
    browser_clicks(c.stop_button, viewer)
    assert robot.commands[n:] == [Command.stop()]        # zero command at once
    assert runner.cycle().stopped
    assert viewer.notifications == []
    browser_clicks(c.resume_button, viewer)
    assert runner.cycle().stopped                          # a viewer cannot resume
    assert viewer.read_only_notes == 1
    assert c.enter_token(viewer, TOKEN)
    browser_clicks(c.resume_button, viewer)
    assert not runner.cycle().stopped
    kinds = [e.kind for e in agent.operator_log]
    assert kinds.count("stop") == 1 and kinds.count("resume") == 1


def test_a_browser_that_left_while_its_fields_were_built_leaves_nothing_behind(locked, server):
    dash, _, _ = locked
    c = dash.controls
    stays, gone = Browser(server), Browser(server)
    del Browser.connected[gone.client_id]
    c._forget_client(gone)                    # viser ran its disconnect callback first ...
    for b in (stays, gone):
        c._add_token_field(b)                 # ... then its connect callback finished
    assert set(c._access_lines) == {stays.client_id}


def test_the_right_token_authorizes_that_browser_only(locked, server):
    dash, runner, robot = locked
    c, agent = dash.controls, runner.agent
    runner.cycle()
    operator, wrong, viewer = Browser(server), Browser(server), Browser(server)
    for b in (operator, wrong, viewer):
        c._add_token_field(b)                               # what on_client_connect does for each browser
    wrong.fields["Operator token"].value = "s3cret-tokeN"   # typed into its own field
    operator.fields["Operator token"].value = TOKEN
    assert not c.is_authorized(wrong) and c.is_authorized(operator) and not c.is_authorized(viewer)
    assert "Read-only" in wrong.fields["access"].content and "Operator" in operator.fields["access"].content
    assert operator.notifications == [("operator", "controls unlocked for this browser")]

    browser_sets(c.override, "Search", wrong)
    assert c.override.value == "Auto"
    browser_sets(c.override, "Search", operator)
    hold(c, "Turn left", operator)
    name = c.place_marker((2.5, 1.0), client=operator)
    assert name is not None
    snap = runner.cycle()
    assert agent.override == "search" and snap.override == "search"
    assert snap.command.wz > 0 and c.teleop_active
    assert [o.name for o in agent.occluders] == [name]
    # A viewer cannot drag the operator's marker: the gizmo goes back to the agent's position.
    gizmo = c.markers[name][0]
    gizmo.position = (3.0, -1.0, 0.5)
    c._on_drag(name)(Event(client=viewer, target=gizmo))
    assert agent.occluders[0].center == (2.5, 1.0, 0.6)
    assert tuple(gizmo.position) == pytest.approx((2.5, 1.0, 0.6))
    gizmo.position = (3.0, -1.0, 0.5)                      # a drag whose browser viser can no longer resolve
    c._on_drag(name)(TransformEvent(client=None, client_id=viewer.client_id, target=gizmo))
    assert agent.occluders[0].center == (2.5, 1.0, 0.6) and tuple(gizmo.position) == pytest.approx((2.5, 1.0, 0.6))
    c._on_drag(name)(Event(client=operator, target=gizmo))
    assert agent.occluders[0].center == (2.5, 1.0, 0.6)   # unchanged: the gizmo was set back
    gizmo.position = (3.0, -1.0, 0.5)
    c._on_drag(name)(Event(client=operator, target=gizmo))
    assert agent.occluders[0].center == (3.0, -1.0, 0.5)
    browser_clicks(c.delete_button, viewer)
    assert len(agent.occluders) == 1
    c.delete_marker(name, client=operator)
    assert agent.occluders == ()
    assert operator.read_only_notes == 0 and wrong.read_only_notes == 1 and viewer.read_only_notes == 2
    # A wrong token later locks the browser again.
    operator.fields["Operator token"].value = "guess"
    assert not c.is_authorized(operator) and "Read-only" in operator.fields["access"].content
    browser_sets(c.override, "Track", operator)
    runner.cycle()
    assert agent.override == "search"


def test_held_teleop_by_a_viewer_notifies_once_not_every_tick(locked):
    dash, runner, robot = locked
    viewer = Browser()
    hold(dash.controls, "Forward", viewer, ticks=10)
    assert viewer.read_only_notes == 1 and not dash.controls.teleop_active


# ----------------------------------------------------------------------------- no token: as before
def test_without_a_token_every_browser_operates(server):
    dash, runner, robot = make_rig(server, None)
    try:
        c, agent = dash.controls, runner.agent
        runner.cycle()
        anyone = Browser()
        assert not c.protected and c.is_authorized(anyone)
        browser_sets(c.override, "ActiveMove", anyone)
        hold(c, "Turn left", anyone)
        name = c.place_marker((2.5, 1.0), client=anyone)
        snap = runner.cycle()
        assert agent.override == "active_move" and snap.command.wz > 0 and snap.command.vx == 0.0
        assert [o.name for o in agent.occluders] == [name]
        browser_clicks(c.stop_button, anyone)
        assert runner.cycle().stopped
        browser_clicks(c.resume_button, anyone)
        assert not runner.cycle().stopped
        assert anyone.notifications == []
    finally:
        dash.close()


# ------------------------------------------------------------------------------------- demo
def test_demo_simulation_controls_need_the_token():
    from webui.demo import build_demo

    with pytest.raises(ValueError, match="--insecure"):
        build_demo(host="0.0.0.0", port=0, start=False, realtime=False, method="greedy")
    app = build_demo(host="0.0.0.0", port=0, start=False, realtime=False, method="greedy", operator_token=TOKEN)
    try:
        c = app.dashboard.controls
        viewer = Browser()
        speed0, agent0 = app.sim.speed, app.agent
        app.runner.cycle()
        c.speed._impl.value = "5x"
        browser_clicks(c.speed, viewer)
        browser_sets(c.pause, True, viewer)
        browser_clicks(c.load_button, viewer)
        browser_clicks(c.step_button, viewer)
        assert app.sim.speed == speed0 and not app.runner.paused and not c.pause.value
        assert app.agent is agent0 and c.operator_log == []
        assert viewer.read_only_notes == 4
        c.enter_token(viewer, TOKEN)
        browser_clicks(c.speed, viewer)
        browser_sets(c.pause, True, viewer)
        assert app.sim.speed == 5.0 and app.runner.paused
        assert [k for _, k, _ in c.operator_log] == ["speed", "pause"]
    finally:
        app.close()


def test_demo_command_refuses_a_public_bind_without_token(capsys, monkeypatch):
    from webui.demo import main

    monkeypatch.delenv("ACTIVETRACK_TOKEN", raising=False)
    t0 = time.monotonic()
    assert main(["--host", "0.0.0.0", "--port", "0", "--exit-after", "0", "--method", "greedy"]) == 2
    err = capsys.readouterr().err
    assert "--token" in err and "--insecure" in err and "0.0.0.0" in err
    assert main(["--host", "0.0.0.0", "--port", "0", "--exit-after", "0", "--method", "greedy", "--insecure"]) == 0
    assert "dashboard at http://0.0.0.0:" in capsys.readouterr().out
    monkeypatch.setenv("ACTIVETRACK_TOKEN", TOKEN)             # the token from the environment
    assert main(["--host", "0.0.0.0", "--port", "0", "--exit-after", "0", "--method", "greedy"]) == 0
    assert time.monotonic() - t0 < 30


def test_run_command_refuses_a_public_bind_before_touching_the_robot(capsys, monkeypatch):
    from webui.run_ros import build_parser, main

    monkeypatch.delenv("ACTIVETRACK_TOKEN", raising=False)
    assert main(["--ros", "--host", "192.168.1.20", "--duration", "0"]) == 2
    err = capsys.readouterr().err
    assert "--token" in err and "--insecure" in err and "192.168.1.20" in err
    args = build_parser().parse_args(["--ros", "--host", "0.0.0.0", "--token", "t"])
    assert args.token == "t" and not args.insecure
    monkeypatch.setenv("ACTIVETRACK_TOKEN", TOKEN)
    assert build_parser().parse_args(["--ros"]).token == TOKEN


# ------------------------------------------------------------------------- a real browser
@pytest.mark.browser
def test_a_real_browser_is_read_only_until_it_types_the_token():
    from playwright.sync_api import sync_playwright

    from test_browser import CHROMIUM, LAUNCH_ARGS, choose_override, open_page, wait_until
    from webui.demo import build_demo

    app = build_demo(port=0, start=False, realtime=False, method="greedy", operator_token=TOKEN)
    try:
        app.runner.cycle()
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, args=LAUNCH_ARGS, headless=True)
            try:
                page = open_page(b, app.url)
                page.wait_for_function("document.body.innerText.includes('Read-only')", timeout=60_000, polling=100)
                choose_override(page, "ActiveMove")
                page.wait_for_function("document.body.innerText.includes('read-only: enter the operator token')",
                                       timeout=60_000, polling=100)
                wait_until(lambda: app.dashboard.controls.override.value == "Auto", 30, "the dropdown set back")
                app.runner.cycle()
                assert app.agent.override == "auto"
                # (viser 1.1.1's text input is not tied to its <label>: take the input of the label's row)
                field = page.locator("xpath=//label[text()='Operator token']/ancestor::p/parent::div"
                                     "/following-sibling::*//input").first
                field.fill(TOKEN)
                field.press("Enter")
                page.wait_for_function("document.body.innerText.includes('controls unlocked')",
                                       timeout=60_000, polling=100)
                choose_override(page, "ActiveMove")
                wait_until(lambda: app.dashboard.controls.override.value == "ActiveMove", 30, "the operator's choice")
                app.runner.cycle()
                assert app.agent.override == "active_move"
            finally:
                b.close()
    finally:
        app.close()
