"""Planning on a model with the warm starts of dexroll.explore.planning."""

from __future__ import annotations

import numpy as np
import pytest

from dexroll.errors import UsageError
from dexroll.explore.planning import plan_on_model, proxy_ellipsoid
from dexroll.geometry import Ellipsoid, Superquadric
from dexroll.metrics import position_error_mm, rotation_error_deg
from dexroll.planning.goals import Goal, PlanOptions


def test_proxy_of_an_ellipsoid_is_itself():
    axes = np.array([0.03, 0.025, 0.02])
    np.testing.assert_allclose(proxy_ellipsoid(Ellipsoid(axes)).axes, axes, rtol=1e-9)


@pytest.mark.parametrize("seed", ["proxy", "previous", "cold"])
def test_plan_reaches_the_goal_on_the_model(seed):
    """Each seed gives a plan that the planner's own (dense) check finds at the goal; the
    kinematics are checked against the rollout in tests/planning."""
    body = Superquadric([0.03, 0.025, 0.02], [0.8, 0.8])
    goal = Goal.from_rotvec_deg((0.0, 0.0, 30.0), (0.0, 0.0))
    previous = Superquadric([0.0295, 0.025, 0.0205], [0.8, 0.8])
    got = plan_on_model(body, goal, PlanOptions(), previous, seed)
    plan, info = got.plan, got.info
    assert info.seed == seed
    assert info.warm_start == (seed != "cold")
    d = info.to_dict()
    assert list(d)[:2] == ["seed", "warm_start"] and d["plan_ms"] == info.plan_ms
    assert ("seed_plan_ms" in d) == (seed != "cold")
    assert got.to_dict() == {**plan.summary(), **d}
    assert rotation_error_deg(plan.R[-1], goal.R_goal) < 1e-2
    assert position_error_mm(plan.lower_xy[-1], goal.contact_xy) < 1e-2
    assert np.max(np.abs(plan.q[0, 1:])) < 1e-12


def test_unknown_seed_is_a_usage_error():
    with pytest.raises(UsageError, match="plan seed"):
        plan_on_model(Ellipsoid([0.03, 0.025, 0.02]), Goal(np.eye(3), (0.0, 0.0)),
                      PlanOptions(), seed="magic")
