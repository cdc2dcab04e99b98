"""``dexroll hw``: the physical rig (``docs/hardware.md``); and the hardware paths of
``dexroll execute --backend hardware`` and ``dexroll explore --backend hardware``.

``dexroll hw check --rig RIG.toml [--seconds S] [--json]`` pings every servo, reads the joints
and streams the F/T for S seconds, without moving anything. A missing device, a wrong model
or an unreachable F/T box: one line, exit 1; a malformed rig file: one line naming the key,
exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexroll import __version__
from dexroll.app.commands.args import (
    check_out_dir,
    check_outputs,
    keep_partial,
    partial_path,
    positive_float,
    replacing,
)
from dexroll.datasets import RecordingWriter
from dexroll.errors import DexrollError, UsageError
from dexroll.estimation.io import json_finite
from dexroll.explore.exploration import ExploreConfig
from dexroll.explore.loop import check_explore_goal, run_explore
from dexroll.geometry import body_from_args
from dexroll.hardware.drivers.backend import HardwareBackend
from dexroll.hardware.drivers.check import hw_check
from dexroll.hardware.drivers.faults import DeviceFault, RigInterrupted
from dexroll.hardware.drivers.rig import load_rig
from dexroll.hardware.drivers.session import (
    check_plan_fits,
    control_config,
    execute_on_rig,
    grasp_unknown,
    install_stop_handlers,
    retime_plan,
)
from dexroll.hardware.execution import ROTATION_NOT_JUDGED, ExecutionError, judge_result
from dexroll.kinematics.hand import grasp_width
from dexroll.planning.goals import PlanOptions, check_object
from dexroll.planning.plan import read_plan_csv

NAME = "hw"
HELP = "the physical rig: bring-up check (hw check)"


@dataclass(frozen=True)
class HardwareExecuteReport:
    """``--report`` of ``dexroll execute --backend hardware``: how a run on the rig ended.

    A run that ended (ok, stopped, missed its goal) has ``figures``; one that a device fault
    or a stop signal cut short has none, only its ``status``, ``message`` and ``loop``.

    Attributes
    ----------
    plan, rig : str
        The plan file and the rig file.
    status : str
        ``ok``, an execution status (``slip``, ``missed_goal``, ...), ``fault`` or
        ``interrupted``.
    message : str
    figures : dict or None
        The run's figures (:class:`~dexroll.hardware.execution.ExecutionResult`), tactile
        estimates: the report's keys after ``rig``, in their order.
    extra : dict or None
        The run's diagnostics.
    tolerance_deg, tolerance_mm : float or None
        The goal's tolerance the run was judged with.
    time_scale : float or None
        How much slower than planned the rig ran the plan (None: the run raised before).
    loop : dict or None
        The control loop's figures (:class:`~dexroll.hardware.drivers.backend.LoopStats`).
    motors : list of dict or None
    """

    plan: str
    rig: str
    status: str
    message: str
    figures: dict | None = None
    extra: dict | None = None
    tolerance_deg: float | None = None
    tolerance_mm: float | None = None
    time_scale: float | None = None
    loop: dict | None = None
    motors: list | None = None

    def to_dict(self) -> dict:
        out = {"plan": self.plan, "backend": "hardware", "rig": self.rig}
        if self.figures is None:  # cut short: no figures
            out.update(status=self.status, message=self.message, loop=self.loop)
            return out
        # no ground truth on the rig: the rotation is never judged, whatever the figures say
        out.update(self.figures, status=self.status, message=self.message, extra=self.extra,
                   rotation_judged=False, tolerance_deg=self.tolerance_deg,
                   tolerance_mm=self.tolerance_mm)
        if self.time_scale is not None:
            out.update(time_scale=self.time_scale, loop=self.loop, motors=self.motors)
        return out

    def write(self, path) -> None:
        """The report as JSON at ``path`` (replacing it whole)."""
        with replacing(path) as tmp:
            tmp.write_text(json.dumps(self.to_dict(), indent=2, default=float) + "\n")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="hw_command", metavar="ACTION",
                                parser_class=type(parser))
    check = sub.add_parser("check", help="ping the servos, read the joints, stream the F/T",
                           description="ping the servos, read the joints, stream the F/T "
                                       "(never moves the hand)")
    check.add_argument("--rig", required=True, metavar="RIG.toml", help="rig file")
    check.add_argument("--seconds", type=positive_float, default=1.0, metavar="S",
                       help="seconds of F/T streaming (default: %(default)s)")
    check.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:


    if getattr(args, "hw_command", None) != "check":
        raise UsageError("give an action: dexroll hw check --rig RIG.toml")
    rig = load_rig(args.rig)
    report = hw_check(rig, args.seconds)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print("\n".join(report.lines()))
    return 0


def add_rig_argument(parser: argparse.ArgumentParser) -> None:
    """``--rig`` for the commands that take ``--backend hardware``."""
    parser.add_argument("--rig", metavar="RIG.toml",
                        help="rig file of the physical hand (with --backend hardware)")


def run_execute_hardware(args: argparse.Namespace) -> int:
    """``dexroll execute --backend hardware``: the plan on the rig (docs/hardware.md)."""



    if not args.rig:
        raise UsageError("--backend hardware needs --rig RIG.toml")
    if args.open_loop:
        raise UsageError("--open-loop is for the simulator; the rig always tracks closed loop")
    if args.sim_config or args.realtime:
        raise UsageError("--sim-config and --realtime are for the simulator, not the rig")
    rig = load_rig(args.rig)
    body = body_from_args(args)
    plan = read_plan_csv(args.plan)
    if np.max(np.abs(plan.q[0, 1:])) > 1e-6:
        raise UsageError(f"{args.plan}: a plan must start at q2 = q3 = 0 (conventions.md)")
    check_object(body, PlanOptions.for_hand(rig.hand, R_start=plan.R[0],
                                            start_xy=tuple(plan.lower_xy[0])))
    width = float(grasp_width(body, plan.R[0][None])[0])
    if abs(width - plan.q[0, 0]) > 0.1 * width:
        raise UsageError(f"{args.plan}: planned start width {plan.q[0, 0] * 1e3:.1f} mm does "
                         f"not match the object ({width * 1e3:.1f} mm): wrong --object?")
    control_config(rig, args.grip_force)
    check_plan_fits(rig, plan, 0.01)
    if args.record and not Path(args.record).parent.exists():
        raise UsageError(f"--record: directory {Path(args.record).parent} does not exist")

    stop = threading.Event()
    restore = install_stop_handlers(stop)
    backend = writer = run = error = None
    outcome = {"status": "failed", "message": "stopped before the run ended"}
    try:
        backend = HardwareBackend(rig, stop)
        if args.record:
            # under a temporary name until finalized (a killed process leaves no torn file)
            writer = RecordingWriter(
                partial_path(args.record), rig.hand, epoch_ns=backend.epoch_ns,
                run_meta={"source": "dexroll execute (hardware)", "software": __version__,
                          "plan": str(args.plan), "mode": "closed_loop",
                          "clock": "system", "rig": rig.to_dict(),
                          "motors": [m.to_dict() for m in backend.motors]})
            backend.writer = writer
        try:
            run = execute_on_rig(backend, plan, body, args.grip_force, writer,
                                 progress=not args.quiet)
            result = run.result
        except ExecutionError as exc:
            error, result = exc, exc.result
        if stop.is_set():
            raise RigInterrupted("interrupted: motion stopped, torque on, object held")
        # the rig has no ground truth: the position is judged on the tactile estimate, the
        # rotation is not judged at all (and the output says so)
        result = judge_result(result, args.tolerance_deg, args.tolerance_mm)
        if error is None and result.status == "missed_goal":
            error = DexrollError(result.message)
        outcome = ({"status": "ok", "rotation_judged": False} if error is None else
                   {"status": "failed", "reason": result.status, "message": str(error)})
    except (DeviceFault, RigInterrupted) as exc:
        outcome = {"status": "interrupted" if isinstance(exc, RigInterrupted) else "fault",
                   "message": str(exc)}
        if args.report:
            HardwareExecuteReport(str(args.plan), str(args.rig), outcome["status"],
                                  outcome["message"],
                                  loop=backend.stats().to_dict() if backend else None,
                                  ).write(args.report)
        raise
    except KeyboardInterrupt:
        outcome = {"status": "interrupted"}
        raise
    finally:
        if backend is not None:
            backend.close()
        if writer is not None:
            writer.close(outcome)
            if writer.message_count == 0:  # failed before the run began: nothing to keep
                writer.path.unlink(missing_ok=True)
            else:  # finalized, its outcome in dexroll.run: kept, failed or not (evidence)
                keep_partial(writer.path, args.record)
        restore()
    f = result.figures
    if result.status == "ok":
        print(f"executed {args.plan} on the rig ({f['duration_s']:.2f} s, plan time-scaled "
              f"x{run.time_scale:.2f}, {run.loop['rate_hz']:.0f} cycles/s): the lower contact "
              f"within {args.tolerance_mm:g} mm of the goal (tactile estimate); "
              f"{ROTATION_NOT_JUDGED}")
    elif result.status == "missed_goal":
        print(f"MISSED THE GOAL {args.plan}: {result.message}")
    else:
        print(f"STOPPED {args.plan}: {result.message}")
    print(f"  tactile estimate: position error {f.get('position_error_mm', float('nan')):.3f} "
          f"mm, tracking RMS {_fmt(f.get('tracking_rms_tactile_mm'))} mm")
    if args.report:
        HardwareExecuteReport(
            str(args.plan), str(args.rig), f.get("status", result.status), result.message,
            figures=f, extra=result.extra, tolerance_deg=args.tolerance_deg,
            tolerance_mm=args.tolerance_mm, time_scale=None if run is None else run.time_scale,
            loop=None if run is None else run.loop, motors=None if run is None else run.motors,
        ).write(args.report)
    if args.record:
        print(f"  recorded {args.record} ({writer.message_count} messages)")
    if error is not None:
        raise error
    return 0


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def run_explore_hardware(args: argparse.Namespace) -> int:
    """``dexroll explore --backend hardware``: the unknown-object loop on the rig.

    The user has placed the object on the lower finger near its centre, the hand open. The
    rig grasps it (tare, q2 = q3 = 0, close to the grip force), then exploration, estimation,
    planning and execution run as on the simulator, without ground truth.
    """


    if not args.rig:
        raise UsageError("--backend hardware needs --rig RIG.toml")
    if args.object is not None:
        raise UsageError("--object is the simulator's true object; the rig has the real one")
    if args.sim_config:
        raise UsageError("--sim-config is for the simulator, not the rig")
    if args.corrections < 0:
        raise UsageError(f"--corrections must be >= 0, got {args.corrections}")
    rig = load_rig(args.rig)
    control_config(rig, args.grip_force)
    if args.record and not Path(args.record).parent.exists():
        raise UsageError(f"--record: directory {Path(args.record).parent} does not exist")
    check_out_dir(args.out)
    check_outputs({"--record": args.record}, {"--rig": args.rig}, force=args.force)
    check_explore_goal(args.rotate, args.contact, rig.hand)  # before anything moves
    seed = 0 if args.seed is None else args.seed
    # the estimator runs only while the hand holds still (the rounds, the end), never between
    # two control cycles of the rolling hand: its hand-overs take 0.1-1 s on a loaded host
    cfg = ExploreConfig(seconds=args.explore_seconds, seed=seed, grip_force=args.grip_force,
                        estimate_every=args.estimate_every, feed_every=0.0).validate()
    log = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    stop = threading.Event()
    restore = install_stop_handlers(stop)
    backend = writer = None
    outcome = {"status": "failed", "message": "stopped before the run ended"}
    try:
        backend = HardwareBackend(rig, stop)
        if args.record:
            writer = RecordingWriter(
                args.record, rig.hand, epoch_ns=backend.epoch_ns, partial=True,
                run_meta={"source": "dexroll explore (hardware)", "software": __version__,
                          "clock": "system", "seed": seed, "rig": rig.to_dict(),
                          "motors": [m.to_dict() for m in backend.motors],
                          "explore_seconds": cfg.seconds, "rotate_deg": list(args.rotate),
                          "contact": list(args.contact)})
            backend.writer = writer

        def prepare(plan):
            return retime_plan(plan, backend.v_max, rig.safety.velocity_margin)[0]

        def check_stop() -> None:
            # a signal while nothing moved (estimating, planning): stop the run there
            if stop.is_set():
                backend.halt()
                raise RigInterrupted("interrupted: motion stopped, torque on, object held")

        report = run_explore(backend, args.rotate, args.contact, args.out, cfg,
                             control_config(rig, args.grip_force), writer,
                             plan_seed=args.plan_seed, corrections=args.corrections, seed=seed,
                             object_meta=None, backend_name="hardware", prepare_plan=prepare,
                             progress=not args.quiet, log=log,
                             start=lambda: grasp_unknown(backend, args.grip_force),
                             check_stop=check_stop)
        outcome = {"status": "ok"}
    except RigInterrupted as exc:
        outcome = {"status": "interrupted", "message": str(exc)}
        raise
    except DeviceFault as exc:
        outcome = {"status": "fault", "message": str(exc)}
        raise
    except ExecutionError as exc:
        outcome = {"status": "failed", "reason": exc.result.status, "message": str(exc)}
        raise
    except DexrollError as exc:
        outcome = {"status": "failed", "message": str(exc)}
        raise
    except KeyboardInterrupt:  # a second Ctrl-C (the first only asks the driver to stop)
        outcome = {"status": "interrupted", "message": "interrupted (Ctrl-C)"}
        raise
    finally:
        if backend is not None:
            if writer is not None:
                outcome["loop"] = backend.stats().to_dict()
            backend.close()
        if writer is not None:
            writer.close(outcome)
        restore()
    if args.json:
        print(json.dumps(json_finite(report.to_dict())))
    else:
        print(f"wrote {args.out}/model.json, surface.ply, poses.csv, plan.csv, report.json")
    return 0
