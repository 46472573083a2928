"""Compiled step of the context POMDP, g(s, a, phi) of :meth:`tracker.context_pomdp.ContextPOMDP.step`.

The planner calls the step for every node and rollout step on a few dozen to a few hundred rows,
where numpy's fixed cost per call (about forty calls a step) outweighs the arithmetic; this is the
same computation row by row. It is the numpy code's arithmetic operation for operation (lookups,
comparisons, one division per residual, ``hypot`` and ``rint``), so it gives the same states,
rewards and observations bit for bit; the one transcendental term, the depth coefficient of the
robot-target distance, comes from a table the model computes with numpy over the grid's cell
offsets.

State rows: (context, robot x, robot y, target x, target y, scenario, in view), as int64.
"""

from __future__ import annotations

import numba
import numpy as np

from .types import Action, Context

VISIBLE = int(Context.VISIBLE)
IN_VIEW = 4
"""The fifth view-context: Visible and in the current view (``tracker.context_pomdp``)."""
TRACK, SEARCH, ACTIVE_MOVE = int(Action.TRACK), int(Action.SEARCH), int(Action.ACTIVE_MOVE)
BELOW_ONE = float(np.nextafter(1.0, 0.0))
"""The largest double below 1: uniform numbers live in [0, BELOW_ONE]."""


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _unit(u: float) -> float:
    """u clipped to [0, BELOW_ONE]."""
    return min(max(u, 0.0), BELOW_ONE)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _view_context(c: int, seen: int) -> int:
    """The view-context of a state (``tracker.context_pomdp.view_contexts``): its context, or
    IN_VIEW for Visible in the current view."""
    return IN_VIEW if (c == VISIBLE and seen == 1) else c


@numba.njit(cache=True, nogil=True, error_model="numpy")
def step(states, random_numbers, actions, cum_transition, track_cells, person_cells, q_star, lim, feature_table, xi,
         psi, reward_visible, info_gain, step_discount, step_length, next_states, rewards, observations) -> int:
    """One step of every row.

    Args:
        states: (B, 7) int64 rows; random_numbers: (B,) uniforms in [0, 1); actions: (B,) int64.
        cum_transition: (K, 3, 5, 4) cumulative T_k(s, a, c'), s the view-context.
        track_cells: Track's approach distance in cells; person_cells: (P, 2) int64; q_star: (2,)
            int64 cell of q*, or shape (0,) for none; lim: (2,) the grid's last cell.
        feature_table: (4, 4) p(theta_i = 1 | c) as [feature i, context c]; xi: (nx, ny) the depth
            coefficient at each cell offset (|dx|, |dy|) between robot and target (the cells of
            the grid; an offset beyond it reads the table's edge).
        psi, reward_visible, info_gain, step_discount, step_length: the reward model.
        next_states, rewards, observations: (B, 7), (B,), (B,) outputs.

    Returns:
        -1, or the first row whose context, scenario or action is out of range (the outputs are
        then incomplete).
    """
    for b in range(states.shape[0]):
        c, rx, ry, tx, ty, k, seen = states[b, 0], states[b, 1], states[b, 2], states[b, 3], states[b, 4], states[b, 5], states[b, 6]
        a = actions[b]
        if not (0 <= c < 4 and 0 <= k < cum_transition.shape[0] and 0 <= a < 3):
            return b
        now = _view_context(c, seen)
        # next context: a categorical draw from T_k(now, a, .); the residual of the uniform inside
        # the drawn category is itself uniform and independent of it, so the same number drives the
        # four feature draws below (the trick of the reference DESPOT models)
        u = random_numbers[b]
        row = cum_transition[k, a, now]
        n = row.shape[0]
        c2 = 0
        for j in range(n):
            c2 += u >= row[j]
        c2 = min(c2, n - 1)
        hi = row[c2]
        lo = row[c2 - 1] if c2 > 0 else 0.0
        width = hi - lo
        u = _unit((u - lo) / width if width > 0 else 0.0)
        # the robot's cell after the action
        sx, sy = float(rx), float(ry)
        nx, ny = sx, sy
        if a == TRACK:  # approach the target to within track_cells
            dx, dy = sx - float(tx), sy - float(ty)
            dist = np.hypot(dx, dy)
            scale = track_cells / max(dist, 1e-9) if dist > track_cells else 1.0
            nx, ny = np.rint(float(tx) + dx * scale), np.rint(float(ty) + dy * scale)
        elif a == SEARCH and person_cells.shape[0]:  # to the nearest known person
            best, arg = np.inf, 0
            for p in range(person_cells.shape[0]):
                d = np.hypot(sx - person_cells[p, 0], sy - person_cells[p, 1])
                if d < best:
                    best, arg = d, p
            nx, ny = float(person_cells[arg, 0]), float(person_cells[arg, 1])
        elif a == ACTIVE_MOVE and q_star.shape[0]:  # to q*
            nx, ny = float(q_star[0]), float(q_star[1])
        mx = int(min(max(nx, 0.0), float(lim[0])))
        my = int(min(max(ny, 0.0), float(lim[1])))
        next_states[b, :] = states[b, :]
        next_states[b, 0] = c2
        next_states[b, 1] = mx
        next_states[b, 2] = my
        next_states[b, 6] = 1 if c2 == VISIBLE else 0
        # Theta ~ p(Theta | s'): four features from the residual of the same uniform
        obs = 0
        for i in range(4):
            p_i = feature_table[i, c2]
            if i == 0 and c2 == VISIBLE:
                p_i = p_i * xi[min(abs(mx - tx), xi.shape[0] - 1), min(abs(my - ty), xi.shape[1] - 1)]
            bit = u < p_i
            obs |= (1 if bit else 0) << i
            u = _unit(u / p_i if bit else (u - p_i) / (1.0 - p_i))
        observations[b] = obs
        kept = a == TRACK and now == IN_VIEW and c2 == VISIBLE
        rewards[b] = step_discount[a] * (psi * info_gain[a] + (reward_visible * step_length[a] if kept else 0.0))
    return -1


@numba.njit(cache=True, nogil=True)
def default_policy(states, groups, num_groups, r_kas, out) -> int:
    """out[g] = argmax_a of the sum over group g's rows of E r(s, a) (``r_kas`` (K, 3, 5)), the rows
    summed in order as ``np.bincount`` does; ties go to the first action. Returns -1, or the first
    row whose context, scenario or group is out of range."""
    sums = np.zeros((num_groups, 3))
    for b in range(states.shape[0]):
        c = states[b, 0]
        if not (0 <= c < 4 and 0 <= states[b, 5] < r_kas.shape[0] and 0 <= groups[b] < num_groups):
            return b
        now = _view_context(c, states[b, 6])
        g = groups[b]
        for a in range(3):
            sums[g, a] += r_kas[states[b, 5], a, now]
    for g in range(num_groups):
        best = 0
        for a in range(1, 3):
            if sums[g, a] > sums[g, best]:
                best = a
        out[g] = best
    return -1
