"""Closed-form flows of the sphere's triangular rolling system (the paper's eqs. 10-12, corrected).

State of the lower contact on a (rotated) sphere chart: ``s = (x, y, u, v, psi)``, the layout
of :mod:`dexroll.kinematics.contact_state`: (x, y) the contact point on the lower finger, u the
longitude, v the latitude of the contact point on the sphere in the chart, psi the angle between
the finger's and the sphere's contact frames.
After the static feedback of Proposition 1 (errata 2) the two input fields are

    g1 (w1 = 1): u' = 1, v' = 0, psi' = sin v, x' = R cos v cos psi, y' = -R cos v sin psi
    g2 (w2 = 1): u' = 0, v' = 1, psi' = 0,     x' = -R sin psi,      y' = -R cos psi

(derived, with the sign checks, in ``docs/kinematics.md``; its errata list the paper's slips),
with the object's angular velocity in B ``Ox = cos v sin psi w1 + cos psi w2``,
``Oy = cos v cos psi w1 - sin psi w2``, ``Oz = 0``.  Writing ``Z = x + i y`` the flows are

    g1: u0 + t, v0, psi0 + t sin v0, Z0 + R cos v0 e^{-i psi0} t E(-t sin v0)
    g2: u0, v0 + t, psi0, Z0 - i R t e^{-i psi0}

with ``E(z) = int_0^1 e^{i z s} ds = e^{iz/2} sinc(z/2)`` (stable at z = 0).

The orientation is ``R_BO = C(psi) F(u, v)^T Q^T`` with ``F`` the chart frame
``[x_o, y_o, n_o]`` and ``Q`` the rotation of the chart in O (chart 0 of the paper: Q = I).
This is smooth for all (u, v, psi), past the poles too, so composed flows are physical motions.

Two implementations of the same formulas: :func:`endpoint_jacobian` is scalar, pure Python
(the solver's inner loop: a 7-segment endpoint with its full Jacobian costs ~20 us), and
:func:`sample_segments` is vectorized numpy (dense sampling of a solved plan). The tests check
each against the other, the Jacobian against finite differences, and the motion against the
chart-free rollout. Every function takes and returns states (and tangents) in the layout
above. The scalar kernels write the complex formulas out in real parts: in pure Python that
is about 1.6 times as fast as Python's complex numbers (7.4 -> 4.9 us for a 7-segment
endpoint, 24 -> 15 us with its Jacobian).
"""

from __future__ import annotations

import math

import numpy as np

from dexroll.kinematics.contact_state import PSI, U, V, pack

__all__ = [
    "chart_for",
    "chart_frame",
    "endpoint",
    "endpoint_jacobian",
    "orientation",
    "omega_from_tangent",
    "sample_segments",
    "segment_ends",
    "state_from_pose",
]


# ---------------------------------------------------------------- frames and charts
def chart_frame(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Chart frame ``F = [x_o, y_o, n_o]`` (columns) of the unit sphere at (u, v).

    Parameters
    ----------
    u, v : (n,) float

    Returns
    -------
    (n, 3, 3) float
    """
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    cu, su, cv, sv = np.cos(u), np.sin(u), np.cos(v), np.sin(v)
    z = np.zeros_like(u)
    x_o = np.stack([-su, cu, z], -1)
    y_o = np.stack([-sv * cu, -sv * su, cv], -1)
    n_o = np.stack([cv * cu, cv * su, sv], -1)
    return np.stack([x_o, y_o, n_o], -1)


def _c_psi(psi: np.ndarray) -> np.ndarray:
    """``C(psi)`` (n, 3, 3): columns ``cos e_x - sin e_y, -sin e_x - cos e_y, -e_z``."""
    c, s = np.cos(psi), np.sin(psi)
    z = np.zeros_like(c)
    o = np.ones_like(c)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([-s, -c, z], -1), np.stack([z, z, -o], -1)], -1
    )


def orientation(state: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Object orientation ``R_BO = C(psi) F(u, v)^T Q^T``.

    Parameters
    ----------
    state : (n, 5) float
        States (x, y, u, v, psi); x, y are not used.
    Q : (3, 3) float
        The chart's rotation in O.

    Returns
    -------
    (n, 3, 3) float
    """
    state = np.atleast_2d(np.asarray(state, float))
    F = chart_frame(state[:, U], state[:, V])
    return _c_psi(state[:, PSI]) @ np.swapaxes(F, -1, -2) @ np.asarray(Q, float).T


def state_from_pose(R: np.ndarray, xy: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Chart state ``(x, y, u, v, psi)`` of the orientation R with lower contact at xy.

    The sphere's contact point has outward normal ``R^T (-e_z)`` in O. Principal values:
    u, psi in (-pi, pi], v in [-pi/2, pi/2].

    Parameters
    ----------
    R : (3, 3) float
    xy : (2,) float
    Q : (3, 3) float

    Returns
    -------
    (5,) float
    """
    R = np.asarray(R, float)
    Q = np.asarray(Q, float)
    n = Q.T @ (-R[2])  # contact normal in chart coordinates: Q^T R^T (-e_z)
    u = math.atan2(n[1], n[0])
    v = math.asin(max(-1.0, min(1.0, n[2])))
    x_b = R @ Q @ np.array([-math.sin(u), math.cos(u), 0.0])  # = C(psi) e_x
    psi = math.atan2(-x_b[1], x_b[0])
    return pack(np.asarray(xy, float)[:2], [u, v], psi)


def chart_for(n_start: np.ndarray, n_goal: np.ndarray) -> tuple[np.ndarray, float]:
    """A chart with both contact points on its equator, the start at longitude 0.

    Parameters
    ----------
    n_start, n_goal : (3,) float
        Unit contact normals on the sphere, in O.

    Returns
    -------
    Q : (3, 3) float
        Chart rotation: ``Q e_x = n_start``, ``Q e_z`` normal to both points.
    du : float
        Longitude of the goal point in that chart, in [0, pi].
    """
    a = np.asarray(n_start, float)
    a = a / np.linalg.norm(a)
    b = np.asarray(n_goal, float)
    k = np.cross(a, b)
    s = np.linalg.norm(k)
    if s < 1e-9:  # same or antipodal points: any great circle through them
        helper = np.eye(3)[int(np.argmin(np.abs(a)))]
        k = np.cross(a, helper)
        s = np.linalg.norm(k)
    k = k / s
    e2 = np.cross(k, a)
    Q = np.stack([a, e2, k], -1)
    du = math.atan2(float(b @ e2), float(b @ a))
    return Q, du


def omega_from_tangent(state, tangent) -> tuple[float, float, float]:
    """Angular velocity in B of a state tangent.

    ``Ox = sin psi cos v du + cos psi dv``, ``Oy = cos psi cos v du - sin psi dv``,
    ``Oz = sin v du - dpsi`` (the feedback of Prop. 1 plus the spin, ``dR/dpsi = -[e_z]x R``).

    Parameters
    ----------
    state, tangent : (5,) float
        A state (x, y, u, v, psi) and a tangent there (dx, dy, du, dv, dpsi; dx, dy unused).
    """
    v, psi = state[V], state[PSI]
    du, dv, dpsi = tangent[U], tangent[V], tangent[PSI]
    cp, sp, cv, sv = math.cos(psi), math.sin(psi), math.cos(v), math.sin(v)
    return (sp * cv * du + cp * dv, cp * cv * du - sp * dv, sv * du - dpsi)


# ---------------------------------------------------------------- scalar kernels
def _E(z: float) -> tuple[float, float]:
    """``int_0^1 e^{i z s} ds`` as (real, imaginary) parts (series for small |z|)."""
    if abs(z) < 0.05:
        z2 = z * z
        return (1.0 - z2 / 6.0 + z2 * z2 / 120.0,
                z / 2.0 - z * z2 / 24.0 + z * z2 * z2 / 720.0)
    return math.sin(z) / z, (1.0 - math.cos(z)) / z


def _EH(z: float) -> tuple[float, float, float, float]:
    """``int_0^1 e^{i z s} ds`` and ``int_0^1 s e^{i z s} ds``, (real, imaginary) parts each."""
    if abs(z) < 0.05:
        z2 = z * z
        return (1.0 - z2 / 6.0 + z2 * z2 / 120.0,
                z / 2.0 - z * z2 / 24.0 + z * z2 * z2 / 720.0,
                0.5 - z2 / 8.0 + z2 * z2 / 144.0,
                z / 3.0 - z * z2 / 30.0 + z * z2 * z2 / 840.0)
    c, s = math.cos(z), math.sin(z)
    z2 = z * z
    return s / z, (1.0 - c) / z, (z * s + c - 1.0) / z2, (s - z * c) / z2


def endpoint(s0, durations, radius: float = 1.0) -> tuple:
    """Final state of alternating g1, g2, g1, ... flows (no Jacobian).

    Parameters
    ----------
    s0 : (5,) float
        Start state (x, y, u, v, psi).
    durations : sequence of float
        Signed durations; segment k uses g1 when k is even, g2 when odd.
    radius : float

    Returns
    -------
    tuple (x, y, u, v, psi)
    """
    x, y, u, v, psi = s0
    if isinstance(durations, np.ndarray):
        durations = durations.tolist()
    for k, t in enumerate(durations):
        c, s = math.cos(psi), math.sin(psi)
        if k % 2 == 0:
            sv = math.sin(v)
            er, ei = _E(-sv * t)
            a = radius * math.cos(v) * t
            x += a * (c * er + s * ei)
            y += a * (c * ei - s * er)
            u += t
            psi += t * sv
        else:
            x -= radius * t * s
            y -= radius * t * c
            v += t
    return x, y, u, v, psi


def segment_ends(s0, durations, radius: float = 1.0) -> list[tuple[float, float]]:
    """Contact point (x, y) at the start and at the end of every segment (pure Python)."""
    x, y, _, v, psi = s0
    if isinstance(durations, np.ndarray):
        durations = durations.tolist()
    out = [(x, y)]
    for k, t in enumerate(durations):
        c, s = math.cos(psi), math.sin(psi)
        if k % 2 == 0:
            sv = math.sin(v)
            er, ei = _E(-sv * t)
            a = radius * math.cos(v) * t
            x += a * (c * er + s * ei)
            y += a * (c * ei - s * er)
            psi += t * sv
        else:
            x -= radius * t * s
            y -= radius * t * c
            v += t
        out.append((x, y))
    return out


def endpoint_jacobian(s0, durations, radius: float = 1.0):
    """Final state of the composed flows and its derivatives w.r.t. every duration.

    Forward-mode chain rule through each closed-form flow: the tangent ``d s / d t_k`` is
    created at the end of segment k (the field itself) and pushed through the later flows by
    their exact Jacobians. With ``Z = x + i y`` and ``Z0`` its value at the segment's start:
    in g1, ``dpsi += t cos v dv`` and ``dZ += A dv - i (Z - Z0) dpsi`` with
    ``A = R e^{-i psi0} (-t sin v E(z) - i t^2 cos^2 v H(z))``, ``z = -t sin v``; in g2,
    ``dZ += -i (Z - Z0) dpsi``. Written out in real parts (faster in pure Python than
    Python's complex numbers).

    Parameters
    ----------
    s0 : (5,) float
        Start state (x, y, u, v, psi).
    durations : sequence of float
    radius : float

    Returns
    -------
    state : tuple (x, y, u, v, psi)
    tangents : list of lists (dx, dy, du, dv, dpsi), one per duration
    """
    x, y, u, v, psi = s0
    if isinstance(durations, np.ndarray):
        durations = durations.tolist()
    tangents: list[list] = []
    for k, t in enumerate(durations):
        c, s = math.cos(psi), math.sin(psi)
        if k % 2 == 0:
            sv, cv = math.sin(v), math.cos(v)
            er, ei, hr, hi = _EH(-sv * t)
            q = radius * cv * t
            dx = q * (c * er + s * ei)  # R cos v t e^{-i psi0} E(z)
            dy = q * (c * ei - s * er)
            wr = -sv * t * er + cv * cv * t * t * hi
            wi = -sv * t * ei - cv * cv * t * t * hr
            ar = radius * (c * wr + s * wi)
            ai = radius * (c * wi - s * wr)
            ct = t * cv
            for tg in tangents:
                tv, tp = tg[3], tg[4]
                tg[0] += ar * tv + dy * tp
                tg[1] += ai * tv - dx * tp
                tg[4] = tp + ct * tv
            x += dx
            y += dy
            u += t
            psi += t * sv
            rc = radius * cv
            tangents.append([rc * math.cos(psi), -rc * math.sin(psi), 1.0, 0.0, sv])
        else:
            dx = -radius * t * s
            dy = -radius * t * c
            for tg in tangents:
                tp = tg[4]
                tg[0] += dy * tp
                tg[1] -= dx * tp
            x += dx
            y += dy
            v += t
            tangents.append([-radius * s, -radius * c, 0.0, 1.0, 0.0])
    return (x, y, u, v, psi), tangents


# ---------------------------------------------------------------- vectorized sampling
def sample_segments(s0: np.ndarray, durations: np.ndarray, radius: float, max_step: float):
    """Dense samples of the composed flows, vectorized over the samples of each segment.

    Parameters
    ----------
    s0 : (5,) float
        Start state (x, y, u, v, psi).
    durations : (N,) float
        Signed durations, g1 on even k, g2 on odd k.
    radius : float
    max_step : float
        Largest chart-parameter step between samples (rad); the object turns by at most that.

    Returns
    -------
    tau : (m,) float
        Cumulative |parameter| (the plan's time with unit input speed), starting at 0.
    states : (m, 5) float
    """
    s = np.asarray(s0, float).copy()
    taus = [np.zeros(1)]
    states = [s[None, :].copy()]
    t_acc = 0.0
    for k, T in enumerate(np.asarray(durations, float)):
        n = max(1, int(math.ceil(abs(T) / max_step)))
        t = T * np.arange(1, n + 1) / n
        x0, y0, u0, v0, p0 = s
        if k % 2 == 0:
            sv, cv = math.sin(v0), math.cos(v0)
            h = -0.5 * sv * t
            sinc = np.sinc(h / np.pi)
            ph = p0 - h  # psi0 + t sin v0 / 2
            seg = pack(np.stack([x0 + radius * cv * t * sinc * np.cos(ph),
                                 y0 - radius * cv * t * sinc * np.sin(ph)], -1),
                       np.stack([u0 + t, np.full_like(t, v0)], -1), p0 + t * sv)
        else:
            seg = pack(np.stack([x0 - radius * t * math.sin(p0),
                                 y0 - radius * t * math.cos(p0)], -1),
                       np.stack([np.full_like(t, u0), v0 + t], -1), np.full_like(t, p0))
        taus.append(t_acc + np.abs(t))
        states.append(seg)
        t_acc += abs(T)
        s = seg[-1].copy()
    return np.concatenate(taus), np.concatenate(states)
