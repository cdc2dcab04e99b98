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


def _unit(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nrm = np.linalg.norm(a, axis=-1, keepdims=True)
    return a / nrm, nrm


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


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
    n, _ = _unit(np.cross(fu, fv))
    x, _ = _unit(fu)
    y = np.cross(n, x)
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
    N = np.cross(fu, fv)
    n, nN = _unit(N)
    x, nfu = _unit(fu)
    y = np.cross(n, x)
    # derivatives of the unit normal and of the unit x axis
    Nu = np.cross(fuu, fv) + np.cross(fu, fuv)
    Nv = np.cross(fuv, fv) + np.cross(fu, fvv)
    nu = (Nu - n * _dot(n, Nu)[..., None]) / nN
    nv = (Nv - n * _dot(n, Nv)[..., None]) / nN
    xu = (fuu - x * _dot(x, fuu)[..., None]) / nfu
    xv = (fuv - x * _dot(x, fuv)[..., None]) / nfu

    M = np.zeros(fu.shape[:-1] + (2, 2))
    M[..., 0, 0] = nfu[..., 0]
    M[..., 0, 1] = _dot(x, fv)
    M[..., 1, 1] = _dot(y, fv)
    # inverse of the upper-triangular M
    Minv = np.zeros_like(M)
    Minv[..., 0, 0] = 1.0 / M[..., 0, 0]
    Minv[..., 1, 1] = 1.0 / M[..., 1, 1]
    Minv[..., 0, 1] = -M[..., 0, 1] / (M[..., 0, 0] * M[..., 1, 1])

    A = np.stack(
        [np.stack([_dot(x, nu), _dot(x, nv)], -1), np.stack([_dot(y, nu), _dot(y, nv)], -1)], -2
    )
    K = A @ Minv
    K = 0.5 * (K + np.swapaxes(K, -1, -2))  # symmetric up to rounding
    Trow = np.stack([_dot(y, xu), _dot(y, xv)], -1)
    T = np.einsum("...i,...ij->...j", Trow, Minv)
    return MontanaForms(M=M, K=K, T=T, frame=np.stack([x, y, n], axis=-1))
