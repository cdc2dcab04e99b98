"""The plane: the fingers' surface. ``f(a, b) = origin + a e1 + b e2``; ``M = I, K = 0, T = 0``."""

from __future__ import annotations

import numpy as np

from dexroll.geometry.surface import ParametricSurface, as_uv


class Plane(ParametricSurface):
    """A plane with orthonormal in-plane axes; its normal is ``e1 x e2``.

    Parameters
    ----------
    origin : (3,) float
    e1, e2 : (3,) float
        Orthonormal axes of the chart.
    """

    def __init__(self, origin=(0.0, 0.0, 0.0), e1=(1.0, 0.0, 0.0), e2=(0.0, 1.0, 0.0)):
        self.origin = np.asarray(origin, float)
        self.e1 = np.asarray(e1, float)
        self.e2 = np.asarray(e2, float)
        if abs(self.e1 @ self.e2) > 1e-12 or abs(np.linalg.norm(self.e1) - 1) > 1e-12:
            raise ValueError("plane axes must be orthonormal")

    def evaluate(self, uv):
        uv = as_uv(uv)
        return self.origin + uv[:, :1] * self.e1 + uv[:, 1:] * self.e2

    def derivatives(self, uv):
        uv = as_uv(uv)
        n = uv.shape[0]
        z = np.zeros((n, 3))
        return np.tile(self.e1, (n, 1)), np.tile(self.e2, (n, 1)), z, z.copy(), z.copy()


def lower_finger() -> Plane:
    """The lower finger: plane z = 0 of B, normal +z, chart coordinates = B's (x, y)."""
    return Plane()


def upper_finger(q1: float) -> Plane:
    """The upper finger in its own coordinates: plane z = q1, normal -z (axes +x, -y)."""
    return Plane(origin=(0.0, 0.0, q1), e1=(1.0, 0.0, 0.0), e2=(0.0, -1.0, 0.0))
