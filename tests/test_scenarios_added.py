"""The scenarios where waiting, moving and searching should each win (issue #13 item 6).

Each is checked in the simulator with its own ground truth, the robot left where it starts (no
planner): ``passersby`` blocks the line of sight for short spells only; in ``corner_occlusion`` the
target stays hidden from the start view once the shelf is in front of it, and a pose 1.5 m to the
side sees it; in ``carried_off`` the target ends far from where it stood, out of the start view.
"""

from __future__ import annotations

import numpy as np
import pytest

from hsr_bridge.evaluation import PRESETS
from hsr_bridge.evaluation._truth import true_context
from hsr_bridge.sim import SimulatedHSR, SimulationFileError, load_scenario
from hsr_bridge.sim.detector import visibility
from tracker.config import TrackerConfig
from tracker.kinematics import look_at_angles
from tracker.types import Context

CFG = TrackerConfig()
ADDED = ("passersby", "corner_occlusion", "carried_off")


def _sim(name: str, seed: int) -> SimulatedHSR:
    return SimulatedHSR(None, name, CFG, seed=seed, sensing="ideal")


def _skip(sim: SimulatedHSR, seconds: float) -> None:
    """Advance without rendering all but the last frame (the world is static by then)."""
    n = int(round(seconds * CFG.camera.frame_rate)) - sim.steps_per_observe
    for _ in range(max(0, n)):
        sim.step_physics()
    sim.observe()


def _visible_from(sim: SimulatedHSR, q: np.ndarray) -> bool:
    """The ground truth's visibility rule applied to a render of the current scene from q."""
    vis = visibility(sim.render_result(q), sim.world.target_id)
    return vis.is_visible(sim.truth_visibility)


def _done(sim: SimulatedHSR, event: str) -> bool:
    return any(msg == f"event {event!r} done" for _, msg in sim.events_log)


@pytest.mark.parametrize("name", ADDED)
def test_added_scenarios_load_and_are_in_the_default_preset(name):
    s = load_scenario(name)
    assert s.events and s.duration_s > 0
    preset = PRESETS["default"]
    assert name in preset.scenarios
    assert preset.seeds(name, "despot") == preset.trials == 30


def test_passersby_block_the_line_of_sight_briefly_and_often():
    sim = _sim("passersby", seed=0)
    start = sim.state.target_center.copy()
    seen = []
    while sim.time < 40.0:
        sim.observe()
        gt = sim.ground_truth()
        seen.append(gt.target_visible)
        if not gt.target_visible:  # a walker in front of it: the truth's context is Occluded
            assert gt.target_status == "occluded" and true_context(gt) == Context.OCCLUDED
    seen = np.array(seen)
    dt = 1.0 / CFG.camera.perception_rate
    edges = np.flatnonzero(np.diff(np.r_[0, (~seen).astype(int), 0]))
    spells = (edges[1::2] - edges[0::2]) * dt
    assert len(spells) >= 4, "a walker every 4-10 s"
    assert spells.max() < 2.0
    assert seen.mean() > 0.9
    assert sum("passes by" in msg for _, msg in sim.events_log) >= 4
    assert np.allclose(sim.ground_truth().target_position, start)  # the target itself never moves


def test_corner_occlusion_hides_the_target_for_good_and_a_side_step_sees_it():
    sim = _sim("corner_occlusion", seed=0)
    q0 = sim.robot.q.copy()
    start = sim.state.target_center.copy()
    assert sim.ground_truth().target_visible
    while not _done(sim, "shelf_in_front"):
        sim.observe()
        assert sim.time < 30.0
    while sim.time < sim.scenario.duration_s:
        _skip(sim, 5.0)
        gt = sim.ground_truth()
        assert not gt.target_visible and gt.target_status == "occluded", gt.t
        assert true_context(gt) == Context.OCCLUDED
    assert np.allclose(sim.state.target_center, start)
    assert not _visible_from(sim, q0)
    sides = []
    for dy in (-1.5, 1.5):
        q = q0.copy()
        q[1] += dy
        q[3:5] = look_at_angles(q, sim.state.target_center, CFG.head)
        sides.append(_visible_from(sim, q))
    assert any(sides), "a base move of about 1.5 m sideways looks past the shelf"


def test_carried_off_ends_far_away_out_of_the_start_view():
    sim = _sim("carried_off", seed=0)
    q0 = sim.robot.q.copy()
    start = sim.state.target_center.copy()
    statuses = set()
    while not _done(sim, "leave_it"):
        sim.observe()
        gt = sim.ground_truth()
        statuses.add(gt.target_status)
        if gt.target_status == "carried":
            assert true_context(gt) == Context.DISAPPEARANCE
        assert sim.time < 60.0
    assert "carried" in statuses
    assert sum("picked up" in msg for _, msg in sim.events_log) == 1  # carried on, not picked up twice
    _skip(sim, sim.scenario.duration_s - sim.time)
    end = sim.state.target_center
    assert np.hypot(*(end[:2] - start[:2])) > 2.0
    assert not _visible_from(sim, q0) and not sim.ground_truth().target_visible
    dana = sim.state.people_xy[sim.world.person_index("dana")]
    assert np.hypot(*(dana - end[:2])) < 1.0  # she stays beside it: following her finds it


BASE = """
name = "bad"
world = "hall"
duration_s = 10.0
[[events]]
name = "walkers"
do = "pass_by"
people = ["ann", "ben"]
lane = [[0.0, -3.0], [0.0, 3.0]]
"""


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace('["ann", "ben"]', '["ann", "zed"]'), "events[0].people: world 'hall' has no person 'zed'"),
    (lambda s: s.replace('["ann", "ben"]', '[]'), "events[0].people: expected a non-empty list of person names"),
    (lambda s: s.replace('["ann", "ben"]', '["ann", "ann"]'), "events[0].people: names must be unique"),
    (lambda s: s.replace("[[0.0, -3.0], [0.0, 3.0]]", "[[0.0, -3.0]]"), "events[0].lane: expected the walkway's two ends"),
    (lambda s: s.replace("[[0.0, -3.0], [0.0, 3.0]]", "[[0.0, 0.0], [0.1, 0.0]]"), "events[0].lane: the walkway's ends must be"),
    (lambda s: s + "speed_mps = 5.0\n", "events[0].speed_mps: must be <= 3.0"),
    (lambda s: s + "interval_s = { uniform = [0.0, 2.0] }\n", "events[0].interval_s: must be >= 0.1"),
    (lambda s: s + "passes = -1\n", "events[0].passes: must be >= 0"),
    (lambda s: s + "pace = 1\n", "events[0].pace: unknown field"),
])
def test_malformed_pass_by_is_refused_in_one_line(tmp_path, edit, message):
    path = tmp_path / "bad.toml"
    path.write_text(edit(BASE))
    with pytest.raises(SimulationFileError) as err:
        load_scenario(path)
    assert str(err.value).startswith(f"bad.toml: {message}") and "\n" not in str(err.value)


def test_pass_by_with_a_pass_count_finishes(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(BASE + "passes = 2\ninterval_s = 1.0\nspeed_mps = 3.0\n")
    sim = SimulatedHSR(None, load_scenario(path), CFG, seed=3, sensing="ideal")
    while not _done(sim, "walkers"):
        sim.step_physics()
        assert sim.time < 10.0
    assert sum("passes by" in msg for _, msg in sim.events_log) == 2
