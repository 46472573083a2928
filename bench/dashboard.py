"""Server-side cost of the live dashboard per agent cycle, at 2,000 particles (``--particles``), against the cycle period,
for 1, 5, 10... connected viewers, and the marginal cost of each added viewer.

    python bench/dashboard.py [--cycles 100] [--scenario occlusion] [--clients 1 5 10] [--method despot]

1. Runs the simulator (lab world, occlusion scenario) and the real agent inline for ``--cycles``
   cycles and keeps every (snapshot, frame, ground truth), timing the agent's own cycle.
2. Builds the dashboard on a viser server and, for each count of ``--clients`` in increasing
   order (all in one run, on the same server), connects that many raw websocket viewers
   (:class:`Viewer`: they speak viser's subprotocol, send one camera message, so viser counts them
   as connected browsers, and decode only each message's header; they run in a second process, so
   that their work is not counted as the server's nor competes for its interpreter lock). Then it
   times ``Dashboard.render`` for each kept cycle twice: throttled as live (plots/image/metrics at
   their periods) and forced (everything refreshed every cycle, the worst case).

Prints, per client count, milliseconds per cycle (mean, p95) and the ratios to the agent cycle
period (1 / camera.perception_rate) and to the agent's own compute, the bytes each viewer received
per cycle, and the server process's CPU time per cycle over all its threads (the render plus
viser's per-client encoding, compression and sending: viser encodes each window once per
connection, so this is the part that grows with the viewers). Then the marginal cost of one added
viewer, (CPU(n) - CPU(first n)) / (n - first n), as a ratio to the cycle period. The machine is
shared: figures are noisy; rerun and compare ratios rather than absolute numbers.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from webui._wire import connect_viewer, shown_time, window_payload  # noqa: E402

_RECV_POLL_S = 0.2
"""A viewer waits at most this long in one ``recv`` before checking whether it should stop."""
_CONNECT_TIMEOUT_S = 30.0
"""How long a pool waits for a new viewer's first message."""


@dataclass
class ViewerStats:
    """What one viewer received (times are ``time.monotonic()``, the same clock in every process on Linux)."""

    messages: int = 0
    """Websocket messages (viser windows) received."""
    nbytes: int = 0
    fresh: int = 0
    """Messages that showed a cycle newer than the last one this viewer saw (the Rate line's ``t``)."""
    samples: list[tuple[float, str, float]] = field(default_factory=list)
    """(receipt time, the ``t`` shown, receipt time - viser's send timestamp) of each fresh message."""
    connected_at: float = float("nan")
    first_message_at: float = float("nan")
    closed_at: float = float("nan")
    """When the connection ended without this viewer closing it (the server closed it)."""
    close_reason: str = ""


class Viewer:
    """A lightweight dashboard viewer: one websocket connection, read in a thread.

    Args:
        url: ``ws://host:port`` of the viser server.
        camera: send one camera message after connecting (viser counts a connection as a client,
            and runs the dashboard's connect callbacks, only after its first camera message).
        rcvbuf: receive buffer (bytes) of the socket, or None for the system's; a small one makes
            a viewer that stops reading felt by the server at once rather than after megabytes.
        max_queue: frames the websocket library buffers before it stops reading the socket.
    """

    def __init__(self, url: str, *, camera: bool = True, rcvbuf: int | None = None, max_queue: int = 16) -> None:
        self.url = url
        self.stats = ViewerStats()
        self.stalled = threading.Event()
        """While set, the viewer does not read its socket (a browser tab that froze)."""
        self.read_period_s = 0.0
        """Sleep after each message (a slow viewer); 0: read as fast as messages come."""
        self._camera = camera
        self._rcvbuf = rcvbuf
        self._max_queue = max_queue
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._last_t: str | None = None
        self._ws: Any = None
        self._thread = threading.Thread(target=self._run, name="viewer", daemon=True)

    def start(self) -> "Viewer":
        self._thread.start()
        return self

    def close(self) -> None:
        """Leave (closes the connection, as a browser tab that is closed)."""
        self._stop.set()
        self.stalled.clear()
        self._thread.join(5.0)

    def take(self, *, reset: bool) -> ViewerStats:
        """A copy of the statistics so far; ``reset`` starts the counters and samples again."""
        with self._lock:
            s = ViewerStats(**{k: (list(v) if isinstance(v, list) else v) for k, v in vars(self.stats).items()})
            if reset:
                self.stats.messages = self.stats.nbytes = self.stats.fresh = 0
                self.stats.samples = []
        return s

    def _run(self) -> None:
        import msgspec
        import zstandard

        unzip = zstandard.ZstdDecompressor()
        try:
            ws = self._ws = connect_viewer(self.url, rcvbuf=self._rcvbuf, max_queue=self._max_queue, camera=self._camera)
        except Exception as err:  # noqa: BLE001 - reported in the stats
            self.stats.close_reason = f"connect failed: {type(err).__name__}: {err}"
            self.stats.closed_at = time.monotonic()
            return
        self.stats.connected_at = time.monotonic()
        try:
            while not self._stop.is_set():
                if self.stalled.is_set():
                    self._stop.wait(_RECV_POLL_S)
                    continue
                try:
                    data = ws.recv(timeout=_RECV_POLL_S)
                except TimeoutError:
                    continue
                now = time.monotonic()
                self._count(data, now, unzip, msgspec)
                if self.read_period_s > 0:
                    self._stop.wait(self.read_period_s)
        except Exception as err:  # noqa: BLE001 - the server closed the connection
            if not self._stop.is_set():
                with self._lock:
                    self.stats.closed_at = time.monotonic()
                    self.stats.close_reason = f"{type(err).__name__}: {err}"
        finally:
            ws.close()

    def _count(self, data: bytes, now: float, unzip: Any, msgspec: Any) -> None:
        inner = window_payload(data, unzip)
        t = shown_time(inner)
        with self._lock:
            s = self.stats
            if s.messages == 0 and not np.isfinite(s.first_message_at):
                s.first_message_at = now
            s.messages += 1
            s.nbytes += len(data)
            if t is not None and t != self._last_t:
                self._last_t = t
                s.fresh += 1
                sent = float(msgspec.msgpack.decode(inner).get("timestampSec", now))
                s.samples.append((now, t, now - sent))


def _pool_main(conn: Any, url: str) -> None:
    """A second process's loop: viewers of ``url``, driven by commands on the pipe ``conn``."""
    viewers: dict[int, Viewer] = {}
    next_id = 0
    while True:
        cmd, *args = conn.recv()
        if cmd == "add":
            n, options = args
            new = [Viewer(url, **options).start() for _ in range(n)]
            deadline = time.monotonic() + _CONNECT_TIMEOUT_S
            while (any(v.stats.messages == 0 and not np.isfinite(v.stats.closed_at) for v in new)
                   and time.monotonic() < deadline):
                time.sleep(0.05)
            ids = list(range(next_id, next_id + n))
            next_id += n
            viewers.update(zip(ids, new))
            conn.send(ids)
        elif cmd == "remove":
            for i in args[0]:
                v = viewers.pop(i, None)
                if v is not None:
                    v.close()
            conn.send(None)
        elif cmd == "stall":
            i, on = args
            (viewers[i].stalled.set if on else viewers[i].stalled.clear)()
            conn.send(None)
        elif cmd == "stats":
            ids, reset = args
            conn.send({i: viewers[i].take(reset=reset) for i in (ids if ids is not None else list(viewers)) if i in viewers})
        elif cmd == "quit":
            for v in viewers.values():
                v.close()
            conn.send(None)
            return


class ViewerPool:
    """Viewers of one dashboard, run in a second process (spawned, so none of this process's threads is copied).

    Args:
        url: ``ws://host:port`` of the viser server.
    """

    def __init__(self, url: str) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_pool_main, args=(child, url), daemon=True)
        self._proc.start()
        self._lock = threading.Lock()

    def _ask(self, *msg: Any) -> Any:
        with self._lock:
            self._conn.send(msg)
            return self._conn.recv()

    def add(self, n: int, **options: Any) -> list[int]:
        """Connect ``n`` viewers (:class:`Viewer` options); returns their ids once each got its first message."""
        return self._ask("add", n, options)

    def remove(self, ids: list[int]) -> None:
        """Disconnect these viewers."""
        self._ask("remove", list(ids))

    def stall(self, viewer: int, on: bool = True) -> None:
        """Make a viewer stop (or resume) reading its socket."""
        self._ask("stall", viewer, on)

    def stats(self, ids: list[int] | None = None, *, reset: bool = False) -> dict[int, ViewerStats]:
        """Statistics of these viewers (None: all connected ones)."""
        return self._ask("stats", ids, reset)

    def close(self) -> None:
        try:
            self._ask("quit")
        except (EOFError, OSError, BrokenPipeError):
            pass
        self._proc.join(10.0)
        if self._proc.is_alive():
            self._proc.kill()


def _sink_clients(url: str, n: int) -> ViewerPool:
    """``n`` viewers of ``url`` that receive every message (kept for callers of the old helper)."""
    pool = ViewerPool(url)
    pool.add(n)
    return pool


def _stats(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs) * 1000.0
    return float(a.mean()), float(np.percentile(a, 95))


def _client_counts(text: str) -> int:
    n = int(text)
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {n}")
    return n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cycles", type=int, default=100)
    p.add_argument("--scenario", default="occlusion")
    p.add_argument("--clients", type=_client_counts, nargs="+", default=[1],
                   help="connected viewers, one measurement per count (e.g. 1 5 10)")
    p.add_argument("--method", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--particles", type=int, default=None,
                   help="particles of the filter (default: the configuration's, 2,000; issue 16 asks for 5,000)")
    args = p.parse_args(argv)
    counts = sorted(set(args.clients))

    import viser

    from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
    from tracker.agent import TrackerAgent
    from tracker.config import TrackerConfig
    from webui.dashboard import Dashboard

    config = TrackerConfig()
    if args.particles is not None:
        config = config.replace(particles__num_particles=args.particles, particles__ess_threshold=args.particles / 2)
    scen = load_scenario(args.scenario)
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, config, seed=args.seed, render_rgb=True)
    agent = TrackerAgent(config, world=world.world_map(), seed=args.seed, method=args.method)
    kept, agent_s = [], []
    for _ in range(args.cycles):
        frame = sim.observe()
        t0 = time.perf_counter()
        snap = agent.step(frame)
        agent_s.append(time.perf_counter() - t0)
        sim.command(snap.command)
        kept.append((snap, frame, sim.ground_truth()))
    n_particles = len(kept[-1][0].particles)

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    pool = ViewerPool(f"ws://127.0.0.1:{server.get_port()}")
    dash = Dashboard(server, None, config=config, world_map=world.world_map(), meshes=world.meshes(),
                     mode="replay", with_truth=True)
    period = 1.0 / config.camera.perception_rate
    a_mean, a_p95 = _stats(agent_s)
    print(f"dashboard bench: {args.cycles} cycles of {args.scenario}, {n_particles} particles, "
          f"viewers {', '.join(map(str, counts))}, method {agent.method}")
    print(f"  agent cycle period (1/perception_rate): {1000 * period:.1f} ms")
    print(f"  agent compute per cycle:                mean {a_mean:.1f} ms, p95 {a_p95:.1f} ms")
    modes = (("live (throttled panels)", False), ("forced (every panel, every cycle)", True))
    cpu: dict[tuple[int, str], float] = {}
    render: dict[tuple[int, str], float] = {}
    ids: list[int] = []
    try:
        for n in counts:
            if n > len(ids):
                ids += pool.add(n - len(ids))
            connected = sum(s.messages > 0 and not np.isfinite(s.closed_at) for s in pool.stats(ids).values())
            print(f"  {connected} viewer(s) connected ({len(server.get_clients())} counted by viser):")
            for label, force in modes:
                dash.clear_history()
                time.sleep(0.5)   # the previous mode's last windows leave before the count starts
                pool.stats(ids, reset=True)
                cpu0 = time.process_time()
                times = []
                for snap, frame, truth in kept:
                    start = time.perf_counter()
                    dash.record(snap, truth)
                    times.append(dash.render(snap, frame, truth, force=force))
                    # Pace like the live loop (one cycle per perception period): the throttled panels use wall time.
                    time.sleep(max(0.0, period - (time.perf_counter() - start)))
                time.sleep(0.5)   # let viser send what the last cycles queued (its CPU is counted)
                cpu[n, label] = (time.process_time() - cpu0) / len(kept)
                got = pool.stats(ids)
                per_viewer = np.mean([s.nbytes for s in got.values()]) / len(kept) if got else 0.0
                m, p95 = _stats(times)
                render[n, label] = m
                print(f"    dashboard {label:<34s} mean {m:.1f} ms, p95 {p95:.1f} ms  "
                      f"= {m / (1000 * period):.2f} of the period, {m / a_mean:.2f} x the agent's compute, "
                      f"{per_viewer / 1024:.0f} KiB/cycle to each viewer")
                print(f"        server process CPU per cycle, all threads (render + viser's encoding/sending): "
                      f"{1000 * cpu[n, label]:.1f} ms = {cpu[n, label] / period:.2f} of the period on one core")
    finally:
        pool.close()
        dash.close()
        server.stop()
    base = counts[0]
    for n in counts[1:]:
        for label, _ in modes:
            marginal = (cpu[n, label] - cpu[base, label]) / (n - base)
            d_render = (render[n, label] - render[base, label]) / (n - base)
            print(f"  marginal cost per added viewer ({base} -> {n}), {label}: server CPU "
                  f"{1000 * marginal:+.2f} ms/cycle = {marginal / period:+.3f} of the period; "
                  f"render {d_render:+.2f} ms/cycle")
    print("  (server side only: handle assignments, encoding and queueing to the viewers; noisy shared machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
