"""Benchmark of plan execution: closed loop (tactile tracking) against open loop, under model error.

    python benchmarks/execute.py [--object sphere|ellipsoid|superquadric|fitted] [--seeds 3]
                                 [--no-error] [--json]

The Fig. 2 manoeuvre (30 deg about the vertical, 30 mm sphere, exact sphere planner) or the
same reorientation of a 30/25/20 mm ellipsoid, a 30/28/24 mm superquadric with exponents
0.7/0.9 or a fitted model (the estimator's degree-6 gauge model, least-squares fitted to the
30/25/20 mm ellipsoid: what ``--object model:FILE.json`` loads) (continuation planner) -- a
rollout loop plan
if a planner is missing -- is executed in the simulator with the default sensor noise and a
model error: the real object is 5 % larger than the planning model, and the tactile sensor
has a force and torque bias. Baseline, in the same process on the same plan and seeds: open
loop (the plan's joints replayed). The figures are those of ``docs/evaluation.md`` (mean
over the seeds); ``realtime_factor`` is simulated time over wall time of the simulator alone
(``backend_realtime_factor``) in the closed-loop runs, ``loop_realtime_factor`` the same for
the whole control loop; the ``*_cpu`` variants divide by this process's CPU time instead
(one core's worth of work, meaningful on a loaded machine). Targets: closed loop rotation
error < 1 deg, position error < 0.5 mm, tracking RMS < 0.2 mm (``--no-error``), simulator
>= 100x real time (CPU).

Simulator baseline, in the same process on the same plan and seeds: the Python stepping path
the simulator had before its step was compiled (``baselines/sim_python.py``), closed loop;
``simulator_baseline`` reports its real-time factors, the speed-up and the largest difference
of the figures and of the final pose between the two (the same arithmetic: 0 expected for
spheres and ellipsoids; round-off for superquadrics and fitted models, whose support points are
Newton's method in both paths). With a model error, the Python path solves a scaled fitted
model's support points from a cold start at each step (it has no warm start for a scaled
body): the baseline is that path as it runs, not a warm-started one.

Second simulator baseline, the same way: the compiled step with its former Python wrapper
(``baselines/sim_wrapper_v1.py``: the state mirrored into lists after every call, validated
samples, the batch quaternion conversion for the ground truth), closed loop;
``simulator_previous`` reports its real-time factors, the speed-up and the largest
differences (0 expected: the same kernel, the same arithmetic).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

MODEL_ERROR = {
    "object_scale": 1.05,
    "wrench_sensor.force_bias": [0.05, -0.03, 0.0],
    "wrench_sensor.torque_bias": [5e-4, -3e-4, 0.0],
}
KEYS = ("position_error_mm", "rotation_error_deg", "tracking_rms_mm",
        "tracking_rms_reference_mm", "path_length_m")


def fitted_ellipsoid(axes=(0.03, 0.025, 0.02), degree: int = 6):
    """The gauge model of ``degree`` least-squares fitted to the ellipsoid's ``G`` on 400
    random directions (exact: the ellipsoid is in the model's span)."""
    from dexroll.geometry.fitted_model import GaugeModel, monomial_jet

    d = np.random.default_rng(0).normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    G = np.sum((d / np.asarray(axes)) ** 2, axis=1)
    return GaugeModel(degree, np.linalg.lstsq(monomial_jet(d, degree, order=0)[0], G,
                                              rcond=None)[0])


def make_plan(name: str):
    """(body, plan, source) for the benchmark's manoeuvre."""
    from dexroll.geometry import Ellipsoid, Sphere, Superquadric
    from dexroll.planning import Goal, plan

    body = {"sphere": lambda: Sphere(0.03),
            "ellipsoid": lambda: Ellipsoid([0.03, 0.025, 0.02]),
            "superquadric": lambda: Superquadric([0.03, 0.028, 0.024], [0.7, 0.9]),
            "fitted": fitted_ellipsoid}[name]()
    source = "sphere planner" if name == "sphere" else "continuation planner"
    return body, plan(body, Goal.from_rotvec_deg([0.0, 0.0, 30.0])), source


def run_mode(body, plan, cfg, seeds, open_loop: bool, simulator=None, poses=None) -> dict:
    from dexroll.hardware.execution import run_plan
    from dexroll.hardware.sim.simulator import Simulator

    simulator = simulator or Simulator
    runs = []
    for seed in seeds:
        sim = simulator(body, cfg.replace(seed=seed), R0=plan.R[0], contact_xy=plan.lower_xy[0])
        res = run_plan(sim, plan, body, open_loop=open_loop)
        if poses is not None:
            poses.append(np.concatenate([sim.p, sim.R.ravel()]))
        f = dict(res.figures)
        for k in ("backend_realtime_factor", "backend_realtime_factor_cpu",
                  "loop_realtime_factor_cpu"):
            f[k] = res.extra.get(k)
        runs.append(f)
    out = {k: float(np.mean([r[k] for r in runs])) for k in KEYS}
    out["rotation_error_deg_max"] = float(max(r["rotation_error_deg"] for r in runs))
    out["position_error_mm_max"] = float(max(r["position_error_mm"] for r in runs))
    out["loop_realtime_factor"] = float(np.median([r["realtime_factor"] for r in runs]))
    for k in ("backend_realtime_factor", "backend_realtime_factor_cpu",
              "loop_realtime_factor_cpu"):
        out[k] = float(np.median([r[k] for r in runs]))
    out["runs"] = len(runs)
    return out


def compare(name: str, closed: dict, base: dict, poses: list, base_poses: list) -> dict:
    """A simulator baseline's figures against the closed-loop runs': real-time factors,
    speed-ups, the largest differences of the figures and of the final poses."""
    return {
        "name": name,
        "backend_realtime_factor": base["backend_realtime_factor"],
        "backend_realtime_factor_cpu": base["backend_realtime_factor_cpu"],
        "loop_realtime_factor_cpu": base["loop_realtime_factor_cpu"],
        "speedup_cpu": closed["backend_realtime_factor_cpu"] / base["backend_realtime_factor_cpu"],
        "speedup_wall": closed["backend_realtime_factor"] / base["backend_realtime_factor"],
        "loop_speedup_cpu": closed["loop_realtime_factor_cpu"] / base["loop_realtime_factor_cpu"],
        "max_figure_difference": max(abs(closed[k] - base[k]) for k in KEYS),
        "max_final_pose_difference": float(np.max(np.abs(np.array(poses) -
                                                         np.array(base_poses)))),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", choices=["sphere", "ellipsoid", "superquadric", "fitted"],
                    default="sphere")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--no-error", action="store_true", help="no model error (nominal run)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from baselines.sim_python import PythonStepSimulator
    from baselines.sim_wrapper_v1 import WrapperV1Simulator
    from dexroll.hardware.sim.config import SimConfig

    body, plan, source = make_plan(args.object)
    cfg = SimConfig() if args.no_error else SimConfig().replace(**MODEL_ERROR)
    seeds = list(range(args.seeds))
    # warm-up: the compiled step compiles (or loads numba's cache) on its first run
    run_mode(body, plan, cfg, seeds[:1], open_loop=False)
    poses, base_poses = [], []
    closed = run_mode(body, plan, cfg, seeds, open_loop=False, poses=poses)
    opened = run_mode(body, plan, cfg, seeds, open_loop=True)
    base = run_mode(body, plan, cfg, seeds, open_loop=False, simulator=PythonStepSimulator,
                    poses=base_poses)
    prev_poses: list = []
    prev = run_mode(body, plan, cfg, seeds, open_loop=False, simulator=WrapperV1Simulator,
                    poses=prev_poses)
    rtf = closed["backend_realtime_factor"]
    baseline = compare("Python stepping path (baselines/sim_python.py), closed loop",
                       closed, base, poses, base_poses)
    previous = compare("compiled step, former wrapper (baselines/sim_wrapper_v1.py), "
                       "closed loop", closed, prev, poses, prev_poses)
    result = {"closed_loop": closed, "open_loop": opened, "realtime_factor": rtf,
              "realtime_factor_cpu": closed["backend_realtime_factor_cpu"],
              "simulator_baseline": baseline, "simulator_previous": previous,
              "object": args.object, "plan": source, "plan_duration_s": float(plan.t[-1]),
              "model_error": None if args.no_error else MODEL_ERROR}
    if args.json:
        print(json.dumps(result))
        return 0
    err = "nominal (no model error)" if args.no_error else \
        "object 5 % larger than the model, force/torque sensor bias"
    print(f"execute benchmark: {args.object}, {source} ({plan.t[-1]:.2f} s), {err}, "
          f"{len(seeds)} seeds")
    print(f"{'figure':<28}{'closed loop':>14}{'open loop':>14}{'open/closed':>14}")
    for k in KEYS + ("rotation_error_deg_max", "position_error_mm_max"):
        c, o = closed[k], opened[k]
        ratio = o / c if c > 0 else float("inf")
        print(f"{k:<28}{c:>14.4f}{o:>14.4f}{ratio:>14.2f}")
    print(f"simulator real-time factor {rtf:.1f}x wall clock, "
          f"{closed['backend_realtime_factor_cpu']:.1f}x CPU time; whole control loop "
          f"{closed['loop_realtime_factor']:.1f}x wall, "
          f"{closed['loop_realtime_factor_cpu']:.1f}x CPU")
    print(f"baseline (Python stepping path): simulator {baseline['backend_realtime_factor']:.1f}x "
          f"wall, {baseline['backend_realtime_factor_cpu']:.1f}x CPU; speed-up "
          f"{baseline['speedup_cpu']:.1f}x (CPU); largest difference of the figures "
          f"{baseline['max_figure_difference']:.2g}, of the final poses "
          f"{baseline['max_final_pose_difference']:.2g}")
    print(f"baseline (former compiled wrapper): simulator "
          f"{previous['backend_realtime_factor']:.1f}x wall, "
          f"{previous['backend_realtime_factor_cpu']:.1f}x CPU; speed-up "
          f"{previous['speedup_cpu']:.2f}x (CPU), whole loop {previous['loop_speedup_cpu']:.2f}x; "
          f"largest difference of the figures {previous['max_figure_difference']:.2g}, of the "
          f"final poses {previous['max_final_pose_difference']:.2g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
