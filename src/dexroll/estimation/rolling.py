"""Rolling odometry: the object's motion between samples from joints and the lower contact.

With no slip and no spin (``conventions.md``), the object's angular velocity in B is
``Omega = (-q3' / q1, q2' / q1, 0)`` and it turns about the lower contact point ``c``, which is
instantaneously at rest: ``p' = -Omega x (c - p)``. Between two samples this is the motion of
B (applied on the left of ``T_B_O``)

    D = (dR, c - dR c),     dR = exp([dtheta]x),   dtheta = (-dq3, dq2, 0) / q1_mid,

with ``c`` the midpoint of the two sensed lower contacts: ``T(t_{i+1}) = D_i T(t_i)``.
"""

from __future__ import annotations

import numpy as np

from dexroll.geometry.rotations import exp_so3


def fill_missing(points: np.ndarray) -> np.ndarray:
    """Replace NaN rows by the nearest earlier valid row (or the first valid one), ``(n, 3)``."""
    pts = np.asarray(points, float).copy()
    ok = np.all(np.isfinite(pts), axis=1)
    if not ok.any():
        return np.zeros_like(pts)
    idx = np.where(ok, np.arange(len(pts)), 0)
    np.maximum.accumulate(idx, out=idx)
    idx[: np.argmax(ok)] = np.argmax(ok)
    return pts[idx]


def rolling_increments(q: np.ndarray, lower: np.ndarray, width_offset=None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The motions ``D_i`` of B taking ``T(t_i)`` to ``T(t_{i+1})`` (module docstring).

    Parameters
    ----------
    q : (n, 3) float
        Joints.
    lower : (n, 3) float
        Sensed lower contact points in B (NaN rows are filled from earlier ones).
    width_offset : (n,) float, optional
        The object's width minus ``q1`` (compressed finger pads), m: the lever arm of the
        rolling is ``q1 + width_offset``.

    Returns
    -------
    dR : (n - 1, 3, 3) float
    dt : (n - 1, 3) float
    """
    q = np.asarray(q, float)
    c = fill_missing(lower)
    dq = np.diff(q, axis=0)
    w = q[:, 0] if width_offset is None else q[:, 0] + width_offset
    q1 = 0.5 * (w[1:] + w[:-1])
    dtheta = np.stack([-dq[:, 2], dq[:, 1], np.zeros(len(dq))], 1) / q1[:, None]
    dR = exp_so3(dtheta)
    cm = 0.5 * (c[1:] + c[:-1])
    cm[:, 2] = 0.0
    return dR, cm - np.einsum("nij,nj->ni", dR, cm)


def integrate(dR: np.ndarray, dt: np.ndarray, R0: np.ndarray, p0: np.ndarray):
    """Poses ``T(t_i) = D_{i-1} ... D_0 T(t_0)``: ``R (n, 3, 3)``, ``p (n, 3)``."""
    n = len(dR) + 1
    R = np.empty((n, 3, 3))
    p = np.empty((n, 3))
    R[0], p[0] = R0, p0
    for i in range(n - 1):
        R[i + 1] = dR[i] @ R[i]
        p[i + 1] = dR[i] @ p[i] + dt[i]
    return R, p


def rolled_angles(dR: np.ndarray) -> np.ndarray:
    """Rotation angle of each increment, ``(n - 1,)`` rad."""
    c = np.clip((np.trace(dR, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    return np.arccos(c)
