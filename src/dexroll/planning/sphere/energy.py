"""Locally shortest sphere plans: minimum input energy on exact piecewise-constant flows.

Chart-free parametrization. The input is the object's angular velocity in B,
``Omega_k = (Ox_k, Oy_k, 0)``, constant on K equal intervals of length ``h = 1 / K``. For a
sphere of radius R between plates the flow of a constant Omega is closed form and needs no
chart: the orientation turns as ``R_k = E_k R_{k-1}`` with ``E_k = exp(h [Omega_k]x)`` and the
lower contact moves in a straight line, ``c_k = c_{k-1} + R h (Oy_k, -Ox_k)`` (no slip; the
hand's equations in ``docs/kinematics.md``). The problem, in units of R:

    minimize    1/2 h sum_k |Omega_k|^2 + rho/2 sum_k dist(c_k, box shrunk by m)^2
    subject to  log(R_K R_goal^T) = 0,   c_K = c_goal            (the five endpoint equations)

The contact path is a broken line, so the box test at its vertices is exact. The contact
equations are linear in Omega; only the orientation is not. The contact path's length is
``R h sum |Omega_k|``, and by Cauchy-Schwarz ``(h sum |Omega_k|)^2 <= h sum |Omega_k|^2``
(equality for constant speed): the energy bounds the squared length, the continuous
problem's minimizers move at constant speed and are locally shortest paths, and at K = 40 the
speeds of a discrete minimizer differ by about 1 % (its length is within a few 1e-5 of the
shortest path of K pieces near it).

Sensitivities. With ``P_k = E_K ... E_{k+1}`` a change ``delta`` of ``Omega_k`` moves the end
orientation by the spatial rotation vector ``xi_k = P_k J_l(h Omega_k) h delta`` (``J_l`` the
left Jacobian of SO(3)), so the residual's Jacobian columns are ``J_l^-1(r) P_k J_l h``. Two
changes at intervals ``k > j`` compose (Baker-Campbell-Hausdorff) to
``xi_k + xi_j + 1/2 xi_k x xi_j``: the Hessian of ``lambda . r`` is, to the order that matters
(the second derivative of one interval's exponential is O(h^3)), the block
``1/2 h^2 G_k^T [-lambda~]x G_j`` at (k, j) with ``G_k = P_k J_l(h Omega_k)`` (first two
columns) and ``lambda~ = J_l^-T(r) lambda``. That bracket term is what makes loops: it is the
curvature of the nonholonomic constraint. The penalty's Hessian is exact (a sum of squares of
linear functions).

Solver, in two phases, every iterate kept on the five equations (restored by minimum-norm
Newton steps after each step, :func:`_restore_kernel`: the objective alone decides a step's
acceptance, no merit function, no Maratos effect), with a Levenberg shift where the reduced
Hessian is not positive definite or a step is cut (a trust region in disguise):

1. *Into the box* (:func:`_penalty_sqp_kernel`): Newton on the KKT conditions (sequential
   quadratic programming) of the energy plus a quadratic penalty on the box, its weight
   rising through ``RHOS`` until the path is inside.
2. *Inside the box* (:func:`_ipm_kernel`): a primal-dual interior-point method on the box rows
   ``A w <= b`` (slacks, multipliers, the barrier weight ``mu`` lowered from ``MU0`` to
   ``MU_MIN`` as each barrier problem is solved, the fraction-to-boundary rule), Newton steps
   on its KKT conditions with the bracket Hessian, ending at a KKT point of the problem with
   the box (the bounds' multipliers the converged ``z``).

Both solve their Newton systems by :func:`_kkt_solve`: ``rho J^T J`` added (Finsler), a
Cholesky factorization and a 5 x 5 Schur complement; where the reduced Hessian is not
positive definite the penalty phase takes the saddle point's step (:func:`_lu_solve`). One
guess is one call of the compiled :func:`_sqp_kernel` (numba; about 30 s of compilation on the
first run, cached on disk after it): the iterations cost about 0.1 ms each, 5-7x less than the
same algorithm in numpy calls. The restoration is
:func:`~dexroll.planning.lm.min_norm_lm`'s algorithm with its ``LEVENBERG`` damping, compiled
into the solver (the tests check that both take the same steps).

Initial guesses: those given (the exact solution's path, from
:func:`~dexroll.planning.sphere.planner.energy_guess`), then a straight roll to the goal
contact plus a closed loop (two sizes, four phases, both senses) whose enclosed area turns the
sphere about the vertical. Budget: ``MAX_ITER`` iterations (both phases) per guess; once a
KKT point is known a further guess counts only if it ends at a (shorter) KKT point; at least
``min_guesses`` guesses (three by default: the exact solution's path and the first two loops;
a third guess found a shorter plan than the first two on 7 of 100 random goals, once
0.63x their length), then the first that ends at a KKT point inside the box ends the
search; the shortest feasible result wins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dexroll.errors import ConvergenceError
from dexroll.geometry.jit import njit
from dexroll.geometry.rotations import exp_so3, log_so3
from dexroll.planning.goals import Goal, PlanOptions
from dexroll.planning.lm import LEVENBERG

__all__ = ["INTERVALS", "EnergySolution", "sample_energy", "solve_energy"]

INTERVALS = 40  # piecewise-constant intervals (the CasADi baseline's shooting intervals)
TOL = 1e-12  # endpoint residual (rad; contact error / R)
MARGIN = 2e-3  # the penalty's box is shrunk by this (units of R)
RHOS = (1.0, 10.0, 1e2, 1e3, 1e4, 1e5)  # penalty weights in turn (units of 1 / R^2)
MAX_ITER = 200  # iterations per guess (penalty phase and interior-point phase)
MU0 = 0.1  # the first barrier weight (units of the energy)
MU_MIN = 1e-11  # the last one
RHO_KKT = 1.0  # the equations' rows added to the Newton matrix, times 1 / h
NEAR = 1e-2  # slacks below this: rows the restoration keeps (units of R)
KAPPA = 1e3  # how far the box multipliers may stray from mu / s
# restoration steps from a guess and after a Newton step (int64, not literals: numba would
# compile the restoration once per literal)
START_ITER, STEP_ITER = np.int64(30), np.int64(4)


@dataclass(frozen=True)
class EnergySolution:
    """A solved minimum-energy problem.

    Attributes
    ----------
    omega : (K, 2) float
        ``(Ox, Oy)`` per interval, rad per unit time (total time 1).
    radius : float
        Sphere radius, m.
    R_start : (3, 3) float
    xy_start : (2,) float
        Start contact, m.
    residual : float
        Endpoint residual (units of R).
    length_m : float
        Contact path length ``R h sum |Omega_k|``, m.
    iterations : int
        SQP iterations, all guesses.
    guesses_tried : int
    kkt_point : bool
        The solver stopped at a KKT point (a locally shortest path); False when it ran out
        of iterations first (a shortened, feasible path).
    """

    omega: np.ndarray
    radius: float
    R_start: np.ndarray
    xy_start: np.ndarray
    residual: float
    length_m: float
    iterations: int
    guesses_tried: int
    kkt_point: bool

    def __post_init__(self):
        w = np.asarray(self.omega, float)
        if w.ndim != 2 or w.shape[1] != 2 or not np.all(np.isfinite(w)):
            raise ValueError("omega must be a finite (K, 2) array")
        if not self.radius > 0:
            raise ValueError("radius must be positive")

    def to_dict(self) -> dict:
        return {"omega": np.asarray(self.omega).tolist(), "radius": self.radius,
                "residual": self.residual, "length_m": self.length_m,
                "iterations": self.iterations, "guesses_tried": self.guesses_tried,
                "kkt_point": self.kkt_point}


# ---------------------------------------------------------------- SO(3) pieces, batched
def _exp_and_jl(phi: np.ndarray):
    """Rodrigues' ``exp`` (K, 3, 3) and the first two columns of ``J_l`` (K, 3, 2) at
    horizontal rotation vectors ``phi = (a, b, 0)`` (K, 2)."""
    a, b = phi[:, 0], phi[:, 1]
    th2 = a * a + b * b
    th = np.sqrt(th2)
    small = th < 1e-4
    ts = np.where(small, 1.0, th)
    s1 = np.where(small, 1.0 - th2 / 6.0, np.sin(ts) / ts)  # sin t / t
    c1 = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ts)) / ts**2)  # (1 - cos t) / t^2
    d1 = np.where(small, 1.0 / 6.0 - th2 / 120.0, (ts - np.sin(ts)) / ts**3)
    K = len(a)
    E = np.empty((K, 3, 3))
    # [phi]x = [[0, 0, b], [0, 0, -a], [-b, a, 0]]; [phi]x^2 = phi phi^T - t^2 I
    E[:, 0, 0] = 1.0 + c1 * (a * a - th2)
    E[:, 0, 1] = c1 * a * b
    E[:, 0, 2] = s1 * b
    E[:, 1, 0] = c1 * a * b
    E[:, 1, 1] = 1.0 + c1 * (b * b - th2)
    E[:, 1, 2] = -s1 * a
    E[:, 2, 0] = -s1 * b
    E[:, 2, 1] = s1 * a
    E[:, 2, 2] = 1.0 - c1 * th2
    # J_l = I + c1 [phi]x + d1 [phi]x^2, columns 0 and 1
    Jl = np.empty((K, 3, 2))
    Jl[:, 0, 0] = 1.0 + d1 * (a * a - th2)
    Jl[:, 0, 1] = d1 * a * b
    Jl[:, 1, 0] = d1 * a * b
    Jl[:, 1, 1] = 1.0 + d1 * (b * b - th2)
    Jl[:, 2, 0] = -c1 * b
    Jl[:, 2, 1] = c1 * a
    return E, Jl


def _log(E: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of a rotation matrix (the quaternion route near pi)."""
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    if c < -0.99:
        return log_so3(E)
    th = math.acos(min(1.0, c))
    k = 0.5 + th * th / 12.0 if th < 1e-4 else 0.5 * th / math.sin(th)
    return k * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])


@njit(cache=True)
def _linearize_kernel(w, h, R0, Rg, c0, cg):  # pragma: no cover - compiled
    """Residual (5,), Jacobian (5, 2K), ``G`` (3, 2K) and ``J_l^-1(r)`` (3, 3) at w (2K,).

    One pass back from the last interval accumulates ``P_k = E_K ... E_{k+1}`` and the
    columns ``G_k = h P_k J_l(h Omega_k)`` (first two columns); the end orientation is
    ``P_0 R0``; the residual's rotation part is ``log(R_K R_goal^T)`` (near pi from the
    symmetric part), its Jacobian ``J_l^-1(r) G``.
    """
    K = w.shape[0] // 2
    G = np.empty((3, 2 * K))
    P = np.eye(3)
    for k in range(K - 1, -1, -1):
        a, bb = h * w[2 * k], h * w[2 * k + 1]
        th2 = a * a + bb * bb
        if th2 < 1e-8:
            s1 = 1.0 - th2 / 6.0
            c1 = 0.5 - th2 / 24.0
            d1 = 1.0 / 6.0 - th2 / 120.0
        else:
            th = math.sqrt(th2)
            s1 = math.sin(th) / th
            c1 = (1.0 - math.cos(th)) / th2
            d1 = (th - math.sin(th)) / (th2 * th)
        # G_k = h P J_l[:, :2]
        j00 = 1.0 + d1 * (a * a - th2)
        j01 = d1 * a * bb
        j11 = 1.0 + d1 * (bb * bb - th2)
        j20 = -c1 * bb
        j21 = c1 * a
        for i in range(3):
            G[i, 2 * k] = h * (P[i, 0] * j00 + P[i, 1] * j01 + P[i, 2] * j20)
            G[i, 2 * k + 1] = h * (P[i, 0] * j01 + P[i, 1] * j11 + P[i, 2] * j21)
        # P <- P E_k
        E = np.empty((3, 3))
        E[0, 0] = 1.0 + c1 * (a * a - th2)
        E[0, 1] = c1 * a * bb
        E[0, 2] = s1 * bb
        E[1, 0] = c1 * a * bb
        E[1, 1] = 1.0 + c1 * (bb * bb - th2)
        E[1, 2] = -s1 * a
        E[2, 0] = -s1 * bb
        E[2, 1] = s1 * a
        E[2, 2] = 1.0 - c1 * th2
        Pn = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                Pn[i, j] = P[i, 0] * E[0, j] + P[i, 1] * E[1, j] + P[i, 2] * E[2, j]
        P = Pn
    # D = P R0 Rg^T
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = P[i, 0] * R0[0, j] + P[i, 1] * R0[1, j] + P[i, 2] * R0[2, j]
    D = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            D[i, j] = M[i, 0] * Rg[j, 0] + M[i, 1] * Rg[j, 1] + M[i, 2] * Rg[j, 2]
    c = 0.5 * (D[0, 0] + D[1, 1] + D[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    v0 = 0.5 * (D[2, 1] - D[1, 2])
    v1 = 0.5 * (D[0, 2] - D[2, 0])
    v2 = 0.5 * (D[1, 0] - D[0, 1])
    sn = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    th = math.atan2(sn, c)
    r = np.empty(5)
    if c > -0.99:
        f = 1.0 + th * th / 6.0 if th < 1e-4 else th / sn
        r[0], r[1], r[2] = f * v0, f * v1, f * v2
    else:  # near pi: the axis from the symmetric part, its sign from the antisymmetric one
        i = 0
        for j in range(1, 3):
            if D[j, j] > D[i, i]:
                i = j
        col = np.empty(3)
        for j in range(3):
            col[j] = 0.5 * (D[j, i] + D[i, j]) - (c if j == i else 0.0)
        nrm = math.sqrt(col[0] ** 2 + col[1] ** 2 + col[2] ** 2)
        if col[0] * v0 + col[1] * v1 + col[2] * v2 < 0.0:
            nrm = -nrm
        r[0], r[1], r[2] = th * col[0] / nrm, th * col[1] / nrm, th * col[2] / nrm
    sx = 0.0
    sy = 0.0
    for k in range(K):
        sx += w[2 * k + 1]
        sy += w[2 * k]
    r[3] = c0[0] + h * sx - cg[0]
    r[4] = c0[1] - h * sy - cg[1]
    # J_l^-1(r) = I - 1/2 [r]x + beta [r]x^2
    t = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    if t < 1e-6:
        beta = 1.0 / 12.0
    elif t > math.pi - 1e-3:  # the exact form blows up at pi; a damped one still descends
        beta = 1.0 / (t * t)
    else:
        beta = 1.0 / (t * t) - (1.0 + math.cos(t)) / (2.0 * t * math.sin(t))
    S = np.zeros((3, 3))
    S[0, 1], S[0, 2], S[1, 2] = -r[2], r[1], -r[0]
    S[1, 0], S[2, 0], S[2, 1] = r[2], -r[1], r[0]
    Ji = np.eye(3)
    for i in range(3):
        for j in range(3):
            Ji[i, j] += -0.5 * S[i, j] + beta * (S[i, 0] * S[0, j] + S[i, 1] * S[1, j]
                                                 + S[i, 2] * S[2, j])
    J = np.zeros((5, 2 * K))
    for col in range(2 * K):
        for i in range(3):
            J[i, col] = Ji[i, 0] * G[0, col] + Ji[i, 1] * G[1, col] + Ji[i, 2] * G[2, col]
    for k in range(K):
        J[3, 2 * k + 1] = h
        J[4, 2 * k] = -h
    return r, J, G, Ji


# ---------------------------------------------------------------- the box rows, compiled
@njit(cache=True)
def _box_rows(w, h):  # pragma: no cover - compiled
    """``A w`` (4K,) by cumulative sums: the contact offsets ``(cx_k, cy_k) - c0``, then
    their negatives."""
    K = w.shape[0] // 2
    out = np.empty(4 * K)
    sx = 0.0
    sy = 0.0
    for k in range(K):
        sx += w[2 * k + 1]
        sy += w[2 * k]
        out[2 * k] = h * sx
        out[2 * k + 1] = -h * sy
    for i in range(2 * K):
        out[2 * K + i] = -out[i]
    return out


@njit(cache=True)
def _box_rows_t(v, h):  # pragma: no cover - compiled
    """``A^T v`` (2K,) for v (4K,) by suffix sums."""
    K = v.shape[0] // 4
    out = np.empty(2 * K)
    sx = 0.0
    sy = 0.0
    for k in range(K - 1, -1, -1):
        sx += v[2 * k] - v[2 * K + 2 * k]
        sy += v[2 * k + 1] - v[2 * K + 2 * k + 1]
        out[2 * k + 1] = h * sx
        out[2 * k] = -h * sy
    return out


@njit(cache=True)
def _box_gram(d, h):  # pragma: no cover - compiled
    """``A^T diag(d) A`` (2K, 2K) for d (4K,): entry (i, j) of one input component is
    ``h^2`` times the sum of d over the contacts at or after both intervals."""
    K = d.shape[0] // 4
    ex = np.empty(K)  # suffix sums of the weights on cx (rows of Oy) and on cy (rows of Ox)
    ey = np.empty(K)
    sx = 0.0
    sy = 0.0
    for k in range(K - 1, -1, -1):
        sx += d[2 * k] + d[2 * K + 2 * k]
        sy += d[2 * k + 1] + d[2 * K + 2 * k + 1]
        ex[k] = sx
        ey[k] = sy
    h2 = h * h
    out = np.zeros((2 * K, 2 * K))
    for i in range(K):
        for j in range(K):
            last = max(i, j)
            out[2 * i + 1, 2 * j + 1] = h2 * ex[last]
            out[2 * i, 2 * j] = h2 * ey[last]
    return out


@njit(cache=True)
def _penalty(w, h, c0, lo, hi, rho):  # pragma: no cover - compiled
    """The box penalty's value, gradient (2K,) and the weights (4K,) of its active rows
    (1 on the upper-bound rows of the contacts outside the box, 0 elsewhere: its Hessian is
    ``rho A^T diag(weights) A``)."""
    K = w.shape[0] // 2
    c = _box_rows(w, h)
    ex = np.zeros(4 * K)
    act = np.zeros(4 * K)
    val = 0.0
    for i in range(2 * K):
        ci = c0[i % 2] + c[i]
        e = max(ci - hi[i % 2], 0.0) - max(lo[i % 2] - ci, 0.0)
        ex[i] = e
        val += e * e
        if e != 0.0:
            act[i] = 1.0
    return 0.5 * rho * val, rho * _box_rows_t(ex, h), act


@njit(cache=True)
def _bracket_hessian(G, lam_s, h):  # pragma: no cover - compiled
    """Hessian (2K, 2K) of ``lam_s . (1/2 sum_{k>j} xi_k x xi_j)`` (see the module docstring).

    ``G`` (3, 2K) already holds the factor h; ``lam_s`` is the spatial multiplier."""
    n = G.shape[1]
    # -[lam_s]x G, column by column: (-lam_s) x G[:, j]
    SG = np.empty((3, n))
    for j in range(n):
        SG[0, j] = -(lam_s[1] * G[2, j] - lam_s[2] * G[1, j])
        SG[1, j] = -(lam_s[2] * G[0, j] - lam_s[0] * G[2, j])
        SG[2, j] = -(lam_s[0] * G[1, j] - lam_s[1] * G[0, j])
    H = np.zeros((n, n))
    for i in range(n):
        for j in range(2 * (i // 2)):  # rows of a later interval than the columns
            v = 0.5 * (G[0, i] * SG[0, j] + G[1, i] * SG[1, j] + G[2, i] * SG[2, j])
            H[i, j] = v
            H[j, i] = v
    return H


# ---------------------------------------------------------------- the solver, compiled
# The Newton systems go through LAPACK's Cholesky (numba's wrapper of it compiles in a fraction
# of a second, its LU in several) and substitutions here; only the rare indefinite saddle
# point of the penalty phase takes the elimination of _lu_solve.
@njit(cache=True)
def _cholesky(A):  # pragma: no cover - compiled
    """``(L, True)`` with ``A = L L^T`` for a symmetric A (n, n), ``(_, False)`` where A is not
    positive definite."""
    try:
        return np.linalg.cholesky(A), True
    except Exception:  # numba's cholesky raises where the matrix is not positive definite
        return np.empty((0, 0)), False


@njit(cache=True, fastmath={"reassoc", "contract"})  # vectorized sums; NaN kept
def _cho_solve(L, B):  # pragma: no cover - compiled
    """``(L L^T)^-1 B`` (n, k) for the Cholesky factor L (n, n) and B (n, k)."""
    n, k = B.shape
    X = np.ascontiguousarray(B.T)  # (k, n): each right-hand side contiguous
    for q in range(k):
        x = X[q]
        for i in range(n):  # L y = b
            s = x[i]
            for p in range(i):
                s -= L[i, p] * x[p]
            x[i] = s / L[i, i]
        for i in range(n - 1, -1, -1):  # L^T x = y, by columns of L^T (rows of L)
            x[i] /= L[i, i]
            xi = x[i]
            for p in range(i):
                x[p] -= L[i, p] * xi
    return np.ascontiguousarray(X.T)


@njit(cache=True)
def _spd_solve(A, b):  # pragma: no cover - compiled
    """``(A^-1 b, True)`` for a symmetric positive definite A (n, n) and b (n,); ``(b,
    False)`` where A is not positive definite."""
    L, ok = _cholesky(A)
    if not ok:
        return b.copy(), False
    return _cho_solve(L, b.copy().reshape((b.shape[0], 1)))[:, 0].copy(), True


@njit(cache=True)
def _lu_solve(A, b):  # pragma: no cover - compiled
    """``A^-1 b`` for a square A (n, n) and b (n,) by Gaussian elimination with partial
    pivoting (the indefinite systems, rare: slower than LAPACK, but compiled in a second)."""
    n = A.shape[0]
    M = A.copy()
    x = b.copy()
    for c in range(n):
        p = c
        best = abs(M[c, c])
        for i in range(c + 1, n):
            if abs(M[i, c]) > best:
                best = abs(M[i, c])
                p = i
        if best == 0.0:
            continue  # a singular column: left as it is (the caller's tests reject the step)
        if p != c:
            for j in range(c, n):
                M[c, j], M[p, j] = M[p, j], M[c, j]
            x[c], x[p] = x[p], x[c]
        for i in range(c + 1, n):
            f = M[i, c] / M[c, c]
            if f != 0.0:
                for j in range(c + 1, n):
                    M[i, j] -= f * M[c, j]
                x[i] -= f * x[c]
    for c in range(n - 1, -1, -1):
        t = x[c]
        for j in range(c + 1, n):
            t -= M[c, j] * x[j]
        x[c] = t / M[c, c] if M[c, c] != 0.0 else 0.0
    return x


@njit(cache=True)
def _kkt_solve(M0, J, q, r, h, shifts):  # pragma: no cover - compiled
    """Newton step ``(dw, dl, ok)`` of ``M0 dw + J^T dl = q``, ``J dw = -r`` (M0 (n, n),
    J (5, n)).

    The equations' rows are added as ``rho J^T J`` (the right side gains ``-rho J^T r``),
    which leaves the solution unchanged and makes the matrix positive definite where the
    reduced Hessian is, for rho large enough (Finsler: rho = RHO_KKT / h, then 30 times that,
    three times); where no rho does, up to ``shifts`` growing diagonal shifts ``delta`` are
    added too (a shifted step), and ok is False when none of them does either. Then with
    ``Mc = M0 + rho J^T J + delta I``: ``Y = Mc^-1 [J^T, rhs]``,
    ``dl = (J Y_J)^-1 (J Y_rhs + r)``, ``dw = Y_rhs - Y_J dl``.
    """
    n = M0.shape[0]
    JtJ = J.T @ J
    delta = 0.0
    rho = RHO_KKT / h
    L = np.empty((0, 0))
    ok = False
    for attempt in range(4 + shifts):
        Mc = M0 + rho * JtJ
        for i in range(n):
            Mc[i, i] += delta
        L, ok = _cholesky(Mc)
        if ok:
            break
        if attempt < 3:
            rho *= 30.0
        else:
            delta = max(10.0 * delta, 1e-3 * h)
    if not ok:
        return np.zeros(n), np.zeros(5), False
    # slices are filled by loops here: an array assigned to a slice compiles numba's shape
    # error message, seconds of compilation
    Jr = J.T @ r
    B = np.empty((n, 6))
    for i in range(n):
        for j in range(5):
            B[i, j] = J[j, i]
        B[i, 5] = q[i] - rho * Jr[i]
    Y = _cho_solve(L, B)
    Y5 = np.ascontiguousarray(Y[:, :5])
    y = np.ascontiguousarray(Y[:, 5])
    dl, _ = _spd_solve(J @ Y5, J @ y + r)
    return y - Y5 @ dl, dl, True


@njit(cache=True)
def _restore_kernel(w0, h, R0, Rg, c0, cg, max_iter, tol, keep, lam0, shrink, grow,
                    lam_min, tries):  # pragma: no cover - compiled
    """The five equations solved from w0 by minimum-norm Levenberg steps.

    :func:`~dexroll.planning.lm.min_norm_lm` with its ``LEVENBERG`` damping (whose constants
    are the arguments), no step cap and the rows ``keep`` (k, 2K) left unchanged, inside the
    compiled solver (its tests check both step for step). Returns ``(w, r, J, G, Ji,
    iterations)``.
    """
    x = w0.copy()
    r, J, G, Ji = _linearize_kernel(x, h, R0, Rg, c0, cg)
    f = r @ r
    if not np.isfinite(f):
        return x, r, J, G, Ji, 0
    n = x.shape[0]
    k = keep.shape[0]
    m = 5 + k
    M = np.empty((m, n))
    for i in range(k):
        for j in range(n):
            M[5 + i, j] = keep[i, j]
    rhs = np.zeros(m)
    lam = lam0
    it = 0
    while f > tol * tol and it < max_iter:
        it += 1
        for i in range(5):
            for j in range(n):
                M[i, j] = J[i, j]
        A = M @ M.T
        mu = 0.0
        for i in range(m):
            mu += A[i, i]
        mu /= m
        for i in range(5):
            rhs[i] = -r[i]
        accepted = False
        for _ in range(tries):
            Ad = A.copy()
            for i in range(m):
                Ad[i, i] += lam * mu
            y, ok = _spd_solve(Ad, rhs)
            if not ok:  # singular rows: a larger damping
                lam = lam * grow
                continue
            x_new = x + M.T @ y
            r_new, J_new, G_new, Ji_new = _linearize_kernel(x_new, h, R0, Rg, c0, cg)
            f_new = r_new @ r_new
            if np.isfinite(f_new) and f_new < f:
                x, r, J, G, Ji, f = x_new, r_new, J_new, G_new, Ji_new, f_new
                lam = max(lam / shrink, lam_min)
                accepted = True
                break
            lam = lam * grow
        if not accepted:
            break
    return x, r, J, G, Ji, it


@njit(cache=True)
def _penalty_sqp_kernel(w0, h, R0, Rg, c0, cg, lo, hi, b, rho, max_iter, until_inside,
                        damping):  # pragma: no cover - compiled
    """Feasible SQP from w0 on the energy plus the box penalty of weight rho: returns
    ``(w, residual norm, iterations, converged)``.

    Every iterate solves the equations (restored by minimum-norm Newton steps after each
    Newton step on the KKT conditions), so the objective alone decides a step's acceptance:
    no merit function, no Maratos effect. It stops at a KKT point (the predicted decrease of
    the quadratic model below 1e-13 of the objective), once inside the box
    (``until_inside``), or after ``max_iter`` Newton steps.
    """
    lam0, shrink, grow, lam_min, tries = damping
    n = w0.shape[0]
    none = np.empty((0, n))
    w, r, J, G, Ji, _ = _restore_kernel(w0, h, R0, Rg, c0, cg, START_ITER, TOL, none, lam0,
                                        shrink, grow, lam_min, tries)
    if np.linalg.norm(r) > 1e-9:
        return w, np.linalg.norm(r), 0, False
    f, gpen, act = _penalty(w, h, c0, lo, hi, rho)
    f += 0.5 * h * (w @ w)
    grad = h * w + gpen
    lam = -_spd_solve(J @ J.T, J @ grad)[0]
    shift = 0.0
    it = 0
    while it < max_iter:
        it += 1
        H = _bracket_hessian(G, Ji.T @ lam[:3], h)
        for i in range(n):
            H[i, i] += h + shift
        if act.any():
            H += rho * _box_gram(act, h)
        dw, lam_new, ok = _kkt_solve(H, J, -grad, r, h, 0)
        if not ok:  # the reduced Hessian is not positive definite: the saddle point's step
            KKT = np.zeros((n + 5, n + 5))
            rhs = np.empty(n + 5)
            for i in range(n):
                for j in range(n):
                    KKT[i, j] = H[i, j]
                for j in range(5):
                    KKT[i, n + j] = J[j, i]
                    KKT[n + j, i] = J[j, i]
                rhs[i] = -grad[i]
            for j in range(5):
                rhs[n + j] = -r[j]
            sol = _lu_solve(KKT, rhs)
            dw, lam_new = sol[:n].copy(), sol[n:].copy()
        curv = dw @ (H @ dw)
        if curv <= 0.0:  # negative curvature on the constraints' tangent space: shift
            shift = max(10.0 * shift, h)
            continue
        pred = -(grad @ dw + 0.5 * curv)  # the model's decrease
        if pred <= 1e-13 * max(f, 1e-3):
            return w, np.linalg.norm(r), it, True
        alpha = 1.0
        accepted = False
        for _ in range(6):
            wt, rt, Jt, Gt, Jit, _ = _restore_kernel(w + alpha * dw, h, R0, Rg, c0, cg, STEP_ITER,
                                                     TOL, none, lam0, shrink, grow, lam_min,
                                                     tries)
            if np.linalg.norm(rt) <= 1e-10:
                pen = _penalty(wt, h, c0, lo, hi, rho)
                ft = 0.5 * h * (wt @ wt) + pen[0]
                if ft < f:
                    accepted = True
                    break
            alpha *= 0.5
        if not accepted:
            shift = max(10.0 * shift, h)
            if shift > 1e3:
                break
            continue
        w, r, J, G, Ji = wt, rt, Jt, Gt, Jit
        lam = lam_new
        # a trust region in disguise: a full step relaxes the shift, a cut one tightens it
        if alpha == 1.0:
            shift = 0.3 * shift if shift > 1e-6 else 0.0
        elif alpha < 0.5:
            shift = max(4.0 * shift, h)
        f, gpen, act = ft, pen[1], pen[2]  # the accepted trial's penalty
        grad = h * w + gpen
        if until_inside and np.all(_box_rows(w, h) <= b + MARGIN / 2):
            return w, np.linalg.norm(r), it, True
    return w, np.linalg.norm(r), it, False


@njit(cache=True)
def _step_to_boundary(v, dv, tau):  # pragma: no cover - compiled
    """The largest step in (0, 1] that keeps ``v + a dv >= (1 - tau) v`` (v > 0)."""
    a = 1.0
    for i in range(v.shape[0]):
        if dv[i] < 0.0:
            a = min(a, -tau * v[i] / dv[i])
    return a


@njit(cache=True)
def _ipm_kernel(w0, h, R0, Rg, c0, cg, A, b, max_iter, damping):  # pragma: no cover
    """Primal-dual interior-point method on the workspace, every iterate on the equations.

    The box rows ``A w <= b`` get slacks ``s > 0`` and multipliers ``z > 0``; the barrier
    problem ``min f - mu sum log s`` s.t. ``r(w) = 0``, ``A w + s = b`` is solved by Newton
    steps on its KKT conditions (the bracket Hessian plus ``A^T (Z / S) A``; the equations'
    rows added as ``rho J^T J``, which leaves the solution unchanged and makes the matrix
    positive definite where the reduced Hessian is, a diagonal shift where it is not), and
    ``mu`` falls by a factor of 10 (or to ``mu^1.5``) when the barrier problem is solved to
    ``10 mu``. The fraction-to-boundary rule keeps ``s`` and ``z`` positive; after a step
    the five equations are restored (minimum-norm Newton) and the slacks recomputed so that
    the linear rows' residual falls by the step's fraction; the barrier objective alone
    decides acceptance (backtracking), and the shift grows where steps are cut. Returns
    ``(w, residual norm, iterations, converged)``; converged is a KKT point of the
    minimum-energy problem with the box (multipliers ``z`` of the active bounds).
    """
    lam0, shrink, grow, lam_min, tries = damping
    n = w0.shape[0]
    m = b.shape[0]
    none = np.empty((0, n))
    w, r, J, G, Ji, _ = _restore_kernel(w0, h, R0, Rg, c0, cg, START_ITER, TOL, none, lam0,
                                        shrink, grow, lam_min, tries)
    if np.linalg.norm(r) > 1e-9 or np.abs(w).max() > 10.0 * max(np.abs(w0).max(), 1.0):
        return w, np.linalg.norm(r), 0, False  # the guess does not restore
    s = np.maximum(b - _box_rows(w, h), 1e-3)
    mu = MU0
    z = mu / s
    lam = -_spd_solve(J @ J.T, J @ (h * w + _box_rows_t(z, h)))[0]  # least squares
    shift = 0.0
    it = 0
    n_keep = max(n - 10, 0)
    while it < max_iter:
        it += 1
        rp = _box_rows(w, h) + s - b
        rd = h * w + J.T @ lam + _box_rows_t(z, h)
        mu_cur = (s @ z) / m
        e_d, e_p = np.abs(rd).max(), np.abs(rp).max()
        if e_d < 1e-8 and e_p < 1e-11 and mu_cur < 1e-9:
            return w, np.linalg.norm(r), it, True
        if max(e_d, e_p, np.abs(s * z - mu).max()) < 10.0 * mu:
            mu = max(MU_MIN, min(0.1 * mu, mu**1.5))
        sig = z / s
        W = _bracket_hessian(G, Ji.T @ lam[:3], h)
        for i in range(n):
            W[i, i] += h + shift
        M0 = W + _box_gram(sig, h)
        rc = mu - s * z
        dw, dl, _ = _kkt_solve(M0, J, -rd - _box_rows_t(sig * rp + rc / s, h), r, h, 12)
        ds = -rp - _box_rows(dw, h)
        dz = (rc - z * ds) / s
        tau = max(0.99, 1.0 - mu)
        ap, ad = _step_to_boundary(s, ds, tau), _step_to_boundary(z, dz, tau)
        phi0 = 0.5 * h * (w @ w) - mu * np.sum(np.log(s))
        a = ap
        accepted = False
        # the restoration leaves the rows near their bound unchanged (else it pushes the
        # slacks of an active bound negative and the step is cut for it)
        near = np.flatnonzero(s < NEAR)[:n_keep]
        keep = np.empty((near.shape[0], n))
        for i in range(near.shape[0]):
            for j in range(n):
                keep[i, j] = A[near[i], j]
        for _ in range(8):
            wt, rt, Jt, Gt, Jit, _ = _restore_kernel(w + a * dw, h, R0, Rg, c0, cg, STEP_ITER,
                                                     TOL, keep, lam0, shrink, grow, lam_min,
                                                     tries)
            st = b - _box_rows(wt, h) + (1.0 - a) * rp
            if np.linalg.norm(rt) <= 1e-11 and np.all(st > 0.0):
                phi = 0.5 * h * (wt @ wt) - mu * np.sum(np.log(st))
                if phi < phi0 + 1e-13 * abs(phi0):
                    accepted = True
                    break
            a *= 0.5
        if not accepted:
            shift = max(4.0 * shift, h)
            if shift > 1e3:
                break
            continue
        if a >= 0.99 * ap:
            shift = 0.3 * shift if shift > 1e-6 * h else 0.0
        elif a < 0.5 * ap:
            shift = max(4.0 * shift, h)
        w, s, r, J, G, Ji = wt, st, rt, Jt, Gt, Jit
        lam = lam + dl
        # the primal-dual safeguard: z / (mu / s) kept within [1 / KAPPA, KAPPA]
        z = np.minimum(np.maximum(z + ad * dz, mu / (KAPPA * s)), KAPPA * mu / s)
    return w, np.linalg.norm(r), it, False


@njit(cache=True)
def _sqp_kernel(w0, h, R0, Rg, c0, cg, lo, hi, A, b, max_iter, damping):  # pragma: no cover
    """The penalty phase until the path is inside the box, then the interior-point phase.

    The penalty's weight rises through ``RHOS``, a few iterations each: a heavy penalty at
    once crumples a long guess into the box (a long path the interior-point phase then unwinds
    slowly); a light one first shortens the path where it is, then pulls it in. Returns
    ``(w, residual norm, iterations, converged)``.
    """
    w = w0.copy()
    it = 0
    res = math.inf
    inside = False
    for k in range(len(RHOS)):
        last = k + 1 == len(RHOS)
        w, res, n, _ = _penalty_sqp_kernel(w, h, R0, Rg, c0, cg, lo, hi, b, RHOS[k],
                                           max_iter - it if last else 12, True, damping)
        it += n
        inside = np.all(_box_rows(w, h) <= b + MARGIN / 2)
        if res > 1e-9 or inside:
            break
    if res > 1e-9 or not inside:
        return w, res, it, False
    w, res, it2, conv = _ipm_kernel(w, h, R0, Rg, c0, cg, A, b, max_iter - it, damping)
    return w, res, it + it2, conv


class _Problem:
    """Everything fixed for one goal, in units of R."""

    def __init__(self, K: int, R0, c0, Rg, cg, lo, hi):
        self.K, self.h = K, 1.0 / K
        self.R0, self.Rg = np.asarray(R0, float), np.asarray(Rg, float)
        self.c0, self.cg = np.asarray(c0, float), np.asarray(cg, float)
        self.lo, self.hi = np.asarray(lo, float) + MARGIN, np.asarray(hi, float) - MARGIN
        # contacts: c_k = c0 + S w, S (2K, 2K) maps w = (Ox_1, Oy_1, ...) to (cx_1, cy_1, ...)
        low = np.tril(np.ones((K, K))) * self.h
        S = np.zeros((2 * K, 2 * K))
        S[0::2, 1::2] = low  # cx_k = cx_0 + h sum_{j<=k} Oy_j
        S[1::2, 0::2] = -low  # cy_k = cy_0 - h sum_{j<=k} Ox_j
        # the box as linear inequalities A w <= b: upper bounds of (cx_k, cy_k), then lower
        c0 = np.tile(self.c0, K)
        self.A = np.vstack([S, -S])
        self.b = np.concatenate([np.tile(self.hi, K) - c0, c0 - np.tile(self.lo, K)])

    def box_rows(self, w: np.ndarray) -> np.ndarray:
        """``A w`` (4K,) (:func:`_box_rows`)."""
        return _box_rows(np.ascontiguousarray(w, dtype=float), self.h)

    def box_rows_t(self, v: np.ndarray) -> np.ndarray:
        """``A^T v`` (2K,) (:func:`_box_rows_t`)."""
        return _box_rows_t(np.ascontiguousarray(v, dtype=float), self.h)

    def box_gram(self, d: np.ndarray) -> np.ndarray:
        """``A^T diag(d) A`` (2K, 2K) (:func:`_box_gram`)."""
        return _box_gram(np.ascontiguousarray(d, dtype=float), self.h)

    def contacts(self, w: np.ndarray) -> np.ndarray:
        """(K, 2) contact at the end of every interval."""
        return self.c0 + self.box_rows(w)[:2 * self.K].reshape(-1, 2)

    def rotation(self, w: np.ndarray) -> np.ndarray:
        """End orientation R_K (3, 3), by numpy (the tests' reference for the kernel)."""
        E, _ = _exp_and_jl(self.h * w.reshape(-1, 2))
        R = self.R0
        for Ek in E:
            R = Ek @ R
        return R

    def residual(self, w: np.ndarray) -> np.ndarray:
        """The five endpoint equations (5,), by numpy (the tests' reference)."""
        r = np.empty(5)
        r[:3] = _log(self.rotation(w) @ self.Rg.T)
        r[3:] = self.contacts(w)[-1] - self.cg
        return r

    def linearize(self, w: np.ndarray):
        """Residual (5,), Jacobian (5, 2K), ``G`` (3, 2K) and ``J_l^-1(r)`` (3, 3)
        (:func:`_linearize_kernel`)."""
        return _linearize_kernel(np.ascontiguousarray(w, dtype=float), self.h, self.R0,
                                 self.Rg, self.c0, self.cg)

    def solve(self, w0: np.ndarray, max_iter: int = MAX_ITER):
        """:func:`_sqp_kernel` from w0 (2K,): ``(w, residual norm, iterations, converged)``."""
        w, res, it, conv = _sqp_kernel(np.array(w0, float).reshape(-1), self.h, self.R0,
                                       self.Rg, self.c0, self.cg, self.lo, self.hi, self.A,
                                       self.b, int(max_iter), _DAMPING)
        return w, float(res), int(it), bool(conv)


_DAMPING = (LEVENBERG.lam0, LEVENBERG.shrink, LEVENBERG.grow, LEVENBERG.lam_min,
            LEVENBERG.tries)  # min_norm_lm's default damping, as the compiled restoration's


def _restore(prob: _Problem, w: np.ndarray, max_iter: int = int(START_ITER), tol: float = TOL,
             keep: np.ndarray | None = None):
    """The five equations solved from w (:func:`_restore_kernel`).

    ``keep`` (m, 2K): linear rows whose values the steps leave unchanged (the active box
    constraints). Returns ``(w, r, J, G, Ji, iterations)``; ``r`` is not below ``tol`` when it
    stalled.
    """
    n = 2 * prob.K
    rows = np.empty((0, n)) if keep is None else np.ascontiguousarray(keep, dtype=float)
    return _restore_kernel(np.array(w, float).reshape(-1), prob.h, prob.R0, prob.Rg, prob.c0,
                           prob.cg, int(max_iter), float(tol), rows, *_DAMPING)


def _guesses(prob: _Problem) -> list[np.ndarray]:
    """Initial inputs (2K,): a straight roll to the goal contact plus closed loops.

    The straight roll ``Omega = (-d_y, d_x)`` (total time 1) brings the contact to the goal
    and turns the sphere by ``w_d = (-d_y, d_x, 0)``; what is left, ``log(R_g R_0^T
    exp(-w_d))``, has a vertical part that a closed loop of enclosed area A turns by about A
    (units of R^2), and a horizontal part that rolling there and back again along another
    line gives. The loop's sense and phase are left to the guesses.
    """
    K = prob.K
    d = prob.cg - prob.c0
    straight = np.array([-d[1], d[0]])
    r_rest = log_so3(prob.Rg @ prob.R0.T @ exp_so3(np.array([-d[1], d[0], 0.0])))
    t = (np.arange(K) + 0.5) / K * 2 * math.pi
    out = []
    area = abs(float(r_rest[2]))
    for scale in (1.0, 0.5):
        rad = math.sqrt(max(area, 0.05) / math.pi) * scale
        amp = 2 * math.pi * rad
        for sense in (1.0, -1.0):
            for phase in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi):
                loop = amp * np.stack([np.cos(t + phase), sense * np.sin(t + phase)], -1)
                out.append((straight + loop).reshape(-1))
    return out


def solve_energy(radius: float, goal: Goal, options: PlanOptions, intervals: int = INTERVALS,
                 guesses: list | None = None, max_guesses: int = 3,
                 min_guesses: int = 3) -> EnergySolution:
    """The locally shortest plan's inputs for a sphere of the given radius.

    Parameters
    ----------
    radius : float
        m.
    goal : Goal
    options : PlanOptions
        Start and workspace.
    intervals : int
        K.
    guesses : list of (K, 2) arrays, optional
        Initial inputs (rad per unit time, total time 1) tried before the built-in ones.
    max_guesses : int
        Guesses tried at most (each at most ``MAX_ITER`` iterations).
    min_guesses : int
        Guesses tried at least: after them the first one that ends at a KKT point inside the
        box ends the search; the shortest feasible plan inside the box of those tried is
        returned (two local minima of one goal can differ by a factor of three in length).

    Raises
    ------
    ConvergenceError
        No guess converged inside the workspace.
    """
    lo, hi = options.contact_box()
    prob = _Problem(intervals, options.R_start, np.asarray(options.start_xy, float) / radius,
                    goal.R_goal, goal.contact_xy / radius, lo / radius, hi / radius)
    cands = [np.asarray(g, float).reshape(-1) for g in (guesses or [])] + _guesses(prob)
    best = None
    tried = iters = 0
    best_res = math.inf
    for w0 in cands[:max_guesses]:
        tried += 1
        # once a KKT point is known, a further guess only looks for a shorter local minimum
        found = best is not None and best[3]
        w, res, it, kkt = prob.solve(w0, MAX_ITER)
        iters += it
        best_res = min(best_res, res)
        if res > 1e-10 or (found and not kkt):
            continue
        c = prob.contacts(w)
        if np.any(c < prob.lo - MARGIN - 1e-12) or np.any(c > prob.hi + MARGIN + 1e-12):
            continue
        length = float(np.sum(np.linalg.norm(w.reshape(-1, 2), axis=1))) * prob.h
        if best is None or length < best[0]:
            best = (length, w, res, kkt)
        if kkt and tried >= min_guesses:
            break
    if best is None:
        raise ConvergenceError(
            f"minimum-energy planner found no plan within the workspace after {tried} guesses "
            f"(best residual {best_res:.3g})", best_res)
    length, w, res, kkt = best
    return EnergySolution(w.reshape(-1, 2), float(radius), np.asarray(options.R_start, float),
                          np.asarray(options.start_xy, float), res, length * radius, iters,
                          tried, bool(kkt))


def sample_energy(sol: EnergySolution, max_step_deg: float):
    """Dense rows of a solution: time (m,), orientations (m, 3, 3), contacts (m, 2) in m.

    Each interval is cut into pieces that turn the object by at most ``max_step_deg``; within
    an interval Omega is constant, so the rows are exact points of the motion and the joints
    move linearly between them. Time: the object turns at 1 rad/s; intervals where it does not
    move add no rows.
    """
    w = np.asarray(sol.omega, float)
    h = 1.0 / len(w)
    ang = h * np.hypot(w[:, 0], w[:, 1])
    w, ang = w[ang > 1e-12], ang[ang > 1e-12]
    R0 = np.asarray(sol.R_start, float)
    xy0 = np.asarray(sol.xy_start, float)
    if not len(w):
        return np.zeros(1), R0[None].copy(), xy0[None].copy()
    n = np.maximum(1, np.ceil(ang / math.radians(max_step_deg))).astype(int)
    owner = np.repeat(np.arange(len(w)), n)  # the interval of every row after the first
    f = (np.arange(len(owner)) - np.repeat(np.cumsum(n) - n, n) + 1) / n[owner]
    axis = np.column_stack([w, np.zeros(len(w))])
    # where each interval starts: the orientation, contact and time its predecessors reach
    E = exp_so3(h * axis)
    R_first = np.empty((len(w), 3, 3))
    R_first[0] = R0
    for k in range(1, len(w)):
        R_first[k] = E[k - 1] @ R_first[k - 1]
    step_xy = sol.radius * h * np.column_stack([w[:, 1], -w[:, 0]])
    xy_first = xy0 + np.concatenate([np.zeros((1, 2)), np.cumsum(step_xy[:-1], axis=0)])
    t_first = np.concatenate([[0.0], np.cumsum(ang[:-1])])
    Rs = exp_so3((f * h)[:, None] * axis[owner]) @ R_first[owner]
    xys = xy_first[owner] + f[:, None] * step_xy[owner]
    ts = t_first[owner] + f * ang[owner]
    return (np.concatenate([[0.0], ts]), np.concatenate([R0[None], Rs]),
            np.concatenate([xy0[None], xys]))
