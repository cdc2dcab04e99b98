"""Baseline: the sphere reorientation as a CasADi/IPOPT direct multiple-shooting NLP.

What a competent user would otherwise write: a chart-free state, the orientation as a unit
quaternion q (w, x, y, z) and the lower contact c (units of R), with the object's angular
velocity ``Omega = (Ox, Oy, 0)`` in B as the input, piecewise constant on K = 40 intervals of
a unit total time:

    q' = 1/2 (0, Omega) * q,    c' = (Oy, -Ox)            (rolling without slip or spin)

RK4 sub-steps per interval (the contact is integrated exactly by them: it is linear),
minimum input energy ``h sum |Omega_k|^2`` (for K equal intervals its minimizers move at
constant speed: a locally shortest contact path), the start as an equality, the goal as
``vec(conj(q_goal) * q_K) = 0`` (both quaternion signs) and ``c_K = c_goal``, the finger box
as bounds on every shooting node's contact. The NLP is built once and solved per goal with
the goal as a parameter, from a warm start: the constant angular velocity of the goal
rotation's horizontal part plus a small seeded perturbation (zero inputs are a saddle point
of the energy for goals such as Fig. 2's), with the states rolled out from it. IPOPT's
exact Hessian (the default) or its limited-memory approximation (``hessian="limited-memory"``).

Its accuracy is measured like dexroll's: the piecewise-constant angular velocities are
executed by the exact rigid-body motion, not by the NLP's own RK4 model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dexroll.geometry.rotations import exp_so3, log_so3, matrix_to_quat
from dexroll.planning.goals import Goal, PlanOptions

__all__ = ["BaselineResult", "CasadiBaseline", "quat_mul", "rk4_integrator"]


def rk4_integrator(ca, rhs, s, w, duration: float, substeps: int):
    """A CasADi function ``(s, w) -> s(duration)``: ``substeps`` RK4 steps of ``s' = rhs(s, w)``
    with the input ``w`` held constant (one multiple-shooting interval)."""
    h = duration / substeps
    x = s
    for _ in range(substeps):
        k1 = rhs(x, w)
        k2 = rhs(x + h / 2 * k1, w)
        k3 = rhs(x + h / 2 * k2, w)
        k4 = rhs(x + h * k3, w)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("step", [s, w], [x])


@dataclass(frozen=True)
class BaselineResult:
    """One solve: IPOPT's verdict, time, inputs and the exact execution's end."""

    success: bool
    solve_time_ms: float
    omega: np.ndarray  # (K, 2) piecewise-constant (Ox, Oy), rad per unit time (total time 1)
    R_end: np.ndarray  # (3, 3) the exact execution's end orientation
    xy_end: np.ndarray  # (2,) its end contact, m
    path_length_m: float  # R h sum |Omega_k|
    iterations: int

    def to_dict(self) -> dict:
        return {"success": self.success, "solve_time_ms": self.solve_time_ms,
                "path_length_m": self.path_length_m, "iterations": self.iterations}


def quat_mul(ca, a, b):
    """The quaternion product ``a * b`` (w first) of CasADi expressions."""
    return ca.vertcat(a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                      a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                      a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                      a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


class CasadiBaseline:
    """Direct multiple shooting, built once and solved per goal with the goal as a parameter.

    Parameters
    ----------
    radius : float
        m.
    options : PlanOptions
        The hand (its contact box bounds the nodes).
    intervals : int
        Shooting intervals K.
    substeps : int
        RK4 steps per interval.
    hessian : {"exact", "limited-memory"}
        IPOPT's ``hessian_approximation``.
    """

    def __init__(self, radius: float, options: PlanOptions | None = None, intervals: int = 40,
                 substeps: int = 2, hessian: str = "exact"):
        import casadi as ca  # an optional dependency, only for the baselines

        self.radius = float(radius)
        self.K = K = int(intervals)
        options = options or PlanOptions()
        lo, hi = options.contact_box()
        lo, hi = lo / radius, hi / radius
        s = ca.SX.sym("s", 6)  # q (4), c (2)
        w = ca.SX.sym("w", 2)
        om = ca.vertcat(0, w[0], w[1], 0)
        rhs = ca.Function("rhs", [s, w], [ca.vertcat(0.5 * quat_mul(ca, om, s[:4]),
                                                      w[1], -w[0])])
        step = rk4_integrator(ca, rhs, s, w, 1.0 / K, substeps)
        X = ca.SX.sym("X", 6, K + 1)
        U = ca.SX.sym("U", 2, K)
        P = ca.SX.sym("P", 12)  # start q, c; goal q, c
        g = [X[:, 0] - P[:6]]
        for k in range(K):
            g.append(X[:, k + 1] - step(X[:, k], U[:, k]))
        qg_conj = ca.vertcat(P[6], -P[7], -P[8], -P[9])
        g.append(quat_mul(ca, qg_conj, X[:4, K])[1:])
        g.append(X[4:, K] - P[10:12])
        nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U)), "f": ca.sumsqr(U) / K,
               "g": ca.vertcat(*g), "p": P}
        opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes",
                "ipopt.max_iter": 500, "ipopt.tol": 1e-10,
                "ipopt.hessian_approximation": hessian}
        self.solver = ca.nlpsol("ms", "ipopt", nlp, opts)
        nX = 6 * (K + 1)
        lbx = np.full(nX + 2 * K, -np.inf)
        ubx = np.full(nX + 2 * K, np.inf)
        xs = np.arange(K + 1) * 6
        lbx[xs + 4], ubx[xs + 4] = lo[0], hi[0]
        lbx[xs + 5], ubx[xs + 5] = lo[1], hi[1]
        self.lbx, self.ubx = lbx, ubx
        self.ng = 6 * (K + 1) + 5

    def _rollout(self, q0, c0, U):
        """States (K + 1, 6) of inputs U (K, 2), exact (the warm start's states)."""
        R = exp_so3(np.column_stack([U, np.zeros(self.K)]) / self.K)
        out = [np.concatenate([q0, c0])]
        Rk = None
        for k in range(self.K):
            Rk = R[k] @ (Rk if Rk is not None else self._R0)
            q = matrix_to_quat(Rk)
            if q @ out[-1][:4] < 0:
                q = -q
            c = out[-1][4:] + np.array([U[k, 1], -U[k, 0]]) / self.K
            out.append(np.concatenate([q, c]))
        return np.array(out)

    def solve(self, goal: Goal, options: PlanOptions | None = None,
              seed: int = 0) -> BaselineResult:
        """Solve one goal from the options' start; execute its inputs exactly."""
        options = options or PlanOptions()
        R0 = np.asarray(options.R_start, float)
        self._R0 = R0
        q0 = matrix_to_quat(R0)
        c0 = np.asarray(options.start_xy, float) / self.radius
        qg = matrix_to_quat(goal.R_goal)
        cg = goal.contact_xy / self.radius
        t0 = time.perf_counter()
        rot = log_so3(goal.R_goal @ R0.T)
        U0 = np.tile(rot[:2], (self.K, 1)) + np.random.default_rng(seed).normal(
            scale=0.1, size=(self.K, 2))
        X0 = self._rollout(q0, c0, U0)
        x0 = np.concatenate([X0.reshape(-1), U0.reshape(-1)])
        res = self.solver(x0=x0, p=np.concatenate([q0, c0, qg, cg]), lbx=self.lbx,
                          ubx=self.ubx, lbg=np.zeros(self.ng), ubg=np.zeros(self.ng))
        stats = self.solver.stats()
        ms = (time.perf_counter() - t0) * 1e3
        z = np.asarray(res["x"]).reshape(-1)
        Om = z[6 * (self.K + 1):].reshape(self.K, 2)
        # exact execution of the piecewise-constant angular velocity (interval length 1/K)
        Rk = R0.copy()
        xy = np.asarray(options.start_xy, float).copy()
        for ox, oy in Om:
            Rk = exp_so3(np.array([ox, oy, 0.0]) / self.K) @ Rk
            xy += self.radius * np.array([oy, -ox]) / self.K
        length = self.radius * float(np.sum(np.linalg.norm(Om, axis=1))) / self.K
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(Om)))
        return BaselineResult(ok, ms, Om, Rk, xy, length, int(stats.get("iter_count", -1)))
