"""The sphere's closed-form flows: against finite differences, each other, and rigid-body motion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dexroll.geometry.rotations import exp_so3, log_so3, quat_to_matrix
from dexroll.kinematics.contact_state import PSI, XY, U, V, X, Y, pack
from dexroll.planning.goals import Goal, PlanOptions
from dexroll.planning.sphere.flows import (
    chart_for,
    endpoint,
    endpoint_jacobian,
    omega_from_tangent,
    orientation,
    sample_segments,
    segment_ends,
    state_from_pose,
)
from dexroll.planning.sphere.problem import residual_jacobian, sphere_problem

R = 0.03
durations_st = st.lists(st.floats(-2.5, 2.5), min_size=5, max_size=9)
# (x, y, u, v, psi)
state_st = st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(-3, 3),
                     st.floats(-1.4, 1.4), st.floats(-3, 3))


@settings(max_examples=60, deadline=None)
@given(state_st, durations_st)
def test_jacobian_matches_finite_differences(s0, d):
    end, tangents = endpoint_jacobian(s0, d, R)
    np.testing.assert_allclose(end, endpoint(s0, d, R), atol=1e-15)
    h = 1e-6
    for k in range(len(d)):
        dp, dm = list(d), list(d)
        dp[k] += h
        dm[k] -= h
        a, b = endpoint(s0, dp, R), endpoint(s0, dm, R)
        fd = [(a[i] - b[i]) / (2 * h) for i in range(5)]
        for i in range(5):
            assert abs(fd[i] - tangents[k][i]) < 1e-6 * (1 + abs(fd[i]))


@settings(max_examples=40, deadline=None)
@given(state_st, durations_st)
def test_scalar_and_vectorized_flows_agree(s0, d):
    end = endpoint(s0, d, R)
    _, S = sample_segments(np.array(s0), np.array(d), R, 0.05)
    np.testing.assert_allclose(S[-1], end, atol=1e-12)
    ends = segment_ends(s0, d, R)
    assert len(ends) == len(d) + 1 and ends[0] == (s0[X], s0[Y])
    np.testing.assert_allclose(ends[-1], end[XY], atol=1e-15)


@pytest.mark.parametrize("v0", [0.0, 1e-9, 1e-3, 0.3, -1.2])
def test_g1_is_stable_at_the_equator(v0):
    """The sinc form of the g1 flow is smooth through sin v0 = 0."""
    a = endpoint((0.0, 0.0, 0.0, v0, 0.4), [1.3], R)
    b = endpoint((0.0, 0.0, 0.0, v0 + 1e-7, 0.4), [1.3], R)
    assert math.hypot(a[X] - b[X], a[Y] - b[Y]) < 1e-7 * R * 10


@pytest.mark.slow
def test_flows_are_rigid_rolling_motions():
    """Joint columns of a sampled flow, integrated as a rigid sphere (no slip, no spin) between
    the plates, give the orientations the flows predict: independent of the chart."""
    rng = np.random.default_rng(0)
    Q = exp_so3(rng.normal(size=3))
    s0 = pack([0.01, -0.02], [0.3, 0.4], -0.7)
    _, S = sample_segments(s0, rng.normal(size=7), R, math.radians(0.1))
    Rs = orientation(S, Q)
    q2, q3 = 2 * S[:, X], 2 * S[:, Y]
    Rc = Rs[0]
    worst = 0.0
    for k in range(len(S) - 1):
        w = np.array([-(q3[k + 1] - q3[k]), q2[k + 1] - q2[k], 0.0]) / (2 * R)
        Rc = exp_so3(w) @ Rc
        worst = max(worst, np.linalg.norm(log_so3(Rc @ Rs[k + 1].T)))
    assert np.degrees(worst) < 1e-4


def test_omega_from_tangent_matches_orientation_derivative():
    rng = np.random.default_rng(1)
    Q = exp_so3(rng.normal(size=3))
    for _ in range(5):
        s = rng.normal(size=5) * [0.01, 0.01, 2, 0.6, 2]
        tv = rng.normal(size=5)
        Ra = orientation(s[None], Q)[0]
        Rb = orientation((s + 1e-7 * tv)[None], Q)[0]
        np.testing.assert_allclose(log_so3(Rb @ Ra.T) / 1e-7, omega_from_tangent(s, tv),
                                   atol=1e-5)


def test_orientation_is_smooth_past_the_poles():
    Q = np.eye(3)
    v = np.linspace(1.3, 1.9, 61)
    S = pack(np.zeros((len(v), 2)), np.column_stack([np.full_like(v, 0.2), v]), 0.5)
    Rs = orientation(S, Q)
    steps = np.linalg.norm(log_so3(Rs[1:] @ np.swapaxes(Rs[:-1], 1, 2)), axis=1)
    np.testing.assert_allclose(steps, 0.01, atol=1e-9)  # g2 turns the sphere at unit rate


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31))
def test_chart_and_state_round_trip(seed):
    rng = np.random.default_rng(seed)
    R0, Rg = quat_to_matrix(rng.normal(size=4)), quat_to_matrix(rng.normal(size=4))
    Q, du = chart_for(-R0[2], -Rg[2])
    s0 = state_from_pose(R0, [0.0, 0.0], Q)
    sg = state_from_pose(Rg, [0.0, 0.0], Q)
    assert abs(s0[U]) < 1e-9 and abs(s0[V]) < 1e-9 and abs(sg[V]) < 1e-9
    assert abs(math.remainder(sg[U] - du, 2 * math.pi)) < 1e-9
    np.testing.assert_allclose(orientation(sg[None], Q)[0], Rg, atol=1e-12)
    # the planner's pure-Python setup agrees with the numpy one
    prob = sphere_problem(R, Goal(Rg, [0.01, 0.0]), PlanOptions(R_start=R0))
    np.testing.assert_allclose(prob.Q, Q, atol=1e-12)
    np.testing.assert_allclose(np.array(prob.G), Q.T @ Rg.T, atol=1e-12)
    np.testing.assert_allclose(prob.s0, s0, atol=1e-12)
    assert abs(s0[PSI]) <= math.pi


def test_residual_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    prob = sphere_problem(R, Goal(quat_to_matrix(rng.normal(size=4)), [0.01, -0.02]),
                          PlanOptions())
    t = rng.normal(size=7) * 0.5
    r, J = residual_jacobian(prob, t)
    h = 1e-6
    for k in range(7):
        tp, tm = t.copy(), t.copy()
        tp[k] += h
        tm[k] -= h
        fd = (residual_jacobian(prob, tp)[0] - residual_jacobian(prob, tm)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, k], fd, atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batched_residual_and_jacobian_match_the_scalar_ones(seed):
    from dexroll.planning.sphere.batch import batch_residual, batch_residual_jacobian

    rng = np.random.default_rng(seed)
    goal = Goal(quat_to_matrix(rng.normal(size=4)), rng.uniform(-0.02, 0.02, 2))
    prob = sphere_problem(R, goal, PlanOptions())
    X = rng.normal(scale=2.0, size=(9, 7))
    X[0] = 0.0  # the stationary guess (small-argument series everywhere)
    X[1, ::2] = 1e-3
    r, J = batch_residual_jacobian(prob, X)
    np.testing.assert_allclose(batch_residual(prob, X), r, atol=1e-12)
    for i in range(len(X)):
        rs, Js = residual_jacobian(prob, X[i])
        np.testing.assert_allclose(r[i], rs, atol=1e-10)
        np.testing.assert_allclose(J[i], Js, atol=1e-9)


def test_batched_rotation_log_near_a_half_turn():
    from dexroll.planning.sphere.batch import batch_residual

    goal = Goal.from_rotvec_deg([179.99, 0, 0])
    prob = sphere_problem(R, goal, PlanOptions())
    r = batch_residual(prob, np.zeros((2, 7)))
    np.testing.assert_allclose(np.linalg.norm(r[:, :3], axis=1), math.radians(179.99), atol=1e-9)


def test_batched_lm_converges_from_a_template():
    from dexroll.planning.sphere.batch import batch_lm
    from dexroll.planning.sphere.problem import template_guesses

    prob = sphere_problem(R, Goal.from_rotvec_deg([0, 0, 30]), PlanOptions())
    X0 = np.array(template_guesses(prob, 7)[:4])
    *_, (X, f) = batch_lm(prob, X0, 30)
    assert f.min() < 1e-9
