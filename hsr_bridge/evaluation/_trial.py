"""One evaluation trial: a scenario, a decision method and a seed, run headless and scored.

A trial is a pure function of (scenario, method, seed, configuration, sensing profile, duration):
the simulator, the agent and the planner each draw from streams spawned from the seed, and the
planner's budget is a trial count (``with_budget``), so any backend computes the same row.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from tracker.agent import TrackerAgent
from tracker.config import TrackerConfig
from tracker.metrics import CycleRecord, TrialScorer, overall_metrics

from ..sim import SimulatedHSR, load_scenario, load_world, track_world_targets
from ._truth import true_context

__all__ = ["Budget", "Sensing", "TrialResult", "TIMING_COLUMNS", "run_trial", "with_budget"]

Budget = Literal["trials", "wall"]
"""How the planner's decisions are bounded in an evaluation: ``trials``, the frozen count
``planner.evaluation_trials`` per decision (reproducible rows, the default); ``wall``, the robot's
real-time budget ``planner.time_budget_s`` (for latency studies; rows then depend on the machine)."""

Sensing = str
"""The simulator's sensing profile, one of :data:`hsr_bridge.sim.PROFILE_NAMES`: ``realistic`` (the
evaluation's default: a detector, depth and odometry that are not the filter's model) or ``ideal``."""

TIMING_COLUMNS = ("wall_s", "real_time_factor")
"""Columns of a trial row that measure the machine, not the tracker; every other column is a
function of the code, the configuration, the scenario and the seed."""


def with_budget(config: TrackerConfig, budget: Budget) -> TrackerConfig:
    """The configuration an evaluation runs: a fixed trial count per decision, or the wall budget.

    A ``planner.max_trials`` already set in the configuration is kept under ``trials``.
    """
    if budget == "wall":
        return config.replace(planner__max_trials=0)
    if budget == "trials":
        return config if config.planner.max_trials > 0 else config.replace(planner__max_trials=config.planner.evaluation_trials)
    raise ValueError(f"evaluation budget must be 'trials' or 'wall', got {budget!r}")


_PER_TARGET_COLUMNS = ("tracking_ratio", "success_ratio", "art_s", "failure_time_s")
"""The criteria ``trials.csv`` gives per target (``<name>:<criterion>``) for a trial with several."""


@dataclass
class TrialResult:
    """One trial: its identity, its metrics and (optionally) its time series for plotting."""

    scenario: str
    method: str
    seed: int
    metrics: dict
    wall_s: float
    sim_s: float
    events: list[dict] = field(default_factory=list)
    timeline: dict | None = None
    targets: dict[str, dict] | None = None
    """With several targets, each one's metrics by name (``metrics`` holds the overall figures); else None."""

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf

    def row(self) -> dict:
        """The flat row of ``trials.csv`` (identity, timing, metrics)."""
        per_target = {f"{name}:{k}": m.get(k) for name, m in (self.targets or {}).items() for k in _PER_TARGET_COLUMNS}
        return {"scenario": self.scenario, "method": self.method, "seed": self.seed, "wall_s": round(self.wall_s, 3),
                "sim_s": round(self.sim_s, 3), "real_time_factor": round(self.real_time_factor, 2), **self.metrics,
                **per_target}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrialResult":
        return cls(**data)


def run_trial(
    scenario: str | Path,
    method: str,
    seed: int,
    *,
    config: TrackerConfig | None = None,
    duration_s: float | None = None,
    sensing: Sensing = "realistic",
    keep_timeline: bool = False,
) -> TrialResult:
    """Run one seeded trial headless and score it (:class:`tracker.metrics.TrialScorer`).

    The trial ends at its duration (the scenario's, or ``duration_s``) or when the target has
    stayed un-relocated for the metrics' failure time, whatever the agent declares.

    Args:
        scenario: a scenario name (``assets/scenarios``) or a scenario file.
        method: a decision method (:data:`tracker.decision.METHODS`).
        seed: seeds the simulator, the agent and the planner.
        config: the tracker configuration (its planner budget as given: see :func:`with_budget`).
        duration_s: override of the scenario's duration (a cap for endless scenarios).
        sensing: the simulator's sensing profile.
        keep_timeline: keep the per-cycle series of the paper's fig. 6.
    """
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"trial duration must be a finite number of seconds > 0, got {duration_s!r}")
    config = config or TrackerConfig()
    scen = load_scenario(scenario)
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, config, seed=seed, sensing=sensing)
    agent = TrackerAgent(track_world_targets(config, world), world=world.world_map(), seed=seed, method=method,
                         context_truth=lambda: true_context(sim.ground_truth()))
    duration = duration_s if duration_s is not None else scen.duration_s
    scorer = TrialScorer()
    # Several targets: each scored on its own, the trial's figures over them (tracker.metrics.overall_metrics).
    scorers = {t.name: TrialScorer() for t in world.targets} if len(world.targets) > 1 else {}
    timeline: dict[str, list] = {"t": [], "distance": [], "true_distance": [], "belief": [], "action": [], "detected": []}
    wall0 = time.perf_counter()
    t0 = None
    while True:
        frame = sim.observe()
        snap = agent.step(frame)
        sim.command(snap.command)
        gt = sim.ground_truth()
        t0 = frame.t if t0 is None else t0
        record = CycleRecord.from_snapshot(snap, gt)
        scorer.add(record)
        for part in snap.targets:
            if part.name in scorers:
                scorers[part.name].add(CycleRecord.from_snapshot(part, gt.of_target(part.name)))
        if keep_timeline:
            cam = np.array([frame.q.x, frame.q.y])
            timeline["t"].append(frame.t - t0)
            timeline["distance"].append(float(np.hypot(*(snap.estimate[:2] - cam))))
            timeline["true_distance"].append(float(np.hypot(*(np.asarray(gt.target_position_odom)[:2] - cam))))
            timeline["belief"].append(snap.context_belief.tolist())
            timeline["action"].append(-1 if snap.action is None else int(snap.action))
            timeline["detected"].append(record.target_detected)
        ended = all(s.failed for s in scorers.values()) if scorers else scorer.failed
        if ended or frame.t - t0 >= duration:
            break
    wall = time.perf_counter() - wall0
    m = scorer.metrics()
    if not scorers:
        return TrialResult(scenario=scen.name, method=method, seed=seed, metrics=m.as_dict(), wall_s=wall,
                           sim_s=m.duration_s, events=[asdict(e) for e in m.loss_events],
                           timeline=timeline if keep_timeline else None)
    per_target = {name: s.metrics() for name, s in scorers.items()}
    return TrialResult(
        scenario=scen.name,
        method=method,
        seed=seed,
        metrics=overall_metrics({name: pm.as_dict() for name, pm in per_target.items()}),
        wall_s=wall,
        sim_s=m.duration_s,
        events=[{"target": name, **asdict(e)} for name, pm in per_target.items() for e in pm.loss_events],
        timeline=timeline if keep_timeline else None,
        targets={name: pm.as_dict() for name, pm in per_target.items()},
    )
