"""Soak test: the mixed scenario for a long simulated run (30 minutes by default) at maximum speed.

Prints, per 10-minute window of simulated time, the largest and the 99th-percentile cycle (wall time of
``runner.cycle()``: simulator, agent step and listeners, the run log's included, which is what the
watchdog's ``safety.cycle_stall_s`` of 0.3 s bounds; the agent step alone beside it), the CPU time of
the window's largest cycle, of its thread and of the whole process (a cycle whose wall time is far
above both waited for a core: load from other processes, not work of its own; one far above its
thread's CPU time alone waited for another thread of the process, such as the run log's flush) and
how many cycles exceeded the watchdog's threshold.

Memory: resident size (after ``gc.collect()`` and glibc ``malloc_trim(0)``, so that it measures live
memory rather than the allocator's high-water mark; the C heap in use beside it) is sampled every
simulated minute; the memory slope is a least-squares line through the samples of the last hour (the
last half of a run shorter than two hours), in MiB per simulated hour and per wall hour. With
``--tracemalloc``, Python allocations are traced over that same stretch (or the last
``--trace-minutes``) and the largest growth sites (a snapshot diff between its start and the end, by
allocation line) are printed; tracing is off by default because it slows every allocation (a traced
simulated minute took about 13 times as long with 8 frames of traceback, several times with the one
frame kept now) and so distorts the cycle figures of the traced stretch: run it separately.

With ``--log``, the run log is written with rotation on (:class:`hsr_bridge.runlog.RunLogOptions`:
a new part at ``--log-part-mib`` or ``--log-part-min`` minutes of log time), and its size per
simulated hour, its parts and the largest part are printed.

Before its first cycle the soak prepares the process as ``AgentRunner.start`` does
(:meth:`tracker.AgentRunner.prepare`: the compiled code loaded, the start-up heap frozen out of the
garbage collector). The collector's passes are timed per generation (count, largest, total), since a
full pass lands inside whichever cycle happens to be running.

Episodes restart (simulator reset, agent reset, stop released) whenever the scenario ends or the
agent declares the target lost, so the agent object lives for the whole soak, which is what a leak
would show in. Fails (exit status 1) when memory grew by more than ``--max-growth`` (10 %) from the
warm-up, or when a belief holds a NaN.

    python bench/soak.py                                        # 30 simulated minutes, scenario "mixed"
    python bench/soak.py --minutes 120 --log /tmp/soak/run.mcap # two hours, with a rotated run log
    python bench/soak.py --minutes 25 --tracemalloc --trace-minutes 10   # growth sites of the last 10 min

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

WINDOW_S = 600.0
"""Simulated seconds per reported window of cycle latencies."""
SAMPLE_S = 60.0
"""Simulated seconds between memory (and run-log size) samples."""
FIT_S = 3600.0
"""The memory slope is fitted over the last this many simulated seconds (or the last half of a shorter run)."""
HOUR_S = 3600.0
MIB = 2 ** 20
TOP_SITES = 8
"""How many tracemalloc growth sites are printed."""
TRACE_FRAMES = 1
"""Frames of traceback tracemalloc keeps per allocation: the allocation site alone (more frames cost far more time)."""


def _libc():
    import ctypes
    import ctypes.util

    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:  # pragma: no cover - not glibc
        return None


_LIBC = _libc()


def settle(collector: "CollectorClock | None" = None) -> None:
    """Collect garbage and hand free heap pages back to the OS (glibc ``malloc_trim``), so that the
    resident size measures live memory rather than the allocator's high-water mark. The collection
    is the soak's own, so ``collector`` does not count it."""
    if collector is not None:
        collector.counting = False
    gc.collect()
    if collector is not None:
        collector.counting = True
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


def rss_split() -> tuple[int, int] | None:
    """(anonymous, file-backed) resident bytes (``RssAnon``, ``RssFile`` + ``RssShmem`` of
    /proc/self/status), or None off Linux: growth of the file-backed part is code and data of
    libraries paged in as new code paths run (reclaimable, shared), not live memory of this process."""
    try:
        with open("/proc/self/status") as f:
            kb = {k: int(v.split()[0]) for k, v in (line.split(":", 1) for line in f) if k.startswith("Rss")}
        return kb["RssAnon"] * 1024, (kb["RssFile"] + kb.get("RssShmem", 0)) * 1024
    except (OSError, KeyError, ValueError):
        return None


def slope_per_hour(x_s: np.ndarray, y_bytes: np.ndarray) -> float:
    """Least-squares slope of ``y`` (bytes) against ``x`` (seconds), in MiB per hour; NaN for fewer than 2 points."""
    if len(x_s) < 2 or np.ptp(x_s) <= 0:
        return float("nan")
    return float(np.polyfit(x_s, y_bytes, 1)[0]) * HOUR_S / MIB


class CollectorClock:
    """Times every pass of Python's cyclic garbage collector, per generation (``gc.callbacks``)."""

    def __init__(self) -> None:
        self.count = np.zeros(3, np.int64)
        self.largest = np.zeros(3)
        self.total = np.zeros(3)
        self._t0 = 0.0
        self.counting = True

    def __call__(self, phase: str, info: dict) -> None:
        if not self.counting:
            return
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        g, dt = info["generation"], time.perf_counter() - self._t0
        self.count[g] += 1
        self.total[g] += dt
        self.largest[g] = max(self.largest[g], dt)

    def summary(self) -> str:
        return "; ".join(f"generation {g}: {self.count[g]} passes, largest {self.largest[g] * 1e3:.1f} ms, "
                         f"total {self.total[g]:.1f} s" for g in range(3))


def print_windows(elapsed: np.ndarray, wall: np.ndarray, step: np.ndarray, cpu: np.ndarray, proc: np.ndarray,
                  stall_s: float) -> None:
    """The per-window table of cycle latencies."""
    print(f"cycles per {WINDOW_S / 60:.0f}-minute window (wall time of a whole cycle; the agent step alone in brackets; "
          f"CPU time of the largest cycle, its thread / the process; the most CPU time any cycle took; cycles over "
          f"the watchdog's {stall_s:.1f} s):")
    print("    window (sim min)   cycles   largest (step)         p99 (step)          largest's CPU       most CPU   > "
          f"{stall_s:.1f} s")
    n_windows = int(np.ceil(elapsed.max() / WINDOW_S)) if elapsed.size else 0
    for w in range(n_windows):
        sel = (elapsed >= w * WINDOW_S) & (elapsed < (w + 1) * WINDOW_S)
        if not sel.any():
            continue
        ww, ss, cc, pp = wall[sel], step[sel], cpu[sel], proc[sel]
        i = int(np.argmax(ww))
        print(f"    {w * WINDOW_S / 60:5.0f}-{(w + 1) * WINDOW_S / 60:<5.0f}       {sel.sum():7d}   "
              f"{ww[i] * 1e3:6.1f} ms ({ss.max() * 1e3:5.1f})   {np.percentile(ww, 99) * 1e3:6.1f} ms "
              f"({np.percentile(ss, 99) * 1e3:5.1f})   {cc[i] * 1e3:5.1f} / {pp[i] * 1e3:5.1f} ms   "
              f"{cc.max() * 1e3:6.1f} ms   {int((ww > stall_s).sum()):4d}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="mixed")
    p.add_argument("--minutes", type=float, default=30.0, help="simulated minutes (default 30)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--method", default=None, help="despot, pomcp, greedy or passive (default: config)")
    p.add_argument("--config", type=Path, default=None, help="TOML configuration")
    p.add_argument("--warmup-s", type=float, default=60.0, help="simulated seconds before the start memory is taken")
    p.add_argument("--max-growth", type=float, default=0.10, help="allowed relative RSS growth")
    p.add_argument("--log", type=Path, default=None, help="also write a run log (MCAP, rotated) to this base path")
    p.add_argument("--log-part-mib", type=float, default=None, help="run log part size limit (default: RunLogOptions)")
    p.add_argument("--log-part-min", type=float, default=None,
                   help="run log part duration limit, minutes of log time (default: RunLogOptions)")
    p.add_argument("--tracemalloc", action="store_true",
                   help="trace Python allocations at the end of the run and print the largest growth sites "
                        "(slows cycles several times over: see --trace-minutes)")
    p.add_argument("--trace-minutes", type=float, default=None,
                   help="with --tracemalloc, trace the last this many simulated minutes (default: the fitted stretch, "
                        "the last hour or the last half)")
    args = p.parse_args(argv)
    if not args.minutes > 0:
        print(f"soak: --minutes must be > 0, got {args.minutes}", file=sys.stderr)
        return 2

    from hsr_bridge.sim import SimulatedHSR

    config = TrackerConfig.load(args.config) if args.config else TrackerConfig()
    sim = SimulatedHSR(None, args.scenario, config, seed=args.seed)
    agent = TrackerAgent(config, world=sim.world.world_map(), seed=args.seed, method=args.method)
    runner = AgentRunner(sim, agent)
    writer = None
    if args.log is not None:
        import dataclasses

        from hsr_bridge.runlog import RunLogOptions, RunLogWriter, make_listener

        opts = RunLogOptions()
        if args.log_part_mib is not None:
            opts = dataclasses.replace(opts, part_max_bytes=int(args.log_part_mib * MIB))
        if args.log_part_min is not None:
            opts = dataclasses.replace(opts, part_max_s=args.log_part_min * 60.0)
        args.log.parent.mkdir(parents=True, exist_ok=True)
        writer = RunLogWriter(args.log, config=config, options=opts,
                              metadata={"scenario": args.scenario, "seed": str(args.seed)})
        runner.add_listener(make_listener(writer, agent=agent, ground_truth=sim.ground_truth))

    total_s = args.minutes * 60.0
    fit_s = min(FIT_S, total_s / 2)
    trace_s = fit_s if args.trace_minutes is None else min(args.trace_minutes * 60.0, total_s)
    stall_s = config.safety.cycle_stall_s
    runner.prepare()  # as AgentRunner.start: compiled code loaded, start-up heap frozen
    collector = CollectorClock()
    gc.callbacks.append(collector)
    rss0 = rss_bytes()
    rss_warm, heap_warm, split_warm = None, None, None
    # Preallocated, so that the soak's own bookkeeping does not grow the heap it measures.
    capacity = int(total_s * config.camera.perception_rate * 1.2) + 1000
    lat_step = np.full(capacity, np.nan)  # written now: its pages count from the start
    lat_wall = np.full(capacity, np.nan)
    lat_cpu = np.full(capacity, np.nan)
    lat_proc = np.full(capacity, np.nan)
    at = np.full(capacity, np.nan)
    n_samples = int(total_s / SAMPLE_S) + 2
    samples = np.full((n_samples, 5), np.nan)   # elapsed sim s, wall s, RSS, C heap, run log bytes
    n_sampled = 0
    tracing = False
    trace0 = None
    sim_elapsed = 0.0
    episode, episodes_failed = 0, 0
    episode_t0 = sim.time
    next_sample = SAMPLE_S
    seen_modules = set(sys.modules)
    wall0 = time.perf_counter()
    cycles = 0
    elapsed = 0.0
    while elapsed < total_s:
        c0, cpu0, proc0 = time.perf_counter(), time.thread_time(), time.process_time()
        snap = runner.cycle()
        wall_c, cpu_c, proc_c = time.perf_counter() - c0, time.thread_time() - cpu0, time.process_time() - proc0
        if snap is None:
            continue
        elapsed = sim_elapsed + (sim.time - episode_t0)
        if cycles < capacity:
            lat_step[cycles], lat_wall[cycles], at[cycles] = snap.cycle_latency_s, wall_c, elapsed
            lat_cpu[cycles], lat_proc[cycles] = cpu_c, proc_c
        cycles += 1
        if not np.all(np.isfinite(snap.context_belief)):
            print(f"FAIL: NaN in the context belief at cycle {cycles}", file=sys.stderr)
            return 1
        if rss_warm is None and elapsed >= args.warmup_s:
            settle(collector)
            rss_warm, heap_warm, split_warm = rss_bytes(), heap_in_use(), rss_split()
        if args.tracemalloc and not tracing and elapsed >= total_s - trace_s:
            import tracemalloc

            settle(collector)
            tracemalloc.start(TRACE_FRAMES)
            trace0, tracing = tracemalloc.take_snapshot(), True
        if elapsed >= next_sample:
            settle(collector)
            heap = heap_in_use()
            rss = rss_bytes()
            log_bytes = writer.bytes_written() if writer is not None else np.nan
            if n_sampled < n_samples:
                samples[n_sampled] = (elapsed, time.perf_counter() - wall0, rss, np.nan if heap is None else heap, log_bytes)
                n_sampled += 1
            split = rss_split()
            modules = set(sys.modules)
            new_modules = sorted(modules - seen_modules)
            seen_modules = modules
            print(f"  {elapsed / 60:5.1f} sim min  {cycles:6d} cycles  rss {rss / MIB:7.1f} MiB  "
                  + ("" if split is None else f"(anon {split[0] / MIB:.1f}, file {split[1] / MIB:.1f})  ")
                  + f"heap {'?' if heap is None else f'{heap / MIB:7.1f} MiB'}  "
                  f"wall {time.perf_counter() - wall0:6.0f} s"
                  + ("" if writer is None else f"  log {log_bytes / MIB:7.1f} MiB in {len(writer.parts)} part(s)")
                  + (f"  first imported: {', '.join(new_modules[:6])}{' ...' if len(new_modules) > 6 else ''}"
                     if new_modules and n_sampled > 1 else ""),
                  flush=True)
            next_sample += SAMPLE_S
        if snap.failed or sim.done:
            episodes_failed += int(snap.failed)
            sim_elapsed = elapsed
            episode += 1
            sim.reset(seed=args.seed + episode)
            agent.reset()
            agent.resume()
            episode_t0 = sim.time
    wall = time.perf_counter() - wall0
    trace1 = None
    if tracing:
        import tracemalloc

        settle(collector)
        trace1 = tracemalloc.take_snapshot()
        tracemalloc.stop()
    settle(collector)
    rss1, heap1, split1 = rss_bytes(), heap_in_use(), rss_split()
    base = rss_warm if rss_warm is not None else rss0
    growth = (rss1 - base) / base
    n = min(cycles, capacity)
    print(f"soak: scenario {args.scenario!r}, seed {args.seed}, method {agent.method}")
    print(f"simulated {elapsed / 60:.1f} min in {wall:.0f} s wall ({elapsed / wall:.1f}x real time); "
          f"{episode + 1} episodes, {episodes_failed} ended by failure; {cycles} cycles")
    if n:
        print_windows(at[:n], lat_wall[:n], lat_step[:n], lat_cpu[:n], lat_proc[:n], stall_s)
        over = lat_wall[:n] > stall_s
        print(f"whole run: largest cycle {lat_wall[:n].max() * 1e3:.1f} ms (agent step {lat_step[:n].max() * 1e3:.1f} ms, "
              f"most CPU time of a cycle {lat_cpu[:n].max() * 1e3:.1f} ms), "
              f"p99 {np.percentile(lat_wall[:n], 99) * 1e3:.1f} ms, median {np.median(lat_wall[:n]) * 1e3:.1f} ms; "
              f"{int(over.sum())} cycles over {stall_s:.1f} s"
              + (f" (median: {np.median(lat_wall[:n][over]) * 1e3:.0f} ms wall, {np.median(lat_cpu[:n][over]) * 1e3:.0f} ms "
                 f"CPU of the thread, {np.median(lat_proc[:n][over]) * 1e3:.0f} ms of the process)" if over.any() else ""))
    print(f"garbage collector ({gc.get_freeze_count()} objects frozen at start): {collector.summary()}")
    print(f"memory at start:         {rss0 / MIB:.1f} MiB (process start), "
          f"{base / MIB:.1f} MiB (after {args.warmup_s:.0f} s warm-up)")
    print(f"memory at end:           {rss1 / MIB:.1f} MiB  (growth {100 * growth:+.1f} % of the warm-up figure)")
    if split_warm and split1:
        print(f"  of which anonymous:     {split_warm[0] / MIB:.1f} -> {split1[0] / MIB:.1f} MiB "
              f"({100 * (split1[0] - split_warm[0]) / split_warm[0]:+.1f} %); file-backed (libraries' pages): "
              f"{split_warm[1] / MIB:.1f} -> {split1[1] / MIB:.1f} MiB")
    if heap_warm and heap1:
        print(f"C heap in use:           {heap_warm / MIB:.1f} MiB after warm-up -> {heap1 / MIB:.1f} MiB at end "
              f"({100 * (heap1 - heap_warm) / heap_warm:+.1f} %)")
    s = samples[:n_sampled]
    last = s[s[:, 0] >= elapsed - fit_s]
    if len(last) >= 2:
        print(f"memory slope, last {fit_s / 60:.0f} simulated min ({len(last)} samples, least squares): "
              f"RSS {slope_per_hour(last[:, 0], last[:, 2]):+.2f} MiB per simulated hour "
              f"({slope_per_hour(last[:, 1], last[:, 2]):+.2f} per wall hour), C heap "
              f"{slope_per_hour(last[:, 0], last[:, 3]):+.2f} MiB per simulated hour")
    if trace1 is not None:
        diff = trace1.compare_to(trace0, "lineno")
        total = sum(d.size_diff for d in diff)
        print(f"Python allocations over the last {trace_s / 60:g} simulated min (tracemalloc): {total / MIB:+.2f} MiB live; "
              f"largest growth sites:")
        for d in diff[:TOP_SITES]:
            print(f"    {d.size_diff / 1024:+9.1f} KiB  {d.count_diff:+7d} blocks  {d.traceback[0]}")
    if writer is not None:
        writer.close()
        _print_log(writer, s, elapsed)
    ok = growth <= args.max_growth
    print(f"memory growth {'within' if ok else 'ABOVE'} {100 * args.max_growth:.0f} %: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


def _print_log(writer, samples: np.ndarray, elapsed: float) -> None:
    """The run log's size per simulated hour, its parts and the largest part."""
    total = writer.bytes_written()
    sizes = [pp.stat().st_size for pp in writer.parts if pp.exists()]
    opts = writer.options
    print(f"run log: {total / MIB:.1f} MiB in {len(writer.parts)} part(s) "
          f"(rotation at {opts.part_max_bytes / MIB:g} MiB or {opts.part_max_s / 60:g} min of log time); "
          f"largest part {max(sizes, default=0) / MIB:.1f} MiB; "
          f"{total / MIB * HOUR_S / max(elapsed, 1e-9):.1f} MiB per simulated hour on average")
    prev_bytes, prev_s, h = 0.0, 0.0, 1
    for i, row in enumerate(samples):
        if row[0] >= h * HOUR_S or i == len(samples) - 1:
            print(f"    simulated minutes {prev_s / 60:.0f}-{row[0] / 60:.0f}: {(row[4] - prev_bytes) / MIB:.1f} MiB")
            prev_bytes, prev_s, h = row[4], row[0], h + 1
    for pp, size in zip(writer.parts, sizes):
        print(f"    {pp.name}: {size / MIB:.1f} MiB")
    print(f"    {writer.cycles} cycles logged; read back as one run by `activetrack metrics {writer.path}`")


if __name__ == "__main__":
    sys.exit(main())
