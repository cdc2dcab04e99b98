"""Continuation planner for any smooth strictly convex object between the two flat fingers.

The input is ``N`` piecewise-constant chart velocities ``w`` (Prop. 1's triangular form,
:mod:`.general_flows`): the unknowns are the chart displacements ``delta_k`` (``2 N`` numbers)
and the endpoint map ``delta -> (u, v, psi, x, y)(end)`` must hit the goal (5 equations).
Pipeline of :func:`solve_general`:

1. **Seed**: the exact sphere planner's solution for the best-fitting sphere (mean semi-axis),
   in a chart with the start and goal contacts on its equator (``dexroll.planning.sphere``;
   when that planner is unavailable or fails, a holonomy template solved here on the sphere).
2. **Homotopy** in the shape: ``f_lambda = (1 - lambda) f_sphere + lambda f_body`` in the same
   chart coordinates (:class:`~.general_flows.BlendSurface`), lambda from 0 to 1. Each step is
   a secant predictor and a minimum-norm Gauss-Newton / Levenberg-Marquardt corrector with the
   analytic sensitivities of the endpoint map; the step size doubles after a success, halves
   after a failure (the first try is the full step), and the start and goal chart states are
   re-solved on the blended surface at every lambda.
3. **Verification**: the solution is re-evaluated with a finer quadrature and the dense plan is
   checked against the goal and the workspace (lower contact on the lower finger, upper contact
   on the upper finger, joint ranges); a failure tries the next seed. Nothing that misses the
   goal is returned: :class:`~dexroll.errors.ConvergenceError` carries the best residual.

:func:`replan_general` is the warm start of the exploration loop: the homotopy runs from the
previous model (and previous start/goal) to the new one, seeded by the previous solution.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from dexroll.errors import ConvergenceError, UsageError
from dexroll.geometry.body import ConvexBody
from dexroll.geometry.charts import direction_inverse
from dexroll.geometry.quadrics import Ellipsoid, Sphere
from dexroll.geometry.rotations import exp_so3, log_so3
from dexroll.geometry.superquadric import Superquadric
from dexroll.planning.general_flows import (
    BlendSurface,
    Rule,
    contact_uv,
    endpoint,
    fast_chart,
    psi_from_orientation,
    warm_up,
)
from dexroll.planning.goals import Goal, PlanOptions

__all__ = ["GeneralSolution", "plan_general", "replan_general", "solve_general"]

TOL = 1e-10  # final residual Newton aims at (rad; contact error / length scale)
ACCEPT_TOL = 1e-8  # final residual accepted when Newton stagnates (FD Jacobian noise)
V_MAX = 1.3  # largest |latitude| a chart path may reach (regularity cos v >= 0.27)
STEP_TOL = 1e-6  # intermediate continuation steps
# quadrature rules of the solver, cheapest first: the first whose error on a leg's seed path is
# below POLISH_TOL / 4 (against REFERENCE_RULE) is used for that leg and its warm starts
RULES = (Rule(0.7, 6), Rule(0.7, 8), Rule(0.7, 12), Rule(0.7, 16), Rule(0.35, 16))
DEFAULT_RULE = RULES[3]  # where no rule was chosen
REFERENCE_RULE = Rule(0.35, 20)  # also the polish's check, and its last rule to re-converge
TIME_BUDGET_S = 6.0  # no new seed (or leg) is started after this much planning time
POLISH_TOL = 1e-6  # quadrature error (fine rule) above which the solution is re-converged
BOX_MARGIN = 0.02  # quarter-segment workspace test before the dense plan's exact one
STOP_MARGIN = 0.15  # shorten stops when the segment ends are inside the workspace shrunk so


@dataclass(frozen=True)
class Boundary:
    """Start and goal of a problem: orientations in B and lower contact points on the finger."""

    R_start: np.ndarray
    xy_start: np.ndarray
    R_goal: np.ndarray
    xy_goal: np.ndarray

    def blend(self, other: Boundary, lam: float) -> Boundary:
        """Geodesic interpolation towards ``other`` (``lam`` = 0: self, 1: other)."""
        if lam >= 1.0:
            return other
        if lam <= 0.0:
            return self

        def rot(a, b):
            return exp_so3(lam * log_so3(b @ a.T)) @ a

        return Boundary(rot(self.R_start, other.R_start),
                        (1 - lam) * self.xy_start + lam * other.xy_start,
                        rot(self.R_goal, other.R_goal),
                        (1 - lam) * self.xy_goal + lam * other.xy_goal)


@dataclass
class Leg:
    """One leg of a plan: chart displacements from a start pose to a (via-)goal.

    Attributes
    ----------
    P : (3, 3) float
        Pole rotation of the leg's chart (``body.make_chart(P)``).
    delta : (N, 2) float
        Chart displacement of every segment.
    s0 : (5,) float
        Start state ``(u, v, psi, x, y)`` in that chart.
    bnd : Boundary
        The leg's start and goal poses.
    uv : (2, 2) float
        Start and goal contact coordinates in the chart.
    rule : Rule
        Quadrature of the leg's endpoint equations (its warm starts keep it).
    quadrature_error : float
        Its endpoint error against ``REFERENCE_RULE`` when last measured (an unchecked warm
        start doubles it).
    """

    P: np.ndarray
    delta: np.ndarray
    s0: np.ndarray
    bnd: Boundary
    uv: np.ndarray
    rule: Rule = DEFAULT_RULE
    quadrature_error: float = math.inf


@dataclass
class GeneralSolution:
    """A plan for a body as a sequence of legs, each solving its endpoint equations exactly.

    Attributes
    ----------
    body : ConvexBody
    goal : Goal
    options : PlanOptions
    legs : list of Leg
    info : dict
        ``converged``, ``continuation_steps``, ``newton_iterations``, ``solve_time_ms``,
        ``seed``, ``legs``, ...
    plan : Plan or None
        The checked dense plan (set by the solvers).
    """

    body: ConvexBody
    goal: Goal
    options: PlanOptions
    legs: list
    info: dict = field(default_factory=dict)
    plan: object = None

    def to_plan(self, check_workspace: bool = True):
        """The dense :class:`~dexroll.planning.plan.Plan` (see :mod:`.continuation_plan`)."""
        from dexroll.planning.continuation_plan import sample_plan

        return sample_plan(self, check_workspace=check_workspace)


# ---------------------------------------------------------------- problem pieces
def length_scale(body: ConvexBody) -> float:
    """Radius of the best-fitting sphere: the mean semi-axis, or the mean radial distance."""
    axes = getattr(body, "axes", None)
    if axes is not None:
        return float(np.mean(axes))
    from dexroll.geometry.body import _fibonacci_directions

    return float(np.mean(np.linalg.norm(body.radial_point(_fibonacci_directions(64)), axis=1)))


def _normal(R: np.ndarray) -> np.ndarray:
    """Outward normal of the lower contact in O: ``R^T (-e_z)``."""
    return -np.asarray(R, float)[2]


def _chart_for(n_start: np.ndarray, n_goal: np.ndarray) -> np.ndarray:
    """Pole rotation with both directions on the chart's equator, the start at longitude 0."""
    a = n_start / np.linalg.norm(n_start)
    k = np.cross(a, n_goal)
    if np.linalg.norm(k) < 1e-9:
        k = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
    k /= np.linalg.norm(k)
    return np.stack([a, np.cross(k, a), k], -1)


def _boundary_states(surface, bnd: Boundary, uv_guess: np.ndarray):
    """Chart states of the start and the goal on a surface.

    Returns
    -------
    s0 : (5,) float
    sg : (5,) float
    uv : (2, 2) float
        Start and goal chart coordinates (the next guess).
    """
    nrm = np.stack([_normal(bnd.R_start), _normal(bnd.R_goal)])
    uv, F = contact_uv(surface, nrm, uv_guess)
    psi = psi_from_orientation(np.stack([bnd.R_start, bnd.R_goal]), F.frame)
    s0 = np.array([uv[0, 0], uv[0, 1], psi[0], *bnd.xy_start])
    sg = np.array([uv[1, 0], uv[1, 1], psi[1], *bnd.xy_goal])
    return s0, sg, uv


def _residual(end: np.ndarray, sg: np.ndarray, L: float) -> np.ndarray:
    return np.array([math.remainder(end[0] - sg[0], 2 * math.pi), end[1] - sg[1],
                     math.remainder(end[2] - sg[2], 2 * math.pi),
                     (end[3] - sg[3]) / L, (end[4] - sg[4]) / L])


def newton(surface, s0, sg, delta, L: float, tol: float, max_iter: int,
           rule: Rule = DEFAULT_RULE, max_step: float = 0.5):
    """Minimum-norm Levenberg-Marquardt on the chart displacements (quadrature ``rule``).

    Where the observed quadratic convergence (``|r_new| ~ K |r|^2``) predicts that a step
    lands below ``tol``, the step is evaluated without the sensitivities (a third of the
    cost); they are computed only if it does not.

    Returns
    -------
    delta : (N, 2) float
    residual : float
    iterations : int
    """
    x = np.array(delta, float).reshape(-1)
    scale = np.array([1, 1, 1, 1 / L, 1 / L])

    def ev(xx, jacobian=True):
        lat = s0[1] + np.cumsum(xx[1::2])
        if np.max(np.abs(lat), initial=abs(s0[1])) > V_MAX:  # too close to a chart pole
            return np.full(5, np.inf), None
        fl = endpoint(surface, s0, xx.reshape(-1, 2), rule.pieces(xx), rule.order,
                      jacobian=jacobian)
        return _residual(fl.end, sg, L), fl.jac * scale[:, None] if jacobian else None

    r, J = ev(x)
    f = float(r @ r)
    if not np.isfinite(f):
        return x.reshape(-1, 2), math.inf, 0
    lam = 1e-6
    it = 0
    K = math.inf  # observed |r_new| / |r|^2
    while f > tol * tol and it < max_iter:
        it += 1
        A = J @ J.T
        mu = np.trace(A) / 5
        accepted = False
        for _ in range(16):
            y = np.linalg.solve(A + lam * mu * np.eye(5), -r)
            step = J.T @ y
            nrm = float(np.max(np.abs(step)))
            if nrm > max_step:
                step *= max_step / nrm
            x_new = x + step
            last = K * f < 0.25 * tol  # predicted |r_new| < tol / 4
            r_new, J_new = ev(x_new, jacobian=not last)
            f_new = float(r_new @ r_new)
            if last and f_new <= tol * tol:
                return x_new.reshape(-1, 2), math.sqrt(f_new), it
            if last and np.isfinite(f_new) and f_new < f:
                J_new = ev(x_new)[1]
            if np.isfinite(f_new) and f_new < f:
                K = math.sqrt(f_new) / f
                x, r, J, f = x_new, r_new, J_new, f_new
                lam = max(lam / 5, 1e-9)
                accepted = True
                break
            lam *= 4
        if not accepted:
            break
    return x.reshape(-1, 2), math.sqrt(f), it


def continuation(chart0, chart1, bnd0: Boundary, bnd1: Boundary, delta0: np.ndarray,
                 L: float, uv_guess: np.ndarray, max_halvings: int = 7, max_steps: int = 60,
                 solved0: bool = False, rule: Rule = DEFAULT_RULE):
    """Follow the solution from (chart0, bnd0) at lambda = 0 to (chart1, bnd1) at lambda = 1.

    ``solved0``: ``delta0`` already solves lambda = 0 exactly (a warm start), which is then
    not re-converged. ``rule``: the quadrature of every Newton corrector.

    Returns
    -------
    delta : (N, 2) float
    s0 : (5,) float
        Start state at lambda = 1.
    uv : (2, 2) float
        Start and goal chart coordinates at lambda = 1.
    stats : dict
        ``continuation_steps``, ``newton_iterations``, ``residual``, ``converged``.
    """
    lam, dlam = 0.0, 1.0
    hist = [(0.0, np.asarray(delta0, float))]
    uv = uv_guess
    steps = iters = rejected = 0
    res = math.inf
    if not solved0:  # the recharted sphere seed is only close to a solution
        surf = BlendSurface(chart0, chart1, 0.0)
        s0, sg, uv = _boundary_states(surf, bnd0, uv)
        d, res, it = newton(surf, s0, sg, hist[0][1], L, STEP_TOL, 12, rule)
        iters += it
        if res > STEP_TOL:
            return None, None, None, dict(continuation_steps=0, newton_iterations=iters,
                                          residual=res, converged=False)
        hist[0] = (0.0, d)
    while lam < 1.0:
        lt = min(1.0, lam + dlam)
        surf = BlendSurface(chart0, chart1, lt)
        s0, sg, uv_new = _boundary_states(surf, bnd0.blend(bnd1, lt), uv)
        if len(hist) >= 2:  # secant predictor
            (l0, d0), (l1, d1) = hist[-2], hist[-1]
            pred = d1 + (d1 - d0) * (lt - l1) / (l1 - l0)
        else:
            pred = hist[-1][1]
        tol = TOL if lt >= 1.0 else STEP_TOL
        d, res, it = newton(surf, s0, sg, pred, L, tol, 10 if lt >= 1.0 else 6, rule)
        iters += it
        steps += 1
        if res <= (ACCEPT_TOL if lt >= 1.0 else tol):
            lam = lt
            uv = uv_new
            hist.append((lt, d))
            dlam = min(1.0, 2 * dlam)
            rejected = 0
        else:
            rejected += 1
            dlam /= 2
            if rejected > max_halvings or dlam < 1e-4 or steps > max_steps:
                return None, None, None, dict(continuation_steps=steps, newton_iterations=iters,
                                              residual=res, converged=False)
    return hist[-1][1], s0, uv, dict(continuation_steps=steps, newton_iterations=iters,
                                     residual=res, converged=True)


def _limits(options: PlanOptions, margin: float):
    """Shrunk bounds ``(lo, hi)`` (each (4,)) of (x, y) and (q2, q3)."""
    h = np.asarray(options.finger_half_size, float)
    qlo = np.array([options.q2_limits[0], options.q3_limits[0]], float)
    qhi = np.array([options.q2_limits[1], options.q3_limits[1]], float)
    lo = np.concatenate([-h * (1 - margin), qlo + margin * (qhi - qlo) / 2])
    hi = np.concatenate([h * (1 - margin), qhi - margin * (qhi - qlo) / 2])
    return lo, hi


def _leg_in_box(chart, leg: Leg, options: PlanOptions, q0=0j,
                margin: float = BOX_MARGIN) -> bool:
    """Lower contact and joints inside the workspace shrunk by ``margin``, at every quarter
    segment (the dense plan checks every row exactly)."""
    quarters = np.repeat(np.asarray(leg.delta, float) / 4, 4, axis=0)
    fl = endpoint(chart, leg.s0, quarters, 1, 3, jacobian=False, joints=True)
    q = fl.seg_q + q0
    pts = np.column_stack([fl.seg_end[:, 3:5], q.real, q.imag])
    lo, hi = _limits(options, margin)
    return bool(np.all(pts >= lo) and np.all(pts <= hi))


def shorten(surface, s0, sg, delta, L: float, options: PlanOptions, iterations: int = 16,
            margin: float = 0.2, q0=0j, until_inside: bool = False, rule: Rule = DEFAULT_RULE):
    """Constrained Gauss-Newton on the input energy plus a workspace penalty.

    The cost is ``e sum |delta_k|^2`` plus ``sum_k ((p_k - hi)_+^2 + (lo - p_k)_+^2) / m^2`` over
    the lower contact ``(x, y)`` and the joints ``(q2, q3)`` at every segment end, with the
    workspace shrunk by ``margin`` (``m`` its size), subject to the endpoint equations. Every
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
    delta : (N, 2) float
    iterations : int
        Evaluations and Newton iterations spent.
    """
    scale = np.array([1, 1, 1, 1 / L, 1 / L])
    lo, hi = _limits(options, margin)
    lo_stop, hi_stop = _limits(options, STOP_MARGIN)
    sw = 1.0 / np.maximum(margin * (hi - lo), 1e-6)  # square root of the penalty weight
    ew = math.sqrt(0.05 if until_inside else 1.0)  # square root of the energy weight

    def cost(xx):
        lat = s0[1] + np.cumsum(xx[1::2])
        if np.max(np.abs(lat), initial=abs(s0[1])) > V_MAX:
            return None
        fl = endpoint(surface, s0, xx.reshape(-1, 2), rule.pieces(xx), rule.order, joints=True)
        q = fl.seg_q + q0
        pts = np.column_stack([fl.seg_end[:, 3:5], q.real, q.imag])  # (N, 4)
        over = np.maximum(pts - hi, 0.0) - np.maximum(lo - pts, 0.0)
        inside = bool(np.all(pts >= lo_stop) and np.all(pts <= hi_stop))
        dpts = np.stack([fl.seg_jac_z.real, fl.seg_jac_z.imag, fl.seg_jac_q.real,
                         fl.seg_jac_q.imag], 1)  # (N, 4, 2N)
        c = np.concatenate([ew * xx, (sw * over).reshape(-1)])
        Jc = np.vstack([ew * np.eye(xx.size),
                        ((sw * (over != 0))[..., None] * dpts).reshape(-1, xx.size)])
        return c, Jc, fl.jac * scale[:, None], _residual(fl.end, sg, L), inside

    x = np.array(delta, float).reshape(-1)
    ev = cost(x)
    if ev is None:
        return np.asarray(delta, float).reshape(-1, 2), 1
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
    d, res, it = newton(surface, s0, sg, x, L, TOL, 10, rule)
    if res > TOL:  # could not get back onto the solution set: keep the input
        return np.asarray(delta, float).reshape(-1, 2), evals + it
    return d, evals + it


# ---------------------------------------------------------------- seeds
def _pole_away_from(dirs: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """A pole rotation whose poles are as far as possible from all directions ``(n, 3)``."""
    from dexroll.geometry.body import _fibonacci_directions

    cand = _fibonacci_directions(800)
    a = cand[int(np.argmin(np.max(np.abs(cand @ dirs.T), axis=1)))]
    x = toward - a * (a @ toward)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(a, x), a], -1)


def rechart_sphere_path(Q: np.ndarray, uv0: np.ndarray, delta: np.ndarray,
                        max_len: float = 0.5, samples: int = 24):
    """Re-express a chart path of the sphere in a chart whose poles it stays far from.

    The sphere planner's straight segments (in its chart ``Q``) may run over that chart's
    poles; here the path is mapped to the chart ``P`` whose poles are farthest from it, each
    segment replaced by chords of length <= ``max_len`` (the continuation's first corrector
    removes the chords' small error).

    Returns
    -------
    P : (3, 3) float
    delta : (M, 2) float
        Chart displacements in ``P``.
    """
    from dexroll.geometry.charts import direction_inverse, direction_jet

    pts = [np.asarray(uv0, float)[None]]
    cuts = [np.asarray(uv0, float)[None]]
    a = np.asarray(uv0, float)
    for d in np.asarray(delta, float):
        L = float(np.linalg.norm(d))
        if L < 1e-12:
            continue
        k = max(1, math.ceil(L / max_len))
        pts.append(a + np.linspace(0, 1, samples)[1:, None] * d)
        cuts.append(a + (np.arange(1, k + 1) / k)[:, None] * d)
        a = a + d
    dirs = direction_jet(np.concatenate(pts), Q)[0]
    P = _pole_away_from(dirs, dirs[0])
    cut_dirs = direction_jet(np.concatenate(cuts), Q)[0]
    uv = direction_inverse(cut_dirs, P)
    uv[:, 0] = np.unwrap(uv[:, 0])
    return P, np.diff(uv, axis=0)


def merged_sphere_path(paths, chords: int = 24, samples: int = 16):
    """One chart path through several sphere legs, cut into equal chords.

    Parameters
    ----------
    paths : list of (Q (3, 3), delta (N, 2))
        Each leg's chart and displacements, starting at (0, 0) of its chart where the
        previous leg ended.

    Returns
    -------
    P : (3, 3) float
    delta : (chords, 2) float
    """
    from dexroll.geometry.charts import direction_inverse, direction_jet

    dirs = []
    for Q, delta in paths:
        a = np.zeros(2)
        for d in np.asarray(delta, float):
            if np.linalg.norm(d) < 1e-12:
                continue
            dirs.append(direction_jet(a + np.linspace(0, 1, samples)[1:, None] * d, Q)[0])
            a = a + d
    dirs = np.concatenate([direction_jet(np.zeros((1, 2)), paths[0][0])[0], *dirs])
    P = _pole_away_from(dirs, dirs[0])
    uv = direction_inverse(dirs, P)
    uv[:, 0] = np.unwrap(uv[:, 0])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(uv, axis=0), axis=1))])
    s = np.linspace(0, arc[-1], chords + 1)
    cut = np.stack([np.interp(s, arc, uv[:, 0]), np.interp(s, arc, uv[:, 1])], -1)
    return P, np.diff(cut, axis=0)


def compact_sphere_seeds(radius: float, goal: Goal, options: PlanOptions, keep: int = 2):
    """Single-leg sphere solutions of the goal, compact contact paths first (lazily).

    The sphere planner's holonomy templates (which come most compact first), each solved by
    its Levenberg-Marquardt without the workspace test; solutions whose contact path goes
    farther than 1.5 finger half sizes from the start are skipped (hopeless for the workspace
    descent). A generator: the next seed is solved only when the previous one failed.

    Yields
    ------
    (Q (3, 3), delta (N, 2))
    """
    try:
        from dexroll.planning.sphere import levenberg_marquardt, sphere_problem, template_guesses
        from dexroll.planning.sphere_flows import segment_ends
    except ImportError:
        return
    opts = replace(options, variant="durations", objective="feasible")
    prob = sphere_problem(radius, goal, opts)
    room = 1.5 * float(np.min(options.finger_half_size)) / radius
    found = 0
    for tier in (0, 1):
        for g in template_guesses(prob, int(options.segments), tier=tier):
            x, res, _ = levenberg_marquardt(prob, g)
            if res > 1e-9:
                continue
            if max(abs(Z - prob.s0[3]) for Z in segment_ends(prob.s0, x)) > room:
                continue
            yield np.asarray(prob.Q, float), _as_delta(x)
            found += 1
            if found >= keep:
                return


def _sphere_legs(radius: float, goal: Goal, options: PlanOptions):
    """Seeds from the exact sphere planner: per leg its boundary, chart and displacements.

    Yields lists of ``(Boundary, P, delta)``: compact single-leg solutions; the planner's
    workspace-checked legs (merged into one path, then as they are); then the goal split into
    two and three via-goals (:func:`~.sphere_plan.via_goals`), a compact solution per leg, for
    rotations too large for one leg of rolling on the fingers.
    """
    try:
        from dexroll.planning.sphere_plan import solve_sphere, via_goals
    except ImportError:
        return
    opts = replace(options, variant="durations", objective="feasible")
    R0 = np.asarray(options.R_start, float)
    xy0 = np.asarray(options.start_xy, float)
    whole = Boundary(R0, xy0, goal.R_goal, goal.contact_xy)
    for Q, delta in compact_sphere_seeds(radius, goal, options):
        P, d = rechart_sphere_path(Q, np.zeros(2), delta)
        yield [(whole, P, d)]
    for check in (True,):
        try:
            sol = solve_sphere(radius, goal, opts, check_workspace=check)
        except (ConvergenceError, UsageError):
            continue
        if len(sol.legs) > 1:  # first all legs as one path, to be shortened as a whole
            P, d = merged_sphere_path([(np.asarray(leg.problem.Q, float),
                                        _as_delta(leg.durations)) for leg in sol.legs])
            yield [(Boundary(R0, xy0, goal.R_goal, goal.contact_xy), P, d)]
        vias = via_goals(R0, xy0, goal, len(sol.legs), radius)
        legs = []
        Rc, xyc = R0, xy0
        for leg, g in zip(sol.legs, vias):
            P, d = rechart_sphere_path(np.asarray(leg.problem.Q, float), np.zeros(2),
                                       _as_delta(leg.durations))
            legs.append((Boundary(Rc, xyc, g.R_goal, g.contact_xy), P, d))
            Rc, xyc = g.R_goal, g.contact_xy
        yield legs
    for k in (2, 3):
        legs = []
        Rc, xyc = R0, xy0
        for g in via_goals(R0, xy0, goal, k, radius):
            first = next(iter(compact_sphere_seeds(
                radius, g, replace(options, R_start=Rc, start_xy=tuple(xyc)), keep=1)), None)
            if first is None:
                break
            P, d = rechart_sphere_path(*first[:1], np.zeros(2), first[1])
            legs.append((Boundary(Rc, xyc, g.R_goal, g.contact_xy), P, d))
            Rc, xyc = g.R_goal, np.asarray(g.contact_xy, float)
        else:
            yield legs


def _as_delta(durations) -> np.ndarray:
    """Alternating g1 (u), g2 (v) durations as chart displacements ``(N, 2)``."""
    t = np.asarray(durations, float)
    delta = np.zeros((t.size, 2))
    delta[0::2, 0] = t[0::2]
    delta[1::2, 1] = t[1::2]
    return delta


# ---------------------------------------------------------------- the planner
def _check_body(body):
    if not isinstance(body, ConvexBody):
        raise UsageError(f"cannot plan for {type(body).__name__}: not a convex body")


def _solve_leg(body, bnd: Boundary, P, delta, L, options, chart0=None,
               previous: Leg | None = None, q0=0j):
    """Continue one leg from the sphere (or ``chart0``) to the body; shorten if needed.

    ``previous``: the leg that ``delta`` solves on ``chart0`` (a warm start), whose
    contact coordinates, quadrature rule and measured quadrature error are reused.

    Returns
    -------
    leg : Leg or None
    stats : dict
    """
    chart0 = chart0 if chart0 is not None else Sphere(L).make_chart(P)
    chart1 = fast_chart(body, P)
    if previous is not None:
        uv_guess, rule = previous.uv, previous.rule
    else:
        uv_guess = direction_inverse(np.stack([_normal(bnd.R_start), _normal(bnd.R_goal)]), P)
        rule = choose_rule(chart1, _boundary_states(chart1, bnd, uv_guess)[0], delta, L)
    d, s0, uv, st = continuation(chart0, chart1, bnd, bnd, delta, L, uv_guess,
                                 solved0=previous is not None, rule=rule)
    if d is None:
        return None, st
    leg = Leg(P, d, s0, bnd, uv, rule)
    if previous is not None:  # the rule was measured on a body close to this one
        leg.quadrature_error = 2.0 * previous.quadrature_error
    return _finish_leg(chart1, leg, L, options, st, q0)


def choose_rule(surface, s0: np.ndarray, delta: np.ndarray, L: float) -> Rule:
    """The cheapest of ``RULES`` whose endpoint error on the path ``delta`` is below
    ``POLISH_TOL / 4`` (against ``REFERENCE_RULE``); the finest if none is.

    Smooth quadrics take the cheapest rule (one piece of 6 nodes per segment); bodies whose
    curvature changes quickly (a superquadric's rounded edges) take more nodes.
    """
    delta = np.asarray(delta, float).reshape(-1, 2)
    ref = endpoint(surface, s0, delta, REFERENCE_RULE.pieces(delta), REFERENCE_RULE.order,
                   jacobian=False).end
    for rule in RULES:
        end = endpoint(surface, s0, delta, rule.pieces(delta), rule.order, jacobian=False).end
        if float(np.linalg.norm(_residual(end, ref, L))) <= POLISH_TOL / 4:
            return rule
    return RULES[-1]


def _finish_leg(chart1, leg, L, options, st, q0=0j):
    """Shorten a converged leg if asked or needed, then polish it with a finer quadrature.

    The polish measures the endpoint error of the leg's rule against ``REFERENCE_RULE`` and
    re-converges with finer rules where it exceeds ``POLISH_TOL``; a warm start whose
    (doubled) previous error is below ``POLISH_TOL / 10`` is not measured again.
    """
    uv, s0 = leg.uv, leg.s0
    sg = np.array([uv[1, 0], uv[1, 1], 0.0, *leg.bnd.xy_goal])
    sg[2] = psi_from_orientation(leg.bnd.R_goal[None], chart1.forms(uv[1:]).frame)[0]
    if options.objective == "short" or not _leg_in_box(chart1, leg, options, q0):
        short = options.objective == "short"
        leg.delta, it = shorten(chart1, s0, sg, leg.delta, L, options, q0=q0,
                                until_inside=not short, rule=leg.rule)
        st["newton_iterations"] += it
        leg.quadrature_error = math.inf  # a new path: measure it
        if not _leg_in_box(chart1, leg, options, q0, 0.0):  # it does not fit: next seed
            return None, dict(st, residual=math.inf, converged=False,
                              reason="the workspace descent did not bring the path inside")
    # polish: the endpoint with the reference quadrature; where the leg's rule is not accurate
    # enough, re-converged with the next finer rules (the reference one last)
    if leg.quadrature_error <= POLISH_TOL / 10:
        return leg, st
    ref = REFERENCE_RULE
    finer = [r for r in (*RULES, ref) if r.max_len <= leg.rule.max_len and r.order > leg.rule.order]
    for rule in finer:
        end = endpoint(chart1, s0, leg.delta, ref.pieces(leg.delta), ref.order,
                       jacobian=False).end
        leg.quadrature_error = float(np.linalg.norm(_residual(end, sg, L)))
        if leg.quadrature_error <= POLISH_TOL:
            return leg, st
        d, res, it = newton(chart1, s0, sg, leg.delta, L, TOL, 4, rule)
        st["newton_iterations"] += it
        if res > 1e-8:
            return None, dict(st, residual=res, converged=False)
        leg.delta, leg.rule, leg.quadrature_error = d, rule, math.inf
    return leg, st


def _finish(sol: GeneralSolution, t0: float) -> GeneralSolution:
    sol.plan = sol.to_plan()
    sol.info["solve_time_ms"] = (time.perf_counter() - t0) * 1e3
    sol.plan.info.update(sol.info)
    return sol


def _solve_legs(body, seed, L, options, chart0s=None, previous=None, deadline=math.inf):
    """All legs of a seed: ``(legs or None, continuation steps, Newton iterations, residual,
    why it failed)``.

    ``chart0s`` and ``previous``: per leg, the chart and the leg of a warm start.
    """
    legs = []
    steps = iters = 0
    q_off = 0j
    for i, (bnd, P, delta) in enumerate(seed):
        if time.perf_counter() > deadline:
            return None, steps, iters, math.inf, "time budget spent"
        leg, st = _solve_leg(body, bnd, P, delta, L, options,
                             None if chart0s is None else chart0s[i],
                             None if previous is None else previous[i], q0=q_off)
        steps += st["continuation_steps"]
        iters += st["newton_iterations"]
        if leg is None:
            return None, steps, iters, st["residual"], st.get("reason", "continuation failed")
        legs.append(leg)
        if i + 1 < len(seed):  # the joints the next leg starts from
            q_off += endpoint(fast_chart(body, leg.P), leg.s0, leg.delta, 1, 4,
                              jacobian=False, joints=True).seg_q[-1]
    return legs, steps, iters, 0.0, ""


def _perturbed(seed, rng, scale: float = 0.1):
    return [(b, P, d * (1 + scale * rng.standard_normal(d.shape))) for b, P, d in seed]


def _seeds_with_restarts(seeds, rng, perturb_all: bool, restarts: int = 12):
    """The sphere seeds, then restarts: seeded random perturbations of them in turn."""
    pool = []
    for seed in seeds:
        pool.append(seed)
        yield _perturbed(seed, rng) if perturb_all else seed
    for k in range(restarts if pool else 0):
        yield _perturbed(pool[k % len(pool)], rng, 0.1 + 0.05 * k)


def _is_trivial(goal: Goal, options: PlanOptions) -> bool:
    """The goal is the start: no motion is needed."""
    dR = goal.R_goal @ np.asarray(options.R_start, float).T
    ang = math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1) / 2)))
    return ang < 1e-9 and float(np.linalg.norm(goal.contact_xy - np.asarray(
        options.start_xy, float))) < 1e-12


def _standing_still(body, goal: Goal, options: PlanOptions) -> GeneralSolution:
    """The plan of a trivial goal: one segment of zero length (two identical rows)."""
    R0 = np.asarray(options.R_start, float)
    bnd = Boundary(R0, np.asarray(options.start_xy, float), goal.R_goal, goal.contact_xy)
    P = _chart_for(_normal(R0), _normal(R0))
    guess = direction_inverse(np.stack([_normal(R0), _normal(R0)]), P)
    s0, _, uv = _boundary_states(fast_chart(body, P), bnd, guess)
    sol = GeneralSolution(body, goal, options, [Leg(P, np.zeros((1, 2)), s0, bnd, uv)])
    sol.info = dict(converged=True, planner="continuation", seed="none", seeds_tried=0,
                    legs=1, continuation_steps=0, newton_iterations=0, segments=0)
    return sol


def solve_general(body: ConvexBody, goal: Goal, options: PlanOptions | None = None,
                  time_budget_s: float | None = TIME_BUDGET_S) -> GeneralSolution:
    """Plan a reorientation of any smooth strictly convex body (see the module docstring).

    Parameters
    ----------
    body : ConvexBody
    goal : Goal
    options : PlanOptions, optional
    time_budget_s : float or None
        No new seed or leg is started after this much wall time (None: no limit; the
        restarts are bounded anyway). Wall time depends on the machine's load: tests that
        must be reproducible pass None.

    Returns
    -------
    GeneralSolution
        With the checked dense plan in ``solution.plan``.

    Raises
    ------
    ConvergenceError
        No seed continued to a solution within the workspace; carries the best residual.

    Notes
    -----
    ``options.seed = 0`` uses the sphere seeds as they are; another value perturbs them
    (seeded), so that a retry explores other solution branches. When the seeds are spent,
    up to twelve restarts perturb them in turn (within the time budget).
    """
    from dexroll.planning.goals import check_goal

    _check_body(body)
    warm_up(body)  # the one-time compilation is not planning time
    t0 = time.perf_counter()
    options = options or PlanOptions()
    check_goal(goal, options)
    L = length_scale(body)
    if _is_trivial(goal, options):
        return _finish(_standing_still(body, goal, options), t0)
    best = math.inf
    tried = steps = iters = 0
    reason = "the sphere planner gave no seed"
    budget = math.inf if time_budget_s is None else float(time_budget_s)
    rng = np.random.default_rng(options.seed)
    for seed in _seeds_with_restarts(_sphere_legs(L, goal, options), rng, options.seed != 0):
        if time.perf_counter() - t0 > budget:
            reason = f"time budget of {budget:g} s spent"
            break
        tried += 1
        legs, s, i, res, why = _solve_legs(body, seed, L, options, deadline=t0 + budget)
        steps, iters = steps + s, iters + i
        if legs is None:
            best = min(best, res)
            reason = why
            continue
        sol = GeneralSolution(body, goal, options, legs)
        sol.info = dict(converged=True, planner="continuation", seed="sphere",
                        seeds_tried=tried, legs=len(legs), continuation_steps=steps,
                        newton_iterations=iters,
                        segments=int(sum(leg.delta.shape[0] for leg in legs)))
        try:
            return _finish(sol, t0)
        except ConvergenceError as exc:
            reason = str(exc)
    raise ConvergenceError(
        f"continuation planner found no plan after {tried} seeds ({reason}; "
        f"best residual {best:.3g})", best)


def replan_general(previous: GeneralSolution, body: ConvexBody,
                   dense: bool = True) -> GeneralSolution:
    """Warm start: re-converge a previous solution after the model changed.

    Every leg's homotopy runs from the previous body to the new one, seeded by the previous
    chart displacements (same charts, same boundaries). Falls back to :func:`solve_general`.
    With ``dense=False`` only the inputs are re-converged (``solution.plan`` stays ``None``
    until :meth:`GeneralSolution.to_plan` is called, which also runs the checks); the
    exploration loop can re-converge on every model update and sample only what it executes.
    """
    t0 = time.perf_counter()
    _check_body(body)
    L = length_scale(body)
    seed = [(leg.bnd, leg.P, leg.delta) for leg in previous.legs]
    chart0s = [fast_chart(previous.body, leg.P) for leg in previous.legs]
    legs, steps, iters, _, _ = _solve_legs(body, seed, L, previous.options, chart0s,
                                        previous.legs)
    if legs is not None:
        sol = GeneralSolution(body, previous.goal, previous.options, legs)
        sol.info = dict(converged=True, planner="continuation", seed="warm", seeds_tried=1,
                        legs=len(legs), continuation_steps=steps, newton_iterations=iters,
                        segments=int(sum(leg.delta.shape[0] for leg in legs)))
        if not dense:
            sol.info["solve_time_ms"] = (time.perf_counter() - t0) * 1e3
            return sol
        try:
            return _finish(sol, t0)
        except ConvergenceError:
            pass
    return solve_general(body, previous.goal, previous.options)


def plan_general(body: ConvexBody, goal: Goal, options: PlanOptions | None = None):
    """The :class:`~dexroll.planning.plan.Plan` of :func:`solve_general` (``dexroll plan``).

    ``plan.info`` has ``converged``, ``segments``, ``solve_time_ms``, ``continuation_steps``,
    ``newton_iterations``, ``position_error_mm``, ``rotation_error_deg``, ``path_length_m``.
    """
    return solve_general(body, goal, options).plan


def is_centrally_symmetric(body: ConvexBody) -> bool:
    """Bodies with ``support(-n) = -support(n)`` (the upper contact is the antipode)."""
    return isinstance(body, (Ellipsoid, Superquadric))
