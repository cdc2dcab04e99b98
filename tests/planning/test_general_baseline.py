"""dexroll's general plans executed by the benchmark's chart-free model
(benchmarks/baselines/casadi_general.py: a quaternion state, the body as its implicit function,
no code shared with the planner): contact and joints must agree, and the goal be reached."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from dexroll.geometry import Ellipsoid, Superquadric
from dexroll.planning.continuation.planner import solve_general
from dexroll.planning.goals import Goal, PlanOptions

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"
AXES = np.array([0.03, 0.025, 0.02])


@pytest.fixture(scope="module")
def baseline():
    pytest.importorskip("casadi")
    import sys

    sys.path.insert(0, str(BENCH))  # the module imports its sibling as baselines.casadi_sphere
    try:
        spec = importlib.util.spec_from_file_location("casadi_general_under_test",
                                                      BENCH / "baselines" / "casadi_general.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # its dataclasses look their module up
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCH))
    return module


@pytest.mark.parametrize("body, rotate_deg, contact", [
    (Ellipsoid(AXES), (20.0, -35.0, 50.0), (0.004, -0.003)),
    (Superquadric(AXES, (0.8, 0.9)), (-60.0, 10.0, 100.0), (-0.005, 0.006)),
])
def test_the_chart_free_model_executes_the_plan(baseline, body, rotate_deg, contact):
    model = baseline.GeneralBaseline(body, intervals=2)  # the NLP itself is not solved here
    goal = Goal.from_rotvec_deg(rotate_deg, contact)
    plan = solve_general(body, goal, PlanOptions()).plan
    assert model.check_plan(goal, plan)
    # the check has teeth: the joints 0.05 mm off, or another goal, fail it
    shifted = type(plan)(plan.t, plan.q + [0.0, 5e-5, 0.0], plan.lower_xy, plan.p, plan.quat_wxyz,
                         plan.stats)
    assert not model.check_plan(goal, shifted)
    assert not model.check_plan(Goal.from_rotvec_deg(rotate_deg, (contact[0] + 1e-4, contact[1])),
                                plan)
