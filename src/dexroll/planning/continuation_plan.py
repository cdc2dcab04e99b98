"""Dense sampling of a continuation solution into a plan file, with its checks.

Every segment is cut into sub-segments that turn the object by at most
``options.max_step_deg``; the flows are re-integrated on that grid (3 Gauss nodes per
sub-segment: an independent, much finer quadrature than the solver's), giving per row the chart
state, the pose ``R = C(psi) F(u, v)^T``, ``p = c - R f(u, v)``, the grasp width ``q1`` and the
joints ``(q2, q3)`` as the integral of ``q1 (Oy, -Ox)``; time is the object's rotation angle at
1 rad/s. The final row is checked against the goal and every row against the workspace.
"""

from __future__ import annotations

import math

import numpy as np

from dexroll.errors import ConvergenceError
from dexroll.evaluation.reorientation import path_length_m, position_error_mm, rotation_error_deg
from dexroll.kinematics.hand import finger_contact_frame
from dexroll.planning.general_flows import endpoint, fast_chart, pieces_for, rotation_rate
from dexroll.planning.plan import Plan

__all__ = ["sample_plan"]

GOAL_ROT_DEG = 1e-2  # the dense plan's own final error must be below these
GOAL_POS_MM = 1e-2


def _widths(body, sym: bool, frame: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``q1 = h(n) + h(-n)`` at lower contacts with outward normals ``frame[..., 2]``."""
    n = frame[:, :, 2]
    h = np.einsum("ij,ij->i", n, points)
    if sym:
        return 2.0 * h
    return h + body.support_function(-n)


def _sample_leg(body, sym: bool, leg, max_step_deg: float):
    """Rows of one leg: ``t, q23, states (m, 5), R, p, q1, f_lower`` (t and q23 from 0)."""
    chart = fast_chart(body, leg.P)
    delta = np.asarray(leg.delta, float)
    delta = delta[np.linalg.norm(delta, axis=1) > 1e-12]
    if delta.shape[0] == 0:  # nothing to do: two identical rows
        return _rows(body, sym, chart, np.array([0.0, 1e-3]), np.zeros((2, 2)),
                     np.tile(np.asarray(leg.s0, float), (2, 1)))
    # rotation per segment -> number of rows
    fl = endpoint(chart, leg.s0, delta, pieces_for(delta, 0.5), 3, jacobian=False)
    q = fl.nodes_psi.shape[1]
    om = rotation_rate(fl.forms, fl.nodes_psi.reshape(-1), np.repeat(delta, q, axis=0))
    ang = np.linalg.norm(om, axis=1).reshape(-1, q) @ fl.weights
    nk = np.maximum(1, np.ceil(ang / math.radians(max_step_deg) * 1.2)).astype(int)
    for _ in range(4):  # refine segments whose rotation rate varies along them
        sub = np.repeat(delta / nk[:, None], nk, axis=0)
        # the dense flow: one piece of 3 nodes per sub-segment
        fd = endpoint(chart, leg.s0, sub, 1, 3, jacobian=False)
        qn = fd.nodes_psi.shape[1]
        om = rotation_rate(fd.forms, fd.nodes_psi.reshape(-1), np.repeat(sub, qn, axis=0))
        dang = np.linalg.norm(om, axis=1).reshape(-1, qn) @ fd.weights
        worst = np.maximum.reduceat(dang, np.concatenate([[0], np.cumsum(nk)[:-1]]))
        ratio = worst / math.radians(0.95 * max_step_deg)
        if np.all(ratio <= 1.0):
            break
        nk = np.where(ratio > 1.0, np.ceil(nk * ratio * 1.05), nk).astype(int)
    pts_n = chart.evaluate(fd.nodes_uv.reshape(-1, 2))
    q1_n = _widths(body, sym, fd.forms.frame, pts_n)
    qd = q1_n[:, None] * np.stack([om[:, 1], -om[:, 0]], -1)
    dq = np.einsum("kqc,q->kc", qd.reshape(-1, qn, 2), fd.weights)
    states = np.vstack([np.asarray(leg.s0, float)[None], fd.seg_end])
    t = np.concatenate([[0.0], np.cumsum(dang)])
    q23 = np.vstack([np.zeros((1, 2)), np.cumsum(dq, 0)])
    return _rows(body, sym, chart, t, q23, states)


def _rows(body, sym, chart, t, q23, states):
    """Poses, widths and lower contact points in O at the rows' chart states."""
    uv = states[:, :2]
    frame = chart.frame(uv)
    f = chart.evaluate(uv)
    R = finger_contact_frame(states[:, 2]) @ np.swapaxes(frame, 1, 2)
    c = np.column_stack([states[:, 3:5], np.zeros(len(states))])
    p = c - np.einsum("nij,nj->ni", R, f)
    return t, q23, states, R, p, _widths(body, sym, frame, f), f


def sample_plan(sol, check_workspace: bool = True) -> Plan:
    """The plan of a :class:`~dexroll.planning.continuation.GeneralSolution` (all its legs).

    Raises
    ------
    ConvergenceError
        The dense plan misses the goal, or leaves the workspace.
    """
    from dexroll.planning.continuation import is_centrally_symmetric

    body, opts = sol.body, sol.options
    sym = is_centrally_symmetric(body)
    parts = []
    t_off, q_off = 0.0, np.zeros(2)
    for i, leg in enumerate(sol.legs):
        t, q23, states, R, p, q1, f = _sample_leg(body, sym, leg, opts.max_step_deg)
        sl = slice(0 if i == 0 else 1, None)  # a leg starts where the previous one ended
        parts.append((t[sl] + t_off, q23[sl] + q_off, states[sl], R[sl], p[sl], q1[sl], f[sl]))
        t_off, q_off = t_off + t[-1], q_off + q23[-1]
    t, q23, states, R, p, q1, f = (np.concatenate(a) for a in zip(*parts))
    plan = Plan.from_rotations(t, np.column_stack([q1, q23]), states[:, 3:5], p, R)
    goal = sol.goal
    rot = rotation_error_deg(R[-1], goal.R_goal)
    pos = position_error_mm(states[-1, 3:5], goal.contact_xy)
    if not (rot < GOAL_ROT_DEG and pos < GOAL_POS_MM):
        raise ConvergenceError(
            f"dense plan misses the goal by {rot:.3g} deg, {pos:.3g} mm", math.radians(rot))
    if check_workspace:
        _check_workspace(body, sym, opts, states, R, p, q23, f)
    plan.info.update(dict(
        converged=True, rotation_error_deg=rot, position_error_mm=pos,
        path_length_m=path_length_m(states[:, 3:5]),
        max_rotation_step_deg=plan.max_rotation_step_deg(), rows=len(t),
    ))
    return plan


def _check_workspace(body, sym, opts, states, R, p, q23, f_lower):
    h = np.asarray(opts.finger_half_size, float)
    lower = states[:, 3:5]
    if np.any(np.abs(lower) > h + 1e-12):
        raise ConvergenceError("the lower contact leaves the lower finger", 0.0)
    n = np.einsum("nij,nj->ni", np.swapaxes(R, 1, 2), np.tile([0.0, 0.0, 1.0], (len(R), 1)))
    upO = -f_lower if sym else body.support_point(n)
    up = p + np.einsum("nij,nj->ni", R, upO)
    on_finger = up[:, :2] - q23
    if np.any(np.abs(on_finger) > h + 1e-12):
        raise ConvergenceError("the upper contact leaves the upper finger", 0.0)
    lo2, hi2 = opts.q2_limits
    lo3, hi3 = opts.q3_limits
    if (np.any(q23[:, 0] < lo2) or np.any(q23[:, 0] > hi2) or np.any(q23[:, 1] < lo3)
            or np.any(q23[:, 1] > hi3)):
        raise ConvergenceError("the plan exceeds the joint ranges of q2, q3", 0.0)
