"""Roll an ellipsoid between the fingers and compare Montana's equations with the rollout.

    python examples/roll_ellipsoid.py

Drives the upper finger along a circle, integrates the chart-free rigid-body model and the
contact equations (with chart changes), and prints how far apart they end up.
"""

import numpy as np

from dexroll.geometry import Ellipsoid
from dexroll.geometry.rotations import rotation_angle
from dexroll.kinematics.contact_ode import integrate_contact
from dexroll.kinematics.hand import contact_from_pose, omega_from_joint_rates, pose_from_contact
from dexroll.kinematics.rollout import rollout_joints


def main() -> None:
    body = Ellipsoid([0.03, 0.025, 0.02])
    t = np.linspace(0.0, 2.0, 401)
    q2 = 0.02 * np.sin(np.pi * t)  # the upper finger draws a circle of 20 mm radius
    q3 = 0.02 * (1 - np.cos(np.pi * t))
    ro = rollout_joints(body, t, q2, q3)
    print(f"object turned by {np.degrees(rotation_angle(ro.R[-1])):.1f} deg; "
          f"lower contact ends at ({ro.lower[-1, 0] * 1e3:.2f}, {ro.lower[-1, 1] * 1e3:.2f}) mm")

    # the same motion through the contact equations: Omega from the joint rates, per segment
    def omega(tt):
        i = min(np.searchsorted(t, tt, side="right") - 1, len(t) - 2)
        qd = np.array([(q2[i + 1] - q2[i]), (q3[i + 1] - q3[i])]) / (t[i + 1] - t[i])
        q1 = np.interp(tt, t, ro.q[:, 0])
        return omega_from_joint_rates(q1, qd[None])[0]

    k, s = contact_from_pose(body, ro.R[:1], ro.p[:1])
    ct = integrate_contact(body, t[::40], omega, int(k[0]), s[0])
    R_end, _ = pose_from_contact(body, int(ct.chart[-1]), ct.s[-1:])
    print(f"contact equations vs rollout at the end: "
          f"{np.abs(ct.s[-1, :2] - ro.lower[-1, :2]).max() * 1e3:.2e} mm, "
          f"{np.degrees(rotation_angle(R_end[0] @ ro.R[-1].T)):.2e} deg "
          "(q1 is interpolated between samples, hence not exact)")


if __name__ == "__main__":
    main()
