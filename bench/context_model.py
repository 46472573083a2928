"""Learned context belief benchmark: one cycle of :class:`tracker.context_learned.LearnedContext` on one core.

Prints the median and 99th percentile per cycle of the network step alone and of the whole
belief step (the inputs, with the naive-Bayes posterior run alongside, + the network + the
floor), against the issue's budget of 1 ms. Needs torch (the ``learn`` extra) and the committed
model assets/models/context_gru.pt.

    python bench/context_model.py [--cycles N]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from tracker.config import TrackerConfig  # noqa: E402
from tracker.context_learned import ContextSignals, LearnedContext, load_context_model, require_torch  # noqa: E402
from tracker.types import Action  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cycles", type=int, default=3000)
    args = p.parse_args()
    torch = require_torch()
    torch.set_num_threads(1)
    config = TrackerConfig()
    model = load_context_model(config=config)
    rng = np.random.default_rng(0)
    clock = {"t": 0.0}
    belief = LearnedContext(model, config, lambda: ContextSignals(t=clock["t"], last_seen_t=0.0, status="running", spread=0.4))
    inputs = [(np.array([float(rng.random() < 0.5), rng.integers(0, 2), rng.integers(0, 2), rng.integers(0, 2)]),
               Action(int(rng.integers(0, 3))), bool(rng.random() < 0.1), 2.0, float(rng.uniform(0.8, 1.0)))
              for _ in range(args.cycles)]
    step_s, net_s = [], []
    x = torch.zeros(1, 1, len(model.mean))
    h = None
    with torch.inference_mode():
        for k, (theta, action, completed, distance, in_view) in enumerate(inputs):
            clock["t"] = 0.1 * k
            t0 = time.perf_counter()
            belief.step(theta, action, completed, distance if theta[0] else None, None if theta[0] else in_view)
            t1 = time.perf_counter()
            _, h = model.network(x, h)
            t2 = time.perf_counter()
            step_s.append(t1 - t0)
            net_s.append(t2 - t1)
    params = sum(q.numel() for q in model.network.parameters())
    print(f"learned context belief, {params} parameters, torch {torch.__version__}, 1 thread, {args.cycles} cycles")
    for name, v in (("network step", net_s), ("belief step (inputs + Bayes alongside + network)", step_s)):
        v = np.asarray(v[100:]) * 1e3
        print(f"  {name:50s} median {np.median(v):.3f} ms  p99 {np.percentile(v, 99):.3f} ms  (budget 1 ms)")


if __name__ == "__main__":
    main()
