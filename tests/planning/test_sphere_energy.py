"""The minimum-energy (``short``) sphere planner: sensitivities, optimality, plans.

Truths that share no code with the solver: central finite differences of its residual, the
least-squares KKT multipliers at its solution, the chart-free rollout of its plans, and an
independent closed-form execution of the joint rows.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from dexroll.geometry import Sphere
from dexroll.geometry.rotations import exp_so3
from dexroll.kinematics.rollout import rollout_joints
from dexroll.metrics import path_length_m, position_error_mm, rotation_error_deg
from dexroll.planning.goals import Goal, PlanOptions
from dexroll.planning.lm import LEVENBERG, min_norm_lm
from dexroll.planning.sphere import energy
from dexroll.planning.sphere.planner import energy_guess, plan_sphere

R = 0.03
OPTIONS = PlanOptions()


def problem(goal: Goal, K: int = 12) -> energy._Problem:
    lo, hi = OPTIONS.contact_box()
    return energy._Problem(K, np.eye(3), np.zeros(2), goal.R_goal, goal.contact_xy / R, lo / R,
                           hi / R)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobian_matches_central_differences(seed):
    rng = np.random.default_rng(seed)
    prob = problem(Goal.from_rotvec_deg(rng.uniform(-60, 60, 3), rng.uniform(-0.01, 0.01, 2)))
    w = rng.normal(size=2 * prob.K)
    _, J, _, _ = prob.linearize(w)
    eps = 1e-6
    fd = np.array([(prob.residual(w + eps * e) - prob.residual(w - eps * e)) / (2 * eps)
                   for e in np.eye(len(w))]).T
    np.testing.assert_allclose(J, fd, atol=1e-8)


@pytest.mark.parametrize("seed", [0, 1])
def test_bracket_hessian_matches_differences_of_the_gradient_at_a_solution(seed):
    """At r = 0 the blocks of two different intervals are exact (the bracket term); what is
    neglected is each interval's own second-order term, O(h^3 |Omega| |lambda|)."""
    rng = np.random.default_rng(seed)
    prob = problem(Goal.from_rotvec_deg(rng.uniform(-40, 40, 3), [0.0, 0.0]), K=40)
    w, r, _, _, _, _ = energy._restore(prob, rng.normal(size=2 * prob.K))
    assert np.linalg.norm(r) < 1e-10
    lam = np.array([0.3, -0.2, 0.5])

    def grad(x):
        _, J, _, _ = prob.linearize(x)
        return J[:3].T @ lam

    eps = 1e-6
    fd = np.array([(grad(w + eps * e) - grad(w - eps * e)) / (2 * eps) for e in np.eye(len(w))])
    _, _, G, Ji = prob.linearize(w)
    H = energy._bracket_hessian(G, Ji.T @ lam, prob.h)
    same = (np.arange(len(w))[:, None] // 2) == (np.arange(len(w))[None, :] // 2)
    err = np.abs(H - fd)
    assert err[~same].max() < 1e-3 * np.abs(fd).max()
    assert err[same].max() < prob.h**3 * np.abs(w).max() * np.linalg.norm(lam)


def test_fig2_goal_is_a_kkt_point_shorter_than_the_exact_plan():
    goal = Goal.from_rotvec_deg([0, 0, 30])
    sol = energy.solve_energy(R, goal, OPTIONS)
    assert sol.kkt_point and sol.residual < 1e-10
    # stationarity, checked independently: h w is in the row space of the Jacobian
    prob = problem(goal, K=len(sol.omega))
    w = sol.omega.reshape(-1)
    _, J, _, _ = prob.linearize(w)
    g = prob.h * w
    lam = np.linalg.lstsq(J.T, -g, rcond=None)[0]
    assert np.linalg.norm(g + J.T @ lam) < 1e-6 * np.linalg.norm(g)
    # nearly constant speed: the discrete minimizer of energy is nearly one of length
    speed = np.linalg.norm(sol.omega, axis=1)
    assert np.ptp(speed) < 0.02 * speed.mean()
    feasible = plan_sphere(R, goal, replace(OPTIONS, objective="feasible"))
    assert sol.length_m < path_length_m(feasible.lower_xy)
    theta = math.radians(30)
    bound = 2 * math.pi * R * math.sin(math.acos(1 - theta / (2 * math.pi)))
    assert bound < sol.length_m < 1.27 * bound


@pytest.mark.parametrize("rot,xy", [
    ([0, 0, 30], [0.0, 0.0]),
    ([20, -35, 10], [0.005, -0.003]),
    # a straight roll of pi R does not fit: the box is active
    pytest.param([170, 0, 0], [0.0, 0.0], marks=pytest.mark.slow),
])
def test_short_plans_pass_the_chart_free_rollout_inside_the_workspace(rot, xy):
    goal = Goal.from_rotvec_deg(rot, xy)
    plan = plan_sphere(R, goal, PlanOptions(objective="short"))
    assert plan.stats.planner.startswith("minimum energy")
    ro = rollout_joints(Sphere(R), plan.t, plan.q[:, 1], plan.q[:, 2])
    assert rotation_error_deg(ro.R[-1], goal.R_goal) < 1e-6
    assert position_error_mm(ro.lower[-1], goal.contact_xy) < 1e-6
    lo, hi = OPTIONS.contact_box()
    assert np.all(plan.lower_xy >= lo - 1e-12) and np.all(plan.lower_xy <= hi + 1e-12)
    assert plan.max_rotation_step_deg() <= 0.5
    assert np.all(np.diff(plan.t) > 0)


def test_rows_are_exact_points_of_the_motion():
    """Within an interval Omega is constant: rows joined by straight joint lines reproduce the
    solved motion exactly (closed-form execution of the joint rows)."""
    goal = Goal.from_rotvec_deg([10, 25, -15], [0.004, 0.002])
    plan = plan_sphere(R, goal, PlanOptions(objective="short"))
    q2, q3 = plan.q[:, 1], plan.q[:, 2]
    Rk = np.eye(3)
    for a, b in zip(np.diff(q2), np.diff(q3)):
        Rk = exp_so3(np.array([-b, a, 0.0]) / (2 * R)) @ Rk
    assert rotation_error_deg(Rk, goal.R_goal) < 1e-9
    np.testing.assert_allclose(plan.lower_xy[-1], goal.contact_xy, atol=1e-12)


def test_solution_is_a_result_value():
    sol = energy.solve_energy(R, Goal.from_rotvec_deg([0, 20, 0], [0.0, 0.0]), OPTIONS)
    d = sol.to_dict()
    assert d["kkt_point"] and len(d["omega"]) == energy.INTERVALS
    with pytest.raises(ValueError):
        energy.EnergySolution(np.zeros((3, 3)), R, np.eye(3), np.zeros(2), 0.0, 0.0, 0, 0, True)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_box_rows_by_sums_match_the_dense_rows(seed):
    """The interior-point phase's products with the box rows are cumulative and suffix sums;
    the truth is the dense matrix ``A = [S; -S]`` built from a lower-triangular matrix."""
    rng = np.random.default_rng(seed)
    prob = problem(Goal.from_rotvec_deg([0, 0, 10]), K=9)
    w, v, d = rng.normal(size=2 * prob.K), rng.normal(size=4 * prob.K), rng.random(4 * prob.K)
    np.testing.assert_allclose(prob.box_rows(w), prob.A @ w, atol=1e-14)
    np.testing.assert_allclose(prob.box_rows_t(v), prob.A.T @ v, atol=1e-14)
    np.testing.assert_allclose(prob.box_gram(d), prob.A.T @ (d[:, None] * prob.A), atol=1e-14)


@pytest.mark.slow
def test_box_active_solution_is_a_kkt_point():
    """A goal whose straight roll does not fit (134 deg about a horizontal axis): at the
    solution, the energy's gradient is a combination of the five equations' gradients and
    the active bounds' rows with non-negative weights (a bounded least-squares fit,
    independent of the solver's multipliers), and some bound is active."""
    from scipy.optimize import lsq_linear

    goal = Goal.from_rotvec_deg([120, 60, 0], [0.0, 0.0])
    sol = energy.solve_energy(R, goal, OPTIONS, guesses=[energy_guess(R, goal, OPTIONS, 40)])
    assert sol.kkt_point and sol.residual < 1e-10
    prob = problem(goal, K=len(sol.omega))
    w = sol.omega.reshape(-1)
    _, J, _, _ = prob.linearize(w)
    # the solver's box is shrunk by MARGIN: rows within 1e-7 of it are active
    active = np.flatnonzero(prob.A @ w >= prob.b - 1e-7)
    assert len(active) > 0
    C = np.vstack([J, prob.A[active]]).T
    lo = np.concatenate([np.full(5, -np.inf), np.zeros(len(active))])
    fit = lsq_linear(C, -prob.h * w, bounds=(lo, np.full(len(lo), np.inf)))
    assert np.linalg.norm(C @ fit.x + prob.h * w) < 1e-6 * np.linalg.norm(prob.h * w)


@pytest.mark.parametrize("seed,rows", [(0, 0), (1, 0), (2, 3), (3, 6)])
def test_compiled_restoration_takes_min_norm_lm_steps(seed, rows):
    """The compiled solver's restoration is ``min_norm_lm`` with its default damping: from the
    same start, with the same kept rows, both end at the same point after the same steps."""
    rng = np.random.default_rng(seed)
    prob = problem(Goal.from_rotvec_deg(rng.uniform(-60, 60, 3), rng.uniform(-0.01, 0.01, 2)),
                   K=40)
    w0 = 0.5 * rng.normal(size=2 * prob.K)
    keep = prob.A[rng.choice(2 * prob.K - 2, rows, replace=False)] if rows else None

    def ev(x, jacobian):
        r, J, _, _ = prob.linearize(x)
        return r, J, None

    ref = min_norm_lm(ev, w0, energy.TOL, 30, keep=keep, damping=LEVENBERG)
    w, r, _, _, _, it = energy._restore(prob, w0, keep=keep)
    assert it == ref.iterations
    np.testing.assert_allclose(w, ref.x, atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(r), ref.residual, rtol=1e-6, atol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kkt_solve_matches_the_dense_saddle_point_system(seed):
    """The compiled Newton step (Cholesky of ``M0 + rho J^T J``, then the multipliers' 5 x 5
    system) against numpy's LU of the whole saddle-point matrix; the fallback LU too."""
    rng = np.random.default_rng(seed)
    n = 24
    J = rng.normal(size=(5, n))
    Q = rng.normal(size=(n, n))
    M0 = Q @ Q.T / n + 0.1 * np.eye(n)
    M0 -= 0.5 * np.outer(J[0], J[0])  # indefinite, positive definite on J's null space
    q, r = rng.normal(size=n), rng.normal(size=5)
    K = np.block([[M0, J.T], [J, np.zeros((5, 5))]])
    ref = np.linalg.solve(K, np.concatenate([q, -r]))
    dw, dl, ok = energy._kkt_solve(M0, J, q, r, 1.0 / 40, 0)
    assert ok
    np.testing.assert_allclose(np.concatenate([dw, dl]), ref, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(energy._lu_solve(K, np.concatenate([q, -r])), ref, rtol=1e-10,
                               atol=1e-12)
