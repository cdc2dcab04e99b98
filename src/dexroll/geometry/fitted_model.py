"""The fitted surface model: a smooth convex body linear in its parameters.

The body is ``Phi(x) <= 1`` with the 2-homogeneous function

    Phi(x) = |x|^2 G(x / |x|),      G(d) = sum_j theta_j m_j(d),

``m_j`` the monomials of degrees ``L`` and ``L - 1`` (together they span, on the unit sphere,
exactly the spherical harmonics of degree <= L: ``(L + 1)^2`` functions, no redundancy). The
radius along a direction is ``r(d) = G(d)^-1/2``; an ellipsoid ``x^T A x <= 1`` is exactly
``G(d) = d^T A d |d|^(L-2)`` (``L`` even). ``Phi`` is linear in ``theta``, so the estimator's
factors have simple Jacobians, and the model is convex when ``Phi``'s Hessian is positive
definite (checked by :meth:`GaugeModel.convexity`).

With ``s = |x|``, ``d = x / s``, ``P = I - d d^T``, ``a = d . grad G``, ``t = P grad G``:

    grad Phi = s (2 G d + t)
    hess Phi = (2 G - a) I + a d d^T + d t^T + t d^T + P (hess G) P

(``grad G``, ``hess G``: derivatives of the polynomial ``G`` at ``d``).
"""

from __future__ import annotations

from functools import lru_cache
from math import factorial

import numpy as np

from dexroll.geometry.body import fibonacci_directions, register_body
from dexroll.geometry.implicit import ImplicitConvexBody, radial_partials
from dexroll.geometry.jit import njit


@lru_cache(maxsize=8)
def monomial_exponents(degree: int) -> np.ndarray:
    """Exponents ``(a, b, c)`` of the monomials of degrees ``L`` and ``L - 1``, ``(P, 3)`` int."""
    out = [(a, b, k - a - b) for k in (degree, degree - 1) for a in range(k, -1, -1)
           for b in range(k - a, -1, -1)]
    return np.array(out, int)


def monomial_jet(d: np.ndarray, degree: int, order: int = 2):
    """Monomials at points ``d (n, 3)`` and their derivatives.

    Returns
    -------
    m : (n, P) float
    dm : (n, P, 3) float
        Gradients (if ``order >= 1``).
    ddm : (n, P, 3, 3) float
        Hessians (if ``order >= 2``).
    """
    E = monomial_exponents(degree)
    d = np.atleast_2d(d)
    powers = d[:, :, None] ** np.arange(degree + 1)  # (n, 3, L+1)
    base = [powers[:, i, E[:, i]] for i in range(3)]  # (n, P) each
    m = base[0] * base[1] * base[2]
    if order == 0:
        return (m,)
    first = [E[:, i] * powers[:, i, np.maximum(E[:, i] - 1, 0)] for i in range(3)]
    pair = [base[1] * base[2], base[0] * base[2], base[0] * base[1]]  # product of the others
    dm = np.stack([first[i] * pair[i] for i in range(3)], -1)
    if order == 1:
        return m, dm
    ddm = np.empty(dm.shape + (3,))
    for i in range(3):
        e = E[:, i]
        ddm[:, :, i, i] = e * (e - 1) * powers[:, i, np.maximum(e - 2, 0)] * pair[i]
        for j in range(i + 1, 3):
            k = 3 - i - j
            ddm[:, :, i, j] = ddm[:, :, j, i] = first[i] * first[j] * base[k]
    return m, dm, ddm


def sphere_coefficients(degree: int, radius: float) -> np.ndarray:
    """``theta`` of the sphere of ``radius`` (``G = |d|^L / r^2``, ``L`` even), ``(P,)``."""

    if degree % 2:
        raise ValueError("the model degree must be even")
    E = monomial_exponents(degree)
    h = degree // 2
    theta = np.zeros(len(E))
    for j, (a, b, c) in enumerate(E):
        if a % 2 == 0 and b % 2 == 0 and c % 2 == 0 and a + b + c == degree:
            theta[j] = factorial(h) / (factorial(a // 2) * factorial(b // 2) * factorial(c // 2))
    return theta / radius**2


def gauge_jet(x: np.ndarray, theta: np.ndarray, degree: int, with_basis: bool = False):
    """``Phi``, its gradient and Hessian at points ``x (n, 3)`` (module docstring).

    Returns
    -------
    phi : (n,) float
    grad : (n, 3) float
    hess : (n, 3, 3) float
    basis : (n, P) float, optional
        ``d Phi / d theta`` (if ``with_basis``).
    basis_grad : (n, P, 3) float, optional
        ``d grad Phi / d theta``.
    """
    x = np.atleast_2d(np.asarray(x, float))
    s = np.linalg.norm(x, axis=1)
    d = x / s[:, None]
    m, dm, ddm = monomial_jet(d, degree)
    G = m @ theta
    gG = np.einsum("npi,p->ni", dm, theta)
    hG = np.einsum("npij,p->nij", ddm, theta)
    a = np.einsum("ni,ni->n", d, gG)
    t = gG - a[:, None] * d
    P = np.eye(3) - d[:, :, None] * d[:, None, :]
    phi = s * s * G
    grad = s[:, None] * (2 * G[:, None] * d + t)
    hess = ((2 * G - a)[:, None, None] * np.eye(3) + a[:, None, None] * (d[:, :, None] * d[:, None])
            + d[:, :, None] * t[:, None] + t[:, :, None] * d[:, None] + P @ hG @ P)
    if not with_basis:
        return phi, grad, hess
    basis = (s * s)[:, None] * m
    tm = dm - np.einsum("npi,ni->np", dm, d)[:, :, None] * d[:, None]
    basis_grad = s[:, None, None] * (2 * m[:, :, None] * d[:, None] + tm)
    return phi, grad, hess, basis, basis_grad


def gauge_jet_compiled(x: np.ndarray, theta: np.ndarray, degree: int,
                       with_basis: bool = False):
    """:func:`gauge_jet` with ``Phi``'s jet from the compiled kernel (point by point).

    The basis needs only the monomials and their gradients (``d Phi / d theta`` and
    ``d grad Phi / d theta`` are linear in them), so the monomials' Hessians, the largest
    arrays of :func:`gauge_jet`, are never formed. Same returns as :func:`gauge_jet`.
    """
    x = np.ascontiguousarray(np.atleast_2d(x), float)
    phi, grad, hess = _gauge_jet_kernel(x, monomial_exponents(degree),
                                        np.ascontiguousarray(theta, float))
    if not with_basis:
        return phi, grad, hess
    s = np.linalg.norm(x, axis=1)
    d = x / s[:, None]
    m, dm = monomial_jet(d, degree, order=1)
    basis = (s * s)[:, None] * m
    tm = dm - np.einsum("npi,ni->np", dm, d)[:, :, None] * d[:, None]
    basis_grad = s[:, None, None] * (2 * m[:, :, None] * d[:, None] + tm)
    return phi, grad, hess, basis, basis_grad


@lru_cache(maxsize=8)
def laplacian_operator(degree: int, count: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """The Laplace-Beltrami operator on the model's coefficient space.

    Returns
    -------
    directions : (count, 3) float
        Fibonacci directions on the sphere.
    K : (P, P) float
        ``Delta_S G`` has coefficients ``K theta``.
    """
    d = fibonacci_directions(count)
    m, dm, ddm = monomial_jet(d, degree)
    # Delta_S F = tr(hess F) - d^T hess F d - 2 d . grad F  on the unit sphere
    lap = (np.trace(ddm, axis1=2, axis2=3) - np.einsum("ni,npij,nj->np", d, ddm, d)
           - 2 * np.einsum("npi,ni->np", dm, d))
    K = np.linalg.solve(m.T @ m, m.T @ lap)
    return d, K


@lru_cache(maxsize=8)
def roughness_matrix(degree: int, count: int = 400) -> np.ndarray:
    """``W (count, P)``: ``W theta`` samples ``Delta_S (Delta_S + 6) G`` on the sphere.

    The operator annihilates the harmonics of degree 0 and 2, so centred ellipsoids are not
    penalized; higher degrees are, the more the higher. Scaled to an RMS over the sphere.
    """
    d, K = laplacian_operator(degree, count)
    m = monomial_jet(d, degree, order=0)[0]
    return m @ K @ (K + 6 * np.eye(K.shape[0])) / np.sqrt(count)


def hessian_basis(directions: np.ndarray, degree: int) -> np.ndarray:
    """``hess Phi`` per coefficient at unit ``directions (S, 3)``: ``(S, P, 3, 3)``.

    ``hess Phi`` is homogeneous of degree 0 and linear in ``theta``:
    ``hess Phi(d) = sum_j theta_j H_j(d)``.
    """
    d = np.atleast_2d(directions)
    m, dm, ddm = monomial_jet(d, degree)
    a = np.einsum("npi,ni->np", dm, d)
    t = dm - a[:, :, None] * d[:, None]
    P = np.eye(3) - d[:, :, None] * d[:, None, :]
    dd = d[:, :, None] * d[:, None, :]
    return ((2 * m - a)[..., None, None] * np.eye(3) + a[..., None, None] * dd[:, None]
            + d[:, None, :, None] * t[:, :, None, :] + t[:, :, :, None] * d[:, None, None, :]
            + P[:, None] @ ddm @ P[:, None])


def convexity_hinge(theta: np.ndarray, Hb: np.ndarray, margin: float):
    """``max(0, margin - lambda_min(hess Phi(d_s)))`` and its Jacobian ``(S,), (S, P)``.

    The derivative follows from the eigenvector ``v``: ``d lambda_min / d theta_j = v^T H_j v``.
    """
    lam, vec = np.linalg.eigh(np.einsum("spij,p->sij", Hb, theta))
    active = lam[:, 0] < margin
    v = vec[:, :, 0]
    J = -np.einsum("si,spij,sj->sp", v, Hb, v) * active[:, None]
    return np.where(active, margin - lam[:, 0], 0.0), J


@lru_cache(maxsize=8)
def _convexity_basis(degree: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The monomials ``(count, P)`` and :func:`hessian_basis` at ``count`` Fibonacci
    directions (read-only: every :func:`convexify` of the same degree shares them)."""
    d = fibonacci_directions(count)
    M = monomial_jet(d, degree, order=0)[0]
    Hb = hessian_basis(d, degree)
    M.flags.writeable = Hb.flags.writeable = False
    return M, Hb


def convexify(theta: np.ndarray, degree: int, margin: float, tolerance: float = 1e-5,
              count: int = 2000) -> np.ndarray:
    """The closest strictly convex model: ``lambda_min(hess Phi) >= margin / 2`` on the sphere.

    Gauss-Newton on the radial change ``(G^-1/2 - G_0^-1/2) / tolerance`` over ``count``
    directions (``r = G^-1/2`` is the radius in each direction), plus a penalty on the
    convexity hinge (``margin`` minus the smallest eigenvalue), whose weight grows until the
    bound holds at every direction; each step halved until it lowers that objective with
    ``G > 0`` everywhere. The radial change is relinearized at every step: linearized once at
    ``theta`` it did not see a direction where ``G`` approaches 0, and a rounded box's model
    (radii 22-32 mm, slightly concave) came back with a radius of 180 mm.

    Where the penalty stalls (its hinge is not smooth where eigenvalues cross), the result is
    blended with the least-squares ellipsoid of ``G_0`` (a sphere if that one is not convex
    enough), by the smallest weight that meets the bound. ``hess Phi`` is linear in
    ``theta`` and ``lambda_min`` concave, so the blends that meet it form an interval that
    ends at the ellipsoid: bisection finds its start, and the result is convex by
    construction, between the penalty's result and the ellipsoid. A convex ``theta`` is
    returned unchanged.

    Parameters
    ----------
    theta : (P,) float
        Coefficients, in any fixed units.
    margin : float
        In the units of ``hess Phi`` for these coefficients.
    """
    M, Hb = _convexity_basis(degree, count)
    G0 = M @ theta
    # (a model with G <= 0 somewhere: its radii there are taken as 0.1 of the median's G)
    r0 = np.maximum(G0, 0.1 * np.median(G0)) ** -0.5
    scale = 1.0 / (tolerance * np.sqrt(count))

    def radial(th):  # the radial change's rows and Jacobian; None where G <= 0 somewhere
        G = M @ th
        if not np.all(G > 0.0):
            return None
        return (G**-0.5 - r0) * scale, M * (-0.5 * scale * G**-1.5)[:, None]

    th = np.array(theta, float)
    parts = radial(th)
    # a start with G <= 0 somewhere (not a closed surface) has no radial cost: any step
    # to G > 0 everywhere that the penalty's model proposes is taken
    res, A = parts if parts is not None else (None, M * (-0.5 * scale * r0**3)[:, None])
    h, Jh = convexity_hinge(th, Hb, margin)
    for weight in (1e3, 1e4, 1e5, 1e6):
        for _ in range(30):
            if not np.any(h > 0.5 * margin):
                return th
            Jw = weight * Jh
            lhs = A.T @ A + Jw.T @ Jw
            rhs = Jw.T @ (weight * h) + (0.0 if res is None else A.T @ res)
            step = np.linalg.solve(lhs + 1e-12 * np.trace(lhs) * np.eye(len(th)), rhs)
            cost = np.inf if res is None else res @ res + weight**2 * (h @ h)
            for _ in range(10):
                parts = radial(th - step)
                if parts is not None:
                    hinge = convexity_hinge(th - step, Hb, margin)  # the next step's too
                    if parts[0] @ parts[0] + weight**2 * (hinge[0] @ hinge[0]) < cost:
                        break
                step = 0.5 * step
            else:
                break  # no decrease at this weight: a heavier one
            th = th - step
            res, A = parts
            h, Jh = hinge
    return _blend_convex(th, M, Hb, G0, margin)


def _blend_convex(theta, M, Hb, G0, margin, steps: int = 30):
    """``(1 - t) theta + t theta_E`` with the smallest ``t`` in [0, 1] (bisection, ``steps``
    halvings) that meets :func:`convexify`'s bound; ``theta_E``: the least-squares
    ellipsoid of ``G0`` (quadratic on the sphere), or the sphere of ``G0``'s median."""
    def meets(th):
        return not np.any(convexity_hinge(th, Hb, margin)[0] > 0.5 * margin)

    d = fibonacci_directions(len(M))
    Q = np.column_stack([d[:, i] * d[:, j] for i in range(3) for j in range(i, 3)])
    target = [Q @ np.linalg.lstsq(Q, G0, rcond=None)[0], np.full(len(M), np.median(G0))]
    for G_E in target:
        theta_E = np.linalg.lstsq(M, G_E, rcond=None)[0]
        if meets(theta_E):
            break
    else:
        return theta  # (a model without a convex ellipsoid or sphere: not a closed surface)
    lo, hi = 0.0, 1.0
    for _ in range(steps):
        t = 0.5 * (lo + hi)
        lo, hi = (lo, t) if meets((1 - t) * theta + t * theta_E) else (t, hi)
    return (1 - hi) * theta + hi * theta_E


@register_body("fitted_gauge")
class GaugeModel(ImplicitConvexBody):
    """The estimator's fitted model (module docstring), a body the planners take.

    Parameters
    ----------
    degree : int
        Even polynomial degree ``L``.
    coefficients : (P,) float
        ``theta``, ``P = (L + 1)^2``, in 1 / m^2.
    """

    def __init__(self, degree: int, coefficients):
        self.degree = int(degree)
        self.coefficients = np.asarray(coefficients, float).reshape(-1)
        P = len(monomial_exponents(self.degree))
        if self.degree < 2 or self.degree % 2 or self.coefficients.shape != (P,):
            raise ValueError(f"a degree-{degree} model needs an even degree and {P} coefficients")
        if not np.all(np.isfinite(self.coefficients)):
            raise ValueError("model coefficients must be finite")
        super().__init__()

    def G(self, d: np.ndarray) -> np.ndarray:
        return monomial_jet(d, self.degree, order=0)[0] @ self.coefficients

    def phi(self, x):
        return self.phi_jet(x)[0]

    def phi_grad(self, x):
        return self.phi_jet(x)[1]

    def phi_hess(self, x):
        return self.phi_jet(x)[2]

    def phi_jet(self, x):
        """:func:`gauge_jet` (without the basis), point by point in compiled code."""
        x = np.ascontiguousarray(np.atleast_2d(x), float)
        return _gauge_jet_kernel(x, monomial_exponents(self.degree), self.coefficients)

    def radial_distance(self, d):
        return 1.0 / np.sqrt(np.maximum(self.G(d), 1e-300))

    def refine_radius(self, d, r_guess):
        return self.radial_distance(d)  # closed form: nothing to refine

    def radial_jet(self, jet, r_guess=None):
        """:meth:`ImplicitConvexBody.radial_jet` in closed form, ``r = G(d)^-1/2``, compiled.

        The radius needs no search, and its partials along the chart follow from those of
        ``G(d(u, v))``: ``r_a = -G_a / (2 G^3/2)``, ``r_ab = 3 G_a G_b / (4 G^5/2) - G_ab /
        (2 G^3/2)``. Falls back to the generic version where ``G <= 0``.
        """
        args = [np.ascontiguousarray(a, float) for a in jet]
        r, parts, ok = _gauge_radial_jet_kernel(*args, monomial_exponents(self.degree),
                                                self.coefficients)
        if not ok:
            return super().radial_jet(jet, r_guess)
        return r, tuple(parts)

    def radius_guess(self, directions):
        return self.radial_distance(directions)

    def _scale(self) -> float:
        return float(np.max(self.radial_distance(fibonacci_directions(200))))

    def convexity(self, count: int = 2000) -> float:
        """Smallest eigenvalue of ``hess Phi`` over the surface, relative to the largest.

        Positive: strictly convex (a valid body for rolling).
        """
        x = self.radial_point(fibonacci_directions(count))
        ev = np.linalg.eigvalsh(self.phi_hess(x))
        return float(ev[:, 0].min() / ev[:, -1].max())

    def to_dict(self):
        return {"shape": "fitted_gauge", "degree": self.degree,
                "coefficients": self.coefficients.tolist()}

    @classmethod
    def from_dict(cls, d):
        return cls(d["degree"], d["coefficients"])

    def __repr__(self):
        return f"GaugeModel(degree={self.degree}, radius~{self._scale():.4f})"


@njit(cache=True)
def polynomial_jet(d, E, theta, pw, gG, hG):
    """``G(d)``; its gradient and Hessian into ``gG (3,)`` and ``hG (3, 3)`` (power rule).

    Compiled, for other kernels (the simulator's step) as well. ``d (3,)`` need not be a unit
    vector; ``E (P, 3)`` int: :func:`monomial_exponents`; ``theta (P,)``: the coefficients;
    ``pw (3, L + 1)`` is scratch space for the powers of ``d``.
    """
    for i in range(3):
        pw[i, 0] = 1.0
        for k in range(1, pw.shape[1]):
            pw[i, k] = pw[i, k - 1] * d[i]
        gG[i] = 0.0
        for k in range(3):
            hG[i, k] = 0.0
    G = 0.0
    for j in range(E.shape[0]):
        e0, e1, e2 = E[j, 0], E[j, 1], E[j, 2]
        c = theta[j]
        G += c * pw[0, e0] * pw[1, e1] * pw[2, e2]
        # first derivatives: e_i d_i^(e_i - 1) times the other two factors
        f0 = e0 * pw[0, e0 - 1] if e0 > 0 else 0.0
        f1 = e1 * pw[1, e1 - 1] if e1 > 0 else 0.0
        f2 = e2 * pw[2, e2 - 1] if e2 > 0 else 0.0
        gG[0] += c * f0 * pw[1, e1] * pw[2, e2]
        gG[1] += c * pw[0, e0] * f1 * pw[2, e2]
        gG[2] += c * pw[0, e0] * pw[1, e1] * f2
        s0 = e0 * (e0 - 1) * pw[0, e0 - 2] if e0 > 1 else 0.0
        s1 = e1 * (e1 - 1) * pw[1, e1 - 2] if e1 > 1 else 0.0
        s2 = e2 * (e2 - 1) * pw[2, e2 - 2] if e2 > 1 else 0.0
        hG[0, 0] += c * s0 * pw[1, e1] * pw[2, e2]
        hG[1, 1] += c * pw[0, e0] * s1 * pw[2, e2]
        hG[2, 2] += c * pw[0, e0] * pw[1, e1] * s2
        hG[0, 1] += c * f0 * f1 * pw[2, e2]
        hG[0, 2] += c * f0 * pw[1, e1] * f2
        hG[1, 2] += c * pw[0, e0] * f1 * f2
    hG[1, 0], hG[2, 0], hG[2, 1] = hG[0, 1], hG[0, 2], hG[1, 2]
    return G


@njit(cache=True)
def gauge_point_jet(x, E, theta, pw, gG, hG, d, grad, hess):
    """``Phi`` at one point ``x (3,)``; its gradient into ``grad (3,)`` and its Hessian into
    ``hess (3, 3)`` (the module docstring's formulas).

    Compiled, for other kernels (the estimator's contact factor) as well. On return ``d (3,)``
    holds ``x / |x|`` and ``pw (3, L + 1)`` the powers of ``d`` (:func:`polynomial_jet`), so
    a caller can form the monomials there without computing the powers again.
    """
    s = np.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
    for i in range(3):
        d[i] = x[i] / s
    G = polynomial_jet(d, E, theta, pw, gG, hG)
    a = d[0] * gG[0] + d[1] * gG[1] + d[2] * gG[2]
    t0, t1, t2 = gG[0] - a * d[0], gG[1] - a * d[1], gG[2] - a * d[2]
    grad[0] = s * (2 * G * d[0] + t0)
    grad[1] = s * (2 * G * d[1] + t1)
    grad[2] = s * (2 * G * d[2] + t2)
    # P hess G P with P = I - d d^T: hG - (hG d) d^T - d (d^T hG) + (d^T hG d) d d^T
    h0 = hG[0, 0] * d[0] + hG[0, 1] * d[1] + hG[0, 2] * d[2]
    h1 = hG[1, 0] * d[0] + hG[1, 1] * d[1] + hG[1, 2] * d[2]
    h2 = hG[2, 0] * d[0] + hG[2, 1] * d[1] + hG[2, 2] * d[2]
    dhd = d[0] * h0 + d[1] * h1 + d[2] * h2
    hd = (h0, h1, h2)
    tv = (t0, t1, t2)
    for i in range(3):
        for k in range(3):
            php = hG[i, k] - hd[i] * d[k] - d[i] * hd[k] + dhd * d[i] * d[k]
            hess[i, k] = ((2 * G - a) * (1.0 if i == k else 0.0) + a * d[i] * d[k]
                          + d[i] * tv[k] + tv[i] * d[k] + php)
    return s * s * G


@njit(cache=True)
def _gauge_jet_kernel(x, E, theta):
    """``Phi``, its gradient and Hessian at ``x (n, 3)`` (:func:`gauge_point_jet`)."""
    n = x.shape[0]
    L = np.max(E[:, 0] + E[:, 1] + E[:, 2])
    phi = np.empty(n)
    grad = np.empty((n, 3))
    hess = np.empty((n, 3, 3))
    pw = np.empty((3, L + 1))
    gG = np.empty(3)
    hG = np.empty((3, 3))
    d = np.empty(3)
    for p in range(n):
        phi[p] = gauge_point_jet(x[p], E, theta, pw, gG, hG, d, grad[p], hess[p])
    return phi, grad, hess


@njit(cache=True)
def _gauge_radial_jet_kernel(d, du, dv, duu, duv, dvv, E, theta):
    """Radii ``G(d)^-1/2`` and the chart partials ``(5, n, 3)``, point by point.

    Returns ``(r, partials, ok)`` with ``ok`` False if ``G <= 0`` somewhere.
    """
    n = d.shape[0]
    L = np.max(E[:, 0] + E[:, 1] + E[:, 2])
    r = np.empty(n)
    out = np.zeros((5, n, 3))
    pw = np.empty((3, L + 1))  # d_i^k
    gG = np.empty(3)
    hG = np.empty((3, 3))
    for p in range(n):
        G = polynomial_jet(d[p], E, theta, pw, gG, hG)
        if not G > 0.0:
            return r, out, False
        rr = G ** -0.5
        r[p] = rr
        # G along the chart: G_a = grad G . d_a, G_ab = d_a^T hess G d_b + grad G . d_ab
        Gu = Gv = Guu = Guv = Gvv = 0.0
        for i in range(3):
            Gu += gG[i] * du[p, i]
            Gv += gG[i] * dv[p, i]
            Guu += gG[i] * duu[p, i]
            Guv += gG[i] * duv[p, i]
            Gvv += gG[i] * dvv[p, i]
            for m in range(3):
                Guu += du[p, i] * hG[i, m] * du[p, m]
                Guv += du[p, i] * hG[i, m] * dv[p, m]
                Gvv += dv[p, i] * hG[i, m] * dv[p, m]
        g32 = rr / G  # G^-3/2
        g52 = g32 / G  # G^-5/2
        radial_partials(out, p, d, du, dv, duu, duv, dvv, rr, -0.5 * g32 * Gu,
                        -0.5 * g32 * Gv, 0.75 * g52 * Gu * Gu - 0.5 * g32 * Guu,
                        0.75 * g52 * Gu * Gv - 0.5 * g32 * Guv,
                        0.75 * g52 * Gv * Gv - 0.5 * g32 * Gvv)
    return r, out, True
