"""Decision methods: the registry, the fixed table, and the oracle fed the true context."""

from __future__ import annotations

import numpy as np
import pytest

from hsr_bridge.evaluation import TRUE_CONTEXT, true_context
from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
from tracker.agent import TrackerAgent
from tracker.config import ConfigError, TrackerConfig
from tracker.decision import METHODS, POLICIES, DecisionInput, make_policy
from tracker.particles import ParticleBelief
from tracker.types import Action, CameraIntrinsics, Context, WorldMap
from tracker.view_selection import ViewPlanner

CFG = TrackerConfig().replace(planner__max_trials=30, view_selection__num_candidates=64)


def _input(context: Context, views: ViewPlanner) -> DecisionInput:
    b = np.full(4, 0.02)
    b[context] = 0.94
    rng = np.random.default_rng(0)
    pts = np.array([2.0, 0.5, 0.8]) + rng.normal(0.0, 0.2, (300, 3))
    return DecisionInput(q=np.zeros(5), target_seen=False, context_belief=b,
                         belief=ParticleBelief(pts, np.full(300, -np.log(300))), estimate=pts.mean(axis=0),
                         people=np.zeros((0, 3)), intrinsics=CameraIntrinsics.from_fov(160, 120), occluders=(),
                         world=WorldMap(), views=views)


def test_every_method_is_built_from_the_one_registry_and_others_are_refused():
    assert METHODS == tuple(POLICIES)
    assert {"despot", "pomcp", "greedy", "table", "passive", "oracle-context"} <= set(METHODS)
    for m in METHODS:
        assert make_policy(m, CFG, np.random.default_rng(0)) is not None
    with pytest.raises(ValueError, match="decision method must be one of"):
        make_policy("random", CFG, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="config.planner.method: 'random' is not a decision method"):
        TrackerConfig.from_dict({"planner": {"method": "random"}})


@pytest.mark.parametrize("context, expected", [(Context.VISIBLE, Action.TRACK), (Context.OCCLUDED, Action.ACTIVE_MOVE),
                                               (Context.DISAPPEARANCE, Action.SEARCH), (Context.IRRECOVERABLE, None)])
def test_table_maps_the_most_likely_context_to_its_action(context, expected):
    views = ViewPlanner(CFG, WorldMap(), np.random.default_rng(1))
    assert make_policy("table", CFG, np.random.default_rng(0)).decide(_input(context, views)) == expected
    # ActiveMove needs a view to move to; the other actions choose none
    assert (views.q_star is not None) == (expected == Action.ACTIVE_MOVE)


def _occlusion(method: str, seed: int = 0, **kw):
    scen = load_scenario("occlusion")
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, CFG, seed=seed)
    return sim, TrackerAgent(CFG, world=world.world_map(), seed=seed, method=method, **kw)


def test_the_agent_holds_still_when_the_table_says_irrecoverable():
    sim, agent = _occlusion("table")
    agent.served.context.declare(Context.IRRECOVERABLE)  # the belief's most likely context, before the frame's evidence
    agent.served.context.step = lambda *a, **k: agent.served.context.belief  # keep it there
    snap = agent.step(sim.observe())
    assert snap.action is None and snap.command.is_base_zero and snap.action_status == "idle"


def test_oracle_context_needs_the_truth_and_believes_it_one_hot():
    with pytest.raises(ValueError, match="give context_truth"):
        _occlusion("oracle-context")
    truth = {"now": Context.OCCLUDED}
    sim, agent = _occlusion("oracle-context", context_truth=lambda: truth["now"])
    snap = agent.step(sim.observe())  # the target stands in plain view, yet the oracle says Occluded
    np.testing.assert_array_equal(snap.context_belief, [0.0, 1.0, 0.0, 0.0])
    truth["now"] = Context.DISAPPEARANCE
    np.testing.assert_array_equal(agent.step(sim.observe()).context_belief, [0.0, 0.0, 1.0, 0.0])


def test_true_context_follows_the_scenario_occluded_behind_the_crate_taken_by_the_person():
    assert set(TRUE_CONTEXT.values()) == {Context.VISIBLE, Context.OCCLUDED, Context.DISAPPEARANCE}
    for scenario, seed, expected in (("occlusion", 0, Context.OCCLUDED), ("disappearance", 0, Context.DISAPPEARANCE)):
        scen = load_scenario(scenario)
        world = load_world(scen.world)
        sim = SimulatedHSR(world, scen, CFG, seed=seed)
        seen = []
        for _ in range(300):  # 30 s, the robot standing still: the scripted disturbance happens
            sim.observe()
            seen.append(true_context(sim.ground_truth()))
        assert seen[0] == Context.VISIBLE
        assert expected in seen, (scenario, set(seen))
