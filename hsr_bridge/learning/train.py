"""``activetrack train-context``: fit the context GRU on a dataset folder and measure it against Bayes.

Three disjoint parts: the episodes of ``--leave-out`` (never seen in training or validation), and
of the others a seeded ``--val-fraction`` of episodes for early stopping, the rest for training.
Prints per-cycle accuracy, macro F1 and ECE of bayes and learned on validation and left-out
episodes (95 % intervals over episodes) and writes them beside the model (``.json``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from tracker._cli import CommandParser, count, seed
from tracker.config import TrackerConfig
from tracker.context_learned import FEATURE_NAMES, FEATURE_VERSION, config_hash, require_torch, save_context_model
from tracker.types import InvalidInputError

from ._dataset import load_dataset
from ._metrics import context_scores
from ._train import fit_gru, predict_sequence


def _fraction(text: str) -> float:
    import argparse

    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"must be a fraction in (0, 1), got {text!r}")
    return v


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="activetrack train-context", description=__doc__)
    p.add_argument("--data", required=True, help="dataset folder written by `activetrack dataset`")
    p.add_argument("--out", default="assets/models/context_gru.pt", help="model file to write")
    p.add_argument("--leave-out", default="people_open_space", metavar="SCENARIO", help="scenario kept out of training and validation")
    p.add_argument("--val-fraction", type=_fraction, default=0.2, help="share of the other episodes used for early stopping")
    p.add_argument("--hidden", type=count, default=24, help="GRU hidden units")
    p.add_argument("--epochs", type=count, default=300, help="maximum epochs")
    p.add_argument("--seed", type=seed, default=0, help="seeds the split, the initial weights and the batches")
    p.add_argument("--config", help="tracker configuration TOML the dataset was built with (default: paper defaults)")
    args = p.parse_args(argv)
    torch = require_torch()
    config = TrackerConfig.load(args.config) if args.config else TrackerConfig()
    index, episodes = load_dataset(args.data)
    if index["config_hash"] != config_hash(config):
        raise InvalidInputError(f"dataset {args.data}: built with configuration {index['config_hash']}, this one is "
                                f"{config_hash(config)}; pass the same --config")
    held = [e for e in episodes if e.scenario == args.leave_out]
    rest = [e for e in episodes if e.scenario != args.leave_out]
    if len(rest) < 2:
        raise InvalidInputError(f"dataset {args.data}: needs at least 2 episodes outside {args.leave_out!r}, has {len(rest)}")
    order = np.random.default_rng(args.seed).permutation(len(rest))
    n_val = max(1, int(round(args.val_fraction * len(rest))))
    val = [rest[i] for i in sorted(order[:n_val])]
    train = [rest[i] for i in sorted(order[n_val:])]
    x_all = np.concatenate([e.x for e in train])
    mean, std = x_all.mean(axis=0), x_all.std(axis=0)
    std = np.where(std > 1e-6, std, 1.0)
    norm = lambda e: ((e.x - mean) / std).astype(np.float32)  # noqa: E731
    print(f"{len(train)} training, {len(val)} validation, {len(held)} left-out ({args.leave_out}) episodes; "
          f"{len(x_all)} training cycles")
    wall0 = time.perf_counter()
    net, history = fit_gru([(norm(e), e.y) for e in train], [(norm(e), e.y) for e in val], num_classes=4,
                           hidden=args.hidden, epochs=args.epochs, seed=args.seed, log=print)
    print(f"trained in {time.perf_counter() - wall0:.0f} s ({sum(p.numel() for p in net.parameters())} parameters)")
    results = {}
    for part, eps in (("validation", val), ("left_out", held)):
        if not eps:
            continue
        labels = [e.y for e in eps]
        for name, probs in (("bayes", [e.bayes.astype(np.float64) for e in eps]),
                            ("learned", [predict_sequence(net, norm(e)) for e in eps])):
            s = context_scores(probs, labels)
            results[f"{part}/{name}"] = s
            print(f"{part:10s} {name:7s} ({s['episodes']} episodes, {s['cycles']} cycles): "
                  + "  ".join(f"{k} {v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]" for k, v in s.items() if isinstance(v, tuple)))
    spec = {"feature_version": FEATURE_VERSION, "feature_names": list(FEATURE_NAMES), "config_hash": config_hash(config),
            "hidden": args.hidden, "num_classes": 4, "left_out_scenario": args.leave_out, "seed": args.seed,
            "train_scenarios": sorted({e.scenario for e in train}), "episodes": {"train": len(train), "validation": len(val),
                                                                                "left_out": len(held)},
            "torch_version": torch.__version__, "best_epoch": history["best_epoch"] + 1}
    out = Path(args.out)
    save_context_model(out, net, mean=mean, std=std, spec=spec)
    out.with_suffix(".json").write_text(json.dumps({**spec, "scores": results,
                                                    "command": "activetrack train-context " + " ".join(argv or [])},
                                                   indent=1) + "\n")
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} kB) and {out.with_suffix('.json')}")
    return 0
