"""Direction charts: latitude/longitude on the unit sphere with a chosen pole axis.

Chart ``k`` maps ``(u, v)`` (``u`` longitude, ``v`` latitude) to the unit direction
``d = P_k (cos v cos u, cos v sin u, sin v)``. ``P_0 = I`` has its poles on +-z (the paper's
chart); ``P_1`` puts them on +-x, so every direction is regular (``|cos v| >= 1/sqrt(2)``) in one
of the two. Closed convex bodies build their atlases from these.
"""

from __future__ import annotations

import numpy as np

# pole axes of the atlas: identity (poles +-z) and the cyclic permutation (poles +-x)
POLE_ROTATIONS = (
    np.eye(3),
    np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
)


def direction_jet(uv: np.ndarray, P: np.ndarray):
    """Unit direction and its partials for the lat/long chart with pole rotation ``P``.

    Parameters
    ----------
    uv : (n, 2) float
    P : (3, 3) float

    Returns
    -------
    d, du, dv, duu, duv, dvv : (n, 3) float
    """
    u, v = uv[:, 0], uv[:, 1]
    cu, su, cv, sv = np.cos(u), np.sin(u), np.cos(v), np.sin(v)
    z = np.zeros_like(u)
    d = np.stack([cv * cu, cv * su, sv], -1)
    du = np.stack([-cv * su, cv * cu, z], -1)
    dv = np.stack([-sv * cu, -sv * su, cv], -1)
    duu = np.stack([-cv * cu, -cv * su, z], -1)
    duv = np.stack([sv * su, -sv * cu, z], -1)
    dvv = -d
    return tuple(a @ P.T for a in (d, du, dv, duu, duv, dvv))


def direction_inverse(dirs: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Lat/long coordinates of directions (need not be unit) in the chart with rotation ``P``.

    Parameters
    ----------
    dirs : (n, 3) float
    P : (3, 3) float

    Returns
    -------
    (n, 2) float
        ``u`` in (-pi, pi], ``v`` in [-pi/2, pi/2].
    """
    loc = np.asarray(dirs, float) @ P
    loc = loc / np.linalg.norm(loc, axis=-1, keepdims=True)
    u = np.arctan2(loc[:, 1], loc[:, 0])
    v = np.arctan2(loc[:, 2], np.hypot(loc[:, 0], loc[:, 1]))
    return np.stack([u, v], -1)


def direction_regularity(uv: np.ndarray) -> np.ndarray:
    """``|cos v|``: 1 on the chart's equator, 0 at its poles."""
    return np.abs(np.cos(np.asarray(uv, float)[:, 1]))
