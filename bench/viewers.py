"""Many viewers of the live dashboard: the agent's cycle rate and latency with 1 and with 10 connected
viewers, while viewers join and leave, and beside a viewer that stops reading.

    python bench/viewers.py [--minutes 5] [--clients 10] [--scenario occlusion] [--seed 0] [--method despot]
                            [--churn-period 1.0] [--warmup 10] [--stall-s 1.0] [--phases one many churn slow]

Runs the real simulator, agent and dashboard as ``activetrack demo`` does (realtime, the demo's tour of
scenarios, headless: no browser), built afresh with the same seed for each phase so that every phase
runs the same simulated minutes. The viewers are lightweight websocket clients
(``bench/dashboard.py``'s :class:`Viewer`) in a second process, so that their decoding does not
compete with the server for its interpreter lock: each speaks viser's subprotocol, sends one camera
message (viser then counts it as a connected browser and runs the dashboard's connect callbacks),
decompresses each message's header and reads which cycle it shows (the Rate line's ``t``).

Phases, each ``--minutes`` long, measured after ``--warmup`` seconds with its viewers connected:

1. ``one``: 1 viewer.
2. ``many``: ``--clients`` viewers.
3. ``churn``: ``--clients`` viewers, and every ``--churn-period`` seconds the oldest leaves and a new
   one joins (its connection, the initial scene download, its camera message).
4. ``slow``: ``--clients`` - 1 viewers plus one that stops reading its socket when the measurement
   starts (a small receive buffer, so the server feels it at once, not after megabytes).

Prints, per phase: the agent's cycles/s; its cycle latency (``Snapshot.cycle_latency_s``, the agent's
own step) p50/p95/max; the gaps between cycles p95/max and how many exceeded the watchdog's
``safety.cycle_stall_s``; the dashboard's render cost and the server process's CPU (cores, over all
its threads: agent, simulator, render, viser); per viewer, messages/s and fresh updates/s (messages
that show a newer cycle), and the age of what they see (from the end of a cycle to the receipt of
the first update that shows it) p50/p95/max; what the server logged at WARNING or above. Then each
phase's figures as ratios to phase ``one``. And how far behind the server's sender to each
connection fell (viser's broadcast cursors, sampled every second: the stalled viewer's grows, the
others' must not), and which viewers the server disconnected.

Exit status 1 when the agent stalled: no cycle for ``--stall-s`` seconds in a phase; no other
threshold is enforced. The machine is shared: figures are noisy; compare the ratios.
"""

from __future__ import annotations

import argparse
import bisect
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from dashboard import ViewerPool, ViewerStats  # noqa: E402  (bench/dashboard.py)

PHASES = ("one", "many", "churn", "slow")
_STALLED_RCVBUF = 4096
"""Receive buffer (bytes) of the viewer that stops reading: the server's sends back up at once."""
_STALLED_MAX_QUEUE = 1
"""Frames its websocket library buffers before it stops reading the socket."""
_MAX_LOGGED = 5
"""Server log lines shown per phase (all are counted)."""


class CycleLog:
    """Runner listener: the wall time (``time.monotonic()``), shown ``t`` and latency of every cycle."""

    def __init__(self, dashboard: Any) -> None:
        self._dash = dashboard
        self._lock = threading.Lock()
        self.wall: list[float] = []
        self.latency: list[float] = []
        self.render: list[float] = []
        self._wall_by_t: dict[str, list[float]] = {}

    def __call__(self, snapshot: Any, frame: Any) -> None:
        now = time.monotonic()
        key = f"{snapshot.t:.1f}"   # as the dashboard's Rate line shows it
        with self._lock:
            self.wall.append(now)
            self.latency.append(float(snapshot.cycle_latency_s))
            self.render.append(float(self._dash.last_render_s))
            self._wall_by_t.setdefault(key, []).append(now)

    def window(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(wall times, latencies, render costs) of the cycles that ended in [t0, t1)."""
        with self._lock:
            wall, lat, ren = (np.asarray(x, dtype=np.float64) for x in (self.wall, self.latency, self.render))
        keep = (wall >= t0) & (wall < t1)
        return wall[keep], lat[keep], ren[keep]

    def age(self, received_at: float, t: str) -> float:
        """How long before ``received_at`` the last cycle showing ``t`` ended (NaN: none did).

        A new scenario restarts the simulated clock, so several cycles may show the same ``t``;
        the latest one before the receipt is the one shown."""
        with self._lock:
            walls = self._wall_by_t.get(t, [])
            i = bisect.bisect_right(walls, received_at) - 1
            return received_at - walls[i] if i >= 0 else math.nan


class LogCounter(logging.Handler):
    """Counts (and keeps the first few) log records at WARNING or above, from any logger or thread."""

    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.count = 0
        self.first: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        if len(self.first) < _MAX_LOGGED:
            self.first.append(f"{record.levelname} {record.name}: {record.getMessage()}"[:300])

    def reset(self) -> None:
        self.count, self.first = 0, []


@dataclass
class PhaseResult:
    name: str
    duration_s: float
    viewers: int
    cycles: int = 0
    rate_hz: float = 0.0
    latency_ms: tuple[float, float, float] = (math.nan,) * 3
    gap_ms: tuple[float, float] = (math.nan,) * 2
    watchdog_gaps: int = 0
    render_ms: float = math.nan
    cpu_cores: float = math.nan
    msg_rate: tuple[float, float] = (math.nan,) * 2
    """Messages/s per viewer: (lowest viewer, mean)."""
    fresh_rate: tuple[float, float] = (math.nan,) * 2
    age_ms: tuple[float, float, float] = (math.nan,) * 3
    delivery_ms: tuple[float, float, float] = (math.nan,) * 3
    logged: int = 0
    first_logged: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    stalled: bool = False


def broadcast_lag(server: Any) -> list[int]:
    """How many broadcast messages each connection's sender is behind, largest first (viser internals:
    the broadcast buffer keeps one cursor per connection; a viewer that does not read falls behind)."""
    buffer = server._websock_server.get_message_buffer()
    newest = buffer.message_counter - 1
    return sorted((newest - c for c in list(buffer.generator_cursors.values())), reverse=True)


def _pct(a: np.ndarray, qs: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(np.percentile(a, q)) if len(a) else math.nan for q in qs)


def run_phase(name: str, args: argparse.Namespace, counter: LogCounter) -> PhaseResult:
    """Build a fresh demo, connect this phase's viewers, measure for ``--minutes``, tear down."""
    from webui.demo import build_demo

    n = 1 if name == "one" else args.clients
    duration = 60.0 * args.minutes
    app = build_demo(scenario=args.scenario, seed=args.seed, port=0, method=args.method, start=False)
    log = CycleLog(app.dashboard)
    pool = ViewerPool(f"ws://127.0.0.1:{app.server.get_port()}")
    res = PhaseResult(name, duration, n)
    stall_limit = app.runner.agent.config.safety.cycle_stall_s
    dropped: list[float] = []
    app.server.on_client_disconnect(lambda client: dropped.append(time.monotonic()))
    try:
        app.runner.add_listener(log)   # first: a cycle's end is logged before the dashboard can show it
        app.start()
        normal = n - 1 if name == "slow" else n
        ids = pool.add(normal)
        slow_id = pool.add(1, rcvbuf=_STALLED_RCVBUF, max_queue=_STALLED_MAX_QUEUE)[0] if name == "slow" else None
        time.sleep(args.warmup)
        counter.reset()
        pool.stats(reset=True)
        cpu0, t0 = time.process_time(), time.monotonic()
        if slow_id is not None:
            pool.stall(slow_id)
        joins = leaves = worst = second = 0
        gone: dict[int, ViewerStats] = {}
        k = 1
        while (now := time.monotonic()) < t0 + duration:
            if name == "churn":
                nxt = t0 + k * args.churn_period
                if now >= nxt:
                    k += 1
                    oldest = ids.pop(0)
                    gone.update(pool.stats([oldest]))
                    pool.remove([oldest])
                    leaves += 1
                    ids += pool.add(1)
                    joins += 1
                    continue
                time.sleep(min(nxt, t0 + duration) - now)
            else:
                time.sleep(min(1.0, t0 + duration - now))
                lags = broadcast_lag(app.server)
                if lags:
                    worst = max(worst, lags[0])
                    second = max(second, lags[1] if len(lags) > 1 else 0)
        t1 = time.monotonic()
        cpu = time.process_time() - cpu0
        stats = {**gone, **pool.stats()}
        lag = broadcast_lag(app.server)
        still = len(app.server.get_clients())
    finally:
        pool.close()
        app.close()

    wall, lat, ren = log.window(t0, t1)
    res.cycles = len(wall)
    res.rate_hz = len(wall) / (t1 - t0)
    res.latency_ms = _pct(1000 * lat, (50, 95, 100))
    edges = np.concatenate([[t0], wall, [t1]])
    gaps = np.diff(edges)
    res.gap_ms = _pct(1000 * np.diff(wall), (95, 100))
    res.watchdog_gaps = int(np.sum(np.diff(wall) > stall_limit))
    res.stalled = bool(len(gaps) and gaps.max() > args.stall_s)
    res.render_ms = float(1000 * ren.mean()) if len(ren) else math.nan
    res.cpu_cores = cpu / (t1 - t0)
    others = {i: s for i, s in stats.items() if i != slow_id}
    ages, deliveries, rates, fresh = [], [], [], []
    for i, s in others.items():
        # A churned viewer counts over the time it was connected within the window.
        start = max(t0, s.first_message_at if np.isfinite(s.first_message_at) else t0)
        end = min(t1, s.closed_at) if np.isfinite(s.closed_at) else t1
        span = end - start
        if i not in gone and span > 0:
            rates.append(s.messages / span)
            fresh.append(s.fresh / span)
        for received_at, t, delivery in s.samples:
            if t0 <= received_at < t1:
                ages.append(log.age(received_at, t))
                deliveries.append(delivery)
        if np.isfinite(s.closed_at) and s.closed_at < t1:
            res.notes.append(f"viewer {i} was closed by the server: {s.close_reason}")
    a = np.asarray(ages)
    a = a[np.isfinite(a)]
    res.msg_rate = (min(rates), float(np.mean(rates))) if rates else res.msg_rate
    res.fresh_rate = (min(fresh), float(np.mean(fresh))) if fresh else res.fresh_rate
    res.age_ms = _pct(1000 * a, (50, 95, 100))
    res.delivery_ms = _pct(1000 * np.asarray(deliveries), (50, 95, 100))
    res.logged, res.first_logged = counter.count, list(counter.first)
    during = [d - t0 for d in dropped if t0 <= d < t1]
    if name == "churn":
        res.notes.append(f"{joins} joins and {leaves} leaves ({args.churn_period:g} s apart); the server saw "
                         f"{len(during)} disconnects; {still} viewers connected at the end")
    else:
        res.notes.append(f"viewers the server disconnected during the phase: {len(during)}"
                         + (f" (at {', '.join(f'{d:.0f}' for d in during)} s)" if during else "")
                         + f"; {still} connected at the end")
    if name != "churn":
        res.notes.append(f"broadcast messages a connection's sender was behind (sampled every second): "
                         f"most behind {worst}, the next {second}; at the end {', '.join(map(str, lag[:3]))}"
                         f"{', ...' if len(lag) > 3 else ''}")
    return res


def _fmt3(v: tuple[float, ...]) -> str:
    return " / ".join(f"{x:.1f}" for x in v)


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}" if b and math.isfinite(a) and math.isfinite(b) else "-"


def report(results: list[PhaseResult], args: argparse.Namespace) -> None:
    print(f"viewers bench: demo ({args.scenario} first, the demo's tour), seed {args.seed}, method "
          f"{args.method or 'the config default'}, {args.minutes:g} min per phase after {args.warmup:g} s warm-up")
    for r in results:
        who = f"{r.viewers - 1} viewer(s) + 1 that stopped reading" if r.name == "slow" else f"{r.viewers} viewer(s)"
        print(f"  phase {r.name!r}: {who}, {r.duration_s:.0f} s")
        print(f"    agent: {r.cycles} cycles = {r.rate_hz:.2f} Hz; cycle latency p50/p95/max {_fmt3(r.latency_ms)} ms; "
              f"gap between cycles p95/max {_fmt3(r.gap_ms)} ms, {r.watchdog_gaps} over the watchdog's threshold"
              + ("  ** STALLED **" if r.stalled else ""))
        print(f"    server: dashboard render {r.render_ms:.1f} ms per update; process CPU {r.cpu_cores:.2f} cores "
              f"(agent + simulator + dashboard + viser)")
        print(f"    viewers: {r.msg_rate[0]:.1f} messages/s (lowest) / {r.msg_rate[1]:.1f} (mean); fresh updates/s "
              f"{r.fresh_rate[0]:.1f} (lowest) / {r.fresh_rate[1]:.1f} (mean); age of what they see p50/p95/max "
              f"{_fmt3(r.age_ms)} ms; viser send to receipt p50/p95/max {_fmt3(r.delivery_ms)} ms")
        print(f"    server log at WARNING or above: {r.logged}" + "".join(f"\n      {x}" for x in r.first_logged))
        for note in r.notes:
            print(f"    {note}")
    base = next((r for r in results if r.name == "one"), None)
    if base is None:
        return
    print("  ratios to phase 'one' (cycle rate; latency p50, p95, max; server CPU; viewer age p50, p95):")
    for r in results:
        if r is base:
            continue
        print(f"    {r.name:<6s} rate {_ratio(r.rate_hz, base.rate_hz)}; latency "
              f"{_ratio(r.latency_ms[0], base.latency_ms[0])}, {_ratio(r.latency_ms[1], base.latency_ms[1])}, "
              f"{_ratio(r.latency_ms[2], base.latency_ms[2])}; CPU {_ratio(r.cpu_cores, base.cpu_cores)}; "
              f"age {_ratio(r.age_ms[0], base.age_ms[0])}, {_ratio(r.age_ms[1], base.age_ms[1])}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=5.0, help="length of each phase's measurement")
    p.add_argument("--clients", type=int, default=10, help="viewers in the many, churn and slow phases")
    p.add_argument("--scenario", default="occlusion", help="the demo's first scenario")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--method", default=None, help="decision method (default: the config's)")
    p.add_argument("--churn-period", type=float, default=1.0, help="seconds between a leave+join in the churn phase")
    p.add_argument("--warmup", type=float, default=10.0, help="seconds after the viewers connect before measuring")
    p.add_argument("--stall-s", type=float, default=1.0,
                   help="no cycle for this long is an agent stall (exit status 1)")
    p.add_argument("--phases", nargs="+", choices=PHASES, default=list(PHASES))
    args = p.parse_args(argv)
    if args.clients < 2:
        p.error("--clients must be at least 2 (the slow phase has one stalled viewer beside the others)")

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.captureWarnings(True)   # viser warns (warnings module) when a message goes to a closed connection
    counter = LogCounter()
    logging.getLogger().addHandler(counter)
    hook = threading.excepthook

    def excepthook(a: threading.ExceptHookArgs) -> None:
        logging.getLogger("thread").error("uncaught in %s: %s: %s", a.thread.name if a.thread else "?",
                                          a.exc_type.__name__, a.exc_value)
        hook(a)

    threading.excepthook = excepthook
    results = []
    for name in args.phases:
        print(f"phase {name} ...", flush=True)
        results.append(run_phase(name, args, counter))
    report(results, args)
    stalled = [r.name for r in results if r.stalled]
    if stalled:
        print(f"the agent stalled (no cycle for {args.stall_s:g} s) in: {', '.join(stalled)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
