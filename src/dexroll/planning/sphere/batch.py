"""Levenberg-Marquardt on many initial guesses at once: eq. (13) vectorized over guesses.

The same closed-form flows and analytic Jacobians as
:func:`~dexroll.planning.sphere.flows.endpoint_jacobian` and
:func:`~dexroll.planning.sphere.problem.residual_jacobian` (the tests check them against each
other), as numpy kernels over a leading axis of G guesses: one batched LM step costs about
what three scalar ones do, whatever G is. :func:`~dexroll.planning.sphere.problem.solve_leg`
races its guesses with it; a guess whose residual drops below a loose tolerance is finished by
the scalar LM (:func:`~dexroll.planning.lm.min_norm_lm`, to ``TOL``) and checked against the
box. States are in the layout of :mod:`dexroll.kinematics.contact_state`.
"""

from __future__ import annotations

import numpy as np

from dexroll.geometry.rotations import log_so3
from dexroll.kinematics.contact_state import PSI, STATE_SIZE, XY, U, V, X, Y
from dexroll.planning.lm import MARQUARDT, cap_step

__all__ = ["batch_endpoint_jacobian", "batch_residual", "batch_residual_jacobian", "batch_lm"]


def _E(z):
    """``int_0^1 e^{i z s} ds = e^{iz/2} sinc(z/2)`` for an array z."""
    return np.exp(0.5j * z) * np.sinc(z / (2.0 * np.pi))


def _H(z):
    """``int_0^1 s e^{i z s} ds`` for an array z (series for small |z|)."""
    small = np.abs(z) < 0.05
    zs = np.where(small, 1.0, z)
    c, s = np.cos(zs), np.sin(zs)
    z2s = zs * zs
    big = ((zs * s + c - 1.0) + 1j * (s - zs * c)) / z2s
    z2 = z * z
    ser = (0.5 - z2 / 8.0 + z2 * z2 / 144.0) + 1j * (z / 3.0 - z * z2 / 30.0 + z * z2 * z2 / 840.0)
    return np.where(small, ser, big)


def batch_endpoint_jacobian(s0, T: np.ndarray, jacobian: bool = True):
    """Final states of alternating g1, g2 flows for G duration vectors, with tangents.

    The contact point is a complex array ``Z = x + i y`` inside (an internal form, split into
    x, y once, on return): one numpy call on a complex array does what several on real parts
    would, and the calls' overhead is the cost at these sizes (64 starts of 7 segments:
    344 us, 387 us written out in real parts).

    Parameters
    ----------
    s0 : (5,) float
        Start state (x, y, u, v, psi).
    T : (G, N) float
        Signed durations, g1 on even k.
    jacobian : bool

    Returns
    -------
    S : (G, 5) float
        Final states.
    dS : (G, 5, N) float or None
        Their derivatives w.r.t. the durations (rows in the state's layout).
    """
    T = np.asarray(T, float)
    G, N = T.shape
    u = np.full(G, float(s0[U]))
    v = np.full(G, float(s0[V]))
    psi = np.full(G, float(s0[PSI]))
    Z = np.full(G, complex(s0[X], s0[Y]))
    if jacobian:
        Tu = np.zeros((G, N))
        Tv = np.zeros((G, N))
        Tp = np.zeros((G, N))
        TZ = np.zeros((G, N), complex)
    for k in range(N):
        t = T[:, k]
        e0 = np.exp(-1j * psi)
        if k % 2 == 0:
            sv, cv = np.sin(v), np.cos(v)
            z = -sv * t
            Ez = _E(z)
            dZ = cv * t * e0 * Ez
            if jacobian and k:
                A = e0 * (-sv * t * Ez - 1j * cv * cv * t * t * _H(z))
                B = -1j * dZ
                TZ[:, :k] += A[:, None] * Tv[:, :k] + B[:, None] * Tp[:, :k]
                Tp[:, :k] += (t * cv)[:, None] * Tv[:, :k]
            u = u + t
            psi = psi + t * sv
            Z = Z + dZ
            if jacobian:
                Tu[:, k] = 1.0
                Tp[:, k] = sv
                TZ[:, k] = cv * np.exp(-1j * psi)
        else:
            dZ = -1j * t * e0
            if jacobian and k:
                TZ[:, :k] += (-1j * dZ)[:, None] * Tp[:, :k]
            v = v + t
            Z = Z + dZ
            if jacobian:
                Tv[:, k] = 1.0
                TZ[:, k] = -1j * e0
    S = np.empty((G, STATE_SIZE))
    S[:, X], S[:, Y], S[:, U], S[:, V], S[:, PSI] = Z.real, Z.imag, u, v, psi
    if not jacobian:
        return S, None
    dS = np.empty((G, STATE_SIZE, N))
    dS[:, X], dS[:, Y], dS[:, U], dS[:, V], dS[:, PSI] = TZ.real, TZ.imag, Tu, Tv, Tp
    return S, dS


def _rotation_log(u, v, psi, Gm):
    """Rotation vectors (G, 3) of ``E = C(psi) F(u, v)^T G`` for the problem's ``G`` (3, 3)."""
    cu, su, cv, sv = np.cos(u), np.sin(u), np.cos(v), np.sin(v)
    g0, g1, g2 = Gm
    M0 = np.outer(-su, g0) + np.outer(cu, g1)  # x_o^T G
    M1 = np.outer(-sv * cu, g0) + np.outer(-sv * su, g1) + np.outer(cv, g2)  # y_o^T G
    M2 = np.outer(cv * cu, g0) + np.outer(cv * su, g1) + np.outer(sv, g2)  # n_o^T G
    cp, sp = np.cos(psi)[:, None], np.sin(psi)[:, None]
    E0 = cp * M0 - sp * M1
    E1 = -sp * M0 - cp * M1
    E2 = -M2
    tr = E0[:, 0] + E1[:, 1] + E2[:, 2]
    th = np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
    far = th > np.pi - 1e-3
    ths = np.where((th < 1e-4) | far, 1.0, th)
    k = np.where(th < 1e-4, 0.5 + th * th / 12.0, 0.5 * ths / np.sin(ths))
    w = np.column_stack([E2[:, 1] - E1[:, 2], E0[:, 2] - E2[:, 0], E1[:, 0] - E0[:, 1]])
    w *= k[:, None]
    if far.any():  # near pi: the robust (quaternion) logarithm on those rows
        E = np.stack([E0[far], E1[far], E2[far]], 1)
        w[far] = log_so3(E)
    return w


def batch_residual(prob, T: np.ndarray):
    """Residuals (G, 5) of eq. (13) for G duration vectors ``T (G, N)`` (no Jacobian)."""
    S, _ = batch_endpoint_jacobian(prob.s0, T, jacobian=False)
    w = _rotation_log(S[:, U], S[:, V], S[:, PSI], np.asarray(prob.G, float))
    return np.column_stack([w, S[:, X] - prob.xy_goal[0], S[:, Y] - prob.xy_goal[1]])


def batch_residual_jacobian(prob, T: np.ndarray):
    """Residuals (G, 5) and Jacobians (G, 5, N) of eq. (13) (see ``residual_jacobian``)."""
    S, dS = batch_endpoint_jacobian(prob.s0, T)
    u, v, psi = S[:, U], S[:, V], S[:, PSI]
    Tu, Tv, Tp = dS[:, U], dS[:, V], dS[:, PSI]
    w = _rotation_log(u, v, psi, np.asarray(prob.G, float))
    th = np.linalg.norm(w, axis=1)
    ths = np.where((th < 1e-4) | (th > 3.0), 1.0, th)
    b = 1.0 / (ths * ths) - (1.0 + np.cos(ths)) / (2.0 * ths * np.sin(ths))
    b = np.where(th < 1e-4, 1.0 / 12.0, np.where(th > 3.0, 0.0, b))
    x, y, zz = w[:, 0], w[:, 1], w[:, 2]
    Ji = np.empty((len(u), 3, 3))
    Ji[:, 0, 0] = 1.0 - b * (y * y + zz * zz)
    Ji[:, 0, 1] = 0.5 * zz + b * x * y
    Ji[:, 0, 2] = -0.5 * y + b * x * zz
    Ji[:, 1, 0] = -0.5 * zz + b * x * y
    Ji[:, 1, 1] = 1.0 - b * (x * x + zz * zz)
    Ji[:, 1, 2] = 0.5 * x + b * y * zz
    Ji[:, 2, 0] = 0.5 * y + b * x * zz
    Ji[:, 2, 1] = -0.5 * x + b * y * zz
    Ji[:, 2, 2] = 1.0 - b * (x * x + y * y)
    cp, sp, cv, sv = np.cos(psi), np.sin(psi), np.cos(v), np.sin(v)
    O = np.stack([(sp * cv)[:, None] * Tu + cp[:, None] * Tv,
                  (cp * cv)[:, None] * Tu - sp[:, None] * Tv,
                  sv[:, None] * Tu - Tp], 1)  # (G, 3, N)
    J = np.concatenate([Ji @ O, dS[:, XY]], 1)
    return np.column_stack([w, S[:, X] - prob.xy_goal[0], S[:, Y] - prob.xy_goal[1]]), J


def batch_lm(prob, P0: np.ndarray, steps: int, scale=None, max_step: float = 1.0,
             damping=MARQUARDT):
    """``steps`` batched minimum-norm LM steps from every row of P0 (G, N) (one trial per step).

    Not :func:`~dexroll.planning.lm.min_norm_lm` run G times: every step is one damped trial
    for all rows at once (a rejected row keeps its point and raises its damping; no inner
    retries, no stopping rule), which is what makes the batch cheap. The damping
    (:class:`~dexroll.planning.lm.Damping`) and the step cap
    (:func:`~dexroll.planning.lm.cap_step`) are the scalar solver's.

    A generator: yields ``(P, f)`` after every step, P (G, N) the current points and f (G,)
    their residual norms (the caller may stop early, e.g. when a row has converged). With
    ``scale`` (N,) the unknowns are amplitudes ``a``, durations ``t = scale * a``.
    """
    P = np.array(P0, float)
    G = P.shape[0]
    lam = np.full(G, damping.lam0)
    sc = None if scale is None else np.asarray(scale, float)

    def rj(pts):
        if sc is None:
            return batch_residual_jacobian(prob, pts)
        r, J = batch_residual_jacobian(prob, pts * sc)
        return r, J * sc

    r, J = rj(P)
    f = np.einsum("gi,gi->g", r, r)
    eye = np.eye(5)
    for _ in range(steps):
        A = J @ np.swapaxes(J, 1, 2)
        A = A + (damping.diagonal(A) * lam[:, None])[:, :, None] * eye
        y = np.linalg.solve(A, -r[:, :, None])
        Pn = P + cap_step((np.swapaxes(J, 1, 2) @ y)[:, :, 0], max_step)
        rn, Jn = rj(Pn)
        fn = np.einsum("gi,gi->g", rn, rn)
        ok = fn < f
        P[ok], r[ok], J[ok], f[ok] = Pn[ok], rn[ok], Jn[ok], fn[ok]
        lam = damping.update(lam, ok)
        yield P, np.sqrt(f)
