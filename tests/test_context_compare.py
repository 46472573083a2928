"""Comparing the context estimators during a run (``context.compare``, ``--compare-context``): the other
estimator runs on the same inputs for display only, never changes what the agent does, and a comparison
that cannot load the learned model refuses to start in one line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
from tracker.agent import TrackerAgent
from tracker.config import ConfigError, TrackerConfig
from tracker.context import ContextEstimator
from tracker.context_learned import ShadowContext, apply_context_option, config_hash, other_estimator
from tracker.types import InvalidInputError

REPO = Path(__file__).resolve().parents[1]
# A trial budget instead of the wall-clock budget makes every decision, hence every run, repeatable.
CFG = TrackerConfig().replace(planner__max_trials=40)
CYCLES = 90  # 9 s of the occlusion scenario: tracking, the crate sliding in (4-6 s), the search for the target


def test_compare_is_a_validated_config_field_off_by_default_and_no_model_input():
    assert TrackerConfig().context.compare is False
    with pytest.raises(ConfigError, match="config.context.compare"):
        TrackerConfig.from_dict({"context": {"compare": "yes"}})
    on = TrackerConfig.from_dict({"context": {"compare": True}})
    assert config_hash(on) == config_hash(TrackerConfig())  # the committed model still fits
    assert (other_estimator("bayes"), other_estimator("learned")) == ("learned", "bayes")


def _episode(config: TrackerConfig, method: str, *, seed: int = 0) -> tuple[TrackerAgent, list]:
    scen = load_scenario("occlusion")
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, config, seed=seed)
    agent = TrackerAgent(config, world=world.world_map(), seed=seed, method=method)
    snaps = []
    for _ in range(CYCLES):
        snap = agent.step(sim.observe())
        sim.command(snap.command)
        snaps.append(snap)
    return agent, snaps


@pytest.mark.parametrize("estimator", ["bayes", "learned"])
def test_the_compared_estimator_never_changes_the_agents_actions_particles_or_belief(estimator):
    pytest.importorskip("torch")
    config = apply_context_option(CFG, estimator)
    _, off = _episode(config, "despot")
    agent, on = _episode(apply_context_option(config, None, compare=True), "despot")
    shadow = other_estimator(estimator)
    for k, (a, b) in enumerate(zip(off, on)):
        assert (a.action, a.action_status, a.command) == (b.action, b.action_status, b.command), k
        assert np.array_equal(a.context_belief, b.context_belief), k
        assert np.array_equal(a.particles, b.particles) and np.array_equal(a.weights, b.weights), k
        assert np.array_equal(a.q_star, b.q_star) if a.q_star is not None else b.q_star is None, k
        assert a.shadow_context_belief is None and a.shadow_context_estimator is None
        assert b.shadow_context_estimator == shadow
        assert b.shadow_context_belief.shape == (4,) and np.isclose(b.shadow_context_belief.sum(), 1.0), k
    assert len({a.action for a in off} - {None}) >= 2  # the episode decided, and changed its mind
    beliefs = np.array([s.context_belief for s in on])
    shadows = np.array([s.shadow_context_belief for s in on])
    assert np.abs(beliefs - shadows).max() > 0.05  # the other estimator, not a copy
    if estimator == "learned":
        # The Bayes belief the learned one runs inside it (one of its inputs) is the compared one, on the same inputs.
        assert np.array_equal(agent.served.context.features.bayes.belief, agent.served.shadow_context.belief)


def test_a_fault_in_the_compared_estimator_switches_it_off_with_a_note_and_the_cycle_goes_on():
    scen = load_scenario("occlusion")
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, CFG, seed=0)
    agent = TrackerAgent(CFG, world=world.world_map(), seed=0, method="table")
    # A second Bayes belief as the compared one: the fault path without torch (a real comparison of a
    # Bayes run is the learned belief).
    agent.served.shadow_context = ShadowContext("bayes", ContextEstimator(CFG.context, CFG.sensor))
    snap = agent.step(sim.observe())
    assert snap.shadow_context_estimator == "bayes" and np.allclose(snap.shadow_context_belief, snap.context_belief)

    def broken(*_args, **_kw):
        raise InvalidInputError("boom")

    agent.served.shadow_context.context.step = broken
    sim.command(snap.command)
    snap = agent.step(sim.observe())
    assert any(e.startswith("context comparison (bayes) stopped") and "boom" in e for e in snap.events), snap.events
    assert snap.shadow_context_belief is None and snap.shadow_context_estimator is None
    sim.command(snap.command)
    snap = agent.step(sim.observe())
    assert snap.shadow_context_belief is None and not any("comparison" in e for e in snap.events)


def test_the_flag_is_on_demo_sim_and_run_and_turns_the_comparison_on():
    from webui.demo import build_parser as demo_parser

    assert demo_parser().parse_args(["--compare-context"]).compare_context is True
    assert demo_parser().parse_args([]).compare_context is False
    try:
        from webui.run_ros import build_parser as run_parser
    except ModuleNotFoundError:  # the ros extra is missing
        run_parser = None
    if run_parser is not None:
        assert run_parser().parse_args(["--ros", "--compare-context"]).compare_context is True
    assert apply_context_option(TrackerConfig(), None).context.compare is False


def _sim(*args: str, env: dict | None = None, code: str | None = None) -> subprocess.CompletedProcess:
    argv = ["sim", "--scenario", "occlusion", "--method", "table", "--duration", "1", *args]
    code = code or "import sys\nfrom webui import cli\n"
    code += f"sys.exit(cli.main({argv!r}))\n"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                          env={**os.environ, **(env or {})}, timeout=120)


def test_compare_context_without_torch_refuses_to_start_in_one_line():
    r = _sim("--compare-context", code="import sys; sys.modules['torch'] = None\nfrom webui import cli\n")
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "context comparison" in lines[0] and "needs torch" in lines[0], r.stderr
    assert ".[learn]" in lines[0] and "Traceback" not in r.stderr and "SR" not in r.stdout


def test_compare_context_without_a_model_refuses_to_start_in_one_line(tmp_path):
    pytest.importorskip("torch")
    (tmp_path / "scenarios").symlink_to(REPO / "assets" / "scenarios")
    (tmp_path / "worlds").symlink_to(REPO / "assets" / "worlds")
    r = _sim("--compare-context", env={"ACTIVETRACK_ASSETS": str(tmp_path)})
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "context comparison" in lines[0] and "no such file" in lines[0], r.stderr
    assert "SR" not in r.stdout


def test_a_sim_episode_runs_with_the_comparison():
    pytest.importorskip("torch")
    r = _sim("--compare-context", "--json")
    assert r.returncode == 0, r.stderr
    assert '"success_ratio"' in r.stdout
