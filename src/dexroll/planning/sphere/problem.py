"""The exact sphere planner, one leg: eq. (13) by Levenberg-Marquardt on the closed-form flows.

Pipeline of :func:`solve_leg` (:mod:`dexroll.planning.sphere.planner` chains legs and samples
the plan):

1. **Chart** (:func:`sphere_problem`). A rotated sphere chart with the start and the goal
   contact points on its equator (far from its poles, where the feedback of Prop. 1
   degenerates), the start at longitude 0.
2. **Initial guesses** (:func:`template_guesses`) from the holonomy of the sphere: in the chart,
   a straight roll along the equator (g1 at v = 0 turns nothing about the vertical), a loop
   ``g2(b) g1(s) g2(-2b) g1(s2) g2(b)`` whose spin ``(s - s2) sin b`` (the enclosed area over
   R^2 for small loops) is the needed turn about the vertical and whose ``s + s2`` shifts the
   sphere's contact point while the finger's returns, and a last straight roll; given the
   loop, the two straight rolls enter the endpoint linearly and are solved in closed form.
   Lifts (spin +- 2 pi, longitude - 2 pi), loop heights b and a 5-segment loop give more.
   Holonomy circles (tier ``"h"``, :func:`_circle_specs`, :func:`_pole_arc_specs`) cover
   large shifts of the sphere's contact point with little turn about the vertical.
3. **Levenberg-Marquardt** (:func:`solve_durations`: :func:`~dexroll.planning.lm.min_norm_lm`)
   on the N signed durations (minimum-norm steps when N > 5) with the analytic Jacobian of the
   composed flows (:func:`~dexroll.planning.sphere.flows.endpoint_jacobian`) and an intrinsic
   residual: the rotation vector of ``R_final R_goal^T`` and the contact error; seeded random
   restarts after the templates.
4. **Workspace** (:func:`path_in_box`). Every segment's contact path (lines and circular
   arcs) is checked exactly against the finger box; a solution that leaves it is rejected and
   the next guess tried.

All work is in units of R (R = 1); lengths are scaled back at the end. States are in the
layout of :mod:`dexroll.kinematics.contact_state`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from dexroll.errors import ConvergenceError
from dexroll.geometry.rotations import log_so3
from dexroll.kinematics.contact_state import PSI, XY, V, X, Y
from dexroll.planning.goals import Goal, PlanOptions
from dexroll.planning.lm import MARQUARDT, LMResult, min_norm_lm
from dexroll.planning.sphere.batch import batch_lm
from dexroll.planning.sphere.flows import (
    endpoint,
    endpoint_jacobian,
    segment_ends,
)

__all__ = [
    "SphereProblem", "SphereSolution", "path_in_box", "residual_jacobian", "solve_durations",
    "solve_leg", "sphere_problem", "template_guesses",
]

TOL = 1e-10  # residual norm (rad, and contact error / R): 6e-9 deg, 3e-9 mm at R = 30 mm
RACE_KEEP = 2  # raced starts per tier that the scalar LM runs on after the race
RACE_STEPS = 16  # batched LM steps of the race (it stops at the first in-box solution)
RACE_CHUNK = 64  # raced starts per batch
CIRCLES = 8  # holonomy circles per problem


@dataclass(frozen=True)
class SphereProblem:
    """A goal in a chart, in units of R.

    Attributes
    ----------
    radius : float
    Q : (3, 3) float
        Chart rotation in O.
    s0 : tuple (5,) of float
        Start state (x, y, u, v, psi), x and y / R.
    G : tuple of tuples (3, 3)
        ``Q^T R_goal^T``: ``R_final R_goal^T = C(psi) F(u, v)^T G``.
    xy_goal : tuple (2,) of float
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
    xy_goal: tuple
    du: float
    dpsi: float
    lo: tuple
    hi: tuple


@dataclass(frozen=True)
class SphereSolution:
    """Durations solving eq. (13) for one leg, with solver figures.

    Attributes
    ----------
    problem : SphereProblem
    durations : (N,) float
        Signed durations (units of R), g1 on even segments.
    residual : float
    iterations : int
        LM steps, the race's included.
    guesses_tried : int
    solve_time_ms : float
    tier : str
        The guesses' tier that gave it (``0``, ``1``, ``h``, ``restart``, or merged ones).
    amplitudes : (N,) float or None
        The solved amplitudes (the ``amplitudes`` variant; None for durations).
    """

    problem: SphereProblem
    durations: np.ndarray
    residual: float
    iterations: int
    guesses_tried: int
    solve_time_ms: float
    tier: str = ""
    amplitudes: np.ndarray | None = None

    def to_dict(self) -> dict:
        return {"durations": np.asarray(self.durations).tolist(), "residual": self.residual,
                "iterations": self.iterations, "guesses_tried": self.guesses_tried,
                "solve_time_ms": self.solve_time_ms, "tier": self.tier,
                "amplitudes": None if self.amplitudes is None else
                np.asarray(self.amplitudes).tolist()}


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b) -> tuple:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def sphere_problem(radius: float, goal: Goal, options: PlanOptions, R0=None,
                   xy0=None) -> SphereProblem:
    """Set up the chart and the scaled goal (step 1), from the options' start or (R0, xy0).

    Pure-Python transcription of :func:`~dexroll.planning.sphere.flows.chart_for` and
    :func:`~dexroll.planning.sphere.flows.state_from_pose` (the tests check that they agree).
    """
    R0 = (options.R_start if R0 is None else R0).tolist()
    x0, y0 = options.start_xy if xy0 is None else xy0
    Rg = goal.R_goal.tolist()
    a = tuple(-x for x in R0[2])  # start contact normal in O
    b = tuple(-x for x in Rg[2])  # goal contact normal in O
    na = math.sqrt(_dot(a, a))
    a = (a[0] / na, a[1] / na, a[2] / na)
    k = _cross(a, b)
    sk = math.sqrt(_dot(k, k))
    if sk < 1e-9:  # same or antipodal points: any great circle through them
        i = min(range(3), key=lambda j: abs(a[j]))
        k = _cross(a, tuple(1.0 if j == i else 0.0 for j in range(3)))
        sk = math.sqrt(_dot(k, k))
    k = (k[0] / sk, k[1] / sk, k[2] / sk)
    e2 = _cross(k, a)
    du = math.atan2(_dot(b, e2), _dot(b, a))
    # psi of the start (u = 0, x_o = e2) and of the goal
    psi0 = math.atan2(-_dot(R0[1], e2), _dot(R0[0], e2))
    nb = (_dot(b, a), _dot(b, e2), _dot(b, k))
    ug = math.atan2(nb[1], nb[0])
    xo = tuple(-math.sin(ug) * a[j] + math.cos(ug) * e2[j] for j in range(3))
    psig = math.atan2(-_dot(Rg[1], xo), _dot(Rg[0], xo))
    cols = (a, e2, k)
    G = tuple(tuple(_dot(cols[i], Rg[j]) for j in range(3)) for i in range(3))
    lo, hi = options.contact_box()
    xg, yg = goal.contact_xy.tolist()
    return SphereProblem(
        radius=float(radius), Q=np.array(cols).T,
        s0=(float(x0) / radius, float(y0) / radius, 0.0, 0.0, psi0),
        G=G, xy_goal=(xg / radius, yg / radius), du=du,
        dpsi=math.remainder(psig - psi0, 2 * math.pi), lo=tuple((lo / radius).tolist()),
        hi=tuple((hi / radius).tolist()),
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


def _residual(state, G, xy_goal):
    """Residual (5,) list: rotation vector of R_f R_g^T, contact error; plus E's angle."""
    x, y, u, v, psi = state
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
    return [w0, w1, w2, x - xy_goal[0], y - xy_goal[1]], th


def _jl_inv(w, th):
    """Inverse left Jacobian of SO(3) at rotation vector w: ``I - K/2 + b K^2``."""
    x, y, z = w
    if th < 1e-4:
        b = 1.0 / 12.0
    elif th > 3.0:  # near pi the exact form blows up; a crude one still descends
        b = 0.0
    else:
        b = 1.0 / (th * th) - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    return (
        (1.0 - b * (yy + zz), 0.5 * z + b * xy, -0.5 * y + b * xz),
        (-0.5 * z + b * xy, 1.0 - b * (xx + zz), 0.5 * x + b * yz),
        (0.5 * y + b * xz, -0.5 * x + b * yz, 1.0 - b * (xx + yy)),
    )


def residual_jacobian(prob: SphereProblem, durations):
    """Residual (5,) and Jacobian (5, N) of eq. (13) at the given durations (numpy arrays)."""
    state, tangents = endpoint_jacobian(prob.s0, durations)
    r, th = _residual(state, prob.G, prob.xy_goal)
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = _jl_inv(r[:3], th)
    v, psi = state[V], state[PSI]
    cp, sp, cv, sv = math.cos(psi), math.sin(psi), math.cos(v), math.sin(v)
    cols = []
    for dx, dy, du, dv, dps in tangents:
        ox = sp * cv * du + cp * dv
        oy = cp * cv * du - sp * dv
        oz = sv * du - dps
        cols.append((a0 * ox + a1 * oy + a2 * oz, b0 * ox + b1 * oy + b2 * oz,
                     c0 * ox + c1 * oy + c2 * oz, dx, dy))
    return np.array(r), np.array(cols).T


def residual_norm(prob: SphereProblem, durations) -> float:
    r, _ = _residual(endpoint(prob.s0, durations), prob.G, prob.xy_goal)
    return math.sqrt(sum(x * x for x in r))


# ---------------------------------------------------------------- Levenberg-Marquardt
def solve_durations(prob: SphereProblem, t0, scale=None, max_iter: int = 40, tol: float = TOL,
                    max_step: float = 1.0) -> LMResult:
    """Minimum-norm LM (:func:`~dexroll.planning.lm.min_norm_lm`, :data:`~.lm.MARQUARDT`
    damping) on the durations, or on ``a`` with ``t = scale * a``.

    A start still above a residual of 1e-2 after 12 steps is given up (the caller has others).

    Parameters
    ----------
    prob : SphereProblem
    t0 : (N,) float
        Start durations (amplitudes with ``scale``).
    scale : (N,) float, optional
    max_iter : int
    tol : float
        Residual norm to reach (rad and units of R).
    max_step : float
        Cap of a step's largest entry.

    Returns
    -------
    LMResult
        ``x`` the durations (amplitudes with ``scale``), ``residual``, ``iterations``.
    """
    sc = None if scale is None else np.asarray(scale, float)

    def evaluate(x, jacobian):
        t = x if sc is None else x * sc
        if not jacobian:  # a trial point: the residual only
            return np.array(_residual(endpoint(prob.s0, t), prob.G, prob.xy_goal)[0]), None, None
        r, J = residual_jacobian(prob, t)
        return r, (J if sc is None else J * sc), None

    return min_norm_lm(evaluate, t0, tol, max_iter, max_step, damping=MARQUARDT,
                       give_up=(12, 1e-2))


# ---------------------------------------------------------------- initial guesses
def _loop(N: int, b: float, s: float, s2: float) -> list[float]:
    """Middle segments (between the first and the last g1) of the template."""
    if N >= 7:
        return [b, s, -2.0 * b, s2, b]
    return [b, s, -b]


def _corners_extent(prob: SphereProblem, t, centre: tuple[float, float]) -> float:
    """Largest distance of the segment ends from the centre (cheap, pure Python)."""
    cx, cy = centre
    return max(math.hypot(x - cx, y - cy) for x, y in segment_ends(prob.s0, t))


def _box_centre(prob: SphereProblem) -> tuple[float, float]:
    return 0.5 * (prob.lo[0] + prob.hi[0]), 0.5 * (prob.lo[1] + prob.hi[1])


def _circle_specs(prob: SphereProblem, seven: bool = False):
    """Holonomy circles: ``g2(b) g1(T) g2(-b)`` with ``T sin b`` a full turn (plus the spin).

    At latitude b a g1 roll of ``T = 2 pi / sin b`` draws a closed circle of radius
    ``cot b`` on the finger (the contact comes back) while the sphere's contact point moves
    ``T`` in longitude: a large shift of the sphere's contact point with no net turn about
    the vertical is a first-order effect of b. ``T = du + 2 pi k_u`` and
    ``T sin b = dpsi + 2 pi k_psi`` fix b; the straight rolls around it then fix the contact.
    Yields ``(5, b, mid, target longitude, 2 |cot b|)`` (the circle's width is added to the
    guess's extent, which only sees the segment ends).
    """
    cands = []
    for k_u in (1, -1, 2, -2, 3, -3):
        T = prob.du + 2 * math.pi * k_u
        for k_psi in (1, -1, 2, -2):
            ratio = (prob.dpsi + 2 * math.pi * k_psi) / T
            if abs(ratio) > 0.995:
                continue
            b = math.asin(ratio)
            extra = 2.0 * abs(math.cos(b) / ratio)
            cands.append((extra + abs(b), b, T, extra))
    # the most compact ones: several turns around a smaller circle when the box is small
    for _, b, T, extra in sorted(cands)[:CIRCLES]:
        yield 5, b, [b, T, -b], T, extra
        if seven:
            # a short arc on the other side first turns the heading, so that the g2
            # legs move the contact across it (the closed circle cannot)
            h = -math.copysign(0.6, b)
            for s in (0.5, -0.5):
                yield 7, b, [h, s, b - h, T, -b], T + s, extra


def _pole_arc_specs(prob: SphereProblem) -> list:
    """Pole turn and arc: ``g2(b1) g1(T1) g2(b2 - b1) g1(T2) g2(-b2)``, b1 near a pole.

    The arc at latitude b2 shifts the sphere's contact point by T2 in longitude and turns the
    heading by ``T2 sin b2``; near the pole g1 turns the heading back almost in place
    (the finger moves ``T1 cos b1``): ``T1 + T2 = du``, ``T1 sin b1 + T2 sin b2 = dpsi``.
    The extra extent is the arc's bulge over its chord.
    """
    out = []
    for b1 in (1.5, -1.5):
        for b2, phi in ((0.6, None), (-0.6, None), (0.6, 2.5), (-0.6, 2.5), (0.6, -2.5),
                        (-0.6, -2.5)):
            s1, s2 = math.sin(b1), math.sin(b2)
            if phi is None:
                T1 = (prob.dpsi - prob.du * s2) / (s1 - s2)
                T2 = prob.du - T1
            else:
                T2 = phi / s2
                T1 = (prob.dpsi - phi) / s1
            rho = abs(math.cos(b2) / s2)
            phi = min(abs(T2 * s2), 2 * math.pi)
            bulge = rho * (1.0 - math.cos(0.5 * phi)) if phi < math.pi else rho
            out.append((7, b1, [b1, T1, b2 - b1, T2, -b2], prob.du, bulge))
    return out


def template_guesses(prob: SphereProblem, N: int, loop: int | None = None,
                     tier: int | str = 0) -> list[np.ndarray]:
    """Holonomy-based initial guesses (step 2), most compact first.

    Template ``g1(t1) [loop] g1(tL)`` at latitude 0 of the chart: the loop's spin is
    ``2 s sin b`` (7-segment loop) or ``s sin b`` (5-segment loop); t1 and tL roll straight along
    ``e^{-i psi0}`` and ``e^{-i psi_goal}``, so the contact equation is linear in them: solved
    with the longitude equation in the (damped) least-squares sense. Sorted by the largest
    distance of the guess's corners from the box centre plus the guess's residual (units of R:
    the first guess converges inside the box for ~88 % of random goals).
    """
    x0, y0 = prob.s0[XY]
    xg, yg = prob.xy_goal
    psi0 = prob.s0[PSI]
    loops = (loop,) if loop else ((7, 5) if N >= 7 else (5,))
    # high loops (b near the pole) shift u cheaply: there the finger moves only s cos b
    heights = (0.7, -0.7, 1.3, -1.3, 1.1, -1.1, 0.4, -0.4)
    if tier == 0:
        # plus "over the pole" 5-loops: g2 up to near the pole, g1 there turns the heading
        # almost for free, g2 back down another meridian (a V on the finger)
        combos = [(loops[0], b) for b in heights[:4]] + [(5, 1.5), (5, -1.5)]
    else:
        combos = [(lp, b) for lp in loops for b in heights]
    out = []
    spins = [prob.dpsi]
    if tier == 1:  # the other way round: a spin of dpsi -+ 2 pi
        spins.append(prob.dpsi - math.copysign(2 * math.pi, prob.dpsi) if prob.dpsi
                     else 2 * math.pi)
    lifts_u = [prob.du, prob.du - 2 * math.pi] if tier == 1 else [prob.du]
    c0x, c0y = math.cos(psi0), -math.sin(psi0)  # e^{-i psi0}: the first roll's direction
    centre = _box_centre(prob)
    tier0 = {(loops[0], b) for b in heights[:4]} | {(5, 1.5), (5, -1.5)}
    # (loop, b, mid, target longitude, extra extent)
    specs = []
    if tier == "h":  # the holonomy circles and pole-arc turns only
        specs = list(_circle_specs(prob, N >= 7)) + (_pole_arc_specs(prob) if N >= 7 else [])
        combos = []
    for lp, b in combos:
        for dpsi in spins:
            skip0 = tier == 1 and dpsi == prob.dpsi and (lp, b) in tier0
            sb, cb = math.sin(b), math.cos(b)
            delta = dpsi / sb  # s - s2 (7-loop: spin (s - s2) sin b) or s (5-loop)
            for du in lifts_u:
                if skip0 and du == prob.du:
                    continue  # already tried in tier 0
                if lp == 7:
                    # sigma = s + s2 shifts the sphere's contact point along the equator
                    # while the finger's returns (the third-order direction): to first
                    # order sigma (1 - cos b) = du - W.c0
                    wpar = (xg - x0) * c0x + (yg - y0) * c0y
                    sig_star = (du - wpar) / (1.0 - cb)
                    sigmas = (0.0, sig_star) if abs(sig_star) > 1e-9 else (0.0,)
                else:
                    sigmas = (None,)
                for sig in sigmas:
                    if lp == 7:
                        mid = _loop(7, b, 0.5 * (sig + delta), 0.5 * (sig - delta))
                    else:
                        mid = _loop(5, b, delta, 0.0)
                    specs.append((lp, b, mid, du, 0.0))
    for _, _, mid, du, extra in specs:
        xe, ye, ue, _, pe = endpoint((0.0, 0.0, 0.0, 0.0, psi0), [0.0, *mid, 0.0])
        c1x, c1y = math.cos(pe), -math.sin(pe)
        wx, wy = xg - x0 - xe, yg - y0 - ye
        # damped normal equations of [c0 c1; 1 1] (t1, tL) = (W, du - ue)
        d = 2.0 + 1e-3
        m = c0x * c1x + c0y * c1y + 1.0
        det = d * d - m * m
        r = du - ue
        b0 = c0x * wx + c0y * wy + r
        b1 = c1x * wx + c1y * wy + r
        t1 = (d * b0 - m * b1) / det
        tL = (d * b1 - m * b0) / det
        full = [t1, *mid, tL]
        while len(full) < N:
            full.append(0.0)
        full = full[:N]
        ext = _corners_extent(prob, full, centre) + extra
        out.append((ext, full))
    # the most compact ones re-ranked by extent + residual (the residual costs an endpoint)
    out.sort(key=lambda e: e[0])
    head = sorted(out[:8], key=lambda e: e[0] + residual_norm(prob, e[1]))
    return [np.array(e[1]) for e in head + out[8:]]


# ---------------------------------------------------------------- workspace
def _in_box(x: float, y: float, lo, hi, eps=1e-9) -> bool:
    return lo[0] - eps <= x <= hi[0] + eps and lo[1] - eps <= y <= hi[1] + eps


def _box_excess(prob: SphereProblem, durations) -> float:
    """How far (units of R) the segment ends stick out of the box at most (0 inside)."""
    lo, hi = prob.lo, prob.hi
    out = 0.0
    for x, y in segment_ends(prob.s0, durations):
        out = max(out, lo[0] - x, x - hi[0], lo[1] - y, y - hi[1])
    return out


def path_in_box(prob: SphereProblem, durations, lo=None, hi=None) -> bool:
    """Exact check that the contact path of every segment stays in the box (units of R).

    g2 paths are segments (endpoints suffice); g1 paths are circular arcs, checked at their
    ends and where the heading ``psi`` crosses a multiple of pi/2 (the arc's extreme x or y).
    """
    lo = prob.lo if lo is None else lo
    hi = prob.hi if hi is None else hi
    s = prob.s0
    if not _in_box(s[X], s[Y], lo, hi):
        return False
    for k, t in enumerate(durations):
        if k % 2 == 0:
            psi, sv = s[PSI], math.sin(s[V])
            if sv != 0.0 and t != 0.0:
                p1 = psi + t * sv
                a, b = min(psi, p1), max(psi, p1)
                j = math.ceil(a / (math.pi / 2))
                while j * math.pi / 2 < b:
                    tc = (j * math.pi / 2 - psi) / sv
                    xc, yc, *_ = endpoint(s, [tc])
                    if not _in_box(xc, yc, lo, hi):
                        return False
                    j += 1
            s = endpoint(s, [t])
        else:
            s = endpoint(s, [0.0, t])
        if not _in_box(s[X], s[Y], lo, hi):
            return False
    return True


# ---------------------------------------------------------------- one leg
def solve_leg(prob: SphereProblem, options: PlanOptions, check_workspace: bool = True,
              tiers: tuple = (0, 1), max_restarts: int = 0, tier0=None) -> SphereSolution:
    """Durations (or amplitudes) solving eq. (13) for one problem (one chart).

    Guesses of :func:`template_guesses` (tier by tier; ``tier0`` if already computed; a tuple
    of tiers races as one, its later tiers first), then ``max_restarts`` seeded random ones.
    In each tier the first guess runs to convergence (scalar LM, :func:`solve_durations`); the
    others race together (:func:`~dexroll.planning.sphere.batch.batch_lm`, ``RACE_STEPS``
    batched steps, stopping at the first one that converges inside the box), and the
    ``RACE_KEEP`` best (residual plus box excess) run on.

    Raises
    ------
    ConvergenceError
        No guess converged within the workspace; carries the best residual.
    """
    t_start = time.perf_counter()
    N = int(options.segments)
    scale = None
    if options.variant == "amplitudes":
        scale = np.full(N, float(options.segment_time))
    rng = np.random.default_rng(options.seed)
    best = math.inf
    tried = 0
    total_it = 0
    order = tiers if "restart" in tiers else (*tiers, "restart")

    def done(t, x, res):
        ms = (time.perf_counter() - t_start) * 1e3
        return SphereSolution(prob, t, res, total_it, tried, ms, str(tier),
                              None if scale is None else x)

    def finish(x0):
        """Scalar LM to the end from x0; the solution if it is inside the box, else None."""
        nonlocal total_it, best
        fit = solve_durations(prob, x0, scale)
        x, res = fit.x, fit.residual
        total_it += fit.iterations
        best = min(best, res)
        t = x if scale is None else x * scale
        if res <= 1e-9 and ((not check_workspace) or path_in_box(prob, t)):
            return done(t, x, res)
        return None

    def source(t):
        if t == "restart":
            # random starts: they find the in-box solutions of the few goals (a few %) that
            # no template leads to, in a handful of tries
            return [rng.normal(scale=1.0, size=N) for _ in range(max_restarts)]
        if t == 0 and tier0 is not None:
            return list(tier0)
        return template_guesses(prob, N, tier=t)

    for tier in order:
        parts = tier if isinstance(tier, tuple) else (tier,)  # merged tiers race together
        guesses = source(parts[0])
        if not guesses:
            continue
        # the first guess of a tier runs to the end; the others race (batched LM steps),
        # then the most promising ones (least residual plus how far their corners already
        # stick out of the box) run to the end
        pending = []
        tried += 1
        sol = finish(guesses[0] if scale is None else guesses[0] / scale)
        if sol is not None:
            return sol
        if len(parts) > 1:  # the merged tiers' guesses only when the first one failed, first
            guesses = guesses[:1] + [g for p in parts[1:] for g in source(p)] + guesses[1:]
        rest = guesses[1:]
        for c in range(0, len(rest), RACE_CHUNK):
            # the race, vectorized: RACE_STEPS LM steps of a chunk of guesses at once; a
            # guess that gets near its solution is finished at once (scalar LM) and checked
            X0 = np.array(rest[c:c + RACE_CHUNK], float)
            if scale is not None:
                X0 = X0 / scale
            tried += len(X0)
            total_it += RACE_STEPS * len(X0)
            finished = set()
            X = F = None
            for X, F in batch_lm(prob, X0, RACE_STEPS, scale):
                for i in np.flatnonzero(F <= 1e-6).tolist():
                    if i in finished:
                        continue
                    finished.add(i)
                    t = X[i] if scale is None else X[i] * scale
                    if check_workspace and _box_excess(prob, t) > 1e-3:
                        continue  # converging with its corners out of the box
                    sol = finish(X[i])
                    if sol is not None:
                        return sol
            best = min(best, float(F.min()))
            for i, (x, fx) in enumerate(zip(X, F)):
                if i not in finished:
                    t = x if scale is None else x * scale
                    excess = _box_excess(prob, t) if check_workspace else 0.0
                    pending.append((fx + excess, x.copy()))
        pending.sort(key=lambda e: e[0])
        for _, x0 in pending[:RACE_KEEP]:
            sol = finish(x0)
            if sol is not None:
                return sol
    raise ConvergenceError(
        f"sphere planner did not converge within the workspace after {tried} guesses "
        f"(best residual {best:.3g})", best,
    )


def guess_extent(prob: SphereProblem, guesses) -> float:
    """Extent (units of R, from the box centre) of the most compact guess."""
    return _corners_extent(prob, guesses[0], _box_centre(prob))
