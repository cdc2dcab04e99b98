"""Executing a plan on the rig: connect, tare, move to the start, grasp, track, hold.

The sequence (the hand is open at the start, the object lies on the lower finger):

1. connect (:class:`~.backend.HardwareBackend`: ping, model check, extended position mode,
   F/T streaming);
2. open q1 to the plan's start width plus ``open_margin`` (never closes it) and tare the
   F/T box (software bias) with the hand open and still;
3. move q2, q3 to the plan's start with the hand open;
4. close q1 until the object is touched, then hold the grip force (the grasp);
5. track the plan with :func:`dexroll.hardware.execution.run_plan`, the same PD + feedforward
   controller as on the simulator, after time-scaling the plan (:func:`retime_plan`) so that
   no joint needs more than ``velocity_margin`` of its servo's Velocity Limit;
6. hold: the goals stay where the joints are, torque on.
"""

from __future__ import annotations

import signal
import threading
from dataclasses import dataclass, field

import numpy as np

from dexroll.errors import UsageError
from dexroll.hardware.backend import JointCommand
from dexroll.hardware.control import ControlConfig
from dexroll.hardware.drivers.backend import GRIP_CAP, HardwareBackend
from dexroll.hardware.drivers.rig import Rig
from dexroll.hardware.execution import run_plan, settle_heap
from dexroll.planning.plan import Plan


def joint_speeds(plan: Plan) -> np.ndarray:
    """Largest joint speed of a plan (joined linearly between rows), (3,) m/s."""
    dq = np.abs(np.diff(plan.q, axis=0)) / np.diff(plan.t)[:, None]
    return dq.max(axis=0) if len(dq) else np.zeros(3)


def retime_plan(plan: Plan, v_max, margin: float = 0.8) -> tuple[Plan, float]:
    """Slow a plan down uniformly so no joint exceeds ``margin * v_max``.

    Parameters
    ----------
    plan : Plan
    v_max : (3,) float
        Joint speed limits, m/s.
    margin : float
        Fraction of the limits the plan may use (the rest is the controller's).

    Returns
    -------
    plan : Plan
        Same rows, times multiplied by ``factor`` (the plan itself when ``factor == 1``).
    factor : float
        >= 1.
    """
    need = joint_speeds(plan)[1:] / (margin * np.asarray(v_max, float)[1:])
    factor = float(max(1.0, need.max(initial=0.0)))
    if factor == 1.0:
        return plan, 1.0
    return Plan(plan.t * factor, plan.q, plan.lower_xy, plan.p, plan.quat_wxyz,
                plan.stats.updated(time_scale=factor)), factor


def control_config(rig: Rig, grip_force: float) -> ControlConfig:
    """The tracking controller's settings on this rig (rate, grip bounds, pad stiffness)."""
    cap = GRIP_CAP * rig.safety.grip_force_ceiling
    if not grip_force < cap:
        raise UsageError(f"--grip-force {grip_force:g} N: must be below {cap:g} N "
                         f"({GRIP_CAP:g} of the rig's grip-force ceiling "
                         f"{rig.safety.grip_force_ceiling:g} N)")
    return ControlConfig(grip_force=grip_force, max_grip_force=min(3 * grip_force, cap),
                         rate=rig.control.rate, pad_stiffness=rig.control.pad_stiffness)


def check_plan_fits(rig: Rig, plan: Plan, open_margin: float) -> None:
    """UsageError when the plan (or the opened hand) leaves the rig's joint ranges."""
    lim = rig.hand.limits
    for j, name in enumerate(("q1", "q2", "q3")):
        lo, hi = plan.q[:, j].min(), plan.q[:, j].max()
        if j == 0:
            hi += open_margin
        if lo < lim[j, 0] or hi > lim[j, 1]:
            raise UsageError(f"the plan's {name} spans [{lo * 1e3:.1f}, {hi * 1e3:.1f}] mm, "
                             f"outside the rig's [{lim[j, 0] * 1e3:.1f}, "
                             f"{lim[j, 1] * 1e3:.1f}] mm")


def grasp(backend: HardwareBackend, q_start, grip_force: float,
          open_margin: float = 0.01) -> None:
    """Steps 2-4: open, tare, move q2/q3 to ``q_start[1:]``, close q1 to ``grip_force``.

    Parameters
    ----------
    backend : HardwareBackend
    q_start : (3,) float
        The plan's first joints (q1 = the planned grasp width), m.
    grip_force : float
        N.
    open_margin : float
        The hand opens to ``q_start[0] + open_margin`` (m) before the tare.
    """
    lo, hi = backend.hand.limits[0]
    q1 = float(q_start[0])
    open_q1 = min(hi, max(float(backend.read().q[0]), q1 + open_margin))
    backend.move_to(q1=open_q1)
    backend.tare()
    backend.move_to(q2=float(q_start[1]), q3=float(q_start[2]))
    speed = min(0.01, 0.5 * float(backend.v_max[0]))
    backend.close_grip(grip_force, q1_min=max(lo, 0.5 * q1), speed=speed)
    backend.command(JointCommand(float(q_start[1]), float(q_start[2]), grip_force))


def grasp_unknown(backend: HardwareBackend, grip_force: float) -> None:
    """Grasp an object of unknown size placed on the lower finger, the hand open.

    Tare at the present opening, move q2, q3 to 0, close q1 (from where it is, down to the
    lower limit) until the object is touched and the grip holds.
    """
    lo = float(backend.hand.limits[0, 0])
    settle_heap()
    backend.tare()
    backend.move_to(q2=0.0, q3=0.0)
    speed = min(0.01, 0.5 * float(backend.v_max[0]))
    backend.close_grip(grip_force, q1_min=lo + 1e-3, speed=speed)
    backend.command(JointCommand(0.0, 0.0, grip_force))


@dataclass(frozen=True)
class RigRun:
    """A plan executed on the rig.

    Attributes
    ----------
    result : ExecutionResult
        ``run_plan``'s figures (no ground truth: from the tactile contact).
    time_scale : float
        The plan's time-scaling factor (>= 1).
    loop : dict
        :class:`~.backend.LoopStats` of the run.
    motors : list of dict
    """

    result: object
    time_scale: float
    loop: dict
    motors: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"figures": dict(self.result.figures), "status": self.result.status,
                "message": self.result.message, "time_scale": self.time_scale,
                "loop": self.loop, "motors": self.motors}


def execute_on_rig(backend: HardwareBackend, plan: Plan, body, grip_force: float,
                   writer=None, open_margin: float = 0.01, progress: bool = False) -> RigRun:
    """Grasp, track ``plan`` with the tactile controller, hold.

    Parameters
    ----------
    backend : HardwareBackend
        Connected; its ``writer`` (if any) records the streams.
    plan : Plan
    body : ConvexBody
        The planning model (the controller's kinematics).
    grip_force : float
        N, below ``GRIP_CAP`` of the ceiling.
    writer : RecordingWriter, optional
        Receives the commands and sensed contacts (as on the simulator).

    Returns
    -------
    RigRun

    Raises
    ------
    DeviceFault, RigInterrupted
        The hand was stopped and holds (torque on).
    ExecutionError
        ``run_plan``'s safe reaction ran (the hand holds); ``.result`` is the partial result.
    """
    rig = backend.rig
    check_plan_fits(rig, plan, open_margin)
    ctl = control_config(rig, grip_force)
    timed, factor = retime_plan(plan, backend.v_max, rig.safety.velocity_margin)
    settle_heap()
    grasp(backend, timed.q[0], grip_force, open_margin)
    try:
        result = run_plan(backend, timed, body, ctl, writer=writer, progress=progress)
    finally:
        backend.halt()  # best effort: never hides the error being raised
    return RigRun(result, factor, backend.stats().to_dict(), [m.to_dict() for m in backend.motors])


def install_stop_handlers(stop: threading.Event):
    """SIGINT and SIGTERM set ``stop`` (the driver stops the hand at its next cycle).

    Returns
    -------
    callable
        Restores the previous handlers.
    """
    def handler(signum, frame):
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return restore
