"""Rotation kernels on arrays: SO(3) exp/log, quaternions (w, x, y, z), skew matrices.

Every function accepts a leading batch axis; single values work too.
"""

from __future__ import annotations

import math

import numpy as np


def skew(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices ``[w]x``.

    Parameters
    ----------
    w : (..., 3) float

    Returns
    -------
    (..., 3, 3) float
    """
    w = np.asarray(w, dtype=float)
    z = np.zeros(w.shape[:-1])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], -1),
            np.stack([w[..., 2], z, -w[..., 0]], -1),
            np.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def exp_so3(r: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation matrices from rotation vectors.

    Parameters
    ----------
    r : (..., 3) float
        Rotation vectors (axis times angle, radians).

    Returns
    -------
    (..., 3, 3) float
    """
    r = np.asarray(r, dtype=float)
    th = np.linalg.norm(r, axis=-1)[..., None, None]
    K = skew(r)
    small = th < 1e-6
    th_s = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(th_s) / th_s)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(th_s)) / th_s**2)
    return np.eye(3) + a * K + b * (K @ K)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors from rotation matrices (inverse of :func:`exp_so3`, angle in [0, pi]).

    Parameters
    ----------
    R : (..., 3, 3) float

    Returns
    -------
    (..., 3) float
    """
    return quat_to_rotvec(matrix_to_quat(R))


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle of rotation matrices, radians in [0, pi] (robust near 0 and pi).

    Parameters
    ----------
    R : (..., 3, 3) float

    Returns
    -------
    (...,) float
    """
    return np.linalg.norm(log_so3(R), axis=-1)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), w >= 0, from rotation matrices (Shepperd's method).

    Parameters
    ----------
    R : (..., 3, 3) float

    Returns
    -------
    (..., 4) float
    """
    R = np.asarray(R, dtype=float)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = np.trace(R, axis1=1, axis2=2)
    diag = np.stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], -1)
    cand = np.stack([tr, diag[:, 0], diag[:, 1], diag[:, 2]], -1)
    k = np.argmax(cand, axis=-1)
    q = np.empty((R.shape[0], 4))
    for case in range(4):
        m = k == case
        if not m.any():
            continue
        Rm = R[m]
        if case == 0:
            s = 2.0 * np.sqrt(1.0 + tr[m])
            q[m] = np.stack([0.25 * s, (Rm[:, 2, 1] - Rm[:, 1, 2]) / s,
                             (Rm[:, 0, 2] - Rm[:, 2, 0]) / s, (Rm[:, 1, 0] - Rm[:, 0, 1]) / s], -1)
        else:
            i = case - 1
            j, l = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(1.0 + Rm[:, i, i] - Rm[:, j, j] - Rm[:, l, l])
            qi = np.empty((Rm.shape[0], 4))
            qi[:, 0] = (Rm[:, l, j] - Rm[:, j, l]) / s
            qi[:, 1 + i] = 0.25 * s
            qi[:, 1 + j] = (Rm[:, j, i] + Rm[:, i, j]) / s
            qi[:, 1 + l] = (Rm[:, l, i] + Rm[:, i, l]) / s
            q[m] = qi
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(shape + (4,))


def matrix_to_quat_1(R) -> tuple[float, float, float, float]:
    """One rotation matrix's :func:`matrix_to_quat` in plain floats (for control loops).

    The same arithmetic in the same order (the same Shepperd case, the same normalization):
    the same quaternion bit for bit, without the batch machinery's cost (tens of
    microseconds for a single matrix).

    Parameters
    ----------
    R : (3, 3) floats
        Rows of a rotation matrix (nested sequences of floats).

    Returns
    -------
    4 floats
        The unit quaternion (w, x, y, z), w >= 0.
    """
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = R
    tr = a00 + a11 + a22
    if tr >= a00 and tr >= a11 and tr >= a22:  # argmax's first maximum, as the batch one
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (a21 - a12) / s, (a02 - a20) / s, (a10 - a01) / s
    elif a00 >= a11 and a00 >= a22:
        s = 2.0 * math.sqrt(1.0 + a00 - a11 - a22)
        w, x, y, z = (a21 - a12) / s, 0.25 * s, (a10 + a01) / s, (a20 + a02) / s
    elif a11 >= a22:
        s = 2.0 * math.sqrt(1.0 + a11 - a22 - a00)
        w, x, y, z = (a02 - a20) / s, (a01 + a10) / s, 0.25 * s, (a21 + a12) / s
    else:
        s = 2.0 * math.sqrt(1.0 + a22 - a00 - a11)
        w, x, y, z = (a10 - a01) / s, (a02 + a20) / s, (a12 + a21) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w / n < 0:
        n = -n
    return w / n, x / n, y / n, z / n


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from quaternions (w, x, y, z); normalizes its input.

    Parameters
    ----------
    q : (..., 4) float

    Returns
    -------
    (..., 3, 3) float
    """
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors from quaternions (w, x, y, z), angle in [0, pi].

    Parameters
    ----------
    q : (..., 4) float

    Returns
    -------
    (..., 3) float
    """
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    ang = 2.0 * np.arctan2(s, q[..., 0])
    small = s < 1e-12
    scale = np.where(small, 2.0, ang / np.where(small, 1.0, s))
    return v * scale[..., None]


def rotvec_to_quat(r: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) from rotation vectors.

    Parameters
    ----------
    r : (..., 3) float

    Returns
    -------
    (..., 4) float
    """
    r = np.asarray(r, dtype=float)
    th = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * th
    small = th < 1e-8
    k = np.where(small, 0.5 - th**2 / 48.0, np.sin(half) / np.where(small, 1.0, th))
    return np.concatenate([np.cos(half), r * k], -1)
