"""Sweeps of trials: presets, shards on disk, resuming, and the backends that run them.

A sweep is cut into shards (scenario, method, a range of seeds). Each finished shard is written at
once to ``OUT/shards/`` as one JSON file, headed with what makes its rows what they are (the
configuration's hash, the sensing profile, the budget, the code's commit), so an interrupted sweep
resumes where it stopped (``--resume``) and a sweep can be built over several runs. Shards run in
the standard library's process pool by default, or on a Ray cluster (``--backend ray``, local Ray
when no address is given); trials are pure functions of their inputs, so the rows are the same
whichever backend ran them.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Literal

from tracker.config import TrackerConfig
from tracker.decision import METHODS

from ..sim import load_scenario
from ._trial import Budget, Sensing, TrialResult, run_trial, with_budget

__all__ = [
    "SCENARIOS",
    "PRIMARY_SCENARIOS",
    "PRIMARY_METHODS",
    "Preset",
    "PRESETS",
    "Shard",
    "SweepHeader",
    "plan_shards",
    "run_sweep",
    "load_shards",
]

SCENARIOS = ("occlusion", "disappearance", "out_of_fov", "mixed", "people_open_space",
             "passersby", "corner_occlusion", "carried_off")
"""The committed scenarios the report covers. The last three are where waiting (``passersby``), moving
(``corner_occlusion``) and searching (``carried_off``) should each win (issue #13); like every cell outside
the primary comparisons they get the preset's ``trials`` seeds."""

PRIMARY_SCENARIOS = ("mixed", "occlusion")
"""Scenarios of the pre-registered primary comparisons."""

PRIMARY_METHODS = ("despot", "table", "greedy", "passive")
"""Methods of the primary comparisons: the paper's against the fixed table, greedy and passive."""

Backend = Literal["process", "ray"]


@dataclass(frozen=True)
class Preset:
    """How many trials of what, and for how long.

    Attributes:
        trials: seeds per scenario x method cell.
        primary_trials: seeds of the primary cells (``PRIMARY_SCENARIOS`` x ``PRIMARY_METHODS``);
            None: ``trials``.
        scenarios: scenario names or files.
        methods: decision methods.
        duration_s: override of every scenario's duration (None keeps each file's).
        caps_s: per-scenario caps that win over ``duration_s`` (failure-time runs are long).
    """

    trials: int
    primary_trials: int | None = None
    scenarios: tuple[str, ...] = SCENARIOS
    methods: tuple[str, ...] = METHODS
    duration_s: float | None = None
    caps_s: dict[str, float] = field(default_factory=dict)

    def seeds(self, scenario: str, method: str) -> int:
        primary = scenario in PRIMARY_SCENARIOS and method in PRIMARY_METHODS
        return self.primary_trials if primary and self.primary_trials is not None else self.trials

    def duration(self, scenario: str) -> float | None:
        return self.caps_s.get(scenario, self.duration_s)


PRESETS = {
    "quick": Preset(trials=1, scenarios=("occlusion", "disappearance", "out_of_fov", "mixed"), methods=("despot", "passive"),
                    duration_s=20.0),
    "default": Preset(trials=30, primary_trials=100, caps_s={"mixed": 600.0}),
}
"""``quick``: the CI preset (under a minute); ``default``: the committed report (hours on 2 cores:
run it in parts with ``--resume``)."""


@dataclass(frozen=True)
class Shard:
    """Trials of one scenario and method over the seeds ``start .. stop - 1``.

    Attributes:
        scenario: a scenario name or file.
        method: the decision method.
        start: first seed.
        stop: one past the last seed.
        duration_s: the trials' duration override (None: the scenario's).
        timeline_seed: the seed whose time series is kept for the report's figure, if any.
    """

    scenario: str
    method: str
    start: int
    stop: int
    duration_s: float | None = None
    timeline_seed: int | None = None

    @property
    def file_name(self) -> str:
        stem = Path(self.scenario).stem
        return f"{stem}__{self.method}__{self.start:05d}-{self.stop - 1:05d}.json"

    def run(self, config: TrackerConfig, sensing: Sensing) -> list[TrialResult]:
        """Its trials, in seed order."""
        return [run_trial(self.scenario, self.method, s, config=config, duration_s=self.duration_s, sensing=sensing,
                          keep_timeline=s == self.timeline_seed) for s in range(self.start, self.stop)]


@dataclass(frozen=True)
class SweepHeader:
    """What makes a shard's rows what they are; shards are only combined when these agree
    (``commit`` aside: a sweep built over several commits says so in its report)."""

    config_hash: str
    sensing: str
    budget: str
    commit: str

    @classmethod
    def of(cls, config: TrackerConfig, sensing: Sensing, budget: Budget) -> "SweepHeader":
        canonical = json.dumps(config.to_dict(), sort_keys=True).encode()
        return cls(hashlib.sha256(canonical).hexdigest()[:16], sensing, budget, code_commit())

    def compatible(self, other: "SweepHeader") -> bool:
        return (self.config_hash, self.sensing, self.budget) == (other.config_hash, other.sensing, other.budget)


def code_commit() -> str:
    """The git commit of the code (``-dirty`` with uncommitted changes), or ``unknown`` outside a checkout."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True,
                               text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip()[:12] + ("-dirty" if dirty.stdout.strip() else "")


def plan_shards(preset: Preset, *, seed: int = 0, shard_size: int = 10) -> list[Shard]:
    """The preset's shards, the primary cells first and seed blocks interleaved across methods, so
    that a sweep stopped part-way has paired seeds for the methods it compares."""
    if shard_size < 1:
        raise ValueError(f"shard size must be at least 1, got {shard_size}")
    cells = [(sc, m) for sc in preset.scenarios for m in preset.methods]
    cells.sort(key=lambda c: not (c[0] in PRIMARY_SCENARIOS and c[1] in PRIMARY_METHODS))  # stable: primary first
    blocks = max(preset.seeds(sc, m) for sc, m in cells) if cells else 0
    shards = []
    for lo in range(0, blocks, shard_size):
        for sc, m in cells:
            n = preset.seeds(sc, m)
            if lo >= n:
                continue
            keep = seed if lo == 0 and m == preset.methods[0] else None
            shards.append(Shard(sc, m, seed + lo, seed + min(lo + shard_size, n), preset.duration(sc), keep))
    return shards


def _shard_job(shard: Shard, config_dict: dict, sensing: Sensing) -> list[dict]:
    config = TrackerConfig.from_dict(config_dict)
    if config.context.estimator == "learned":  # one core per worker: torch's own threads would fight the pool
        import torch

        torch.set_num_threads(1)
    return [r.to_dict() for r in shard.run(config, sensing)]


def _write_shard(path: Path, header: SweepHeader, shard: Shard, results: list[dict]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"header": header.__dict__, "shard": shard.__dict__, "trials": results}))
    tmp.replace(path)  # a shard file is whole or absent


def load_shards(folder: Path) -> tuple[list[SweepHeader], list[TrialResult]]:
    """Every shard in ``folder/shards`` (headers, and the trials in file order)."""
    headers, results = [], []
    for path in sorted((Path(folder) / "shards").glob("*.json")):
        data = json.loads(path.read_text())
        headers.append(SweepHeader(**data["header"]))
        results.extend(TrialResult.from_dict(r) for r in data["trials"])
    return headers, results


def _duration_text(duration_s: float | None) -> str:
    return "of the scenario file" if duration_s is None else f"{duration_s:g} s"


def run_sweep(
    shards: list[Shard],
    *,
    out: Path,
    config: TrackerConfig,
    sensing: Sensing = "realistic",
    budget: Budget = "trials",
    backend: Backend = "process",
    workers: int = 1,
    address: str | None = None,
    resume: bool = False,
    progress: bool = True,
) -> list[TrialResult]:
    """Run the shards not on disk yet, writing each as it finishes; returns every trial of the sweep.

    Raises:
        ValueError: ``out`` holds shards of another configuration, sensing profile, budget or trial
            duration, or shards without ``resume``.
    """
    for scenario in {s.scenario for s in shards}:
        load_scenario(scenario)  # a missing or malformed scenario file stops the sweep before it starts
    config = with_budget(config, budget)
    header = SweepHeader.of(config, sensing, budget)
    folder = Path(out) / "shards"
    folder.mkdir(parents=True, exist_ok=True)
    existing = sorted(folder.glob("*.json"))
    if existing and not resume:
        raise ValueError(f"{folder} already holds {len(existing)} shards: pass --resume to continue that sweep, "
                         "or choose another --out")
    planned = {s.file_name: s for s in shards}
    for path in existing:
        data = json.loads(path.read_text())
        other = SweepHeader(**data["header"])
        if not header.compatible(other):
            raise ValueError(f"{path.name} was run with another configuration, sensing profile or budget "
                             f"({other.config_hash}/{other.sensing}/{other.budget}, now {header.config_hash}/{sensing}/{budget})")
        wanted = planned.get(path.name)
        ran = data["shard"].get("duration_s")
        if wanted is not None and ran != wanted.duration_s:
            raise ValueError(f"{path.name} was run with the trial duration {_duration_text(ran)}, now "
                             f"{_duration_text(wanted.duration_s)}: resume with the sweep's own duration, or choose another --out")
    todo = [s for s in shards if not (folder / s.file_name).exists()]
    bar = _Progress(sum(s.stop - s.start for s in todo), enabled=progress)
    done = lambda shard, rows: (_write_shard(folder / shard.file_name, header, shard, rows), bar.add(shard))  # noqa: E731
    if backend == "ray":
        _run_on_ray(todo, config, sensing, address, done)
    elif backend == "process":
        _run_in_processes(todo, config, sensing, max(1, workers), done)
    else:
        raise ValueError(f"evaluation backend must be 'process' or 'ray', got {backend!r}")
    bar.close()
    results = [TrialResult.from_dict(r) for s in shards for r in json.loads((folder / s.file_name).read_text())["trials"]]
    scenarios = list(dict.fromkeys(r.scenario for r in results))
    methods = list(dict.fromkeys(s.method for s in shards))
    results.sort(key=lambda r: (scenarios.index(r.scenario), methods.index(r.method), r.seed))
    return results


def _run_in_processes(shards: Iterable[Shard], config: TrackerConfig, sensing: Sensing, workers: int,
                      done: Callable[[Shard, list[dict]], None]) -> None:
    shards = list(shards)
    if workers == 1:
        for shard in shards:
            done(shard, _shard_job(shard, config.to_dict(), sensing))
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_shard_job, s, config.to_dict(), sensing): s for s in shards}
        for f in as_completed(futures):
            done(futures[f], f.result())


def _run_on_ray(shards: Iterable[Shard], config: TrackerConfig, sensing: Sensing, address: str | None,
                done: Callable[[Shard, list[dict]], None]) -> None:
    try:
        import ray
    except ImportError:
        raise ValueError("the ray backend needs Ray: pip install 'activetrack[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        job = ray.remote(_shard_job)
        pending = {job.remote(s, config.to_dict(), sensing): s for s in shards}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                done(pending.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()


class _Progress:
    """A one-line progress bar with an ETA on stderr."""

    def __init__(self, total: int, *, enabled: bool) -> None:
        self.total, self.n, self.enabled, self.t0 = total, 0, enabled and total > 0, time.perf_counter()

    def add(self, shard: Shard) -> None:
        self.n += shard.stop - shard.start
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        eta = el / self.n * (self.total - self.n)
        bar = "#" * int(30 * self.n / self.total)
        print(f"\r[{bar:<30}] {self.n}/{self.total} trials  {Path(shard.scenario).stem}/{shard.method} "
              f"seeds {shard.start}-{shard.stop - 1}  elapsed {el:.0f}s  eta {eta:.0f}s", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            print(file=sys.stderr)
