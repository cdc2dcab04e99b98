"""Continuation planner for any smooth strictly convex object between the two flat fingers.

The input is ``N`` piecewise-constant chart velocities ``w`` (Prop. 1's triangular form,
:mod:`.flows`): the unknowns are the chart displacements ``delta_k`` (``2 N`` numbers)
and the endpoint map ``delta -> (x, y, u, v, psi)(end)`` must hit the goal (5 equations).
Pipeline of :func:`solve_general`, per leg:

1. **Seed** (:mod:`.seeds`): for the ``short`` objective first three rivals, the locally
   shortest paths (minimum-energy plans inside the workspace) of the best-fitting sphere and
   of spheres 10 % smaller and larger: each is carried through the steps below and the
   shortest checked plan wins. Otherwise, or when no rival succeeds, the first seed that
   succeeds: the exact sphere planner's solution for that sphere, in a chart whose poles the
   path avoids; rotations too large for one leg on the fingers are split into via-goals, one
   leg each; restarts perturb the seeds.
2. **Quadrature**: the cheapest Gauss rule accurate enough on the seed path
   (:func:`~.problem.choose_rule`).
3. **Homotopy** in the shape: ``f_lambda = (1 - lambda) f_sphere + lambda f_body`` in the same
   chart coordinates (:class:`~.flows.BlendSurface`), lambda from 0 to 1. Each step is
   a secant predictor and a minimum-norm Levenberg-Marquardt corrector with the exact
   sensitivities of the discretized endpoint map; the step size doubles after a success and
   halves after a failure (the first try is the full step), and the start and goal chart
   states are re-solved on the blended surface at every lambda.
4. **Workspace** (:mod:`.workspace`): a leg that leaves the fingers or the joint
   ranges is moved along its solution set by a constrained Gauss-Newton descent (also the
   ``short`` objective, whose penalized path, if left outside, gets the feasible descent from
   there); one that cannot be brought inside goes to the next seed.
5. **Verification**: the endpoint is re-evaluated with a reference quadrature (re-converged
   with finer rules if needed), and the dense plan (:mod:`.dense`, an independent
   integrator) is checked against the goal and the workspace at every row; a failure tries
   the next seed. Nothing that misses the goal is returned:
   :class:`~dexroll.errors.ConvergenceError` carries the best residual.

:func:`replan_general` is the warm start of the exploration loop: the homotopy runs from the
previous model to the new one, seeded by the previous solution, with its quadrature rules.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from dexroll.errors import ConvergenceError, UsageError
from dexroll.geometry.body import ConvexBody
from dexroll.geometry.charts import direction_inverse
from dexroll.geometry.quadrics import Sphere
from dexroll.kinematics.contact_state import pack
from dexroll.planning.continuation.flows import (
    BlendSurface,
    Rule,
    endpoint,
    fast_chart,
    psi_from_orientation,
    warm_up,
)
from dexroll.planning.continuation.problem import (
    ACCEPT_TOL,
    DEFAULT_RULE,
    NEWTON_BUDGET,
    POLISH_TOL,
    REFERENCE_RULE,
    RULES,
    STEP_TOL,
    TOL,
    Boundary,
    ContinuationResult,
    GeneralSolution,
    Leg,
    LegsResult,
    boundary_states,
    choose_rule,
    leg_chart,
    lower_normal,
    newton,
    scaled_residual,
)
from dexroll.planning.continuation.seeds import (
    energy_seeds,
    perturbed,
    seeds_with_restarts,
    sphere_seeds,
)
from dexroll.planning.continuation.workspace import SHORT_MARGIN, leg_in_box, shorten
from dexroll.planning.goals import Goal, PlanOptions, check_goal
from dexroll.planning.plan import PlanStats

__all__ = ["Boundary", "GeneralSolution", "Leg", "plan_general",
           "replan_general", "solve_general"]


def continuation(chart0, chart1, bnd0: Boundary, bnd1: Boundary, delta0: np.ndarray,
                 L: float, uv_guess: np.ndarray, max_halvings: int = 7, max_steps: int = 60,
                 solved0: bool = False, rule: Rule = DEFAULT_RULE) -> ContinuationResult:
    """Follow the solution from (chart0, bnd0) at lambda = 0 to (chart1, bnd1) at lambda = 1.

    ``solved0``: ``delta0`` already solves lambda = 0 exactly (a warm start), which is then
    not re-converged. ``rule``: the quadrature of every Newton corrector.

    Returns
    -------
    ContinuationResult
        Its ``delta`` is None where the homotopy failed.
    """
    lam, dlam = 0.0, 1.0
    hist = [(0.0, np.asarray(delta0, float))]
    uv = uv_guess
    steps = iters = rejected = 0
    res = math.inf
    if not solved0:  # the recharted sphere seed is only close to a solution
        surf = BlendSurface(chart0, chart1, 0.0)
        s0, sg, uv = boundary_states(surf, bnd0, uv)
        nr = newton(surf, s0, sg, hist[0][1], L, STEP_TOL, 12, rule)
        iters += nr.iterations
        res = nr.residual
        if res > STEP_TOL:
            return ContinuationResult(None, None, None, 0, iters, res)
        hist[0] = (0.0, nr.delta)
    while lam < 1.0:
        lt = min(1.0, lam + dlam)
        surf = BlendSurface(chart0, chart1, lt)
        s0, sg, uv_new = boundary_states(surf, bnd0.blend(bnd1, lt), uv)
        if len(hist) >= 2:  # secant predictor
            (l0, d0), (l1, d1) = hist[-2], hist[-1]
            pred = d1 + (d1 - d0) * (lt - l1) / (l1 - l0)
        else:
            pred = hist[-1][1]
        tol = TOL if lt >= 1.0 else STEP_TOL
        nr = newton(surf, s0, sg, pred, L, tol, 10 if lt >= 1.0 else 6, rule)
        d, res = nr.delta, nr.residual
        iters += nr.iterations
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
                return ContinuationResult(None, None, None, steps, iters, res)
    return ContinuationResult(hist[-1][1], s0, uv, steps, iters, res)


# ---------------------------------------------------------------- the planner
def _check_body(body):
    if not isinstance(body, ConvexBody):
        raise UsageError(f"cannot plan for {type(body).__name__}: not a convex body")


def _solve_leg(body, bnd: Boundary, P, delta, L, options, chart0=None,
               previous: Leg | None = None, q0=0j) -> LegsResult:
    """Continue one leg from the sphere (or ``chart0``) to the body; shorten if needed.

    ``previous``: the leg that ``delta`` solves on ``chart0`` (a warm start), whose
    contact coordinates, quadrature rule and measured quadrature error are reused.

    Returns
    -------
    LegsResult
        Of one leg.
    """
    chart0 = chart0 if chart0 is not None else Sphere(L).make_chart(P)
    chart1 = fast_chart(body, P)
    if previous is not None:
        uv_guess, rule = previous.uv, previous.rule
    else:
        normals = np.stack([lower_normal(bnd.R_start), lower_normal(bnd.R_goal)])
        uv_guess = direction_inverse(normals, P)
        rule = choose_rule(chart1, boundary_states(chart1, bnd, uv_guess)[0], delta, L)
    c = continuation(chart0, chart1, bnd, bnd, delta, L, uv_guess,
                     solved0=previous is not None, rule=rule)
    st = LegsResult(None, c.continuation_steps, c.newton_iterations, c.residual,
                    "" if c.converged else "continuation failed")
    if not c.converged:
        return st
    leg = Leg(P, chart1, c.delta, c.s0, bnd, c.uv, rule)
    if previous is not None:  # the rule was measured on a body close to this one
        leg.quadrature_error = 2.0 * previous.quadrature_error
    return _finish_leg(chart1, leg, L, options, st, q0)


def _finish_leg(chart1, leg, L, options, st: LegsResult, q0=0j) -> LegsResult:
    """Shorten a converged leg if asked or needed, then polish it with a finer quadrature.

    The polish measures the endpoint error of the leg's rule against ``REFERENCE_RULE`` and
    re-converges with finer rules where it exceeds ``POLISH_TOL``; a warm start whose
    (doubled) previous error is below ``POLISH_TOL / 10`` is not measured again. ``st``: the
    counts so far; the result adds this step's Newton iterations.
    """
    uv, s0 = leg.uv, leg.s0
    iters = st.newton_iterations
    sg = pack(leg.bnd.xy_goal, uv[1],
              psi_from_orientation(leg.bnd.R_goal[None], chart1.forms(uv[1:]).frame)[0])
    if options.objective == "short" or not leg_in_box(chart1, leg, options, q0):
        short = options.objective == "short"
        sr = shorten(chart1, s0, sg, leg.delta, L, options, q0=q0, until_inside=not short,
                     rule=leg.rule)
        leg.delta = sr.delta
        iters += sr.iterations
        leg.quadrature_error = math.inf  # a new path: measure it
        if short and not leg_in_box(chart1, leg, options, q0, 0.0):
            # the energy kept the penalized path outside: from there the feasible descent,
            # whose energy only regularizes, on the same shrunk box
            sr = shorten(chart1, s0, sg, leg.delta, L, options, margin=SHORT_MARGIN,
                         q0=q0, until_inside=True, rule=leg.rule)
            leg.delta = sr.delta
            iters += sr.iterations
        if not leg_in_box(chart1, leg, options, q0, 0.0):  # it does not fit: next seed
            return replace(st, newton_iterations=iters).failed(
                math.inf, "the workspace descent did not bring the path inside")
    # polish: the endpoint with the reference quadrature; where the leg's rule is not accurate
    # enough, re-converged with the next finer rules (the reference one last)
    if leg.quadrature_error <= POLISH_TOL / 10:
        return replace(st, legs=(leg,), newton_iterations=iters)
    ref = REFERENCE_RULE
    finer = [r for r in (*RULES, ref) if r.max_len <= leg.rule.max_len and r.order > leg.rule.order]
    for rule in finer:
        end = ref.flow(chart1, s0, leg.delta, jacobian=False).end
        leg.quadrature_error = float(np.linalg.norm(scaled_residual(end, sg, L)))
        if leg.quadrature_error <= POLISH_TOL:
            return replace(st, legs=(leg,), newton_iterations=iters)
        nr = newton(chart1, s0, sg, leg.delta, L, TOL, 4, rule)
        iters += nr.iterations
        if nr.residual > 1e-8:
            return replace(st, newton_iterations=iters).failed(nr.residual,
                                                               "continuation failed")
        leg.delta, leg.rule, leg.quadrature_error = nr.delta, rule, math.inf
    return replace(st, legs=(leg,), newton_iterations=iters)


def _finish(sol: GeneralSolution, t0: float) -> GeneralSolution:
    plan = sol.to_plan()
    sol.stats = sol.stats.updated(solve_time_ms=(time.perf_counter() - t0) * 1e3)
    sol.plan = plan.with_stats(**sol.stats.to_dict())
    return sol


def _solve_legs(body, seed, L, options, chart0s=None, previous=None,
                budget=math.inf) -> LegsResult:
    """All legs of a seed, or why they failed, with the counts spent on them.

    ``chart0s`` and ``previous``: per leg, the chart and the leg of a warm start. ``budget``:
    no leg is started once this many Newton iterations are spent.
    """
    legs = []
    out = LegsResult(None, 0, 0)
    q_off = 0j
    for i, (bnd, P, delta) in enumerate(seed):
        if out.newton_iterations >= budget:
            return out.failed(math.inf, "Newton iteration budget spent")
        st = _solve_leg(body, bnd, P, delta, L, options,
                        None if chart0s is None else chart0s[i],
                        None if previous is None else previous[i], q0=q_off)
        out = replace(out, continuation_steps=out.continuation_steps + st.continuation_steps,
                      newton_iterations=out.newton_iterations + st.newton_iterations)
        if st.legs is None:
            return out.failed(st.residual, st.reason)
        leg = st.legs[0]
        legs.append(leg)
        if i + 1 < len(seed):  # the joints the next leg starts from
            q_off += endpoint(leg.chart, leg.s0, leg.delta, 1, 4,
                              jacobian=False, joints=True).seg_q[-1]
    return replace(out, legs=tuple(legs))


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
    P = leg_chart(lower_normal(R0), lower_normal(R0))
    guess = direction_inverse(np.stack([lower_normal(R0), lower_normal(R0)]), P)
    chart = fast_chart(body, P)
    s0, _, uv = boundary_states(chart, bnd, guess)
    return GeneralSolution(body, goal, options, [Leg(P, chart, np.zeros((1, 2)), s0, bnd, uv)],
                           PlanStats(converged=True, planner="continuation", seed="none",
                                     seeds_tried=0, legs=1, continuation_steps=0,
                                     newton_iterations=0, segments=0))


def solve_general(body: ConvexBody, goal: Goal, options: PlanOptions | None = None,
                  max_iterations: int | None = NEWTON_BUDGET) -> GeneralSolution:
    """Plan a reorientation of any smooth strictly convex body (see the module docstring).

    Parameters
    ----------
    body : ConvexBody
    goal : Goal
    options : PlanOptions, optional
    max_iterations : int or None
        No new seed or leg is started after this many Newton iterations (None: no limit; the
        restarts are bounded anyway). An iteration count, not wall time: the result does not
        depend on the machine's load.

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
    up to twelve restarts perturb them in turn (within the iteration budget).
    """

    _check_body(body)
    warm_up(body)  # the one-time compilation is not planning time
    t0 = time.perf_counter()
    options = options or PlanOptions()
    check_goal(goal, options)
    L = body.length_scale
    if _is_trivial(goal, options):
        return _finish(_standing_still(body, goal, options), t0)
    search = _Search(body, goal, options, L, t0, max_iterations)
    rng = np.random.default_rng(options.seed)
    if options.objective == "short":
        # the rivals: every one is tried and the shortest plan kept
        shortest = None
        for seed in energy_seeds(L, goal, options):
            if search.spent:
                break
            sol = search.attempt(perturbed(seed, rng) if options.seed != 0 else seed)
            if sol is not None and (shortest is None or sol.plan.stats.path_length_m
                                    < shortest.plan.stats.path_length_m):
                shortest = sol
        if shortest is not None:
            return search.finished(shortest)
    for seed in seeds_with_restarts(sphere_seeds(L, goal, options), rng, options.seed != 0):
        if search.spent:  # no seed is generated once the budget is spent
            break
        sol = search.attempt(seed)
        if sol is not None:
            return search.finished(sol)
    raise search.failure()


class _Search:
    """The seed search of :func:`solve_general`: its counts, budget and best failure."""

    def __init__(self, body, goal: Goal, options: PlanOptions, L: float, t0: float,
                 max_iterations: int | None):
        self.body, self.goal, self.options, self.L, self.t0 = body, goal, options, L, t0
        self.budget = math.inf if max_iterations is None else int(max_iterations)
        self.tried = self.steps = self.iters = 0
        self.best = math.inf
        self.reason = "the sphere planner gave no seed"

    @property
    def spent(self) -> bool:
        """The Newton iteration budget is spent: no further seed is started."""
        return self.iters >= self.budget

    def attempt(self, seed) -> GeneralSolution | None:
        """The checked solution of one seed, or None (the reason kept)."""
        self.tried += 1
        res = _solve_legs(self.body, seed, self.L, self.options,
                          budget=self.budget - self.iters)
        self.steps += res.continuation_steps
        self.iters += res.newton_iterations
        if res.legs is None:
            self.best = min(self.best, res.residual)
            self.reason = res.reason
            return None
        legs = list(res.legs)
        sol = GeneralSolution(self.body, self.goal, self.options, legs, PlanStats(
            converged=True, planner="continuation", seed="sphere", seeds_tried=self.tried,
            legs=len(legs), continuation_steps=self.steps, newton_iterations=self.iters,
            segments=int(sum(leg.delta.shape[0] for leg in legs))))
        try:
            return _finish(sol, self.t0)
        except ConvergenceError as exc:
            self.reason = str(exc)
            return None

    def finished(self, sol: GeneralSolution) -> GeneralSolution:
        """``sol`` with the whole search's counts and time."""
        sol.stats = sol.stats.updated(
            seeds_tried=self.tried, continuation_steps=self.steps,
            newton_iterations=self.iters, solve_time_ms=(time.perf_counter() - self.t0) * 1e3)
        sol.plan = sol.plan.with_stats(**sol.stats.to_dict())
        return sol

    def failure(self) -> ConvergenceError:
        reason = (f"budget of {self.budget} Newton iterations spent" if self.spent
                  else self.reason)
        return ConvergenceError(
            f"continuation planner found no plan after {self.tried} seeds ({reason}; "
            f"best residual {self.best:.3g})", self.best)


def replan_general(previous: GeneralSolution, body: ConvexBody,
                   dense: bool = True) -> GeneralSolution:
    """Warm start: re-converge a previous solution after the model changed.

    Every leg's homotopy runs from the previous body to the new one, seeded by the previous
    chart displacements (same charts, same boundaries). Falls back to :func:`solve_general`.
    With ``dense=False`` only the inputs are re-converged (``solution.plan`` stays ``None``
    until :meth:`GeneralSolution.to_plan` is called, which also runs the checks); the
    exploration loop can re-converge on every model update and sample only what it executes.
    """
    _check_body(body)
    warm_up(body)  # the one-time compilation is not planning time
    t0 = time.perf_counter()
    L = body.length_scale
    seed = [(leg.bnd, leg.P, leg.delta) for leg in previous.legs]
    chart0s = [leg.chart for leg in previous.legs]
    res = _solve_legs(body, seed, L, previous.options, chart0s, previous.legs)
    if res.legs is not None:
        legs = list(res.legs)
        sol = GeneralSolution(body, previous.goal, previous.options, legs, PlanStats(
            converged=True, planner="continuation", seed="warm", seeds_tried=1,
            legs=len(legs), continuation_steps=res.continuation_steps,
            newton_iterations=res.newton_iterations,
            segments=int(sum(leg.delta.shape[0] for leg in legs))))
        if not dense:
            sol.stats = sol.stats.updated(solve_time_ms=(time.perf_counter() - t0) * 1e3)
            return sol
        try:
            return _finish(sol, t0)
        except ConvergenceError:
            pass
    return solve_general(body, previous.goal, previous.options)


def plan_general(body: ConvexBody, goal: Goal, options: PlanOptions | None = None):
    """The :class:`~dexroll.planning.plan.Plan` of :func:`solve_general` (``dexroll plan``).

    ``plan.stats`` has ``converged``, ``segments``, ``solve_time_ms``, ``continuation_steps``,
    ``newton_iterations``, ``position_error_mm``, ``rotation_error_deg``, ``path_length_m``.
    """
    return solve_general(body, goal, options).plan
