"""Server-side cost of the live dashboard per agent cycle, at 2,000 particles, against the cycle period.

    python bench/dashboard.py [--cycles 100] [--scenario occlusion] [--clients 1] [--method despot]

1. Runs the simulator (lab world, occlusion scenario) and the real agent inline for ``--cycles``
   cycles and keeps every (snapshot, frame, ground truth), timing the agent's own cycle.
2. Builds the dashboard on a viser server with ``--clients`` raw websocket clients connected (they
   receive and discard every message, so the server really serialises and sends), and times
   ``Dashboard.render`` for each kept cycle twice: throttled as live (plots/image/metrics at their
   periods) and forced (everything refreshed every cycle, the worst case).

Prints milliseconds per cycle (mean, p95) and the ratios to the agent cycle period
(1 / camera.perception_rate) and to the agent's own compute, the bytes sent per cycle, and the
process CPU time per cycle over all threads (an upper bound that includes viser's asyncio encoding
and the in-process sink clients). The machine is shared: figures are
noisy; rerun and compare ratios rather than absolute numbers.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _sink_clients(url: str, n: int, stop: threading.Event, received: list[int]) -> list[threading.Thread]:
    """n websocket clients that speak viser's subprotocol and drop what they receive (bytes counted)."""
    import viser
    from websockets.sync.client import connect

    def run() -> None:
        with connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
            received.append(0)
            while not stop.is_set():
                try:
                    received[0] += len(ws.recv(timeout=0.2))
                except TimeoutError:
                    continue
                except Exception:  # noqa: BLE001 - server gone
                    return

    threads = [threading.Thread(target=run, daemon=True) for _ in range(n)]
    for t in threads:
        t.start()
    return threads


def _stats(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs) * 1000.0
    return float(a.mean()), float(np.percentile(a, 95))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cycles", type=int, default=100)
    p.add_argument("--scenario", default="occlusion")
    p.add_argument("--clients", type=int, default=1)
    p.add_argument("--method", default=None)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    import viser

    from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
    from tracker.agent import TrackerAgent
    from tracker.config import TrackerConfig
    from webui.dashboard import Dashboard

    config = TrackerConfig()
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
    stop = threading.Event()
    received: list[int] = []
    _sink_clients(f"ws://127.0.0.1:{server.get_port()}", args.clients, stop, received)
    deadline = time.monotonic() + 10
    while len(received) < args.clients and time.monotonic() < deadline:
        time.sleep(0.05)
    n_clients = len(received)
    dash = Dashboard(server, None, config=config, world_map=world.world_map(), meshes=world.meshes(),
                     mode="replay", with_truth=True)
    period = 1.0 / config.camera.perception_rate
    results = {}
    traffic, cpu = {}, {}
    for label, force in (("live (throttled panels)", False), ("forced (every panel, every cycle)", True)):
        dash.clear_history()
        bytes0 = received[0] if received else 0
        cpu0 = time.process_time()
        times = []
        for snap, frame, truth in kept:
            start = time.perf_counter()
            dash.record(snap, truth)
            times.append(dash.render(snap, frame, truth, force=force))
            # Pace like the live loop (one cycle per perception period): the throttled panels use wall time.
            time.sleep(max(0.0, period - (time.perf_counter() - start)))
        results[label] = times
        time.sleep(0.5)
        cpu[label] = (time.process_time() - cpu0) / len(kept)
        traffic[label] = ((received[0] if received else 0) - bytes0) / len(kept)
    stop.set()
    server.stop()

    a_mean, a_p95 = _stats(agent_s)
    print(f"dashboard bench: {args.cycles} cycles of {args.scenario}, {n_particles} particles, "
          f"{n_clients} websocket client(s), method {agent.method}")
    print(f"  agent cycle period (1/perception_rate): {1000 * period:.1f} ms")
    print(f"  agent compute per cycle:                mean {a_mean:.1f} ms, p95 {a_p95:.1f} ms")
    for label, times in results.items():
        m, p95 = _stats(times)
        print(f"  dashboard {label:<34s} mean {m:.1f} ms, p95 {p95:.1f} ms  "
              f"= {m / (1000 * period):.2f} of the period, {m / a_mean:.2f} x the agent's compute, "
              f"{traffic[label] / 1024:.0f} KiB/cycle to the first client")
        print(f"      process CPU per cycle, all threads (render + viser's encoding/sending + the sink client): "
              f"{1000 * cpu[label]:.1f} ms = {cpu[label] / period:.2f} of one core")
    print("  (server side only: handle assignments, encoding and queueing to the clients; noisy shared machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
