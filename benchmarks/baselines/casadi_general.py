"""Baseline: a general convex body's reorientation as a CasADi/IPOPT multiple-shooting NLP.

What a competent user would otherwise write, with no chart: the orientation as a unit
quaternion ``q`` (w, x, y, z) of O in B, the lower contact ``c`` on the lower finger, the upper
finger's displacement ``j = (q2, q3)``, and the lower contact point ``x_L`` on the body in O
(the body is its implicit function ``phi(x) = 1``, gradient ``g``, Hessian ``H``; the bodies
are centrally symmetric, so the upper contact is ``x_U = -x_L``). The input is O's angular
velocity ``Omega = (Ox, Oy, 0)`` in B (rolling without spin), piecewise constant on K = 40
intervals of a unit total time. With the lower normal ``n_L = R^T (-e_z)`` in O:

    q'   = 1/2 (0, Omega) * q
    n_L' = R^T (Omega x e_z)
    x_L' solves  H x_L' + g mu = |g| n_L',  g . x_L' = 0   (the Weingarten map, inverted)
    c'   = (R x_L')_xy                                     (no slip at the lower finger)
    j'   = (Omega x R (x_U - x_L))_xy                      (no slip at the upper finger)

RK4 sub-steps per interval; the objective is the energy of the contact's broken line through
the nodes, ``K sum |c_{k+1} - c_k|^2`` (its minimizers are locally shortest contact paths
at constant speed, the benchmark's measure; ``objective="omega"``: the input energy
``sum |Omega_k|^2 / K``, the sphere's, which for other bodies is not the contact path's: on 40
random goals on the ellipsoid its paths were a median 5 % and up to 1.3x longer); the start as an
equality, the goal as ``vec(conj(q_goal) * q_K) = 0`` and ``c_K = c_goal``; the workspace the
planner is held to as bounds on every shooting node: the lower contact on its finger
(``finger_half_size``) and the joints in their ranges (``q2_limits``, ``q3_limits``). Lengths
are in units of the body's mean semi-axis. The NLP is built once per body and solved per goal
with the goal as a parameter, from the sphere baseline's warm start (the constant angular
velocity of the goal rotation's horizontal part plus a small seeded perturbation), with the
states rolled out from it by the NLP's own integrator.

Nothing here is the project's geometry or kinematics: the body enters only through its
semi-axes and exponents, written out as ``phi``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from baselines.casadi_sphere import quat_mul, rk4_integrator
from dexroll.geometry.rotations import log_so3, matrix_to_quat, quat_to_matrix
from dexroll.planning.goals import Goal, PlanOptions

__all__ = ["GeneralBaseline", "GeneralBaselineResult", "Rollout"]

_NX = 11  # q (4), c (2), j (2), x_L (3)
_ROW_SUBSTEPS = 16  # RK4 steps per row of a checked motion


@dataclass(frozen=True)
class Rollout:
    """A motion of piecewise-constant angular velocity, integrated by this model."""

    quat_wxyz: np.ndarray  # (m, 4) O in B
    lower_xy: np.ndarray  # (m, 2) m
    joints: np.ndarray  # (m, 2) q2, q3, m


@dataclass(frozen=True)
class GeneralBaselineResult:
    """One solve: IPOPT's verdict and time, and the nodes' lower contact."""

    success: bool
    solve_time_ms: float
    lower_xy: np.ndarray  # (K + 1, 2) lower contact at the shooting nodes, m
    path_length_m: float  # the broken line through the nodes
    iterations: int

    def to_dict(self) -> dict:
        return {"success": self.success, "solve_time_ms": self.solve_time_ms,
                "path_length_m": self.path_length_m, "iterations": self.iterations}


def _phi(ca, body, x):
    """``phi(x)`` of an ellipsoid or a (regularized) superquadric, ``x`` in units of L."""
    axes = np.asarray(body.axes, float) / float(np.mean(body.axes))
    if not hasattr(body, "powers"):
        return ca.sumsqr(x / ca.DM(axes))
    dl = float(body.delta)
    val = 0
    for i in range(3):
        p = float(body.powers[i])
        w = (x[i] / axes[i]) ** 2 + dl * dl
        val = val + (w ** (p / 2) - dl**p) / ((1 + dl * dl) ** (p / 2) - dl**p)
    return val


def _quat_matrix(ca, q):
    q = q / ca.norm_2(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


class GeneralBaseline:
    """Direct multiple shooting on one body, built once and solved per goal.

    Parameters
    ----------
    body : Ellipsoid or Superquadric
        Only ``axes`` (and a superquadric's ``powers`` and ``delta``) are read.
    options : PlanOptions
        The hand: the finger box and the joint ranges bound every node.
    intervals : int
        Shooting intervals K.
    substeps : int
        RK4 steps per interval.
    hessian : {"exact", "limited-memory"}
        IPOPT's ``hessian_approximation``.
    objective : {"contact", "omega"}
        The contact path's energy or the input energy (the module docstring).
    """

    def __init__(self, body, options: PlanOptions | None = None, intervals: int = 40,
                 substeps: int = 2, hessian: str = "exact", objective: str = "contact"):
        import casadi as ca  # an optional dependency, only for the baselines

        self.body = body
        self.L = L = float(np.mean(body.axes))
        self.K = K = int(intervals)
        options = options or PlanOptions()
        xs = ca.SX.sym("x", 3)
        phi = _phi(ca, body, xs)
        grad = ca.gradient(phi, xs)
        self._phi_g_H = ca.Function("pgH", [xs], [phi, grad, ca.hessian(phi, xs)[0]])

        s = ca.SX.sym("s", _NX)
        w = ca.SX.sym("w", 2)
        om = ca.vertcat(w[0], w[1], 0)
        R = _quat_matrix(ca, s[:4])
        ez = ca.DM([0.0, 0.0, 1.0])
        dn_L = ca.mtimes(R.T, ca.cross(om, ez))

        def contact_rate(x, dn):
            _, g, H = self._phi_g_H(x)
            A = ca.vertcat(ca.horzcat(H, g), ca.horzcat(g.T, 0))
            return ca.solve(A, ca.vertcat(ca.norm_2(g) * dn, 0))[:3]

        dx_L = contact_rate(s[8:11], dn_L)
        dc = ca.mtimes(R, dx_L)[:2]
        dj = ca.cross(om, ca.mtimes(R, -2 * s[8:11]))[:2]
        self.rhs = ca.Function("rhs", [s, w], [ca.vertcat(
            0.5 * quat_mul(ca, ca.vertcat(0, om), s[:4]), dc, dj, dx_L)])
        self._step = rk4_integrator(ca, self.rhs, s, w, 1.0 / K, substeps)
        dt = ca.SX.sym("dt")
        x, hh = s, dt / _ROW_SUBSTEPS
        for _ in range(_ROW_SUBSTEPS):
            k1 = self.rhs(x, w)
            k2 = self.rhs(x + hh / 2 * k1, w)
            k3 = self.rhs(x + hh / 2 * k2, w)
            k4 = self.rhs(x + hh * k3, w)
            x = x + hh / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self._row = ca.Function("row", [s, w, dt], [x])

        X = ca.SX.sym("X", _NX, K + 1)
        U = ca.SX.sym("U", 2, K)
        P = ca.SX.sym("P", _NX + 6)  # the start state; the goal's q (4) and c (2)
        g = [X[:, 0] - P[:_NX]]
        for k in range(K):
            g.append(X[:, k + 1] - self._step(X[:, k], U[:, k]))
        qg_conj = ca.vertcat(P[_NX], -P[_NX + 1], -P[_NX + 2], -P[_NX + 3])
        g.append(quat_mul(ca, qg_conj, X[:4, K])[1:])
        g.append(X[4:6, K] - P[_NX + 4:])
        if objective == "contact":  # the contact path's energy: a locally shortest path
            f = K * ca.sumsqr(X[4:6, 1:] - X[4:6, :-1])
        else:
            f = ca.sumsqr(U) / K
        nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U)), "f": f,
               "g": ca.vertcat(*g), "p": P}
        opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes",
                "ipopt.max_iter": 500, "ipopt.tol": 1e-10,
                "ipopt.hessian_approximation": hessian}
        self.solver = ca.nlpsol("ms_general", "ipopt", nlp, opts)
        nX = _NX * (K + 1)
        lbx = np.full(nX + 2 * K, -np.inf)
        ubx = np.full(nX + 2 * K, np.inf)
        rows = np.arange(K + 1) * _NX
        h = np.asarray(options.finger_half_size, float) / L
        for i, (lo, hi) in enumerate([(-h[0], h[0]), (-h[1], h[1]),
                                      np.asarray(options.q2_limits, float) / L,
                                      np.asarray(options.q3_limits, float) / L]):
            lbx[rows + 4 + i], ubx[rows + 4 + i] = lo, hi
        self.lbx, self.ubx = lbx, ubx
        self.ng = _NX * (K + 1) + 5

    def support_point(self, n) -> np.ndarray:
        """The body's point with outward normal ``n`` (3,), units of L: Newton on
        ``g(x) = lam n, phi(x) = 1`` from the unit sphere's point."""
        n = np.asarray(n, float) / np.linalg.norm(n)
        x, lam = n.copy(), 2.0
        for _ in range(100):
            p, g, H = (np.asarray(a, float) for a in self._phi_g_H(x))
            F = np.concatenate([g.ravel() - lam * n, [float(p.ravel()[0]) - 1.0]])
            if np.max(np.abs(F)) < 1e-13:
                break
            A = np.block([[H, -n[:, None]], [g.reshape(1, 3), np.zeros((1, 1))]])
            d = np.linalg.solve(A, -F)
            t = 1.0
            while t > 1e-4 and not np.all(np.isfinite(x + t * d[:3])):
                t /= 2
            x, lam = x + t * d[:3], lam + t * d[3]
        return x

    def start_state(self, options: PlanOptions) -> np.ndarray:
        """The model's state at the options' start (contacts above each other, joints 0)."""
        R0 = np.asarray(options.R_start, float)
        return np.concatenate([matrix_to_quat(R0), np.asarray(options.start_xy, float) / self.L,
                               [0.0, 0.0], self.support_point(R0.T @ [0.0, 0.0, -1.0])])

    def rollout(self, s0, omega, dt) -> Rollout:
        """Integrate the model under ``omega`` (m, 2) rad/s held for ``dt`` (m,) s each."""
        out = [np.asarray(s0, float)]
        for w, d in zip(np.asarray(omega, float), np.asarray(dt, float)):
            out.append(np.asarray(self._row(out[-1], w, d), float).ravel())
        X = np.array(out)
        return Rollout(X[:, :4] / np.linalg.norm(X[:, :4], axis=1, keepdims=True),
                       X[:, 4:6] * self.L, X[:, 6:8] * self.L)

    def check(self, goal: Goal, roll: Rollout, options: PlanOptions | None = None,
              rot_tol_deg: float = 0.01, pos_tol_m: float = 1e-5) -> bool:
        """The benchmark's success test: the rolled-out motion ends at the goal and keeps the
        lower contact on its finger and the joints in their ranges at every row."""
        options = options or PlanOptions()
        v = _quat_vec_of_product(matrix_to_quat(goal.R_goal), roll.quat_wxyz[-1])
        err = 2 * math.degrees(math.asin(min(1.0, float(np.linalg.norm(v)))))
        h = np.asarray(options.finger_half_size, float)
        lo = np.array([options.q2_limits[0], options.q3_limits[0]], float)
        hi = np.array([options.q2_limits[1], options.q3_limits[1]], float)
        inside = (np.all(np.abs(roll.lower_xy) <= h + pos_tol_m)
                  and np.all(roll.joints >= lo - pos_tol_m)
                  and np.all(roll.joints <= hi + pos_tol_m))
        return bool(err < rot_tol_deg and inside
                    and np.max(np.abs(roll.lower_xy[-1] - goal.contact_xy)) < pos_tol_m)

    def check_plan(self, goal: Goal, plan, options: PlanOptions | None = None,
                   pos_tol_m: float = 1e-5) -> bool:
        """:meth:`check` of a dexroll plan executed by this model: the plan's orientation rows
        give the angular velocity (constant between rows; a spin about the normal fails), and
        the plan's own contact and joints must be the model's to ``pos_tol_m`` at every row."""
        options = options or PlanOptions()
        R = quat_to_matrix(plan.quat_wxyz)
        dt = np.diff(plan.t)
        om = log_so3(np.einsum("nij,nkj->nik", R[1:], R[:-1])) / dt[:, None]
        if np.any(np.abs(om[:, 2]) > 1e-3 * np.maximum(np.linalg.norm(om, axis=1), 1e-9)):
            return False
        roll = self.rollout(self.start_state(options), om[:, :2], dt)
        same = (np.max(np.abs(roll.lower_xy - plan.lower_xy)) < pos_tol_m
                and np.max(np.abs(roll.joints - plan.q[:, 1:3])) < pos_tol_m)
        return bool(same and self.check(goal, roll, options, pos_tol_m=pos_tol_m))

    def solve(self, goal: Goal, options: PlanOptions | None = None,
              seed: int = 0) -> GeneralBaselineResult:
        """Solve one goal from the options' start (contacts above each other, joints at 0)."""
        options = options or PlanOptions()
        R0 = np.asarray(options.R_start, float)
        s0 = self.start_state(options)
        t0 = time.perf_counter()
        rot = log_so3(goal.R_goal @ R0.T)
        U0 = np.tile(rot[:2], (self.K, 1)) + np.random.default_rng(seed).normal(
            scale=0.1, size=(self.K, 2))
        X0 = [s0]
        for k in range(self.K):
            X0.append(np.asarray(self._step(X0[-1], U0[k]), float).ravel())
        x0 = np.concatenate([np.concatenate(X0), U0.reshape(-1)])
        p = np.concatenate([s0, matrix_to_quat(goal.R_goal), goal.contact_xy / self.L])
        res = self.solver(x0=x0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=np.zeros(self.ng),
                          ubg=np.zeros(self.ng))
        stats = self.solver.stats()
        ms = (time.perf_counter() - t0) * 1e3
        z = np.asarray(res["x"], float).ravel()
        X = z[: _NX * (self.K + 1)].reshape(self.K + 1, _NX)
        xy = X[:, 4:6] * self.L
        Om = z[_NX * (self.K + 1):].reshape(self.K, 2)
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(z)))
        # IPOPT's verdict, checked as dexroll's plans are: its inputs rolled out by the finer
        # integration of the rows
        roll = self.rollout(s0, Om, np.full(self.K, 1.0 / self.K))
        ok = ok and self.check(goal, roll, options)
        length = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
        return GeneralBaselineResult(ok, ms, xy, length, int(stats.get("iter_count", -1)))


def _quat_vec_of_product(a, b) -> np.ndarray:
    """Vector part of ``conj(a) * b`` (both (4,), w first)."""
    aw, av = a[0], -np.asarray(a[1:], float)
    bw, bv = b[0], np.asarray(b[1:], float)
    return aw * bv + bw * av + np.cross(av, bv)
