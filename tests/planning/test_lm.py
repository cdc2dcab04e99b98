"""The one minimum-norm Levenberg-Marquardt: its damping, its step cap, its callers' shapes."""

from __future__ import annotations

import numpy as np

from dexroll.geometry.rotations import quat_to_matrix
from dexroll.planning.goals import Goal, PlanOptions
from dexroll.planning.lm import LEVENBERG, MARQUARDT, cap_step, min_norm_lm
from dexroll.planning.sphere.problem import (
    residual_jacobian,
    solve_durations,
    sphere_problem,
    template_guesses,
)

R = 0.03


def test_damping_matrices_and_updates():
    A = np.array([[4.0, 1.0], [1.0, 2.0]])
    np.testing.assert_array_equal(LEVENBERG.diagonal(A), [3.0, 3.0])  # trace / m
    np.testing.assert_array_equal(MARQUARDT.diagonal(A), [5.0, 3.0])  # diag + 1
    batch = np.stack([A, 2 * A])
    np.testing.assert_array_equal(LEVENBERG.diagonal(batch), [[3.0, 3.0], [6.0, 6.0]])
    assert LEVENBERG.update(1e-6, True) == 1e-6 / 5 and LEVENBERG.update(1e-6, False) == 4e-6
    assert MARQUARDT.update(1e-12, True) == 1e-12  # its floor
    np.testing.assert_array_equal(MARQUARDT.update(np.array([1e-6, 1e-6]), np.array([1, 0])),
                                  [1e-7, 8e-6])


def test_cap_step_scales_the_largest_entry_down_only():
    s = np.array([0.5, -2.0, 1.0])
    np.testing.assert_array_equal(cap_step(s, 1.0), s / 2)
    assert cap_step(s, 3.0) is s
    np.testing.assert_array_equal(cap_step(np.stack([s, s / 4]), 1.0), [s / 2, s / 4])


def test_give_up_stops_a_start_that_is_not_converging():
    def ev(x, jacobian):  # x^2 + 1 = 0 has no solution: it stalls near x = 0
        return np.array([x[0] ** 2 + 1.0]), np.array([[2 * x[0]]]) if jacobian else None, None

    res = min_norm_lm(ev, [3.0], 1e-10, 40, give_up=(2, 0.5))
    assert res.iterations == 2 and res.residual > 0.5


def test_the_sphere_planners_lm_in_durations_and_in_amplitudes():
    rng = np.random.default_rng(3)
    prob = sphere_problem(R, Goal(quat_to_matrix(rng.normal(size=4)), [0.01, -0.005]),
                          PlanOptions())
    t0 = template_guesses(prob, 7)[0]
    fit = solve_durations(prob, t0)
    assert fit.residual <= 1e-10 and fit.iterations > 0
    assert np.linalg.norm(residual_jacobian(prob, fit.x)[0]) <= 1e-10
    scale = np.full(7, 0.5)  # the amplitudes variant: t = segment_time * a
    amp = solve_durations(prob, t0 / scale, scale)
    assert amp.residual <= 1e-10
    assert np.linalg.norm(residual_jacobian(prob, amp.x * scale)[0]) <= 1e-10
