"""Planning on a fitted model: warm-started continuation, with a cold fallback.

The continuation planner (:mod:`dexroll.planning.continuation.planner`) seeds every problem with the
exact sphere planner and continues the shape from the sphere to the body. On a fitted model
(an implicit gauge surface, whose support map is a Newton solve) every evaluation is costly,
so that homotopy can spend the planner's time budget before it converges (measured: a 45 deg
tilt about y on the fitted 30/25/20 mm ellipsoid fails after 6 s; the true ellipsoid plans
in 0.4 s). The warm starts here go through a cheaper body first:

* ``"proxy"`` (default): solve on the axis-aligned ellipsoid with the model's extents along
  O's axes (analytic, fast), then warm-start replan onto the fitted model
  (:func:`~dexroll.planning.continuation.planner.replan_general`: the homotopy runs from the
  proxy to
  the model with the same start and goal, seeded by the proxy's solution). Same case:
  0.5 s + 1.7 s;
* ``"previous"``: the same from the last-but-one estimation round's model (the model
  "refined" by the last round). Measured on 15 s explorations it costs a cold solve on the
  previous model plus the replan, i.e. more than a cold solve on the final model: a gain only
  if the previous plan was computed while the hand was still exploring;
* ``"cold"``: :func:`~dexroll.planning.continuation.planner.solve_general` on the model.

Every warm start falls back to cold solves (``COLD_ATTEMPTS``, each with other restarts).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from dexroll.errors import ConvergenceError, UsageError
from dexroll.geometry import Ellipsoid
from dexroll.planning.continuation.flows import warm_up
from dexroll.planning.continuation.planner import replan_general, solve_general
from dexroll.planning.plan import Plan

COLD_ATTEMPTS = 2
SEEDS = ("proxy", "previous", "cold")


@dataclass(frozen=True)
class ModelPlanInfo:
    """How :func:`plan_on_model` got its plan (part of ``report.json["plan"]``).

    Attributes
    ----------
    seed : str
        The warm start asked for (``SEEDS``).
    warm_start : bool
        A warm replan gave the plan.
    plan_ms : float
        The final solve (the warm replan, or the cold solves), ms.
    seed_plan_ms : float or None
        The solve on the proxy or the previous model (None: none was tried).
    cold_attempts : int or None
        Cold solves made (None: the warm replan gave the plan).
    """

    seed: str
    warm_start: bool
    plan_ms: float
    seed_plan_ms: float | None = None
    cold_attempts: int | None = None

    def to_dict(self) -> dict:
        out = {"seed": self.seed, "warm_start": self.warm_start,
               "seed_plan_ms": self.seed_plan_ms, "plan_ms": self.plan_ms,
               "cold_attempts": self.cold_attempts}
        return {k: v for k, v in out.items() if v is not None}


@dataclass(frozen=True)
class ModelPlan:
    """A plan on a model and how it was got (:func:`plan_on_model`).

    Attributes
    ----------
    plan : Plan
    info : ModelPlanInfo
    """

    plan: Plan
    info: ModelPlanInfo

    def to_dict(self) -> dict:
        """The plan's summary, then how it was got (as in ``report.json["plan"]``)."""
        return {**self.plan.summary(), **self.info.to_dict()}


def proxy_ellipsoid(model):
    """The axis-aligned ellipsoid with ``model``'s mean extents along O's axes.

    Semi-axis ``i`` is the mean of the model's radial distances along ``+e_i`` and ``-e_i``.
    """

    e = np.eye(3)
    r = np.linalg.norm(model.radial_point(np.concatenate([e, -e])), axis=1)
    return Ellipsoid(0.5 * (r[:3] + r[3:]))


def plan_on_model(model, goal, options, previous_model=None, seed: str = "proxy") -> ModelPlan:
    """Plan ``goal`` on ``model`` (continuation planner), warm-started as ``seed`` says.

    Parameters
    ----------
    model : ConvexBody
    goal : Goal
    options : PlanOptions
    previous_model : ConvexBody, optional
        For ``seed="previous"`` (without it, that falls back to cold).
    seed : {"proxy", "previous", "cold"}

    Returns
    -------
    ModelPlan

    Raises
    ------
    ConvergenceError
    """

    if seed not in SEEDS:
        raise UsageError(f"plan seed must be one of {', '.join(SEEDS)}, got {seed!r}")
    warm_up(model)  # compile the model's kernels (once after an install) outside the timings
    seed_ms = None
    start = {"proxy": lambda: proxy_ellipsoid(model),
             "previous": lambda: previous_model}.get(seed, lambda: None)()
    if start is not None:
        t0 = time.perf_counter()
        try:
            first = solve_general(start, goal, options)
        except ConvergenceError:
            first = None
        seed_ms = (time.perf_counter() - t0) * 1e3
        if first is not None:
            t0 = time.perf_counter()
            try:
                sol = replan_general(first, model)
                return ModelPlan(sol.plan, ModelPlanInfo(
                    seed, sol.stats.seed == "warm", (time.perf_counter() - t0) * 1e3, seed_ms))
            except ConvergenceError:
                pass
    t0 = time.perf_counter()
    for k in range(COLD_ATTEMPTS):  # the planner's budget is wall time: retry with new restarts
        try:
            sol = solve_general(model, goal, dataclasses.replace(options, seed=options.seed + k))
            break
        except ConvergenceError:
            if k == COLD_ATTEMPTS - 1:
                raise
    return ModelPlan(sol.plan,
                     ModelPlanInfo(seed, False, (time.perf_counter() - t0) * 1e3, seed_ms, k + 1))
