"""Analytic Jacobians of the custom factors against gtsam's numerical derivatives."""

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import (
    numericalDerivative11,
    numericalDerivative21,
    numericalDerivative22,
    numericalDerivative31,
    numericalDerivative32,
    numericalDerivative33,
)

from dexroll.estimation.factors import (
    ContactNoise,
    contact_error,
    contact_factor,
    odometry_error,
    smoothness_factor,
)
from dexroll.geometry.fitted_model import gauge_jet, sphere_coefficients

SCALE = 0.025


def huber_whiten(r, k):
    """Huber-scaled residual blocks ``(m, b)``: ``r`` inside ``k``, ``r sqrt(2 k |r| - k^2) / |r|``
    outside (the factors' per-contact scaling, written here independently of the kernel)."""
    nu = np.linalg.norm(r, axis=1)
    f = np.where(nu > k, np.sqrt(np.maximum(2 * k * nu - k * k, 0.0)) / np.maximum(nu, 1e-300),
                 1.0)
    return f[:, None] * r


def reference_contact_error(R, t, theta, points, normals, degree, scale, noise):
    """The contact error of the factors' module docstring, in arrays (the numpy gauge jet)."""
    x = points @ R.T + t
    phi, g, _ = gauge_jet(x, theta / scale**2, degree)
    gn = np.linalg.norm(g, axis=1)
    r = np.column_stack([(phi - 1.0) / gn / noise.sigma_d,
                         (g / gn[:, None] - normals @ R.T) / noise.sigma_n])
    return huber_whiten(r, noise.huber).reshape(-1)


def _case(seed):
    rng = np.random.default_rng(seed)
    theta = sphere_coefficients(6, 0.022) * SCALE**2 + rng.normal(0, 0.02, 49)
    X = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3) * 0.01)
    pts = rng.normal(size=(7, 3)) * 0.02
    nrm = rng.normal(size=(7, 3))
    return X, theta, pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("huber", [1e6, 2.5, 0.3])  # all inliers, mixed, all outliers
def test_contact_factor_jacobians(seed, huber):
    X, theta, pts, nrm = _case(seed)
    noise = ContactNoise(huber=huber)

    def h(X, theta):
        return contact_error(X.rotation().matrix(), X.translation(), theta, pts, nrm, 6, SCALE,
                             noise)

    dpts = np.random.default_rng(seed + 10).normal(size=pts.shape) * 0.01
    e, Jp, Jt, Jc = contact_error(X.rotation().matrix(), X.translation(), theta, pts, nrm, 6,
                                  SCALE, noise, jacobians=True, dpoints=dpts)
    np.testing.assert_allclose(e, h(X, theta))
    np.testing.assert_allclose(e, reference_contact_error(
        X.rotation().matrix(), X.translation(), theta, pts, nrm, 6, SCALE, noise), rtol=1e-9,
        atol=1e-9 * np.abs(e).max())
    Np = numericalDerivative21(h, X, theta, 1e-6)
    Nt = numericalDerivative22(h, X, theta, 1e-6)
    np.testing.assert_allclose(Jp, Np, rtol=1e-5, atol=1e-7 * np.abs(Jp).max())
    np.testing.assert_allclose(Jt, Nt, rtol=1e-5, atol=1e-7 * np.abs(Jt).max())
    Nc = numericalDerivative11(lambda c: contact_error(
        X.rotation().matrix(), X.translation(), theta, pts + c[0] * dpts, nrm, 6, SCALE, noise),
        np.zeros(1), 1e-6)
    np.testing.assert_allclose(Jc, Nc, rtol=1e-5, atol=1e-7 * np.abs(Jc).max())


def test_contact_factor_in_gtsam():
    X, theta, pts, nrm = _case(3)
    noise = ContactNoise()
    f = contact_factor(1, 2, 3, pts, nrm, np.zeros_like(pts), 0.0, 6, SCALE, noise)
    v = gtsam.Values()
    v.insert(1, X)
    v.insert(2, theta)
    v.insert(3, np.zeros(1))
    e = contact_error(X.rotation().matrix(), X.translation(), theta, pts, nrm, 6, SCALE, noise)
    assert f.error(v) == pytest.approx(0.5 * e @ e)
    A, b = f.linearize(v).jacobian()
    np.testing.assert_allclose(b, -e)
    assert A.shape == (4 * len(pts), 6 + 49 + 1)


def test_odometry_factor_jacobians():
    rng = np.random.default_rng(6)

    def pose(s):
        return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3) * s), rng.normal(size=3) * s)

    Xa, Xb, M0 = pose(1.0), pose(1.0), pose(0.1)
    Xb = Xa.compose(M0).compose(pose(0.01))
    J_c = rng.normal(size=6) * 0.01
    M0i = M0.inverse()

    def h(a, b, c):
        return odometry_error(a, b, c[0], M0i, J_c, 0.1)

    e, Ja, Jb, Jc = odometry_error(Xa, Xb, 0.3, M0i, J_c, 0.1, True)
    c = np.array([0.3])
    for J, N in ((Ja, numericalDerivative31(h, Xa, Xb, c, 1e-6)),
                 (Jb, numericalDerivative32(h, Xa, Xb, c, 1e-6)),
                 (Jc, numericalDerivative33(h, Xa, Xb, c, 1e-6))):
        np.testing.assert_allclose(J, N, rtol=1e-5, atol=1e-6 * np.abs(J).max())


@pytest.mark.parametrize("k", [0.5, 1.0, 3.0])
def test_huber_cost(k):
    """The reference's scaling makes ``|e|^2 / 2`` Huber's cost of ``|r|``."""
    r = np.random.default_rng(4).normal(size=(6, 4)) * 2
    e = huber_whiten(r, k)
    nu = np.linalg.norm(r, axis=1)
    cost = np.where(nu <= k, 0.5 * nu**2, k * nu - 0.5 * k * k)
    np.testing.assert_allclose(0.5 * np.sum(e**2, axis=1), cost)


def test_smoothness_factor_is_linear():
    theta = np.random.default_rng(5).normal(size=49)
    f = smoothness_factor(0, 6, 2.0)
    v = gtsam.Values()
    v.insert(0, theta)
    A, b = f.linearize(v).jacobian()
    np.testing.assert_allclose(A @ theta, -b, atol=1e-9)
