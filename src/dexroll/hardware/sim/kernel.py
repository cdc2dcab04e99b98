"""The simulator's physics step compiled (numba), for ellipsoids, spheres, superquadrics and
fitted (gauge) models.

The same arithmetic as :meth:`dexroll.hardware.sim.simulator.Simulator._physics_step` and the
functions it calls (grip-force loop, PID bank, motor models, rolling or slipping by
:func:`dexroll.kinematics.plates.roll_step`, the compliant contact with optional weight, the
potentiometers and the tactile sensor), operation for operation in the same order. The support
map: for an ellipsoid or a sphere the closed form ``support(n) = A n / sqrt(n . A n)``,
``A = diag(axes^2)`` (the same arithmetic as the Python path: the same results bit for bit);
for a superquadric Newton's method warm-started from the last step, as the Python path's
:class:`~dexroll.kinematics.plates.SupportMap` does, converged to round-off (the results agree
with the Python path to round-off, not bit for bit; where a potentiometer reading sits on its
quantization step, the round-off can flip it by one LSB, and closed-loop runs then part by
micrometres); for a fitted model (:class:`~dexroll.geometry.fitted_model.GaugeModel`,
``Phi(x) = |x|^2 G(x / |x|)``) the same Newton's method with ``Phi``'s full 3x3 Hessian
(:func:`~dexroll.geometry.fitted_model.polynomial_jet` for ``G``'s jet), warm-started for the
upper and the lower contact separately (a fitted model is not centrally symmetric: ``G`` has
odd-degree terms). Python's per-operation overhead was the
simulator's whole cost; compiled, a control tick of two physics steps costs about as much as
the call that starts it.

State, parameters and outputs are flat float64/int64 arrays with the layouts below (indices
``F_*``, ``I_*``, ``P_*``, ``Q_*``); :class:`dexroll.hardware.sim.simulator.Simulator` packs
them once, keeps views of the vector state and copies the scalars back after each call.

Noise comes from the sensors' pre-drawn blocks (:class:`~dexroll.hardware.sim.sensors.NoiseBlock`
arrays). The kernel never draws: it stops *before* a step whose reads would run past a block,
and the caller draws the next blocks in the order the sensors' reads would have drawn them
(:func:`refill_order`), so the generator's stream, and every sample, is that of the Python
path.

Outputs, when asked for: ``events`` rows ``(kind, t, values...)`` in the order the Python
path would write them (0: wrench, 6 values; 1: joint state, q then v; 2: pose, p then R
row-major), and ``trace`` rows ``(t, q(3), R(9), p(3), lower(3), upper(3), slipping)``.
"""

from __future__ import annotations

import math

import numpy as np

from dexroll.geometry.fitted_model import polynomial_jet
from dexroll.geometry.jit import njit

# float state
F_Q, F_V, F_TARGET, F_R, F_P, F_CU, F_CL = 0, 3, 6, 9, 18, 21, 24
F_PEN_PREV, F_NORMAL, F_FORCE, F_CONE, F_SPIN, F_GRIP = 27, 28, 29, 32, 33, 34
F_WMEAS, F_QMEAS, F_TW, F_TQ, F_INTEG, F_PREV = 35, 41, 44, 45, 46, 49
F_XU, F_LU = 52, 55  # superquadric, fitted model: the last upper support point (in O) and its
F_XL, F_LL = 56, 59  # multiplier; fitted model: the last lower support point and its multiplier
N_FLOAT = 60
# int state
I_STEPS, I_SLIPPING, I_SLIP_COUNT, I_HAS_PREV, I_POTS, I_FT, I_EVENTS, I_FAIL = range(8)
N_INT = 8
# float parameters
(P_H, P_A2, P_MASS, P_FPA, P_DAMP, P_VISC, P_VLIM, P_RES, P_ILIM, P_COULOMB, P_STICTION,
 P_KP, P_KI, P_KD, P_ILIM_PID, P_FGAIN, P_LO, P_HI, P_STIFF, P_CDAMP, P_MU, P_SLIP, P_SLIP_RATE,
 P_SPIN_MU, P_HAS_W, P_W, P_POT_GAIN, P_POT_OFF, P_POT_SIG, P_POT_LSB, P_FT_BIAS, P_FT_SIG,
 P_FT_LIM, P_SENSOR_OFF) = (0, 1, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 21, 24,
                            25, 26, 27, 28, 29, 30, 31, 34, 35, 38, 39, 40, 46, 52, 58)
# the body: 0 ellipsoid (P_A2: squared semi-axes), 1 superquadric (semi-axes, powers,
# delta^2, delta^p, normalisations, length scale), 2 fitted model (length scale; its exponents
# and coefficients are advance()'s E and theta)
P_KIND, P_AX, P_POW, P_D2, P_DP, P_NORM, P_SCALE = 59, 60, 63, 66, 67, 70, 73
N_PARAM = 74
# int parameters
Q_FT_EVERY, Q_Q_EVERY, Q_POSE_EVERY, Q_RECORD, Q_TRACE = 0, 1, 2, 3, 4
N_IPARAM = 5
EVENT_WIDTH = 14
TRACE_WIDTH = 23


def refill_order(pots_left: int, ft_left: int, pots_sigma: float, needs_ft: bool,
                 needs_joints: bool) -> list[str]:
    """Which noise blocks one physics step draws, in order (``"pots"``, ``"ft"``).

    A step reads the potentiometers (servo), then the tactile sensor (when sampled), then the
    potentiometers again (when the joints are sampled); a block is drawn by the read that finds
    its block used up. Potentiometers without noise read none.
    """
    order = []
    left = {"pots": pots_left, "ft": ft_left}
    reads = ["pots"] if pots_sigma > 0 else []
    if needs_ft:
        reads.append("ft")
    if needs_joints and pots_sigma > 0:
        reads.append("pots")
    for r in reads:
        if left[r] == 0:
            order.append(r)
            left[r] = 1 << 62  # a new block: plenty for the rest of the step
        left[r] -= 1
    return order


@njit(cache=True)
def _ellipsoid_support(P, n0, n1, n2):
    x = P[P_A2] * n0
    y = P[P_A2 + 1] * n1
    z = P[P_A2 + 2] * n2
    s = 1.0 / math.sqrt(x * n0 + y * n1 + z * n2)
    return x * s, y * s, z * s


@njit(cache=True)
def _superquadric_support(P, F, n0, n1, n2):
    """Support point of the superquadric (dexroll.geometry.superquadric) for the normal n.

    Newton's method on ``grad phi(x) = lambda n, phi(x) = 1``, warm-started from the last
    upper support point (``F[F_XU:]``; the normal turns by a fraction of a degree per physics
    step), as the Python path's warm start does; the Hessian of the separable ``phi`` is
    diagonal, so each Newton step is closed-form. Steps are limited to a quarter of the body's
    size (the Python cold solve's trust region). Returns NaNs if Newton does not settle.
    """
    nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    n = (n0 / nn, n1 / nn, n2 / nn)
    x, g, H = np.empty(3), np.empty(3), np.empty(3)
    for i in range(3):
        x[i] = F[F_XU + i]
    lam = F[F_LU]
    d2 = P[P_D2]
    scale = P[P_SCALE]
    for _ in range(60):
        phi = 0.0
        for i in range(3):
            a, p, nrm = P[P_AX + i], P[P_POW + i], P[P_NORM + i]
            t = x[i] / a
            w = t * t + d2
            wp = w ** (p / 2 - 2)
            phi += (w * w * wp - P[P_DP + i]) / nrm
            g[i] = p * t * w * wp / nrm / a
            H[i] = p * wp * ((p - 1) * t * t + d2) / nrm / (a * a)
        r0, r1, r2 = lam * n[0] - g[0], lam * n[1] - g[1], lam * n[2] - g[2]
        res = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        if abs(phi - 1.0) < 1e-13 and res < 1e-11 * lam:
            break
        # [H -n; g^T 0] [dx; dl] = [r; 1 - phi], H diagonal
        num = (1.0 - phi) - (g[0] * r0 / H[0] + g[1] * r1 / H[1] + g[2] * r2 / H[2])
        den = g[0] * n[0] / H[0] + g[1] * n[1] / H[1] + g[2] * n[2] / H[2]
        dl = num / den
        dx0 = (r0 + n[0] * dl) / H[0]
        dx1 = (r1 + n[1] * dl) / H[1]
        dx2 = (r2 + n[2] * dl) / H[2]
        step = math.sqrt(dx0 * dx0 + dx1 * dx1 + dx2 * dx2)
        k = min(1.0, 0.25 * scale / max(step, 1e-300))
        x[0] += k * dx0
        x[1] += k * dx1
        x[2] += k * dx2
        lam = max(lam + k * dl, 1e-12)
    else:
        return math.nan, math.nan, math.nan
    for i in range(3):
        F[F_XU + i] = x[i]
    F[F_LU] = lam
    return x[0], x[1], x[2]


@njit(cache=True)
def _gauge_support(P, F, E, theta, n0, n1, n2, slot):
    """Support point of the fitted model ``Phi(x) = |x|^2 G(x / |x|) <= 1`` for the normal n.

    Newton's method on ``grad Phi(x) = lambda n, Phi(x) = 1`` (the bordered system
    ``[H -n; g^T 0] [dx; dl] = [lambda n - g; 1 - Phi]`` solved by its Schur complement, ``H``
    the symmetric positive definite Hessian inverted by cofactors), warm-started from the last
    support point in ``F[slot:slot + 3]`` (multiplier ``F[slot + 3]``), steps limited to a
    quarter of the body's size. ``Phi``'s jet is the module docstring's of
    :mod:`dexroll.geometry.fitted_model`. Returns NaNs if Newton does not settle.
    """
    nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    n = (n0 / nn, n1 / nn, n2 / nn)
    L = 0
    for j in range(E.shape[0]):
        L = max(L, E[j, 0] + E[j, 1] + E[j, 2])
    pw = np.empty((3, L + 1))
    gG = np.empty(3)
    hG = np.empty((3, 3))
    d, t, g = np.empty(3), np.empty(3), np.empty(3)
    Pm, H = np.empty((3, 3)), np.empty((3, 3))
    x = np.empty(3)
    for i in range(3):
        x[i] = F[slot + i]
    lam = F[slot + 3]
    scale = P[P_SCALE]
    for _ in range(60):
        s = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        for i in range(3):
            d[i] = x[i] / s
        G = polynomial_jet(d, E, theta, pw, gG, hG)
        a = d[0] * gG[0] + d[1] * gG[1] + d[2] * gG[2]
        for i in range(3):
            t[i] = gG[i] - a * d[i]
            for k in range(3):
                Pm[i, k] = (1.0 if i == k else 0.0) - d[i] * d[k]
        phi = s * s * G
        for i in range(3):
            g[i] = s * (2 * G * d[i] + t[i])
        for i in range(3):
            for k in range(3):
                php = 0.0  # (P hess G P)_ik
                for m in range(3):
                    for q in range(3):
                        php += Pm[i, m] * hG[m, q] * Pm[q, k]
                H[i, k] = ((2 * G - a) * (1.0 if i == k else 0.0) + a * d[i] * d[k]
                           + d[i] * t[k] + t[i] * d[k] + php)
        r0, r1, r2 = lam * n[0] - g[0], lam * n[1] - g[1], lam * n[2] - g[2]
        res = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        if abs(phi - 1.0) < 1e-13 and res < 1e-11 * lam:
            break
        # H^-1 by cofactors (H symmetric); its determinant is > 0 on a strictly convex model
        c00 = H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1]
        c01 = H[0, 2] * H[2, 1] - H[0, 1] * H[2, 2]
        c02 = H[0, 1] * H[1, 2] - H[0, 2] * H[1, 1]
        c11 = H[0, 0] * H[2, 2] - H[0, 2] * H[2, 0]
        c12 = H[0, 2] * H[1, 0] - H[0, 0] * H[1, 2]
        c22 = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
        det = H[0, 0] * c00 + H[0, 1] * (H[1, 2] * H[2, 0] - H[1, 0] * H[2, 2]) \
            + H[0, 2] * (H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0])
        if not det > 0.0:
            break  # not convex here: Newton cannot go on
        hr0 = (c00 * r0 + c01 * r1 + c02 * r2) / det  # H^-1 r
        hr1 = (c01 * r0 + c11 * r1 + c12 * r2) / det
        hr2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
        hn0 = (c00 * n[0] + c01 * n[1] + c02 * n[2]) / det  # H^-1 n
        hn1 = (c01 * n[0] + c11 * n[1] + c12 * n[2]) / det
        hn2 = (c02 * n[0] + c12 * n[1] + c22 * n[2]) / det
        dl = ((1.0 - phi) - (g[0] * hr0 + g[1] * hr1 + g[2] * hr2)) \
            / (g[0] * hn0 + g[1] * hn1 + g[2] * hn2)
        dx0, dx1, dx2 = hr0 + hn0 * dl, hr1 + hn1 * dl, hr2 + hn2 * dl
        step = math.sqrt(dx0 * dx0 + dx1 * dx1 + dx2 * dx2)
        k = min(1.0, 0.25 * scale / max(step, 1e-300))
        x[0] += k * dx0
        x[1] += k * dx1
        x[2] += k * dx2
        lam = max(lam + k * dl, 1e-12)
    else:
        return math.nan, math.nan, math.nan
    if not (abs(phi - 1.0) < 1e-13 and res < 1e-11 * lam):
        return math.nan, math.nan, math.nan
    for i in range(3):
        F[slot + i] = x[i]
    F[slot + 3] = lam
    return x[0], x[1], x[2]


@njit(cache=True)
def _contact(F, I, P, cu0, cu1, cu2, cl0, cl1, cl2):
    h = P[P_H]
    F[F_CU], F[F_CU + 1], F[F_CU + 2] = cu0, cu1, cu2
    F[F_CL], F[F_CL + 1], F[F_CL + 2] = cl0, cl1, cl2
    pen = (cu2 - cl2) - F[F_Q]
    rate = (pen - F[F_PEN_PREV]) / h
    F[F_PEN_PREV] = pen
    N = P[P_STIFF] * pen + P[P_CDAMP] * rate if pen > 0 else 0.0
    normal = max(0.0, N)
    F[F_NORMAL] = normal
    d0, d1, d2 = cu0 - cl0, cu1 - cl1, cu2 - cl2
    mu = P[P_MU]
    slip_on = P[P_SLIP] != 0.0
    if P[P_HAS_W] == 0.0 or normal <= 0.0:
        hxy = math.hypot(d0, d1)
        ratio = hxy / d2
        s = normal / d2
        if not slip_on or ratio <= mu:
            F[F_FORCE], F[F_FORCE + 1], F[F_FORCE + 2] = d0 * s, d1 * s, normal
            slipping = False
        else:
            k = mu * normal / hxy
            F[F_FORCE], F[F_FORCE + 1], F[F_FORCE + 2] = d0 * k, d1 * k, normal
            slipping = True
        F[F_CONE] = ratio
        F[F_SPIN] = 0.0
    else:
        r0, r1, r2 = F[F_P] - cl0, F[F_P + 1] - cl1, F[F_P + 2] - cl2
        w0, w1, w2 = P[P_W], P[P_W + 1], P[P_W + 2]
        m0, m1, m2 = r1 * w2 - r2 * w1, r2 * w0 - r0 * w2, r0 * w1 - r1 * w0
        a = -(normal * d0 + m1) / d2
        b = (-normal * d1 + m0) / d2
        spin = -(d0 * b - d1 * a + m2)
        n_l = normal - w2
        t_l = math.hypot(-a - w0, -b - w1)
        f0, f1, f2 = -a, -b, normal
        ratio_u = math.hypot(f0, f1) / normal
        ratio_l = t_l / n_l if n_l > 0 else math.inf
        spin_lim = P[P_SPIN_MU] * min(normal, max(n_l, 0.0))
        cone = max(ratio_u, ratio_l)
        F[F_CONE] = cone
        slipping = slip_on and (cone > mu or abs(0.5 * spin) > spin_lim)
        if slipping and ratio_u > mu:  # Coulomb: the tangential force saturates
            k = mu * normal / math.hypot(f0, f1)
            f0, f1 = f0 * k, f1 * k
        F[F_FORCE], F[F_FORCE + 1], F[F_FORCE + 2] = f0, f1, f2
        F[F_SPIN] = 0.5 * spin
    slipping = slipping and normal > 0
    if slipping and I[I_SLIPPING] == 0:
        I[I_SLIP_COUNT] += 1
    I[I_SLIPPING] = 1 if slipping else 0


@njit(cache=True)
def _pots_read(I, P, pots, q0, q1, q2, out):
    g = P[P_POT_GAIN]
    sig = P[P_POT_SIG]
    lsb = P[P_POT_LSB]
    o0, o1, o2 = P[P_POT_OFF], P[P_POT_OFF + 1], P[P_POT_OFF + 2]
    if sig > 0:
        i = I[I_POTS]
        I[I_POTS] = i + 1
        y0 = q0 * g + o0 + sig * pots[i, 0]
        y1 = q1 * g + o1 + sig * pots[i, 1]
        y2 = q2 * g + o2 + sig * pots[i, 2]
    else:
        y0 = q0 * g + o0
        y1 = q1 * g + o1
        y2 = q2 * g + o2
    if lsb > 0:  # Python's round() rounds half to even, as rint does
        y0 = np.rint(y0 / lsb) * lsb
        y1 = np.rint(y1 / lsb) * lsb
        y2 = np.rint(y2 / lsb) * lsb
    out[0], out[1], out[2] = y0, y1, y2


@njit(cache=True)
def _motor(P, j, q, v, voltage, load):
    h = P[P_H]
    vlim, res, fpa, m = P[P_VLIM], P[P_RES], P[P_FPA], P[P_MASS]
    V = voltage if -vlim <= voltage <= vlim else math.copysign(vlim, voltage)
    ext = load - P[P_COULOMB] * math.tanh(v / P[P_STICTION])
    v_new = (v + h / m * (fpa * V / res + ext)) / (1.0 + h * P[P_DAMP] / m)
    i = (V - fpa * v_new) / res
    if abs(i) > P[P_ILIM]:
        i = math.copysign(P[P_ILIM], i)
        v_new = (v + h / m * (fpa * i + ext)) / (1.0 + h * P[P_VISC] / m)
    q_new = q + h * v_new
    lo, hi = P[P_LO + j], P[P_HI + j]
    if q_new < lo:
        q_new, v_new = lo, 0.0
    elif q_new > hi:
        q_new, v_new = hi, 0.0
    return q_new, v_new


@njit(cache=True)
def _sample_wrench(F, I, P, ft, t):
    f0, f1, f2 = F[F_FORCE], F[F_FORCE + 1], F[F_FORCE + 2]
    r0 = F[F_CU] - F[F_Q + 1]
    r1 = F[F_CU + 1] - F[F_Q + 2]
    r2 = F[F_CU + 2] - F[F_Q] - P[P_SENSOR_OFF]
    w = (f0, f1, f2, r1 * f2 - r2 * f1, r2 * f0 - r0 * f2, r0 * f1 - r1 * f0 + F[F_SPIN])
    F[F_TW] = t
    i = I[I_FT]
    I[I_FT] = i + 1
    for k in range(6):
        x = w[k] + P[P_FT_BIAS + k] + P[P_FT_SIG + k] * ft[i, k]
        lim = P[P_FT_LIM + k]
        if x > lim:
            x = lim
        elif x < -lim:
            x = -lim
        F[F_WMEAS + k] = x


@njit(cache=True)
def advance(F, I, P, Q, pots, ft, E, theta, n, events, trace):
    """Up to ``n`` physics steps; returns the number done (fewer when a noise block runs out).

    Parameters
    ----------
    F, I : (N_FLOAT,) float, (N_INT,) int
        The state, updated in place.
    P, Q : (N_PARAM,) float, (N_IPARAM,) int
        The parameters.
    pots, ft : (m, 3), (m', 6) float
        The sensors' noise blocks (read from ``I[I_POTS]``, ``I[I_FT]`` on).
    E, theta : (k, 3) int, (k,) float
        A fitted model's monomial exponents and coefficients (any arrays for other bodies).
    n : int
    events : (>= 3 n, EVENT_WIDTH) float
        The samples to record, in order (``I[I_EVENTS]`` rows), when ``Q[Q_RECORD]``.
    trace : (>= n, TRACE_WIDTH) float
        Per-step truth when ``Q[Q_TRACE]``.
    """
    h = P[P_H]
    ft_every, q_every, pose_every = Q[Q_FT_EVERY], Q[Q_Q_EVERY], Q[Q_POSE_EVERY]
    pots_noisy = P[P_POT_SIG] > 0
    q_servo = np.empty(3)
    volts = np.empty(3)
    ne = 0
    for step in range(n):
        nxt = I[I_STEPS] + 1
        need_f = 1 if nxt % ft_every == 0 else 0
        need_p = (1 + (1 if nxt % q_every == 0 else 0)) if pots_noisy else 0
        if I[I_POTS] + need_p > pots.shape[0] or I[I_FT] + need_f > ft.shape[0]:
            I[I_EVENTS] = ne
            return step
        # 1. grip force loop -> q1 target; servos; motors
        fz = F[F_WMEAS + 2]
        t0 = F[F_TARGET] + h * P[P_FGAIN] * (fz - F[F_GRIP])
        F[F_TARGET] = min(max(t0, P[P_LO]), P[P_HI])
        _pots_read(I, P, pots, F[F_Q], F[F_Q + 1], F[F_Q + 2], q_servo)
        kp, ki, kd, lim = P[P_KP], P[P_KI], P[P_KD], P[P_ILIM_PID]
        for j in range(3):
            y = q_servo[j]
            e = F[F_TARGET + j] - y
            s = F[F_INTEG + j] + e * h
            if s > lim:
                s = lim
            elif s < -lim:
                s = -lim
            F[F_INTEG + j] = s
            u = kp * e + ki * s
            if kd != 0.0 and I[I_HAS_PREV] != 0:
                u -= kd * (y - F[F_PREV + j]) / h
            volts[j] = u
        for j in range(3):
            F[F_PREV + j] = q_servo[j]
        I[I_HAS_PREV] = 1
        qo1, qo2 = F[F_Q + 1], F[F_Q + 2]
        for j in range(3):
            qn, vn = _motor(P, j, F[F_Q + j], F[F_V + j], volts[j], F[F_FORCE + (j + 2) % 3])
            F[F_Q + j] = qn
            F[F_V + j] = vn
        # 2. object motion
        cu0, cu1, cu2 = F[F_CU], F[F_CU + 1], F[F_CU + 2]
        cl0, cl1, cl2 = F[F_CL], F[F_CL + 1], F[F_CL + 2]
        if F[F_NORMAL] > 0.0:
            d0, d1, d2 = cu0 - cl0, cu1 - cl1, cu2 - cl2
            if I[I_SLIPPING] != 0:
                nn = math.hypot(d0, d1)
                if nn < 1e-12:
                    wx, wy = 0.0, 0.0
                else:
                    k = P[P_SLIP_RATE] * (F[F_CONE] - P[P_MU]) * h / nn
                    wx, wy = -d1 * k, d0 * k
            else:
                wx, wy = -(F[F_Q + 2] - qo2) / d2, (F[F_Q + 1] - qo1) / d2
            if wx != 0.0 or wy != 0.0:
                th2 = wx * wx + wy * wy
                if th2 < 1e-16:
                    a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
                else:
                    th = math.sqrt(th2)
                    a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
                E00, E01, E02 = 1.0 - b * wy * wy, b * wx * wy, a * wy
                E10, E11, E12 = b * wx * wy, 1.0 - b * wx * wx, -a * wx
                E20, E21, E22 = -a * wy, a * wx, 1.0 - b * th2
                R = F[F_R:F_R + 9].copy()
                for c in range(3):
                    F[F_R + c] = E00 * R[c] + E01 * R[3 + c] + E02 * R[6 + c]
                    F[F_R + 3 + c] = E10 * R[c] + E11 * R[3 + c] + E12 * R[6 + c]
                    F[F_R + 6 + c] = E20 * R[c] + E21 * R[3 + c] + E22 * R[6 + c]
                z0, z1, z2 = F[F_R + 6], F[F_R + 7], F[F_R + 8]
                kind = P[P_KIND]
                if kind == 0.0:
                    s0, s1, s2 = _ellipsoid_support(P, z0, z1, z2)
                elif kind == 1.0:
                    s0, s1, s2 = _superquadric_support(P, F, z0, z1, z2)
                else:
                    s0, s1, s2 = _gauge_support(P, F, E, theta, z0, z1, z2, F_XU)
                if s0 != s0:  # Newton did not settle: the state is lost, the run stops
                    I[I_FAIL] = 1
                    I[I_EVENTS] = ne
                    return step
                su0 = F[F_R] * s0 + F[F_R + 1] * s1 + F[F_R + 2] * s2
                su1 = F[F_R + 3] * s0 + F[F_R + 4] * s1 + F[F_R + 5] * s2
                su2 = F[F_R + 6] * s0 + F[F_R + 7] * s1 + F[F_R + 8] * s2
                if kind == 0.0:
                    s0, s1, s2 = _ellipsoid_support(P, -z0, -z1, -z2)
                elif kind == 1.0:  # centrally symmetric: s(-n) = -s(n)
                    s0, s1, s2 = -s0, -s1, -s2
                else:
                    s0, s1, s2 = _gauge_support(P, F, E, theta, -z0, -z1, -z2, F_XL)
                    if s0 != s0:
                        I[I_FAIL] = 1
                        I[I_EVENTS] = ne
                        return step
                sl0 = F[F_R] * s0 + F[F_R + 1] * s1 + F[F_R + 2] * s2
                sl1 = F[F_R + 3] * s0 + F[F_R + 4] * s1 + F[F_R + 5] * s2
                sl2 = F[F_R + 6] * s0 + F[F_R + 7] * s1 + F[F_R + 8] * s2
                p0, p1, p2 = F[F_P], F[F_P + 1], F[F_P + 2]
                b0 = 0.5 * (p0 - cl0 - sl0)
                b1 = 0.5 * (p1 - cl1 - sl1)
                b2 = 0.5 * (p2 - cl2 - sl2)
                dp0 = wy * b2 - 0.0 * b1
                dp1 = 0.0 * b0 - wx * b2
                px, py = p0 + dp0, p1 + dp1
                pz = -sl2
                F[F_P], F[F_P + 1], F[F_P + 2] = px, py, pz
                cu0, cu1, cu2 = px + su0, py + su1, pz + su2
                cl0, cl1, cl2 = px + sl0, py + sl1, 0.0
        I[I_STEPS] = nxt
        t = nxt * h
        # 3. contact force
        _contact(F, I, P, cu0, cu1, cu2, cl0, cl1, cl2)
        # 4. sensors
        if need_f:
            _sample_wrench(F, I, P, ft, t)
            if Q[Q_RECORD]:
                events[ne, 0] = 0.0
                events[ne, 1] = t
                for k in range(6):
                    events[ne, 2 + k] = F[F_WMEAS + k]
                ne += 1
        if nxt % q_every == 0:
            F[F_TQ] = t
            _pots_read(I, P, pots, F[F_Q], F[F_Q + 1], F[F_Q + 2], q_servo)
            for k in range(3):
                F[F_QMEAS + k] = q_servo[k]
            if Q[Q_RECORD]:
                events[ne, 0] = 1.0
                events[ne, 1] = t
                for k in range(3):
                    events[ne, 2 + k] = q_servo[k]
                    events[ne, 5 + k] = F[F_V + k]
                ne += 1
        if Q[Q_RECORD] and nxt % pose_every == 0:
            events[ne, 0] = 2.0
            events[ne, 1] = t
            for k in range(3):
                events[ne, 2 + k] = F[F_P + k]
            for k in range(9):
                events[ne, 5 + k] = F[F_R + k]
            ne += 1
        if Q[Q_TRACE]:
            trace[step, 0] = t
            for k in range(3):
                trace[step, 1 + k] = F[F_Q + k]
                trace[step, 13 + k] = F[F_P + k]
                trace[step, 16 + k] = F[F_CL + k]
                trace[step, 19 + k] = F[F_CU + k]
            for k in range(9):
                trace[step, 4 + k] = F[F_R + k]
            trace[step, 22] = float(I[I_SLIPPING])
    I[I_EVENTS] = ne
    return n
