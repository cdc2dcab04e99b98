"""Corrective replanning: when the hand's own estimate says the goal was missed, plan again.

After a plan is executed, the estimator (re-run on everything sensed, exploration and
execution) tells where the object is now, with a model refined by the new touches. If that
estimate misses the goal by more than the tolerance, a corrective plan is solved on the
refined model from the estimated current pose and the tactile-measured contact to the same
goal (in the estimator's frame) and executed. Such a plan cannot start at q2 = q3 = 0 (the
hand is wherever the last plan left it): it is planned with the joint range shifted by the
current joints and then shifted back (``plan.q[:, 1:] += q_now``); the upper contact's place
on the upper finger, which the planner checks against the unshifted joints, is checked here
against the shifted ones.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dexroll.errors import ConvergenceError
from dexroll.explore.planning import ModelPlan, plan_on_model
from dexroll.explore.report import SelfAssessment
from dexroll.kinematics.hand import contact_points

ROTATION_TOL_DEG = 0.5  # self-assessed errors above these trigger a correction
POSITION_TOL_MM = 0.3


def needs_correction(assessment: SelfAssessment) -> bool:
    """True if the self-assessed rotation or position error exceeds the tolerances."""
    return (assessment.rotation_error_deg > ROTATION_TOL_DEG
            or assessment.position_error_mm > POSITION_TOL_MM)


def corrective_plan(est, stream, goal, hand, q_now, options_base, hold: int = 10) -> ModelPlan:
    """A plan from the estimated current state to ``goal``, starting at the joints ``q_now``.

    Parameters
    ----------
    est : Estimate
        On everything sensed so far (its last pose is "now").
    stream : TactileStream
        The same samples (the lower contact now: mean of the last ``hold`` valid ones).
    goal : Goal
        In the estimator's frame.
    hand : Hand
    q_now : (2,) float
        Current (q2, q3), m.
    options_base : PlanOptions
        The first plan's options (limits are re-derived here).

    Returns
    -------
    ModelPlan
        As :func:`dexroll.explore.planning.plan_on_model`, the plan's ``q[:, 1:]`` starting
        at ``q_now``.

    Raises
    ------
    ConvergenceError
        No plan, or the shifted plan takes the upper contact off the upper finger.
    """

    q_now = np.asarray(q_now, float).reshape(2)
    last = np.flatnonzero(stream.valid)[-hold:]
    xy = stream.lower[last, :2].mean(axis=0)
    lim = hand.limits
    options = dataclasses.replace(
        options_base, R_start=est.R[-1], start_xy=(float(xy[0]), float(xy[1])),
        q2_limits=(float(lim[1, 0] - q_now[0]), float(lim[1, 1] - q_now[0])),
        q3_limits=(float(lim[2, 0] - q_now[1]), float(lim[2, 1] - q_now[1])))
    got = plan_on_model(est.model, goal, options, seed="proxy")
    plan = got.plan
    plan.q = plan.q.copy()  # the plan's joints from q_now (it was solved from q2 = q3 = 0)
    plan.q[:, 1:] += q_now
    _, up = contact_points(est.model, plan.R, plan.p)
    half = np.asarray(hand.finger_half_size, float)
    if np.any(np.abs(up[:, :2] - plan.q[:, 1:]) > half):
        raise ConvergenceError("corrective plan takes the upper contact off the upper finger",
                               0.0)
    return got
