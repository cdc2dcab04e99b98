"""The hardware backend: the :class:`~dexroll.hardware.backend.Backend` protocol on a real rig.

The driver runs its control loop inside :meth:`HardwareBackend.step`, ``rate`` cycles per
second of wall-clock time (``step(dt)`` runs ``round(dt * rate)`` cycles and returns when
``dt`` has passed). One cycle:

1. stop requested (SIGINT/SIGTERM)? -> hold, :class:`RigInterrupted`;
2. Sync Read of the servos (present position, velocity, current); the alert bit of a status
   packet -> Hardware Error Status read -> fault;
3. the watchdog on the F/T stream: no record for more than ``[ft] timeout`` (50 ms), an
   ``rdt_sequence`` that has not advanced for that long, or a record whose ``status`` word is
   not 0 (the box reports an error or a saturated gauge) is a fault;
4. the goals: q2, q3 follow the commanded set-points; q1 is the grip-force loop (as in the
   simulator: the q1 goal moves by ``force_gain * (fz - grip)`` m/s, ``fz`` the measured
   normal force on the upper finger), or a position target during the grasp sequence. A
   measured grip above ``grip_force_ceiling`` stops q2, q3 and backs q1 off by ``backoff``
   (and on, while it stays above); q1's goal is never closer than the pads' stiffness allows
   before the force would reach ``GRIP_SOFT`` of the ceiling, whenever the next cycle comes,
   and above that q1 opens back towards it while q2, q3 wait.
   Every goal is clipped to ``q_limits`` and moves by at most ``v_max * dt`` per cycle,
   ``v_max`` the servo's Velocity Limit register as a joint speed, so no joint is ever
   commanded past its limits or faster than its servo allows;
5. one Sync Write of the three Goal Positions; the joint state (positions, velocities and
   efforts: the servos' Present Current as joint forces, :func:`~.dynamixel.current_to_effort`)
   and the newest wrench go to the recording, stamped with the system clock (``epoch_ns`` +
   backend time, as ROS stamps).

On any fault the goals are set to the measured positions in that same cycle (motion stops
within one cycle), the torque stays on (the object is not dropped), and the exception, which
names the device, propagates to the caller, who finalizes the recording.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from dexroll.errors import DexrollError, UsageError
from dexroll.hardware.backend import BackendBase, JointCommand, ObjectPose, Sample
from dexroll.hardware.drivers.dynamixel import (
    RPM_PER_UNIT,
    DynamixelBus,
    MotorInfo,
    current_to_effort,
    q_to_ticks,
    ticks_to_q,
    velocity_limit_mps,
)
from dexroll.hardware.drivers.faults import DeviceFault, FTFault, MotorFault, RigInterrupted
from dexroll.hardware.drivers.netft import NetFTStream
from dexroll.hardware.drivers.rig import Rig
from dexroll.kinematics.hand import Hand

#: Grip set-points are capped at this fraction of the rig's grip-force ceiling.
GRIP_CAP = 0.8
#: No q1 goal is sent that the pads' stiffness predicts to press harder than this fraction of
#: the ceiling (from the measured q1 and force); above it q1 opens back to it, q2 and q3 wait.
GRIP_SOFT = 0.9
#: How far (m) outside ``q_limits`` a joint may be found at connect (pad compression, wear).
RANGE_SLACK = 1e-3
#: Seconds the watchdog waits for a queued RDT record before it calls the stream silent.
STALE_GRACE = 0.005
#: The measured normal force (N) at which closing q1 counts as touching the object.
CONTACT_FORCE = 0.3


@dataclass(frozen=True)
class LoopStats:
    """Figures of the real-time loop so far.

    Attributes
    ----------
    cycles : int
    seconds : float
        Wall-clock time of the loop, s (cycle to cycle; time the caller spent between
        ``step`` calls beyond one period is not counted).
    rate_hz : float
        cycles / seconds.
    overruns : int
        Cycles whose work took longer than one period.
    max_cycle_ms, mean_cycle_ms : float
        Work per cycle (Sync Read + goals + Sync Write + recording), ms.
    ceiling_events : int
        Cycles in which the grip-force ceiling was exceeded.
    grip_limited : int
        Cycles in which q1's goal was held back so that the predicted force stays under
        ``GRIP_SOFT`` of the ceiling, or opened (q2, q3 waiting) with the grip above it.
    late_cycles : int
        Cycles the host started more than one period after their schedule (or after the
        ``step`` call that asked for them).
    max_late_ms : float
        The largest such delay, ms.
    retries : int
        Status packets re-requested.
    ft : dict
        The F/T stream's counters (:class:`~dexroll.hardware.drivers.netft.StreamStats`).
    """

    cycles: int
    seconds: float
    rate_hz: float
    overruns: int
    max_cycle_ms: float
    mean_cycle_ms: float
    ceiling_events: int
    retries: int
    ft: dict
    grip_limited: int = 0
    late_cycles: int = 0
    max_late_ms: float = 0.0

    def to_dict(self) -> dict:
        return {"cycles": self.cycles, "seconds": self.seconds, "rate_hz": self.rate_hz,
                "overruns": self.overruns, "max_cycle_ms": self.max_cycle_ms,
                "mean_cycle_ms": self.mean_cycle_ms, "ceiling_events": self.ceiling_events,
                "retries": self.retries, "ft": self.ft, "grip_limited": self.grip_limited,
                "late_cycles": self.late_cycles, "max_late_ms": self.max_late_ms}


class HardwareBackend(BackendBase):
    """The rig: three Dynamixel servos and an ATI Net F/T, driven in real time.

    Parameters
    ----------
    rig : Rig
    stop : threading.Event, optional
        Set (by a signal handler) to stop the hand at the next cycle: :class:`RigInterrupted`.
    ft_wait : float
        Seconds to wait for the first RDT record at connect.

    Attributes
    ----------
    hand : Hand
        The rig's ``[hand]``.
    motors : list of MotorInfo
        What each servo said at connect.
    v_max : (3,) float
        Joint speed limits from the servos' Velocity Limit, m/s.
    epoch_ns : int
        System clock (ns since the Unix epoch) at backend time 0.
    stall_timeout : float
        A control step of :func:`~dexroll.hardware.execution.run_plan` that took longer than
        this (s) is a stall that stops the run: the F/T watchdog's ``[ft] timeout``, at least
        5 control periods.
    writer : RecordingWriter or None
        Receives ``/hand/joint_states`` and ``/tactile/wrench`` each cycle (set it after
        connecting, created with ``epoch_ns=backend.epoch_ns``).
    """

    def __init__(self, rig: Rig, stop: threading.Event | None = None, ft_wait: float = 0.5):
        self.rig = rig
        self.hand: Hand = rig.hand
        self.stop = stop if stop is not None else threading.Event()
        self.rate = float(rig.control.rate)
        self._h = 1.0 / self.rate
        self.stall_timeout = max(rig.ft.timeout, 5.0 * self._h)
        lim = rig.hand.limits
        self._lo, self._hi = lim[:, 0].copy(), lim[:, 1].copy()
        self.writer = None
        self.bus = self.ft = None
        self._goal = None
        self._closed = False
        try:
            self.bus = DynamixelBus(rig.motors)
            self.motors: list[MotorInfo] = self.bus.identify()
            for m in self.motors:
                if m.velocity_limit <= 0:
                    raise MotorFault(self.bus.names[m.id], "Velocity Limit is 0: set it (addr 44)")
            self.v_max = np.array([velocity_limit_mps(m.velocity_limit, j.metres_per_rev)
                                   for m, j in zip(self.motors, rig.motors.joints)])
            state = self.bus.sync_read()
            self._q = ticks_to_q(rig.motors, state.ticks)
            self._check_range(self._q)
            self.bus.configure()
            self.ft = NetFTStream(rig.ft)
            self.ft.start(ft_wait)
        except BaseException:
            self.close()
            raise
        self._t0 = time.perf_counter()
        self.epoch_ns = time.time_ns()
        self._vel_scale = np.array([j.sign * RPM_PER_UNIT / 60.0 * j.metres_per_rev
                                    for j in rig.motors.joints])
        self._v = np.zeros(3)
        self._effort = current_to_effort(rig.motors, state.current)
        self._t_q = 0.0
        w = self.ft.latest()
        self._w = w
        self._f, self._tau, self._t_w = w.force, w.torque, w.t - self._t0
        self._goal = self._q.copy()
        self._target = self._q.copy()  # position targets (q1's only in position mode)
        self.force_mode = False
        self.grip = 1.0
        self._ceiling = False
        self._written_seq = -1
        self._force_seq = -1  # the RDT record the goals last saw
        self._q1_force: float | None = None  # q1 (m) when that record was new
        self._grip_limited = 0
        self._next = None
        self._cycles = self._overruns = self._ceiling_events = 0
        self._busy = self._busy_max = self._loop_s = self._late_max = 0.0
        self._late_cycles = 0
        self._called = -math.inf
        self._last_end: float | None = None

    def _check_range(self, q: np.ndarray) -> None:
        """A joint found outside ``q_limits`` at connect means a wrong ``zero_ticks`` or
        ``sign`` (or a rig left outside its range): refuse to move rather than drive it back
        into range at full speed."""
        for k, j in enumerate(self.rig.motors.joints):
            if not self._lo[k] - RANGE_SLACK <= q[k] <= self._hi[k] + RANGE_SLACK:
                raise MotorFault(self.bus.names[j.id], f"at {q[k] * 1e3:.1f} mm, outside "
                                 f"q_limits [{self._lo[k] * 1e3:.1f}, {self._hi[k] * 1e3:.1f}] "
                                 "mm: check zero_ticks and sign with dexroll hw check")

    # ------------------------------------------------------------------ Backend
    @property
    def time(self) -> float:
        return time.perf_counter() - self._t0

    def read(self) -> Sample:
        return Sample(t=max(self._t_q, self._t_w), q=self._q.copy(), force=self._f.copy(),
                      torque=self._tau.copy())

    def command(self, cmd: JointCommand) -> None:
        """Targets for q2, q3 (clipped to ``q_limits``) and the grip force of the q1 loop
        (capped at ``GRIP_CAP`` of the ceiling); switches q1 to the force loop."""
        q2, q3, g = float(cmd.q2), float(cmd.q3), float(cmd.grip_force)
        if not (math.isfinite(q2) and math.isfinite(q3) and math.isfinite(g) and g > 0):
            raise UsageError(f"bad joint command {cmd}")
        self._target[1] = min(max(q2, self._lo[1]), self._hi[1])
        self._target[2] = min(max(q3, self._lo[2]), self._hi[2])
        self.grip = min(g, GRIP_CAP * self.rig.safety.grip_force_ceiling)
        self.force_mode = True

    def step(self, dt: float) -> Sample:
        self._called = time.perf_counter()
        n = max(1, round(dt * self.rate))
        for _ in range(n):
            self._tick()
        return self.read()

    @property
    def effort(self) -> np.ndarray:
        """Joint efforts (3,) N of the last Sync Read (from the servos' Present Current)."""
        return self._effort.copy()

    def ground_truth(self) -> ObjectPose | None:
        return None  # no motion capture on the rig

    def close(self) -> None:
        """Hold (goals where the joints are), stop the F/T stream, close the port; the servos
        keep their torque and goals. Idempotent."""
        if self._closed:
            return
        if self.bus is not None and getattr(self, "_goal", None) is not None:
            self.halt()
        self._closed = True
        if self.ft is not None:
            self.ft.close()
        if self.bus is not None:
            self.bus.close()

    # ------------------------------------------------------------------ extras
    def set_position(self, q1: float | None = None, q2: float | None = None,
                     q3: float | None = None) -> None:
        """Position targets (m, clipped to the limits); a q1 target leaves the force loop."""
        for k, v in enumerate((q1, q2, q3)):
            if v is not None:
                self._target[k] = min(max(float(v), self._lo[k]), self._hi[k])
        if q1 is not None:
            self.force_mode = False

    def hold(self) -> None:
        """Stop now: every goal and target at the measured position (torque stays on)."""
        if self._closed:
            return
        self._target = self._q.copy()
        self._goal = self._q.copy()
        self.force_mode = False
        self.bus.sync_write_goals(q_to_ticks(self.rig.motors, self._goal))

    def tare(self, settle: float = 0.2) -> None:
        """Software-bias the F/T box (the hand must be open and still)."""
        self.step(settle)
        seq = self.ft.latest().rdt_sequence
        self.ft.bias()
        for _ in range(max(2, round(0.05 * self.rate))):
            self._tick()
        if self.ft.latest().rdt_sequence == seq:  # pragma: no cover - the watchdog trips first
            raise FTFault(self.ft.device, "no data after the bias command")

    def stats(self) -> LoopStats:
        c = max(self._cycles, 1)
        return LoopStats(self._cycles, self._loop_s, self._cycles / max(self._loop_s, 1e-9),
                         self._overruns, 1e3 * self._busy_max, 1e3 * self._busy / c,
                         self._ceiling_events, self.bus.retries_used, self.ft.stats().to_dict(),
                         self._grip_limited, self._late_cycles, 1e3 * self._late_max)

    # ------------------------------------------------------------------ the cycle
    def _tick(self) -> None:
        h = self._h
        now = time.perf_counter()
        # when this cycle was due: its schedule, or the step() call that asked for it if that
        # came later (the caller's own time between steps is not the host's delay)
        due = None if self._next is None else max(self._next, self._called)
        resumed = self._next is None or now - self._next > h  # first cycle, late, or idle
        if resumed:
            self._next = now
        elif self._next > now:
            time.sleep(self._next - now)
        start = time.perf_counter()
        if due is not None:
            late = start - due
            self._late_max = max(self._late_max, late)
            self._late_cycles += late > h
        try:
            self._cycle()
        except DexrollError:  # a fault or an interruption: stop here, then report it
            self.halt()
            raise
        except Exception as exc:  # noqa: BLE001 - whatever broke, the hand stops first
            self.halt()
            raise DeviceFault("dexroll driver", f"stopped on an internal error: {exc!r}") \
                from exc
        end = time.perf_counter()
        busy = end - start
        self._next += h
        self._cycles += 1
        self._busy += busy
        self._busy_max = max(self._busy_max, busy)
        self._overruns += busy > h
        # loop time: from the previous cycle's end, unless the loop was idle in between
        self._loop_s += busy if resumed or self._last_end is None else end - self._last_end
        self._last_end = end

    def halt(self) -> None:
        """:meth:`hold` that never raises: on a dead bus the servos keep their last goals."""
        try:
            self.hold()
        except MotorFault:
            pass

    def _cycle(self) -> None:
        if self.stop.is_set():
            self.halt()
            raise RigInterrupted("interrupted: motion stopped, torque on, object held")
        bus, ft, cfg = self.bus, self.ft, self.rig
        state = bus.sync_read()
        t_q = time.perf_counter()
        bus.pending_alert(state)
        q = ticks_to_q(cfg.motors, state.ticks)
        self._q, self._t_q = q, t_q - self._t0
        self._v = self._vel_scale * np.asarray(state.velocity, float)
        self._effort = current_to_effort(cfg.motors, state.current)
        w = ft.latest()
        timeout = cfg.ft.timeout
        if t_q - w.t > timeout or t_q - ft.sequence_time > timeout:
            # records may be queued in the socket while this process was not scheduled:
            # give the receiving thread a moment before calling the box silent
            w = ft.wait_newer(w.rdt_sequence, STALE_GRACE) or w
            t_q = time.perf_counter()
        if t_q - w.t > timeout:
            raise FTFault(ft.device, f"silent for {1e3 * (t_q - w.t):.0f} ms "
                          f"(watchdog {1e3 * timeout:.0f} ms)")
        if t_q - ft.sequence_time > timeout:
            raise FTFault(ft.device, f"rdt_sequence stuck at {w.rdt_sequence} for "
                          f"{1e3 * (t_q - ft.sequence_time):.0f} ms")
        if ft.error is not None:
            raise FTFault(ft.device, f"socket error: {ft.error}")
        bad = ft.status_fault
        if bad is not None:
            raise FTFault(ft.device, f"status 0x{bad[1]:08x} in RDT record {bad[0]} (the box "
                          "reports an error or a saturated gauge; its readings are not "
                          "trusted)")
        self._w, self._f, self._tau, self._t_w = w, w.force, w.torque, w.t - self._t0
        fresh = w.rdt_sequence != self._force_seq
        if fresh:  # the q1 this force was measured at (the box streams faster than we cycle)
            self._force_seq, self._q1_force = w.rdt_sequence, float(q[0])
        self._goals(q, float(w.force[2]), fresh)
        bus.sync_write_goals(q_to_ticks(cfg.motors, self._goal))
        if self.writer is not None:
            self.writer.write_joint_state(self._t_q, q, self._v, self._effort)
            if w.rdt_sequence != self._written_seq:
                self._written_seq = w.rdt_sequence
                self.writer.write_wrench(self._t_w, w.force, w.torque)

    def _goals(self, q: np.ndarray, fz: float, fresh: bool = True) -> None:
        """The next goals from the measured joints ``q`` and normal force ``fz``.

        ``fresh``: ``fz`` is a record this cycle has not seen before. The force loop moves
        q1 only on fresh records, and every position derived from the force (the ceiling's
        back-off, the bound by the pads' stiffness) is taken from the q1 the force was
        measured at: a stale force (a box gone quiet, before its watchdog trips) would
        otherwise open or close q1 a little more each cycle, with nothing to stop it.
        """
        h, s = self._h, self.rig.safety
        q1_f = self._q1_force if self._q1_force is not None else float(q[0])
        step = self.v_max * h
        goal = self._goal
        soft = GRIP_SOFT * s.grip_force_ceiling
        limited = False
        if fz > s.grip_force_ceiling:
            if not self._ceiling:  # stop: q2, q3 where they are; q1 backs off
                self._ceiling_events += 1
                goal[1:] = q[1:]
                goal[0] = max(goal[0], q[0])
                # the targets themselves change: a position target does not squeeze again,
                # a new command() moves q2, q3 again
                self._target[:] = (q[0] + s.backoff, q[1], q[2])
                self._ceiling_q1 = self._target[0]
            self._ceiling = True
            # q1 keeps opening while the grip stays over the ceiling (an object rolled to a
            # wider side pushes on)
            self._ceiling_q1 = self._target[0] = max(self._ceiling_q1, q1_f + s.backoff)
            target = self._target.copy()
        else:
            if self._ceiling and self.force_mode:
                goal[0] = q[0]  # the force loop restarts from where q1 is
            self._ceiling = False
            target = self._target.copy()
            if self.force_mode:
                target[0] = goal[0] + (h * self.rig.control.force_gain * (fz - self.grip)
                                       if fresh else 0.0)
            if fz > soft:
                # near the ceiling q1 opens at least by what the pads' stiffness says brings
                # the force back to GRIP_SOFT (position-based: a late cycle does not weaken
                # it), and q2, q3 wait: their motion may roll the object to a wider side
                # faster than q1 opens (a tracking run's reference waits with them)
                limited = True
                target[0] = max(target[0], q1_f + (fz - soft) / self.rig.control.pad_stiffness)
                target[1:] = goal[1:]
        d = np.clip(target - goal, -step, step)
        new = np.clip(goal + d, self._lo, self._hi)
        # The ceiling by position, whatever the cycle time: q1's goal is never closer than the
        # pads' stiffness allows before the force would reach GRIP_SOFT of the ceiling (a servo
        # reaches its goal even when the next cycle comes late, or never); above that force q1
        # does not close. A goal already past the bound opens by at most one step per cycle.
        room = max(0.0, soft - fz) / self.rig.control.pad_stiffness
        floor = q1_f - room
        if new[0] < floor:
            limited = True
            new[0] = min(floor, max(new[0], goal[0]) + step[0], self._hi[0])
        self._grip_limited += limited
        self._goal = new

    # ------------------------------------------------------------------ sequences
    def move_to(self, q1: float | None = None, q2: float | None = None, q3: float | None = None,
                tolerance: float = 2e-4, max_seconds: float = 30.0) -> None:
        """Position moves at the Velocity Limit; returns when every given joint is within
        ``tolerance`` (m) of its target.

        Raises
        ------
        MotorFault
            A joint did not get there within ``max_seconds`` (a count of cycles).
        """
        self.set_position(q1, q2, q3)
        want = [(k, self._target[k]) for k, v in enumerate((q1, q2, q3)) if v is not None]
        for _ in range(round(max_seconds * self.rate)):
            self._tick()
            if all(abs(self._q[k] - v) <= tolerance for k, v in want):
                return
        k, v = max(want, key=lambda kv: abs(self._q[kv[0]] - kv[1]))
        self.halt()
        j = self.rig.motors.joints[k]
        raise MotorFault(self.bus.names[j.id], f"did not reach {v * 1e3:.2f} mm "
                         f"(at {self._q[k] * 1e3:.2f} mm) in {max_seconds:g} s")

    def close_grip(self, grip: float, q1_min: float, speed: float, settle: float = 0.2,
                   tolerance: float = 0.1, max_seconds: float = 20.0) -> None:
        """Close q1 at ``speed`` (m/s) until the object is touched, then hold ``grip`` (N)
        with the force loop until it stays within ``tolerance * grip`` for ``settle`` s.

        Raises
        ------
        DeviceFault
            No contact above ``q1_min`` (m), or the grip did not settle in ``max_seconds``.
        """
        from_q1 = self._q[0]
        self.force_mode = False
        n = round(max_seconds * self.rate)
        touched = False
        for k in range(n):
            if not touched:
                self._target[0] = max(from_q1 - speed * self._h * (k + 1), q1_min)
            self._tick()
            if not touched and self._f[2] > CONTACT_FORCE:
                touched = True
                self._goal[0] = self._q[0]
                self.grip = min(grip, GRIP_CAP * self.rig.safety.grip_force_ceiling)
                self.force_mode = True
                need, ok = max(1, round(settle * self.rate)), 0
            elif not touched and self._q[0] <= q1_min + 1e-4:
                break
            elif touched:
                ok = ok + 1 if abs(self._f[2] - self.grip) <= tolerance * self.grip else 0
                if ok >= need:
                    return
        self.halt()
        j = self.rig.motors.joints[0]
        what = (f"grip did not settle at {grip:g} N (measured {self._f[2]:.2f} N)" if touched
                else f"closed to {self._q[0] * 1e3:.1f} mm without touching the object")
        raise MotorFault(self.bus.names[j.id], what)
