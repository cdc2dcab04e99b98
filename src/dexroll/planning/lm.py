"""Minimum-norm Levenberg-Marquardt for underdetermined equations ``r(x) = 0``.

With m equations (the five endpoint equations) and n >= m unknowns, the step is the
minimum-norm solution of the damped linearization,

    dx = -J^T (J J^T + lam mu I)^-1 r,      mu = trace(J J^T) / m,

optionally restricted to the null space of fixed linear rows ``C`` (``C dx = 0``: the active
workspace bounds of the sphere's minimum-energy planner) by stacking them under J. The
damping shrinks after an accepted step and grows after a rejected one (:class:`Damping`: the
factors, and ``mu I`` or Marquardt's ``diag(J J^T) + I`` as the damping matrix); a step's
largest entry is capped at ``max_step`` (:func:`cap_step`). Where the observed quadratic convergence
(``|r_new| ~ K |r|^2``) predicts that a step lands below ``tol``, the step is evaluated without
the Jacobian (a cheaper evaluation for the continuation planner's kernels), which is computed
only if it does not.

The continuation planner's corrector and the exact sphere planner
(:func:`~dexroll.planning.sphere.problem.solve_durations`, with :data:`MARQUARDT` damping)
use this implementation. The sphere's minimum-energy solver runs the same algorithm, with
:data:`LEVENBERG`'s constants, compiled inside its numba kernel
(:func:`~dexroll.planning.sphere.energy._restore_kernel`; its tests check that both take the
same steps). The exact sphere planner's race
(:func:`~dexroll.planning.sphere.batch.batch_lm`) is a different algorithm, one LM trial per
step for a whole batch of starts at once, and shares :class:`Damping` and :func:`cap_step`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["LEVENBERG", "MARQUARDT", "Damping", "LMResult", "cap_step", "min_norm_lm"]


@dataclass(frozen=True)
class Damping:
    """How the damping ``lam`` of the normal equations moves, and the matrix it scales.

    Attributes
    ----------
    scaled : bool
        False: ``J J^T + lam mu I``, ``mu = trace(J J^T) / m`` (one scale for all equations).
        True: ``J J^T + lam (diag(J J^T) + I)`` (Marquardt's scaling per equation; the
        ``I`` keeps it definite where an equation's Jacobian row vanishes).
    lam0 : float
        Damping of the first step.
    shrink, grow : float
        ``lam / shrink`` (not below ``lam_min``) after an accepted step, ``lam * grow`` after
        a rejected one.
    lam_min : float
    tries : int
        Damping increases per iteration before the solver gives up.
    """

    scaled: bool = False
    lam0: float = 1e-6
    shrink: float = 5.0
    grow: float = 4.0
    lam_min: float = 1e-9
    tries: int = 16

    def diagonal(self, A: np.ndarray) -> np.ndarray:
        """The damping matrix's diagonal ``(..., m)`` (per unit lam) for Gram matrices
        ``A (..., m, m)``."""
        d = A.diagonal(0, -2, -1)
        if self.scaled:
            return d + 1.0
        mu = d.sum(-1, keepdims=True) / A.shape[-1]  # the trace's own summation
        return np.repeat(mu, d.shape[-1], axis=-1)

    def update(self, lam, accepted):
        """The next damping after an accepted / rejected step: a float from a float (the
        scalar solver's), an array ``(G,)`` from arrays ``(G,)`` (the batched race's)."""
        if isinstance(lam, float):
            return max(lam / self.shrink, self.lam_min) if accepted else lam * self.grow
        return np.where(accepted, np.maximum(lam / self.shrink, self.lam_min), lam * self.grow)


LEVENBERG = Damping()  # the continuation planner's and the minimum-energy restoration's
MARQUARDT = Damping(scaled=True, shrink=10.0, grow=8.0, lam_min=1e-12, tries=10)
"""The exact sphere planner's (the damping its guesses and its race were tuned with)."""


def cap_step(step: np.ndarray, max_step: float) -> np.ndarray:
    """Steps ``(..., n)`` scaled down so that no entry exceeds ``max_step`` in magnitude."""
    n = np.abs(step).max(axis=-1, keepdims=True)
    if step.ndim == 1:  # the scalar solver's: a float comparison, not three array operations
        n = float(n[0])
        return step * (max_step / n) if n > max_step else step
    return step * np.minimum(1.0, max_step / np.maximum(n, 1e-300))


@dataclass(frozen=True)
class LMResult:
    """The end of a minimum-norm LM run.

    Attributes
    ----------
    x : (n,) float
    r : (m,) float
        Residual at x.
    J : (m, n) float or None
        Jacobian at x (None where the last step was taken without it).
    aux : object
        What the evaluation returned with them at x.
    residual : float
        ``|r|``.
    iterations : int
    """

    x: np.ndarray
    r: np.ndarray
    J: np.ndarray
    aux: object
    residual: float
    iterations: int

    def to_dict(self) -> dict:
        return {"x": np.asarray(self.x).tolist(), "residual": self.residual,
                "iterations": self.iterations}


def min_norm_lm(evaluate: Callable, x0: np.ndarray, tol: float, max_iter: int,
                max_step: float = math.inf, keep: np.ndarray | None = None,
                damping: Damping = LEVENBERG,
                give_up: tuple[int, float] | None = None) -> LMResult:
    """Solve ``r(x) = 0`` from x0 by minimum-norm Levenberg-Marquardt steps.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(x, jacobian: bool) -> (r (m,), J (m, n) or None, aux)``; an infinite
        residual marks a point outside the domain (the step is rejected).
    x0 : (n,) float
    tol : float
        Stop when ``|r| <= tol``.
    max_iter : int
        Accepted steps at most.
    max_step : float
        Cap of a step's largest entry.
    keep : (k, n) float, optional
        Linear rows the steps leave unchanged.
    damping : Damping
    give_up : (int, float), optional
        ``(k, r_max)``: stop after k steps if ``|r|`` is still above r_max (a start that
        is not converging, where the caller has others to try).

    Returns
    -------
    LMResult
        Where it stopped (``residual > tol`` when it stalled or ran out of iterations).
    """
    x = np.array(x0, float).reshape(-1)
    r, J, aux = evaluate(x, True)
    f = float(r @ r)
    if not np.isfinite(f):
        return LMResult(x, r, J, aux, math.inf, 0)
    k = 0 if keep is None else len(keep)
    lam = float(damping.lam0)
    it = 0
    K = math.inf  # observed |r_new| / |r|^2
    while f > tol * tol and it < max_iter:
        if give_up is not None and it >= give_up[0] and f > give_up[1] ** 2:
            break
        it += 1
        M = J if not k else np.vstack([J, keep])
        A = M @ M.T
        D = np.diag(damping.diagonal(A))
        rhs = -r if not k else np.concatenate([-r, np.zeros(k)])
        accepted = False
        for _ in range(damping.tries):
            step = cap_step(M.T @ np.linalg.solve(A + lam * D, rhs), max_step)
            x_new = x + step
            last = K * f < 0.25 * tol  # predicted |r_new| < tol / 4
            r_new, J_new, aux_new = evaluate(x_new, not last)
            f_new = float(r_new @ r_new)
            if last and f_new <= tol * tol:  # converged: the Jacobian is not needed
                return LMResult(x_new, r_new, J_new, aux_new, math.sqrt(f_new), it)
            if math.isfinite(f_new) and f_new < f:
                if J_new is None:
                    _, J_new, aux_new = evaluate(x_new, True)
                K = math.sqrt(f_new) / f
                x, r, J, aux, f = x_new, r_new, J_new, aux_new, f_new
                lam = damping.update(lam, True)
                accepted = True
                break
            lam = damping.update(lam, False)
        if not accepted:
            break
    return LMResult(x, r, J, aux, math.sqrt(f), it)
