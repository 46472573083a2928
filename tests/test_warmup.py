"""The compiled code is loaded before a run: the agent's first cycle must not compile or load it."""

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
