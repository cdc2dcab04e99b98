"""Sphere plans: legs through via-goals, dense sampling, and the ``plan_sphere`` entry point.

A 7-segment solution of eq. (13) for a large reorientation (up to 180 degrees) is a big
manoeuvre: its contact path spans several radii, more than fingers of a few radii allow. The
planner then splits the goal into ``k`` legs along the rotation's geodesic (and the straight
line between the contact points), solves each leg exactly with its own chart
(:func:`~dexroll.planning.sphere.problem.solve_leg`), and concatenates them: every leg stays in the
workspace, and each leg starts where the previous one really ended, so the end is exact.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from dexroll.errors import ConvergenceError, UsageError
from dexroll.geometry.rotations import exp_so3, log_so3
from dexroll.kinematics.contact_state import XY, U, V
from dexroll.metrics import path_length_m
from dexroll.planning.goals import Goal, PlanOptions, check_goal, check_reached
from dexroll.planning.plan import Plan
from dexroll.planning.sphere.energy import EnergySolution, sample_energy, solve_energy
from dexroll.planning.sphere.flows import endpoint, orientation, sample_segments
from dexroll.planning.sphere.problem import (
    SphereSolution,
    guess_extent,
    solve_leg,
    sphere_problem,
    template_guesses,
)

__all__ = ["SpherePlanSolution", "energy_guess", "plan_sphere", "sample_plan", "solve_shortest",
           "solve_sphere"]

LEG_COUNTS = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32)


@dataclass(frozen=True)
class SpherePlanSolution:
    """Legs solving a goal, each one exact (eq. 13) in its own chart.

    Attributes
    ----------
    legs : tuple of SphereSolution
    solve_time_ms : float
    """

    legs: tuple
    solve_time_ms: float

    def to_dict(self) -> dict:
        return {"legs": [leg.to_dict() for leg in self.legs],
                "solve_time_ms": self.solve_time_ms}

    @property
    def durations(self) -> np.ndarray:
        return np.concatenate([leg.durations for leg in self.legs])

    @property
    def residual(self) -> float:
        return max(leg.residual for leg in self.legs)

    @property
    def iterations(self) -> int:
        return sum(leg.iterations for leg in self.legs)

    @property
    def guesses_tried(self) -> int:
        return sum(leg.guesses_tried for leg in self.legs)


def leg_end(leg: SphereSolution) -> tuple[np.ndarray, np.ndarray]:
    """The orientation (3, 3) and contact (2,) where a leg really ends."""
    s = np.array(endpoint(leg.problem.s0, leg.durations))
    return orientation(s[None], leg.problem.Q)[0], s[XY] * leg.problem.radius


def via_goals(R0, xy0, goal: Goal, k: int, radius: float = 1.0) -> list[Goal]:
    """``k`` goals along a rolling-consistent path from the start to the goal.

    The contact moves along the straight segment to the goal; the orientation is split as
    ``R_goal = R_rest exp(w_d) R0`` with ``w_d = (-d_y, d_x, 0) / R`` the rotation that rolling
    straight by ``d`` gives, and via-goal i is ``exp(i/k log R_rest) exp(i/k w_d) R0``: each leg
    asks for the rotation its own translation produces, plus a share of the rest.
    """
    if k == 1:
        return [goal]
    R0 = np.asarray(R0, float)
    xy0 = np.asarray(xy0, float)
    d = goal.contact_xy - xy0
    w_d = np.array([-d[1], d[0], 0.0]) / radius
    r_rest = log_so3(goal.R_goal @ R0.T @ exp_so3(-w_d))
    out = [Goal(exp_so3(r_rest * i / k) @ exp_so3(w_d * i / k) @ R0, xy0 + d * i / k)
           for i in range(1, k)]
    return out + [goal]


def solve_sphere(radius: float, goal: Goal, options: PlanOptions,
                 check_workspace: bool = True) -> SpherePlanSolution:
    """Solve a goal with the fewest legs that keep the contact on the fingers.

    The leg count is chosen from the most compact guess of the first leg (cheap); a single leg
    is tried with N, N + 2 and N + 4 segments; then the leg count is raised until every leg
    solves.

    Raises
    ------
    ConvergenceError
        With the largest leg count tried still no solution; carries the best residual.
    """
    t0 = time.perf_counter()
    R0 = np.asarray(options.R_start, float)
    xy0 = np.asarray(options.start_xy, float)
    N = int(options.segments)
    counts = LEG_COUNTS
    cache = {}
    if check_workspace:
        # skip the leg counts whose most compact first-leg guess already leaves the box (a
        # single leg is always tried: with more segments it often fits)
        lo, hi = options.contact_box()
        room = float(np.min(hi - lo)) / 2 / radius
        start = len(LEG_COUNTS) - 2
        for i, k in enumerate(LEG_COUNTS):
            prob = sphere_problem(radius, via_goals(R0, xy0, goal, k, radius)[0], options,
                                  R0, xy0)
            guesses = template_guesses(prob, N, tier=0)
            cache[k] = (prob, guesses)
            if guess_extent(prob, guesses) <= 1.1 * room:
                start = i
                break
        counts = tuple(dict.fromkeys((1, *LEG_COUNTS[start:])))
    # attempts: (legs, segments per leg); a single leg first gets two more segments twice
    # (more room for compact solutions in tight workspaces) before the goal is split
    attempts = [(1, N), (1, N + 2), (1, N + 4)] if counts[0] == 1 else []
    attempts += [(k, N) for k in counts if k > 1]
    best = math.inf
    for j, (k, n) in enumerate(attempts):
        legs = []
        R_cur, xy_cur = R0, xy0
        opts = options if n == N else replace(options, segments=n)
        last = j + 1 == len(attempts)
        if k == 1:
            tiers, restarts = ((((0, "h"), "restart", 1), 24) if n == N
                               else (((0, "h"), "restart"), 48))
        else:
            tiers, restarts = (((0, "h"), "restart", 1), 48) if last else (((0, "h"),), 0)
        try:
            for i, g in enumerate(via_goals(R0, xy0, goal, k, radius)):
                tier0 = None
                if i == 0 and k in cache and n == N:
                    prob, tier0 = cache[k]
                else:
                    prob = sphere_problem(radius, g, opts, R_cur, xy_cur)
                leg = solve_leg(prob, opts, check_workspace, tiers, restarts, tier0)
                legs.append(leg)
                R_cur, xy_cur = leg_end(leg)
        except ConvergenceError as exc:
            best = min(best, exc.residual)
            continue
        return SpherePlanSolution(tuple(legs), (time.perf_counter() - t0) * 1e3)
    raise ConvergenceError(
        f"sphere planner found no plan within the workspace (up to {attempts[-1][0]} legs; "
        f"best residual {best:.3g})", best,
    )


def sample_plan(sol: SpherePlanSolution, options: PlanOptions, info: dict | None = None):
    """The :class:`~dexroll.planning.plan.Plan` of a solution, sampled per ``conventions.md``.

    Rows are spaced by at most ``options.max_step_deg`` of chart parameter, and the object turns
    at most that much per unit parameter (``|Omega| = |cos v|`` under g1, 1 under g2).
    Time: the object turns at 1 rad/s (durations variant; rows where it does not move are
    dropped), or ``options.segment_time`` per segment (amplitudes variant).
    """

    Rr = sol.legs[0].problem.radius
    ts, Rs, xys = [], [], []
    t_off = 0.0
    for leg in sol.legs:
        prob = leg.problem
        durations = np.asarray(leg.durations, float)
        tau, S = sample_segments(np.array(prob.s0), durations, 1.0,
                                 math.radians(options.max_step_deg))
        if options.variant == "amplitudes":
            edges = np.concatenate([[0.0], np.cumsum(np.abs(durations))])
            lens = np.abs(durations)
            k = np.clip(np.searchsorted(edges, tau, side="right") - 1, 0, len(durations) - 1)
            safe = np.where(lens[k] > 0, lens[k], 1.0)
            frac = np.where(lens[k] > 0, (tau - edges[k]) / safe, 1.0)
            t = np.minimum(k + frac, len(durations)) * options.segment_time
            t[0] = 0.0
        else:
            # time at a constant object angular speed of 1 rad/s: each step turns the sphere
            # by |du| |cos v| (g1) + |dv| (g2), so near-pole g1 stretches take no time
            turn = (np.abs(np.diff(S[:, U])) * np.abs(np.cos(S[:-1, V]))
                    + np.abs(np.diff(S[:, V])))
            t = np.concatenate([[0.0], np.cumsum(turn)])
        keep = np.concatenate([[not ts], np.diff(t) > 1e-12])
        ts.append(t[keep] + t_off)
        Rs.append(orientation(S[keep], prob.Q))
        xys.append(S[keep][:, XY] * Rr)
        t_off += float(t[-1])
    return plan_from_samples(np.concatenate(ts), np.concatenate(Rs), np.concatenate(xys), Rr,
                             options, info)


def plan_from_samples(t, Rm, xy, Rr, options: PlanOptions, info: dict | None = None):
    """A sphere's :class:`~dexroll.planning.plan.Plan` from sampled orientations and contacts:
    ``q1 = 2R``, ``(q2, q3) = 2 (xy - start)``, the centre above the contact."""

    x0, y0 = (float(c) for c in options.start_xy)
    q = np.column_stack([np.full(len(t), 2 * Rr), 2 * (xy[:, 0] - x0), 2 * (xy[:, 1] - y0)])
    p = np.column_stack([xy, np.full(len(t), Rr)])
    return Plan.from_rotations(t, q, xy, p, Rm, info or {})


def energy_guess(radius: float, goal: Goal, options: PlanOptions, intervals: int) -> np.ndarray:
    """Initial inputs (K, 2) for :func:`~.energy.solve_energy` from the exact solution.

    The exact planner's solution without the workspace (one leg, fast), sampled densely, cut
    into K pieces of equal rotation (the minimum-energy solution moves at constant speed),
    each piece's rotation vector (its horizontal part) times K: a feasible path's shape, off
    the goal by the pieces' chords, which the solver's first Newton steps remove.

    Raises
    ------
    ConvergenceError
        The exact planner found no solution.
    """
    sol = solve_sphere(radius, goal, options, check_workspace=False)
    Rs = []
    for leg in sol.legs:
        p = leg.problem
        _, S = sample_segments(np.array(p.s0), np.asarray(leg.durations, float), 1.0,
                               math.radians(0.5))
        Rs.append(orientation(S, p.Q))
    R = np.concatenate(Rs)
    turn = np.linalg.norm(log_so3(R[1:] @ np.swapaxes(R[:-1], 1, 2)), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(turn)])
    idx = np.clip(np.searchsorted(arc, np.linspace(0.0, arc[-1], intervals + 1)), 0, len(R) - 1)
    idx[0], idx[-1] = 0, len(R) - 1
    return log_so3(R[idx[1:]] @ np.swapaxes(R[idx[:-1]], 1, 2))[:, :2] * intervals


def solve_shortest(radius: float, goal: Goal, options: PlanOptions) -> EnergySolution:
    """The sphere's locally shortest motion (:func:`~.energy.solve_energy` with
    ``options.short_intervals`` intervals), warm-started from the exact solution.

    Raises
    ------
    ConvergenceError
        No guess converged inside the workspace.
    """
    K = int(options.short_intervals)
    try:
        guesses = [energy_guess(radius, goal, options, K)]
    except ConvergenceError:
        guesses = []  # the built-in loop guesses only
    return solve_energy(radius, goal, options, K, guesses, max_guesses=3)


def _energy_plan(radius: float, goal: Goal, options: PlanOptions, t0: float, why: str):
    """The minimum-energy (locally shortest) plan, warm-started from the exact solution."""
    sol = solve_shortest(radius, goal, options)
    K = len(sol.omega)
    t, Rm, xy = sample_energy(sol, options.max_step_deg)
    info = {
        "converged": True, "object": "sphere", "radius": radius, "segments": K,
        "segments_requested": K, "legs": 1, "objective": options.objective,
        "variant": "angular velocity", "planner": f"minimum energy ({why})",
        "locally_shortest": sol.kkt_point, "iterations": sol.iterations,
        "guesses_tried": sol.guesses_tried, "residual": sol.residual,
        "omega": np.asarray(sol.omega).tolist(),
        "solve_time_ms": (time.perf_counter() - t0) * 1e3,
    }
    plan = plan_from_samples(t, Rm, xy, radius, options, info)
    rot, pos = check_reached(plan.R[-1], plan.lower_xy[-1], goal, sol.residual)
    plan = plan.with_stats(position_error_mm=pos, rotation_error_deg=rot,
                           path_length_m=path_length_m(plan.lower_xy))
    return plan


def plan_sphere(radius: float, goal: Goal, options: PlanOptions | None = None):
    """Plan a reorientation of a sphere of the given radius (the ``dexroll plan`` entry).

    Parameters
    ----------
    radius : float
        Sphere radius, metres (> 0).
    goal : Goal
    options : PlanOptions, optional

    Returns
    -------
    Plan
        ``info`` holds ``converged``, ``segments``, ``legs``, ``durations``, ``iterations``,
        ``guesses_tried``, ``residual``, ``solve_time_ms``, ``objective``, ``variant``,
        ``position_error_mm``, ``rotation_error_deg``, ``path_length_m``.

    Raises
    ------
    UsageError
        Bad radius or a goal outside the workspace.
    ConvergenceError
        No plan reaching the goal was found (never a plan that misses it).
    """

    options = options or PlanOptions()
    if not (isinstance(radius, int | float) and math.isfinite(radius) and radius > 0):
        raise UsageError(f"sphere radius must be positive and finite, got {radius}")
    check_goal(goal, options)
    t0 = time.perf_counter()
    if options.objective == "short":
        try:
            return _energy_plan(radius, goal, options, t0, "the short objective")
        except ConvergenceError:
            pass  # the exact planner's legs below still give a plan
    try:
        sol = solve_sphere(radius, goal, options)
    except ConvergenceError as exc:
        # last resort for tight workspaces: the minimum-energy planner, whose box is a
        # constraint of the optimization rather than a test of its result
        try:
            return _energy_plan(radius, goal, options, t0, "the exact planner found no legs")
        except ConvergenceError:
            raise exc from None
    solve_ms = (time.perf_counter() - t0) * 1e3
    info = {
        "converged": True,
        "object": "sphere",
        "radius": radius,
        "segments": int(len(sol.durations)),
        "segments_requested": int(options.segments),
        "legs": len(sol.legs),
        "objective": options.objective,
        "variant": options.variant,
        "durations": [float(x) for x in sol.durations],
        "iterations": int(sol.iterations),
        "guesses_tried": int(sol.guesses_tried),
        "residual": float(sol.residual),
        "solve_time_ms": solve_ms,
    }
    if len(sol.legs) == 1:
        info["chart"] = sol.legs[0].problem.Q.tolist()
    plan = sample_plan(sol, options, info)
    rot, pos = check_reached(plan.R[-1], plan.lower_xy[-1], goal, float(sol.residual))
    plan = plan.with_stats(position_error_mm=pos, rotation_error_deg=rot,
                           path_length_m=path_length_m(plan.lower_xy))
    return plan
