"""The simulated hand: a :class:`~dexroll.hardware.backend.Backend` with ground truth.

Fixed-step integration at ``physics_rate`` (default 1 kHz):

1. grip-force loop on q1 (admittance: the q1 position target moves with the force error,
   measured by the tactile sensor), PID position loops on all three joints (volts out),
   DC motor models with current/voltage limits and friction (:mod:`dexroll.hardware.sim.motors`);
2. the object rolls by the upper plate's displacement (:mod:`dexroll.hardware.sim.contact`,
   the math of :mod:`dexroll.kinematics.rollout`) while the friction cone holds, and slides
   otherwise; SO(3) exponential updates;
3. the compliant contact: normal force ``stiffness * (width - q1) + damping * rate``;
4. sensors at their own rates: potentiometers (``joint_rate``), 6-axis wrench
   (``wrench_sensor.rate``); ground truth at ``pose_rate`` when recording.

Everything is seeded by ``SimConfig.seed``: a run is reproducible bit for bit.

Two implementations of the step: the compiled one (:mod:`dexroll.hardware.sim.kernel`, used
for ellipsoids, spheres, superquadrics and fitted models) and the Python one
(:meth:`Simulator._physics_step`, for any other body, e.g. one known only by its support
map). They do the same arithmetic in the same order and draw the same noise (a superquadric's
or a fitted model's support points agree to round-off: Newton's method in both);
``tests/hardware/test_sim_kernel.py`` checks one against the other. With the compiled step
the simulator's state lives in the kernel's arrays: its vector attributes (joints, targets,
pose, contacts, force, latest readings) are views of them, its scalars are copied back after
every :meth:`Simulator.step`, and :meth:`Simulator.read` and :meth:`Simulator.ground_truth`
build their results from the arrays without the constructors' checks (a control tick's
wrapper cost was several times the kernel's).
"""

from __future__ import annotations

import math
import time

import numpy as np

from dexroll.errors import DexrollError, UsageError
from dexroll.geometry import Ellipsoid, Superquadric
from dexroll.geometry.body import ScaledBody
from dexroll.geometry.fitted_model import GaugeModel, monomial_exponents
from dexroll.geometry.rotations import matrix_to_quat, matrix_to_quat_1
from dexroll.hardware.backend import BackendBase, JointCommand, ObjectPose, Sample
from dexroll.hardware.sim import kernel as K
from dexroll.hardware.sim.config import SimConfig
from dexroll.hardware.sim.contact import slip_rotvec, upper_force, weighted_forces
from dexroll.hardware.sim.motors import MotorParams, PIDBank, motor_step
from dexroll.hardware.sim.sensors import Potentiometers, WrenchSensor
from dexroll.kinematics.hand import Hand
from dexroll.kinematics.plates import (
    SupportMap,
    contact_points,
    rest_on_lower,
    roll_step,
    rolling_rotvec,
)

#: The axis of the upper plate's contact force (B's x, y, z) that loads each joint: q1 (the
#: plates' separation) is pushed by the normal force f_z, q2 and q3 by f_x and f_y.
LOAD_AXIS = (2, 0, 1)

class SimTrace:
    """Per-physics-step truth, kept when ``Simulator(trace=True)``: lists of arrays."""

    def __init__(self):
        self.t: list[float] = []
        self.q: list[np.ndarray] = []
        self.R: list[np.ndarray] = []
        self.p: list[np.ndarray] = []
        self.lower: list[np.ndarray] = []
        self.upper: list[np.ndarray] = []
        self.slipping: list[bool] = []

    def arrays(self) -> dict:
        """The trace as arrays: t (m,), q (m, 3), R (m, 3, 3), p, lower, upper (m, 3), slipping."""
        return {k: np.asarray(getattr(self, k)) for k in
                ("t", "q", "R", "p", "lower", "upper", "slipping")}


class Simulator(BackendBase):
    """The two-finger hand with a convex object between the fingers.

    Parameters
    ----------
    body : ConvexBody
        The object model (anything with ``support_point``); the simulated object is this
        model scaled by ``config.object_scale``.
    config : SimConfig, optional
    R0 : (3, 3) float, optional
        Initial orientation (identity: conventions.md's default start).
    contact_xy : (2,) float
        Initial lower contact point on the lower finger.
    writer : RecordingWriter, optional
        Receives ``/hand/joint_states``, ``/tactile/wrench`` and ``/object/pose`` as they are
        measured (the controller adds commands and contacts).
    trace : bool
        Keep the per-step truth (:class:`SimTrace`) for tests.
    realtime : bool
        Pace :meth:`step` to the wall clock (like a hardware driver) instead of running as
        fast as possible.
    compiled : bool, optional
        Use the compiled step (default: for ellipsoids, spheres, superquadrics and fitted
        models; ``False``: the Python step for any body).
    """

    def __init__(self, body, config: SimConfig | None = None, R0=None, contact_xy=(0.0, 0.0),
                 writer=None, trace: bool = False, realtime: bool = False,
                 compiled: bool | None = None):
        self.cfg = cfg = (config or SimConfig()).validate()
        self.model = body
        self.body = body = body.scaled(cfg.object_scale)
        self.hand: Hand = cfg.hand
        rng = np.random.default_rng(cfg.seed)
        self._pots = Potentiometers(cfg.potentiometer, rng, cfg.noise)
        self._ft = WrenchSensor(cfg.wrench_sensor, rng, cfg.noise)
        self._motor = MotorParams.from_config(cfg.motor)
        self._pid = PIDBank(cfg.servo, cfg.motor.voltage_limit, 3)
        lim = self.hand.limits
        self._lo, self._hi = lim[:, 0].tolist(), lim[:, 1].tolist()
        self._h = 1.0 / cfg.physics_rate
        self._ft_every = round(cfg.physics_rate / cfg.wrench_sensor.rate)
        self._q_every = round(cfg.physics_rate / cfg.joint_rate)
        self._pose_every = max(1, round(cfg.physics_rate / cfg.pose_rate))
        self.writer = writer
        self.trace = SimTrace() if trace else None
        self.realtime = realtime
        w = cfg.object_mass * np.asarray(cfg.gravity, float)
        self._weight = tuple(w.tolist()) if cfg.object_mass > 0 else None
        self.spin_torque = 0.0
        self._wall0: float | None = None

        self._support = SupportMap(body)
        R = np.eye(3) if R0 is None else np.asarray(R0, float)
        self._R = R.tolist()
        self._p = rest_on_lower(self._support, self._R, contact_xy)
        c_u, c_l = contact_points(self._support, self._R, self._p)
        width = c_u[2] - c_l[2]
        self.grip = float(cfg.grip_force)
        q1 = width - self.grip / cfg.contact.stiffness
        if not (self._lo[0] <= q1 <= self._hi[0]):
            raise UsageError(f"object width {width * 1e3:.1f} mm is outside the q1 range")
        self._q = [q1, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self.target = [q1, 0.0, 0.0]
        self._pen_prev = width - q1
        self.steps = 0
        self.slipping = False
        self.slip_count = 0
        self.cone_ratio = 0.0
        self._closed = False
        self._contact(c_u, c_l)
        if cfg.servo.ki > 0:  # drive pre-loaded: holds the initial grip without a transient
            self._pid.integral[0] = -self._motor.holding_voltage(self.grip) / cfg.servo.ki
        self._sample_wrench()
        self._sample_joints()
        self._record_pose()
        can = _compiled_body(body) is not None
        if compiled and not can:
            raise UsageError(f"the compiled simulator step needs an ellipsoid, a sphere, a "
                             f"superquadric or a fitted model, not a {type(body).__name__}")
        self._compiled = CompiledStep(self) if compiled or (compiled is None and can) else None

    # ------------------------------------------------------------------ truth
    @property
    def R(self) -> np.ndarray:
        """True orientation R_BO, (3, 3)."""
        return np.array(self._R)

    @property
    def p(self) -> np.ndarray:
        """True position of O's origin in B, (3,)."""
        return np.array(self._p)

    @property
    def q(self) -> np.ndarray:
        """True joint positions, (3,)."""
        return np.array(self._q)

    def true_contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """True (upper, lower) contact points of the object, in B."""
        return np.array(self.c_u), np.array(self.c_l)

    # ------------------------------------------------------------------ Backend
    @property
    def time(self) -> float:
        return self.steps * self._h

    def read(self) -> Sample:
        if self._compiled is not None:
            return self._compiled.sample()
        w = self._w_meas
        return Sample(t=max(self._t_q, self._t_w), q=np.array(self._q_meas),
                      force=np.array(w[:3]), torque=np.array(w[3:]))

    def command(self, cmd: JointCommand) -> None:
        if self._closed:
            raise RuntimeError("simulator is closed")
        q2, q3, g = float(cmd.q2), float(cmd.q3), float(cmd.grip_force)
        if not (math.isfinite(q2) and math.isfinite(q3) and math.isfinite(g) and g > 0):
            raise UsageError(f"bad joint command {cmd}")
        self.target[1] = min(max(q2, self._lo[1]), self._hi[1])
        self.target[2] = min(max(q3, self._lo[2]), self._hi[2])
        self.grip = g

    def step(self, dt: float) -> Sample:
        n = max(1, round(dt / self._h))
        if self._compiled is not None:
            self._compiled.run(n)
        else:
            for _ in range(n):
                self._physics_step()
        if self.realtime:

            now = time.perf_counter()
            if self._wall0 is None:
                self._wall0 = now - self.time
            lag = self._wall0 + self.time - now
            if lag > 0:
                time.sleep(lag)
        return self.read()

    def ground_truth(self) -> ObjectPose:
        R = self._R.tolist() if self._compiled is not None else self._R
        return ObjectPose.of_arrays(self.time, np.array(self._p),
                                    np.array(matrix_to_quat_1(R)), np.array(self.c_l))

    def close(self) -> None:
        self._closed = True

    # ------------------------------------------------------------------ internals
    def _physics_step(self) -> None:
        cfg, h = self.cfg, self._h
        cc = cfg.contact
        lo, hi = self._lo, self._hi
        # 1. grip force loop -> q1 target; servos; motors
        fz = self._w_meas[2]
        self.target[0] = min(max(self.target[0] + h * cfg.servo.force_gain * (fz - self.grip),
                                 lo[0]), hi[0])
        q_servo = self._pots.read(self._q)
        volts = self._pid(self.target, q_servo, h)
        q_old, f = self._q, self.force
        qn, vn = [0.0] * 3, [0.0] * 3
        for j in range(3):
            qn[j], vn[j], _ = motor_step(self._motor, q_old[j], self._v[j], volts[j],
                                         f[LOAD_AXIS[j]], h, lo[j], hi[j])
        self._q, self._v = qn, vn
        # 2. object motion
        c_u, c_l = self.c_u, self.c_l
        if self.normal > 0.0:
            d = (c_u[0] - c_l[0], c_u[1] - c_l[1], c_u[2] - c_l[2])
            if self.slipping:
                wx, wy = slip_rotvec(d, self.cone_ratio, self.hand.friction, cc.slip_rate, h)
            else:
                wx, wy = rolling_rotvec(qn[1] - q_old[1], qn[2] - q_old[2], d)
            if wx != 0.0 or wy != 0.0:
                self._R, self._p, c_u, c_l = roll_step(self._support, self._R, self._p, c_l,
                                                       wx, wy)
        self.steps += 1
        # 3. contact force
        self._contact(c_u, c_l)
        # 4. sensors
        if self.steps % self._ft_every == 0:
            self._sample_wrench()
        if self.steps % self._q_every == 0:
            self._sample_joints()
        if self.writer is not None and self.steps % self._pose_every == 0:
            self._record_pose()
        if self.trace is not None:
            tr = self.trace
            tr.t.append(self.time)
            tr.q.append(qn)
            tr.R.append(self._R)
            tr.p.append(self._p)
            tr.lower.append(c_l)
            tr.upper.append(c_u)
            tr.slipping.append(self.slipping)

    def _contact(self, c_u, c_l) -> None:
        cc = self.cfg.contact
        self.c_u, self.c_l = c_u, c_l
        pen = (c_u[2] - c_l[2]) - self._q[0]
        rate = (pen - self._pen_prev) / self._h
        self._pen_prev = pen
        N = cc.stiffness * pen + cc.damping * rate if pen > 0 else 0.0
        self.normal = max(0.0, N)
        d = (c_u[0] - c_l[0], c_u[1] - c_l[1], c_u[2] - c_l[2])
        if self._weight is None or self.normal <= 0.0:
            self.force, self.cone_ratio, slipping = upper_force(d, self.normal, self.hand.friction,
                                                                cc.slip)
            self.spin_torque = 0.0
        else:
            p = self._p
            r = (p[0] - c_l[0], p[1] - c_l[1], p[2] - c_l[2])
            f, spin, n_l, t_l = weighted_forces(d, r, self._weight, self.normal)
            mu = self.hand.friction
            ratio_u = math.hypot(f[0], f[1]) / self.normal
            ratio_l = t_l / n_l if n_l > 0 else math.inf
            spin_lim = cc.spin_friction * min(self.normal, max(n_l, 0.0))
            self.cone_ratio = max(ratio_u, ratio_l)
            slipping = cc.slip and (self.cone_ratio > mu or abs(0.5 * spin) > spin_lim)
            if slipping and ratio_u > mu:  # Coulomb: the tangential force saturates
                k = mu * self.normal / math.hypot(f[0], f[1])
                f = (f[0] * k, f[1] * k, f[2])
            self.force = f
            self.spin_torque = 0.5 * spin
        slipping = slipping and self.normal > 0
        if slipping and not self.slipping:
            self.slip_count += 1
        self.slipping = slipping

    def _sample_wrench(self) -> None:
        # The force's line of action is the line through both contacts (force balance of the
        # object); with a compliant pad the object's top point c_u lies slightly inside the
        # pad, on that line. Torque about the sensor origin:
        q, f, c = self._q, self.force, self.c_u
        r = (c[0] - q[1], c[1] - q[2], c[2] - q[0] - self.hand.sensor_offset)
        tau = (r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2],
               r[0] * f[1] - r[1] * f[0] + self.spin_torque)
        self._t_w = self.time
        self._w_meas = self._ft.read((*f, *tau))
        if self.writer is not None:
            w = self._w_meas
            self.writer.write_wrench(self._t_w, w[:3], w[3:])

    def _sample_joints(self) -> None:
        self._t_q = self.time
        self._q_meas = self._pots.read(self._q)
        if self.writer is not None:
            self.writer.write_joint_state(self._t_q, self._q_meas, self._v)

    def _record_pose(self) -> None:
        if self.writer is not None:
            self.writer.write_pose(self.time, self._p, matrix_to_quat(self.R))


def _compiled_body(body):
    """The body as the compiled step handles it (an Ellipsoid, a Superquadric or a GaugeModel),
    or None.

    A scaled superquadric (a model error) is the superquadric with scaled semi-axes: its
    regularization is relative to the semi-axes, so the surface is exactly the scaled one. A
    fitted model scaled by ``s`` is the model with coefficients ``theta / s^2``:
    ``Phi(x / s) = |x|^2 G(x / |x|) / s^2``.
    """
    if isinstance(body, Ellipsoid | Superquadric | GaugeModel):
        return body
    if isinstance(body, ScaledBody) and isinstance(body.base, Superquadric):
        b = body.base
        return Superquadric(b.axes * body.s, b.exponents, b.delta)
    if isinstance(body, ScaledBody) and isinstance(body.base, GaugeModel):
        b = body.base
        return GaugeModel(b.degree, b.coefficients / body.s**2)
    return None


class SimulationError(DexrollError):
    """The simulation cannot go on (a support map that does not converge). Exit status 1."""


class CompiledStep:
    """The compiled physics step of a :class:`Simulator` (:mod:`.kernel`): packs the
    simulator's state and parameters into the kernel's arrays once and rebinds the simulator's
    vector state to views of them, runs the kernel, writes the recorded samples and the trace
    in the Python path's order and copies the scalar state back."""

    def __init__(self, sim: Simulator):
        cfg, m = sim.cfg, sim._motor
        self.sim = sim
        P = np.zeros(K.N_PARAM)
        P[K.P_H] = sim._h
        F = np.zeros(K.N_FLOAT)
        body = _compiled_body(sim.body)
        self.E, self.theta = np.zeros((1, 3), np.int64), np.zeros(1)
        z = np.asarray(sim._R, float)[2]  # the upper contact's normal, in O
        if isinstance(body, Ellipsoid):
            P[K.P_A2:K.P_A2 + 3] = sim._support._a2
        elif isinstance(body, GaugeModel):  # its monomials, and the warm starts at both contacts
            P[K.P_KIND] = 2.0
            self.E = np.ascontiguousarray(monomial_exponents(body.degree), np.int64)
            self.theta = np.ascontiguousarray(body.coefficients, float)
            P[K.P_SCALE] = float(np.max(np.abs(body.support_point(np.eye(3)))))
            for slot, n in ((K.F_XU, z), (K.F_XL, -z)):
                x = body.support_point(n[None])[0]
                F[slot:slot + 3] = x
                F[slot + 3] = float(np.linalg.norm(body.phi_grad(x[None])[0]))
        else:  # superquadric: its phi's constants, and the warm start at the upper contact
            P[K.P_KIND] = 1.0
            P[K.P_AX:K.P_AX + 3], P[K.P_POW:K.P_POW + 3] = body.axes, body.powers
            P[K.P_D2] = body.delta ** 2
            P[K.P_DP:K.P_DP + 3] = body.delta ** body.powers
            P[K.P_NORM:K.P_NORM + 3] = body._norm
            P[K.P_SCALE] = float(np.max(body.axes))
            x = body.support_point(z[None])[0]
            F[K.F_XU:K.F_XU + 3] = x
            F[K.F_LU] = float(np.linalg.norm(body.phi_grad(x[None])[0]))
        P[K.P_MASS], P[K.P_FPA], P[K.P_DAMP] = m.mass, m.force_per_amp, m.damping
        mc = cfg.motor
        P[K.P_VISC], P[K.P_VLIM], P[K.P_RES] = mc.viscous_friction, mc.voltage_limit, mc.resistance
        P[K.P_ILIM], P[K.P_COULOMB] = mc.current_limit, mc.coulomb_friction
        P[K.P_STICTION] = mc.stiction_velocity
        pid = sim._pid
        P[K.P_KP], P[K.P_KI], P[K.P_KD], P[K.P_ILIM_PID] = pid.kp, pid.ki, pid.kd, pid.lim
        P[K.P_FGAIN] = cfg.servo.force_gain
        P[K.P_LO:K.P_LO + 3], P[K.P_HI:K.P_HI + 3] = sim._lo, sim._hi
        cc = cfg.contact
        P[K.P_STIFF], P[K.P_CDAMP], P[K.P_MU] = cc.stiffness, cc.damping, cfg.hand.friction
        P[K.P_SLIP], P[K.P_SLIP_RATE], P[K.P_SPIN_MU] = cc.slip, cc.slip_rate, cc.spin_friction
        if sim._weight is not None:
            P[K.P_HAS_W] = 1.0
            P[K.P_W:K.P_W + 3] = sim._weight
        pots, ft = sim._pots, sim._ft
        P[K.P_POT_GAIN], P[K.P_POT_SIG], P[K.P_POT_LSB] = pots.gain, pots.sigma, pots.lsb
        P[K.P_POT_OFF:K.P_POT_OFF + 3] = pots.offset
        P[K.P_FT_BIAS:K.P_FT_BIAS + 6] = ft.bias
        P[K.P_FT_SIG:K.P_FT_SIG + 6] = ft.sigma
        P[K.P_FT_LIM:K.P_FT_LIM + 6] = ft.limit
        P[K.P_SENSOR_OFF] = cfg.hand.sensor_offset
        self.P = P
        self.Q = np.array([sim._ft_every, sim._q_every, sim._pose_every,
                           sim.writer is not None, sim.trace is not None], np.int64)
        F[K.F_Q:K.F_Q + 3], F[K.F_V:K.F_V + 3] = sim._q, sim._v
        F[K.F_TARGET:K.F_TARGET + 3] = sim.target
        F[K.F_R:K.F_R + 9] = np.asarray(sim._R, float).ravel()
        F[K.F_P:K.F_P + 3], F[K.F_CU:K.F_CU + 3], F[K.F_CL:K.F_CL + 3] = sim._p, sim.c_u, sim.c_l
        F[K.F_PEN_PREV], F[K.F_NORMAL] = sim._pen_prev, sim.normal
        F[K.F_FORCE:K.F_FORCE + 3] = sim.force
        F[K.F_CONE], F[K.F_SPIN], F[K.F_GRIP] = sim.cone_ratio, sim.spin_torque, sim.grip
        F[K.F_WMEAS:K.F_WMEAS + 6], F[K.F_QMEAS:K.F_QMEAS + 3] = sim._w_meas, sim._q_meas
        F[K.F_TW], F[K.F_TQ] = sim._t_w, sim._t_q
        F[K.F_INTEG:K.F_INTEG + 3] = pid.integral
        if pid.prev is not None:
            F[K.F_PREV:K.F_PREV + 3] = pid.prev
        self.F = F
        self.I = np.array([sim.steps, sim.slipping, sim.slip_count, pid.prev is not None,
                           pots._noise.i, ft._noise.i, 0, 0], np.int64)
        self.events = np.zeros((0, K.EVENT_WIDTH))
        self.trace = np.zeros((0, K.TRACE_WIDTH))
        self._record, self._tracing = sim.writer is not None, sim.trace is not None
        self._pots, self._ft = sim._pots._noise, sim._ft._noise
        self._advance = K.advance.realize()  # the dispatcher itself: no lazy wrapper per call
        self._bind()

    def run(self, n: int) -> None:
        """``n`` physics steps."""
        sim, F, I = self.sim, self.F, self.I
        F[K.F_GRIP] = sim.grip  # the targets are the simulator's views of F: already set
        slow = self._record or self._tracing
        if self._record and len(self.events) < 3 * n:
            self.events = np.zeros((3 * n, K.EVENT_WIDTH))
        if self._tracing and len(self.trace) < n:
            self.trace = np.zeros((n, K.TRACE_WIDTH))
        pots, ft = self._pots, self._ft
        k = self._advance(F, I, self.P, self.Q, pots.array, ft.array, self.E, self.theta, n,
                          self.events, self.trace)
        if k < n or slow:  # recording, tracing, a noise block ran out, or a failure
            done = 0
            while True:
                if self._record:
                    self._write(int(I[K.I_EVENTS]))
                if self._tracing:
                    self._trace(k)
                if I[K.I_FAIL]:
                    self._mirror()
                    raise SimulationError(f"t = {sim.time:.3f} s: the support map of the "
                                          f"{type(sim.body).__name__} did not converge")
                done += k
                if done >= n:
                    break
                self.refill()
                k = self._advance(F, I, self.P, self.Q, pots.array, ft.array, self.E,
                                  self.theta, n - done, self.events, self.trace)
        self._mirror()

    def refill(self) -> None:
        """A noise block ran out before the next step: draw the next blocks in the order the
        step's reads would draw them."""
        sim, I, pots, ft = self.sim, self.I, self._pots, self._ft
        nxt = int(I[K.I_STEPS]) + 1
        order = K.refill_order(len(pots.array) - int(I[K.I_POTS]),
                               len(ft.array) - int(I[K.I_FT]), self.P[K.P_POT_SIG],
                               nxt % sim._ft_every == 0, nxt % sim._q_every == 0)
        for name in order:
            if name == "pots":
                pots.draw_ahead(int(I[K.I_POTS]))
                I[K.I_POTS] = 0
            else:
                ft.draw_ahead(int(I[K.I_FT]))
                I[K.I_FT] = 0

    def _bind(self) -> None:
        """The simulator's vector state as views of the kernel's: nothing to copy back."""
        sim, F = self.sim, self.F
        sim._q, sim._v, sim.target = F[K.F_Q:K.F_Q + 3], F[K.F_V:K.F_V + 3], \
            F[K.F_TARGET:K.F_TARGET + 3]
        sim._R = F[K.F_R:K.F_R + 9].reshape(3, 3)
        sim._p, sim.c_u, sim.c_l = F[K.F_P:K.F_P + 3], F[K.F_CU:K.F_CU + 3], \
            F[K.F_CL:K.F_CL + 3]
        sim.force = F[K.F_FORCE:K.F_FORCE + 3]
        sim._w_meas, sim._q_meas = F[K.F_WMEAS:K.F_WMEAS + 6], F[K.F_QMEAS:K.F_QMEAS + 3]

    def _mirror(self) -> None:
        """The simulator's scalar state from the kernel's (the vectors are views of it)."""
        sim = self.sim
        st = self.F[K.F_PEN_PREV:K.F_TQ + 1].tolist()
        sim._pen_prev, sim.normal = st[0], st[1]
        sim.cone_ratio, sim.spin_torque = st[K.F_CONE - K.F_PEN_PREV], \
            st[K.F_SPIN - K.F_PEN_PREV]
        sim._t_w, sim._t_q = st[K.F_TW - K.F_PEN_PREV], st[K.F_TQ - K.F_PEN_PREV]
        steps, slipping, slip_count = self.I[:3].tolist()
        sim.steps, sim.slipping, sim.slip_count = steps, slipping != 0, slip_count

    def sample(self) -> Sample:
        """The simulator's :meth:`~Simulator.read`, built from the kernel's state."""
        sim = self.sim
        w = self.F[K.F_WMEAS:K.F_WMEAS + 9].copy()  # the wrench, then the joints
        return Sample.of_arrays(max(sim._t_q, sim._t_w), w[6:9], w[0:3], w[3:6])

    def _write(self, count: int) -> None:
        w = self.sim.writer
        for row in self.events[:count].tolist():
            kind = row[0]
            if kind == 0.0:
                w.write_wrench(row[1], row[2:5], row[5:8])
            elif kind == 1.0:
                w.write_joint_state(row[1], row[2:5], row[5:8])
            else:
                R = np.array(row[5:14]).reshape(3, 3)
                w.write_pose(row[1], tuple(row[2:5]), matrix_to_quat(R))

    def _trace(self, k: int) -> None:
        tr = self.sim.trace
        for row in self.trace[:k].tolist():
            tr.t.append(row[0])
            tr.q.append(row[1:4])
            tr.R.append([row[4:7], row[7:10], row[10:13]])
            tr.p.append(tuple(row[13:16]))
            tr.lower.append(tuple(row[16:19]))
            tr.upper.append(tuple(row[19:22]))
            tr.slipping.append(bool(row[22]))
