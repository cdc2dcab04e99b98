"""The workspace of the continuation planner: its test and its constrained descent.

Both contacts must stay on their fingers and the joints ``q2, q3`` in their ranges. A converged
leg that leaves the workspace is moved along the solution set of its endpoint equations by
:func:`shorten` (a constrained Gauss-Newton descent), which is also the ``short`` objective.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dexroll.kinematics.contact_state import XY
from dexroll.planning.continuation.flows import Rule, endpoint
from dexroll.planning.continuation.problem import (
    BOX_MARGIN,
    DEFAULT_RULE,
    STOP_MARGIN,
    TOL,
    Leg,
    near_pole,
    newton,
    scaled_residual,
    scaled_residual_jacobian,
)
from dexroll.planning.goals import PlanOptions

__all__ = ["FEASIBLE_MARGIN", "SHORT_MARGIN", "ShortenResult", "leg_in_box", "shorten"]

# The penalty's workspace shrink, a fraction of the workspace's half size. The penalty leaves
# the path a little outside its box. The feasible descent stops inside STOP_MARGIN, so its
# penalty must shrink more. For the short objective 0.2 cost one of 40 random goals a 12-leg
# plan 8x the baseline's path where 0.1 gives one leg (0.05: more seeds tried); a leg that the
# short descent leaves outside the workspace gets the feasible descent from there
# (the planner's ``_finish_leg``).
FEASIBLE_MARGIN = 0.2
SHORT_MARGIN = 0.1


@dataclass(frozen=True)
class ShortenResult:
    """The end of the workspace descent (:func:`shorten`).

    Attributes
    ----------
    delta : (N, 2) float
        The descended path, re-converged onto the endpoint equations (the input where that
        failed).
    iterations : int
        Flow evaluations and Newton iterations spent.
    """

    delta: np.ndarray
    iterations: int

    def to_dict(self) -> dict:
        return {"delta": np.asarray(self.delta).tolist(), "iterations": self.iterations}


def _limits(options: PlanOptions, margin: float):
    """Shrunk bounds ``(lo, hi)`` (each (4,)) of (x, y) and (q2, q3)."""
    h = np.asarray(options.finger_half_size, float)
    qlo = np.array([options.q2_limits[0], options.q3_limits[0]], float)
    qhi = np.array([options.q2_limits[1], options.q3_limits[1]], float)
    lo = np.concatenate([-h * (1 - margin), qlo + margin * (qhi - qlo) / 2])
    hi = np.concatenate([h * (1 - margin), qhi - margin * (qhi - qlo) / 2])
    return lo, hi


def leg_in_box(chart, leg: Leg, options: PlanOptions, q0=0j,
                margin: float = BOX_MARGIN) -> bool:
    """Lower contact and joints inside the workspace shrunk by ``margin``, at every quarter
    segment (the dense plan checks every row exactly)."""
    quarters = np.repeat(np.asarray(leg.delta, float) / 4, 4, axis=0)
    fl = endpoint(chart, leg.s0, quarters, 1, 3, jacobian=False, joints=True)
    return _inside(_workspace_points(fl, q0), *_limits(options, margin))


def _workspace_points(flow, q0) -> np.ndarray:
    """``(x, y, q2, q3)`` at every segment end of a flow with joints, ``(N, 4)``."""
    q = flow.seg_q + q0
    return np.column_stack([flow.seg_end[:, XY], q.real, q.imag])


def _inside(pts: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all(pts >= lo) and np.all(pts <= hi))


def shorten(surface, s0, sg, delta, L: float, options: PlanOptions, iterations: int = 16,
            margin: float | None = None, q0=0j, until_inside: bool = False,
            rule: Rule = DEFAULT_RULE) -> ShortenResult:
    """Constrained Gauss-Newton on the input energy plus a workspace penalty.

    The cost is ``e sum |delta_k|^2`` plus ``sum_k ((p_k - hi)_+^2 + (lo - p_k)_+^2) / m^2`` over
    the lower contact ``(x, y)`` and the joints ``(q2, q3)`` at every segment end, with the
    workspace shrunk by ``margin`` (``m`` its size; default ``FEASIBLE_MARGIN`` with
    ``until_inside``, else ``SHORT_MARGIN``), subject to the endpoint equations. Every
    iteration is one evaluation of the flows with their sensitivities and one KKT solve,

        [[Jc^T Jc + mu I, J^T], [J, 0]] [dx, lam] = [-Jc^T c, -r],

    with ``c`` the cost's residual vector, ``Jc`` its Jacobian, ``r`` and ``J`` those of the
    endpoint map: a Gauss-Newton step on the cost that also returns onto the solution set.
    ``mu`` (Levenberg-Marquardt) shrinks after a success and grows after a failure. With
    ``until_inside`` (the ``feasible`` objective, where the energy only regularizes: ``e`` =
    0.05) it stops as soon as every segment end is inside the workspace shrunk by
    ``STOP_MARGIN`` (between the penalty's ``margin`` and the test's ``BOX_MARGIN``); otherwise
    (``short``, ``e`` = 1) when the cost stops decreasing. A final :func:`newton` re-converges
    (the input is returned unchanged if that fails).

    Returns
    -------
    ShortenResult
    """
    if margin is None:
        margin = FEASIBLE_MARGIN if until_inside else SHORT_MARGIN
    lo, hi = _limits(options, margin)
    lo_stop, hi_stop = _limits(options, STOP_MARGIN)
    sw = 1.0 / np.maximum(margin * (hi - lo), 1e-6)  # square root of the penalty weight
    ew = math.sqrt(0.05 if until_inside else 1.0)  # square root of the energy weight

    def cost(xx):
        if near_pole(s0, xx):
            return None
        fl = rule.flow(surface, s0, xx, joints=True)
        pts = _workspace_points(fl, q0)
        over = np.maximum(pts - hi, 0.0) - np.maximum(lo - pts, 0.0)
        inside = _inside(pts, lo_stop, hi_stop)
        dpts = np.stack([fl.seg_jac_z.real, fl.seg_jac_z.imag, fl.seg_jac_q.real,
                         fl.seg_jac_q.imag], 1)  # (N, 4, 2N)
        c = np.concatenate([ew * xx, (sw * over).reshape(-1)])
        Jc = np.vstack([ew * np.eye(xx.size),
                        ((sw * (over != 0))[..., None] * dpts).reshape(-1, xx.size)])
        return c, Jc, scaled_residual_jacobian(fl.jac, L), scaled_residual(fl.end, sg, L), inside

    x = np.array(delta, float).reshape(-1)
    ev = cost(x)
    if ev is None:
        return ShortenResult(np.asarray(delta, float).reshape(-1, 2), 1)
    c, Jc, J, r, inside = ev
    f = float(c @ c)
    n = x.size
    mu = 1e-3
    evals = 1
    for _ in range(iterations):
        if until_inside and inside:
            break
        H = Jc.T @ Jc
        kkt = np.zeros((n + 5, n + 5))
        kkt[n:, :n] = J
        kkt[:n, n:] = J.T
        rhs = np.concatenate([-Jc.T @ c, -r])
        accepted = False
        while mu < 1e6:
            kkt[:n, :n] = H + mu * np.trace(H) / n * np.eye(n)
            dx = np.linalg.solve(kkt, rhs)[:n]
            big = float(np.max(np.abs(dx)))
            if big > 0.5:
                dx *= 0.5 / big
            ev = cost(x + dx)
            evals += 1
            if ev is not None:
                f_new = float(ev[0] @ ev[0])
                if f_new < f and float(ev[3] @ ev[3]) <= max(4 * float(r @ r), 2.5e-3):
                    accepted = True
                    break
            mu *= 4
        if not accepted:
            break
        x = x + dx
        c, Jc, J, r, inside = ev
        mu = max(mu / 4, 1e-6)
        done = f - f_new < 1e-6 * f
        f = f_new
        if done and not until_inside:
            break
    nr = newton(surface, s0, sg, x, L, TOL, 10, rule)
    if nr.residual > TOL:  # could not get back onto the solution set: keep the input
        return ShortenResult(np.asarray(delta, float).reshape(-1, 2), evals + nr.iterations)
    return ShortenResult(nr.delta, evals + nr.iterations)
