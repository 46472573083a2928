"""Soak test: the mixed scenario for 30 simulated minutes at maximum speed.

Prints the cycles run, resident memory at the start (after a warm-up) and at the end (both taken
after ``gc.collect()`` and glibc ``malloc_trim(0)``, so they measure live memory, not the
allocator's high-water mark; the C heap in use is printed beside them), the
largest and 99th-percentile cycle latency, and fails (exit status 1) when memory grew by more
than ``--max-growth`` (10 %). Episodes restart (simulator reset, agent reset, stop released)
whenever the scenario ends or the agent declares the target lost, so the agent object lives
for the whole soak, which is what a leak would show in.

    python bench/soak.py                       # 30 simulated minutes, scenario "mixed"
    python bench/soak.py --minutes 3 --log /tmp/soak.mcap

Figures are wall-clock measurements on a shared machine: expect noise.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tracker.agent import TrackerAgent  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.runner import AgentRunner  # noqa: E402


def _libc():
    import ctypes
    import ctypes.util

    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:  # pragma: no cover - not glibc
        return None


_LIBC = _libc()


def settle() -> None:
    """Collect garbage and hand free heap pages back to the OS (glibc ``malloc_trim``), so that the
    resident size measures live memory rather than the allocator's high-water mark."""
    gc.collect()
    if _LIBC is not None and hasattr(_LIBC, "malloc_trim"):
        _LIBC.malloc_trim(0)


def heap_in_use() -> int | None:
    """Bytes the C allocator has handed out and not got back (glibc ``mallinfo2``), or None."""
    import ctypes

    if _LIBC is None or not hasattr(_LIBC, "mallinfo2"):
        return None

    class MallInfo2(ctypes.Structure):
        _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                   "fsmblks", "uordblks", "fordblks", "keepcost")]

    _LIBC.mallinfo2.restype = MallInfo2
    m = _LIBC.mallinfo2()
    return int(m.uordblks + m.hblkhd)


def rss_bytes() -> int:
    try:
        import psutil

        return int(psutil.Process(os.getpid()).memory_info().rss)
    except ImportError:  # pragma: no cover - psutil is in the venv
        with open(f"/proc/{os.getpid()}/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="mixed")
    p.add_argument("--minutes", type=float, default=30.0, help="simulated minutes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--method", default=None, help="despot, pomcp, greedy or passive (default: config)")
    p.add_argument("--config", type=Path, default=None, help="TOML configuration")
    p.add_argument("--warmup-s", type=float, default=60.0, help="simulated seconds before the start memory is taken")
    p.add_argument("--max-growth", type=float, default=0.10, help="allowed relative RSS growth")
    p.add_argument("--log", type=Path, default=None, help="also write a run log (MCAP) to this file")
    p.add_argument("--tracemalloc", action="store_true",
                   help="also trace Python allocations from the warm-up on (slow) and print the largest growth")
    args = p.parse_args(argv)

    from hsr_bridge.sim import SimulatedHSR

    config = TrackerConfig.load(args.config) if args.config else TrackerConfig()
    sim = SimulatedHSR(None, args.scenario, config, seed=args.seed)
    agent = TrackerAgent(config, world=sim.world.world_map(), seed=args.seed, method=args.method)
    runner = AgentRunner(sim, agent)
    writer = None
    if args.log is not None:
        from hsr_bridge.runlog import RunLogWriter, make_listener

        writer = RunLogWriter(args.log, config=config, metadata={"scenario": args.scenario, "seed": str(args.seed)})
        runner.add_listener(make_listener(writer, agent=agent, ground_truth=sim.ground_truth))

    total_s = args.minutes * 60.0
    rss0 = rss_bytes()
    rss_warm, heap_warm = None, None
    rss_half, heap_half = None, None
    # Preallocated, so that the soak's own bookkeeping does not grow the heap it measures.
    capacity = int(total_s * config.camera.perception_rate * 1.2) + 1000
    latencies = np.full(capacity, np.nan)  # written now: its pages count from the start
    cycle_wall = np.full(capacity, np.nan)
    sim_elapsed = 0.0
    episode, episodes_failed = 0, 0
    episode_t0 = sim.time
    next_report = 60.0
    wall0 = time.perf_counter()
    cycles = 0
    elapsed = 0.0
    while elapsed < total_s:
        c0 = time.perf_counter()
        snap = runner.cycle()
        wall_c = time.perf_counter() - c0
        if snap is None:
            continue
        if cycles < capacity:
            latencies[cycles], cycle_wall[cycles] = snap.cycle_latency_s, wall_c
        cycles += 1
        if not np.all(np.isfinite(snap.context_belief)):
            print(f"FAIL: NaN in the context belief at cycle {cycles}", file=sys.stderr)
            return 1
        elapsed = sim_elapsed + (sim.time - episode_t0)
        if rss_warm is None and elapsed >= args.warmup_s:
            settle()
            rss_warm, heap_warm = rss_bytes(), heap_in_use()
            if args.tracemalloc:
                import tracemalloc

                tracemalloc.start(8)
                trace0 = tracemalloc.take_snapshot()
        if rss_half is None and elapsed >= total_s / 2:
            settle()
            rss_half, heap_half = rss_bytes(), heap_in_use()
        if elapsed >= next_report:
            settle()
            heap = heap_in_use()
            print(f"  {elapsed / 60:5.1f} sim min  {cycles:6d} cycles  rss {rss_bytes() / 2**20:7.1f} MiB  "
                  f"heap {'?' if heap is None else f'{heap / 2**20:7.1f} MiB'}  "
                  f"wall {time.perf_counter() - wall0:6.0f} s", flush=True)
            next_report += 60.0
        if snap.failed or sim.done:
            episodes_failed += int(snap.failed)
            sim_elapsed = elapsed
            episode += 1
            sim.reset(seed=args.seed + episode)
            agent.reset()
            agent.resume()
            episode_t0 = sim.time
    wall = time.perf_counter() - wall0
    if writer is not None:
        writer.close()
    settle()
    rss1, heap1 = rss_bytes(), heap_in_use()
    base = rss_warm if rss_warm is not None else rss0
    growth = (rss1 - base) / base
    lat = latencies[: min(cycles, capacity)]
    cw = cycle_wall[: min(cycles, capacity)]
    print(f"soak: scenario {args.scenario!r}, seed {args.seed}, method {agent.method}")
    print(f"simulated {elapsed / 60:.1f} min in {wall:.0f} s wall ({elapsed / wall:.1f}x real time); "
          f"{episode + 1} episodes, {episodes_failed} ended by failure")
    print(f"cycles run:              {cycles}")
    print(f"memory at start:         {rss0 / 2**20:.1f} MiB (process start), "
          f"{base / 2**20:.1f} MiB (after {args.warmup_s:.0f} s warm-up)")
    print(f"memory at end:           {rss1 / 2**20:.1f} MiB  (growth {100 * growth:+.1f} % of the warm-up figure)")
    if rss_half:
        half = f", C heap {100 * (heap1 - heap_half) / heap_half:+.1f} %" if heap_half and heap1 else ""
        print(f"second half alone:       RSS {rss_half / 2**20:.1f} -> {rss1 / 2**20:.1f} MiB "
              f"({100 * (rss1 - rss_half) / rss_half:+.1f} %{half}); a steady leak grows here as much as before")
    if heap_warm and heap1:
        print(f"C heap in use:           {heap_warm / 2**20:.1f} MiB after warm-up -> {heap1 / 2**20:.1f} MiB at end "
              f"({100 * (heap1 - heap_warm) / heap_warm:+.1f} %)")
    if lat.size:
        print(f"largest cycle latency:   {lat.max() * 1e3:.1f} ms agent step, {cw.max() * 1e3:.1f} ms with simulator "
              f"(p99 {np.percentile(lat, 99) * 1e3:.1f} ms, median {np.median(lat) * 1e3:.1f} ms)")
    if args.tracemalloc and rss_warm is not None:
        import tracemalloc

        trace1 = tracemalloc.take_snapshot()
        diff = trace1.compare_to(trace0, "traceback")
        total = sum(d.size_diff for d in diff)
        print(f"Python allocations:      {total / 2**20:+.2f} MiB live since the warm-up; largest growth:")
        for d in diff[:5]:
            print(f"    {d.size_diff / 1024:+8.1f} KiB  {d.count_diff:+6d} blocks  {d.traceback[-1]}")
    ok = growth <= args.max_growth
    print(f"memory growth {'within' if ok else 'ABOVE'} {100 * args.max_growth:.0f} %: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
