"""The estimator's custom gtsam factors: batched contacts, odometry, surface smoothness.

Variables (see :mod:`dexroll.estimation.estimator`): ``X_k = T_O_B`` at keyframe ``k`` (the
hand's pose in the object frame, ``Pose3``), the surface coefficients ``theta`` (a
``Vector``; the model is ``G = sum theta_j m_j / scale^2``, :mod:`.fitted_model`) and the
nuisance vector ``c``: the finger pads' compliance (the upper contacts move with it along
the finger normal) and the force sensor's tangential bias (the sensed contacts move with it
in the finger plane).

A contact factor joins one keyframe and the surface and holds every contact sensed between
that keyframe and the next: the contact point ``c`` and the object's outward normal ``u``
(``-z`` at the lower finger, ``+z`` at the upper), both carried into the keyframe's hand frame
by the rolling odometry. For each contact, with ``x = X c`` (in O):

    e_d = (Phi(x) - 1) / |grad Phi(x)| / sigma_d        (~ distance to the surface)
    e_n = (grad Phi / |grad Phi| - R_X u) / sigma_n     (normal opposite the finger's)

and the 4-vector ``r = (e_d, e_n)`` passes through a Huber function of its norm, applied per
contact inside the factor (``e = r sqrt(2 k |r| - k^2) / |r|`` beyond ``k``, so that
``|e|^2 / 2`` is Huber's cost): one slipped or outlier contact does not discount the others.
The odometry factor is a between-factor on consecutive keyframes, linear in the compliance.
Jacobians are analytic (tested against ``gtsam.utils.numerical_derivative``); the contact
error and its Jacobians are a compiled kernel, one contact at a time (tested against an array
version of the same error), as in :mod:`.patch_factors`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexroll.geometry.fitted_model import gauge_point_jet, monomial_exponents, roughness_matrix
from dexroll.geometry.jit import njit


@dataclass(frozen=True)
class ContactNoise:
    """Noise of the contact factors.

    Attributes
    ----------
    sigma_d : float
        Surface distance, m.
    sigma_n : float
        Normal direction, rad.
    huber : float
        Huber threshold on the whitened 4-vector's norm.
    """

    sigma_d: float = 3e-4
    sigma_n: float = 0.03
    huber: float = 2.5


@njit(cache=True)
def huber_scale(r, k, W):
    """Huber's scaling of one whitened block ``r (b,)``: ``f`` with ``e = f r`` (1 inside
    ``|r| <= k``, ``sqrt(2 k |r| - k^2) / |r|`` outside, so that ``|e|^2 / 2`` is Huber's
    cost), and ``de/dr`` into ``W (b, b)``. Compiled, for the contact kernels.
    """
    b = r.shape[0]
    nu = 0.0
    for a in range(b):
        nu += r[a] * r[a]
    nu = np.sqrt(nu)
    if nu > k:
        root = np.sqrt(2 * k * nu - k * k)
        f = root / nu
        fp = k / (root * nu) - f / nu  # f'(|r|)
    else:
        f, fp = 1.0, 0.0
    for a in range(b):
        for c in range(b):
            W[a, c] = (f if a == c else 0.0) + (fp / nu * r[a] * r[c] if fp != 0.0 else 0.0)
    return f


@njit(cache=True)
def _contact_kernel(R, t, coef, E, points, normals, dpoints, sigma_d, sigma_n, huber, jac):
    """:func:`contact_error`, compiled, one contact at a time (the module docstring's maths).

    ``coef = theta / scale^2``; ``dpoints (m, 3, K)``; returns ``e (4 m,)``, ``J_pose (4 m,
    6)``, ``J_coef (4 m, P)`` (with respect to ``coef``) and ``J_k (4 m, K)``, the Jacobians
    zero-sized unless ``jac``.
    """
    m = points.shape[0]
    P = E.shape[0]
    K = dpoints.shape[2]
    L = np.max(E[:, 0] + E[:, 1] + E[:, 2])
    rows = 4 * m if jac else 0
    e = np.empty(4 * m)
    J_pose = np.zeros((rows, 6))
    J_coef = np.zeros((rows, P))
    J_k = np.zeros((rows, K))
    pw = np.empty((3, L + 1))
    gG = np.empty(3)
    hG = np.empty((3, 3))
    d = np.empty(3)
    x = np.empty(3)
    g = np.empty(3)
    H = np.empty((3, 3))
    r = np.empty(4)
    W = np.empty((4, 4))  # de/dr
    dr_dx = np.empty((4, 3))
    dr_dxi = np.empty((4, 6))
    dx_dxi = np.empty((3, 6))
    Pn = np.empty((3, 3))
    dm = np.empty(3)
    dr_dc = np.empty(4)
    for i in range(m):
        c0, c1, c2 = points[i, 0], points[i, 1], points[i, 2]
        for a in range(3):
            x[a] = R[a, 0] * c0 + R[a, 1] * c1 + R[a, 2] * c2 + t[a]
        phi = gauge_point_jet(x, E, coef, pw, gG, hG, d, g, H)
        gn = np.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        r[0] = (phi - 1.0) / gn / sigma_d
        for a in range(3):
            r[a + 1] = (g[a] / gn - (R[a, 0] * n0 + R[a, 1] * n1 + R[a, 2] * n2)) / sigma_n
        fh = huber_scale(r, huber, W)
        for a in range(4):
            e[4 * i + a] = fh * r[a]
        if not jac:
            continue
        s = np.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
        q = (phi - 1.0) / gn ** 3
        Hg0 = H[0, 0] * g[0] + H[0, 1] * g[1] + H[0, 2] * g[2]
        Hg1 = H[1, 0] * g[0] + H[1, 1] * g[1] + H[1, 2] * g[2]
        Hg2 = H[2, 0] * g[0] + H[2, 1] * g[1] + H[2, 2] * g[2]
        dr_dx[0, 0] = (g[0] / gn - q * Hg0) / sigma_d
        dr_dx[0, 1] = (g[1] / gn - q * Hg1) / sigma_d
        dr_dx[0, 2] = (g[2] / gn - q * Hg2) / sigma_d
        for a in range(3):
            for b in range(3):
                Pn[a, b] = (1.0 if a == b else 0.0) - g[a] * g[b] / (gn * gn)
        for a in range(3):
            for b in range(3):
                dr_dx[a + 1, b] = (Pn[a, 0] * H[0, b] + Pn[a, 1] * H[1, b]
                                   + Pn[a, 2] * H[2, b]) / gn / sigma_n
        # dx/dxi = [-R [c]x, R]; the normal's own rotation: - d(R u)/d omega = R [u]x
        for a in range(3):
            dx_dxi[a, 0] = -(R[a, 1] * c2 - R[a, 2] * c1)
            dx_dxi[a, 1] = -(R[a, 2] * c0 - R[a, 0] * c2)
            dx_dxi[a, 2] = -(R[a, 0] * c1 - R[a, 1] * c0)
            for b in range(3):
                dx_dxi[a, 3 + b] = R[a, b]
        for a in range(4):
            for b in range(6):
                dr_dxi[a, b] = (dr_dx[a, 0] * dx_dxi[0, b] + dr_dx[a, 1] * dx_dxi[1, b]
                                + dr_dx[a, 2] * dx_dxi[2, b])
        for a in range(3):
            dr_dxi[a + 1, 0] += (R[a, 1] * n2 - R[a, 2] * n1) / sigma_n
            dr_dxi[a + 1, 1] += (R[a, 2] * n0 - R[a, 0] * n2) / sigma_n
            dr_dxi[a + 1, 2] += (R[a, 0] * n1 - R[a, 1] * n0) / sigma_n
        row = 4 * i
        for a in range(4):
            for b in range(6):
                J_pose[row + a, b] = (W[a, 0] * dr_dxi[0, b] + W[a, 1] * dr_dxi[1, b]
                                      + W[a, 2] * dr_dxi[2, b] + W[a, 3] * dr_dxi[3, b])
        # d Phi / d coef_j = s^2 m_j,  d grad Phi / d coef_j = s (2 m_j d + P_d grad m_j)
        for j in range(P):
            e0, e1, e2 = E[j, 0], E[j, 1], E[j, 2]
            mj = pw[0, e0] * pw[1, e1] * pw[2, e2]
            dm[0] = e0 * pw[0, e0 - 1] * pw[1, e1] * pw[2, e2] if e0 > 0 else 0.0
            dm[1] = e1 * pw[0, e0] * pw[1, e1 - 1] * pw[2, e2] if e1 > 0 else 0.0
            dm[2] = e2 * pw[0, e0] * pw[1, e1] * pw[2, e2 - 1] if e2 > 0 else 0.0
            dmd = dm[0] * d[0] + dm[1] * d[1] + dm[2] * d[2]
            b0 = s * (2 * mj * d[0] + dm[0] - dmd * d[0])
            b1 = s * (2 * mj * d[1] + dm[1] - dmd * d[1])
            b2 = s * (2 * mj * d[2] + dm[2] - dmd * d[2])
            dr_dc[0] = (s * s * mj / gn - q * (b0 * g[0] + b1 * g[1] + b2 * g[2])) / sigma_d
            for a in range(3):
                dr_dc[a + 1] = (Pn[a, 0] * b0 + Pn[a, 1] * b1 + Pn[a, 2] * b2) / gn / sigma_n
            for a in range(4):
                J_coef[row + a, j] = (W[a, 0] * dr_dc[0] + W[a, 1] * dr_dc[1]
                                      + W[a, 2] * dr_dc[2] + W[a, 3] * dr_dc[3])
        for k in range(K):
            q0, q1, q2 = dpoints[i, 0, k], dpoints[i, 1, k], dpoints[i, 2, k]
            for a in range(4):  # dr/dx R dp
                dr_dc[a] = 0.0
                for b in range(3):
                    dr_dc[a] += dr_dx[a, b] * (R[b, 0] * q0 + R[b, 1] * q1 + R[b, 2] * q2)
            for a in range(4):
                J_k[row + a, k] = (W[a, 0] * dr_dc[0] + W[a, 1] * dr_dc[1]
                                   + W[a, 2] * dr_dc[2] + W[a, 3] * dr_dc[3])
    return e, J_pose, J_coef, J_k


def contact_error(R: np.ndarray, t: np.ndarray, theta: np.ndarray, points: np.ndarray,
                  normals: np.ndarray, degree: int, scale: float, noise: ContactNoise,
                  jacobians: bool = False, dpoints: np.ndarray | None = None):
    """The contact factor's error (module docstring) and optionally its Jacobians.

    A compiled kernel, one contact at a time: the array version spent most of its time in
    numpy's per-call overhead on a keyframe's few contacts and was most of the estimator's.

    Parameters
    ----------
    R, t : (3, 3), (3,) float
        ``X = T_O_B`` of the keyframe.
    theta : (P,) float
        Scaled surface coefficients.
    points, normals : (m, 3) float
        Contact points and object outward normals in the keyframe's hand frame.
    degree : int
        The gauge model's degree.
    scale : float
        ``theta``'s scale: the model's coefficients are ``theta / scale^2``.
    noise : ContactNoise

    Returns
    -------
    e : (4 m,) float
    J_pose : (4 m, 6) float, optional
        With respect to ``X exp(xi)``, ``xi = (omega, v)`` (gtsam's order).
    J_theta : (4 m, P) float, optional
    J_k : (4 m, K) float, optional
        With respect to the nuisance variables the points move with (``dpoints (m, 3, K)``,
        or ``(m, 3)`` for one).
    """
    dp = np.zeros((len(points), 3, 1)) if dpoints is None else point_columns(dpoints)
    e, J_pose, J_coef, J_k = _contact_kernel(
        np.ascontiguousarray(R, float), np.asarray(t, float),
        np.ascontiguousarray(theta, float) / scale**2, monomial_exponents(degree),
        np.ascontiguousarray(points, float), np.ascontiguousarray(normals, float), dp,
        noise.sigma_d, noise.sigma_n, noise.huber, jacobians)
    if not jacobians:
        return e
    if dpoints is None:
        return e, J_pose, J_coef / scale**2
    return e, J_pose, J_coef / scale**2, J_k


def contact_factor(pose_key: int, shape_key: int, compliance_key: int, points: np.ndarray,
                   normals: np.ndarray, dpoints: np.ndarray, compliance0: float, degree: int,
                   scale: float, noise: ContactNoise):
    """A ``gtsam.CustomFactor`` on ``(X_k, theta, c)`` for a batch of contacts.

    ``c`` is the nuisance vector (the pads' compliance, the force sensor's bias): the points
    move with it as ``points + dpoints (c - compliance0)``, ``dpoints (m, 3, K)`` (or
    ``(m, 3)`` and scalars for a 1-vector).
    """
    import gtsam

    points = np.ascontiguousarray(points, float)
    normals = np.ascontiguousarray(normals, float)
    dpoints = point_columns(dpoints)
    c0 = np.atleast_1d(np.asarray(compliance0, float))
    model = gtsam.noiseModel.Unit.Create(4 * len(points))
    # the compiled kernel itself, its arguments prepared once: :func:`contact_error`'s
    # conversions cost as much as the kernel on a keyframe's few contacts
    kernel = _contact_kernel.realize()
    exponents = monomial_exponents(degree)
    s2 = scale**2
    consts = (noise.sigma_d, noise.sigma_n, noise.huber)

    def error_func(this, values, H):
        X = values.atPose3(pose_key)
        R = np.ascontiguousarray(X.rotation().matrix())  # gtsam's is column-major
        pts = points + dpoints @ (values.atVector(compliance_key) - c0)
        e, J_pose, J_coef, J_k = kernel(R, X.translation(),
                                        values.atVector(shape_key) / s2, exponents, pts,
                                        normals, dpoints, *consts, H is not None)
        if H is not None:
            H[0], H[1], H[2] = J_pose, J_coef / s2, J_k
        return e

    return gtsam.CustomFactor(model, [pose_key, shape_key, compliance_key], error_func)


def point_columns(dpoints) -> np.ndarray:
    """Point sensitivities as ``(m, 3, K)`` (a single ``(m, 3)`` is one column)."""
    d = np.asarray(dpoints, float)
    return np.ascontiguousarray(d[:, :, None] if d.ndim == 2 else d)


def odometry_error(Xa, Xb, compliance, M0_inv, J_c: np.ndarray, compliance0,
                   jacobians: bool = False):
    """Rolling odometry between two keyframes, linear in the nuisance variables.

    ``e = Log(M0^-1 Xa^-1 Xb) + J_c (c - c0)``: ``M0`` is the measured ``Xa^-1 Xb`` at the
    nuisance values ``c0`` (the pads' compliance, the force sensor's bias; a scalar or a
    ``(K,)`` vector) and ``J_c`` (6,) or (6, K) its sensitivity (from the preintegration).

    Returns
    -------
    e : (6,) float
    Ja, Jb : (6, 6) float, optional
    Jc : (6, K) float, optional
    """
    import gtsam

    J = np.asarray(J_c, float)
    J = J[:, None] if J.ndim == 1 else J
    dc = np.atleast_1d(np.asarray(compliance, float) - np.asarray(compliance0, float))
    Z = Xa.between(Xb)
    xi = gtsam.Pose3.Logmap(M0_inv.compose(Z))
    e = xi + J @ dc
    if not jacobians:
        return e
    Jb = gtsam.Pose3.LogmapDerivative(xi)
    Ja = -Jb @ Z.inverse().AdjointMap()
    return e, Ja, Jb, J.copy()


def odometry_factor(key_a: int, key_b: int, compliance_key: int, M0, J_c: np.ndarray,
                    compliance0: float, noise_model):
    """A ``gtsam.CustomFactor`` on ``(X_a, X_b, compliance)``: :func:`odometry_error`.

    ``noise_model``: 6-dimensional (gtsam's robust models apply: Huber against slips).
    """
    import gtsam

    M0_inv = M0.inverse()
    J_c = np.asarray(J_c, float)

    def error_func(this, values, H):
        Xa, Xb = values.atPose3(key_a), values.atPose3(key_b)
        c = values.atVector(compliance_key)
        if H is None:
            return odometry_error(Xa, Xb, c, M0_inv, J_c, compliance0)
        e, H[0], H[1], H[2] = odometry_error(Xa, Xb, c, M0_inv, J_c, compliance0, True)
        return e

    return gtsam.CustomFactor(noise_model, [key_a, key_b, compliance_key], error_func)


def smoothness_factor(shape_key: int, degree: int, sigma: float):
    """A ``gtsam.CustomFactor`` on ``theta``: the roughness ``W theta / sigma`` (linear).

    ``W`` samples ``Delta_S (Delta_S + 6) G`` over the sphere (see
    :func:`~dexroll.geometry.fitted_model.roughness_matrix`): free for ellipsoids, stiffer
    for the higher harmonics. ``sigma`` is in the units of the scaled coefficients.
    """
    import gtsam

    W = roughness_matrix(degree) / sigma
    model = gtsam.noiseModel.Unit.Create(W.shape[0])

    def error_func(this, values, H):
        if H is not None:
            H[0] = W
        return W @ values.atVector(shape_key)

    return gtsam.CustomFactor(model, [shape_key], error_func)

