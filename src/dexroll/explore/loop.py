"""The closed loop on an unknown object: explore, estimate, fit, plan, execute, evaluate.

:func:`run_explore` is ``dexroll explore``:

1. **explore** (:mod:`.exploration`): the backend rolls the object along the exploratory
   trajectory; samples stream through tactile sensing into the online estimator (iSAM2),
   looked at in rounds;
2. **fit**: the final round's surface model and poses are written as ``model.json``,
   ``surface.ply``, ``poses.csv`` (``conventions.md``, "Estimate output"; ``t`` is backend
   seconds since the start of the run);
3. **plan** on the fitted model with the continuation planner. The goal is **relative to the
   object's pose at the end of exploration**: orientation ``exp([r]x) R_end`` with ``R_end``
   the estimated orientation when the hand is back at q2 = q3 = 0, and the lower contact at
   ``--contact X Y`` in B. The plan starts from the estimated ``R_end`` and the tactile-measured
   lower contact. The plan is warm-started (:mod:`.planning`): solved on a proxy ellipsoid
   (or the last-but-one round's model) and replanned onto the final fitted model
   (:func:`dexroll.planning.continuation.planner.replan_general`); both timings are reported;
4. **execute** the plan on the same backend with the tactile tracking controller
   (:func:`dexroll.hardware.execution.run_plan`, closed loop); the backend is tapped
   (:class:`~dexroll.explore.buffer.TappedBackend`) so the samples keep streaming into the
   estimator's buffer;
5. **report** (``report.json``): the reconstruction figures of ``evaluation.md`` and the
   reorientation figures, both against the simulator's ground truth: the goal there is
   ``exp([r]x) R_true_end`` (the same relative rotation of the true object), and the final
   lower contact is the true one. Next to them, ``self_assessment``: the same errors as the
   hand estimates them without truth (:func:`self_assessment`: the estimator re-run on
   exploration and execution), what a real hand would have to go by. When that estimate
   misses the goal by more than :mod:`.correction`'s tolerances, a corrective plan on the
   refined model is executed (at most ``corrections`` times); the figures are then those of
   the final state, and ``corrections[0].before_true`` holds the first plan's own.

The report is an :class:`~.report.ExploreReport` replaced by one more part after each phase;
every output goes through :class:`~.report.StagedOutputs`. A run that stops (no estimate, no
plan, a stopped execution, a device fault, an interruption) writes the report it has reached
with ``status``, ``message`` and ``stage``, and moves the files it completed into place: when
it stopped while exploring, the last estimation round's model is that estimate so far.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexroll import __version__
from dexroll.datasets import RecordingWriter
from dexroll.errors import ConvergenceError, DexrollError, UsageError
from dexroll.estimation.io import write_json, write_poses, write_surface
from dexroll.estimation.run import distrust, reported_compliance, truth_figures
from dexroll.explore.buffer import TappedBackend
from dexroll.explore.correction import corrective_plan, needs_correction
from dexroll.explore.exploration import ExploreConfig, explore, robust_estimate
from dexroll.explore.planning import ModelPlanInfo, plan_on_model
from dexroll.explore.report import (
    CorrectionStep,
    ExecutionSummary,
    ExplorationSummary,
    ExploreReport,
    PartialExploration,
    SelfAssessment,
    StagedOutputs,
)
from dexroll.geometry import save_model
from dexroll.geometry.rotations import exp_so3, quat_to_matrix
from dexroll.hardware.backend import Backend
from dexroll.hardware.control import ControlConfig
from dexroll.hardware.drivers.faults import DeviceFault, RigInterrupted
from dexroll.hardware.execution import ExecutionError, run_plan
from dexroll.hardware.sim.config import SimConfig
from dexroll.hardware.sim.simulator import Simulator
from dexroll.metrics import position_error_mm, reorientation_figures, rotation_error_deg
from dexroll.metrics.reconstruction import ReconstructionFigures
from dexroll.planning.goals import Goal, PlanOptions, check_goal
from dexroll.planning.plan import Plan

POSITION_TARGET_MM = 1.0  # the fitted model's plan reaches the goal on the truth
ROTATION_TARGET_DEG = 2.0
RESIDUAL_FAIL_MM = 1.0  # a fitted model further than this from the contacts is not planned with


def check_goal_contact(contact_xy, hand) -> np.ndarray:
    """The goal contact ``(2,)`` if it lies on the lower finger plate, else UsageError."""
    xy = np.asarray(contact_xy, float).reshape(2)
    half = np.asarray(hand.finger_half_size, float)
    if not np.all(np.isfinite(xy)):
        raise UsageError("--contact must be finite")
    if np.any(np.abs(xy) > half):
        raise UsageError(f"--contact ({xy[0]:g}, {xy[1]:g}) m is off the finger plate "
                         f"(half size {half[0]:g} x {half[1]:g} m)")
    return xy


def check_explore_goal(rotate_deg, contact_xy, hand) -> np.ndarray:
    """The goal contact ``(2,)`` if the goal can be planned for, else UsageError.

    Checked before exploring (which takes the whole run): the rotation (at most 180 deg, see
    :meth:`Goal.from_rotvec_deg`), the contact on the finger plate, and the contact inside the
    workspace that the joint ranges give from the default start (exploration starts there and
    ends near it; the plan starts where it ends).
    """
    xy = check_goal_contact(contact_xy, hand)
    options = PlanOptions.for_hand(hand)
    try:
        check_goal(Goal.from_rotvec_deg(rotate_deg, xy), options)
    except UsageError as exc:
        raise UsageError(f"{exc} (checked before exploring)") from None
    return xy


def self_assessment(stream, goal, est_cfg=None, hold: int = 10):
    """The result as the hand itself sees it, without ground truth.

    The estimator is re-run on everything sensed (exploration and execution); its final
    orientation is compared with the goal in the estimator's frame (``goal.R_goal``, set from
    the estimate at the end of exploration: the same frame, fixed by the first samples) and
    the tactile lower contact (mean of the last ``hold`` samples) with the goal contact.

    Returns
    -------
    assessment : SelfAssessment
    est : Estimate
        The estimate on the whole stream.
    """

    rob = robust_estimate(stream, est_cfg)
    est = rob.estimate
    last = np.flatnonzero(stream.valid)[-hold:]
    xy = stream.lower[last, :2].mean(axis=0)
    return SelfAssessment(rotation_error_deg(est.R[-1], goal.R_goal),
                          position_error_mm(xy, goal.contact_xy), rob.residual_mm, est.mode,
                          rob.seconds, rob.cpu_seconds, len(stream)), est


def _execute(backend, plan, model, ctl, writer, progress, prepare_plan=None):
    """``run_plan``; a stop (slip, lost contact) returns its error with the partial result.

    ``prepare_plan`` (Plan -> Plan) adapts a plan to the backend first (a rig time-scales it
    to its servos' velocity limits)."""
    if prepare_plan is not None:
        plan = prepare_plan(plan)

    try:
        return run_plan(backend, plan, model, ctl, writer=writer, progress=progress), None
    except ExecutionError as exc:
        return exc.result, exc


def _reorientation(runs, R_goal_true, goal_xy, R_final) -> dict:
    """Reorientation figures over one or more executed plans (paths joined in order)."""

    paths, planned = [], []
    for plan, result in runs:
        in_plan = result.t <= float(plan.t[-1] - plan.t[0]) + 1e-12
        path = result.true_xy
        if not (len(path) and np.all(np.isfinite(path))):
            path = result.measured_xy  # no true contacts: the tactile ones
        if not len(path):
            continue
        paths.append(path[in_plan])
        planned.append(result.plan_xy[in_plan])
        final = path[-1]
    if not paths:
        return {}
    rf = reorientation_figures(final, R_final, goal_xy, R_goal_true, np.concatenate(paths),
                               np.concatenate(planned))
    return rf.to_dict()


def run_explore(backend: Backend, rotate_deg, contact_xy=(0.0, 0.0), out_dir="explore_out",
                cfg: ExploreConfig | None = None, control: ControlConfig | None = None,
                writer=None, est_cfg=None, plan_seed: str = "proxy", corrections: int = 2,
                seed: int = 0, object_meta: dict | None = None, backend_name: str = "sim",
                prepare_plan=None, progress: bool = True, log=print, start=None,
                check_stop=None) -> ExploreReport:
    """The whole loop on any backend, the hand holding an object it does not know.

    Explore by rolling, estimate shape and pose online, plan on the fitted model, execute
    closed loop, correct while the hand's own estimate misses the goal. Nothing here asks
    which backend it drives; figures against the truth are added where the backend has it
    (:meth:`~dexroll.hardware.backend.Backend.ground_truth`).

    Parameters
    ----------
    backend : Backend
        The hand, holding the object at the start of exploration (a simulator, a driver).
    rotate_deg : (3,) float
        Goal rotation vector in B, degrees, applied to the pose at the end of exploration.
    contact_xy : (2,) float
        Goal lower contact point in B, m.
    out_dir : path
        Receives ``model.json``, ``surface.ply``, ``poses.csv``, ``plan.csv``, ``report.json``
        (staged under temporary names, moved into place when the run ends:
        :class:`~.report.StagedOutputs`).
    cfg : ExploreConfig, optional
    control : ControlConfig, optional
        The tracking controller's settings; its ``rate`` (Hz) is the exploration's too.
    writer : RecordingWriter, optional
        The run's recording (the caller opens and closes it; the backend writes its own
        streams, this loop the commands and sensed contacts).
    est_cfg : EstimatorConfig, optional
    plan_seed : {"proxy", "previous", "cold"}
        How the plan on the fitted model is warm-started (:mod:`.planning`).
    corrections : int
        At most this many corrective plans (:mod:`.correction`) while the hand's own
        estimate misses the goal by more than its tolerances.
    seed : int
        The planner's seed.
    object_meta, backend_name : dict, str
        What the report says of the object (None on a rig: the object is unknown) and of
        the backend.
    prepare_plan : callable, optional
        ``Plan -> Plan`` applied to every plan before it runs (a rig's time-scaling).
    progress : bool
        tqdm bars on stderr.
    log : callable or None
        Where the few summary lines go.
    start : callable, optional
        Called first (a rig grasps the object the user placed): its failure is reported
        like any other (stage ``grasp``).
    check_stop : callable, optional
        Called between phases; raises to stop the run there (a rig whose stop was requested
        by a signal while nothing was moving raises its interruption).

    Returns
    -------
    ExploreReport
        The report (also ``out_dir/report.json``).

    Raises
    ------
    UsageError
        Bad input (before anything runs).
    ConvergenceError
        No trustworthy estimate, or no plan on the fitted model (report written first).
    ExecutionError
        The execution stopped (report written first).
    DexrollError, KeyboardInterrupt
        Any other failure, a device fault, an interruption: the report says so (``status``,
        ``message``, ``stage``) and holds what the run had reached, the estimate so far
        included; the files completed are moved into place.
    """
    say = log if log is not None else (lambda *_: None)
    cfg = (cfg or ExploreConfig()).validate()
    rotate = np.asarray(rotate_deg, float).reshape(3)
    if not np.all(np.isfinite(rotate)):
        raise UsageError("--rotate must be finite")
    control = control or ControlConfig(grip_force=cfg.grip_force,
                                       max_grip_force=3 * cfg.grip_force)
    hand = backend.hand
    goal_xy = check_explore_goal(rotate_deg, contact_xy, hand)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a directory")
    cfg = dataclasses.replace(cfg, rate=control.rate)
    files = StagedOutputs(out)
    report = ExploreReport(object_meta, backend_name, seed,
                           {"rotate_deg": rotate.tolist(), "contact_xy": goal_xy.tolist(),
                            "relative_to": "the object's pose at the end of exploration"})
    # the estimate so far: every round's record, the last round's (Estimate, samples)
    rounds: list = []
    last: list = [None, 0]

    def keep(info, est, stream) -> None:
        rounds.append(info)
        last[:] = [est, len(stream)]

    stop = check_stop if check_stop is not None else (lambda: None)
    stage = "grasp"
    error = None
    try:
        if start is not None:
            start()
        stop()
        # 1. explore + estimate
        stage = "exploration"
        say(f"exploring for {cfg.seconds:g} s (online estimate, a round every "
            f"{cfg.estimate_every:g} s)" if cfg.estimate_every
            else f"exploring for {cfg.seconds:g} s (online estimate)")
        ex = explore(backend, cfg, est_cfg, writer=writer, progress=progress, log=log,
                     on_round=keep)
        est = ex.estimate
        report = report.replace(exploration=_exploration_summary(ex))
        # 2. fitted model and poses
        stage = "estimate"
        _write_estimate(files, est, cfg.seconds)
        if ex.truth is not None:
            report = report.replace(reconstruction=truth_figures(est, ex.stream, ex.truth))
        say(_estimate_line(report))
        residual = ex.rounds[-1].residual_mm
        reason = f"the estimate does not fit the contacts (RMS {residual:.3g} mm > " \
            f"{RESIDUAL_FAIL_MM:g} mm)" if not residual <= RESIDUAL_FAIL_MM else \
            distrust(est, ex.stream)  # size against the widths, convexity
        if reason is not None:
            raise ConvergenceError(f"{reason}: not planning with it", residual)
        stop()
        # 3. plan on the fitted model, from the estimated pose at the end of exploration
        stage = "plan"
        plan_start = {"start_xy": ex.end_xy.tolist(), "planner": "continuation"}
        report = report.replace(plan=plan_start)
        try:
            fitted = _plan(est, ex, rotate, goal_xy, hand, seed, plan_seed)
        except ConvergenceError as exc:
            report = report.replace(plan={**plan_start, "converged": False,
                                          "residual": exc.residual})
            raise ConvergenceError(f"no plan on the fitted model: {exc}", exc.residual) \
                from None
        plan, goal, options = fitted.plan, fitted.goal, fitted.options
        report = report.replace(plan={**plan_start, **fitted.to_dict()})
        files.write("plan.csv", plan.write_csv)
        say(_plan_line(report.plan))
        stop()
        # 4. execute on the same backend, closed loop; the estimator keeps watching
        stage = "execution"
        gt0 = backend.ground_truth()
        tapped = TappedBackend(backend, ex.buffer)
        result, error = _execute(tapped, plan, est.model, control, writer, progress,
                                 prepare_plan)
        runs = [(plan, result)]
        report = report.replace(execution=_execution_summary(runs))
        assessment, est_now = self_assessment(ex.buffer.stream(), goal, est_cfg)
        report = report.replace(self_assessment=assessment, corrections=())
        gt_first = backend.ground_truth()
        # 5. corrective plans while the hand's own estimate misses the goal
        stage = "correction"
        for k in range(corrections):
            if error is not None or not needs_correction(assessment):
                break
            stop()
            step = CorrectionStep(before=assessment)
            try:
                got = corrective_plan(est_now, ex.buffer.stream(), goal, hand,
                                      backend.read().q[1:],
                                      dataclasses.replace(options, seed=k + 1))
            except (ConvergenceError, UsageError) as exc:  # e.g. start off the workspace
                step = dataclasses.replace(step, planned=False, message=str(exc))
                report = report.replace(corrections=(*report.corrections, step))
                say(f"correction {k + 1}: no plan ({exc})")
                break
            plan_k = got.plan
            files.write(f"plan_correction_{k + 1}.csv", plan_k.write_csv)
            step = dataclasses.replace(step, planned=True, rows=len(plan_k),
                                       plan_ms=got.info.plan_ms,
                                       duration_s=float(plan_k.t[-1]))
            report = report.replace(corrections=(*report.corrections, step))
            result, error = _execute(tapped, plan_k, est_now.model, control, writer,
                                     progress, prepare_plan)
            runs.append((plan_k, result))
            report = report.replace(execution=_execution_summary(runs))
            assessment, est_now = self_assessment(ex.buffer.stream(), goal, est_cfg)
            step = dataclasses.replace(step, after=assessment)
            report = report.replace(corrections=(*report.corrections[:-1], step),
                                    self_assessment=assessment)
            b = step.before
            say(f"correction {k + 1}: estimated errors {b.position_error_mm:.3f} mm, "
                f"{b.rotation_error_deg:.2f} deg -> {assessment.position_error_mm:.3f} mm, "
                f"{assessment.rotation_error_deg:.2f} deg")
        stop()
        # 6. figures against the truth
        stage = "report"
        report = _truth_report(report, runs, backend, rotate, goal_xy, gt0, gt_first)
        say(_execution_line(report))
    except ConvergenceError as exc:
        status = "plan_failed" if report.plan is not None else "estimate_failed"
        _finish(files, report, (rounds, *last), writer, status, str(exc), stage)
        raise
    except DeviceFault as exc:  # a device of the rig: the hand holds the object
        _finish(files, report, (rounds, *last), writer, "fault", str(exc), stage)
        raise
    except RigInterrupted as exc:
        _finish(files, report, (rounds, *last), writer, "interrupted", str(exc), stage)
        raise
    except DexrollError as exc:  # any other failure: the report says so (no empty --out)
        _finish(files, report, (rounds, *last), writer, "failed", str(exc), stage)
        raise
    except KeyboardInterrupt:
        _finish(files, report, (rounds, *last), writer, "interrupted", "interrupted (Ctrl-C)",
                stage)
        raise
    except BaseException:  # an unforeseen error: no report, but no file left half-staged
        files.commit()
        raise
    report = _finish(files, report, (rounds, *last), writer, report.status, None, None)
    if error is not None:
        raise error
    return report


FILE_KEYS = {"model.json": "model", "surface.ply": "surface", "poses.csv": "poses",
             "plan.csv": "plan", "report.json": "report"}


def _write_estimate(files: StagedOutputs, est, explore_seconds, partial_t=None) -> None:
    """model.json, surface.ply, poses.csv of an estimate (``partial_t``: the time of the
    round it comes from, when the exploration stopped before its end)."""
    fitted = {"source": "dexroll explore", "mode": est.mode, "explore_seconds": explore_seconds}
    if partial_t is not None:
        fitted.update(partial=True, round_t=partial_t)
    files.write("model.json", lambda p: save_model(est.model, p, fitted=fitted))
    files.write("surface.ply", lambda p: write_surface(p, est.model))
    files.write("poses.csv", lambda p: write_poses(p, est.t, est.R, est.p))


def _finish(files: StagedOutputs, report: ExploreReport, so_far, writer, status, message,
            stage) -> ExploreReport:
    """Write report.json (with ``status``, ``message``, ``stage`` and the files of the run)
    and move every completed file into place. ``so_far``: (the exploration's rounds so far,
    the last round's Estimate or None, its samples)."""
    rounds, est, samples = so_far
    if report.exploration is None and stage is not None:
        # stopped while exploring: what was estimated so far, the last round's model on disk
        model_t = None
        if est is not None:
            try:
                _write_estimate(files, est, None, float(rounds[-1].t))
                model_t = float(rounds[-1].t)
            except (OSError, ValueError):  # the failure being reported matters more
                pass
        report = report.replace(exploration=PartialExploration(
            samples=samples, rounds=tuple(r.to_dict() for r in rounds), model_round_t=model_t))
    names = [*files.staged, "report.json"]
    paths = {FILE_KEYS.get(n, Path(n).stem): str(files.out / n) for n in names}
    if writer is not None:
        paths["recording"] = str(writer.path)
    report = report.replace(status=status, message=message, stage=stage, files=paths)
    files.write("report.json", lambda p: write_json(p, report.to_dict()))
    files.commit()
    return report


def explore_simulated(body, rotate_deg, contact_xy=(0.0, 0.0), out_dir="explore_out",
                      cfg: ExploreConfig | None = None, sim_config: SimConfig | None = None,
                      record=None, **kwargs) -> ExploreReport:
    """:func:`run_explore` on the simulator, with ``body`` as the hidden true object.

    Builds the simulator (and the recording, when ``record`` names a file) and the
    controller from the simulator's configuration; other keyword arguments go to
    :func:`run_explore`.
    """
    cfg = (cfg or ExploreConfig()).validate()
    sim_cfg = (sim_config or SimConfig()).replace(grip_force=cfg.grip_force).validate()
    if record is not None and not Path(record).parent.exists():
        raise UsageError(f"--record: directory {Path(record).parent} does not exist")
    check_explore_goal(rotate_deg, contact_xy, sim_cfg.hand)
    true_meta = body.scaled(sim_cfg.object_scale).to_dict()
    control = ControlConfig(grip_force=cfg.grip_force, max_grip_force=3 * cfg.grip_force,
                            rate=sim_cfg.joint_rate, pad_stiffness=sim_cfg.contact.stiffness)
    writer = None
    if record is not None:
        writer = RecordingWriter(record, sim_cfg.hand, object_meta=true_meta, run_meta={
            "source": "dexroll explore (simulator)", "software": f"dexroll {__version__}",
            "seed": sim_cfg.seed, "explore_seconds": cfg.seconds,
            "rotate_deg": np.asarray(rotate_deg, float).tolist(),
            "contact": np.asarray(contact_xy, float).tolist()}, partial=True)
    outcome = {"status": "failed", "message": "stopped before the run ended"}
    try:
        with Simulator(body, sim_cfg, writer=writer) as sim:
            report = run_explore(sim, rotate_deg, contact_xy, out_dir, cfg, control, writer,
                                 seed=sim_cfg.seed, object_meta=true_meta, backend_name="sim",
                                 **kwargs)
        outcome = {"status": "ok"}
        return report
    except KeyboardInterrupt:
        outcome = {"status": "interrupted"}
        raise
    except DexrollError as exc:
        outcome = {"status": "failed", "message": str(exc)}
        raise
    finally:
        if writer is not None:
            writer.close(outcome)


@dataclass(frozen=True)
class FittedPlan:
    """The plan on the fitted model, from the estimated pose at the end of exploration.

    Attributes
    ----------
    plan : Plan
    goal : Goal
        In the estimator's frame (relative to the estimated end orientation).
    options : PlanOptions
        The plan's start (estimated orientation, tactile lower contact) and hand.
    info : ModelPlanInfo or None
        How :func:`~dexroll.explore.planning.plan_on_model` got it (None: the goal is the
        start, the empty plan).
    """

    plan: Plan
    goal: Goal
    options: PlanOptions
    info: ModelPlanInfo | None = None

    def to_dict(self) -> dict:
        """The plan's part of ``report.json["plan"]``: its summary, then how it was got."""
        got = {"planner": "none (the goal is the start)"} if self.info is None \
            else self.info.to_dict()
        return {**self.plan.summary(), **got}


def _plan(est, ex, rotate, goal_xy, hand, seed, plan_seed) -> FittedPlan:
    """The plan on the fitted model of ``est``; ConvergenceError when there is none."""
    R_end = est.R[-1]
    options = PlanOptions.for_hand(hand, R_start=R_end,
                                   start_xy=tuple(float(v) for v in ex.end_xy), seed=seed)
    goal = Goal.from_rotvec_deg(rotate, goal_xy, R_end)
    if goal.is_start(options):  # nothing to do: the empty plan (conventions.md)
        return FittedPlan(Plan.at_start(est.model, options.R_start, options.start_xy), goal,
                          options)
    got = plan_on_model(est.model, goal, options, ex.previous_model, plan_seed)
    return FittedPlan(got.plan, goal, options, got.info)


def _exploration_summary(ex) -> ExplorationSummary:
    est = ex.estimate
    warnings: list = []
    data_s = float(ex.stream.t[-1] - ex.stream.t[0])
    compliance = reported_compliance(est.compliance, warnings)
    return ExplorationSummary(
        seconds=data_s, amplitude_m=ex.amplitude, samples=len(ex.stream),
        keyframes=est.keyframes, contacts=est.contacts, rolled_deg=est.rolled_deg,
        slip_events=ex.slip_events, compliance_m_per_n=compliance,
        model={"shape": est.model.shape, "degree": est.model.degree,
               "convexity": est.model.convexity()},
        drive_seconds=ex.drive_seconds, drive_cpu_seconds=ex.drive_cpu_seconds,
        estimation_seconds=ex.estimation_seconds,
        estimation_cpu_seconds=ex.estimation_cpu_seconds,
        final_estimate_seconds=est.seconds, final_estimate_cpu_seconds=est.cpu_seconds,
        realtime_factor_final_estimate=data_s / max(est.seconds, 1e-9),
        realtime_factor_final_estimate_cpu=data_s / max(est.cpu_seconds, 1e-9),
        rounds=tuple(r.to_dict() for r in ex.rounds), warnings=tuple(warnings))


def _execution_summary(runs) -> ExecutionSummary:
    result = runs[0][1]
    f = result.figures
    return ExecutionSummary(
        status=runs[-1][1].status, message=runs[-1][1].message, mode=f.get("mode"),
        plans_executed=len(runs),
        duration_s=sum(r.figures.get("duration_s", 0.0) for _, r in runs),
        realtime_factor=f.get("realtime_factor"),
        tracking_rms_tactile_mm=f.get("tracking_rms_tactile_mm"),
        tracking_rms_reference_mm=f.get("tracking_rms_reference_mm"),
        scale=result.extra.get("scale"), tare_offset_mm=result.extra.get("tare_offset_mm"),
        max_cone_ratio=max(r.extra.get("max_cone_ratio", 0.0) for _, r in runs))


def _truth_report(report: ExploreReport, runs, backend, rotate, goal_xy, gt0,
                  gt_first) -> ExploreReport:
    """The status, and the reorientation figures against the truth where there is one."""
    status = runs[-1][1].status
    gt1 = backend.ground_truth()
    if gt0 is None or gt1 is None:
        return report.replace(status=status, reorientation={})
    R_goal = exp_so3(np.radians(rotate)) @ quat_to_matrix(gt0.quat_wxyz)
    corrections = report.corrections
    if len(runs) > 1:  # what the first plan alone achieved, on the truth
        first = dataclasses.replace(corrections[0], before_true=_reorientation(
            runs[:1], R_goal, goal_xy, quat_to_matrix(gt_first.quat_wxyz)))
        corrections = (first, *corrections[1:])
    rf = _reorientation(runs, R_goal, goal_xy, quat_to_matrix(gt1.quat_wxyz))
    reached = bool(rf and rf["position_error_mm"] <= POSITION_TARGET_MM
                   and rf["rotation_error_deg"] <= ROTATION_TARGET_DEG and status == "ok")
    return report.replace(status=status, corrections=corrections, reorientation=rf,
                          reached_goal=reached)


def _estimate_line(report: ExploreReport) -> str:
    e = report.exploration
    line = (f"estimated: {len(e.rounds)} rounds, {e.estimation_seconds:.2f} s "
            f"({e.estimation_cpu_seconds:.2f} s CPU) in all; final round "
            f"{e.final_estimate_seconds:.2f} s for {e.seconds:.1f} s of data "
            f"({e.realtime_factor_final_estimate:.1f}x real time); driving "
            f"{e.drive_seconds:.2f} s")
    r = report.reconstruction
    if isinstance(r, ReconstructionFigures):
        line += (f"\n  reconstruction: chamfer {r.chamfer_explored_mm:.3f} mm (explored), "
                 f"F-score@1mm {r.fscore_explored_1mm:.3f}, rotation RMS "
                 f"{r.pose_rotation_rms_deg:.3f} deg, translation RMS "
                 f"{r.pose_translation_rms_mm:.3f} mm")
    elif r is not None:  # the true shape is unknown: the pose figures only
        line += (f"\n  poses: rotation RMS {r.pose_rotation_rms_deg:.3f} deg, translation RMS "
                 f"{r.pose_translation_rms_mm:.3f} mm")
    return line


def _plan_line(p) -> str:
    warm = (f"; warm start from the {p['seed']} ({p['seed_plan_ms']:.0f} ms there)"
            if p.get("warm_start") else "")
    return (f"planned on the fitted model: {p['rows']} rows, {p['duration_s']:.2f} s, "
            f"{p['plan_ms']:.0f} ms{warm}")


def _execution_line(report: ExploreReport) -> str:
    r = report.reorientation or {}
    x = report.execution
    if not r:
        return f"executed ({x.status})"
    verdict = "reached" if report.reached_goal else "MISSED"
    a = report.self_assessment
    own = (f"\n  as the hand estimates it (no truth): position error "
           f"{a.position_error_mm:.3f} mm, rotation error {a.rotation_error_deg:.3f} deg "
           f"({a.seconds:.2f} s)") if a is not None else ""
    return (f"executed ({x.status}): position error {r['position_error_mm']:.3f} mm, "
            f"rotation error {r['rotation_error_deg']:.3f} deg, tracking RMS "
            f"{r['tracking_rms_mm']:.3f} mm (goal {verdict}"
            f" within {POSITION_TARGET_MM:g} mm, {ROTATION_TARGET_DEG:g} deg){own}")
