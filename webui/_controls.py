"""The dashboard's operator controls: Stop/Resume, action override, teleop, occlusion markers, targets, simulation.

Every control acts only through the agent's thread-safe operator methods (``add_occluder``,
``move_occluder``, ``remove_occluder``, ``set_override``, ``set_command_override``,
``request_stop``, ``resume``, ``reset``; with several targets ``pin_target``, ``add_target``,
``remove_target``, ``set_target_priority``), which validate at once and apply at the start of the
next cycle; the agent logs each in ``agent.operator_log``. Controls that act on the run rather
than the agent (pause, step, speed, world switch) go through a :class:`SimulationControl` and are
logged in :attr:`ControlsView.operator_log`. A refused input becomes a notification in the
browser that sent it (and an entry in :attr:`ControlsView.refusals`); it never raises out of a
callback.

Access control (``operator_token``): without a token (the default, for a dashboard bound to
127.0.0.1) every browser operates the robot. With a token, every browser sees everything but
controls nothing until it types the token into its own "Operator token" field (a per-browser
field, compared with :func:`hmac.compare_digest`); every control callback checks the acting
client, and an unauthorized client's action has no effect (a changed shared field is set back)
and gets a "read-only" notification. **STOP is always allowed for every client**: stopping is
never harmful and must never wait for a password; Resume and everything else need the token.
Callbacks raised by this process itself (``event.client is None``: a handle set from Python)
are trusted.
"""

from __future__ import annotations

import hmac
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Literal, Protocol, Sequence

import numpy as np

from tracker.snapshot import Override
from tracker.types import BoxOccluder, Command, InvalidInputError, Occluder, SphereOccluder

from ._scene import SCENE_COLORS

__all__ = ["ControlOptions", "ControlsView", "SimulationControl", "OVERRIDE_CHOICES", "ray_floor_point"]

log = logging.getLogger(__name__)

OVERRIDE_CHOICES: dict[str, Override] = {
    "Auto": "auto", "Track": "track", "Search": "search", "ActiveMove": "active_move", "Stop": "stop",
}
_OVERRIDE_LABEL = {v: k for k, v in OVERRIDE_CHOICES.items()}
SERVE_AUTO = "Auto"
"""The Serve dropdown's choice that lets the agent choose the target to serve."""
SCENARIO_WORLD = "(the scenario's world)"
SPEEDS: dict[str, float] = {"1x": 1.0, "2x": 2.0, "5x": 5.0, "max": float("inf")}
READ_ONLY = "read-only: enter the operator token"
_ACCESS_TEXT = {False: "**Read-only** (STOP works for everyone): enter the operator token to operate",
                True: "**Operator**: controls unlocked for this browser"}

MarkerShape = Literal["sphere", "box"]


@dataclass(frozen=True)
class ControlOptions:
    """Teleop rates and marker defaults (operator-side; no tracker parameter lives here)."""

    teleop_linear: float = 0.2
    """Base speed (m/s) while a drive button is held (the safety layer clamps it to the limits)."""
    teleop_angular: float = 0.5
    """Base yaw rate (rad/s) while a turn button is held."""
    teleop_head_step: float = 0.25
    """Head goal offset (rad) from the current joint angle while a head button is held."""
    hold_hz: float = 10.0
    """Rate of the browser's hold callbacks."""
    release_after_s: float = 0.35
    """Teleop is released this long after the last hold callback (the button was let go)."""
    drag_period_s: float = 0.2
    """While a marker is dragged, its new position goes to the agent at most this often (and at release)."""
    marker_radius: float = 0.3
    """Default sphere radius / half box edge (m) of a new marker."""
    marker_height: float = 0.6
    """Default centre height (m) of a new marker placed by clicking on the floor."""


class SimulationControl(Protocol):
    """What the dashboard may do to the run besides the agent (the demo implements it)."""

    worlds: Sequence[str]
    scenarios: Sequence[str]

    def set_paused(self, paused: bool) -> None: ...

    def step_once(self) -> None: ...

    def set_speed(self, speed: float) -> None: ...

    def reset(self) -> None: ...

    def load(self, world: str, scenario: str) -> None: ...

    def schedule(self, t: float) -> str:
        """Markdown for the dashboard's next-event clock at simulated time ``t`` (s)."""
        ...


def ray_floor_point(origin: Sequence[float], direction: Sequence[float]) -> np.ndarray | None:
    """Where a view ray meets the floor z = 0, or None if it points level or up."""
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    if o.shape != (3,) or d.shape != (3,) or not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
        return None
    if d[2] >= -1e-9:
        return None
    s = -o[2] / d[2]
    if s <= 0:
        return None
    return o + s * d


class ControlsView:
    """Operator controls bound to a runner's current agent.

    Args:
        server: the viser server (server-level GUI and scene: every browser sees the same controls).
        runner: the :class:`tracker.runner.AgentRunner` (its ``agent`` and ``robot`` are looked up
            at each action, so a world switch that replaces them is followed).
        sim: run controls for demo mode (pause, step, speed, reset, world/scenario switch), or None.
        on_truth_toggle: called with the "show ground truth" checkbox value (demo only).
        operator_token: with a token, only browsers that entered it operate (STOP excepted); None
            or "": every browser operates.
    """

    def __init__(self, server: Any, runner: Any, *, sim: SimulationControl | None = None,
                 on_truth_toggle: Callable[[bool], None] | None = None,
                 options: ControlOptions = ControlOptions(), operator_token: str | None = None) -> None:
        self._server = server
        self._token = operator_token.encode("utf-8") if operator_token else None
        self._authorized: set[int] = set()
        self._accepted: dict[int, Any] = {}   # id(shared input) -> last value an authorized client set
        self._reverting: set[int] = set()
        self._last_refusal: dict[tuple[int, str], float] = {}
        self._access_lines: dict[int, Any] = {}   # client key -> its own "read-only / operator" line
        self._runner = runner
        self._sim = sim
        self._opt = options
        self._lock = threading.RLock()
        self.operator_log: list[tuple[float, str, str]] = []
        self.refusals: list[str] = []
        self.markers: dict[str, tuple[Any, Any]] = {}  # name -> (transform controls, shape)
        self._marker_centers: dict[str, tuple[float, float, float]] = {}
        self._last_drag: dict[str, float] = {}
        self._syncing = False
        self._on_truth_toggle = on_truth_toggle
        self._built = False
        self._teleop_cmd: Command | None = None
        self._teleop_deadline = 0.0
        self._last_override: Override = "auto"
        self._override_echo: str | None = None
        self._serve_echo: str | None = None
        self.pause = self.step_button = self.speed = self.reset_button = None
        self.world_select = self.scenario_select = self.load_button = self.show_truth = None
        self._stop_teleop_thread = threading.Event()
        if self._token is not None:
            server.on_client_connect(self._add_token_field)
            server.on_client_disconnect(self._forget_client)
        self.build_safety()

    def build_safety(self) -> None:
        """The big Stop and Resume (called first, so they sit at the top of the panel)."""
        gui = self._server.gui
        self.stop_button = gui.add_button("STOP", color="red", icon=None, hint="Zero the robot's commands now (latched)")
        self.resume_button = gui.add_button("Resume", color="green", hint="Release the latched stop")
        self.stop_button.on_click(lambda e: self.stop(e.client))
        self.resume_button.on_click(lambda e: self._call(e.client, "resume", lambda a: a.resume()))
        self.override = gui.add_dropdown("Override", tuple(OVERRIDE_CHOICES), initial_value="Auto",
                                         hint="Auto lets the planner decide; anything else is marked OVERRIDE")
        self._guard_input(self.override, self._on_override)
        # Several targets: Auto lets the agent choose the one to serve, a name pins it (hidden with one).
        self.serve = gui.add_dropdown("Serve", (SERVE_AUTO,), initial_value=SERVE_AUTO, visible=False,
                                      hint="Auto: the agent chooses the target to serve; a name pins that target")
        self._guard_input(self.serve, self._on_serve)

    # --------------------------------------------------------------------- access control
    @property
    def protected(self) -> bool:
        """True when an operator token is required to operate."""
        return self._token is not None

    def is_authorized(self, client: Any) -> bool:
        """May ``client`` operate? (No token: everyone; this process itself, ``client=None``: always.)"""
        return self._token is None or client is None or _client_key(client) in self._authorized

    def enter_token(self, client: Any, token: str) -> bool:
        """A browser typed ``token``: the right one authorizes that client, any other revokes it.

        The field updates as the operator types, so a wrong (partial) token only shows in the
        browser's access line; the unlock itself is also notified.
        """
        if self._token is None or client is None:
            return True
        ok = hmac.compare_digest(str(token).encode("utf-8"), self._token)
        key = _client_key(client)
        was = key in self._authorized
        if ok:
            self._authorized.add(key)
            if not was:
                self._notify(client, "operator", "controls unlocked for this browser", color="green", refusal=False)
        else:
            self._authorized.discard(key)
        status = self._access_lines.get(key)
        if status is not None:
            status.content = _ACCESS_TEXT[ok]
        return ok

    def _add_token_field(self, client: Any) -> None:
        """Each browser gets its own token field and access line (client-specific GUI: nobody else sees them)."""
        key = _client_key(client)
        field = client.gui.add_text("Operator token", initial_value="", order=-2.0,
                                    hint="Viewers see everything; enter the token to operate. STOP works for everyone.")
        self._access_lines[key] = client.gui.add_markdown(_ACCESS_TEXT[key in self._authorized], order=-1.0)
        field.on_update(lambda e: self.enter_token(client, field.value))
        if key not in {_client_key(c) for c in self._server.get_clients().values()}:
            self._forget_client(client)  # it left while its fields were built, after its disconnect callback ran

    def _forget_client(self, client: Any) -> None:
        key = _client_key(client)
        self._authorized.discard(key)
        self._access_lines.pop(key, None)
        for refusal in [r for r in self._last_refusal if r[0] == key]:
            del self._last_refusal[refusal]

    def _permit(self, client: Any, what: str, *, quiet_s: float = 0.0) -> bool:
        """The check every control callback makes; a refused client gets a read-only notification
        (at most one per ``quiet_s`` for the same client and control: hold callbacks repeat)."""
        if self.is_authorized(client):
            return True
        now, key = time.monotonic(), (_client_key(client), what)
        if quiet_s > 0 and now - self._last_refusal.get(key, -1e9) < quiet_s:
            return False
        self._last_refusal[key] = now
        self._notify(client, f"{what}: {READ_ONLY}", "STOP works for everyone; everything else needs the token")
        return False

    def _guard_input(self, handle: Any, action: Callable[[Any], None] | None = None, what: str | None = None) -> None:
        """A shared input field: an unauthorized client's change is set back; an authorized one runs ``action``."""
        key = id(handle)
        self._accepted[key] = handle.value
        label = what or getattr(handle, "label", "input")

        def on_update(event: Any) -> None:
            if key in self._reverting:
                return
            if not self._permit(event.client, label):
                self._reverting.add(key)
                try:
                    handle.value = self._accepted[key]
                finally:
                    self._reverting.discard(key)
                return
            self._accepted[key] = handle.value
            if action is not None:
                action(event)

        handle.on_update(on_update)

    def build(self) -> None:
        """Teleop, markers, simulation and log folders (after the read-only panels)."""
        if self._built:
            return
        self._built = True
        gui, server, options, sim, on_truth_toggle = (self._server.gui, self._server, self._opt, self._sim,
                                                       self._on_truth_toggle)
        with gui.add_folder("Teleop (hold to move)", expand_by_default=False):
            lin, ang = options.teleop_linear, options.teleop_angular
            base = {"Forward": (lin, 0, 0), "Back": (-lin, 0, 0), "Left": (0, lin, 0), "Right": (0, -lin, 0),
                    "Turn left": (0, 0, ang), "Turn right": (0, 0, -ang)}
            self.teleop_buttons: dict[str, Any] = {}
            for label, (vx, vy, wz) in base.items():
                b = gui.add_button(label)
                b.on_hold(self._hold(lambda vx=vx, vy=vy, wz=wz: Command(vx=float(vx), vy=float(vy), wz=float(wz))),
                          callback_hz=options.hold_hz)
                self.teleop_buttons[label] = b
            step = options.teleop_head_step
            head = {"Head left": (step, 0.0), "Head right": (-step, 0.0), "Head up": (0.0, step), "Head down": (0.0, -step)}
            for label, (dp, dt) in head.items():
                b = gui.add_button(label)
                b.on_hold(self._hold(lambda dp=dp, dt=dt: self._head_command(dp, dt)), callback_hz=options.hold_hz)
                self.teleop_buttons[label] = b
            self.teleop_release = gui.add_button("Stop teleop", hint="Give control back to the tracker")
            self.teleop_release.on_click(lambda e: self._permit(e.client, "teleop") and self.release_teleop())

        with gui.add_folder("Occlusion markers", expand_by_default=True):
            self.place_on_click = gui.add_checkbox("Place by clicking the floor", initial_value=True)
            self.marker_shape = gui.add_dropdown("Shape", ("sphere", "box"), initial_value="sphere")
            self.marker_size = gui.add_number("Radius / half edge (m)", initial_value=options.marker_radius,
                                              min=0.05, max=2.0, step=0.05)
            self.marker_height = gui.add_number("Centre height (m)", initial_value=options.marker_height,
                                                min=0.0, max=3.0, step=0.05)
            self.marker_xy = gui.add_vector2("Position (x, y)", initial_value=(1.0, 0.0), step=0.1)
            for h in (self.place_on_click, self.marker_shape, self.marker_size, self.marker_height, self.marker_xy):
                self._guard_input(h)
            self.place_button = gui.add_button("Place marker")
            self.place_button.on_click(lambda e: self.place_marker(self.marker_xy.value, client=e.client))
            self.marker_select = gui.add_dropdown("Marker", ("(none)",), initial_value="(none)")
            self._guard_input(self.marker_select)
            self.delete_button = gui.add_button("Delete marker")
            self.delete_button.on_click(lambda e: self.delete_marker(self.marker_select.value, client=e.client))
            self.delete_all_button = gui.add_button("Delete all markers")
            self.delete_all_button.on_click(lambda e: self._permit(e.client, "delete marker") and [
                self.delete_marker(n, client=e.client) for n in list(self.markers)])
        server.scene.on_click()(self._on_scene_click)

        with gui.add_folder("Targets", expand_by_default=False):
            # Several targets: track another (its detector must name it), stop tracking one, set a priority w_t.
            self.target_name = gui.add_text("Target name", initial_value="")
            self.target_priority = gui.add_number("Priority w", initial_value=1.0, min=0.05, max=100.0, step=0.05)
            for h in (self.target_name, self.target_priority):
                self._guard_input(h)
            self.add_target_button = gui.add_button("Add target")
            self.add_target_button.on_click(lambda e: self._call(e.client, "add target",
                                                                 lambda a: a.add_target(self.target_name.value.strip())))
            self.remove_target_button = gui.add_button("Remove target")
            self.remove_target_button.on_click(lambda e: self._call(e.client, "remove target",
                                                                    lambda a: a.remove_target(self.target_name.value.strip())))
            self.priority_button = gui.add_button("Set priority")
            self.priority_button.on_click(lambda e: self._call(e.client, "target priority", lambda a: a.set_target_priority(
                self.target_name.value.strip(), float(self.target_priority.value))))

        if sim is not None:
            with gui.add_folder("Simulation"):
                self.pause = gui.add_checkbox("Pause", initial_value=False)
                self._guard_input(self.pause, lambda e: self._sim_call(e.client, "pause", str(self.pause.value),
                                                                       lambda: sim.set_paused(bool(self.pause.value))))
                self.step_button = gui.add_button("Single step")
                self.step_button.on_click(lambda e: self._single_step(e.client))
                self.speed = gui.add_button_group("Speed", tuple(SPEEDS))
                self.speed.on_click(lambda e: self._sim_call(e.client, "speed", self.speed.value,
                                                             lambda: sim.set_speed(SPEEDS[self.speed.value])))
                self.reset_button = gui.add_button("Reset")
                self.reset_button.on_click(lambda e: self._sim_call(e.client, "reset", "", sim.reset))
                worlds = (SCENARIO_WORLD,) + tuple(sim.worlds)
                scenarios = tuple(sim.scenarios) or ("occlusion",)
                s0 = getattr(sim, "scenario_name", None)
                self.world_select = gui.add_dropdown("World", worlds, initial_value=SCENARIO_WORLD)
                self.scenario_select = gui.add_dropdown("Scenario", scenarios,
                                                        initial_value=s0 if s0 in scenarios else scenarios[0])
                self._guard_input(self.world_select)
                self._guard_input(self.scenario_select)
                self.load_button = gui.add_button("Load world + scenario")
                self.load_button.on_click(lambda e: self._sim_call(
                    e.client, "load", f"{self.world_select.value}/{self.scenario_select.value}",
                    lambda: sim.load(None if self.world_select.value == SCENARIO_WORLD else self.world_select.value,
                                     self.scenario_select.value)))
                if on_truth_toggle is not None:
                    self.show_truth = gui.add_checkbox("Show ground truth", initial_value=True)
                    self._guard_input(self.show_truth, lambda e: on_truth_toggle(bool(self.show_truth.value)))
        with gui.add_folder("Operator log", expand_by_default=False):
            self.log_view = gui.add_markdown("(no operator actions yet)")
        self._teleop_thread = threading.Thread(target=self._teleop_watch, name="activetrack-teleop", daemon=True)
        self._teleop_thread.start()

    # ------------------------------------------------------------------------- plumbing
    @property
    def agent(self) -> Any:
        return self._runner.agent

    def _notify(self, client: Any, title: str, body: str, color: str = "red", *, refusal: bool = True) -> None:
        if refusal:
            self.refusals.append(f"{title}: {body}")
        if client is not None:
            try:
                client.add_notification(title=title, body=body, color=color, auto_close_seconds=6.0)
            except Exception:  # noqa: BLE001 - a vanished client must not break the callback
                log.exception("notification failed")

    def _call(self, client: Any, what: str, fn: Callable[[Any], Any], *, guarded: bool = True) -> Any:
        """Run one agent operator method (if ``client`` may); a refusal becomes a notification, never an exception."""
        if guarded and not self._permit(client, what):
            return None
        try:
            return fn(self.agent)
        except InvalidInputError as err:
            self._notify(client, f"{what} refused", str(err))
        except Exception as err:  # noqa: BLE001
            log.exception("operator action %s failed", what)
            self._notify(client, f"{what} failed", f"{type(err).__name__}: {err}")
        return None

    def _sim_call(self, client: Any, kind: str, detail: str, fn: Callable[[], Any]) -> None:
        if not self._permit(client, kind):
            return
        with self._lock:
            self.operator_log.append((time.time(), kind, detail))
        try:
            fn()
        except Exception as err:  # noqa: BLE001
            log.exception("simulation control %s failed", kind)
            self._notify(client, f"{kind} failed", f"{type(err).__name__}: {err}")

    def _single_step(self, client: Any) -> None:
        """Single step pauses the run (the Pause box shows it) and runs one cycle."""
        if not self._permit(client, "step"):
            return
        if self.pause is not None and not self.pause.value:
            self.pause.value = True
        self._sim_call(client, "step", "", self._sim.step_once)

    # ----------------------------------------------------------------------------- stop
    def stop(self, client: Any = None) -> None:
        """The big Stop: latch the agent's stop and zero the robot's command right now (any client may)."""
        # The stop first, before anything that could wait (teleop release, notifications).
        self._call(client, "stop", lambda a: a.request_stop("operator stop (dashboard)"), guarded=False)
        if self.agent.safety.send_stop is None:
            try:
                # Do not wait for the next cycle: the robot gets a zero command at once.
                self._runner.robot.command(Command.stop())
            except Exception:  # noqa: BLE001
                log.exception("could not send the immediate stop")
        # (with send_stop wired by the runner, request_stop sent the zero command already)
        self.release_teleop()

    # ------------------------------------------------------------------------- override
    def _on_override(self, event: Any) -> None:
        label = self.override.value
        if event.client is None and label == self._override_echo:
            return  # our own sync_override, not an operator's choice
        self._call(event.client, "override", lambda a: a.set_override(OVERRIDE_CHOICES[label]))

    def sync_override(self, current: Override) -> None:
        """Show the agent's override in the dropdown when it changed in the agent (a reset, a new agent).

        Only a change of the agent's value is shown, so an operator's fresh choice is not flipped
        back while it waits for the next cycle.
        """
        if current == self._last_override:
            return
        self._last_override = current
        label = _OVERRIDE_LABEL.get(current)
        if label is not None and label != self.override.value:
            self._override_echo = label
            try:
                self.override.value = label
            finally:
                self._override_echo = None

    # ------------------------------------------------------------------------- targets
    def _on_serve(self, event: Any) -> None:
        label = self.serve.value
        if event.client is None and label == self._serve_echo:
            return  # our own sync_targets, not an operator's choice
        self._call(event.client, "serve", lambda a: a.pin_target(None if label == SERVE_AUTO else label))

    def sync_targets(self, names: tuple[str, ...], pinned: str | None) -> None:
        """Offer the agent's targets in the Serve dropdown (shown with several) and show its pin."""
        options = (SERVE_AUTO, *names)
        label = pinned if pinned in names else SERVE_AUTO
        if tuple(self.serve.options) == options and self.serve.value == label:
            return
        self._serve_echo = label
        try:
            self.serve.options = options
            self.serve.value = label
            self.serve.visible = len(names) > 1
        finally:
            self._serve_echo = None

    # --------------------------------------------------------------------------- teleop
    def _head_command(self, d_pan: float, d_tilt: float) -> Command:
        snap = getattr(self.agent, "last_snapshot", None)
        pan, tilt = (snap.q.pan, snap.q.tilt) if snap is not None else (0.0, 0.0)
        return Command(pan=float(pan + d_pan), tilt=float(tilt + d_tilt))

    def _hold(self, make: Callable[[], Command]) -> Callable[[Any], None]:
        def on_hold(event: Any) -> None:
            self.hold_teleop(make(), client=getattr(event, "client", None))
        return on_hold

    def hold_teleop(self, command: Command, *, client: Any = None) -> None:
        """One hold tick: drive with ``command`` until ticks stop for ``release_after_s``."""
        if not self._permit(client, "teleop", quiet_s=2.0):
            return
        with self._lock:
            self._teleop_deadline = time.monotonic() + self._opt.release_after_s
            changed = command != self._teleop_cmd
            self._teleop_cmd = command
        if changed:
            self._call(client, "teleop", lambda a: a.set_command_override(command))

    def release_teleop(self) -> None:
        """The button was let go (or Stop teleop): give control back to the tracker."""
        with self._lock:
            active, self._teleop_cmd = self._teleop_cmd is not None, None
        if active:
            self._call(None, "teleop release", lambda a: a.set_command_override(None))

    @property
    def teleop_active(self) -> bool:
        return self._teleop_cmd is not None

    def _teleop_watch(self) -> None:
        while not self._stop_teleop_thread.wait(0.05):
            if self._teleop_cmd is not None and time.monotonic() > self._teleop_deadline:
                self.release_teleop()

    # -------------------------------------------------------------------------- markers
    def _on_scene_click(self, event: Any) -> None:
        if not self.place_on_click.value:
            return
        if not self._permit(event.client, "marker"):
            return
        hit = ray_floor_point(event.ray_origin, event.ray_direction)
        if hit is None:
            self._notify(event.client, "marker refused", "click on the floor to place an occlusion marker")
            return
        self.place_marker((float(hit[0]), float(hit[1])), client=event.client)

    def make_marker(self, xy: Sequence[float]) -> Occluder:
        """The occluder the marker controls describe, centred above floor point ``xy``."""
        r = float(self.marker_size.value)
        center = (float(xy[0]), float(xy[1]), float(self.marker_height.value))
        if self.marker_shape.value == "box":
            return BoxOccluder(center=center, size=(2 * r, 2 * r, 2 * r), name="")
        return SphereOccluder(center=center, radius=r, name="")

    def place_marker(self, xy: Sequence[float], *, client: Any = None, occluder: Occluder | None = None) -> str | None:
        """Hand a new marker to the agent; refused ones (outside the world, on the robot) notify."""
        if not self._permit(client, "marker"):
            return None
        try:
            occ = occluder if occluder is not None else self.make_marker(xy)
        except (TypeError, ValueError) as err:
            self._notify(client, "marker refused", str(err))
            return None
        name = self._call(client, "marker", lambda a: a.add_occluder(occ))
        if name is None:
            return None
        if not isinstance(name, str):  # an agent whose add_occluder returns nothing keeps the name
            name = occ.name
        self.sync_markers()
        return name

    def delete_marker(self, name: str, *, client: Any = None) -> None:
        if not self._permit(client, "delete marker"):
            return
        if name in ("", "(none)"):
            self._notify(client, "delete refused", "choose a marker first")
            return
        self._call(client, "delete marker", lambda a: a.remove_occluder(name))
        self.sync_markers()

    def _on_drag(self, name: str) -> Callable[[Any], None]:
        def on_update(event: Any) -> None:
            if self._syncing:
                return
            actor = _actor(event)
            if not self.is_authorized(actor):
                if getattr(event, "phase", "end") == "end":
                    self._permit(actor, "move marker")          # notify once per drag, at release
                self.sync_markers(force=True)                  # the gizmo goes back to the agent's marker
                return
            pos = tuple(float(v) for v in event.target.position)
            phase = getattr(event, "phase", "end")
            now = time.monotonic()
            if phase != "end" and now - self._last_drag.get(name, -1e9) < self._opt.drag_period_s:
                return  # while dragging, hand the agent a new position a few times a second
            self._last_drag[name] = now
            try:
                self.agent.move_occluder(name, pos)
                with self._lock:
                    self._marker_centers[name] = pos
            except InvalidInputError as err:
                if phase == "end":
                    self._notify(event.client, "move refused", str(err))
                    self.sync_markers(force=True)
            except Exception as err:  # noqa: BLE001
                log.exception("marker move failed")
                self._notify(event.client, "move failed", f"{type(err).__name__}: {err}")
        return on_update

    def sync_markers(self, *, force: bool = False) -> None:
        """Make the drawn markers match ``agent.occluders`` (create, move, delete; no per-cycle re-creation)."""
        scene = self._server.scene
        with self._lock:
            current = {o.name: o for o in self.agent.occluders}
            for name in [n for n in self.markers if n not in current]:
                gizmo, shape = self.markers.pop(name)
                shape.remove()
                gizmo.remove()
                self._marker_centers.pop(name, None)
            for name, occ in current.items():
                center = tuple(float(c) for c in occ.center)
                if name not in self.markers:
                    node = "/markers/" + "".join(c if c.isalnum() or c in "_-" else "_" for c in name)
                    gizmo = scene.add_transform_controls(node, scale=0.5, position=center, disable_rotations=True)
                    if isinstance(occ, BoxOccluder):
                        shape = scene.add_box(node + "/shape", color=SCENE_COLORS["marker"], dimensions=tuple(occ.size),
                                              opacity=0.6)
                    else:
                        shape = scene.add_icosphere(node + "/shape", radius=float(occ.radius), color=SCENE_COLORS["marker"],
                                                    opacity=0.6)
                    gizmo.on_update(self._on_drag(name))
                    self.markers[name] = (gizmo, shape)
                    self._marker_centers[name] = center
                elif force or self._marker_centers.get(name) != center:
                    gizmo = self.markers[name][0]
                    self._syncing = True
                    try:
                        gizmo.position = center
                    finally:
                        self._syncing = False
                    self._marker_centers[name] = center
            options = tuple(sorted(self.markers)) or ("(none)",)
            if tuple(self.marker_select.options) != options:
                self.marker_select.options = options
                if self.marker_select.value not in options:
                    self.marker_select.value = options[0]

    # ------------------------------------------------------------------------------ log
    def render_log(self, limit: int = 8) -> None:
        """Show the last operator actions (agent's log and the run controls')."""
        rows: list[tuple[float, str, str]] = []
        for ev in getattr(self.agent, "operator_log", [])[-limit:]:
            rows.append((float(getattr(ev, "wall_time", getattr(ev, "t", 0.0))), ev.kind, ev.detail))
        with self._lock:
            rows.extend(self.operator_log[-limit:])
        rows.sort(key=lambda r: r[0])
        if not rows:
            return
        text = "  \n".join(f"`{time.strftime('%H:%M:%S', time.localtime(t))}` **{k}** {d[:60]}" for t, k, d in rows[-limit:])
        if text != self.log_view.content:
            self.log_view.content = text

    def close(self) -> None:
        self._stop_teleop_thread.set()


class _GoneClient:
    """A browser viser could not resolve any more (a gizmo event after its tab closed): known by id only."""

    def __init__(self, client_id: int) -> None:
        self.client_id = client_id

    def add_notification(self, **_: Any) -> None:
        pass


def _actor(event: Any) -> Any:
    """Who acted: the event's client; a browser event whose client is gone still counts as that browser."""
    client = getattr(event, "client", None)
    client_id = getattr(event, "client_id", None)
    if client is None and client_id is not None:
        return _GoneClient(int(client_id))
    return client


def _client_key(client: Any) -> int:
    """A browser's identity (viser's ``client_id``; the object's id for test doubles)."""
    key = getattr(client, "client_id", None)
    return int(key) if isinstance(key, int) else id(client)
