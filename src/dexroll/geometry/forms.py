"""Montana's forms from a chart's partial derivatives: the one place they are computed.

For a chart ``f(u, v)`` with outward normal ``n = f_u x f_v / |f_u x f_v|`` the normalized
Gauss frame is ``x = f_u / |f_u|``, ``y = n x x``, ``z = n`` (right-handed; for a non-orthogonal
chart ``y`` is the orthonormalized ``f_v`` direction). Then

* metric form ``M = [x y]^T [f_u f_v]`` (upper triangular; ``diag(|f_u|, |f_v|)`` when
  ``f_u . f_v = 0``), so that tangent velocity ``= [x y] M alpha_dot``;
* curvature form ``K = [x y]^T [n_u n_v] M^-1`` (symmetric; ``I / R`` on a sphere);
* torsion form ``T = y^T [x_u x_v] M^-1`` (the connection form of the frame).

These are Montana's (1988) forms; with an orthogonal chart they reduce to the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MontanaForms:
    """Montana's forms at ``n`` points of a surface.

    Attributes
    ----------
    M : (n, 2, 2) float
        Metric form.
    K : (n, 2, 2) float
        Curvature form (symmetric; positive definite on a convex body with outward normal).
    T : (n, 2) float
        Torsion form (a row vector per point).
    frame : (n, 3, 3) float
        Gauss frame, columns ``[x, y, n]``.
    """

    M: np.ndarray
    K: np.ndarray
    T: np.ndarray
    frame: np.ndarray


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of ``(n, 3)`` arrays (np.cross is slow on small arrays)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], -1)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(-1)


def _unit(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nrm = np.sqrt(_dot(a, a))[..., None]
    return a / nrm, nrm


def gauss_frame(fu: np.ndarray, fv: np.ndarray) -> np.ndarray:
    """The normalized Gauss frame from first partials.

    Parameters
    ----------
    fu, fv : (n, 3) float

    Returns
    -------
    (n, 3, 3) float
        Columns ``[x, y, n]``.
    """
    n, _ = _unit(_cross(fu, fv))
    x, _ = _unit(fu)
    y = _cross(n, x)
    return np.stack([x, y, n], axis=-1)


def montana_forms(
    fu: np.ndarray, fv: np.ndarray, fuu: np.ndarray, fuv: np.ndarray, fvv: np.ndarray
) -> MontanaForms:
    """Montana's metric, curvature and torsion forms from first and second partials.

    Parameters
    ----------
    fu, fv, fuu, fuv, fvv : (n, 3) float
        Partial derivatives of the chart at ``n`` points.

    Returns
    -------
    MontanaForms
    """
    N = _cross(fu, fv)
    n, nN = _unit(N)
    x, nfu = _unit(fu)
    y = _cross(n, x)
    # derivatives of the unit normal and of the unit x axis
    Nu = _cross(fuu, fv) + _cross(fu, fuv)
    Nv = _cross(fuv, fv) + _cross(fu, fvv)
    nu = (Nu - n * _dot(n, Nu)[..., None]) / nN
    nv = (Nv - n * _dot(n, Nv)[..., None]) / nN
    xu = (fuu - x * _dot(x, fuu)[..., None]) / nfu
    xv = (fuv - x * _dot(x, fuv)[..., None]) / nfu

    # M = [[|f_u|, x.f_v], [0, y.f_v]] and its inverse, written out (upper triangular)
    m00, m01, m11 = nfu[..., 0], _dot(x, fv), _dot(y, fv)
    z = np.zeros_like(m00)
    M = np.stack([np.stack([m00, m01], -1), np.stack([z, m11], -1)], -2)
    i00, i11 = 1.0 / m00, 1.0 / m11
    i01 = -m01 * i00 * i11
    # A = [x y]^T [n_u n_v]; K = A M^-1, symmetric up to rounding
    a00, a01, a10, a11 = _dot(x, nu), _dot(x, nv), _dot(y, nu), _dot(y, nv)
    k00 = a00 * i00
    k01 = a00 * i01 + a01 * i11
    k10 = a10 * i00
    k11 = a10 * i01 + a11 * i11
    ks = 0.5 * (k01 + k10)
    K = np.stack([np.stack([k00, ks], -1), np.stack([ks, k11], -1)], -2)
    t0, t1 = _dot(y, xu), _dot(y, xv)
    T = np.stack([t0 * i00, t0 * i01 + t1 * i11], -1)
    return MontanaForms(M=M, K=K, T=T, frame=np.stack([x, y, n], axis=-1))
