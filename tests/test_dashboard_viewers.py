"""Many viewers of the live dashboard: viewers joining and leaving, and a viewer that stops reading,
disturb neither the agent nor the other viewers.

The demo runs as ``activetrack demo`` runs it (simulator paced to wall-clock time, agent and
dashboard in threads, on a free port; no scenario tour, so the simulated clock only grows), with
3 lightweight websocket viewers: each speaks viser's subprotocol, sends one camera message (viser
counts a connection as a client, and runs the dashboard's connect callbacks, only after that),
and reads from every message which cycle it shows (the dashboard's Rate line, ``t = 12.3 s``).
No assertion is on absolute speed: each test compares the agent's cycle count during the
disturbance with its count over a window of the same length without it, in the same test.
``bench/viewers.py`` measures the same with 10 viewers for minutes.
"""

from __future__ import annotations

import logging
import socket
import threading
import time

import pytest

from webui._wire import connect_viewer, shown_time, window_payload
from webui.demo import build_demo

WINDOW_S = 5.0
"""Length of each measured window (the undisturbed one and the disturbed one)."""
CHURN_PERIOD_S = 0.5
"""In the churn window, a viewer leaves and a new one joins this often."""
MIN_RATE_FRACTION = 0.5
"""The agent's cycle count in a disturbed window must be at least this fraction of the undisturbed
one's (why half: see the tests)."""
STALLED_RCVBUF = 4096
"""Receive buffer (bytes) of the viewer that stops reading, so that its side of the connection holds
a few kilobytes instead of the megabytes a loopback socket takes by default (the server's own send
buffer still takes a few: see :func:`stuck_sender`)."""
STUCK_AFTER_S = 1.0
"""A connection's sender that has not advanced for this long while the dashboard broadcast is stuck
(a healthy one sends a window every 1/60 s)."""
STUCK_POLL_S = 0.1
STUCK_TIMEOUT_S = 30.0
"""How long the kernel's buffers for the stalled viewer may take to fill (a few MB at about 380 KB/s of
updates; about 8 s here)."""


class Viewer:
    """One websocket viewer of the dashboard, read in a thread; ``stalled`` stops its reading."""

    def __init__(self, url: str, *, rcvbuf: int | None = None, max_queue: int = 16) -> None:
        import zstandard

        self.url, self._rcvbuf, self._max_queue = url, rcvbuf, max_queue
        self.stalled = threading.Event()
        self.shown: list[tuple[float, float]] = []   # (receipt time, t shown) of each message showing a cycle
        self.messages = 0
        self.error: str | None = None
        self._sock: socket.socket | None = None
        self._unzip = zstandard.ZstdDecompressor()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def wait_first_message(self, timeout: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout
        while self.messages == 0 and self.error is None and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.messages > 0

    def close(self) -> None:
        self._stop.set()
        self.stalled.clear()
        self._thread.join(5.0)

    def abort(self) -> None:
        """Drop the connection at once (the stalled viewer's close handshake would wait behind its unread data)."""
        self._stop.set()
        sock = self._sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def fresh_between(self, t0: float, t1: float) -> list[float]:
        """The distinct cycles (their t) this viewer received between wall times t0 and t1."""
        return sorted({t for at, t in list(self.shown) if t0 <= at < t1})

    def _run(self) -> None:
        try:
            with connect_viewer(self.url, rcvbuf=self._rcvbuf, max_queue=self._max_queue) as ws:
                self._sock = ws.socket
                while not self._stop.is_set():
                    if self.stalled.is_set():
                        self._stop.wait(0.05)
                        continue
                    try:
                        data = ws.recv(timeout=0.1)
                    except TimeoutError:
                        continue
                    now = time.monotonic()
                    shown = shown_time(window_payload(data, self._unzip))
                    if shown is not None:
                        self.shown.append((now, float(shown)))
                    self.messages += 1
        except Exception as err:  # noqa: BLE001 - the test checks it
            if not self._stop.is_set():
                self.error = f"{type(err).__name__}: {err}"


@pytest.fixture
def live_demo():
    """The demo, started (agent cycling in the simulator, render thread running), on a free port."""
    app = build_demo(scenario="occlusion", seed=3, port=0, method="greedy", slot_s=0, start=False,
                     operator_token="viewers-test")   # a token: every connect/leave also adds/drops per-client GUI
    app.start()
    yield app, f"ws://127.0.0.1:{app.server.get_port()}"
    app.close()


def cycles_over(app, seconds: float, during=None) -> int:
    """The agent's cycles over ``seconds`` of wall time, while ``during(deadline)`` runs (if given)."""
    c0, t0 = app.runner.cycles, time.monotonic()
    if during is not None:
        during(t0 + seconds)
    time.sleep(max(0.0, t0 + seconds - time.monotonic()))
    return app.runner.cycles - c0


def stuck_sender(buffer, *, timeout: float) -> int | None:
    """The connection whose broadcast cursor has not moved for ``STUCK_AFTER_S`` while messages were
    broadcast (viser's ``generator_cursors``), or None if none got stuck within ``timeout`` seconds."""
    seen: dict[int, tuple[float, int, int]] = {}   # connection -> (since, cursor, message counter then)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        now, counter = time.monotonic(), buffer.message_counter
        for cid, cursor in list(buffer.generator_cursors.items()):
            since, old, counter0 = seen.get(cid, (now, None, counter))
            if cursor != old:
                seen[cid] = (now, cursor, counter)
            elif now - since >= STUCK_AFTER_S and counter > counter0:
                return cid
        time.sleep(STUCK_POLL_S)
    return None


def server_failures(app, caplog, capfd) -> list[str]:
    """What went wrong on the server: logged errors, a runner error, tracebacks viser printed."""
    out = [f"{r.name}: {r.getMessage()}" for r in caplog.records if r.levelno >= logging.ERROR]
    if app.runner.last_error is not None:
        out.append(f"runner: {app.runner.last_error}")
    err = capfd.readouterr().err
    out += [line for line in err.splitlines() if "Traceback" in line or "exception" in line.lower()]
    return out


@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")
def test_viewers_joining_and_leaving_do_not_slow_the_agent_or_raise(live_demo, caplog, capfd):
    app, url = live_demo
    caplog.set_level(logging.WARNING)
    viewers = [Viewer(url) for _ in range(3)]
    assert all(v.wait_first_message() for v in viewers), [v.error for v in viewers]
    steady = cycles_over(app, WINDOW_S)

    joined: list[Viewer] = []

    def churn(deadline: float) -> None:
        k = 0
        while time.monotonic() < deadline - CHURN_PERIOD_S:
            viewers.pop(0).close()                 # the oldest leaves...
            v = Viewer(url)                         # ...and a new one joins and reads the whole scene
            viewers.append(v)
            joined.append(v)
            if k % 2:   # and every other time one more leaves before it read anything (mid-connect callback)
                Viewer(url).close()
            v.wait_first_message(timeout=CHURN_PERIOD_S * 4)
            k += 1
            time.sleep(CHURN_PERIOD_S)

    churned = cycles_over(app, WINDOW_S, churn)
    renders = app.dashboard.renders
    time.sleep(1.0)
    try:
        # The simulator paces the agent to wall time (10 Hz), so a healthy agent runs the same number
        # of cycles with or without viewers coming and going; an agent held up by a join or a leave
        # (a listener or lock waiting on a connection, the initial scene sent from the agent's thread)
        # loses most of them. Half leaves room for a shared CI machine whose load varies between two
        # windows, and still fails an agent that is blocked for a third of the window.
        assert churned >= MIN_RATE_FRACTION * steady, (churned, steady)
        assert steady > 0
        assert len(joined) >= 3 and all(v.messages > 0 for v in joined), [(v.messages, v.error) for v in joined]
        assert app.dashboard.renders > renders                     # the render thread is still alive
        assert all(v.wait_first_message() for v in viewers)        # the viewers that stayed, or joined last, read
        assert server_failures(app, caplog, capfd) == []
    finally:
        for v in viewers:
            v.close()


@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_viewer_that_stops_reading_slows_neither_the_agent_nor_the_others(live_demo, caplog, capfd):
    app, url = live_demo
    caplog.set_level(logging.WARNING)
    readers = [Viewer(url) for _ in range(2)]
    staller = Viewer(url, rcvbuf=STALLED_RCVBUF, max_queue=1)
    assert all(v.wait_first_message() for v in (*readers, staller)), [v.error for v in (*readers, staller)]
    steady = cycles_over(app, WINDOW_S)

    staller.stalled.set()
    # The kernel takes up to a few megabytes before the server's sends block: wait until one
    # connection's sender has stopped advancing (viser's broadcast buffer keeps one cursor per
    # connection) while the dashboard keeps broadcasting, so that the window below runs with the
    # server really unable to send to the stalled viewer.
    buffer = app.server._websock_server.get_message_buffer()
    c0, pushed0 = app.runner.cycles, buffer.message_counter
    stuck = stuck_sender(buffer, timeout=STUCK_TIMEOUT_S)
    assert stuck is not None, (f"the server's sends to the stalled viewer never blocked, or nothing was broadcast: "
                               f"{app.runner.cycles - c0} cycles, {buffer.message_counter - pushed0} messages meanwhile")
    t_stall, pushed0, cursor0 = time.monotonic(), buffer.message_counter, buffer.generator_cursors[stuck]
    stalled = cycles_over(app, WINDOW_S)
    t_end, pushed = time.monotonic(), buffer.message_counter - pushed0
    advanced = buffer.generator_cursors.get(stuck, cursor0) - cursor0
    try:
        # Same reason for half as in the churn test: the simulator paces a healthy agent to wall time.
        assert stalled >= MIN_RATE_FRACTION * steady, (stalled, steady)
        for v in readers:
            fresh = v.fresh_between(t_stall, t_end)
            # The others keep receiving new cycles through the stall: most of them (the render
            # thread shows every cycle at 10 Hz, below its 20 Hz cap; half allows for coalesced
            # renders on a loaded machine), and still in its last second, not only from what was
            # already on its way when the stall began.
            assert len(fresh) >= MIN_RATE_FRACTION * stalled, (len(fresh), stalled)
            assert v.fresh_between(t_end - 1.0, t_end), "no new cycle in the stall's last second"
            assert v.error is None
        # The stall lasted the whole window: the stalled viewer's sender sent almost nothing of what was
        # broadcast meanwhile (otherwise this test would prove nothing).
        assert pushed > 0 and advanced < MIN_RATE_FRACTION * pushed, (advanced, pushed)
        assert server_failures(app, caplog, capfd) == []
    finally:
        staller.abort()
        for v in (*readers, staller):
            v.close()
