"""The controllers of section 5: tactile tracking of the lower contact, grip force, slip watch.

The paper's tracking controller is a P.D. + feedforward scheme on the coordinates of the
contact point on the lower finger, measured by intrinsic tactile sensing. The physical inputs
are joint velocities, so the law is written at velocity level and integrated into the
position set-points the drives take::

    q23_dot_cmd = q23_dot_plan(t) + J(t) (kp e + kd e_dot),   e = x_ref(t) - x_measured

``J`` maps the lower contact's velocity on the finger to joint velocity at the planned state
(``J = 2 I`` for a sphere, from :mod:`dexroll.kinematics` in general: see
:func:`contact_to_joint_jacobians`). The grip force on q1 is held by the drive's force loop
(``JointCommand.grip_force``); the controller raises the grip when the measured tangential
force grows (a load such as the object's weight), so that it needs at most ``grip_margin``
of the friction coefficient -- squeezing cannot help against a cone ratio that comes from
the grasp geometry (a tilted contact line), which the slip watch catches. Slip is watched on
the wrench: a measured force outside ``slip_margin`` of the friction cone for
``slip_samples`` consecutive samples stops the run
(:class:`SlipError`) with the hand holding still.

Two practical details of a tactile tracker, both on by default (``ControlConfig``):

* *tare*: the measured contact at rest before the start is registered to the plan's start,
  so a constant sensor bias does not become a constant tracking error;
* *scale*: the measured grasp width (q1 plus the pad compression) is compared to the plan's;
  if the object is larger or smaller than the planning model by a factor ``s`` the reference
  path and the feedforward are scaled by ``s`` about the start (exact for a uniformly scaled
  object: the same rolls then produce the planned rotations).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from dexroll.errors import DexrollError
from dexroll.geometry.rotations import exp_so3
from dexroll.hardware.backend import JointCommand, Sample
from dexroll.kinematics.hand import contact_points
from dexroll.kinematics.tactile import contact_from_wrench_1


class SlipError(DexrollError):
    """The object slipped (or was about to): the run was stopped, the hand holds. Exit 1."""

    exit_code = 1

    def __init__(self, message: str, t: float = float("nan"), ratio: float = float("nan")):
        super().__init__(message)
        self.t = t
        self.ratio = ratio


class LostContactError(DexrollError):
    """The grip force vanished: the object is no longer held. Exit 1."""

    exit_code = 1


@dataclass
class ControlConfig:
    """Gains and safety limits of the controllers.

    Attributes
    ----------
    kp : float
        Proportional gain on the lower-contact error, 1/s.
    kd : float
        Derivative gain (dimensionless: joint m per contact m).
    filter_hz : float
        Cut-off of the first-order filter on the measured contact, Hz.
    grip_force : float
        Nominal grip force, N.
    max_grip_force : float
        Upper bound of the adaptive grip, N (= grip_force switches the adaptation off).
    grip_margin : float
        The grip is raised so that the measured tangential force needs at most this
        fraction of the friction coefficient: ``N >= |f_t| / (grip_margin * mu)``.
    slip_margin : float
        Fraction of the friction coefficient at which the force counts as leaving the cone.
    slip_samples : int
        Consecutive samples outside the cone that trigger the slip reaction (the adaptive
        grip gets this long to bring the force back into the cone).
    min_force : float
        Below this normal force (N) the object counts as lost.
    tare : bool
        Register the measured start contact to the plan's start.
    scale : bool
        Scale the reference by the measured/planned grasp width.
    pad_stiffness : float
        Pad stiffness assumed when estimating the grasp width from q1, N/m.
    settle_time : float
        Holding time before the plan starts (for tare) and after it ends, s.
    rate : float
        Control rate, Hz (the joint sample rate).
    lead_time : float
        The joint feedforward is taken this far ahead in the plan (compensates the drives'
        position-loop lag), s.
    """

    kp: float = 25.0
    kd: float = 0.0
    filter_hz: float = 30.0
    grip_force: float = 5.0
    max_grip_force: float = 15.0
    grip_margin: float = 0.5
    slip_margin: float = 0.9
    slip_samples: int = 25
    min_force: float = 0.5
    tare: bool = True
    scale: bool = True
    pad_stiffness: float = 5.0e3
    settle_time: float = 0.3
    rate: float = 500.0
    lead_time: float = 0.006


def contact_to_joint_jacobians(body, R: np.ndarray, p: np.ndarray, eps: float = 1e-6):
    """Joint velocity per lower-contact velocity, ``J (n, 2, 2)``, at poses (R, p).

    With ``Omega = (Ox, Oy, 0)`` the object's angular velocity (rolling on both fingers), the
    lower contact moves on the finger with ``x_dot = A Omega`` and the joints with
    ``q23_dot = B Omega``, ``B = [[0, w], [-w, 0]]`` (w the grasp width, kinematics.hand);
    ``A`` is obtained by central differences of the body's support map, so
    ``J = B A^-1``. For a sphere ``J = 2 I``.

    Parameters
    ----------
    body : ConvexBody
    R : (n, 3, 3) float
    p : (n, 3) float

    Returns
    -------
    (n, 2, 2) float
    """

    R = np.asarray(R, float).reshape(-1, 3, 3)
    p = np.asarray(p, float).reshape(-1, 3)
    lo, up = contact_points(body, R, p)
    width = up[:, 2] - lo[:, 2]
    A = np.empty((len(R), 2, 2))
    for k, axis in enumerate(np.eye(3)[:2]):
        cols = []
        for sgn in (1.0, -1.0):
            E = exp_so3(sgn * eps * axis)
            R2 = E @ R
            p2 = lo + np.einsum("ij,nj->ni", E, p - lo)  # roll about the lower contact
            lo2, _ = contact_points(body, R2, p2)
            cols.append(lo2[:, :2])
        A[:, :, k] = (cols[0] - cols[1]) / (2 * eps)
    B = np.zeros((len(R), 2, 2))
    B[:, 0, 1] = width
    B[:, 1, 0] = -width
    return B @ np.linalg.inv(A)


class PlanReference:
    """A plan sampled at any time: joints, lower contact, J, joined linearly like the hand.

    Parameters
    ----------
    plan : dexroll.planning.plan.Plan
    body : ConvexBody
        The planning model (for J).
    """

    def __init__(self, plan, body):
        self.plan = plan
        self.t = np.asarray(plan.t, float) - float(plan.t[0])  # plan time starts at 0
        self.q = np.asarray(plan.q, float)
        self.xy = np.asarray(plan.lower_xy, float)
        self.J = contact_to_joint_jacobians(body, plan.R, plan.p)
        self.duration = float(self.t[-1] - self.t[0])
        vel = np.diff(self.q[:, 1:], axis=0) / np.diff(self.t)[:, None]
        self._tl = self.t.tolist()
        self._ql = [tuple(r) for r in self.q[:, 1:].tolist()]
        self._xyl = [tuple(r) for r in self.xy.tolist()]
        self._vl = [tuple(r) for r in vel.tolist()]
        self._Jl = [tuple(map(tuple, m)) for m in self.J.tolist()]
        self._i = 0

    def at(self, t: float):
        """Plan at time t (clamped), joined linearly between rows like the hand does.

        Returns
        -------
        q23 : (2,) float, q23_dot : (2,) float, xy : (2,) float, J : (2, 2) float
        """
        q, v, xy, J = self.at_floats(t)
        return np.array(q), np.array(v), np.array(xy), np.array(J)

    def at_floats(self, t: float):
        """:meth:`at` as float tuples (the control loop's fast path)."""
        tt = self._tl
        if t <= tt[0]:
            return self._ql[0], (0.0, 0.0), self._xyl[0], self._Jl[0]
        if t >= tt[-1]:
            return self._ql[-1], (0.0, 0.0), self._xyl[-1], self._Jl[-1]
        i = self._i
        if not (tt[i] <= t < tt[i + 1]):  # usually the same or the next segment
            # bisect on the list: searchsorted's result at a tenth of its cost (the loop asks
            # at t and at t + lead_time, often in two segments)
            i = bisect.bisect_right(tt, t) - 1
            self._i = i
        a = (t - tt[i]) / (tt[i + 1] - tt[i])
        q0, q1 = self._ql[i], self._ql[i + 1]
        x0, x1 = self._xyl[i], self._xyl[i + 1]
        q = (q0[0] + a * (q1[0] - q0[0]), q0[1] + a * (q1[1] - q0[1]))
        xy = (x0[0] + a * (x1[0] - x0[0]), x0[1] + a * (x1[1] - x0[1]))
        return q, self._vl[i], xy, self._Jl[i if a < 0.5 else i + 1]


class SlipMonitor:
    """Counts consecutive wrench samples outside ``margin * mu`` of the friction cone."""

    def __init__(self, mu: float, margin: float, samples: int):
        self.limit = margin * mu
        self.mu = mu
        self.samples = samples
        self.count = 0
        self.max_ratio = 0.0

    def update(self, t: float, ratio: float) -> None:
        """Feed one cone ratio ``|f_xy| / f_z``; raise SlipError when the limit is exceeded."""
        self.max_ratio = max(self.max_ratio, ratio)
        self.count = self.count + 1 if ratio > self.limit else 0
        if self.count >= self.samples:
            raise SlipError(
                f"slip detected at t={t:.3f} s: tangential/normal force ratio {ratio:.3f} "
                f"exceeds {self.limit:.3f} (friction {self.mu:g}); run stopped, hand holding",
                t, ratio,
            )


class TrackingController:
    """PD + feedforward tracking of the plan's lower contact with tactile feedback.

    Parameters
    ----------
    reference : PlanReference
    hand : Hand
    config : ControlConfig
    open_loop : bool
        True: replay the plan's joints (no tactile feedback, no scaling); slip watch stays on.
    """

    def __init__(self, reference: PlanReference, hand, config: ControlConfig | None = None,
                 open_loop: bool = False):
        self.ref = reference
        self.hand = hand
        self.cfg = config or ControlConfig()
        self.open_loop = open_loop
        self.slip = SlipMonitor(hand.friction, self.cfg.slip_margin, self.cfg.slip_samples)
        self._u = (0.0, 0.0)
        self._xf: tuple[float, float] | None = None
        self._rf: tuple[float, float] | None = None
        self._ft: float | None = None
        self.grip = self.cfg.grip_force
        self.offset = (0.0, 0.0)
        self.s = 1.0
        self._tare: list[tuple[float, float]] = []
        self._width: list[float] = []
        nan = float("nan")
        self._meas = (nan, nan)
        self._upper = (nan, nan, nan)
        self.ref_xy = self._meas
        self._q0 = tuple(float(v) for v in reference.q[0, 1:])
        self._x0 = tuple(float(v) for v in reference.xy[0])
        self.last_cmd = JointCommand(float(reference.q[0, 1]), float(reference.q[0, 2]),
                                     self.cfg.grip_force)

    def sense(self, sample: Sample, dt: float) -> np.ndarray:
        """Tactile contacts of a sample, slip watch, filtering; returns the filtered lower xy.

        Raises
        ------
        LostContactError, SlipError
        """
        return np.array(self.sense_floats(sample, dt))

    def sense_floats(self, sample: Sample, dt: float) -> tuple[float, float]:
        """:meth:`sense` returning a float pair (the control loop's fast path)."""
        upper, lower, fz, ratio = contact_from_wrench_1(sample.q, sample.force, sample.torque,
                                                        self.hand.sensor_offset)
        if not fz > self.cfg.min_force:
            raise LostContactError(
                f"lost contact at t={sample.t:.3f} s: grip force {fz:.2f} N below "
                f"{self.cfg.min_force:g} N; run stopped")
        self.slip.update(sample.t, ratio)
        self._upper = upper
        a = self._alpha(dt)
        if self._xf is None:
            self._xf = (lower[0], lower[1])
        else:
            xf = self._xf
            self._xf = (xf[0] + a * (lower[0] - xf[0]), xf[1] + a * (lower[1] - xf[1]))
        # adaptive grip: squeeze harder when the tangential load grows (weight, drag)
        ft = ratio * fz
        self._ft = ft if self._ft is None else self._ft + a * (ft - self._ft)
        c = self.cfg
        self.grip = min(c.max_grip_force,
                        max(c.grip_force, self._ft / (c.grip_margin * self.hand.friction)))
        self._meas = (self._xf[0] - self.offset[0], self._xf[1] - self.offset[1])
        return self._meas

    def _alpha(self, dt: float) -> float:
        return dt / (dt + 1.0 / (2 * math.pi * self.cfg.filter_hz))

    @property
    def measured_xy(self) -> np.ndarray:
        """Filtered, tared lower contact (2,), m (NaN before the first sample)."""
        return np.array(self._meas)

    @property
    def measured_upper(self) -> np.ndarray:
        """Last sensed upper contact point (3,), m."""
        return np.array(self._upper)

    @property
    def xf(self):
        return None if self._xf is None else np.array(self._xf)

    def settle(self, sample: Sample, dt: float) -> JointCommand:
        """Before the plan starts: hold the start and accumulate the tare."""
        self.sense_floats(sample, dt)
        self._tare.append(self._xf)
        self._width.append(float(sample.q[0] + sample.force[2] / self.cfg.pad_stiffness))
        self.last_cmd = JointCommand(self.last_cmd.q2, self.last_cmd.q3, self.grip)
        return self.last_cmd

    def start(self) -> None:
        """End of the settle phase: fix tare offset and width scale."""
        if self._tare and self.cfg.tare and not self.open_loop:
            n = max(1, len(self._tare) // 2)
            off = np.mean(self._tare[-n:], axis=0) - self.ref.xy[0]
            self.offset = (float(off[0]), float(off[1]))
        if self._width and self.cfg.scale and not self.open_loop:
            n = max(1, len(self._width) // 2)
            self.s = float(np.mean(self._width[-n:]) / self.ref.q[0, 0])
        self._xf = None

    def __call__(self, t: float, sample: Sample, dt: float) -> JointCommand:
        """The command at plan time t for the latest sample."""
        xm, ym = self.sense_floats(sample, dt)
        g = self.grip
        if self.open_loop:
            q_ff, _, xy, J = self.ref.at_floats(t)
            self.ref_xy = xy
            cmd = JointCommand(q_ff[0], q_ff[1], g)
        else:
            _, _, xy, J = self.ref.at_floats(t)
            q_ff = self.ref.at_floats(t + self.cfg.lead_time)[0]
            s = self.s
            q0, x0 = self._q0, self._x0
            rx, ry = x0[0] + s * (xy[0] - x0[0]), x0[1] + s * (xy[1] - x0[1])
            self.ref_xy = (rx, ry)
            # the reference passes through the measurement's filter: equal lags cancel
            if self._rf is None:
                self._rf = (rx, ry)
            else:
                a = self._alpha(dt)
                rf = self._rf
                self._rf = (rf[0] + a * (rx - rf[0]), rf[1] + a * (ry - rf[1]))
            ex, ey = self._rf[0] - xm, self._rf[1] - ym
            jx = J[0][0] * ex + J[0][1] * ey
            jy = J[1][0] * ex + J[1][1] * ey
            k = dt * self.cfg.kp
            self._u = (self._u[0] + k * jx, self._u[1] + k * jy)
            kd = self.cfg.kd
            cmd = JointCommand(q0[0] + s * (q_ff[0] - q0[0]) + self._u[0] + kd * jx,
                               q0[1] + s * (q_ff[1] - q0[1]) + self._u[1] + kd * jy, g)
        self.last_cmd = cmd
        return cmd

    def hold(self, sample: Sample) -> JointCommand:
        """Stop: hold the measured joint positions with the grip force (the safe reaction)."""
        self.last_cmd = JointCommand(float(sample.q[1]), float(sample.q[2]), self.grip)
        return self.last_cmd
