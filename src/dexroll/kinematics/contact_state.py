"""The lower contact's state: one layout for every part of the project.

The state of the lower contact on object chart ``k`` is

    s = (x, y, u, v, psi),

the contact point on the lower finger (B's x, y; m), on the object (the chart's coordinates
``(u, v)``) and Montana's angle ``psi`` (rad) between the finger's x axis (B's) and the
object's contact-frame x axis (``docs/kinematics.md``). Arrays of states are ``(..., 5)`` in
this order everywhere: the contact kinematics (:mod:`dexroll.kinematics.hand`), the
continuation planner's flows, Jacobians (rows in this order) and dense plans, and the exact
sphere planner's closed-form flows (:mod:`dexroll.planning.sphere.flows`). Index with the
names below, never with bare numbers, and build states with :func:`pack`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PSI", "STATE_SIZE", "U", "UV", "V", "X", "XY", "Y", "pack"]

X, Y, U, V, PSI = 0, 1, 2, 3, 4  # indices of the state's entries
XY = slice(X, Y + 1)  # the contact point on the finger, m
UV = slice(U, V + 1)  # the contact point in the object's chart
STATE_SIZE = 5


def pack(xy, uv, psi) -> np.ndarray:
    """States ``(n, 5)`` from their parts ``xy (n, 2)``, ``uv (n, 2)``, ``psi (n,)``
    (a single state ``(5,)`` from parts ``(2,), (2,), ()``)."""
    xy, uv, psi = np.asarray(xy, float), np.asarray(uv, float), np.asarray(psi, float)
    out = np.empty(np.broadcast_shapes(xy.shape[:-1], uv.shape[:-1], psi.shape) + (STATE_SIZE,))
    out[..., XY] = xy
    out[..., UV] = uv
    out[..., PSI] = psi
    return out
