"""The per-target container: one target is the single-target agent of before, bit for bit; more targets
each keep a filter and a context belief of their own without touching the served one's cycle."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from hsr_bridge.evaluation import with_budget
from hsr_bridge.evaluation._truth import true_context
from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world, track_world_targets
from tracker.agent import TrackerAgent
from tracker.association import frames_by_target
from tracker.attention import TargetValue, choose_target
from tracker.config import TrackerConfig
from tracker.metrics import RELOCATION_DISTANCE_M
from tracker.particles import ParticleBelief
from tracker.types import CameraIntrinsics, Context, Detection, Frame, RobotConfiguration

# A trial budget instead of the wall-clock budget makes every decision, hence every run, repeatable.
CFG = TrackerConfig().replace(planner__max_trials=40)
GOLDEN = Path(__file__).parent / "data" / "one_target_cycles.json"
EPISODES = [("disappearance", "despot", 2), ("occlusion", "oracle-context", 5), ("passersby", "table", 1)]


def _named(frame: Frame, name: str) -> Frame:
    """The frame with its target detections named ``name`` (a detector that tells targets apart)."""
    dets = tuple(dataclasses.replace(d, target=name) if d.label == "target" else d for d in frame.detections)
    return dataclasses.replace(frame, detections=dets)


def _episode(scenario: str, method: str, seed: int, *, duration_s: float = 20.0, config: TrackerConfig = CFG,
             name: str | None = None):
    """Every cycle's command, estimate, context belief and particle sum over a seeded realistic episode
    (its target detections named ``name``, and that target pinned, if given)."""
    scen = load_scenario(scenario)
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, config, seed=seed, sensing="realistic")
    agent = TrackerAgent(config, world=world.world_map(), seed=seed, method=method,
                         context_truth=lambda: true_context(sim.ground_truth()))
    if name is not None:
        agent.pin_target(name)
    rows, t0 = [], None
    while True:
        frame = sim.observe()
        snap = agent.step(frame if name is None else _named(frame, name))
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
    two, rows_two = _episode("occlusion", "despot", 3, duration_s=12.0, name="cup",
                             config=CFG.replace(targets__names=["cup", "keys"]))
    assert two.served.name == "cup" and list(two.targets) == ["cup", "keys"]
    # The detector names the bottle "cup", and the operator pins the cup: its cycle is the one-target
    # agent's (the keys' filter draws from a stream of its own and takes no detection of the cup's).
    assert np.array_equal(np.array(rows_one), np.array(rows_two), equal_nan=True)
    cup, keys = two.targets["cup"], two.targets["keys"]
    assert keys.filter is not None and keys.filter is not cup.filter
    assert cup.sightings.last_seen_point is not None and keys.sightings.last_seen_point is None
    # the keys were looked for in every frame and never seen: their belief has left Visible
    b0 = np.asarray(CFG.context.initial_belief)
    assert keys.context.belief[Context.VISIBLE] < b0[Context.VISIBLE]
    assert np.isclose(keys.context.belief.sum(), 1.0)


def _belief_at(center, sigma=0.1, n=400, seed=0):
    rng = np.random.default_rng(seed)
    return ParticleBelief(np.asarray(center) + sigma * rng.standard_normal((n, 3)), np.zeros(n))


def _frame(*detections):
    return Frame(t=0.0, q=RobotConfiguration(0.0, 0.0, 0.0, 0.0, 0.0), intrinsics=CameraIntrinsics.from_fov(160, 120, 58.0, 45.0),
                 detections=tuple(detections))


def _box(k):
    return (10.0 * k, 10.0, 10.0 * k + 8.0, 20.0)


def _labels(frame):
    return [(d.label, d.bbox[0]) for d in frame.detections]


GATE = dict(gate_mahalanobis=CFG.agent.gate_mahalanobis, detection_variance=CFG.sensor.detection_variance)


def test_unnamed_detections_go_to_the_nearest_belief_and_are_objects_for_the_others():
    beliefs = {"cup": _belief_at((0.0, 0.0, 0.8)), "keys": _belief_at((3.0, 0.0, 0.8))}
    near_keys = Detection("target", _box(1), 0.9, (2.9, 0.1, 0.8))
    near_cup = Detection("target", _box(2), 0.8, (0.1, -0.1, 0.8))
    no_point = Detection("target", _box(3), 0.99)
    person = Detection("person", _box(4), 1.0, (1.5, 1.0, 0.9))
    frames = frames_by_target(_frame(near_keys, near_cup, no_point, person), beliefs, **GATE)
    # each detection's squared Mahalanobis distance, computed here: the cup's is nearest the cup's belief
    for det, mine, other in ((near_cup, "cup", "keys"), (near_keys, "keys", "cup")):
        m2 = {name: _mahalanobis2(b, det.point) for name, b in beliefs.items()}
        assert m2[mine] < GATE["gate_mahalanobis"] ** 2 < m2[other]
    # without a point nothing tells whose it is: neither target sees it
    assert _labels(frames["cup"]) == [("object", 10.0), ("target", 20.0), ("person", 40.0)]
    assert _labels(frames["keys"]) == [("target", 10.0), ("object", 20.0), ("person", 40.0)]


def test_a_named_detection_goes_to_its_target_wherever_it_is():
    beliefs = {"cup": _belief_at((0.0, 0.0, 0.8)), "keys": _belief_at((3.0, 0.0, 0.8))}
    keys_at_cup = Detection("target", _box(1), 0.9, (0.0, 0.0, 0.8), target="keys")
    stranger = Detection("target", _box(2), 0.9, (3.0, 0.0, 0.8), target="wallet")  # a target no one tracks
    frames = frames_by_target(_frame(keys_at_cup, stranger), beliefs, **GATE)
    assert _labels(frames["keys"]) == [("target", 10.0)]
    assert _labels(frames["cup"]) == [("object", 10.0)]
    # one target, unnamed detections: the frame itself (the single-object tracker)
    frame = _frame(Detection("target", _box(1), 0.9, (5.0, 5.0, 0.8)))
    assert frames_by_target(frame, {"target": beliefs["cup"]}, **GATE)["target"] is frame


def test_detections_beyond_every_gate_go_to_a_target_that_has_none():
    beliefs = {"cup": _belief_at((0.0, 0.0, 0.8)), "keys": _belief_at((3.0, 0.0, 0.8)), "pen": None}
    at_cup = Detection("target", _box(1), 0.5, (0.0, 0.1, 0.8))
    far_a = Detection("target", _box(2), 0.6, (9.0, 9.0, 0.8))
    far_b = Detection("target", _box(3), 0.9, (3.0, 9.0, 0.8))
    far_c = Detection("target", _box(4), 0.7, (8.0, -9.0, 0.8))
    frames = frames_by_target(_frame(at_cup, far_a, far_b, far_c), beliefs, **GATE)
    mine = {name: [d.bbox[0] for d in f.detections if d.label == "target"] for name, f in frames.items()}
    # the best-scored far one to the target without a belief; the next to the free target (keys,
    # whose gate then holds it back until confirmed); the last finds no free target
    assert mine == {"cup": [10.0], "pen": [30.0], "keys": [40.0]}
    assert all(len(f.detections) == 3 for f in frames.values())  # far_a: no target's, dropped


def _mahalanobis2(belief, point):
    w = belief.weights()
    mean = w @ belief.positions
    d = belief.positions - mean
    cov = (d * w[:, None]).T @ d + CFG.sensor.detection_variance * np.eye(3)
    diff = np.asarray(point) - mean
    return float(diff @ np.linalg.inv(cov) @ diff)


def test_targets_are_added_and_removed_while_running_and_the_next_one_is_served():
    scen = load_scenario("occlusion")
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, CFG, seed=0)
    agent = TrackerAgent(CFG, world=world.world_map(), seed=0)
    agent.step(sim.observe())
    agent.add_target("keys")
    assert list(agent.targets) == ["target"]  # applied at the start of the next cycle
    agent.step(sim.observe())
    assert list(agent.targets) == ["target", "keys"] and agent.targets["keys"].filter is not None
    with pytest.raises(ValueError, match="distinct non-empty names"):
        agent.add_target("keys")
    with pytest.raises(ValueError, match="no target named 'wallet'"):
        agent.remove_target("wallet")
    agent.remove_target("target")
    snap = agent.step(sim.observe())
    assert list(agent.targets) == ["keys"] and agent.served.name == "keys"
    assert np.array_equal(snap.context_belief, agent.targets["keys"].context.belief)
    with pytest.raises(ValueError, match="only target"):
        agent.remove_target("keys")
    assert [(e.kind, e.detail) for e in agent.operator_log] == [("add target", "keys"), ("remove target", "target")]
    agent.reset()
    agent.step(sim.observe())
    assert list(agent.targets) == ["keys"]  # a reset forgets the beliefs, not the targets


def test_resume_releases_every_target_declared_irrecoverable():
    cfg = CFG.replace(context__irrecoverable_timeout_s=3.0, targets__names=["cup", "keys"])
    scen = load_scenario("disappearance")
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, cfg, seed=0)
    agent = TrackerAgent(cfg, world=world.world_map(), seed=0, method="passive")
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




@pytest.mark.parametrize("scenario", ["two_targets", "three_targets"])
def test_every_target_of_a_simulated_world_is_tracked_from_its_own_detections(scenario):
    scen = load_scenario(scenario)
    world = load_world(scen.world)
    config = track_world_targets(CFG, world)
    assert config.targets.names == tuple(t.name for t in world.targets)
    sim = SimulatedHSR(world, scen, config, seed=4, sensing="realistic")
    agent = TrackerAgent(config, world=world.world_map(), seed=4, method="despot")
    named = set()
    for _ in range(30):  # 3 s on the table, before any event fires
        frame = sim.observe()
        named |= {d.target for d in frame.detections if d.label == "target"}
        sim.command(agent.step(frame).command)
    assert named >= set(config.targets.names)  # the simulated detector tells the targets apart
    truth = {t.name: t.position for t in sim.ground_truth().targets}
    for name, track in agent.targets.items():
        # each filter sits on its own target (within the metrics' relocation distance), nearer it
        # than any other (they stand 0.4-0.6 m apart)
        error = {other: float(np.linalg.norm(track.filter.estimate() - p)) for other, p in truth.items()}
        assert min(error, key=error.get) == name and error[name] < RELOCATION_DISTANCE_M, (name, error)


def _value(unseen_s, relocation=1.0, priority=1.0, failed=False):
    return TargetValue(unseen_s=unseen_s, relocation=relocation, priority=priority, failed=failed)


def test_the_served_target_is_the_one_of_highest_priority_times_time_unseen_times_relocation_chance():
    choose = lambda values, **kw: choose_target(values, **{"served": "cup", "served_since_s": 60.0,  # noqa: E731
                                                           "attention": "value", "config": CFG, **kw})
    # v = w u p: keys 1 x 10 x 0.5 = 5 beats pen 1 x 20 x 0.2 = 4; the cup in view has 0
    values = {"cup": _value(0.0), "keys": _value(10.0, 0.5), "pen": _value(20.0, 0.2)}
    assert [round(v.value, 6) for v in values.values()] == [0.0, 5.0, 4.0]
    assert choose(values) == "keys"
    assert choose({**values, "pen": _value(20.0, 0.2, priority=2.0)}) == "pen"  # w = 2: 8 > 5
    assert choose({**values, "keys": _value(10.0, 0.5, failed=True)}) == "pen"  # Irrecoverable: skipped
    assert choose({"cup": _value(0.0), "keys": _value(0.0)}) == "cup"  # all in view: keep the served
    # within min_dwell_s of a switch (or of the served target's finding) the served target is kept
    assert choose(values, served_since_s=CFG.targets.min_dwell_s / 2) == "cup"
    assert choose(values, served_since_s=CFG.targets.min_dwell_s) == "keys"
    # a failed served target is left at once; with every target failed the served one stays
    assert choose({**values, "cup": _value(0.0, failed=True)}, served_since_s=0.0) == "keys"
    assert choose({n: _value(5.0, failed=True) for n in values}) == "cup"


def test_a_served_target_just_found_is_watched_for_the_minimum_dwell_before_the_robot_turns_away():
    # two_targets, seed 0: the served bottle is found within the first second while the mug is
    # out of sight. Its value drops to 0 the moment it is found, so a rule that re-chooses then
    # turns to the mug in that very cycle and gives the sighting up; the dwell restarts instead,
    # at the first finding after each switch (not at every finding of a flickering detection:
    # the robot turns to the other target again within the episode).
    scenario = load_scenario("two_targets")
    world = load_world(scenario.world)
    config = track_world_targets(with_budget(CFG, "trials"), world)
    sim = SimulatedHSR(world, scenario, config, seed=0)
    agent = TrackerAgent(config, world=world.world_map(), seed=0)
    dwell = config.targets.min_dwell_s
    found_at, cycles = [], []  # (t, name) of the first finding of the served target after each switch; (t, served)
    first = True
    while sim.time < 30.0:
        served, was_seen = agent.served.name, agent.served.seen
        snap = agent.step(sim.observe())
        sim.command(snap.command)
        if first and agent.targets[served].seen and not was_seen:
            found_at.append((snap.t, served))
            first = False
        cycles.append((snap.t, agent.served.name))
        first = first or agent.served.name != served
    assert len(found_at) >= 2, "the served target was found after fewer than two switches: the scenario no longer tests the dwell"
    for t_found, name in found_at:
        held = [s for t, s in cycles if t_found <= t < t_found + dwell]
        assert held and set(held) == {name}, (t_found, name, sorted(set(held)))


def test_a_target_context_change_held_with_the_confidence_is_a_replanning_point_once():
    from types import SimpleNamespace

    from tracker.target import TargetTrack

    track = TargetTrack("cup", CFG, world=load_world("lab").world_map(), rng=np.random.default_rng(0), context_truth=None)
    c = CFG.agent.context_change_confidence
    changes = []
    for belief in ([0.9, 0.1, 0, 0],           # the first confident context: a change from none
                   [0.9, 0.1, 0, 0],           # the same: none
                   [0.45, c - 0.01, 0.1, 0],   # Occluded most likely, below the confidence: none
                   [0.1, c, 0, 0],             # Occluded at the confidence: a change
                   [0.1, 0.9, 0, 0],           # held: none
                   [0.9, 0.1, 0, 0]):          # back to Visible: a change
        track.context = SimpleNamespace(belief=np.array(belief, dtype=np.float64))
        track._note_context()
        changes.append(track.context_changed)
    assert changes == [True, False, False, True, False, True]
    assert track.confident_context == Context.VISIBLE


def test_the_turns_baseline_serves_each_target_for_its_dwell_time_in_order():
    values = {"cup": _value(0.0), "keys": _value(10.0, failed=True), "pen": _value(0.0)}
    turns = dict(attention="turns", config=CFG)
    assert choose_target(values, served="cup", served_since_s=CFG.targets.dwell_s - 0.1, **turns) == "cup"
    assert choose_target(values, served="cup", served_since_s=CFG.targets.dwell_s, **turns) == "pen"  # keys failed
    assert choose_target(values, served="pen", served_since_s=CFG.targets.dwell_s, **turns) == "cup"


def test_a_target_lost_for_good_does_not_stop_the_robot_while_another_is_tracked():
    cfg = CFG.replace(context__irrecoverable_timeout_s=4.0)
    world = load_world("lab_two_targets")
    config = track_world_targets(cfg, world)
    sim = SimulatedHSR(world, None, config, seed=2, sensing="ideal")  # a static world: nothing moves
    agent = TrackerAgent(config, world=world.world_map(), seed=2, method="despot")
    sim.state.target_present[1] = False  # the mug is never seen: it is declared Irrecoverable after 4 s
    notes = []
    for _ in range(100):
        snap = agent.step(sim.observe())
        sim.command(snap.command)
        notes += snap.events
    assert agent.targets["mug"].failed and not agent.targets["bottle"].failed
    assert "mug not found for 4 s: Irrecoverable" in notes and not snap.failed
    assert agent.served.name == "bottle" and snap.action is not None  # the robot serves the bottle on
    assert [p.served for p in snap.targets] == [True, False] and [p.failed for p in snap.targets] == [False, True]


def test_the_oracle_context_is_refused_for_several_targets():
    world = load_world("lab_two_targets")
    with pytest.raises(ValueError, match="reads one target's true context: it is not defined for several targets"):
        TrackerAgent(track_world_targets(CFG, world), world=world.world_map(), seed=0, method="oracle-context",
                     context_truth=lambda: Context.VISIBLE)
