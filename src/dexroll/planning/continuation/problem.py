"""The continuation planner's problem: boundaries, legs, solutions and the endpoint equations.

A leg's unknowns are the chart displacements ``delta`` of ``N`` straight segments; its equations
are ``endpoint(delta) = goal state`` in one chart (:mod:`.flows`). This module holds
the values (:class:`Boundary`, :class:`Leg`, :class:`GeneralSolution`), the residual of those
equations and its minimum-norm Newton corrector, the choice of a leg's quadrature rule, and the
planner's tolerances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from dexroll.geometry.body import ConvexBody
from dexroll.geometry.rotations import exp_so3, log_so3
from dexroll.kinematics.contact_state import PSI, U, V, X, Y, pack
from dexroll.planning.continuation.dense import sample_plan
from dexroll.planning.continuation.flows import Rule, contact_uv, psi_from_orientation
from dexroll.planning.goals import Goal, PlanOptions
from dexroll.planning.lm import min_norm_lm
from dexroll.planning.plan import PlanStats

__all__ = ["Boundary", "ContinuationResult", "GeneralSolution", "Leg", "LegsResult",
           "NewtonResult", "choose_rule", "newton"]

TOL = 1e-10  # final residual Newton aims at (rad; contact error / length scale)
ACCEPT_TOL = 1e-8  # final residual accepted when Newton stagnates (FD Jacobian noise)
V_MAX = 1.3  # largest |latitude| a chart path may reach (regularity cos v >= 0.27)
STEP_TOL = 1e-6  # intermediate continuation steps
# quadrature rules of the solver, cheapest first: the first whose error on a leg's seed path is
# below POLISH_TOL / 4 (against REFERENCE_RULE) is used for that leg and its warm starts
RULES = (Rule(0.7, 6), Rule(0.7, 8), Rule(0.7, 12), Rule(0.7, 16), Rule(0.35, 16))
DEFAULT_RULE = RULES[3]  # where no rule was chosen
REFERENCE_RULE = Rule(0.35, 20)  # also the polish's check, and its last rule to re-converge
NEWTON_BUDGET = 3000  # no new seed (or leg) is started after this many Newton iterations
POLISH_TOL = 1e-6  # quadrature error (fine rule) above which the solution is re-converged
BOX_MARGIN = 0.02  # quarter-segment workspace test before the dense plan's exact one
STOP_MARGIN = 0.15  # shorten (feasible) stops once the segment ends are inside the workspace
# shrunk by this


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
        Pole rotation of the leg's chart.
    chart : Chart
        The body's chart of pole ``P`` (:func:`~.flows.fast_chart`), built once per leg: the
        solver, the next leg's joints and the dense plan all evaluate it.
    delta : (N, 2) float
        Chart displacement of every segment.
    s0 : (5,) float
        Start state ``(x, y, u, v, psi)`` in that chart
        (:mod:`dexroll.kinematics.contact_state`).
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
    chart: object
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
    stats : PlanStats
        ``converged``, ``continuation_steps``, ``newton_iterations``, ``solve_time_ms``,
        ``seed``, ``legs``, ... (the dense plan's carry them too).
    plan : Plan or None
        The checked dense plan (set by the solvers).
    """

    body: ConvexBody
    goal: Goal
    options: PlanOptions
    legs: list
    stats: PlanStats = field(default_factory=PlanStats)
    plan: object = None

    def to_plan(self, check_workspace: bool = True):
        """The dense :class:`~dexroll.planning.plan.Plan` (see :mod:`.dense`)."""

        return sample_plan(self, check_workspace=check_workspace)


@dataclass(frozen=True)
class ContinuationResult:
    """The end of a homotopy (:func:`~.planner.continuation`).

    Attributes
    ----------
    delta : (N, 2) float or None
        The chart displacements solving the target problem (None: it failed).
    s0 : (5,) float or None
        Start state at lambda = 1.
    uv : (2, 2) float or None
        Start and goal chart coordinates at lambda = 1.
    continuation_steps, newton_iterations : int
    residual : float
        The last corrector's residual.
    """

    delta: np.ndarray | None
    s0: np.ndarray | None
    uv: np.ndarray | None
    continuation_steps: int
    newton_iterations: int
    residual: float

    @property
    def converged(self) -> bool:
        return self.delta is not None

    def to_dict(self) -> dict:
        return {"converged": self.converged, "continuation_steps": self.continuation_steps,
                "newton_iterations": self.newton_iterations, "residual": self.residual}


@dataclass(frozen=True)
class NewtonResult:
    """The end of a corrector run (:func:`newton`).

    Attributes
    ----------
    delta : (N, 2) float
        Chart displacements where it stopped.
    residual : float
        The scaled endpoint residual there (rad; contact error / length scale).
    iterations : int
        Accepted Levenberg-Marquardt steps.
    """

    delta: np.ndarray
    residual: float
    iterations: int

    def to_dict(self) -> dict:
        return {"delta": np.asarray(self.delta).tolist(), "residual": self.residual,
                "iterations": self.iterations}


@dataclass(frozen=True)
class LegsResult:
    """The legs of one seed, or why they failed (the continuation planner's per-seed result).

    Attributes
    ----------
    legs : tuple of Leg or None
    continuation_steps, newton_iterations : int
        Spent on them (also when they failed).
    residual : float
        0 when solved, else the failed leg's best residual.
    reason : str
        Why they failed ("" when solved).
    """

    legs: tuple | None
    continuation_steps: int
    newton_iterations: int
    residual: float = 0.0
    reason: str = ""

    def failed(self, residual: float, reason: str) -> LegsResult:
        """These counts, as a failure."""
        return replace(self, legs=None, residual=residual, reason=reason)

    def to_dict(self) -> dict:
        return {"legs": None if self.legs is None else len(self.legs),
                "continuation_steps": self.continuation_steps,
                "newton_iterations": self.newton_iterations, "residual": self.residual,
                "reason": self.reason}


def lower_normal(R: np.ndarray) -> np.ndarray:
    """Outward normal of the lower contact in O: ``R^T (-e_z)``."""
    return -np.asarray(R, float)[2]


def leg_chart(n_start: np.ndarray, n_goal: np.ndarray) -> np.ndarray:
    """Pole rotation with both directions on the chart's equator, the start at longitude 0."""
    a = n_start / np.linalg.norm(n_start)
    k = np.cross(a, n_goal)
    if np.linalg.norm(k) < 1e-9:
        k = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
    k /= np.linalg.norm(k)
    return np.stack([a, np.cross(k, a), k], -1)


def boundary_states(surface, bnd: Boundary, uv_guess: np.ndarray):
    """Chart states of the start and the goal on a surface.

    Returns
    -------
    s0 : (5,) float
    sg : (5,) float
    uv : (2, 2) float
        Start and goal chart coordinates (the next guess).
    """
    nrm = np.stack([lower_normal(bnd.R_start), lower_normal(bnd.R_goal)])
    uv, F = contact_uv(surface, nrm, uv_guess)
    psi = psi_from_orientation(np.stack([bnd.R_start, bnd.R_goal]), F.frame)
    s0 = pack(bnd.xy_start, uv[0], psi[0])
    sg = pack(bnd.xy_goal, uv[1], psi[1])
    return s0, sg, uv


# the order of the five endpoint equations (the rows Newton sees): u, v, psi, then the contact
# on the finger; the rows' order decides the rounding of the solver's normal equations, so a
# change of it moves every plan by up to the solver's tolerance
EQUATIONS = np.array([U, V, PSI, X, Y])


def scaled_residual(end: np.ndarray, sg: np.ndarray, L: float) -> np.ndarray:
    """The endpoint equations' residual, rows in ``EQUATIONS`` order, for end and goal states
    ``(5,)`` (:mod:`dexroll.kinematics.contact_state`): the longitude ``u`` and ``psi`` modulo
    ``2 pi``, the contact on the finger divided by the length scale ``L`` (m)."""
    return np.array([math.remainder(end[U] - sg[U], 2 * math.pi), end[V] - sg[V],
                     math.remainder(end[PSI] - sg[PSI], 2 * math.pi),
                     (end[X] - sg[X]) / L, (end[Y] - sg[Y]) / L])


def scaled_residual_jacobian(jac: np.ndarray, L: float) -> np.ndarray:
    """The endpoint's ``(5, 2N)`` sensitivities (rows in the state's layout) as the rows of
    :func:`scaled_residual`: in ``EQUATIONS`` order, the contact's divided by ``L``."""
    return jac[EQUATIONS] * np.array([1.0, 1.0, 1.0, 1.0 / L, 1.0 / L])[:, None]


def near_pole(s0: np.ndarray, x: np.ndarray) -> bool:
    """The chart path of displacements ``x (2N,)`` from ``s0`` passes beyond ``V_MAX``."""
    lat = s0[V] + np.cumsum(np.asarray(x).reshape(-1)[1::2])
    return bool(np.max(np.abs(lat), initial=abs(s0[V])) > V_MAX)


def newton(surface, s0, sg, delta, L: float, tol: float, max_iter: int,
           rule: Rule = DEFAULT_RULE, max_step: float = 0.5) -> NewtonResult:
    """Minimum-norm Levenberg-Marquardt (:func:`~dexroll.planning.lm.min_norm_lm`) on the
    chart displacements, with the quadrature ``rule``; a path beyond ``V_MAX`` is outside
    the domain.

    Returns
    -------
    NewtonResult
    """

    def ev(xx, jacobian):
        if near_pole(s0, xx):
            return np.full(5, np.inf), None, None
        fl = rule.flow(surface, s0, xx, jacobian=jacobian)
        J = scaled_residual_jacobian(fl.jac, L) if jacobian else None
        return scaled_residual(fl.end, sg, L), J, None

    res = min_norm_lm(ev, np.asarray(delta, float).reshape(-1), tol, max_iter, max_step)
    return NewtonResult(res.x.reshape(-1, 2), res.residual, res.iterations)


def choose_rule(surface, s0: np.ndarray, delta: np.ndarray, L: float) -> Rule:
    """The cheapest of ``RULES`` whose endpoint error on the path ``delta`` is below
    ``POLISH_TOL / 4`` (against ``REFERENCE_RULE``); the finest if none is.

    Smooth quadrics take the cheapest rule (one piece of 6 nodes per segment); bodies whose
    curvature changes quickly (a superquadric's rounded edges) take more nodes.
    """
    delta = np.asarray(delta, float).reshape(-1, 2)
    ref = REFERENCE_RULE.flow(surface, s0, delta, jacobian=False).end
    for rule in RULES:
        end = rule.flow(surface, s0, delta, jacobian=False).end
        if float(np.linalg.norm(scaled_residual(end, ref, L))) <= POLISH_TOL / 4:
            return rule
    return RULES[-1]


