"""AgentRunner: the loop ``robot.observe() -> agent.step() -> robot.command()``.

Runs inline (evaluation, tests) or in a background thread (dashboard, ROS). Listeners receive
every snapshot with its frame; a listener that raises is reported once and removed, never taking
the loop down. The runner wires the agent's safety layer to the robot: the operator's Stop sends a
zero command at once, and in the background loop a :class:`~tracker.safety.Watchdog` stops the base
when cycles stall or frames stop arriving.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable

from .agent import TrackerAgent
from .robot import Robot
from .safety import Watchdog
from .snapshot import Snapshot
from .types import Command, Frame, InvalidInputError
from .warmup import freeze_heap, warm_up

__all__ = ["AgentRunner", "Listener"]

log = logging.getLogger(__name__)

Listener = Callable[[Snapshot, Frame], None]


class AgentRunner:
    """Drive an agent against a robot.

    Args:
        robot: anything implementing :class:`tracker.robot.Robot`.
        agent: the agent.
        idle_sleep_s: how long to wait when the robot has no new frame.
    """

    def __init__(self, robot: Robot, agent: TrackerAgent, *, idle_sleep_s: float = 0.005, watchdog: bool = True) -> None:
        self.robot = robot
        self.agent = agent
        self.idle_sleep_s = idle_sleep_s
        self._use_watchdog = watchdog
        self.watchdog: Watchdog | None = None
        self._listeners: list[Listener] = []
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._paused = threading.Event()
        self._step_request = threading.Event()
        self._swap_lock = threading.RLock()
        self.cycles = 0
        self.last_error: str | None = None
        self._wire_safety()

    def _send_stop(self) -> None:
        """Zero base velocity straight to the robot (from any thread: Stop button, watchdog)."""
        self.robot.command(Command.stop())

    def _wire_safety(self) -> None:
        # The operator's Stop reaches the robot at once, not at the next cycle.
        self.agent.safety.send_stop = self._send_stop
        self.agent.safety.watchdog = self.watchdog

    def add_listener(self, fn: Listener) -> None:
        self._listeners.append(fn)

    def remove_listener(self, fn: Listener) -> None:
        if fn in self._listeners:
            self._listeners.remove(fn)

    @property
    def paused(self) -> bool:
        return self._paused.is_set()

    @paused.setter
    def paused(self, value: bool) -> None:
        (self._paused.set if value else self._paused.clear)()

    def step_once(self) -> None:
        """While paused, run exactly one more cycle."""
        self._step_request.set()

    def cycle(self) -> Snapshot | None:
        """One cycle: observe, step, command, notify. Returns None when there was no new frame."""
        with self._swap_lock:
            try:
                # Frames validate themselves when built, so a robot may refuse to build a malformed one.
                frame = self.robot.observe()
                if frame is None:
                    return None
                if self.watchdog is not None:
                    # A frame carries both the camera image and the odometry of its capture.
                    self.watchdog.input_seen("camera")
                    self.watchdog.input_seen("odometry")
                snap = self.agent.step(frame)
            except InvalidInputError as err:
                # A malformed frame is dropped; the robot is stopped for this cycle.
                self.last_error = str(err)
                log.warning("dropped frame: %s", err)
                self.robot.command(Command.stop())
                return None
            self.robot.command(snap.command)
            self.cycles += 1
            if self.watchdog is not None:
                self.watchdog.cycle_done()
        for fn in list(self._listeners):
            try:
                fn(snap, frame)
            except Exception:  # noqa: BLE001 - a broken listener must not stop the robot loop
                log.exception("snapshot listener %r failed; removed", fn)
                self._listeners.remove(fn)
        return snap

    def run(self, *, cycles: int | None = None, until_t: float | None = None, stop_on_failure: bool = False) -> Snapshot | None:
        """Run inline until ``cycles`` cycles ran or the frame time reaches ``until_t``."""
        last = None
        n = 0
        while (cycles is None or n < cycles):
            snap = self.cycle()
            if snap is None:
                time.sleep(self.idle_sleep_s)
                continue
            last = snap
            n += 1
            if until_t is not None and snap.t >= until_t:
                break
            if stop_on_failure and snap.failed:
                break
        return last

    def _loop(self) -> None:
        while self._running.is_set():
            if self._paused.is_set() and not self._step_request.is_set():
                time.sleep(0.02)
                continue
            self._step_request.clear()
            try:
                snap = self.cycle()
            except Exception as err:  # noqa: BLE001 - keep the loop (and the stop path) alive
                self.last_error = f"{type(err).__name__}: {err}"
                log.exception("agent cycle failed; robot stopped")
                try:
                    self.robot.command(Command.stop())
                except Exception:  # noqa: BLE001
                    log.exception("could not send stop")
                time.sleep(0.1)
                continue
            if snap is None:
                time.sleep(self.idle_sleep_s)

    def prepare(self) -> None:
        """Make the process ready for real-time cycles (:mod:`tracker.warmup`): load the compiled
        code, then exempt the start-up heap from the garbage collector's passes.

        :meth:`start` calls it before the watchdog starts; a caller that drives :meth:`cycle` in
        real time itself (``bench/soak.py``) calls it first. Each step runs once per process.
        """
        took = warm_up()  # loading the compiled code would stall the first cycle
        if took > 2.0:
            log.info("compiled the tracker's numba code in %.1f s (once after an install; later runs load it)", took)
        freeze_heap()

    def start(self) -> None:
        """Run the loop in a background thread."""
        if self._thread is not None and self._thread.is_alive():
            return
        self.prepare()  # before the watchdog: it would see the preparation as a stalled cycle
        if self._use_watchdog and self.watchdog is None:
            # Stops the base when the loop stalls or frames stop coming (thresholds in config.agent).
            self.watchdog = Watchdog(self.agent.config, self._send_stop)
            self._wire_safety()
        self._running.set()
        self._thread = threading.Thread(target=self._loop, name="activetrack-agent", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the background loop and send a zero command."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        if self.watchdog is not None:
            self.watchdog.close()
            self.watchdog = None
            self._wire_safety()
        try:
            self.robot.command(Command.stop())
        except Exception:  # noqa: BLE001
            log.exception("could not send stop")

    def replace(self, robot: Robot, agent: TrackerAgent) -> None:
        """Swap robot and agent between two cycles (world or scenario switch, reset)."""
        with self._swap_lock:
            self.robot = robot
            self.agent = agent
            self._wire_safety()
