"""The context dataset: simulated episodes under a mix of decision methods, one row per cycle.

Format (a folder, plain numpy ``.npz`` and one JSON index; ``feature_version`` 1):

``dataset.json``
    ``feature_version``, ``feature_names`` (the columns of ``x``), ``config_hash`` (of the context
    and sensor sections, :func:`tracker.context_learned.config_hash`), ``sensing``, ``contexts``
    (the label names, index = value) and ``episodes``: one entry per episode with ``file``,
    ``scenario``, ``method``, ``seed``, ``cycles``.
``episode_NNN.npz``
    ``x`` (T, F) float32, the learned belief's inputs per cycle (:class:`ContextFeatures`);
    ``y`` (T,) int8, the true context (0 Visible, 1 Occluded, 2 Disappearance; 3 Irrecoverable
    never occurs) by the ground-truth rule of :mod:`hsr_bridge.evaluation._truth`;
    ``bayes`` (T, 4) float32, the naive-Bayes belief of eq. 22-23 on the same cycle;
    ``t`` (T,) float32, seconds since the episode's first frame.

The agent runs its own context belief (Bayes; the oracle's for ``oracle-context``); the features
are computed alongside by a recorder that wraps it, with the same code the learned belief runs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.agent import TrackerAgent
from tracker.config import TrackerConfig
from tracker.context import ContextBelief
from tracker.context_learned import FEATURE_NAMES, FEATURE_VERSION, ContextFeatures, config_hash
from tracker.types import Action, Context, InvalidInputError

from ..evaluation._truth import true_context
from ..sim import SimulatedHSR, load_scenario, load_world

__all__ = ["DatasetEpisode", "record_episode", "write_dataset", "load_dataset"]


@dataclass
class DatasetEpisode:
    """One episode's rows (see the module docstring for the columns)."""

    scenario: str
    method: str
    seed: int
    x: np.ndarray
    y: np.ndarray
    bayes: np.ndarray
    t: np.ndarray


class _Recorder:
    """A :class:`ContextBelief` that delegates to the agent's and records the learned belief's inputs."""

    def __init__(self, inner: ContextBelief, features: ContextFeatures) -> None:
        self.inner = inner
        self.features = features
        self.rows: list[np.ndarray] = []
        self.bayes: list[np.ndarray] = []

    @property
    def belief(self) -> np.ndarray:
        return self.inner.belief

    def step(self, theta, action: Action | None, completed: bool, target_distance=None, in_view=None) -> np.ndarray:
        x = self.features.step(theta, action, completed, target_distance, in_view)
        self.rows.append(x)
        self.bayes.append(self.features.bayes.belief.astype(np.float32))
        return self.inner.step(theta, action, completed, target_distance, in_view)

    def declare(self, context: Context) -> None:
        self.features.declare(context)
        self.inner.declare(context)

    def reset(self) -> None:
        self.features.reset()
        self.inner.reset()


def record_episode(scenario: str, method: str, seed: int, *, config: TrackerConfig, duration_s: float,
                   sensing: str = "realistic") -> DatasetEpisode:
    """Run one seeded episode headless (as :func:`hsr_bridge.evaluation.run_trial` does) and return its rows."""
    config = config.replace(context__estimator="bayes")
    scen = load_scenario(scenario)
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, config, seed=seed, sensing=sensing)
    agent = TrackerAgent(config, world=world.world_map(), seed=seed, method=method,
                         context_truth=lambda: true_context(sim.ground_truth()))
    track = agent.served
    recorder = _Recorder(track.context, ContextFeatures(config, track.signals))
    track.context = recorder
    labels: list[int] = []
    times: list[float] = []
    t0 = None
    while True:
        frame = sim.observe()
        t0 = frame.t if t0 is None else t0
        n = len(recorder.rows)
        snap = agent.step(frame)
        if len(recorder.rows) != n + 1:
            raise InvalidInputError(f"dataset: cycle at t={frame.t:.2f} s did not step the context belief once")
        labels.append(int(true_context(sim.ground_truth())))
        times.append(frame.t - t0)
        sim.command(snap.command)
        if frame.t - t0 >= duration_s:
            break
    return DatasetEpisode(scenario=scen.name, method=method, seed=seed, x=np.stack(recorder.rows).astype(np.float32),
                          y=np.asarray(labels, dtype=np.int8), bayes=np.stack(recorder.bayes), t=np.asarray(times, dtype=np.float32))


def write_dataset(out: str | Path, episodes: list[DatasetEpisode], *, config: TrackerConfig, sensing: str) -> Path:
    """Write the folder (``dataset.json`` + one ``.npz`` per episode); returns the index path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    index = {"feature_version": FEATURE_VERSION, "feature_names": list(FEATURE_NAMES), "config_hash": config_hash(config),
             "sensing": sensing, "contexts": [c.name.lower() for c in Context], "episodes": []}
    for k, ep in enumerate(episodes):
        name = f"episode_{k:03d}.npz"
        np.savez_compressed(out / name, x=ep.x, y=ep.y, bayes=ep.bayes, t=ep.t)
        index["episodes"].append({"file": name, "scenario": ep.scenario, "method": ep.method, "seed": ep.seed,
                                  "cycles": int(len(ep.y))})
    path = out / "dataset.json"
    path.write_text(json.dumps(index, indent=1) + "\n")
    return path


def load_dataset(folder: str | Path) -> tuple[dict, list[DatasetEpisode]]:
    """Read a dataset folder; InvalidInputError (one line) if it is missing or malformed."""
    folder = Path(folder)
    path = folder / "dataset.json"
    try:
        index = json.loads(path.read_text())
        episodes = []
        for e in index["episodes"]:
            with np.load(folder / e["file"]) as d:
                episodes.append(DatasetEpisode(scenario=e["scenario"], method=e["method"], seed=int(e["seed"]),
                                               x=d["x"], y=d["y"].astype(np.int64), bayes=d["bayes"], t=d["t"]))
    except FileNotFoundError as err:
        raise InvalidInputError(f"dataset {folder}: missing {Path(err.filename).name if err.filename else path.name} "
                                "(build one with `activetrack dataset`)") from None
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise InvalidInputError(f"dataset {folder}: malformed ({type(err).__name__}: {err})") from None
    if index.get("feature_version") != FEATURE_VERSION or tuple(index.get("feature_names", ())) != FEATURE_NAMES:
        raise InvalidInputError(f"dataset {folder}: feature version {index.get('feature_version')} is not this code's "
                                f"{FEATURE_VERSION}; rebuild it with `activetrack dataset`")
    return index, episodes
