"""End-to-end tests of the dashboard in a real headless Chromium (Debian ``chromium`` + pip playwright).

The whole demo runs in-process (simulator, agent, runner, dashboard on a free port); the browser
loads the page, sees the scene nodes, clicks Stop, chooses ActiveMove, has a bad marker refused
with a notification, and an action from a second browser shows in the first; recolouring the point
clouds links no shader program (which would hold up a Stop click); at 1600x900 what an
operator needs (Stop, Override, the action, the context bars) is on screen without scrolling. A
screenshot at 1600x900 taken during the scenario's occlusion is saved as a test artifact (``$ACTIVETRACK_ARTIFACTS`` or
pytest's tmp dir); with ``ACTIVETRACK_SCREENSHOT=docs/dashboard.png`` it is written there too
(this is how the README's picture is made)::

    ACTIVETRACK_SCREENSHOT=docs/dashboard.png python -m pytest tests/test_browser.py -k connects
"""

from __future__ import annotations

import os
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

from playwright.sync_api import TimeoutError as PlaywrightTimeoutError  # noqa: E402
from playwright.sync_api import sync_playwright  # noqa: E402

from tracker.types import Action, Command, Context  # noqa: E402
from webui._panels import PanelOptions  # noqa: E402
from webui.dashboard import DashboardOptions  # noqa: E402
from webui.demo import DEMO_SLOT_S, build_demo  # noqa: E402

CHROMIUM = os.environ.get("ACTIVETRACK_CHROMIUM", "/usr/bin/chromium")
LAUNCH_ARGS = [
    "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader-webgl", "--enable-unsafe-swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


def wait_until(predicate, timeout: float = 20.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="module")
def demo():
    if not Path(CHROMIUM).exists() and shutil.which("chromium") is None:
        raise RuntimeError(f"chromium not found at {CHROMIUM}: install it with `apt-get install -y chromium`")
    # Gentle display rates: the browser renders WebGL in software on a shared 2-core machine.
    options = DashboardOptions(max_update_hz=5.0, panels=PanelOptions(image_period_s=0.5, plot_period_s=1.0))
    # No tour while the tests run (each would see a new agent at a switch); the screenshot turns it on.
    app = build_demo(seed=0, port=0, options=options, slot_s=0.0)   # the tour, starting with occlusion
    yield app
    app.close()


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=LAUNCH_ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(demo, browser):
    p = open_page(browser, demo.url)
    yield p
    p.close()


def open_page(browser, url: str, *, width: int = 900, height: int = 650):
    # Software WebGL on a small machine: keep pages small except the one for the screenshot.
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(url)
    page.wait_for_function("!document.body.innerText.includes('Connecting')", timeout=60_000, polling=100)
    return page


def wait_node(page, name: str) -> None:
    page.wait_for_function(f"window.__viserMutable && window.__viserMutable.nodeRefFromName[{name!r}] !== undefined",
                           timeout=60_000, polling=100)


def choose_override(page, label: str, attempts: int = 6) -> None:
    """Open the Override dropdown and pick ``label``. A click can land while the server is
    resetting the dropdown (a refused choice) and leave the menu closed, so reopen until it shows."""
    option = page.get_by_role("option", name=label, exact=True)
    for _ in range(attempts):
        page.get_by_label("Override").click(force=True, no_wait_after=True)
        try:
            option.wait_for(state="visible", timeout=10_000)
        except PlaywrightTimeoutError:
            page.keyboard.press("Escape")
            continue
        option.click(force=True, no_wait_after=True)
        return
    raise AssertionError(f"the Override dropdown never showed {label!r}")


def artifacts_dir(tmp_path_factory) -> Path:
    env = os.environ.get("ACTIVETRACK_ARTIFACTS")
    d = Path(env) if env else tmp_path_factory.mktemp("artifacts")
    d.mkdir(parents=True, exist_ok=True)
    return d


def test_page_connects_and_shows_particles_and_frustums(demo, page, tmp_path_factory):
    for name in ("/belief/particles", "/camera/fov", "/plan/q_star", "/robot", "/belief/estimate"):
        wait_node(page, name)
    # The particle cloud arrived with all its points (largest position buffer under the node).
    n_points = page.wait_for_function(
        """() => { let best = 0; const root = window.__viserMutable.nodeRefFromName['/belief/particles'];
                   root.traverse(o => { const p = o.geometry && o.geometry.attributes && o.geometry.attributes.position;
                                        if (p) best = Math.max(best, p.count); });
                   return best >= 2 ? best : 0; }""", timeout=30_000, polling=100).json_value()
    assert n_points == demo.agent.config.particles.num_particles
    assert "Context belief" in page.inner_text("body")
    # Run at max speed until the scenario's box hides the target and the belief says Occluded, and pause
    # right there (from a runner listener, so the moment is not missed), then take the picture.
    occluded = threading.Event()

    def pause_at_occlusion(snap, frame) -> None:
        if not occluded.is_set() and snap is demo.agent.last_snapshot \
                and int(np.argmax(snap.context_belief)) == Context.OCCLUDED \
                and demo.sim.ground_truth().target_status == "occluded":
            demo.simulation.set_paused(True)
            occluded.set()

    demo.simulation.set_speed(float("inf"))
    demo.simulation.slot_s = DEMO_SLOT_S   # the demo's tour, so that the picture shows its next-event clock
    demo.simulation.reset()   # from the start: the scenario's box slides in after ~5 s of tracking
    demo.runner.add_listener(pause_at_occlusion)
    assert occluded.wait(120), "the occlusion scenario never reached an occlusion"
    demo.simulation.set_speed(1.0)
    try:
        page.set_viewport_size({"width": 1600, "height": 900})
        hide = page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
        frame = demo.agent.last_snapshot.t
        page.wait_for_function("document.body.innerText.includes('t = %.1f s')" % frame,
                               timeout=60_000, polling=100)
        time.sleep(1.0)
        shot = artifacts_dir(tmp_path_factory) / "dashboard_occlusion.png"
        page.screenshot(path=str(shot))
        hide.evaluate("e => e.remove()")
        page.set_viewport_size({"width": 900, "height": 650})
    finally:
        demo.simulation.slot_s = 0.0
        demo.simulation.set_paused(False)
    assert shot.stat().st_size > 10_000
    target = os.environ.get("ACTIVETRACK_SCREENSHOT")
    if target:
        Path(target).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, target)


def test_operator_state_is_on_screen_at_1600x900_without_scrolling(demo, browser):
    """Stop, Override, the action, the context bars (with the re-location models) and the legend are in view
    of a 1600x900 window as it opens; the camera, plots and metrics are in folders below."""
    big = open_page(browser, demo.url, width=1600, height=900)
    try:
        wait_node(big, "/robot")
        big.wait_for_function("document.body.innerText.includes('Re-locates the target')", timeout=60_000, polling=100)
        # The panels' HTML is replaced at every update: measure it in one go, in the page.
        boxes = big.evaluate("""sels => Object.fromEntries(sels.map(s => {
            const e = document.querySelector(s); if (!e) return [s, null];
            const r = e.getBoundingClientRect(); return [s, {x: r.x, y: r.y, width: r.width, height: r.height}]; }))""",
                             [".action-panel", ".context-belief", ".relocation", ".theta"])
        boxes.update({
            "STOP": big.get_by_role("button", name="STOP", exact=True).bounding_box(),
            "Override": big.get_by_label("Override").bounding_box(),
            "next event": big.get_by_text("Next event", exact=False).first.bounding_box(),
        })
        for what, box in boxes.items():
            assert box is not None and box["height"] > 0, what
            assert 0 <= box["y"] and box["y"] + box["height"] <= 900 and box["x"] + box["width"] <= 1600, (what, box)
        assert big.evaluate("window.scrollY") == 0
        body = big.inner_text("body")
        for folder in ("3D view legend", "Camera", "Plots (last minute)", "Metrics", "Teleop (hold to move)"):
            assert folder in body, folder
        for item in ("candidate views", "particles", "estimate", "taker", "true target"):
            assert item in body, item
    finally:
        big.close()


def test_active_move_override_changes_the_agents_action(demo, page):
    choose_override(page, "ActiveMove")
    wait_until(lambda: (s := demo.agent.last_snapshot).override == "active_move" and s.action == Action.ACTIVE_MOVE,
               60, "the agent to run ActiveMove")
    page.wait_for_function("document.body.innerText.includes('OVERRIDE: ACTIVE_MOVE')", timeout=60_000, polling=100)
    choose_override(page, "Auto")
    wait_until(lambda: demo.agent.last_snapshot.override == "auto", 60, "override auto")
    page.wait_for_function("!document.body.innerText.includes('OVERRIDE: ACTIVE_MOVE')", timeout=60_000, polling=100)
    kinds = [(e.kind, e.detail) for e in demo.agent.operator_log]
    assert ("override", "active_move") in kinds and ("override", "auto") in kinds


def test_stop_button_zeroes_the_command_and_resume_releases(demo, page):
    sent: list[Command] = []
    robot = demo.runner.robot
    original = robot.command

    def spy(command: Command) -> None:
        sent.append(command)
        original(command)

    robot.command = spy  # type: ignore[method-assign]
    try:
        page.get_by_role("button", name="STOP", exact=True).click(force=True, no_wait_after=True)
        wait_until(lambda: demo.agent.last_snapshot.stopped, 60, "the latched stop")
        n = len(sent)
        wait_until(lambda: len(sent) >= n + 5, 60, "five more cycles")
        assert all(c.is_base_zero for c in sent[n:])
        assert np.allclose(robot.robot.v_goal, 0.0)   # the simulated base was told to stand still
        page.wait_for_function("document.body.innerText.includes('STOPPED')", timeout=60_000, polling=100)
        page.get_by_role("button", name="Resume", exact=True).click(force=True, no_wait_after=True)
        wait_until(lambda: not demo.agent.last_snapshot.stopped, 60, "resume")
    finally:
        robot.command = original  # type: ignore[method-assign]
    assert [e.kind for e in demo.agent.operator_log].count("stop") >= 1


def test_marker_outside_the_world_is_refused_with_a_notification(demo, page):
    x1 = demo.agent.world.bounds[1]
    x_field = page.get_by_label("Position (x, y)")      # the vector's first (x) field
    x_field.fill(str(x1 + 10.0))
    x_field.press("Enter")
    wait_until(lambda: demo.dashboard.controls.marker_xy.value[0] == x1 + 10.0, 60, "the position field")
    page.get_by_role("button", name="Place marker", exact=True).click(force=True, no_wait_after=True)
    page.wait_for_function("document.body.innerText.includes('outside the world')", timeout=60_000, polling=100)
    assert demo.agent.occluders == ()
    assert demo.runner.last_error is None and demo.runner._thread.is_alive()


def test_an_action_in_a_second_browser_shows_in_the_first(demo, browser, page):
    # Last test: the new page is in front (a background page renders no frames, so it is only read).
    other = open_page(browser, demo.url, width=640, height=480)
    wait_node(other, "/robot")
    other.get_by_role("button", name="STOP", exact=True).click(force=True, no_wait_after=True)
    wait_until(lambda: demo.agent.last_snapshot.stopped, 60, "the latched stop")
    for p in (other, page):
        p.wait_for_function("document.body.innerText.includes('STOPPED')", timeout=60_000, polling=100)
    other.get_by_role("button", name="Resume", exact=True).click(force=True, no_wait_after=True)
    wait_until(lambda: not demo.agent.last_snapshot.stopped, 60, "resume")
    page.wait_for_function("!document.body.innerText.includes('STOPPED')", timeout=60_000, polling=100)
    other.close()


def test_closing_and_reopening_the_browser_keeps_the_state(demo, browser):
    from tracker.types import SphereOccluder

    name = demo.agent.add_occluder(SphereOccluder(center=(2.0, 1.5, 0.8), radius=0.2, name="reopen_marker"))
    demo.agent.set_override("track")
    wait_until(lambda: demo.agent.last_snapshot.override == "track", 60, "override track")
    first = open_page(browser, demo.url, width=640, height=480)
    wait_node(first, "/markers/" + name)
    first.close()                                   # the operator closes the browser ...
    cycles = demo.runner.cycles
    wait_until(lambda: demo.runner.cycles >= cycles + 5, 60, "cycles while no browser is open")
    again = open_page(browser, demo.url, width=640, height=480)   # ... and opens it again
    try:
        wait_node(again, "/markers/" + name)        # the marker is still drawn
        again.wait_for_function("document.body.innerText.includes('OVERRIDE: TRACK')", timeout=60_000, polling=100)
        assert [o.name for o in demo.agent.occluders] == [name]
        assert demo.runner._thread.is_alive() and demo.runner.last_error is None
    finally:
        again.close()
        demo.agent.set_override("auto")
        demo.agent.remove_occluder(name)


COUNT_PROGRAM_LINKS = """
    window.__links = 0;   // programs linked, and of those the point clouds' (viser's point-cloud shader)
    window.__cloudLinks = 0;
    for (const C of [WebGLRenderingContext, WebGL2RenderingContext]) {
        const link = C.prototype.linkProgram;
        C.prototype.linkProgram = function (program) {
            window.__links++;
            const shaders = this.getAttachedShaders(program) || [];
            if (shaders.some((sh) => (this.getShaderSource(sh) || '').includes('point_ball_norm'))) window.__cloudLinks++;
            return link.call(this, program);
        };
    }
"""


def test_point_clouds_recoloured_every_cycle_compile_no_shader_program(demo, browser):
    """The particles and candidates get new colours every cycle, and the browser builds each cloud's
    material anew; the page must link no shader program meanwhile (each link makes the page wait
    for the GPU, 100-300 ms with software WebGL, and a Stop click waits with it). Without the
    scene's program keepers, three.js frees the point-cloud program with the old material and
    links it again. Here the particles are also recoloured from the test, 24 times, so that the
    churn does not depend on what the simulation is doing."""
    p = browser.new_page(viewport={"width": 900, "height": 650})
    rng = np.random.default_rng(0)
    try:
        p.add_init_script(COUNT_PROGRAM_LINKS)
        p.goto(demo.url)
        p.wait_for_function("!document.body.innerText.includes('Connecting')", timeout=60_000, polling=100)
        wait_node(p, "/belief/particles")
        time.sleep(3.0)  # the first frames compile what the scene needs once
        links0 = p.evaluate("[window.__links, window.__cloudLinks]")
        cloud = demo.dashboard.scene.particles
        for _ in range(24):
            cloud.colors = rng.integers(0, 256, (len(cloud.points), 3), dtype=np.uint8)
            time.sleep(0.25)
        time.sleep(1.0)
        links1 = p.evaluate("[window.__links, window.__cloudLinks]")
    finally:
        p.close()
    assert links0[1] > 0  # the counter sees the point clouds' programs
    assert links1[1] - links0[1] == 0, f"point-cloud programs linked again: {links1[1] - links0[1]} (all: {links1[0] - links0[0]})"
