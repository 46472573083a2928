"""The planner decides from the belief and the geometry, where the context label alone would not.

Each case is a hand-built belief in which the right action differs from both the fixed
context-to-action table (``TablePolicy``) and DESPOT's own default policy (the one-step argmax of
expected reward). The right action is computed in the test, independently of the planner: which
views see the belief (with the sensor model directly) and the one-step semi-MDP lookahead
Q(a) = gamma_a p_a V_track, the value of a re-location that is then kept in view.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tracker.action_models import build_action_models, crossing_time
from tracker.config import TrackerConfig
from tracker.context_pomdp import NO_VIEW_NOTE, ContextPlanner, PlanningInput
from tracker.decision import _TABLE
from tracker.kinematics import camera_poses, look_at_angles
from tracker.people import person_occluders
from tracker.sensor import visible
from tracker.types import Action, BoxOccluder, CameraIntrinsics, Context, WorldMap

CFG = TrackerConfig().replace(planner__max_trials=100)
K = CFG.camera
INTR = CameraIntrinsics.from_fov(K.width, K.height)
WORLD = WorldMap(bounds=(-6.0, 6.0, -6.0, 6.0))
Q = np.zeros(5)  # the robot at the origin, facing +x, head straight
N = 400


def _cloud(center, spread=0.1, seed=0):
    rng = np.random.default_rng(seed)
    return np.asarray(center, float) + rng.normal(0.0, spread, size=(N, 3)) * [1, 1, 0.2]


def _belief(context: Context) -> np.ndarray:
    b = np.full(4, 0.01)
    b[context] = 0.97
    return b / b.sum()


def _plan(context, parts, q_star, *, people=np.zeros((0, 6)), taker=np.zeros((0, 3)), static=(), info_gain):
    w = np.full(N, 1.0 / N)
    estimate = parts.mean(axis=0)
    models = build_action_models(parts, w, Q, estimate, q_star=q_star, taker=taker, people=people, static_occluders=static,
                                 intrinsics=INTR, config=CFG)
    inp = PlanningInput(context_belief=_belief(context), particles=parts, weights=w, q=Q, q_star=q_star, people=taker,
                        info_gain=np.asarray(info_gain, float), world=WORLD, action_models=models)
    decision = ContextPlanner(CFG, np.random.default_rng(3)).decide(inp)
    return decision, models, inp


def _default_policy_action(inp: PlanningInput, models) -> Action:
    """DESPOT's default policy at the root: the one-step argmax of expected reward over the belief."""
    planner = ContextPlanner(CFG, np.random.default_rng(0))
    starts, index = planner.start_states(inp.validated(), CFG.planner.num_scenarios)
    model = planner.build_model(inp.validated(), index)
    return Action(int(model.default_policy(starts, np.zeros(len(starts), np.int64), 1)[0]))


def _lookahead(p: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Q(a) = gamma_a p_a V_track: re-locate with p_a after tau_a, then keep tracking (independent of the planner code)."""
    pc, t = CFG.planner, np.array(CFG.context.transition_track)
    step = CFG.executor.success_frames / CFG.camera.perception_rate / pc.discount_time_s  # a Track step on a seen target
    g_track, stay = pc.gamma**step, t[0, 0] ** step
    v_track = g_track * pc.reward_visible * step * stay / (1.0 - g_track * stay)
    return pc.gamma ** (durations / pc.discount_time_s) * p * v_track


def _track_view(estimate):
    view = Q.copy()
    view[3:5] = look_at_angles(Q, estimate, CFG.head)
    return camera_poses(view[None], CFG.head)


def test_a_person_crossing_the_line_of_sight_is_waited_for():
    # Occluded, the target 3 m ahead just behind a person walking across at 1.2 m/s: the line of
    # sight clears in 2 r / v = 0.33 s, so waiting (Track) beats a 10 s drive to a side view.
    parts = _cloud([3.0, 0.0, 0.5])
    person = np.array([[1.5, 0.0, 0.8, 0.0, 1.2, 0.0]])
    q_star = np.array([1.5, 1.5, -math.pi / 4, 0.0, -0.2])
    decision, models, inp = _plan(Context.OCCLUDED, parts, q_star, people=person, info_gain=(0.2, 0.2, 3.0))
    # independently: the person hides the belief from Track's view now, and is gone within Track's look
    pose = _track_view(parts.mean(axis=0))
    box = person_occluders(person[:, :3], CFG.agent)
    assert visible(parts, pose, INTR, CFG.sensor, box).mean() < 0.05
    assert visible(parts, pose, INTR, CFG.sensor, ()).mean() > 0.95
    assert crossing_time(pose[0, :2, 3], person, CFG.agent.person_radius, CFG.agent.moving_person_speed)[0] == pytest.approx(
        2 * 0.2 / 1.2, rel=0.05)
    assert models.relocate[Action.TRACK] > 0.95 and models.relocate[Action.ACTIVE_MOVE] > 0.95
    q = _lookahead(models.relocate, models.duration)
    assert Action(int(np.argmax(q))) == Action.TRACK
    assert decision.action == Action.TRACK
    assert _TABLE[Context.OCCLUDED] == Action.ACTIVE_MOVE != decision.action
    assert _default_policy_action(inp, models) != decision.action


def test_the_same_person_standing_still_is_driven_around():
    # The choice follows the occluder's expected dwell: a person who stays is furniture.
    parts = _cloud([3.0, 0.0, 0.5])
    person = np.array([[1.5, 0.0, 0.8, 0.0, 0.0, 0.0]])
    q_star = np.array([1.5, 1.5, -math.pi / 4, 0.0, -0.2])
    decision, models, _ = _plan(Context.OCCLUDED, parts, q_star, people=person, info_gain=(0.2, 0.2, 3.0))
    assert models.relocate[Action.TRACK] < 0.05
    assert decision.action == Action.ACTIVE_MOVE
    q = _lookahead(models.relocate, models.duration)
    assert Action(int(np.argmax(q))) == Action.ACTIVE_MOVE


def test_a_short_move_past_a_static_occluder_beats_waiting_and_searching():
    # Just lost, the belief still says Visible (table: Track), but the mass sits behind a box that
    # a 1.5 m side step sees past; from here neither Track nor Search's scan sees past the box.
    parts = _cloud([3.0, 0.0, 0.5])
    box = (BoxOccluder(center=(1.5, 0.0, 0.6), size=(0.3, 1.0, 1.2)),)
    q_star = np.array([1.5, 1.5, -math.pi / 4, 0.0, -0.2])
    decision, models, inp = _plan(Context.VISIBLE, parts, q_star, static=box, info_gain=(0.1, 2.0, 0.5))
    side = q_star.copy()
    assert visible(parts, camera_poses(side[None], CFG.head), INTR, CFG.sensor, box).mean() > 0.95
    assert visible(parts, _track_view(parts.mean(axis=0)), INTR, CFG.sensor, box).mean() < 0.05
    assert models.relocate[Action.SEARCH] < 0.05
    assert decision.action == Action.ACTIVE_MOVE
    assert _TABLE[Context.VISIBLE] == Action.TRACK != decision.action
    assert _default_policy_action(inp, models) != decision.action


def test_mass_along_a_persons_path_is_searched_by_following_them():
    # Occluded (table: ActiveMove), but the mass lies by the person walking off behind a wall that
    # hides it from here and from q*; Search approaches the person and looks at what they carry.
    person = np.array([3.0, 3.0, 0.8])
    parts = _cloud([3.0, 3.0, 0.75], spread=0.15)
    wall = (BoxOccluder(center=(1.2, 1.2, 1.0), size=(1.0, 1.0, 2.0)),)  # hides the person's surroundings from here
    q_star = np.array([0.3, 0.3, math.pi / 4, 0.0, -0.2])  # a step along the same line of sight
    decision, models, inp = _plan(Context.OCCLUDED, parts, q_star, taker=person[None], static=wall, info_gain=(0.1, 0.1, 2.0))
    assert models.relocate[Action.TRACK] < 0.05 and models.relocate[Action.ACTIVE_MOVE] < 0.05
    assert models.relocate[Action.SEARCH] > 0.9
    assert models.carried_sight == 1.0
    assert decision.action == Action.SEARCH
    assert _TABLE[Context.OCCLUDED] == Action.ACTIVE_MOVE != decision.action
    assert _default_policy_action(inp, models) != decision.action


def test_with_no_view_on_the_belief_the_planner_says_so_and_searches():
    parts = _cloud([3.0, 0.0, 0.5])
    box = (BoxOccluder(center=(1.5, 0.0, 1.0), size=(0.3, 6.0, 2.0)),)  # a wall across the room
    q_star = np.array([1.0, 0.0, 0.0, 0.0, 0.0])  # still on this side of it
    decision, models, _ = _plan(Context.OCCLUDED, parts, q_star, static=box, info_gain=(0.0, 0.0, 0.0))
    assert not models.sees_anything()
    assert decision.action == Action.SEARCH and decision.note == NO_VIEW_NOTE and decision.trials == 0
