"""``dexroll demo``: the main job on the simulator, end to end.

Stages, each from the package that owns it (a stage whose package is not installed is skipped):

1. controllability of the paper's hand with a 30 mm sphere (``kinematics``);
2. the Fig. 2 manoeuvre planned by the exact sphere planner (``planning.demo``);
3. that plan executed on the simulated hand with tactile feedback (``hardware.demo``);
4. a reorientation of an ellipsoid by the continuation planner (``planning.demo_general``);
5. shape and pose estimation from a recorded exploratory run (``estimation.demo``);
6. the whole loop on an unknown object: explore, estimate, plan on the fitted model, execute
   (``explore.demo``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import time
from pathlib import Path

NAME = "demo"
HELP = "analyse, plan, execute (simulator) and estimate: the whole loop on the paper's hand"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="demo_out", help="output folder (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")


def _stage(module: str):
    try:
        return importlib.import_module(module).run_demo
    except ModuleNotFoundError as exc:
        if exc.name and module.startswith(exc.name):
            return None
        raise


def _analysis(out: Path) -> dict:
    from dexroll.geometry import Sphere
    from dexroll.kinematics.analysis import analyze_hand

    res = analyze_hand(Sphere(0.03), samples=1).to_dict()
    print(f"  contact system growth vector {res['contact_growth_vector']} "
          f"(controllable: {res['controllable']['contact']}); hand system "
          f"{res['hand_growth_vector']} (controllable: {res['controllable']['hand']})")
    (out / "analysis.json").write_text(json.dumps(res, indent=2) + "\n")
    return {k: res[k] for k in ("contact_growth_vector", "hand_growth_vector", "controllable")}


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figures: dict = {}
    stages = [
        ("analysis", "controllability of the hand with a 30 mm sphere", lambda: _analysis(out)),
    ]
    plan_path = out / "plan_fig2.csv"
    for key, title, module, extra in (
        ("plan", "plan the Fig. 2 manoeuvre (30 deg about z, exact sphere planner)",
         "dexroll.planning.demo", ()),
        ("execute", "execute it on the simulated hand (tactile feedback)",
         "dexroll.hardware.demo", (plan_path,)),
        ("plan_ellipsoid", "reorient a 30/25/20 mm ellipsoid (continuation planner)",
         "dexroll.planning.demo_general", ()),
        ("estimate", "estimate shape and pose from an exploratory run",
         "dexroll.estimation.demo", ()),
        ("explore", "unknown object: explore, estimate, plan on the fitted model, execute",
         "dexroll.explore.demo", ()),
    ):
        fn = _stage(module)
        if fn is not None:
            stages.append((key, title, lambda fn=fn, extra=extra: fn(out, *extra)))
    for i, (key, title, fn) in enumerate(stages, 1):
        print(f"[{i}/{len(stages)}] {title}")
        t0 = time.perf_counter()
        figures[key] = fn()
        print(f"      done in {time.perf_counter() - t0:.1f} s")
    (out / "demo.json").write_text(json.dumps(figures, indent=2, default=str) + "\n")
    if args.json:
        print(json.dumps(figures, default=str))
    print(f"outputs in {out}/")
    return 0
