"""The learned (GRU) context belief: it learns what a memoryless rule cannot, trains reproducibly,
loads what it saved, refuses a bad model in one line, and stays out of the Bayes default's imports."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tracker.config import TrackerConfig
from tracker.context_learned import (
    FEATURE_NAMES,
    ContextModelError,
    ContextSignals,
    LearnedContext,
    apply_context_option,
    build_gru,
    config_hash,
    load_context_model,
    save_context_model,
)
from tracker.types import Action

torch = pytest.importorskip("torch")

from hsr_bridge.learning import context_scores, fit_gru, predict_sequence, record_episode  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
LAG = 4


def _delayed_event_task(n: int, length: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """x_t = (event bit, noise); y_t = the event bit LAG steps back (0 before it): the current input says nothing."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        event = rng.integers(0, 2, length)
        x = np.stack([event, rng.normal(size=length)], axis=1).astype(np.float32)
        y = np.concatenate([np.zeros(LAG, dtype=np.int64), event[:-LAG]])
        out.append((x, y))
    return out


def _logistic_regression_accuracy(train, test) -> float:
    """The best memoryless classifier of this family: a logistic regression on the current input, fitted by Newton steps."""
    x = np.concatenate([np.c_[np.ones(len(xi)), xi] for xi, _ in train])
    y = np.concatenate([yi for _, yi in train]).astype(np.float64)
    w = np.zeros(x.shape[1])
    for _ in range(25):
        p = 1.0 / (1.0 + np.exp(-x @ w))
        hess = x.T @ (x * (p * (1 - p))[:, None]) + 1e-6 * np.eye(len(w))
        w -= np.linalg.solve(hess, x.T @ (p - y))
    xt = np.concatenate([np.c_[np.ones(len(xi)), xi] for xi, _ in test])
    yt = np.concatenate([yi for _, yi in test])
    return float(np.mean((xt @ w > 0) == yt))


def _accuracy(net, test) -> float:
    return float(np.mean(np.concatenate([np.argmax(predict_sequence(net, x), axis=1) == y for x, y in test])))


def test_the_gru_learns_an_event_several_steps_back_that_a_memoryless_classifier_cannot():
    train, val, test = (_delayed_event_task(n, 30, s) for n, s in ((48, 0), (8, 1), (16, 2)))
    net, _ = fit_gru(train, val, num_classes=2, hidden=12, epochs=120, patience=120, batch=16, lr=2e-2, seed=0,
                     progress=False)
    memoryless = _logistic_regression_accuracy(train, test)
    assert memoryless < 0.6  # chance: the current input carries no information on the label
    assert _accuracy(net, test) > 0.95


def test_training_is_reproducible_with_a_seed_bit_for_bit():
    train, val = _delayed_event_task(12, 20, 5), _delayed_event_task(4, 20, 6)
    runs = [fit_gru(train, val, num_classes=2, hidden=8, epochs=6, patience=6, seed=7, progress=False)[0] for _ in range(2)]
    a, b = (r.state_dict() for r in runs)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert np.array_equal(predict_sequence(runs[0], val[0][0]), predict_sequence(runs[1], val[0][0]))
    other = fit_gru(train, val, num_classes=2, hidden=8, epochs=6, patience=6, seed=8, progress=False)[0]
    assert not torch.equal(other.state_dict()["head.weight"], a["head.weight"])


def _model_file(tmp_path: Path, config: TrackerConfig, **spec_changes) -> tuple[Path, object, np.ndarray, np.ndarray]:
    torch.manual_seed(0)
    net = build_gru(len(FEATURE_NAMES), 6, 4)
    rng = np.random.default_rng(0)
    mean, std = rng.normal(size=len(FEATURE_NAMES)), rng.uniform(0.5, 2.0, len(FEATURE_NAMES))
    spec = {"feature_version": 1, "feature_names": list(FEATURE_NAMES), "config_hash": config_hash(config), "hidden": 6,
            "num_classes": 4, "left_out_scenario": "people_open_space", **spec_changes}
    path = tmp_path / "model.pt"
    save_context_model(path, net, mean=mean, std=std, spec=spec)
    return path, net, mean.astype(np.float32), std.astype(np.float32)


def _theta_sequence(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for k in range(n):
        seen = k < n // 3 or k > 2 * n // 3
        yield (np.array([float(seen), rng.integers(0, 2), 0.0, rng.integers(0, 2)]), Action(k % 3), k % 5 == 0,
               2.0 if seen else None, None if seen else float(rng.uniform(0.8, 1.0)))


def test_a_saved_model_loads_and_gives_the_same_outputs_cycle_by_cycle_as_over_the_whole_sequence(tmp_path):
    config = TrackerConfig()
    path, net, mean, std = _model_file(tmp_path, config)
    model = load_context_model(path, config=config)
    assert model.spec["left_out_scenario"] == "people_open_space"
    clock = {"t": 0.0}
    belief = LearnedContext(model, config, lambda: ContextSignals(t=clock["t"], last_seen_t=0.0, status="running", spread=0.3))
    beliefs = []
    for k, (theta, action, completed, distance, in_view) in enumerate(_theta_sequence(30)):
        clock["t"] = 0.1 * k
        beliefs.append(belief.step(theta, action, completed, distance, in_view))
    # The same inputs through the original network, as one sequence.
    replay = LearnedContext(model, config, lambda: ContextSignals(t=clock["t"], last_seen_t=0.0, status="running", spread=0.3))
    xs = []
    for k, (theta, action, completed, distance, in_view) in enumerate(_theta_sequence(30)):
        clock["t"] = 0.1 * k
        xs.append(replay.features.step(theta, action, completed, distance, in_view))
    probs = predict_sequence(net, (np.stack(xs) - mean) / std)
    b = np.stack(beliefs)
    assert np.all(b >= 0.0) and np.allclose(b.sum(axis=1), 1.0)
    assert np.allclose(b[:, :3], np.maximum(probs[:, :3], 0.0), atol=2e-4)  # equal up to the belief floor
    assert b.std(axis=0).max() > 1e-3  # the output moves with the inputs
    belief.reset()
    assert np.allclose(belief.belief, config.context.initial_belief)


def test_a_missing_corrupt_or_mismatched_model_file_is_refused_in_one_clear_line(tmp_path):
    config = TrackerConfig()
    with pytest.raises(ContextModelError, match="no such file"):
        load_context_model(tmp_path / "nope.pt", config=config)
    (tmp_path / "bad.pt").write_bytes(b"\x00not a model" * 10)
    with pytest.raises(ContextModelError, match="not a readable model file"):
        load_context_model(tmp_path / "bad.pt", config=config)
    path, *_ = _model_file(tmp_path, config)
    other = config.replace(context__belief_floor=1e-3)
    with pytest.raises(ContextModelError, match="configuration .* retrain"):
        load_context_model(path, config=other)
    path, *_ = _model_file(tmp_path, config, feature_version=0)
    with pytest.raises(ContextModelError, match="feature version 0"):
        load_context_model(path, config=config)
    path, *_ = _model_file(tmp_path, config, feature_names=["theta_target"])
    with pytest.raises(ContextModelError, match="inputs"):
        load_context_model(path, config=config)
    torch.save({"state_dict": {}}, str(tmp_path / "partial.pt"))
    with pytest.raises(ContextModelError, match="not a context model"):
        load_context_model(tmp_path / "partial.pt", config=config)


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    import os

    return subprocess.run([sys.executable, "-m", "webui.cli", *args], capture_output=True, text=True, cwd=REPO,
                          env={**os.environ, **(env or {})}, timeout=120)


def test_context_learned_refuses_to_start_without_a_model_and_never_falls_back(tmp_path):
    (tmp_path / "scenarios").symlink_to(REPO / "assets" / "scenarios")
    (tmp_path / "worlds").symlink_to(REPO / "assets" / "worlds")
    r = _cli("sim", "--scenario", "occlusion", "--duration", "1", "--context", "learned", env={"ACTIVETRACK_ASSETS": str(tmp_path)})
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no such file" in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert "SR" not in r.stdout  # it did not run an episode with another belief


def test_context_learned_without_torch_says_to_install_the_extra():
    code = ("import sys; sys.modules['torch'] = None\n"
            "from webui import cli\n"
            "sys.exit(cli.main(['sim', '--scenario', 'occlusion', '--duration', '1', '--context', 'learned']))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "needs torch" in r.stderr and ".[learn]" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_a_bayes_episode_never_imports_torch():
    code = ("import sys\n"
            "from webui import cli\n"
            "assert cli.main(['sim', '--scenario', 'occlusion', '--method', 'table', '--duration', '1', '--json']) == 0\n"
            "print('torch' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "False"
    assert '"success_ratio"' in r.stdout  # an episode did run


def test_the_committed_model_plugs_into_an_agent_episode_with_a_valid_belief():
    from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
    from tracker.agent import TrackerAgent

    config = apply_context_option(TrackerConfig(), "learned")
    scen = load_scenario("occlusion")
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, config, seed=0)
    agent = TrackerAgent(config, world=world.world_map(), seed=0, method="table")
    assert isinstance(agent.served.context, LearnedContext)
    assert agent.served.context.model.spec["left_out_scenario"] not in agent.served.context.model.spec["train_scenarios"]
    beliefs = []
    for _ in range(15):
        snap = agent.step(sim.observe())
        sim.command(snap.command)
        beliefs.append(snap.context_belief)
    b = np.array(beliefs)
    assert np.all(np.isfinite(b)) and np.all(b >= 0.0) and np.allclose(b.sum(axis=1), 1.0)
    assert np.array_equal(b[-1], agent.served.context.belief)  # the snapshot (and the motion mixture) carry the learned belief


def test_a_dataset_episode_has_one_row_per_cycle_with_labels_from_the_ground_truth():
    ep = record_episode("occlusion", "table", 3, config=TrackerConfig(), duration_s=1.0)
    assert ep.x.shape == (len(ep.y), len(FEATURE_NAMES)) and len(ep.y) >= 9
    assert set(np.unique(ep.y)) <= {0, 1, 2}
    assert np.allclose(ep.bayes.sum(axis=1), 1.0, atol=1e-5)
    assert np.allclose(ep.x[:, -4:], ep.bayes)  # the Bayes posterior is one of the inputs


def test_scores_are_right_on_a_small_hand_case():
    p = [np.array([[0.9, 0.1, 0.0, 0.0], [0.2, 0.8, 0.0, 0.0]]), np.array([[0.6, 0.4, 0.0, 0.0]])]
    y = [np.array([0, 0]), np.array([1])]
    s = context_scores(p, y, resamples=50)
    assert s["accuracy"][0] == pytest.approx(1 / 3)
    # predicted (0, 1, 0): class 0 tp 1, fp 1, fn 1 -> F1 1/2; class 1 tp 0 -> 0; mean 1/4
    assert s["macro_f1"][0] == pytest.approx(0.25)
    # bins: 0.9 hit, 0.8 miss, 0.6 miss -> (1/3)(0.1) + (1/3)(0.8) + (1/3)(0.6)
    assert s["ece"][0] == pytest.approx((0.1 + 0.8 + 0.6) / 3)
    assert s["episodes"] == 2 and s["cycles"] == 3


def test_the_belief_bars_name_the_estimator():
    from webui._panels import belief_html

    assert "learned GRU" in belief_html(np.full(4, 0.25), "learned")
    assert "naive Bayes" in belief_html(np.full(4, 0.25), "bayes")


def test_the_estimator_is_a_validated_config_field_and_the_flag_overrides_it():
    from tracker.config import ConfigError

    assert TrackerConfig().context.estimator == "bayes"
    with pytest.raises(ConfigError, match="config.context.estimator"):
        TrackerConfig.from_dict({"context": {"estimator": "rnn"}})
    learned = TrackerConfig.from_dict({"context": {"estimator": "learned"}})
    assert apply_context_option(learned, "bayes").context.estimator == "bayes"
    assert config_hash(learned) == config_hash(TrackerConfig())  # the choice is not part of the model's inputs
