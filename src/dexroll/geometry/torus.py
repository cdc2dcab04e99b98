"""The torus: a closed, non-convex surface (negative curvature on its inner side).

``f(u, v) = ((Rt + r cos v) cos u, (Rt + r cos v) sin u, r sin v)``, ``u`` around the axis,
``v`` around the tube. The chart is regular everywhere; the atlas holds it twice, shifted by
``pi`` in both angles, so that each point is interior to a chart's domain (-pi, pi)^2.
"""

from __future__ import annotations

import numpy as np

from dexroll.geometry.surface import Chart, as_uv


class TorusChart(Chart):
    """One chart of the torus, with domain centred on ``(u0, v0)``."""

    def __init__(self, major: float, minor: float, offset=(0.0, 0.0)):
        if not (0 < minor < major):
            raise ValueError("torus needs 0 < minor < major")
        self.Rt, self.r = float(major), float(minor)
        self.offset = np.asarray(offset, float)

    def evaluate(self, uv):
        uv = as_uv(uv)
        u, v = uv[:, 0], uv[:, 1]
        rho = self.Rt + self.r * np.cos(v)
        return np.stack([rho * np.cos(u), rho * np.sin(u), self.r * np.sin(v)], -1)

    def derivatives(self, uv):
        uv = as_uv(uv)
        u, v = uv[:, 0], uv[:, 1]
        cu, su, cv, sv = np.cos(u), np.sin(u), np.cos(v), np.sin(v)
        rho = self.Rt + self.r * cv
        r, z = self.r, np.zeros_like(u)
        fu = np.stack([-rho * su, rho * cu, z], -1)
        fv = np.stack([-r * sv * cu, -r * sv * su, r * cv], -1)
        fuu = np.stack([-rho * cu, -rho * su, z], -1)
        fuv = np.stack([r * sv * su, -r * sv * cu, z], -1)
        fvv = np.stack([-r * cv * cu, -r * cv * su, -r * sv], -1)
        return fu, fv, fuu, fuv, fvv

    def inverse(self, points):
        p = np.atleast_2d(points)
        u = np.arctan2(p[:, 1], p[:, 0])
        rho = np.hypot(p[:, 0], p[:, 1])
        v = np.arctan2(p[:, 2], rho - self.Rt)
        wrap = lambda a, c: (a - c + np.pi) % (2 * np.pi) - np.pi + c  # noqa: E731
        return np.stack([wrap(u, self.offset[0]), wrap(v, self.offset[1])], -1)

    def regularity(self, uv):
        # distance to the domain's seam, scaled to (0, 1]
        d = np.abs((as_uv(uv) - self.offset + np.pi) % (2 * np.pi) - np.pi)
        return 1.0 - np.max(d, axis=1) / np.pi + 1e-12


class Torus:
    """A torus with major radius ``major`` and tube radius ``minor`` around O's z axis."""

    def __init__(self, major: float, minor: float):
        self.charts = [TorusChart(major, minor), TorusChart(major, minor, (np.pi, np.pi))]

    def best_chart(self, points):
        pts = np.atleast_2d(points)
        uvs = np.stack([c.inverse(pts) for c in self.charts])
        reg = np.stack([c.regularity(uv) for c, uv in zip(self.charts, uvs)])
        k = np.argmax(reg, axis=0)
        return k, uvs[k, np.arange(pts.shape[0])]
