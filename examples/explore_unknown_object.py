"""Explore an object the hand does not know, then reorient it with the model it learned.

    python examples/explore_unknown_object.py [OUT_DIR]

The simulator holds a superquadric-like rounded box (the truth); the estimator sees only the
joints and the tactile wrench. The script drives the pieces of :mod:`dexroll.explore` one by
one -- what ``dexroll explore`` does in one call -- and prints what each produced:

1. 15 s of exploratory rolling, estimated in rounds (iSAM2; batch LM if a round diverges);
2. the fitted model compared with the truth (reconstruction figures of evaluation.md);
3. a 45 degree turn about the vertical relative to the pose after exploring, planned on
   the fitted model and executed with tactile feedback; the result measured on the truth.
"""

import sys
from pathlib import Path

import numpy as np

from dexroll.estimation.run import truth_figures
from dexroll.explore import ExploreConfig, explore
from dexroll.explore.planning import plan_on_model
from dexroll.geometry import Superquadric
from dexroll.geometry.rotations import exp_so3, quat_to_matrix
from dexroll.hardware.control import ControlConfig
from dexroll.hardware.execution import run_plan
from dexroll.hardware.sim.simulator import Simulator
from dexroll.metrics import position_error_mm, rotation_error_deg
from dexroll.planning.goals import Goal, PlanOptions


def main(out_dir: str = "explore_example") -> None:
    truth = Superquadric([0.028, 0.024, 0.02], [0.8, 0.8])
    sim = Simulator(truth)
    hand = sim.hand
    with sim:
        ex = explore(sim, ExploreConfig(seconds=15.0, estimate_every=5.0), progress=False)
        est = ex.estimate
        rec = truth_figures(est, ex.stream, ex.truth)
        print(f"fitted model vs truth: chamfer {rec['chamfer_explored_mm']:.3f} mm over the "
              f"explored region, rotation RMS {rec['pose_rotation_rms_deg']:.2f} deg")

        # the goal is relative to where exploration left the object (estimated pose)
        R_end = est.R[-1]
        lim = hand.limits
        options = PlanOptions(finger_half_size=tuple(hand.finger_half_size),
                              q2_limits=tuple(lim[1]), q3_limits=tuple(lim[2]),
                              R_start=R_end, start_xy=tuple(ex.end_xy))
        goal = Goal.from_rotvec_deg((0.0, 0.0, 45.0), (0.0, 0.0), R_end)
        plan, info = plan_on_model(est.model, goal, options)
        print(f"plan on the fitted model: {len(plan)} rows in {info.plan_ms:.0f} ms "
              f"(warm start: {info.warm_start})")

        R_true_end = quat_to_matrix(sim.ground_truth().quat_wxyz)
        ctl = ControlConfig(pad_stiffness=sim.cfg.contact.stiffness)
        result = run_plan(sim, plan, est.model, ctl)
        R_final = quat_to_matrix(sim.ground_truth().quat_wxyz)
        R_goal = exp_so3(np.radians([0.0, 0.0, 45.0])) @ R_true_end
        rot = rotation_error_deg(R_final, R_goal)
        pos = position_error_mm(result.true_xy[-1], goal.contact_xy)
        print(f"on the true object: rotation error {rot:.2f} deg, contact error {pos:.3f} mm")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan.write_csv(out / "plan.csv")
    print(f"plan written to {out / 'plan.csv'}")


if __name__ == "__main__":
    main(*sys.argv[1:2])
