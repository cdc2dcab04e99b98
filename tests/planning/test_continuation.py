"""The continuation planner for general convex bodies, checked against the chart-free rollout."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dexroll.errors import UsageError
from dexroll.geometry import Ellipsoid, Superquadric
from dexroll.kinematics.hand import plane_forms
from dexroll.kinematics.montana import contact_rates
from dexroll.kinematics.rollout import rollout_joints
from dexroll.metrics.reorientation import position_error_mm, rotation_error_deg
from dexroll.planning.continuation.flows import endpoint, fast_chart, rotation_rate
from dexroll.planning.continuation.planner import replan_general, solve_general
from dexroll.planning.goals import Goal, PlanOptions

BODIES = {
    "ellipsoid": Ellipsoid([0.03, 0.025, 0.02]),
    "ellipsoid-2to1": Ellipsoid([0.03, 0.02, 0.015]),
    "superquadric": Superquadric([0.03, 0.025, 0.02], (0.8, 0.9)),
    "superquadric-2to1": Superquadric([0.024, 0.03, 0.015], (1.2, 0.8)),
}


def _random_rotation(rng):
    P = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    return P * np.linalg.det(P)


@pytest.mark.parametrize("name", ["ellipsoid", "superquadric"])
def test_flows_match_montana(name):
    """The composed quadratures equal Montana's equations integrated as an ODE."""
    rng = np.random.default_rng(1)
    chart = fast_chart(BODIES[name], _random_rotation(rng))
    s0 = np.array([0.001, -0.002, 0.1, -0.2, 0.3])  # (x, y, u, v, psi)
    delta = rng.normal(scale=0.4, size=(4, 2))
    fl = endpoint(chart, s0, delta, pieces=4, order=6, jacobian=False)

    def rhs(_t, s, d):
        F = chart.forms(s[None, 2:4])
        om = rotation_rate(F, s[4:5], d[None])
        af, ao, pd = contact_rates(plane_forms(1), F, s[4:5], om)
        np.testing.assert_allclose(ao[0], d, atol=1e-9)  # Prop. 1: alpha_o' = w
        return np.concatenate([af[0], ao[0], pd])

    s = s0.copy()
    for d in delta:
        s = solve_ivp(rhs, (0, 1), s, args=(d,), rtol=1e-11, atol=1e-13).y[:, -1]
    np.testing.assert_allclose(fl.end, s, atol=1e-7)


@pytest.mark.parametrize("name", ["ellipsoid", "superquadric"])
def test_jacobian_matches_finite_differences(name):
    rng = np.random.default_rng(2)
    chart = fast_chart(BODIES[name], _random_rotation(rng))
    s0 = np.array([0.0, 0.0, 0.0, 0.1, -0.5])
    delta = rng.normal(scale=0.4, size=(5, 2))
    fl = endpoint(chart, s0, delta, 3, 6)
    J = np.zeros_like(fl.jac)
    eps = 1e-6
    for j in range(delta.size):
        d = delta.ravel().copy()
        d[j] += eps
        fp = endpoint(chart, s0, d.reshape(-1, 2), 3, 6, jacobian=False).end
        d[j] -= 2 * eps
        fm = endpoint(chart, s0, d.reshape(-1, 2), 3, 6, jacobian=False).end
        J[:, j] = (fp - fm) / (2 * eps)
    np.testing.assert_allclose(fl.jac, J, atol=2e-6)


@pytest.mark.parametrize("name", ["ellipsoid", "superquadric"])
def test_segment_sensitivities_match_finite_differences(name):
    """d z / d delta and d q / d delta at every segment end (the workspace descent's)."""
    rng = np.random.default_rng(3)
    chart = fast_chart(BODIES[name], _random_rotation(rng))
    s0 = np.array([0.001, 0.0, 0.2, -0.1, 0.4])
    delta = rng.normal(scale=0.4, size=(4, 2))
    fl = endpoint(chart, s0, delta, 3, 6, joints=True)
    nojac = endpoint(chart, s0, delta, 3, 6, jacobian=False, joints=True)
    np.testing.assert_allclose(fl.seg_q, nojac.seg_q, atol=1e-15)
    Jz = np.zeros_like(fl.seg_jac_z)
    Jq = np.zeros_like(fl.seg_jac_q)
    eps = 1e-6
    for j in range(delta.size):
        d = delta.ravel().copy()
        d[j] += eps
        p = endpoint(chart, s0, d.reshape(-1, 2), 3, 6, jacobian=False, joints=True)
        d[j] -= 2 * eps
        m = endpoint(chart, s0, d.reshape(-1, 2), 3, 6, jacobian=False, joints=True)
        Jz[:, j] = (p.seg_end[:, 0] - m.seg_end[:, 0]
                    + 1j * (p.seg_end[:, 1] - m.seg_end[:, 1])) / (2 * eps)
        Jq[:, j] = (p.seg_q - m.seg_q) / (2 * eps)
    # one-sided differences of the forms (step 1e-6) inside: relative error ~1e-6
    np.testing.assert_allclose(fl.seg_jac_z, Jz, atol=2e-6 * np.abs(Jz).max())
    np.testing.assert_allclose(fl.seg_jac_q, Jq, atol=2e-6 * np.abs(Jq).max())
    assert np.all(fl.seg_jac_z[np.triu_indices(4, 1)[0], 2 * np.triu_indices(4, 1)[1]] == 0)


def _random_goal(rng, max_deg):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return Goal.from_rotvec_deg(axis * rng.uniform(5, max_deg), rng.uniform(-0.008, 0.008, 2))


def _check_with_rollout(body, goal, plan):
    ro = rollout_joints(body, plan.t, plan.q[:, 1], plan.q[:, 2])
    assert rotation_error_deg(ro.R[-1], goal.R_goal) < 0.05
    assert position_error_mm(ro.lower[-1], goal.contact_xy) < 0.05
    # the plan's predicted poses agree with the rollout along the way
    ang = [rotation_error_deg(a, b) for a, b in zip(ro.R, plan.R)]
    assert max(ang) < 0.05
    assert np.max(np.abs(ro.p - plan.p)) < 5e-5
    assert np.max(np.abs(ro.lower[:, :2] - plan.lower_xy)) < 5e-5
    assert np.max(np.abs(ro.q[:, 0] - plan.q[:, 0])) < 5e-5
    assert plan.max_rotation_step_deg() <= 0.5


# the superquadric rollouts (iterative support points at every step) take ~30 s each
SLOW = pytest.mark.slow
CASES = [("ellipsoid", 0, 60), ("ellipsoid", 1, 60), ("ellipsoid-2to1", 2, 45),
         ("ellipsoid-2to1", 3, 45), pytest.param("superquadric", 4, 20, marks=SLOW),
         pytest.param("superquadric-2to1", 5, 20, marks=SLOW)]


@pytest.mark.slow
@pytest.mark.parametrize("name,seed,max_deg", CASES)
def test_plans_reach_their_goals_under_the_rollout(name, seed, max_deg):
    body = BODIES[name]
    goal = _random_goal(np.random.default_rng(seed), max_deg)
    sol = solve_general(body, goal, PlanOptions())
    plan = sol.plan
    assert plan.stats.converged
    assert plan.stats.continuation_steps >= 1 and plan.stats.newton_iterations >= 1
    assert plan.stats.rotation_error_deg < 0.01 and plan.stats.position_error_mm < 0.01
    _check_with_rollout(body, goal, plan)


@pytest.mark.slow
def test_fig2_goal_on_an_ellipsoid():
    body = BODIES["ellipsoid"]
    goal = Goal.from_rotvec_deg([0, 0, 30], [0, 0])
    plan = solve_general(body, goal).plan
    _check_with_rollout(body, goal, plan)
    assert np.all(np.abs(plan.lower_xy) <= 0.05)


@pytest.mark.slow
def test_warm_start_converges_in_fewer_iterations():
    body = Ellipsoid([0.03, 0.025, 0.02])
    goal = Goal.from_rotvec_deg([0, 0, 30], [0.003, -0.002])
    cold = solve_general(body, goal)
    changed = Ellipsoid(body.axes * np.array([1.05, 0.95, 1.05]))
    warm = replan_general(cold, changed)
    cold2 = solve_general(changed, goal)
    assert warm.stats.seed == "warm"
    assert warm.stats.newton_iterations < cold2.stats.newton_iterations
    _check_with_rollout(changed, goal, warm.plan)


@pytest.mark.slow
@pytest.mark.parametrize("rotate,xy,rollout", [((-155.0, -9.5, 2.3), (0.0025, -0.0011), True),
                                               pytest.param((63.8, 151.6, 61.0),
                                                            (-0.003, -0.0012), False,
                                                            marks=SLOW)])
def test_large_rotations_on_the_small_hand_split_into_legs(rotate, xy, rollout):
    """Rotations the exact sphere seeds cannot fit on the fingers in one leg are planned in
    several legs (the feasible objective); the short objective's seed, the sphere's locally
    shortest path inside the workspace, fits in one leg and is shorter."""
    body = BODIES["ellipsoid"]
    goal = Goal.from_rotvec_deg(rotate, xy)
    sol = solve_general(body, goal, PlanOptions(objective="feasible"))
    assert sol.stats.legs >= 2
    if rollout:  # the second goal's 8 legs (1.4 m of rolling) take 15 s to roll out again
        _check_with_rollout(body, goal, sol.plan)
    short = solve_general(body, goal, PlanOptions())
    assert short.plan.stats.path_length_m < 0.7 * sol.plan.stats.path_length_m
    _check_with_rollout(body, goal, short.plan)


def test_goal_outside_the_workspace_is_a_usage_error():
    with pytest.raises(UsageError):
        solve_general(BODIES["ellipsoid"], Goal.from_rotvec_deg([0, 0, 10], [0.2, 0.0]))


@pytest.mark.slow
def test_short_objective_shortens_the_contact_path():
    body = BODIES["ellipsoid"]
    goal = Goal.from_rotvec_deg([0, 0, 30], [0.003, -0.002])
    feasible = solve_general(body, goal, PlanOptions(objective="feasible")).plan
    short = solve_general(body, goal, PlanOptions(objective="short")).plan
    assert short.stats.path_length_m < feasible.stats.path_length_m
    _check_with_rollout(body, goal, short)


@pytest.mark.parametrize("rot,xy", [((0, 0, 0), (0, 0)),
                                     pytest.param((0, 0, 0.5), (0, 0), marks=pytest.mark.slow),
                                     pytest.param((0, 0, 0), (0.001, 0), marks=pytest.mark.slow)])
def test_trivial_and_tiny_goals(rot, xy):
    body = BODIES["ellipsoid"]
    goal = Goal.from_rotvec_deg(rot, xy)
    plan = solve_general(body, goal).plan
    assert len(plan.t) >= 2 and np.all(np.diff(plan.t) > 0)
    _check_with_rollout(body, goal, plan)


@pytest.mark.slow
def test_the_short_objective_keeps_the_shortest_of_its_rivals():
    """Three rival seeds are tried and the shortest plan kept; an iteration budget spent by
    the first stops the search there (no further seed is generated)."""
    body = BODIES["ellipsoid"]
    goal = Goal.from_rotvec_deg((20, -35, 50), (0.004, -0.003))
    full = solve_general(body, goal).plan
    first = solve_general(body, goal, max_iterations=1).plan
    assert full.stats.seeds_tried == 3 and first.stats.seeds_tried == 1
    assert full.stats.path_length_m <= first.stats.path_length_m
    _check_with_rollout(body, goal, first)
