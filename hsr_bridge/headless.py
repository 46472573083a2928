"""``activetrack sim``: one simulated episode, headless, with a printed summary of what happened."""

from __future__ import annotations

import json

from tracker._cli import CommandParser, positive_seconds, seed
from tracker.config import TrackerConfig
from tracker.context_learned import add_context_option, apply_context_option
from tracker.decision import METHODS

from .evaluation import run_trial
from .sim import PROFILE_NAMES


def main(argv: list[str] | None = None) -> int:
    parser = CommandParser(prog="activetrack sim", description=__doc__)
    parser.add_argument("--scenario", default="occlusion", help="scenario name or file (assets/scenarios)")
    parser.add_argument("--method", default="despot", choices=METHODS, help="decision method")
    parser.add_argument("--seed", type=seed, default=0, help="seeds the simulator, the agent and the planner")
    parser.add_argument("--duration", type=positive_seconds, help="simulated seconds (default: the scenario's)")
    parser.add_argument("--config", help="TOML configuration file (default: paper defaults)")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    parser.add_argument("--sensing", choices=PROFILE_NAMES, default=PROFILE_NAMES[0],
                        help="simulated sensing: realistic or ideal (the filter's own sensor model)")
    add_context_option(parser, compare=True)
    args = parser.parse_args(argv)
    config = apply_context_option(TrackerConfig.load(args.config) if args.config else TrackerConfig(), args.context,
                                  compare=args.compare_context)
    r = run_trial(args.scenario, args.method, args.seed, config=config, duration_s=args.duration, sensing=args.sensing)
    if args.json:
        print(json.dumps({"scenario": r.scenario, "method": r.method, "seed": r.seed, **r.metrics, "loss_events": r.events}, indent=1))
        return 0
    m = r.metrics
    print(f"{r.scenario} / {r.method} / seed {r.seed}: {r.sim_s:.1f} simulated s in {r.wall_s:.1f} s "
          f"(real-time factor {r.real_time_factor:.1f}x)")
    for e in r.events:
        verdict = f"re-located by {e['action']}" if e["relocated"] else f"not re-located (last action {e['action']})"
        print(f"  loss at {e['start_t']:.1f} s for {e['end_t'] - e['start_t']:.1f} s: {verdict}")
    fmt = lambda v: "–" if v is None else f"{v:.2f}"  # noqa: E731
    print(f"  SR {fmt(m['success_ratio'])}  TR {fmt(m['tracking_ratio'])} (truly visible {fmt(m['true_visible_ratio'])})  "
          f"ART {fmt(m['art_s'])} s  FT {fmt(m['failure_time_s'])} s")
    return 0
