"""Benchmark of the continuation planner for general convex bodies.

Seeded random goals on an ellipsoid (semi-axes 30, 25, 20 mm), on a superquadric (same
axes, exponents 0.8, 0.9) and on the estimator's fitted surface model of that ellipsoid
(``fitted_gauge``, degree 4, what the exploration loop plans on; its changed model is the fit
to the changed ellipsoid): success rate, median and p99 planning time, warm-start
replanning time after a ~5 % change of the axes (with the dense, checked plan:
``warm_replan_median_ms``; the inputs alone: ``warm_resolve_median_ms``), and in the same run
a CasADi/IPOPT baseline (``baselines/casadi_general.py``: chart-free, a quaternion state and
the contact points on the body, 40 intervals, minimum input energy, the finger box and the
joint ranges as bounds, warm start, IPOPT's limited-memory Hessian, which was 2-3x faster
than the exact one on both bodies; the first ``--baseline-goals`` goals; not for the fitted
model; IPOPT's own solve time, the NLP's construction not counted): ``speedup_median`` (the
baseline's median over dexroll's, over the goals both solve), ``path_ratio_median`` and
``path_ratio_max`` (dexroll's contact path over the baseline's, same goals).

The success test is the same for both and shares no code with dexroll: the motion is
executed by the baseline's chart-free model (angular velocity constant between the rows of
dexroll's dense plan, or over the baseline's intervals; RK4) and must end within 0.01 deg
and 0.01 mm of the goal with the lower contact on its finger and the joints in their ranges
at every row; a dexroll plan must also agree with that execution, contact and joints, to
0.01 mm at every row (``planned_but_failed_check`` counts the plans that did not). The fitted
model is not a body the baseline's model takes: its success is the planner's own check.
``startup_cpu_s``: CPU time of the whole process ``dexroll plan --object ellipsoid ...``
(numba's import and its cache load included; median of three).

Goals: rotation about a uniformly random axis by an angle uniform in [5, MAX] degrees
(``--max-deg``, default 180), final contact uniform in +-8 mm, on the default hand (fingers
+-60 mm, joints +-80 mm). Two more sections per object (``--range-goals`` each, 0 skips them)
show the rest of SO(3): ``large_rotations``, 90 to 180 degrees on the default hand, where one
leg of rolling often cannot stay on the fingers; ``full_range``, 0 to 180 degrees and contact
within +-30 mm on the larger hand of the sphere planner's benchmark (fingers +-100 mm, joints
+-200 mm).

    python benchmarks/plan_general.py [--goals 200] [--baseline-goals 20] [--max-deg 180]
                                      [--json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import resource
import subprocess
import sys
import time

import numpy as np
from tqdm import tqdm

from baselines.casadi_general import GeneralBaseline
from dexroll.errors import ConvergenceError
from dexroll.geometry import Ellipsoid, Superquadric
from dexroll.planning.continuation.planner import replan_general, solve_general
from dexroll.planning.goals import Goal, PlanOptions


def random_goals(n: int, max_deg: float, seed: int = 0, min_deg: float = 5.0,
                 contact: float = 0.008) -> list[Goal]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        out.append(Goal.from_rotvec_deg(axis * rng.uniform(min_deg, max_deg),
                                        rng.uniform(-contact, contact, 2)))
    return out


def fitted_gauge(body, degree: int = 4):
    """The estimator's surface model (``GaugeModel``) fitted to a body's radial function."""
    from dexroll.geometry.body import fibonacci_directions
    from dexroll.geometry.fitted_model import GaugeModel, monomial_jet

    d = fibonacci_directions(500)
    r = np.linalg.norm(body.radial_point(d), axis=1)
    M = monomial_jet(d, degree, order=0)[0]
    return GaugeModel(degree, np.linalg.lstsq(M, 1.0 / r**2, rcond=None)[0])


LARGE_HAND = PlanOptions(finger_half_size=(0.1, 0.1), q2_limits=(-0.2, 0.2),
                         q3_limits=(-0.2, 0.2))


def success_and_times(body, name: str, goals, options: PlanOptions, quiet: bool,
                      model: GeneralBaseline | None = None) -> dict:
    """Cold solves only: success rate (with ``model``, its check of the dense plan), median
    and p99 time of the successes."""
    t, ok = [], []
    for g in tqdm(goals, desc=name, file=sys.stderr, disable=quiet):
        t0 = time.perf_counter()
        try:
            sol = solve_general(body, g, options)
        except ConvergenceError:
            sol = None
        t.append((time.perf_counter() - t0) * 1e3)
        ok.append(sol is not None and (model is None or model.check_plan(g, sol.plan, options)))
    t, ok = np.array(t), np.array(ok)
    return {"goals": len(goals), "success_rate": float(ok.mean()),
            "median_solve_ms": float(np.median(t[ok])) if ok.any() else math.nan,
            "p99_solve_ms": float(np.percentile(t[ok], 99)) if ok.any() else math.nan,
            "failed_median_ms": float(np.median(t[~ok])) if (~ok).any() else None}


def baseline_substeps(body) -> int:
    """RK4 steps per interval of the baseline: the fewest with which its solutions pass the
    0.01 mm success test (with 2, the superquadric's ends were 0.02-0.15 mm off on 13 of 20
    goals; with 4, 0.005-0.008 mm)."""
    return 4 if isinstance(body, Superquadric) else 2


def run(body, changed, name: str, goals, n_warm: int, n_base: int, quiet: bool,
        hessian: str = "limited-memory", independent: bool = True):
    model = (GeneralBaseline(body, PlanOptions(), substeps=baseline_substeps(body),
                             hessian=hessian) if independent else None)
    times, sols = [], []
    for g in tqdm(goals, desc=f"{name}: cold", file=sys.stderr, disable=quiet):
        t0 = time.perf_counter()
        try:
            sol = solve_general(body, g, PlanOptions())
        except ConvergenceError:
            sol = None
        times.append((time.perf_counter() - t0) * 1e3)
        sols.append(sol)
    planned = [s is not None for s in sols]
    # the success test: the dense plan executed by the baseline's chart-free model
    ok = [s is not None and (model is None or model.check_plan(g, s.plan))
          for g, s in zip(goals, sols)]
    t = np.array(times)
    warm, warm_ok, warm_it, cold_it, resolve = [], 0, [], [], []
    done = [s for s in sols if s is not None][:n_warm]
    for s in tqdm(done, desc=f"{name}: warm", file=sys.stderr, disable=quiet):
        t0 = time.perf_counter()
        try:
            w = replan_general(s, changed)
            warm_ok += 1
            warm_it.append(w.stats.newton_iterations)
            cold_it.append(s.stats.newton_iterations)
        except ConvergenceError:
            pass
        warm.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        try:
            replan_general(s, changed, dense=False)
            resolve.append((time.perf_counter() - t0) * 1e3)
        except ConvergenceError:
            pass
    base_ok, base_t, base_path = [], [], []
    for g in tqdm(goals[:n_base], desc=f"{name}: casadi", file=sys.stderr, disable=quiet):
        r = model.solve(g)
        base_ok.append(r.success)
        base_t.append(r.solve_time_ms)
        base_path.append(r.path_length_m)
    med = float(np.median(t[ok])) if any(ok) else math.nan
    bmed = float(np.median(base_t)) if base_t else None
    nb = len(base_t)
    both = np.array(ok[:nb], bool) & np.array(base_ok, bool)
    speedup = ratio_med = ratio_max = None
    if both.any():
        bt_both = np.array(base_t)[both]
        speedup = float(np.median(bt_both) / np.median(t[:nb][both]))
        mine = np.array([sols[i].plan.stats.path_length_m for i in np.flatnonzero(both)])
        ratios = mine / np.array(base_path)[both]
        ratio_med, ratio_max = float(np.median(ratios)), float(np.max(ratios))
    return {
        "goals": len(goals),
        "success_rate": float(np.mean(ok)),
        "planned_but_failed_check": int(np.sum(np.array(planned) & ~np.array(ok))),
        "median_solve_ms": med,
        "p99_solve_ms": float(np.percentile(t[ok], 99)) if any(ok) else math.nan,
        "warm_replan_median_ms": float(np.median(warm)) if warm else None,
        "warm_replan_success_rate": warm_ok / len(done) if done else None,
        "warm_resolve_median_ms": float(np.median(resolve)) if resolve else None,
        "warm_newton_iterations_median": float(np.median(warm_it)) if warm_it else None,
        "cold_newton_iterations_median": float(np.median(cold_it)) if cold_it else None,
        "baseline_goals": len(base_t),
        "baseline_success_rate": float(np.mean(base_ok)) if base_ok else None,
        "baseline_median_solve_ms": bmed,
        "both_solved": int(both.sum()),
        "speedup_median": speedup,
        "path_ratio_median": ratio_med,
        "path_ratio_max": ratio_max,
        "max_over_median": float(np.max(t[ok]) / med) if any(ok) else math.nan,
    }


STARTUP_CMD = ("plan", "--object", "ellipsoid", "--axes", "0.03", "0.025", "0.02",
               "--rotate", "0", "0", "30")


def startup_cpu_s(repeats: int = 3) -> float:
    """CPU seconds (user + system) of the whole process ``dexroll plan --object ellipsoid
    ...`` (numba's import and cache load included), the median of ``repeats`` runs."""
    out = []
    for _ in range(repeats):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([sys.executable, "-m", "dexroll", *STARTUP_CMD], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        out.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
    return float(np.median(out))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goals", type=int, default=200)
    ap.add_argument("--baseline-goals", type=int, default=20)
    ap.add_argument("--warm-goals", type=int, default=50)
    ap.add_argument("--max-deg", type=float, default=180.0)
    ap.add_argument("--baseline-hessian", choices=["exact", "limited-memory"],
                    default="limited-memory", help="IPOPT's Hessian for the baseline")
    ap.add_argument("--range-goals", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if importlib.util.find_spec("casadi") is None:  # the baseline and the success test's model
        print("plan_general.py: needs CasADi (pip install -e '.[baselines]')", file=sys.stderr)
        return 2
    goals = random_goals(args.goals, args.max_deg, args.seed)
    axes, change = np.array([0.03, 0.025, 0.02]), np.array([1.05, 0.95, 1.03])
    bodies = {"ellipsoid": (Ellipsoid(axes), Ellipsoid(axes * change)),
              "superquadric": (Superquadric(axes, (0.8, 0.9)),
                               Superquadric(axes * change, (0.8, 0.9))),
              "fitted_gauge": (fitted_gauge(Ellipsoid(axes)),
                               fitted_gauge(Ellipsoid(axes * change)))}
    out = {k: run(b, c, k, goals, args.warm_goals,
                  0 if k == "fitted_gauge" else args.baseline_goals, args.json,
                  args.baseline_hessian, independent=k != "fitted_gauge")
           for k, (b, c) in bodies.items()}
    if args.range_goals > 0:
        large = random_goals(args.range_goals, 180.0, args.seed + 1, min_deg=90.0)
        full = random_goals(args.range_goals, 180.0, args.seed + 2, min_deg=0.0, contact=0.03)
        for k, (b, _) in bodies.items():
            gauge = k == "fitted_gauge"
            out[k]["large_rotations"] = success_and_times(
                b, f"{k}: 90-180 deg", large, PlanOptions(), args.json,
                None if gauge else GeneralBaseline(b, PlanOptions()))
            out[k]["full_range"] = success_and_times(
                b, f"{k}: large hand", full, LARGE_HAND, args.json,
                None if gauge else GeneralBaseline(b, LARGE_HAND))
    out["startup_cpu_s"] = startup_cpu_s()
    if args.json:
        print(json.dumps(out))
    else:
        for k, r in out.items():
            if not isinstance(r, dict):
                print(f"{k:34s} {r}")
                continue
            print(f"{k}:")
            for key, val in r.items():
                if isinstance(val, dict):
                    print(f"  {key}:")
                    for k2, v2 in val.items():
                        print(f"    {k2:30s} {v2}")
                else:
                    print(f"  {key:32s} {val}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
