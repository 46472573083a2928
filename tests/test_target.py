"""The per-target container: one target is the single-target agent of before, bit for bit; more targets
each keep a filter and a context belief of their own without touching the served one's cycle."""

import json
from pathlib import Path

import numpy as np
import pytest

from hsr_bridge.evaluation._truth import true_context
from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
from tracker.agent import TrackerAgent
from tracker.config import TrackerConfig
from tracker.types import Context

# A trial budget instead of the wall-clock budget makes every decision, hence every run, repeatable.
CFG = TrackerConfig().replace(planner__max_trials=40)
GOLDEN = Path(__file__).parent / "data" / "one_target_cycles.json"
EPISODES = [("disappearance", "despot", 2), ("occlusion", "oracle-context", 5), ("passersby", "table", 1)]


def _episode(scenario: str, method: str, seed: int, *, duration_s: float = 20.0, **agent_options):
    """Every cycle's command, estimate, context belief and particle sum over a seeded realistic episode."""
    scen = load_scenario(scenario)
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, CFG, seed=seed, sensing="realistic")
    agent = TrackerAgent(CFG, world=world.world_map(), seed=seed, method=method,
                         context_truth=lambda: true_context(sim.ground_truth()), **agent_options)
    rows, t0 = [], None
    while True:
        frame = sim.observe()
        snap = agent.step(frame)
        sim.command(snap.command)
        t0 = frame.t if t0 is None else t0
        c = snap.command
        head = [np.nan if a is None else a for a in (c.pan, c.tilt)]  # None: the head holds
        rows.append([c.vx, c.vy, c.wz, *head, *snap.estimate.tolist(), *snap.context_belief.tolist(),
                     float(snap.particles.astype(np.float64).sum())])
        if frame.t - t0 >= duration_s:
            return agent, rows


@pytest.mark.parametrize(("scenario", "method", "seed"), EPISODES)
def test_one_target_reproduces_the_single_target_agent_exactly(scenario, method, seed):
    # tests/data/one_target_cycles.json: the same episodes run by the agent before it held its
    # targets in a container (commit 34f5dbe); every number must come back bit for bit.
    golden = json.loads(GOLDEN.read_text())[f"{scenario}/{method}/{seed}"]
    _, rows = _episode(scenario, method, seed)
    assert len(rows) == len(golden)
    assert np.array_equal(np.array(rows), np.array(golden), equal_nan=True)


def test_a_second_target_keeps_its_own_belief_and_leaves_the_served_cycle_unchanged():
    one, rows_one = _episode("occlusion", "despot", 3, duration_s=12.0)
    two, rows_two = _episode("occlusion", "despot", 3, duration_s=12.0, targets=("cup", "keys"))
    assert two.served.name == "cup" and list(two.targets) == ["cup", "keys"]
    # the served target's cycle is the one-target agent's: the second draws from a stream of its own
    assert np.array_equal(np.array(rows_one), np.array(rows_two), equal_nan=True)
    cup, keys = two.targets["cup"].filter, two.targets["keys"].filter
    assert keys is not None and keys is not cup
    # both are updated by every frame: the label "target" names both until detectors label by name,
    # so both estimates follow the same object, from different particles
    assert not np.array_equal(cup.belief.positions, keys.belief.positions)
    assert np.linalg.norm(cup.estimate() - keys.estimate()) < 0.3
    assert two.targets["keys"].sightings.last_seen_t == two.targets["cup"].sightings.last_seen_t
    belief = two.targets["keys"].context.belief
    assert np.isclose(belief.sum(), 1.0) and np.all(np.isfinite(belief))


def test_resume_releases_every_target_declared_irrecoverable():
    cfg = CFG.replace(context__irrecoverable_timeout_s=3.0)
    scen = load_scenario("disappearance")
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, cfg, seed=0)
    agent = TrackerAgent(cfg, world=world.world_map(), seed=0, method="passive", targets=("cup", "keys"))
    snap = None
    for _ in range(400):
        snap = agent.step(sim.observe())
        sim.command(snap.command)
        if all(track.failed for track in agent.targets.values()):
            break
    assert snap.failed and snap.command.is_base_zero
    assert all(int(np.argmax(t.context.belief)) == Context.IRRECOVERABLE for t in agent.targets.values())
    agent.resume()
    snap = agent.step(sim.observe())
    assert not snap.failed and not any(track.failed for track in agent.targets.values())


@pytest.mark.parametrize("targets", [(), ("cup", "cup"), ("",), ("cup", 3)])
def test_target_names_must_be_distinct_and_non_empty(targets):
    scen = load_scenario("occlusion")
    with pytest.raises(ValueError, match="targets must be one or more distinct non-empty names"):
        TrackerAgent(CFG, world=load_world(scen.world).world_map(), seed=0, targets=targets)
