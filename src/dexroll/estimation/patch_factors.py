"""Factors of the surface-patch graph: contacts on a patch, continuity between neighbours,
convexity of each patch.

A patch ``j`` is a piece of the object's surface over a fixed anchor frame in O: origin
``o_j``, axes ``E_j = (t1, t2, n)`` (``n`` the outward normal at the anchor). In the
anchor's coordinates scaled by the length ``L`` (``y = E_j^T (x - o_j) / L = (u, v, w)``)
the surface is the height field

    w = f(u, v) = p0 + p1 u + p2 v - (p3 u^2 + 2 p4 u v + p5 v^2) / 2,

with the 6 dimensionless parameters ``p`` (height, slopes, and the curvature matrix
``K = [[p3, p4], [p4, p5]]`` times ``L``: a sphere of radius ``r`` has ``K = (L / r) I``).
The patch's outward normal at ``(u, v)`` is ``N = (-f_u, -f_v, 1) / s``, ``s = sqrt(1 + f_u^2
+ f_v^2)``; the patch is convex where ``K`` is positive definite.

* :func:`patch_contact_error`: contacts ``c`` (in a keyframe's hand frame) and the object's
  outward normals ``u_B`` there, at ``x = X c`` in O (``X = T_O_B``):
  ``e_d = L (w - f) / s / sigma_d`` (the distance from the patch to first order) and
  ``e_n = (N - E^T R_X u_B) / sigma_n``, Huber-scaled per contact as in :mod:`.factors`.
* :func:`patch_continuity_error`: the point of patch ``i`` at fixed coordinates
  ``(u0, v0)`` (towards patch ``j``) lies on patch ``j`` and the two normals agree there:
  ``(w_j - f_j(u_j, v_j)) L / sigma_s`` and ``(E_j^T E_i N_i - N_j) / sigma_sn``.
* :func:`patch_curvature_factor`: neighbouring patches' curvature matrices agree, once
  carried into the same tangent axes (a smoothness prior at the scale of the cells).
* :func:`patch_convexity_error`: a hinge on the smallest eigenvalue of ``K``,
  ``max(0, margin - lambda_min) / sigma`` with ``lambda_min = (p3 + p5) / 2 -
  sqrt(((p3 - p5) / 2)^2 + p4^2 + eps^2)`` (``eps`` keeps it differentiable at a sphere):
  a barrier in the graph, so convexity holds during the fit, not by a correction after it.

Jacobians are analytic (tested against ``gtsam.utils.numerical_derivative``); the contact
and continuity errors and their Jacobians are compiled kernels (numba, one contact at a time:
numpy's per-call overhead on arrays of a few contacts was 97 % of their cost, and they were
70 % of the patch graph's time); the gtsam wrappers are thin ``CustomFactor``s, as in
:mod:`.factors`.
"""

from __future__ import annotations

import math

import numpy as np

from dexroll.estimation.factors import ContactNoise, huber_scale, point_columns
from dexroll.geometry.jit import njit

HINGE_EPS = 1e-3  # smoothing of lambda_min's square root (dimensionless curvature)


def height_jet(p: np.ndarray, u: np.ndarray, v: np.ndarray):
    """The height field and its derivatives at coordinates ``u, v (n,)``.

    Returns
    -------
    f, fu, fv : (n,) float
        Height and slopes.
    df_dp, dfu_dp, dfv_dp : (n, 6) float
        Their derivatives with respect to ``p``.
    """
    n = len(u)
    f = p[0] + p[1] * u + p[2] * v - 0.5 * (p[3] * u * u + 2 * p[4] * u * v + p[5] * v * v)
    fu = p[1] - (p[3] * u + p[4] * v)
    fv = p[2] - (p[4] * u + p[5] * v)
    one, zero = np.ones(n), np.zeros(n)
    df = np.stack([one, u, v, -0.5 * u * u, -u * v, -0.5 * v * v], 1)
    dfu = np.stack([zero, one, zero, -u, -v, zero], 1)
    dfv = np.stack([zero, zero, one, zero, -u, -v], 1)
    return f, fu, fv, df, dfu, dfv


@njit(cache=True)
def _contact_kernel(R, t, p, origin, E, points, normals, dpoints, length, sigma_d, sigma_n,
                    huber, jac):
    """Compiled :func:`patch_contact_error` (the same maths, one contact at a time).

    ``dpoints (m, 3, K)``; returns ``e (4 m,)``, ``J_pose (4 m, 6)``, ``J_p (4 m, 6)``,
    ``J_c (4 m, K)`` (the Jacobians zero-sized unless ``jac``).
    """
    m = points.shape[0]
    K = dpoints.shape[2]
    rows = 4 * m if jac else 0
    e = np.empty(4 * m)
    J_pose = np.zeros((rows, 6))
    J_p = np.zeros((rows, 6))
    J_c = np.zeros((rows, K))
    M = E.T @ R  # E^T R
    A = M / length  # dy/dx
    kd = length / sigma_d
    p3, p4, p5 = p[3], p[4], p[5]
    r = np.empty(4)
    W = np.empty((4, 4))  # de/dr
    dr_dy = np.zeros((4, 3))
    dy_dxi = np.empty((3, 6))
    dr_dxi = np.empty((4, 6))
    dr_dp = np.empty((4, 6))
    df = np.empty(6)
    dfu = np.empty(6)
    dfv = np.empty(6)
    ds_dp = np.empty(6)
    for i in range(m):
        c0, c1, c2 = points[i, 0], points[i, 1], points[i, 2]
        x0 = R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2 + t[0] - origin[0]
        x1 = R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2 + t[1] - origin[1]
        x2 = R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2 + t[2] - origin[2]
        u = (E[0, 0] * x0 + E[1, 0] * x1 + E[2, 0] * x2) / length
        v = (E[0, 1] * x0 + E[1, 1] * x1 + E[2, 1] * x2) / length
        w = (E[0, 2] * x0 + E[1, 2] * x1 + E[2, 2] * x2) / length
        f = p[0] + p[1] * u + p[2] * v - 0.5 * (p3 * u * u + 2 * p4 * u * v + p5 * v * v)
        fu = p[1] - (p3 * u + p4 * v)
        fv = p[2] - (p4 * u + p5 * v)
        s = np.sqrt(1.0 + fu * fu + fv * fv)
        N0, N1, N2 = -fu / s, -fv / s, 1.0 / s
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        m0 = M[0, 0] * n0 + M[0, 1] * n1 + M[0, 2] * n2
        m1 = M[1, 0] * n0 + M[1, 1] * n1 + M[1, 2] * n2
        m2 = M[2, 0] * n0 + M[2, 1] * n1 + M[2, 2] * n2
        D = w - f
        r[0] = kd * D / s
        r[1] = (N0 - m0) / sigma_n
        r[2] = (N1 - m1) / sigma_n
        r[3] = (N2 - m2) / sigma_n
        fh = huber_scale(r, huber, W)
        for a in range(4):
            e[4 * i + a] = fh * r[a]
        if not jac:
            continue
        # the height term and the normal in (u, v, w)
        ds_du = (-fu * p3 - fv * p4) / s
        ds_dv = (-fu * p4 - fv * p5) / s
        dr_dy[0, 0] = kd * (-fu / s - D / (s * s) * ds_du)
        dr_dy[0, 1] = kd * (-fv / s - D / (s * s) * ds_dv)
        dr_dy[0, 2] = kd / s
        dr_dy[1, 0] = (p3 / s - N0 * ds_du / s) / sigma_n
        dr_dy[1, 1] = (p4 / s - N0 * ds_dv / s) / sigma_n
        dr_dy[2, 0] = (p4 / s - N1 * ds_du / s) / sigma_n
        dr_dy[2, 1] = (p5 / s - N1 * ds_dv / s) / sigma_n
        dr_dy[3, 0] = -N2 * ds_du / s / sigma_n
        dr_dy[3, 1] = -N2 * ds_dv / s / sigma_n
        # y(X exp(xi)): dy = A (-[c]x omega + v)
        for a in range(3):
            dy_dxi[a, 0] = A[a, 2] * c1 - A[a, 1] * c2  # -(A [c]x)[a, 0]
            dy_dxi[a, 1] = A[a, 0] * c2 - A[a, 2] * c0
            dy_dxi[a, 2] = A[a, 1] * c0 - A[a, 0] * c1
            dy_dxi[a, 3] = A[a, 0]
            dy_dxi[a, 4] = A[a, 1]
            dy_dxi[a, 5] = A[a, 2]
        for a in range(4):
            for b in range(6):
                dr_dxi[a, b] = dr_dy[a, 0] * dy_dxi[0, b] + dr_dy[a, 1] * dy_dxi[1, b] + \
                    dr_dy[a, 2] * dy_dxi[2, b]
        # the normal term: -m, dm/domega = -M [n]x
        for a in range(3):
            dr_dxi[a + 1, 0] += (M[a, 1] * n2 - M[a, 2] * n1) / sigma_n
            dr_dxi[a + 1, 1] += (M[a, 2] * n0 - M[a, 0] * n2) / sigma_n
            dr_dxi[a + 1, 2] += (M[a, 0] * n1 - M[a, 1] * n0) / sigma_n
        df[0], df[1], df[2] = 1.0, u, v
        df[3], df[4], df[5] = -0.5 * u * u, -u * v, -0.5 * v * v
        dfu[0], dfu[1], dfu[2], dfu[3], dfu[4], dfu[5] = 0.0, 1.0, 0.0, -u, -v, 0.0
        dfv[0], dfv[1], dfv[2], dfv[3], dfv[4], dfv[5] = 0.0, 0.0, 1.0, 0.0, -u, -v
        for b in range(6):
            ds_dp[b] = (fu * dfu[b] + fv * dfv[b]) / s
            dr_dp[0, b] = kd * (-df[b] / s - D / (s * s) * ds_dp[b])
            dr_dp[1, b] = (-dfu[b] / s - N0 * ds_dp[b] / s) / sigma_n
            dr_dp[2, b] = (-dfv[b] / s - N1 * ds_dp[b] / s) / sigma_n
            dr_dp[3, b] = -N2 * ds_dp[b] / s / sigma_n
        for a in range(4):
            for b in range(6):
                acc_x = 0.0
                acc_p = 0.0
                for g in range(4):
                    acc_x += W[a, g] * dr_dxi[g, b]
                    acc_p += W[a, g] * dr_dp[g, b]
                J_pose[4 * i + a, b] = acc_x
                J_p[4 * i + a, b] = acc_p
            for k in range(K):
                acc = 0.0
                for g in range(4):
                    dr_dc = 0.0
                    for h in range(3):
                        dy_dc = A[h, 0] * dpoints[i, 0, k] + A[h, 1] * dpoints[i, 1, k] + \
                            A[h, 2] * dpoints[i, 2, k]
                        dr_dc += dr_dy[g, h] * dy_dc
                    acc += W[a, g] * dr_dc
                J_c[4 * i + a, k] = acc
    return e, J_pose, J_p, J_c


@njit(cache=True)
def _jet_at(p, u, v):
    """At one point: ``f, fu, fv, N (3,), dN_duv (3, 2), dN_dp (3, 6), df_dp (6,)``."""
    f = p[0] + p[1] * u + p[2] * v - 0.5 * (p[3] * u * u + 2 * p[4] * u * v + p[5] * v * v)
    fu = p[1] - (p[3] * u + p[4] * v)
    fv = p[2] - (p[4] * u + p[5] * v)
    s = np.sqrt(1.0 + fu * fu + fv * fv)
    N = np.array([-fu / s, -fv / s, 1.0 / s])
    ds_du = (-fu * p[3] - fv * p[4]) / s
    ds_dv = (-fu * p[4] - fv * p[5]) / s
    dN_duv = np.empty((3, 2))
    dN_duv[0, 0], dN_duv[0, 1] = p[3] / s, p[4] / s
    dN_duv[1, 0], dN_duv[1, 1] = p[4] / s, p[5] / s
    dN_duv[2, 0], dN_duv[2, 1] = 0.0, 0.0
    for a in range(3):
        dN_duv[a, 0] -= N[a] * ds_du / s
        dN_duv[a, 1] -= N[a] * ds_dv / s
    df = np.array([1.0, u, v, -0.5 * u * u, -u * v, -0.5 * v * v])
    dfu = np.array([0.0, 1.0, 0.0, -u, -v, 0.0])
    dfv = np.array([0.0, 0.0, 1.0, 0.0, -u, -v])
    ds_dp = (fu * dfu + fv * dfv) / s
    dN_dp = np.empty((3, 6))
    for b in range(6):
        dN_dp[0, b] = -dfu[b] / s - N[0] * ds_dp[b] / s
        dN_dp[1, b] = -dfv[b] / s - N[1] * ds_dp[b] / s
        dN_dp[2, b] = -N[2] * ds_dp[b] / s
    return f, fu, fv, N, dN_duv, dN_dp, df


@njit(cache=True)
def _continuity_kernel(p_i, p_j, origin_i, E_i, origin_j, E_j, u0, v0, length, sigma_s,
                       sigma_sn):
    """Compiled :func:`patch_continuity_error`: ``e (4,)``, ``J_i, J_j (4, 6)``."""
    f_i, _, _, N_i, _, dNi_dp, dfi_dp = _jet_at(p_i, u0, v0)
    S = origin_i + length * (E_i[:, 0] * u0 + E_i[:, 1] * v0 + E_i[:, 2] * f_i)
    y = E_j.T @ (S - origin_j) / length
    f_j, fu_j, fv_j, N_j, dNj_duv, dNj_dp, dfj_dp = _jet_at(p_j, y[0], y[1])
    T = E_j.T @ E_i
    ks = length / sigma_s
    e = np.empty(4)
    e[0] = ks * (y[2] - f_j)
    e[1:] = (T @ N_i - N_j) / sigma_sn
    J_i = np.empty((4, 6))
    J_j = np.empty((4, 6))
    along = -fu_j * T[0, 2] - fv_j * T[1, 2] + T[2, 2]  # (-fu, -fv, 1) . dy/df_i
    TdN = T @ dNi_dp
    for b in range(6):
        J_i[0, b] = ks * along * dfi_dp[b]
        J_j[0, b] = -ks * dfj_dp[b]
        for a in range(3):
            J_i[a + 1, b] = (TdN[a, b] - (dNj_duv[a, 0] * T[0, 2] + dNj_duv[a, 1] * T[1, 2])
                             * dfi_dp[b]) / sigma_sn
            J_j[a + 1, b] = -dNj_dp[a, b] / sigma_sn
    return e, J_i, J_j


def patch_contact_error(R: np.ndarray, t: np.ndarray, p: np.ndarray, origin: np.ndarray,
                        E: np.ndarray, points: np.ndarray, normals: np.ndarray,
                        length: float, noise: ContactNoise, jacobians: bool = False,
                        dpoints: np.ndarray | None = None):
    """Contacts on one patch (module docstring) and optionally the Jacobians.

    Parameters
    ----------
    R, t : (3, 3), (3,) float
        ``X = T_O_B`` of the contacts' keyframe.
    p : (6,) float
        The patch's parameters.
    origin, E : (3,), (3, 3) float
        The patch's anchor in O (m) and its axes (columns ``t1, t2, n``).
    points, normals : (m, 3) float
        Contacts (m) and object outward normals in the keyframe's hand frame.
    length : float
        ``L``, m.
    dpoints : (m, 3) float, optional
        The points' derivative with respect to the pads' compliance (``J_c`` returned).

    Returns
    -------
    e : (4 m,) float
    J_pose : (4 m, 6) float, optional
        With respect to ``X exp(xi)``, ``xi = (omega, v)``.
    J_p : (4 m, 6) float, optional
    J_c : (4 m, 1) float, optional
    """
    dp = np.zeros((len(points), 3, 1)) if dpoints is None else point_columns(dpoints)
    e, J_pose, J_p, J_c = _contact_kernel(
        np.ascontiguousarray(R, float), np.asarray(t, float), np.asarray(p, float),
        np.asarray(origin, float), np.ascontiguousarray(E, float),
        np.ascontiguousarray(points, float), np.ascontiguousarray(normals, float), dp,
        float(length), noise.sigma_d, noise.sigma_n, noise.huber, jacobians)
    if not jacobians:
        return e
    if dpoints is None:
        return e, J_pose, J_p
    return e, J_pose, J_p, J_c


def patch_continuity_error(p_i: np.ndarray, p_j: np.ndarray, origin_i: np.ndarray,
                           E_i: np.ndarray, origin_j: np.ndarray, E_j: np.ndarray,
                           uv0: np.ndarray, length: float, sigma_s: float, sigma_sn: float,
                           jacobians: bool = False):
    """Patch ``i``'s point at ``uv0`` on patch ``j``, with the same normal (module docstring).

    Parameters
    ----------
    p_i, p_j : (6,) float
    origin_i, E_i, origin_j, E_j : (3,), (3, 3) float
        The two anchors.
    uv0 : (2,) float
        Scaled coordinates on patch ``i`` (towards ``j``), fixed.
    sigma_s : float
        Height mismatch, m.
    sigma_sn : float
        Normal mismatch, rad.

    Returns
    -------
    e : (4,) float
    J_i, J_j : (4, 6) float, optional
    """
    e, J_i, J_j = _continuity_kernel(
        np.asarray(p_i, float), np.asarray(p_j, float), np.asarray(origin_i, float),
        np.ascontiguousarray(E_i, float), np.asarray(origin_j, float),
        np.ascontiguousarray(E_j, float), float(uv0[0]), float(uv0[1]), float(length),
        float(sigma_s), float(sigma_sn))
    return (e, J_i, J_j) if jacobians else e


def curvature_transport(E_i: np.ndarray, E_j: np.ndarray) -> np.ndarray:
    """``C (3, 6, 2)``: ``e = C[:, :, 0] p_i + C[:, :, 1] p_j`` is ``K_i - T K_j T^T`` in
    the entries ``(11, 12, 22)``: patch ``j``'s curvature carried into ``i``'s tangent axes.

    ``T`` is the rotation nearest to the tangent block of ``E_i^T E_j`` (its polar factor):
    the block itself shrinks by the cosine of the angle between the two normals, which
    would make two patches of one sphere disagree.
    """
    U, _, Vt = np.linalg.svd((E_i.T @ E_j)[:2, :2])
    T = U @ Vt
    C = np.zeros((3, 6, 2))
    entries = ((0, 0), (0, 1), (1, 1))
    # K = [[p3, p4], [p4, p5]] = sum_k p_k B_k
    B = {3: np.array([[1.0, 0.0], [0.0, 0.0]]), 4: np.array([[0.0, 1.0], [1.0, 0.0]]),
         5: np.array([[0.0, 0.0], [0.0, 1.0]])}
    for r, (a, b) in enumerate(entries):
        for k, Bk in B.items():
            C[r, k, 0] = Bk[a, b]
            C[r, k, 1] = -(T @ Bk @ T.T)[a, b]
    return C


def patch_curvature_factor(key_i: int, key_j: int, E_i, E_j, sigma: float):
    """A ``gtsam.CustomFactor`` on ``(p_i, p_j)``: neighbours' curvatures agree,
    ``(K_i - T K_j T^T) / sigma`` (:func:`curvature_transport`; linear)."""
    import gtsam  # heavy: only when estimating

    C = curvature_transport(E_i, E_j) / sigma
    Ji, Jj = np.ascontiguousarray(C[:, :, 0]), np.ascontiguousarray(C[:, :, 1])
    model = gtsam.noiseModel.Unit.Create(3)

    def error_func(this, values, H):
        if H is not None:
            H[0], H[1] = Ji, Jj
        return Ji @ values.atVector(key_i) + Jj @ values.atVector(key_j)

    return gtsam.CustomFactor(model, [key_i, key_j], error_func)


def patch_convexity_error(p: np.ndarray, margin: float, sigma: float,
                          jacobians: bool = False):
    """``max(0, margin - lambda_min(K)) / sigma`` (module docstring), ``(1,)``; and ``(1, 6)``."""
    # Python floats, not numpy scalars: this runs once per patch in every linearization
    p3, p4, p5 = float(p[3]), float(p[4]), float(p[5])
    a = 0.5 * (p3 - p5)
    q = math.sqrt(a * a + p4 * p4 + HINGE_EPS**2)
    lam = 0.5 * (p3 + p5) - q
    active = lam < margin
    e = np.array([(margin - lam) / sigma if active else 0.0])
    if not jacobians:
        return e
    J = np.zeros((1, 6))
    if active:
        J[0, 3] = -(0.5 - 0.5 * a / q) / sigma
        J[0, 5] = -(0.5 + 0.5 * a / q) / sigma
        J[0, 4] = p4 / q / sigma
    return e, J


def patch_contact_factor(pose_key: int, patch_key: int, compliance_key: int,
                         origin: np.ndarray, E: np.ndarray, points: np.ndarray,
                         normals: np.ndarray, dpoints: np.ndarray, compliance0: float,
                         length: float, noise: ContactNoise):
    """A ``gtsam.CustomFactor`` on ``(X_k, p_j, c)``: :func:`patch_contact_error`.

    The points move with the nuisance vector as ``points + dpoints (c - compliance0)``
    (:func:`~.factors.contact_factor`).
    """
    import gtsam  # heavy: only when estimating

    points = np.ascontiguousarray(points, float)
    normals = np.ascontiguousarray(normals, float)
    dpoints = point_columns(dpoints)
    c0 = np.atleast_1d(np.asarray(compliance0, float))
    origin = np.asarray(origin, float)
    E = np.ascontiguousarray(E, float)
    model = gtsam.noiseModel.Unit.Create(4 * len(points))
    # the compiled kernel itself, its arguments prepared once: the wrappers' conversions
    # were half of a factor's linearization (54 us against 27 us for six contacts)
    kernel = _contact_kernel.realize()
    consts = (float(length), noise.sigma_d, noise.sigma_n, noise.huber)

    def error_func(this, values, H):
        X = values.atPose3(pose_key)
        R = np.ascontiguousarray(X.rotation().matrix())  # gtsam's is column-major
        pts = points + dpoints @ (values.atVector(compliance_key) - c0)
        e, J_pose, J_p, J_c = kernel(R, X.translation(),
                                     values.atVector(patch_key), origin, E, pts, normals,
                                     dpoints, *consts, H is not None)
        if H is not None:
            H[0], H[1], H[2] = J_pose, J_p, J_c
        return e

    return gtsam.CustomFactor(model, [pose_key, patch_key, compliance_key], error_func)


def patch_continuity_factor(key_i: int, key_j: int, origin_i, E_i, origin_j, E_j, uv0,
                            length: float, sigma_s: float, sigma_sn: float):
    """A ``gtsam.CustomFactor`` on ``(p_i, p_j)``: :func:`patch_continuity_error`."""
    import gtsam  # heavy: only when estimating

    model = gtsam.noiseModel.Unit.Create(4)
    kernel = _continuity_kernel.realize()  # as in patch_contact_factor
    args = (np.asarray(origin_i, float), np.ascontiguousarray(E_i, float),
            np.asarray(origin_j, float), np.ascontiguousarray(E_j, float), float(uv0[0]),
            float(uv0[1]), float(length), float(sigma_s), float(sigma_sn))

    def error_func(this, values, H):
        e, J_i, J_j = kernel(values.atVector(key_i), values.atVector(key_j), *args)
        if H is not None:
            H[0], H[1] = J_i, J_j
        return e

    return gtsam.CustomFactor(model, [key_i, key_j], error_func)


def patch_convexity_factor(key: int, margin: float, sigma: float):
    """A ``gtsam.CustomFactor`` on ``p_j``: :func:`patch_convexity_error`."""
    import gtsam  # heavy: only when estimating

    model = gtsam.noiseModel.Unit.Create(1)

    def error_func(this, values, H):
        p = values.atVector(key)
        if H is None:
            return patch_convexity_error(p, margin, sigma)
        e, H[0] = patch_convexity_error(p, margin, sigma, True)
        return e

    return gtsam.CustomFactor(model, [key], error_func)
