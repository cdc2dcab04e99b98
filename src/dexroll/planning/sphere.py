"""The exact sphere planner: eq. (13) solved by Levenberg-Marquardt on the closed-form flows.

Pipeline of :func:`solve_sphere`:

1. **Chart.** A rotated sphere chart with the start and the goal contact points on its equator
   (far from its poles, where the feedback of Prop. 1 degenerates), the start at longitude 0.
2. **Initial guesses** from the holonomy of the sphere: in the chart, a straight roll along the
   equator (g1 at v = 0 turns nothing about the vertical), a rectangular loop
   ``g2(b) g1(s) g2(-2b) g1(-s) g2(b)`` whose spin ``2 s sin b`` (the enclosed area over R^2
   for small loops) is the needed turn about the vertical, and a last straight roll; given the
   loop, the two straight rolls enter the endpoint linearly, and are solved in closed form.
   Several lifts (spin +- 2 pi, longitude - 2 pi) and loop heights b are tried.
3. **Levenberg-Marquardt** on the N signed durations (minimum-norm steps when N > 5) with the
   analytic Jacobian of the composed flows (:func:`~.sphere_flows.endpoint_jacobian`) and an
   intrinsic residual: the rotation vector of ``R_final R_goal^T`` and the contact error.
4. **Workspace.** Every segment's contact path (lines and circular arcs) is checked exactly
   against the finger box; a solution that leaves it is rejected and the next guess tried.

All work is in units of R (R = 1); lengths are scaled back at the end.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from dexroll.errors import ConvergenceError
from dexroll.geometry.rotations import log_so3
from dexroll.planning.goals import Goal, PlanOptions
from dexroll.planning.sphere_flows import (
    chart_for,
    endpoint,
    endpoint_jacobian,
    state_from_pose,
)

__all__ = ["SphereSolution", "solve_sphere", "sphere_problem", "SphereProblem"]

TOL = 1e-11  # residual norm (rad, and contact error / R)


@dataclass
class SphereProblem:
    """A goal in a chart, in units of R.

    Attributes
    ----------
    radius : float
    Q : (3, 3) float
        Chart rotation in O.
    s0 : tuple (u, v, psi, Z)
        Start state (Z = (x + i y) / R).
    G : tuple of tuples (3, 3)
        ``Q^T R_goal^T``: ``R_final R_goal^T = C(psi) F(u, v)^T G``.
    Zg : complex
        Goal contact / R.
    du : float
        Goal longitude in the chart (the goal's latitude is 0).
    dpsi : float
        Goal psi minus start psi, wrapped to (-pi, pi].
    lo, hi : (2,) float
        Contact box / R.
    """

    radius: float
    Q: np.ndarray
    s0: tuple
    G: tuple
    Zg: complex
    du: float
    dpsi: float
    lo: tuple
    hi: tuple


@dataclass
class SphereSolution:
    """Durations solving eq. (13), with solver figures."""

    problem: SphereProblem
    durations: np.ndarray
    residual: float
    iterations: int
    guesses_tried: int
    solve_time_ms: float
    info: dict = field(default_factory=dict)


def sphere_problem(radius: float, goal: Goal, options: PlanOptions) -> SphereProblem:
    """Set up the chart and the scaled goal (step 1)."""
    R0 = np.asarray(options.R_start, float)
    Rg = goal.R_goal
    Q, du = chart_for(-R0[2], -Rg[2])
    s0 = state_from_pose(R0, np.asarray(options.start_xy, float) / radius, Q)
    sg = state_from_pose(Rg, goal.contact_xy / radius, Q)
    dpsi = math.remainder(sg[2] - s0[2], 2 * math.pi)
    G = Q.T @ Rg.T
    lo, hi = options.contact_box()
    return SphereProblem(
        radius=float(radius), Q=Q, s0=(0.0, 0.0, float(s0[2]), complex(s0[3], s0[4])),
        G=tuple(tuple(float(x) for x in row) for row in G), Zg=complex(sg[3], sg[4]),
        du=float(du), dpsi=float(dpsi), lo=tuple(lo / radius), hi=tuple(hi / radius),
    )


# ---------------------------------------------------------------- residual (pure Python)
def _log3(E) -> tuple[float, float, float, float]:
    """Rotation vector and angle of a 3x3 rotation (nested sequences)."""
    tr = E[0][0] + E[1][1] + E[2][2]
    c = max(-1.0, min(1.0, 0.5 * (tr - 1.0)))
    th = math.acos(c)
    if th > math.pi - 1e-3:
        w = log_so3(np.array(E, float))
        return float(w[0]), float(w[1]), float(w[2]), float(np.linalg.norm(w))
    k = 0.5 + th * th / 12.0 if th < 1e-4 else 0.5 * th / math.sin(th)
    return k * (E[2][1] - E[1][2]), k * (E[0][2] - E[2][0]), k * (E[1][0] - E[0][1]), th


def _residual(state, G, Zg):
    """Residual (5,) list: rotation vector of R_f R_g^T, contact error; plus E's angle."""
    u, v, psi, Z = state
    cu, su, cv, sv = math.cos(u), math.sin(u), math.cos(v), math.sin(v)
    cp, sp = math.cos(psi), math.sin(psi)
    xo = (-su, cu, 0.0)
    yo = (-sv * cu, -sv * su, cv)
    no = (cv * cu, cv * su, sv)
    M = [[a[0] * G[0][j] + a[1] * G[1][j] + a[2] * G[2][j] for j in range(3)] for a in (xo, yo, no)]
    E = (
        [cp * M[0][j] - sp * M[1][j] for j in range(3)],
        [-sp * M[0][j] - cp * M[1][j] for j in range(3)],
        [-M[2][j] for j in range(3)],
    )
    w0, w1, w2, th = _log3(E)
    dZ = Z - Zg
    return [w0, w1, w2, dZ.real, dZ.imag], th


def _jl_inv(w, th):
    """Inverse left Jacobian of SO(3) at rotation vector w (3x3 nested lists)."""
    x, y, z = w
    K = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    if th < 1e-4:
        b = 1.0 / 12.0
    elif th > 3.0:  # near pi the exact form blows up; a crude one still descends
        b = 0.0
    else:
        b = 1.0 / th**2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    K2 = [[sum(K[i][k] * K[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    return [[(1.0 if i == j else 0.0) - 0.5 * K[i][j] + b * K2[i][j] for j in range(3)]
            for i in range(3)]


def residual_jacobian(prob: SphereProblem, durations):
    """Residual (5,) and Jacobian (5, N) of eq. (13) at the given durations (numpy arrays)."""
    state, tangents = endpoint_jacobian(prob.s0, durations)
    r, th = _residual(state, prob.G, prob.Zg)
    Ji = _jl_inv(r[:3], th)
    _, v, psi, _ = state
    cp, sp, cv, sv = math.cos(psi), math.sin(psi), math.cos(v), math.sin(v)
    cols = []
    for du, dv, dps, dZ in tangents:
        ox = sp * cv * du + cp * dv
        oy = cp * cv * du - sp * dv
        oz = sv * du - dps
        cols.append((Ji[0][0] * ox + Ji[0][1] * oy + Ji[0][2] * oz,
                     Ji[1][0] * ox + Ji[1][1] * oy + Ji[1][2] * oz,
                     Ji[2][0] * ox + Ji[2][1] * oy + Ji[2][2] * oz, dZ.real, dZ.imag))
    return np.array(r), np.array(cols).T


def residual_norm(prob: SphereProblem, durations) -> float:
    r, _ = _residual(endpoint(prob.s0, durations), prob.G, prob.Zg)
    return math.sqrt(sum(x * x for x in r))


# ---------------------------------------------------------------- Levenberg-Marquardt
def levenberg_marquardt(prob: SphereProblem, t0, scale=None, max_iter: int = 40, tol: float = TOL,
                        max_step: float = 1.0):
    """Minimum-norm LM on the durations (or on ``a`` with ``t = scale * a``).

    Returns
    -------
    x : (N,) float
    residual : float
    iterations : int
    """
    x = np.array(t0, float)
    sc = np.ones_like(x) if scale is None else np.asarray(scale, float)
    r, J = residual_jacobian(prob, x * sc)
    f = float(r @ r)
    lam = 1e-6
    it = 0
    eye = np.eye(5)
    while it < max_iter and f > tol * tol:
        it += 1
        Js = J * sc
        A = Js @ Js.T
        improved = False
        for _ in range(12):
            y = np.linalg.solve(A + lam * (eye + np.diag(np.diag(A))), -r)
            step = Js.T @ y
            n = float(np.max(np.abs(step)))
            if n > max_step:
                step *= max_step / n
            x_new = x + step
            r_new, J_new = residual_jacobian(prob, x_new * sc)
            f_new = float(r_new @ r_new)
            if f_new < f:
                x, r, J, f = x_new, r_new, J_new, f_new
                lam = max(lam / 10.0, 1e-12)
                improved = True
                break
            lam *= 8.0
        if not improved:
            break
    return x, math.sqrt(f), it


# ---------------------------------------------------------------- initial guesses
def _loop(N: int, b: float, s: float) -> list[float]:
    """Middle segments (between the first and the last g1) of the template."""
    if N >= 7:
        mid = [b, s, -2.0 * b, -s, b]
    else:
        mid = [b, s, -b]
    return mid


def template_guesses(prob: SphereProblem, N: int, loop: int | None = None) -> list[np.ndarray]:
    """Holonomy-based initial guesses (step 2), best first.

    Template ``g1(t1) [loop] g1(tL)`` at latitude 0 of the chart: the loop's spin is
    ``2 s sin b`` (N >= 7) or ``s sin b`` (N = 5, 6); t1 and tL roll straight along directions
    ``e^{-i psi0}`` and ``e^{-i psi_goal}``, so the contact equation is linear in them: solved
    with the longitude equation in the least-squares sense.
    """
    psi0 = prob.s0[2]
    loop = loop or (7 if N >= 7 else 5)
    k = 2.0 if loop == 7 else 1.0
    out = []
    spins = [prob.dpsi]
    spins.append(prob.dpsi - math.copysign(2 * math.pi, prob.dpsi) if prob.dpsi else 2 * math.pi)
    lifts_u = [prob.du, prob.du - 2 * math.pi]
    for dpsi in spins:
        for b in (0.7, -0.7, 1.1, -1.1, 0.35, -0.35):
            s = dpsi / (k * math.sin(b))
            mid = _loop(loop, b, s)
            # loop endpoint from (u, v, psi, Z) = (0, 0, psi0, 0)
            ue, _, pe, Ze = endpoint((0.0, 0.0, psi0, 0.0j), [0.0, *mid, 0.0])
            c0 = complex(math.cos(psi0), -math.sin(psi0))
            c1 = complex(math.cos(pe), -math.sin(pe))
            W = prob.Zg - prob.s0[3] - Ze
            for du in lifts_u:
                A = np.array([[c0.real, c1.real], [c0.imag, c1.imag], [1.0, 1.0]])
                rhs = np.array([W.real, W.imag, du - ue])
                A2 = A.T @ A + 1e-3 * np.eye(2)
                t1, tL = np.linalg.solve(A2, A.T @ rhs)
                full = [t1, *mid, tL]
                while len(full) < N:
                    full.append(0.0)
                out.append(np.array(full[:N]))
    # cheapest first: total |duration|
    out.sort(key=lambda t: float(np.sum(np.abs(t))))
    return out


# ---------------------------------------------------------------- workspace
def _in_box(Z: complex, lo, hi, eps=1e-9) -> bool:
    return lo[0] - eps <= Z.real <= hi[0] + eps and lo[1] - eps <= Z.imag <= hi[1] + eps


def path_in_box(prob: SphereProblem, durations, lo=None, hi=None) -> bool:
    """Exact check that the contact path of every segment stays in the box (units of R).

    g2 paths are segments (endpoints suffice); g1 paths are circular arcs, checked at their
    ends and where the heading ``psi`` crosses a multiple of pi/2 (the arc's extreme x or y).
    """
    lo = prob.lo if lo is None else lo
    hi = prob.hi if hi is None else hi
    u, v, psi, Z = prob.s0
    if not _in_box(Z, lo, hi):
        return False
    for k, t in enumerate(durations):
        if k % 2 == 0:
            sv = math.sin(v)
            if sv != 0.0 and t != 0.0:
                p1 = psi + t * sv
                a, b = min(psi, p1), max(psi, p1)
                j = math.ceil(a / (math.pi / 2))
                while j * math.pi / 2 < b:
                    tc = (j * math.pi / 2 - psi) / sv
                    Zc = endpoint((u, v, psi, Z), [tc])[3]
                    if not _in_box(Zc, lo, hi):
                        return False
                    j += 1
            u, v, psi, Z = endpoint((u, v, psi, Z), [t])
        else:
            u, v, psi, Z = endpoint((u, v, psi, Z), [0.0, t])
        if not _in_box(Z, lo, hi):
            return False
    return True


# ---------------------------------------------------------------- the solver
def solve_sphere(radius: float, goal: Goal, options: PlanOptions, check_workspace: bool = True,
                 max_guesses: int = 64) -> SphereSolution:
    """Durations (or amplitudes) solving eq. (13) for the goal; see the module docstring.

    Raises
    ------
    ConvergenceError
        No guess converged (or none within the workspace); carries the best residual.
    """
    t_start = time.perf_counter()
    N = int(options.segments)
    prob = sphere_problem(radius, goal, options)
    scale = None
    if options.variant == "amplitudes":
        scale = np.full(N, float(options.segment_time))
    guesses = template_guesses(prob, N)
    rng = np.random.default_rng(options.seed)
    best = (math.inf, None)
    tried = 0
    total_it = 0
    while tried < max_guesses:
        if tried < len(guesses):
            g = guesses[tried]
        else:  # restarts: perturbed templates
            base = guesses[int(rng.integers(len(guesses)))]
            g = base + rng.normal(scale=0.5, size=N)
        tried += 1
        x0 = g if scale is None else g / scale
        x, res, it = levenberg_marquardt(prob, x0, scale)
        total_it += it
        t = x if scale is None else x * scale
        ok_box = (not check_workspace) or path_in_box(prob, t)
        if res < best[0] and (ok_box or best[1] is None):
            best = (res, t)
        if res <= 1e-9 and ok_box:
            ms = (time.perf_counter() - t_start) * 1e3
            return SphereSolution(prob, t, res, total_it, tried, ms,
                                  {"amplitudes": None if scale is None else x.tolist()})
    raise ConvergenceError(
        f"sphere planner did not converge within the workspace after {tried} guesses "
        f"(best residual {best[0]:.3g})", best[0],
    )


# ---------------------------------------------------------------- the plan
def sample_plan(sol: SphereSolution, options: PlanOptions, info: dict | None = None):
    """The :class:`~dexroll.planning.plan.Plan` of a solution, sampled per ``conventions.md``.

    Rows are spaced by at most ``options.max_step_deg`` of chart parameter, and the object turns
    at most that much per unit parameter (``|Omega| = |cos v|`` under g1, 1 under g2).
    Time: ``|t_k|`` seconds per segment at unit input (durations variant), or
    ``options.segment_time`` per segment (amplitudes variant).
    """
    from dexroll.planning.plan import Plan
    from dexroll.planning.sphere_flows import orientation, sample_segments

    prob = sol.problem
    Rr = prob.radius
    s0 = np.array([prob.s0[0], prob.s0[1], prob.s0[2], prob.s0[3].real, prob.s0[3].imag])
    durations = np.asarray(sol.durations, float)
    tau, S = sample_segments(s0, durations, 1.0, math.radians(options.max_step_deg))
    if options.variant == "amplitudes":
        # segment k spans [k, k + 1] * segment_time; map the cumulative |parameter| to it
        edges = np.concatenate([[0.0], np.cumsum(np.abs(durations))])
        lens = np.abs(durations)
        k = np.clip(np.searchsorted(edges, tau, side="right") - 1, 0, len(durations) - 1)
        frac = np.where(lens[k] > 0, (tau - edges[k]) / np.where(lens[k] > 0, lens[k], 1.0), 1.0)
        t = (k + frac) * options.segment_time
        t[0] = 0.0
    else:
        t = tau
    keep = np.concatenate([[True], np.diff(t) > 1e-12])
    t, S = t[keep], S[keep]
    Rm = orientation(S, prob.Q)
    xy = S[:, 3:5] * Rr
    x0, y0 = (float(c) for c in options.start_xy)
    q = np.column_stack([np.full(len(t), 2 * Rr), 2 * (xy[:, 0] - x0), 2 * (xy[:, 1] - y0)])
    p = np.column_stack([xy, np.full(len(t), Rr)])
    return Plan.from_rotations(t, q, xy, p, Rm, info or {})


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
        ``info`` holds ``converged``, ``segments``, ``durations``, ``iterations``,
        ``guesses_tried``, ``residual``, ``solve_time_ms``, ``objective``, ``variant``,
        ``position_error_mm``, ``rotation_error_deg``, ``path_length_m``.

    Raises
    ------
    UsageError
        Bad radius or a goal outside the workspace.
    ConvergenceError
        No plan reaching the goal was found (never a plan that misses it).
    """
    from dexroll.errors import UsageError
    from dexroll.evaluation import path_length_m, position_error_mm, rotation_error_deg
    from dexroll.planning.goals import check_goal

    options = options or PlanOptions()
    if not (isinstance(radius, int | float) and math.isfinite(radius) and radius > 0):
        raise UsageError(f"sphere radius must be positive and finite, got {radius}")
    check_goal(goal, options)
    t0 = time.perf_counter()
    if options.objective == "short":
        from dexroll.planning.optimize import optimize_short

        sol = optimize_short(radius, goal, options)
    else:
        try:
            sol = solve_sphere(radius, goal, options)
        except ConvergenceError:
            # the few-segment solutions all leave the fingers: let the constrained optimizer
            # with a finer discretization find one that stays on them
            from dexroll.planning.optimize import optimize_short

            sol = optimize_short(radius, goal, options, energy_weight=0.0)
    solve_ms = (time.perf_counter() - t0) * 1e3
    info = {
        "converged": True,
        "object": "sphere",
        "radius": radius,
        "segments": int(len(sol.durations)),
        "objective": options.objective,
        "variant": options.variant,
        "durations": [float(x) for x in sol.durations],
        "iterations": int(sol.iterations),
        "guesses_tried": int(sol.guesses_tried),
        "residual": float(sol.residual),
        "solve_time_ms": solve_ms,
        "chart": sol.problem.Q.tolist(),
    }
    info.update({k: v for k, v in sol.info.items() if v is not None})
    plan = sample_plan(sol, options, info)
    Rf = plan.R[-1]
    plan.info["position_error_mm"] = position_error_mm(plan.lower_xy[-1], goal.contact_xy)
    plan.info["rotation_error_deg"] = rotation_error_deg(Rf, goal.R_goal)
    plan.info["path_length_m"] = path_length_m(plan.lower_xy)
    if plan.info["position_error_mm"] > 1e-3 or plan.info["rotation_error_deg"] > 1e-3:
        raise ConvergenceError("sphere plan misses its goal", float(sol.residual))
    return plan
