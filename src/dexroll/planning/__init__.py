"""dexroll.planning: reorientation plans by rolling (see docs/architecture.md).

* :mod:`.goals` -- :class:`Goal`, :class:`PlanOptions` (shared by every planner);
* :mod:`.plan` -- :class:`Plan` and the plan file of ``conventions.md``;
* :mod:`.sphere_flows`, :mod:`.sphere`, :mod:`.sphere_plan` -- the exact sphere planner
  (closed-form flows of the triangular form, eq. (13) by Levenberg-Marquardt, legs);
* :mod:`.optimize`, :mod:`.sphere_smooth` -- the ``short`` objective (path length under
  eq. (13) and the workspace): alternating g1/g2 segments, and free input directions;
* :mod:`.baseline_casadi` -- the CasADi/IPOPT multiple-shooting baseline of the benchmark;
* :mod:`.continuation` -- the planner for general convex shapes (issue 4).
"""

from dexroll.planning.goals import Goal, PlanOptions, read_goals_csv
from dexroll.planning.plan import PLAN_HEADER, Plan, read_plan_csv
from dexroll.planning.sphere_plan import plan_sphere

__all__ = ["PLAN_HEADER", "Goal", "Plan", "PlanOptions", "plan_sphere", "read_goals_csv",
           "read_plan_csv"]
