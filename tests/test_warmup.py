"""The process is prepared before a run: the agent's first cycle must not compile or load the compiled
code, and the start-up heap is frozen out of the garbage collector's passes."""

import subprocess
import sys
import textwrap

CHECK = textwrap.dedent("""
    import numba
    from tracker import _context_kernels, _visibility, motion
    from tracker.warmup import warm_up

    kernels = [getattr(m, n) for m in (_visibility, _context_kernels, motion) for n in dir(m)
               if isinstance(getattr(m, n), numba.core.registry.CPUDispatcher)]
    warm_up()
    before = {k.__name__: len(k.signatures) for k in kernels}
    from hsr_bridge.evaluation import run_trial, with_budget
    from tracker.config import TrackerConfig
    run_trial("occlusion", "despot", 0, config=with_budget(TrackerConfig(), "trials"), duration_s=20.0)
    after = {k.__name__: len(k.signatures) for k in kernels}
    new = {name: after[name] - before[name] for name in after if after[name] != before[name]}
    print("kernels", len(kernels), "used", sum(1 for v in before.values() if v), "new", new)
""")


def test_warm_up_loads_every_compiled_specialisation_a_run_uses():
    """In a fresh process: after warm_up(), 20 s of a tracked, occluded target with planner
    decisions compile (or load) no further specialisation of the tracker's compiled functions."""
    out = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    line = out.stdout.strip().splitlines()[-1]
    assert line.endswith("new {}"), line
    used = int(line.split()[3])
    assert used >= 5  # visibility, hidden, cloud box, depth, keep_in_world, step, default policy


FREEZE = textwrap.dedent("""
    import gc
    from hsr_bridge.sim import SimulatedHSR
    from tracker.agent import TrackerAgent
    from tracker.config import TrackerConfig
    from tracker.runner import AgentRunner

    config = TrackerConfig()
    sim = SimulatedHSR(None, "occlusion", config, seed=0)
    runner = AgentRunner(sim, TrackerAgent(config, world=sim.world.world_map(), seed=0), watchdog=False)
    gc.collect()
    before = len(gc.get_objects())
    runner.start()
    frozen, left = gc.get_freeze_count(), len(gc.get_objects())
    runner.stop()
    print("tracked", before, "frozen", frozen, "left", left)
""")


def test_start_freezes_the_start_up_heap_out_of_the_collectors_passes():
    """In a fresh process: AgentRunner.start leaves the objects alive before it (modules, config,
    agent, world) to no pass of the cyclic garbage collector, which would otherwise visit them all
    (about 120,000, 60-90 ms a pass) inside some cycle."""
    out = subprocess.run([sys.executable, "-c", FREEZE], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    _, before, _, frozen, _, left = out.stdout.split()[-6:]
    before, frozen, left = int(before), int(frozen), int(left)
    assert before > 50_000  # the imports alone
    assert frozen >= 0.9 * before
    assert left < 0.1 * before
