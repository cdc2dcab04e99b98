"""The parametric-surface abstraction: a chart ``f(u, v) -> R^3`` and what derives from it.

Only :meth:`ParametricSurface.evaluate` and :meth:`ParametricSurface.derivatives` are
abstract; normals, frames and Montana's forms derive from them in :mod:`dexroll.geometry.forms`.
A :class:`Chart` is a surface patch of a closed body that can also be inverted.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from dexroll.geometry.forms import MontanaForms, gauss_frame, montana_forms


def as_uv(uv: np.ndarray) -> np.ndarray:
    """Coordinates as a float ``(n, 2)`` array (a single ``(2,)`` pair becomes ``(1, 2)``)."""
    return np.atleast_2d(np.asarray(uv, dtype=float))


class ParametricSurface(ABC):
    """A chart ``f(u, v)`` with analytic first and second partial derivatives."""

    @abstractmethod
    def evaluate(self, uv: np.ndarray) -> np.ndarray:
        """Points of the surface.

        Parameters
        ----------
        uv : (n, 2) float

        Returns
        -------
        (n, 3) float
        """

    @abstractmethod
    def derivatives(
        self, uv: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """First and second partials ``(f_u, f_v, f_uu, f_uv, f_vv)``, each ``(n, 3)``."""

    def normal(self, uv: np.ndarray) -> np.ndarray:
        """Unit normal (the Gauss map), ``(n, 3)``, along ``f_u x f_v``."""
        return self.frame(uv)[..., 2]

    def frame(self, uv: np.ndarray) -> np.ndarray:
        """Normalized Gauss frame, ``(n, 3, 3)`` with columns ``[x, y, n]``."""
        fu, fv, *_ = self.derivatives(as_uv(uv))
        return gauss_frame(fu, fv)

    def points_and_forms(self, uv: np.ndarray) -> tuple[np.ndarray, MontanaForms]:
        """``(evaluate(uv), forms(uv))`` at once; override where they share work."""
        return self.evaluate(uv), self.forms(uv)

    def forms(self, uv: np.ndarray) -> MontanaForms:
        """Montana's metric, curvature and torsion forms at ``uv`` (see :mod:`.forms`)."""
        return montana_forms(*self.derivatives(as_uv(uv)))


class Chart(ParametricSurface):
    """A chart of a closed surface: invertible on its domain, with a regularity measure."""

    @abstractmethod
    def inverse(self, points: np.ndarray) -> np.ndarray:
        """Coordinates of surface points in this chart.

        Parameters
        ----------
        points : (n, 3) float
            Points on the surface (in the body frame).

        Returns
        -------
        (n, 2) float
        """

    @abstractmethod
    def regularity(self, uv: np.ndarray) -> np.ndarray:
        """How far from the chart's singular set, in (0, 1]; below 0.3 change chart.

        Parameters
        ----------
        uv : (n, 2) float

        Returns
        -------
        (n,) float
        """
