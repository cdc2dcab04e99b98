"""A smooth, strictly convex superquadric.

Barr's superellipsoid ``|x/a|^(2/e2) + |y/b|^(2/e2) + ... = 1`` has flat points (zero
curvature) at the ends of its axes when an exponent is below 1 and cusps (unbounded curvature)
when above 1; both break rolling kinematics, whose equations invert the curvature. dexroll's
superquadric replaces each power ``|t|^p`` by the regularized power

    G_p(t) = ((t^2 + delta^2)^(p/2) - delta^p) / ((1 + delta^2)^(p/2) - delta^p),

which is smooth, even, strictly convex for ``p >= 1`` and ``delta > 0``, with ``G_p(0) = 0`` and
``G_p(1) = 1``. The body is ``G_{2/e2}(x/a) + G_{2/e2}(y/b) + G_{2/e1}(z/c) <= 1``: semi-axes are
exactly ``a, b, c``; ``e1`` shapes the latitude (z) profile and ``e2`` the longitude (xy)
profile as in Barr's; ``e = 1`` gives the ellipsoid exactly, ``e < 1`` boxier, ``e > 1`` rounder
diamonds. Exponents lie in [0.25, 1.5]: beyond 1.5 the tips are so sharp (curvature growing
like ``delta^(p-2)``) that the support map's Newton iteration is no longer reliable.
"""

from __future__ import annotations

import numpy as np

from dexroll.geometry.body import register_body
from dexroll.geometry.implicit import ImplicitConvexBody

EXPONENT_RANGE = (0.25, 1.5)


@register_body("superquadric")
class Superquadric(ImplicitConvexBody):
    """Smooth strictly convex superquadric (see the module docstring).

    Parameters
    ----------
    axes : (3,) float
        Semi-axes ``(a, b, c)``, metres.
    exponents : (2,) float
        ``(e1, e2)`` in [0.25, 1.5]: latitude (z) and longitude (xy) shape exponents.
    delta : float
        Regularization of the powers, relative to the semi-axis (default 0.1).
    """

    def __init__(self, axes, exponents=(1.0, 1.0), delta: float = 0.1):
        self.axes = np.asarray(axes, float).reshape(3)
        self.exponents = np.asarray(exponents, float).reshape(2)
        self.delta = float(delta)
        if not np.all(np.isfinite(self.axes)) or np.any(self.axes <= 0):
            raise ValueError(f"superquadric axes must be positive, got {self.axes}")
        if np.any(~np.isfinite(self.exponents)) or np.any(self.exponents < EXPONENT_RANGE[0]) or (
            np.any(self.exponents > EXPONENT_RANGE[1])
        ):
            raise ValueError(
                f"superquadric exponents must lie in [{EXPONENT_RANGE[0]}, {EXPONENT_RANGE[1]}], "
                f"got {self.exponents.tolist()}"
            )
        if not 0 < self.delta < 1:
            raise ValueError("superquadric delta must lie in (0, 1)")
        e1, e2 = self.exponents
        self.powers = np.array([2 / e2, 2 / e2, 2 / e1])
        self._norm = (1.0 + self.delta**2) ** (self.powers / 2) - self.delta**self.powers
        super().__init__()

    def _parts(self, x, order: int):
        """Per-axis regularized powers of ``x / axes`` and their derivatives up to ``order``."""
        t = np.atleast_2d(x) / self.axes
        p, d2 = self.powers, self.delta**2
        w = t * t + d2
        wp = w ** (p / 2 - 2)
        norm = self._norm
        out = [(w * w * wp - self.delta**p) / norm]
        if order >= 1:
            out.append(p * t * w * wp / norm / self.axes)
        if order >= 2:
            out.append(p * wp * ((p - 1) * t * t + d2) / norm / self.axes**2)
        return out

    def phi_jet(self, x):
        g, g1, g2 = self._parts(x, 2)
        H = np.zeros(g.shape + (3,))
        idx = np.arange(3)
        H[:, idx, idx] = g2
        return g.sum(1), g1, H

    def phi(self, x):
        return self._parts(x, 0)[0].sum(1)

    def phi_and_grad(self, x):
        g, g1 = self._parts(x, 1)
        return g.sum(1), g1

    def phi_grad(self, x):
        return self._parts(x, 1)[1]

    def phi_hess(self, x):
        return self.phi_jet(x)[2]

    def radius_guess(self, directions):
        # the unregularized superquadric's radius, sum |r d_i / a_i|^p_i = 1, with one mean power
        t = np.abs(directions / self.axes)
        p = float(np.mean(self.powers))
        return np.sum(t ** self.powers, axis=1) ** (-1.0 / p)

    def to_dict(self):
        return {"shape": "superquadric", "axes": self.axes.tolist(),
                "exponents": self.exponents.tolist(), "delta": self.delta}

    @classmethod
    def from_dict(cls, d):
        return cls(d["axes"], d.get("exponents", (1.0, 1.0)), d.get("delta", 0.1))

    def __repr__(self):
        return (f"Superquadric(axes={self.axes.tolist()}, exponents={self.exponents.tolist()}, "
                f"delta={self.delta})")
