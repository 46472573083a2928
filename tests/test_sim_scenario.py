"""Scenarios, events, ground truth, reproducibility and file validation of the simulator."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from hsr_bridge.sim import SimParams, SimulatedHSR, SimulationFileError, load_scenario, load_world, visibility
from tracker.config import TrackerConfig
from tracker.kinematics import look_at_angles
from tracker.robot import Robot
from tracker.types import Command

CFG = TrackerConfig()


def follow_truth(sim: SimulatedHSR) -> None:
    """A scripted (non-planning) robot: the head looks at the true target."""
    pan, tilt = look_at_angles(sim.robot.q, sim.state.target_center, CFG.head)
    sim.command(Command(pan=float(pan), tilt=float(tilt)))


def run_until(sim: SimulatedHSR, predicate, limit_s: float, *, follow: bool = True):
    while sim.time < limit_s:
        if follow:
            follow_truth(sim)
        sim.observe()
        if predicate(sim):
            return True
    return False


def test_simulator_implements_the_robot_protocol_and_world_map():
    sim = SimulatedHSR(None, "occlusion", CFG, seed=0)
    assert isinstance(sim, Robot)
    frame = sim.observe()
    assert frame.depth.shape == (CFG.camera.height, CFG.camera.width) and frame.depth.dtype == np.float32
    assert frame.t == pytest.approx(1.0 / CFG.camera.perception_rate)
    wm = sim.world.world_map()
    assert wm.bounds == (-4.0, 4.0, -3.0, 3.0)
    assert len(wm.obstacles) == len(sim.world.statics)
    (binbox,) = [o for o in wm.obstacles if o.name == "bin"]
    assert binbox.size == pytest.approx((0.4, 0.4, 0.6))  # a cylinder as its bounding box
    assert sim.ground_truth().target_status == "visible"


def test_same_seed_gives_identical_frames_and_another_seed_does_not():
    def run(seed):
        sim = SimulatedHSR(None, "mixed", CFG, seed=seed, render_rgb=True)
        out = []
        for _ in range(30):
            follow_truth(sim)
            out.append(sim.observe())
        return out, sim

    a, sa = run(11)
    b, sb = run(11)
    c, _ = run(12)
    for fa, fb in zip(a, b):
        assert np.array_equal(fa.depth, fb.depth, equal_nan=True)
        assert np.array_equal(fa.rgb, fb.rgb)
        assert fa.detections == fb.detections
        assert fa.q == fb.q
    assert sa.events_log == sb.events_log
    assert any(fa.detections != fc.detections for fa, fc in zip(a, c))
    # reset(seed) reproduces the run too
    sa.reset(11)
    again = [sa.observe() for _ in range(3)]
    sim = SimulatedHSR(None, "mixed", CFG, seed=11, render_rgb=True)
    first = [sim.observe() for _ in range(3)]
    assert all(x.detections == y.detections and np.array_equal(x.depth, y.depth, equal_nan=True) for x, y in zip(again, first))


CARRY_AWAY = """
name = "carry_away"
world = "lab"
duration_s = 90.0
[start]
people_jitter_m = 0.3
[[events]]
name = "take"
when = { tracking_for_s = { uniform = [4.0, 6.0] }, max_wait_s = 20.0 }
do = "carry_away"
person = "alice"
distance_m = { uniform = [2.0, 4.0] }
away_from_view = true
speed_mps = { uniform = [0.7, 1.0] }
pickup_s = 1.0
putdown_s = 1.0
"""


def test_a_person_picking_up_the_target_moves_it(tmp_path):
    path = tmp_path / "carry_away.toml"
    path.write_text(CARRY_AWAY)
    sim = SimulatedHSR(None, load_scenario(path), CFG, seed=3)
    start = sim.state.target_center.copy()
    assert run_until(sim, lambda s: s.carrier is not None, 30.0)
    gt = sim.ground_truth()
    assert gt.target_status == "carried" and gt.carried_by == 0
    pick_xy = gt.people_positions[0, :2].copy()
    carried_z = []
    assert run_until(sim, lambda s: (carried_z.append(s.state.target_center[2]) or s.carrier is None), 40.0)
    assert np.allclose(carried_z[:-1], 0.95)  # held at hand height while carried
    end = sim.ground_truth()
    person = end.people_positions[0, :2]
    # 2-4 m from where it was picked up, put down beside the person, on a surface
    assert 2.0 - 1e-6 <= np.hypot(*(person - pick_xy)) <= 4.0 + 1e-6
    assert np.hypot(*(end.target_position[:2] - person)) < 0.5
    assert np.hypot(*(end.target_position[:2] - start[:2])) > 1.0
    h = sim.world.support_height(end.target_position[:2], sim.state)
    assert end.target_position[2] == pytest.approx(h + sim.world.target.height / 2)
    assert any("picked up" in m for _, m in sim.events_log) and any("put the target down" in m for _, m in sim.events_log)
    # the person then stands still
    for _ in range(20):
        sim.observe()
    assert np.array_equal(sim.ground_truth().people_positions, end.people_positions)


def test_occlusion_hides_the_target_and_a_sideways_move_reveals_it():
    sim = SimulatedHSR(None, "occlusion", CFG, seed=4)
    assert run_until(sim, lambda s: any("done" in m for _, m in s.events_log), 30.0)
    for _ in range(3):
        follow_truth(sim)
        sim.observe()
    gt = sim.ground_truth()
    assert gt.target_status == "occluded" and not gt.target_visible
    assert not sim.last_frame.detections_of("target") or all(
        np.linalg.norm(np.array(d.point) - gt.target_position) > 0.3 for d in sim.last_frame.detections_of("target"))
    target = gt.target_position
    q = sim.robot.q.copy()
    los = target[:2] - q[:2]
    side = np.array([-los[1], los[0]]) / np.linalg.norm(los)
    revealed = []
    for sign in (1.0, -1.0):
        for shift in (1.0, 1.5, 2.0):
            qq = q.copy()
            qq[:2] += sign * shift * side
            if sim.world.blocked_by_tall(qq[:2], 0.3):
                continue
            qq[3:5] = look_at_angles(qq, target, CFG.head)
            r = sim.render_result(qq)
            if visibility(r, sim.world.target_id).is_visible(sim.truth_visibility):
                revealed.append((sign, shift))
                break
    assert revealed, "no base position 1-2 m sideways sees the target again"
    # and the target did not move
    assert np.allclose(target, sim.world.initial_state().target_center, atol=0.1 * math.sqrt(2) + 1e-9)


def test_out_of_fov_whisks_the_target_around_the_robot():
    sim = SimulatedHSR(None, "out_of_fov", CFG, seed=5)
    robot = sim.robot.q[:2].copy()
    before = sim.state.target_center.copy()
    assert run_until(sim, lambda s: any("done" in m for _, m in s.events_log), 30.0, follow=False)
    after = sim.state.target_center
    b0 = math.atan2(before[1] - robot[1], before[0] - robot[0])
    b1 = math.atan2(after[1] - robot[1], after[0] - robot[0])
    sweep = abs(math.degrees(math.remainder(b1 - b0, 2 * math.pi)))
    assert 100.0 - 1e-6 <= sweep <= 160.0 + 1e-6  # the file's angle_deg range
    d0, d1 = np.hypot(*(before[:2] - robot)), np.hypot(*(after[:2] - robot))
    assert abs(d1 - d0) <= 0.2 + 1e-6
    # the head never moved: the target is now out of the field of view
    for _ in range(2):
        sim.observe()
    assert sim.ground_truth().target_status == "out_of_fov"
    fired = [t for t, m in sim.events_log if "fires" in m][0]
    done = [t for t, m in sim.events_log if "done" in m][0]
    # at most the file's 4 m/s along the arc, and faster than the head can follow (1 rad/s)
    assert d0 * math.radians(sweep) / (done - fired) <= 4.0 + 1e-6
    assert math.radians(sweep) / (done - fired) > CFG.limits.head_velocity


def test_tracking_trigger_waits_for_the_target_to_be_seen():
    sim = SimulatedHSR(None, "occlusion", CFG, seed=6)
    # look away: the target is never truly visible, so only max_wait_s (20 s) fires the event
    sim.command(Command(pan=1.7, tilt=0.0))
    while not any("fires" in m for _, m in sim.events_log):
        sim.command(Command(pan=1.7))
        sim.observe()
    assert sim.events_log[0][0] == pytest.approx(20.0, abs=0.15)
    # while looking at it, it fires after the drawn 4-6 s of tracking
    sim = SimulatedHSR(None, "occlusion", CFG, seed=6)
    run_until(sim, lambda s: any("fires" in m for _, m in s.events_log), 30.0)
    assert 4.0 <= sim.events_log[0][0] <= 6.0 + 0.15


def test_mixed_generates_a_sequence_of_different_disturbances(tmp_path):
    from tracker.assets import asset_path

    text = asset_path("scenarios", "mixed.toml").read_text()
    text = text.replace("tracking_for_s = { uniform = [4.0, 10.0] }", "tracking_for_s = 1.0").replace("max_wait_s = 60.0", "max_wait_s = 8.0")
    scen = load_scenario(write(tmp_path, "quick_mixed.toml", text))
    small = CFG.replace(camera__width=80, camera__height=60)
    sim = SimulatedHSR(None, scen, small, seed=7, params=SimParams(scan_beams=0))
    run_until(sim, lambda s: False, 100.0)
    kinds = [m.split(": ")[1].split(" ")[0] for _, m in sim.events_log if m.startswith("mixed disturbance") and "done" not in m]
    assert len(kinds) >= 5
    assert len(set(kinds)) >= 2
    assert set(kinds) <= {"occlusion", "disappearance", "out_of_fov"}
    # one after another: each disturbance finishes before the next starts
    marks = [("done" in m) for _, m in sim.events_log if m.startswith("mixed disturbance")]
    assert marks[: 2 * (len(marks) // 2)] == [False, True] * (len(marks) // 2)


def test_hide_and_show_and_a_scenario_in_the_wrong_world(tmp_path):
    text = """
name = "hide"
world = "lab"
duration_s = 10.0
[[events]]
name = "hide"
when = { at_s = 1.0 }
do = "hide_target"
[[events]]
name = "show"
when = { after = "hide", delay_s = 1.0 }
do = "show_target"
"""
    sim = SimulatedHSR(None, load_scenario(write(tmp_path, "hide.toml", text)), CFG, seed=0)
    status = {}
    while sim.time < 3.0:
        sim.observe()
        status[round(sim.time, 1)] = sim.ground_truth().target_status
    assert status[0.5] == "visible" and status[1.5] == "hidden" and status[2.5] == "visible"
    assert sim.frames == 30 and sim.done is False
    with pytest.raises(SimulationFileError, match=r"occlusion.toml: events\[0\].box: world 'kitchen' has no movable box 'crate'"):
        SimulatedHSR("kitchen", "occlusion", CFG, seed=0)


def test_realtime_pacing_speed_and_pause():
    sim = SimulatedHSR(None, "occlusion", CFG, seed=0, realtime=True)
    sim.speed = 5.0
    t0 = time.monotonic()
    for _ in range(5):
        sim.observe()
    wall = time.monotonic() - t0
    assert wall >= 0.5 / 5.0 - 0.02  # 0.5 simulated seconds at 5x
    sim.paused = True
    t = sim.time
    assert sim.observe() is None and sim.time == t
    sim.paused = False
    sim.speed = float("inf")
    t0 = time.monotonic()
    for _ in range(5):
        sim.observe()
    assert time.monotonic() - t0 < 0.5
    with pytest.raises(ValueError):
        sim.speed = 0.0


# ---------------------------------------------------------------------------------------------
# malformed files

GOOD_WORLD = """
name = "w"
bounds = [-2.0, 2.0, -2.0, 2.0]
[robot]
start = [0.0, 0.0, 0.0, 0.0, 0.0]
[target]
position = [1.0, 0.0, 0.125]
[[static]]
name = "table"
shape = "box"
center = [1.0, 1.0, 0.35]
size = [0.5, 0.5, 0.7]
[[people]]
name = "p"
position = [-1.0, 1.0]
"""


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_world_file_loads(tmp_path):
    w = load_world(write(tmp_path, "w.toml", GOOD_WORLD))
    assert w.name == "w" and len(w.statics) == 5 and w.people[0].name == "p"


@pytest.mark.parametrize("edit, field", [
    (lambda s: s.replace('size = [0.5, 0.5, 0.7]', 'size = [0.5, -0.5, 0.7]'), "static[0].size"),
    (lambda s: s.replace('size = [0.5, 0.5, 0.7]', 'size = [0.5, 0.5]'), "static[0].size"),
    (lambda s: s.replace('shape = "box"', 'shape = "cone"'), "static[0].shape"),
    (lambda s: s.replace('name = "table"', 'name = "table"\ncolour = [1, 2, 3]'), "static[0].colour"),
    (lambda s: s.replace('[target]\nposition = [1.0, 0.0, 0.125]\n', ''), "target"),
    (lambda s: s.replace('position = [-1.0, 1.0]', 'position = [-1.0, "a"]'), "people[0].position"),
    (lambda s: s.replace('bounds = [-2.0, 2.0, -2.0, 2.0]', 'bounds = [2.0, -2.0, -2.0, 2.0]'), "bounds"),
    (lambda s: s.replace('start = [0.0, 0.0, 0.0, 0.0, 0.0]', 'start = [9.0, 0.0, 0.0, 0.0, 0.0]'), "robot.start"),
    (lambda s: s + "\n[[people]]\nname = \"table\"\nposition = [0.0, 1.0]\n", "people[1].name"),
    (lambda s: s.replace('name = "w"', 'name = "w'), "not valid TOML"),
])
def test_malformed_world_is_rejected_naming_file_and_field(tmp_path, edit, field):
    p = write(tmp_path, "broken_world.toml", edit(GOOD_WORLD))
    with pytest.raises(SimulationFileError) as err:
        load_world(p)
    msg = str(err.value)
    assert msg.startswith("broken_world.toml: ")
    assert field in msg


def test_missing_world_file_is_named(tmp_path):
    with pytest.raises(SimulationFileError, match="nope.toml: no such file"):
        load_world(tmp_path / "nope.toml")


GOOD_SCENARIO = """
name = "s"
world = "lab"
duration_s = 30.0
[[events]]
name = "occlude"
when = { tracking_for_s = { uniform = [1.0, 2.0] } }
do = "slide_box"
box = "crate"
gap_m = 0.35
"""


def test_good_scenario_file_loads(tmp_path):
    s = load_scenario(write(tmp_path, "s.toml", GOOD_SCENARIO))
    assert s.world == "lab" and s.events[0].action.kind == "slide_box"
    assert s.events[0].when.tracking_for_s.values == (1.0, 2.0)


@pytest.mark.parametrize("edit, field", [
    (lambda s: s.replace('box = "crate"', 'box = "sofa"'), "events[0].box"),
    (lambda s: s.replace('do = "slide_box"', 'do = "teleport"'), "events[0].do"),
    (lambda s: s.replace('{ uniform = [1.0, 2.0] }', '{ uniform = [2.0, 1.0] }'), "events[0].when.tracking_for_s.uniform"),
    (lambda s: s.replace('when = {', 'when = { after = "ghost",'), "events[0].when.after"),
    (lambda s: s.replace('gap_m = 0.35', 'gap_m = "near"'), "events[0].gap_m"),
    (lambda s: s.replace('world = "lab"', 'world = "atlantis"'), "world"),
    (lambda s: s.replace('duration_s = 30.0', 'duration_s = -1.0'), "duration_s"),
    (lambda s: s.replace('duration_s = 30.0\n', ''), "duration_s"),
    (lambda s: s + 'speed = 3\n', "events[0].speed"),
])
def test_malformed_scenario_is_rejected_naming_file_and_field(tmp_path, edit, field):
    p = write(tmp_path, "broken_scenario.toml", edit(GOOD_SCENARIO))
    with pytest.raises(SimulationFileError) as err:
        load_scenario(p)
    msg = str(err.value)
    assert msg.startswith("broken_scenario.toml: ")
    assert field in msg


def test_shipped_worlds_and_scenarios_load():
    for name in ("lab", "kitchen", "open_space"):
        w = load_world(name)
        # the target stands on something (a table or the floor) in each world
        assert w.target.position[2] == pytest.approx(w.support_height(w.target.position[:2]) + w.target.height / 2)
        # and the robot starts looking at it, seeing it whole
        sim = SimulatedHSR(w, None, CFG, seed=0)
        gt = sim.ground_truth()
        assert gt.target_status == "visible" and gt.target_visible_fraction > 0.9, name
    for name in ("occlusion", "disappearance", "out_of_fov", "mixed", "people_open_space"):
        s = load_scenario(name)
        assert s.events or s.mixed is not None


def test_the_camera_keeps_the_boxes_of_the_last_frame_only_while_people_walk():
    # passersby: people cross the view every few seconds, so moving primitives are new objects each
    # frame; the camera's box cache must hold no more than one frame's primitives (a cache of every
    # primitive ever seen grew to thousands of entries and fragmented memory over long runs), and the
    # static world's boxes must still be reused (the same tuple object frame after frame).
    scen = load_scenario("passersby")
    sim = SimulatedHSR(load_world(scen.world), scen, CFG, seed=0)
    sim.observe()
    static = [p for _, p in sim.primitives()][0]
    first = sim.camera._aabbs[static]
    sizes = []
    for _ in range(60):
        sim.command(Command())
        sim.observe()
        sizes.append(len(sim.camera._aabbs))
        assert len(sim.camera._aabbs) <= len(sim.primitives())
    assert sim.camera._aabbs[static] is first
    assert max(sizes) == min(sizes)  # no growth over 6 s with people about
