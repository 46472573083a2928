"""``activetrack dataset``: simulated episodes under a mix of decision methods -> a context dataset folder.

Episode k runs scenario k mod S under method (k div S) mod M with seed ``--seed + k``, capped at
``--duration`` simulated seconds, one process. The format is in :mod:`hsr_bridge.learning._dataset`.
"""

from __future__ import annotations

import time
from pathlib import Path

from tracker._cli import CommandParser, count, positive_seconds, seed
from tracker.config import TrackerConfig
from tracker.decision import METHODS
from tracker.types import InvalidInputError

from ..evaluation import with_budget
from ..sim import PROFILE_NAMES
from ._dataset import record_episode, write_dataset

SCENARIOS = ("occlusion", "disappearance", "out_of_fov", "mixed", "passersby", "corner_occlusion", "people_open_space")
MIX = ("despot", "greedy", "table", "passive")


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="activetrack dataset", description=__doc__)
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), metavar="NAME", help="scenarios, in turn")
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(MIX), help="decision methods, in turn")
    p.add_argument("--episodes", type=count, default=35, help="episodes in all")
    p.add_argument("--duration", type=positive_seconds, default=45.0, help="cap on an episode's simulated seconds")
    p.add_argument("--seed", type=seed, default=1000, help="seed of episode 0; episode k uses seed + k")
    p.add_argument("--sensing", choices=PROFILE_NAMES, default="realistic", help="the simulator's sensing profile")
    p.add_argument("--config", help="tracker configuration TOML (default: paper defaults)")
    p.add_argument("--out", required=True, help="dataset folder (dataset.json + episode_NNN.npz)")
    args = p.parse_args(argv)
    config = with_budget(TrackerConfig.load(args.config) if args.config else TrackerConfig(), "trials")
    try:  # before the episodes run, not after
        Path(args.out).mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InvalidInputError(f"--out {args.out}: cannot create the folder ({err.strerror or err})") from None
    episodes = []
    wall0 = time.perf_counter()
    for k in range(args.episodes):
        scenario = args.scenarios[k % len(args.scenarios)]
        method = args.methods[(k // len(args.scenarios)) % len(args.methods)]
        ep = record_episode(scenario, method, args.seed + k, config=config, duration_s=args.duration, sensing=args.sensing)
        episodes.append(ep)
        print(f"[{k + 1}/{args.episodes}] {ep.scenario} / {method} / seed {ep.seed}: {len(ep.y)} cycles "
              f"({time.perf_counter() - wall0:.0f} s)", flush=True)
    path = write_dataset(args.out, episodes, config=config, sensing=args.sensing)
    print(f"wrote {path} ({sum(len(e.y) for e in episodes)} cycles in {len(episodes)} episodes)")
    return 0
