"""Executing a plan on a backend: the control loop, its log, the figures and Fig. 3.

:func:`run_plan` drives any :class:`~dexroll.hardware.backend.Backend` with the
:class:`~dexroll.hardware.control.TrackingController`, records commands and sensed contacts
(the backend records its own streams), and computes the reorientation figures of
``docs/evaluation.md`` against the plan's goal (its last row).
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field, replace

import numpy as np
from tqdm import tqdm

from dexroll.errors import DexrollError, UsageError
from dexroll.geometry.rotations import log_so3, quat_to_matrix
from dexroll.hardware.control import (
    ControlConfig,
    LostContactError,
    PlanReference,
    SlipError,
    TrackingController,
)
from dexroll.kinematics.hand import grasp_width
from dexroll.metrics import reorientation_figures, tracking_rms_mm


@dataclass(frozen=True)
class ExecutionResult:
    """What a run produced.

    Attributes
    ----------
    figures : dict
        ``position_error_mm``, ``rotation_error_deg``, ``tracking_rms_mm``, ``path_length_m``
        (evaluation.md; from ground truth when the backend has it), plus
        ``tracking_rms_tactile_mm`` (planned vs tactile-measured contact),
        ``tracking_rms_reference_mm`` (against the controller's reference, i.e. the plan
        scaled to the measured object), ``duration_s``,
        ``realtime_factor``, ``mode``, ``status``.
    t : (m,) float
        Plan time of each control tick (negative during the settle phase is not logged).
    plan_xy, measured_xy, true_xy : (m, 2) float
        Planned, tactile-measured (tared) and true lower contact (NaN without truth).
    status : str
        ``"ok"``, ``"slip"``, ``"lost_contact"``, or (after :func:`judge_result`)
        ``"missed_goal"``.
    message : str
    extra : dict
        Diagnostics that are not evaluation.md figures: real-time factors, the controller's
        scale and tare offset, the largest friction-cone ratio.
    """

    figures: dict
    t: np.ndarray
    plan_xy: np.ndarray
    measured_xy: np.ndarray
    true_xy: np.ndarray
    status: str = "ok"
    message: str = ""
    extra: dict = field(default_factory=dict)


#: A control step during which the backend's clock advanced by more than this many
#: periods (and at least ``STALL_MIN_S``) is a stall: a real-time backend whose host did not
#: run its loop (nor its watchdog) for that long; the run stops (status ``stalled``). The
#: simulator's clock advances by exactly one period per step: never a stall there. A backend
#: with a ``stall_timeout`` attribute (s) sets the limit itself.
STALL_PERIODS = 5
STALL_MIN_S = 0.05
#: The reference advances with the control steps, not the wall clock: by the clock's advance
#: but at most this many periods per step, so a late cycle does not make it jump (it catches
#: up over the next steps; a host that stays slow runs the plan slower). 1.25 periods: a plan
#: time-scaled to 80 % of the servos' velocity limits (the rig's) then never asks for more than
#: the limits while catching up. On the simulator the clock advances one period per step.
REFERENCE_CATCH_UP = 1.25
#: On a real-time backend the reference also waits for the hand: while q2 or q3 measured lags
#: the last command by more than this (m; a servo slower than its goals, a host that let the
#: goals' velocity-limited steps fall behind), the plan's time does not advance and the
#: controller does not integrate (the slip and contact watch go on). Rolling is path
#: dependent: a hand that lags and cuts the corner to catch up turns the object elsewhere.
#: Tracking at the velocity limit lags by about two control steps of motion (0.5 mm).
REFERENCE_WAIT_LAG = 1.5e-3


def settle_heap() -> float:
    """Collect the garbage and freeze the heap before a real-time phase; seconds it took.

    A full collection of the process's heap takes 50 ms on an idle host and several times
    that on a loaded one: done inside a real-time phase it stops the control loop that long.
    What exists is left to the permanent generation (``gc.freeze``), so the collections that
    come later only look at what was made since; ``gc.unfreeze`` hands it back.
    """
    t0 = time.perf_counter()
    gc.collect()
    gc.freeze()
    return time.perf_counter() - t0


class StallError(DexrollError):
    """The control loop did not run for a while (a starved real-time backend). Exit 1."""

    exit_code = 1


class ExecutionError(DexrollError):
    """A run stopped by the controller's safe reaction (a slip, a lost contact, a stall).

    The hand was brought to rest holding the object; :attr:`result` is the partial run,
    :attr:`status` is ``"slip"``, ``"lost_contact"`` or ``"stalled"``. Exit status 1 (a
    runtime failure).
    """

    exit_code = 1

    def __init__(self, message: str, result: ExecutionResult):
        super().__init__(message)
        self.result = result
        self.status = result.status


# conventions.md, "Plan file": at most 0.5 degrees of object rotation between two rows.
MAX_ROW_ROTATION_DEG = 0.5
# A plan planned up to a joint limit reaches it to rounding: 1 nm is no excursion.
LIMIT_SLACK_M = 1e-9


def check_plan(plan, body, limits, finger_half_size, name: str = "plan") -> None:
    """Check a plan against ``conventions.md`` and the hand before anything moves.

    Parameters
    ----------
    plan : dexroll.planning.plan.Plan
    body : ConvexBody
        The object the plan is executed with (the planning model).
    limits : (3, 2) float
        Joint ranges (lo, hi) of q1, q2, q3, m.
    finger_half_size : (2,) float
        Half extents of the finger plates, m.
    name : str
        How the messages name the plan (its file).

    Raises
    ------
    UsageError
        t not starting at 0; not starting at q2 = q3 = 0; non-unit quaternions; more than
        0.5 deg of rotation between two rows; predicted poses or joints that jump (the
        joints' rolling rotation, ``Omega = (-q3', q2', 0) / q1``, not the predicted one);
        q1 not the object's width at the predicted orientation; joints outside their ranges;
        the lower contact off the plate.
    """
    lim = np.asarray(limits, float).reshape(3, 2)
    t, q = np.asarray(plan.t, float), np.asarray(plan.q, float)
    if abs(t[0]) > 1e-9:
        raise UsageError(f"{name}: t starts at {t[0]:g} s; a plan starts at t = 0 "
                         "(conventions.md)")
    if np.max(np.abs(q[0, 1:])) > 1e-6:
        raise UsageError(f"{name}: a plan must start at q2 = q3 = 0 (conventions.md)")
    for j, jn in ((1, "q2"), (2, "q3")):
        lo, hi = q[:, j].min(), q[:, j].max()
        if lo < lim[j, 0] - LIMIT_SLACK_M or hi > lim[j, 1] + LIMIT_SLACK_M:
            raise UsageError(
                f"{name}: {jn} spans [{lo * 1e3:.1f}, {hi * 1e3:.1f}] mm, outside the "
                f"joint range [{lim[j, 0] * 1e3:.1f}, {lim[j, 1] * 1e3:.1f}] mm")
    if q[:, 0].max() > lim[0, 1] + LIMIT_SLACK_M or q[:, 0].min() < lim[0, 0]:
        raise UsageError(f"{name}: q1 spans [{q[:, 0].min() * 1e3:.1f}, "
                         f"{q[:, 0].max() * 1e3:.1f}] mm, outside the joint range "
                         f"[{lim[0, 0] * 1e3:.1f}, {lim[0, 1] * 1e3:.1f}] mm")
    half = np.asarray(finger_half_size, float)
    if np.any(np.abs(plan.lower_xy) > half):
        raise UsageError(f"{name}: the lower contact leaves the finger plate "
                         f"(half size {half[0] * 1e3:.0f} x {half[1] * 1e3:.0f} mm)")
    norm = np.linalg.norm(plan.quat_wxyz, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-6):
        i = int(np.argmax(np.abs(norm - 1.0)))
        raise UsageError(f"{name}: row {i + 1}: the quaternion is not a unit quaternion "
                         f"(norm {norm[i]:.9g})")
    R = plan.R
    width = grasp_width(body, R)
    if abs(width[0] - q[0, 0]) > 0.1 * width[0]:
        raise UsageError(
            f"{name}: planned start width {q[0, 0] * 1e3:.1f} mm does not match the "
            f"object ({width[0] * 1e3:.1f} mm): wrong --object?")
    # q1 follows the width as the object turns (a rigid grasp); the slack admits a plan made
    # on a fitted model of the same object (2% of the width plus 0.5 mm)
    off = np.abs(width - q[:, 0])
    i = int(np.argmax(off - 0.02 * width))
    if off[i] > 0.02 * width[i] + 5e-4:
        raise UsageError(f"{name}: row {i + 1}: q1 = {q[i, 0] * 1e3:.2f} mm but the object "
                         f"is {width[i] * 1e3:.2f} mm wide at the predicted orientation")
    step = plan.max_rotation_step_deg()
    if step > MAX_ROW_ROTATION_DEG + 1e-6:
        raise UsageError(f"{name}: {step:.3g} deg of rotation between two rows; at most "
                         f"{MAX_ROW_ROTATION_DEG} (conventions.md)")
    if len(t) > 1:
        # the rotation each step's joints roll the object by, against the predicted rotation
        pred = log_so3(np.einsum("nij,nkj->nik", R[1:], R[:-1]))  # R_{i+1} R_i^T, in B
        dq = np.diff(q[:, 1:], axis=0)
        q1m = 0.5 * (q[1:, 0] + q[:-1, 0])
        joint = np.column_stack([-dq[:, 1] / q1m, dq[:, 0] / q1m, np.zeros(len(dq))])
        err = np.degrees(np.linalg.norm(joint - pred, axis=1))
        i = int(np.argmax(err))
        if err[i] > ROLLING_MISMATCH_DEG:
            raise UsageError(
                f"{name}: rows {i + 1}-{i + 2}: the joints roll the object by "
                f"{np.degrees(np.linalg.norm(joint[i])):.3g} deg but the predicted poses turn "
                f"by {np.degrees(np.linalg.norm(pred[i])):.3g} deg: the joints or the poses "
                "jump")
        # O's origin moves at most as fast as the rolling moves a point of the object
        dp = np.linalg.norm(np.diff(plan.p, axis=0), axis=1)
        reach = np.linalg.norm(pred, axis=1) * 2.0 * np.max(q[:, 0]) + 1e-3
        i = int(np.argmax(dp - reach))
        if dp[i] > reach[i]:
            raise UsageError(f"{name}: rows {i + 1}-{i + 2}: the predicted position jumps by "
                             f"{dp[i] * 1e3:.3g} mm")


# Largest disagreement between a step's joint rolling and its predicted rotation, degrees:
# rows are <= 0.5 deg apart, the first-order rolling error is a small fraction of that.
ROLLING_MISMATCH_DEG = 0.1


# What a run without ground truth says of its rotation (the tactile estimate has none).
ROTATION_NOT_JUDGED = "the rotation was not judged (no ground truth on this backend)"


def judge_result(result: ExecutionResult, tolerance_deg: float = 1.0,
                 tolerance_mm: float = 1.0) -> ExecutionResult:
    """The run judged against its goal: ``status = "missed_goal"`` outside the tolerance.

    The errors are the result's figures: from ground truth where the backend has it, else
    from the tactile estimate (the lower contact as sensed; no rotation figure then, and the
    rotation is not judged: the figure ``rotation_judged`` is False and a run that meets the
    position tolerance says so in its message, :data:`ROTATION_NOT_JUDGED`, rather than
    claiming the goal). A run already stopped (slip, lost contact) is returned as is.

    Parameters
    ----------
    result : ExecutionResult
    tolerance_deg, tolerance_mm : float
        Largest rotation error (degrees) and lower-contact position error (mm) accepted.

    Returns
    -------
    ExecutionResult
        A copy with ``figures["rotation_judged"]``; status ``"missed_goal"`` and the message
        ``"missed the goal by X deg, Y mm (tolerance ...)"`` outside the tolerance.
    """
    if result.status != "ok":
        return result
    f = result.figures
    rot, pos = f.get("rotation_error_deg"), f.get("position_error_mm")
    f = {**f, "rotation_judged": rot is not None}
    missed = ((rot is not None and not rot <= tolerance_deg)
              or (pos is None or not pos <= tolerance_mm))
    if not missed:
        message = result.message if rot is not None else ROTATION_NOT_JUDGED
        return replace(result, figures=f, message=message)
    source = "ground truth" if f.get("truth") else "tactile estimate"
    rot_txt = "an unjudged rotation" if rot is None else f"{rot:.2f} deg"
    pos_txt = "an unmeasured position" if pos is None else f"{pos:.2f} mm"
    message = (f"missed the goal by {rot_txt}, {pos_txt} (tolerance {tolerance_deg:g} deg, "
               f"{tolerance_mm:g} mm; {source})")
    figures = {**f, "status": "missed_goal"}
    return replace(result, figures=figures, status="missed_goal", message=message)


def run_plan(backend, plan, body, config: ControlConfig | None = None, open_loop: bool = False,
             writer=None, progress: bool = False) -> ExecutionResult:
    """Execute a plan on a backend and evaluate it.

    Parameters
    ----------
    backend : Backend
        Already at the plan's start (the simulator starts there).
    plan : dexroll.planning.plan.Plan
    body : ConvexBody
        The planning model (the controller's kinematics).
    config : ControlConfig, optional
    open_loop : bool
        Replay the plan's joints without tactile feedback.
    writer : RecordingWriter, optional
        Receives ``/hand/joint_commands`` and ``/tactile/contacts`` (sensed contacts).
    progress : bool
        tqdm progress bar on stderr.

    Returns
    -------
    ExecutionResult
        ``extra`` has ``reference_late_steps`` and ``reference_max_lag_s`` (steps whose
        reference was held back behind the clock, :data:`REFERENCE_CATCH_UP`; the largest lag,
        s), ``reference_wait_steps`` (steps it waited for a lagging hand,
        :data:`REFERENCE_WAIT_LAG`) and ``collect_s`` (the garbage collection before a
        real-time loop, s).

    Notes
    -----
    The plan's time advances with the steps: by the backend clock's advance, at most
    :data:`REFERENCE_CATCH_UP` periods per step, so a late step of a real-time backend does not
    make the reference jump ahead of the hand; on a host that stays slow the plan runs slower
    (more steps, up to twice ``n_run``), and on a real-time backend it waits while the hand
    lags its commands (:data:`REFERENCE_WAIT_LAG`). On the simulator the clock advances one
    period per step and nothing changes.

    Raises
    ------
    ExecutionError
        A slip, a lost contact or a stalled loop (:data:`STALL_PERIODS`), after the safe
        reaction (hold still with the grip force for ``settle_time``); it carries the
        partial result.
    """
    cfg = config or ControlConfig()
    ref = PlanReference(plan, body)
    ctl = TrackingController(ref, backend.hand, cfg, open_loop=open_loop)
    dt = 1.0 / cfg.rate
    n_settle = max(1, round(cfg.settle_time / dt))
    n_run = int(np.ceil(ref.duration / dt)) + n_settle
    log_t, log_plan, log_meas, log_true, log_ref = [], [], [], [], []
    wall0 = time.perf_counter()
    t_back0 = backend.time
    bar = None
    if progress:
        bar = tqdm(total=n_settle + n_run, desc="execute", unit="tick", mininterval=0.5,
                   leave=False)
    status, message, error = "ok", "", None
    sample = backend.read()
    t_start = None
    step_wall = step_cpu = 0.0
    late_steps, wait_steps, lag_max, collect_s = 0, 0, 0.0, 0.0
    cpu0 = time.process_time()
    # a real-time backend says how long a step may take (the rig: its watchdog's)
    stall_timeout = getattr(backend, "stall_timeout", None)
    max_step = stall_timeout or max(STALL_PERIODS * dt, STALL_MIN_S)
    if stall_timeout is not None:
        # A full collection of a large heap (an explore run's estimator graph, its streams)
        # takes hundreds of ms: a real-time loop must not meet one. Collect now and leave what
        # exists to the permanent generation (not on the simulator: there a collection costs
        # ~70 ms of each run and no deadline)
        collect_s = settle_heap()
    try:
        for _ in range(n_settle):
            sample = backend.step(dt)
            backend.command(ctl.settle(sample, dt))
            _record(writer, backend, sample, ctl)
            if bar is not None:
                bar.update()
        ctl.start()
        t_start, t_prev = backend.time, 0.0
        clock_prev = 0.0
        k, t, t_end = 0, 0.0, n_run * dt
        # n_run steps; more while a reference held back by late steps has not reached the end
        while k < n_run or (t < t_end - 0.5 * dt and k < 2 * n_run):
            k += 1
            w0, c0 = time.perf_counter(), time.process_time()
            sample = backend.step(dt)
            step_wall += time.perf_counter() - w0
            step_cpu += time.process_time() - c0
            clock = backend.time - t_start
            if clock - clock_prev > max_step:
                raise StallError(f"the control loop stalled for "
                                 f"{1e3 * (clock - clock_prev):.0f} ms at t = {t_prev:.2f} s "
                                 f"({1e3 * dt:.0f} ms cycles; the host did not run it): "
                                 "stopped, the hand held")
            clock_prev = clock
            c = ctl.last_cmd
            if stall_timeout is not None and max(abs(c.q2 - sample.q[1]), abs(
                    c.q3 - sample.q[2])) > REFERENCE_WAIT_LAG:
                ctl.sense_floats(sample, dt)  # the hand catches up; slip and contact watched
                wait_steps += 1
                cmd = c
            else:
                t = min(clock, t_prev + REFERENCE_CATCH_UP * dt)
                cmd = ctl(t, sample, dt)
            if t < clock - 1e-9:
                late_steps += 1
                lag_max = max(lag_max, clock - t)
            t_prev = t
            backend.command(cmd)
            _record(writer, backend, sample, ctl)
            log_t.append(t)
            log_plan.append(ref.at_floats(t)[2])
            log_ref.append(ctl.ref_xy)
            log_meas.append(ctl.measured_xy)
            log_true.append(_true_lower_xy(backend))
            if bar is not None:
                bar.update()
    except (SlipError, LostContactError, StallError) as exc:
        status = {SlipError: "slip", LostContactError: "lost_contact",
                  StallError: "stalled"}[type(exc)]
        message = str(exc)
        error = exc
        hold = ctl.hold(backend.read())
        for _ in range(n_settle):  # the safe reaction: stop and hold with the grip force
            backend.command(hold)
            sample = backend.step(dt)
            _record(writer, backend, sample, ctl, contacts=False)
    finally:
        if stall_timeout is not None:
            gc.unfreeze()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    result = _evaluate(backend, plan, ref, np.array(log_t), log_plan, log_meas, log_true,
                       status, message, open_loop)
    result.figures["realtime_factor"] = (backend.time - t_back0) / max(wall, 1e-9)
    if log_t:
        result.extra["backend_realtime_factor"] = log_t[-1] / max(step_wall, 1e-9)
        # CPU time of this process: the figure "on one core" on a shared machine
        result.extra["backend_realtime_factor_cpu"] = log_t[-1] / max(step_cpu, 1e-9)
        result.extra["loop_realtime_factor_cpu"] = (backend.time - t_back0) / max(cpu, 1e-9)
        ok = np.array(log_t) <= ref.duration + 1e-12
        path = result.true_xy if result.figures.get("truth") else result.measured_xy
        result.figures["tracking_rms_reference_mm"] = _rms(np.array(log_ref)[ok], path[ok])
    result.extra.update(scale=ctl.s, tare_offset_mm=[v * 1e3 for v in ctl.offset],
                        max_cone_ratio=ctl.slip.max_ratio, reference_late_steps=late_steps,
                        reference_max_lag_s=lag_max, reference_wait_steps=wait_steps,
                        collect_s=collect_s)
    if error is not None:
        raise ExecutionError(message, result) from error
    return result


def _true_lower_xy(backend) -> np.ndarray:
    """The true lower contact (x, y) in B, m; NaN where the backend has no truth."""
    gt = backend.ground_truth()
    if gt is None or gt.lower_contact is None:
        return np.full(2, np.nan)
    return gt.lower_contact[:2]


def _record(writer, backend, sample, ctl, contacts: bool = True) -> None:
    if writer is None:
        return
    t = backend.time
    c = ctl.last_cmd
    writer.write_joint_command(t, (float(sample.q[0]), c.q2, c.q3))
    if contacts and np.all(np.isfinite(ctl.measured_upper)) and np.all(
            np.isfinite(ctl.measured_xy)):
        lower = (ctl.measured_xy[0] + ctl.offset[0], ctl.measured_xy[1] + ctl.offset[1], 0.0)
        writer.write_contacts(t, ctl.measured_upper, lower)


def _evaluate(backend, plan, ref, t, log_plan, log_meas, log_true, status, message,
              open_loop) -> ExecutionResult:
    m = len(t)
    plan_xy = np.array(log_plan).reshape(m, 2)
    meas_xy = np.array(log_meas).reshape(m, 2)
    true_xy = np.array(log_true).reshape(m, 2)
    have_truth = m > 0 and np.all(np.isfinite(true_xy))
    path = true_xy if have_truth else meas_xy
    R_goal = quat_to_matrix(np.asarray(plan.quat_wxyz[-1], float))
    goal_xy = np.asarray(plan.lower_xy[-1], float)
    gt = backend.ground_truth()
    in_plan = t <= ref.duration + 1e-12
    figs: dict = {"mode": "open_loop" if open_loop else "closed_loop", "status": status}
    if m:
        R_final = quat_to_matrix(gt.quat_wxyz) if gt is not None else None
        rf = reorientation_figures(
            path[-1], R_final if R_final is not None else np.eye(3), goal_xy, R_goal,
            path, None)
        figs.update(rf.to_dict())
        if R_final is None:
            figs["rotation_error_deg"] = None
        figs["tracking_rms_mm"] = _rms(plan_xy[in_plan], path[in_plan])
        ok = np.all(np.isfinite(meas_xy), axis=1) & in_plan
        figs["tracking_rms_tactile_mm"] = _rms(plan_xy[ok], meas_xy[ok])
        figs["truth"] = bool(have_truth)
    figs["duration_s"] = float(t[-1]) if m else 0.0
    return ExecutionResult(figs, t, plan_xy, meas_xy, true_xy, status, message)


def _rms(a: np.ndarray, b: np.ndarray) -> float | None:
    if len(a) == 0:
        return None

    return tracking_rms_mm(a, b)
