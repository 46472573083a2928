"""The agent loop on seeded simulator episodes: outcomes, reproducibility, operator stop."""

import numpy as np
import pytest

from hsr_bridge.evaluation import run_trial
from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
from tracker.agent import TrackerAgent
from tracker.config import TrackerConfig
from tracker.types import Action, Command, Context

# A trial budget instead of the wall-clock budget makes every decision, hence every run, repeatable.
CFG = TrackerConfig().replace(planner__max_trials=40)


@pytest.mark.parametrize("sensing", ["ideal", "realistic"])
def test_occluded_target_is_relocated_by_active_move(sensing):
    r = run_trial("occlusion", "despot", 0, config=CFG, duration_s=30.0, sensing=sensing)
    # the crate slides in after 4-6 s of tracking (and covers the target within about 2 s);
    # ActiveMove finds the target behind it
    (e,) = [e for e in r.events if 4.0 <= e["start_t"] <= 8.0]
    assert e["relocated"] and e["action"] == "active_move"
    assert e["end_t"] - e["start_t"] < 15.0
    if sensing == "ideal":  # the crate is the only cause of a loss when the sensing is ideal
        assert len(r.events) == 1 and r.metrics["success_ratio"] == 1.0


def test_target_carried_away_by_a_person_is_relocated_by_search():
    # ideal sensing: the person carrying the target off is the only cause of a loss
    r = run_trial("disappearance", "despot", 2, config=CFG, duration_s=45.0, sensing="ideal")
    relocated = [e for e in r.events if e["relocated"]]
    assert relocated and relocated[0]["action"] == "search"
    # found where the person put it down (the metrics require the estimate within 0.5 m of the truth)
    assert relocated[0]["end_t"] - relocated[0]["start_t"] < 30.0


def test_same_seed_gives_the_same_metrics():
    a = run_trial("occlusion", "despot", 1, config=CFG, duration_s=15.0)
    b = run_trial("occlusion", "despot", 1, config=CFG, duration_s=15.0)
    assert a.metrics == b.metrics and a.events == b.events
    c = run_trial("occlusion", "despot", 2, config=CFG, duration_s=15.0)
    assert c.events != a.events


def _episode(method="despot", seed=0):
    scen = load_scenario("occlusion")
    world = load_world(scen.world)
    return SimulatedHSR(world, scen, CFG, seed=seed), TrackerAgent(CFG, world=world.world_map(), seed=seed, method=method)


def test_override_to_stop_zeroes_the_command_within_one_cycle():
    sim, agent = _episode()
    moving = False
    for _ in range(80):  # until the base moves (the occlusion makes ActiveMove drive)
        snap = agent.step(sim.observe())
        sim.command(snap.command)
        if not snap.command.is_base_zero:
            moving = True
            break
    assert moving
    agent.set_override("stop")
    snap = agent.step(sim.observe())
    assert snap.command.is_base_zero and snap.override == "stop"
    assert any(e.kind == "override" and e.detail == "stop" for e in agent.operator_log)
    # and it stays stopped while the override holds
    for _ in range(5):
        assert agent.step(sim.observe()).command.is_base_zero


def test_forced_action_overrides_the_planner_and_teleop_replaces_the_command():
    sim, agent = _episode()
    for _ in range(5):
        agent.step(sim.observe())
    agent.set_override("search")
    snap = agent.step(sim.observe())
    assert snap.action == Action.SEARCH
    teleop = Command(vx=0.1, wz=0.2)
    agent.set_command_override(teleop)
    snap = agent.step(sim.observe())
    # the first cycle is acceleration-limited (0.5 m/s^2, 1 rad/s^2 over 0.1 s) ...
    assert snap.command.vx <= 0.05 + 1e-9
    for _ in range(5):
        snap = agent.step(sim.observe())
    # ... then the teleop command passes unchanged
    assert (snap.command.vx, snap.command.vy, snap.command.wz) == pytest.approx((0.1, 0.0, 0.2))
    agent.set_command_override(None)
    agent.set_override("auto")
    snap = agent.step(sim.observe())
    assert snap.override == "auto"


def test_failure_after_the_timeout_declares_irrecoverable_and_stops():
    cfg = CFG.replace(context__irrecoverable_timeout_s=3.0)
    scen = load_scenario("disappearance")
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, cfg, seed=0)
    agent = TrackerAgent(cfg, world=world.world_map(), seed=0, method="passive")
    snap = None
    for _ in range(400):
        snap = agent.step(sim.observe())
        sim.command(snap.command)
        if snap.failed:
            break
    assert snap.failed and snap.command.is_base_zero
    assert int(np.argmax(snap.context_belief)) == Context.IRRECOVERABLE
