"""A learned, memory-based context belief: a small GRU over the history of the cycle's inputs.

The paper's future work ("a memory-based approach that uses historical data should be used to
predict context. Recurrent Neural Networks might be a good solution"). :class:`LearnedContext` is
a :class:`~tracker.context.ContextBelief` like the naive-Bayes :class:`~tracker.context.ContextEstimator`
of eq. 22-23: the agent feeds its output to the motion mixture (eq. 3-6) and the planner exactly
where it feeds the Bayes belief.

Each cycle :class:`ContextFeatures` turns what the agent knows into one input vector
(:data:`FEATURE_NAMES`): Theta (eq. 31), the running action and its status, the camera-target
distance, the in-view share m, the time since the last confirmed sighting, the spread of the
particle belief, and the naive-Bayes posterior itself (run alongside, so the network learns a
correction of eq. 22-23 rather than the table from scratch). The network keeps its hidden state
across cycles; the output is floored like the Bayes belief's (``context.belief_floor``; no floor on
Irrecoverable).

torch is imported lazily, by the functions that need it: the Bayes default never loads it
(``tests/test_context_learned.py`` checks ``sys.modules``). A model file carries its input
specification, :data:`FEATURE_VERSION`, the hash of the configuration sections its inputs depend
on (:func:`config_hash`) and the scenario left out of its training; :func:`load_context_model`
refuses a missing, corrupt or mismatched file with one line (:class:`ContextModelError`), never a
silent fall-back to Bayes.

With ``context.compare`` the agent also runs the other estimator on the same inputs, for display
only (:class:`ShadowContext`): the dashboard shows both beliefs side by side, the deciding one
marked.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .assets import asset_path
from .config import TrackerConfig
from .context import ContextBelief, ContextEstimator, OracleContext, _apply_floor
from .types import Action, Context, InvalidInputError

__all__ = [
    "FEATURE_VERSION",
    "FEATURE_NAMES",
    "default_model_path",
    "ContextModelError",
    "ContextSignals",
    "ContextFeatures",
    "ContextModel",
    "LearnedContext",
    "config_hash",
    "load_context_model",
    "save_context_model",
    "build_gru",
    "require_torch",
    "make_context_belief",
    "ESTIMATORS",
    "other_estimator",
    "ShadowContext",
    "make_shadow_context",
    "add_context_option",
    "apply_context_option",
]

FEATURE_VERSION = 1
"""Bumped whenever :data:`FEATURE_NAMES` or their computation changes; a model of another version is refused."""

_STATUSES = ("idle", "running", "succeeded", "failed")

FEATURE_NAMES: tuple[str, ...] = (
    "theta_target", "theta_overlap", "theta_depth", "theta_human",
    "action_none", "action_track", "action_search", "action_active_move",
    *(f"status_{s}" for s in _STATUSES),
    "completed",
    "target_distance_over_dmax", "has_distance",
    "in_view_share",
    "log1p_time_unseen_s",
    "log_spread_m",
    "bayes_visible", "bayes_occluded", "bayes_disappearance", "bayes_irrecoverable",
)
"""The model's inputs per cycle, in order (version :data:`FEATURE_VERSION`)."""

NUM_FEATURES = len(FEATURE_NAMES)

def default_model_path() -> Path:
    """The committed model, assets/models/context_gru.pt (trained by ``activetrack train-context``; see
    assets/models/README.md)."""
    return asset_path("models", "context_gru.pt")

INSTALL_HINT = "pip install -e '.[learn]' -c constraints/cpu-torch.txt in the activetrack folder"


class ContextModelError(InvalidInputError):
    """A learned context model cannot be used: torch missing, or the file missing, corrupt or mismatched."""


@dataclass(frozen=True)
class ContextSignals:
    """What the learned belief reads from its target (:class:`tracker.target.TargetTrack`) each cycle besides the arguments of ``step``.

    Attributes:
        t: the frame's time (s), None before the first frame.
        last_seen_t: time of the last confirmed sighting (s), None before it.
        status: the running action's status (``idle``, ``running``, ``succeeded``, ``failed``).
        spread: the particle belief's weighted horizontal standard deviation (m), None before the filter exists.
    """

    t: float | None = None
    last_seen_t: float | None = None
    status: str = "idle"
    spread: float | None = None


def config_hash(config: TrackerConfig) -> str:
    """Hash of the configuration the inputs depend on: the context section (its choice of estimator
    and the comparison aside) and the sensor section, which make the Bayes posterior and the distance
    feature."""
    ctx = config.context.to_dict()
    ctx.pop("estimator", None)
    ctx.pop("compare", None)
    text = json.dumps({"context": ctx, "sensor": config.sensor.to_dict()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class ContextFeatures:
    """One input vector per cycle (:data:`FEATURE_NAMES`), with the naive-Bayes belief run alongside.

    Args:
        config: the tracker configuration (context and sensor sections).
        signals: returns the agent's :class:`ContextSignals` of the current cycle.
    """

    def __init__(self, config: TrackerConfig, signals: Callable[[], ContextSignals]) -> None:
        self.config = config
        self.signals = signals
        self.bayes = ContextEstimator(config.context, config.sensor)

    def reset(self) -> None:
        self.bayes.reset()

    def declare(self, context: Context) -> None:
        self.bayes.declare(context)

    def step(self, theta, action: Action | None, completed: bool, target_distance: float | None = None,
             in_view: float | None = None) -> np.ndarray:
        """The (NUM_FEATURES,) float32 inputs of this cycle; advances the Bayes belief (InvalidInputError as it does)."""
        bayes = self.bayes.step(theta, action, completed, target_distance=target_distance, in_view=in_view)
        sig = self.signals()
        x = np.zeros(NUM_FEATURES, dtype=np.float32)
        x[0:4] = np.asarray(theta, dtype=np.float64)
        x[4 + (0 if action is None else 1 + int(Action(action)))] = 1.0
        x[8 + (_STATUSES.index(sig.status) if sig.status in _STATUSES else 0)] = 1.0
        x[12] = float(bool(completed))
        if target_distance is not None:
            x[13] = min(float(target_distance) / self.config.sensor.d_max, 2.0)
            x[14] = 1.0
        x[15] = 1.0 if in_view is None else float(in_view)
        unseen = 0.0 if sig.t is None or sig.last_seen_t is None else max(sig.t - sig.last_seen_t, 0.0)
        x[16] = math.log1p(unseen)
        x[17] = math.log(max(sig.spread, 1e-3)) if sig.spread is not None else 0.0
        x[18:22] = bayes
        return x


def require_torch():
    """The torch module, or :class:`ContextModelError` saying how to install the extra."""
    try:
        import torch
    except ModuleNotFoundError:
        raise ContextModelError(f"the learned context estimator needs torch, which is not installed: {INSTALL_HINT}") from None
    return torch


def build_gru(num_inputs: int, hidden: int, num_classes: int):
    """The network: a one-layer GRU over the input history and a linear read-out of the class logits.

    ``forward(x (B, T, F), h0 (1, B, H) or None) -> (logits (B, T, C), h (1, B, H))``.
    """
    torch = require_torch()

    class ContextGRU(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.gru = torch.nn.GRU(num_inputs, hidden, batch_first=True)
            self.head = torch.nn.Linear(hidden, num_classes)

        def forward(self, x, h0=None):
            out, h = self.gru(x, h0)
            return self.head(out), h

    return ContextGRU()


@dataclass
class ContextModel:
    """A loaded model with the specification it was trained on.

    Attributes:
        network: the torch module (:func:`build_gru`), in eval mode.
        mean, std: (F,) input normalisation of the training set.
        spec: the file's metadata (feature names and version, config hash, left-out scenario, ...).
    """

    network: Any
    mean: np.ndarray
    std: np.ndarray
    spec: dict


_REQUIRED = ("feature_version", "feature_names", "config_hash", "hidden", "num_classes", "mean", "std", "state_dict",
             "left_out_scenario")


def save_context_model(path: str | Path, network, *, mean: np.ndarray, std: np.ndarray, spec: dict) -> None:
    """Write a model file: the weights (float32), the normalisation and ``spec`` (JSON-able values).

    Raises:
        TypeError: ``spec`` holds a value JSON cannot write.
    """
    torch = require_torch()
    data = json.loads(json.dumps(spec))  # plain values only: the file loads with weights_only=True
    data.update(state_dict={k: v.detach().clone() for k, v in network.state_dict().items()},
                mean=[float(v) for v in mean], std=[float(v) for v in std])
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    torch.save(data, str(path))


def load_context_model(path: str | Path | None = None, *, config: TrackerConfig | None = None,
                       feature_names: tuple[str, ...] = FEATURE_NAMES, feature_version: int | None = FEATURE_VERSION) -> ContextModel:
    """Load and check a model file (default: :func:`default_model_path`).

    Args:
        path: the ``.pt`` file.
        config: when given, the file's config hash must be :func:`config_hash` of it.
        feature_names, feature_version: the inputs the caller will feed (None: do not check the version).

    Raises:
        ContextModelError: torch is missing; the file is missing, unreadable or not a model file; its
            inputs, feature version or config hash differ from the caller's.
    """
    torch = require_torch()
    path = Path(path) if path is not None else default_model_path()
    where = f"context model {path}"
    if not path.is_file():
        raise ContextModelError(f"{where}: no such file (train one with `activetrack train-context`)")
    try:
        data = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types on a damaged file
        raise ContextModelError(f"{where}: not a readable model file ({type(err).__name__}); retrain or restore it") from None
    if not isinstance(data, dict) or any(k not in data for k in _REQUIRED):
        missing = [k for k in _REQUIRED if not isinstance(data, dict) or k not in data]
        raise ContextModelError(f"{where}: not a context model (missing {', '.join(missing)})")
    if feature_version is not None and data["feature_version"] != feature_version:
        raise ContextModelError(f"{where}: trained on feature version {data['feature_version']}, this code computes "
                                f"version {feature_version}; retrain it (activetrack dataset + train-context)")
    if tuple(data["feature_names"]) != tuple(feature_names):
        raise ContextModelError(f"{where}: its inputs ({len(data['feature_names'])} features) are not the ones this code "
                                f"feeds ({len(feature_names)}); retrain it")
    if config is not None and data["config_hash"] != config_hash(config):
        raise ContextModelError(f"{where}: trained with context/sensor configuration {data['config_hash']}, this one is "
                                f"{config_hash(config)}; retrain it with this configuration or use --context bayes")
    try:
        net = build_gru(len(feature_names), int(data["hidden"]), int(data["num_classes"]))
        net.load_state_dict(data["state_dict"])
    except Exception as err:
        raise ContextModelError(f"{where}: weights do not fit the network ({type(err).__name__}); retrain it") from None
    net.eval()
    spec = {k: v for k, v in data.items() if k not in ("state_dict", "mean", "std")}
    std = np.asarray(data["std"], dtype=np.float32)
    return ContextModel(network=net, mean=np.asarray(data["mean"], dtype=np.float32), std=np.where(std > 1e-6, std, 1.0), spec=spec)


_CACHE: dict[tuple, ContextModel] = {}


def _cached_model(config: TrackerConfig, path: Path | None = None) -> ContextModel:
    """One load per (file, modification time, config hash) and process (an agent reset reloads nothing)."""
    require_torch()
    path = Path(path) if path is not None else default_model_path()
    try:
        stamp = path.stat().st_mtime_ns
    except OSError:
        stamp = None
    key = (str(path), stamp, config_hash(config))
    if key not in _CACHE:
        _CACHE[key] = load_context_model(path, config=config)
    return _CACHE[key]


class LearnedContext:
    """b(s) from the GRU over the history of :class:`ContextFeatures` (a :class:`~tracker.context.ContextBelief`).

    Args:
        model: a loaded :class:`ContextModel`.
        config: the tracker configuration (floors, the Bayes belief run alongside).
        signals: the agent's per-cycle :class:`ContextSignals`.
    """

    name = "learned"

    def __init__(self, model: ContextModel, config: TrackerConfig, signals: Callable[[], ContextSignals]) -> None:
        self.torch = require_torch()
        self.model = model
        self.features = ContextFeatures(config, signals)
        self._floor = np.full(4, config.context.belief_floor)
        self._floor[Context.IRRECOVERABLE] = 0.0
        self._initial = np.array(config.context.initial_belief, dtype=np.float64)
        self.reset()

    @property
    def belief(self) -> np.ndarray:
        return self._belief.copy()

    def reset(self) -> None:
        self.features.reset()
        self._h = None
        self._belief = self._initial.copy()

    def declare(self, context: Context) -> None:
        """As the Bayes belief: 1 on ``context``, the floor elsewhere (the network's memory is kept)."""
        self.features.declare(context)
        b = np.full(4, self.features.config.context.belief_floor)
        b[context] = 1.0
        self._belief = b / b.sum()

    def step(self, theta, action: Action | None, completed: bool, target_distance: float | None = None,
             in_view: float | None = None) -> np.ndarray:
        """Advance the network one cycle; returns b(s). On InvalidInputError the belief is left unchanged."""
        x = (self.features.step(theta, action, completed, target_distance, in_view) - self.model.mean) / self.model.std
        torch = self.torch
        with torch.inference_mode():
            logits, self._h = self.model.network(torch.from_numpy(x.astype(np.float32)).view(1, 1, -1), self._h)
            p = torch.softmax(logits.view(-1).double(), dim=0).numpy()
        self._belief = _apply_floor(p / p.sum(), self._floor)
        return self._belief.copy()


ESTIMATORS: tuple[str, ...] = ("bayes", "learned")
"""The context estimators by name (``context.estimator``)."""


def other_estimator(estimator: str) -> str:
    """The estimator that is not ``estimator``: the one ``context.compare`` runs beside it."""
    return ESTIMATORS[1 - ESTIMATORS.index(estimator)]


def make_context_belief(config: TrackerConfig, *, truth: Callable[[], Context] | None,
                        signals: Callable[[], ContextSignals], estimator: str | None = None) -> ContextBelief:
    """The agent's context belief: the oracle's when ``truth`` is given, else ``estimator``'s.

    Args:
        config: the tracker configuration.
        truth: the true context of the frame being processed (an oracle method), or None.
        signals: the agent's per-cycle :class:`ContextSignals` (the learned belief reads them).
        estimator: ``bayes`` or ``learned``; default ``config.context.estimator``.

    Raises:
        ContextModelError: ``learned`` without torch, or without a usable model file.
    """
    if truth is not None:
        return OracleContext(truth)
    if (estimator or config.context.estimator) == "learned":
        return LearnedContext(_cached_model(config), config, signals)
    return ContextEstimator(config.context, config.sensor)


class ShadowContext:
    """The other estimator, run each cycle on the deciding belief's inputs for display only (``context.compare``).

    The agent steps it right after its own belief with the same features, action, distance and
    in-view share (and the same :class:`ContextSignals`), and declares and resets it with it, so that
    its b(s) is what that estimator makes of this run. Nothing the agent decides reads it: its belief
    goes into the snapshot only. A fault in it switches it off with a note; it never stops the cycle.

    Args:
        estimator: its name, ``bayes`` or ``learned``.
        context: the estimator itself.

    Attributes:
        estimator: its name.
        context: the estimator; None once a fault has switched it off.
    """

    def __init__(self, estimator: str, context: ContextBelief) -> None:
        self.estimator = estimator
        self.context: ContextBelief | None = context

    @property
    def belief(self) -> np.ndarray | None:
        """A copy of its b(s), or None once switched off."""
        return None if self.context is None else self.context.belief.copy()

    def step(self, theta, action: Action | None, completed: bool, target_distance: float | None = None,
             in_view: float | None = None) -> str | None:
        """Advance one frame; returns a note for the cycle's events if it failed (and is now off), else None."""
        if self.context is None:
            return None
        try:
            self.context.step(theta, action, completed, target_distance=target_distance, in_view=in_view)
        except Exception as err:  # noqa: BLE001 - display only: a fault must not reach the cycle
            self.context = None
            return f"context comparison ({self.estimator}) stopped: {type(err).__name__}: {err}"
        return None

    def declare(self, context: Context) -> None:
        if self.context is not None:
            self.context.declare(context)

    def reset(self) -> None:
        if self.context is not None:
            self.context.reset()


def make_shadow_context(config: TrackerConfig, *, signals: Callable[[], ContextSignals]) -> ShadowContext | None:
    """The estimator ``context.compare`` runs beside ``context.estimator`` (None when the comparison is off).

    Raises:
        ContextModelError: the comparison needs the learned belief, and torch or a usable model file is missing.
    """
    if not config.context.compare:
        return None
    name = other_estimator(config.context.estimator)
    return ShadowContext(name, make_context_belief(config, truth=None, signals=signals, estimator=name))


# ------------------------------------------------------------------ command-line options
def add_context_option(parser: argparse.ArgumentParser, *, compare: bool = False) -> None:
    """``--context bayes|learned`` (default: the configuration's ``context.estimator``); with ``compare``,
    ``--compare-context`` too (``context.compare``)."""
    parser.add_argument("--context", choices=ESTIMATORS, default=None,
                        help="context belief: the naive-Bayes filter of eq. 22-23 or the learned GRU "
                             "(default: the config's context.estimator, bayes)")
    if compare:
        parser.add_argument("--compare-context", action="store_true",
                            help="also run the other context estimator, for display only: the dashboard shows both "
                                 "beliefs side by side (context.compare; needs what --context learned needs)")


def apply_context_option(config: TrackerConfig, choice: str | None, *, compare: bool = False) -> TrackerConfig:
    """``config`` with ``--context`` (and ``--compare-context``, ``compare``) applied.

    A learned estimator, deciding or compared, is loaded now, so that a missing torch or a bad model
    file stops the command before it starts.

    Raises:
        ContextModelError: the learned belief is needed and cannot be loaded (one line, naming the
            comparison when only the comparison needs it).
    """
    if choice is not None and choice != config.context.estimator:
        config = config.replace(context__estimator=choice)
    if compare and not config.context.compare:
        config = config.replace(context__compare=True)
    if config.context.estimator == "learned":
        _cached_model(config)
    elif config.context.compare:
        try:
            _cached_model(config)
        except ContextModelError as err:
            raise ContextModelError(f"context comparison (--compare-context, context.compare) runs the learned "
                                    f"estimator too: {err}") from None
    return config
