"""``dexroll estimate``: shape and pose of an unknown object from a recording."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from dexroll.app.commands.args import check_out_dir, check_outputs, replacing, replacing_dir
from dexroll.errors import ConvergenceError, UsageError
from dexroll.estimation.estimator import EstimatorConfig
from dexroll.estimation.run import SURFACES, run_estimate
from dexroll.viz.estimate import log_rerun, plot_estimate

NAME = "estimate"
HELP = "estimate the object's shape and poses from a recording (gtsam, iSAM2 or batch)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="RECORDING.mcap")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory: surface.ply, contacts.ply, poses.csv, model.json, "
                        "report.json")
    parser.add_argument("--batch", action="store_true",
                        help="Levenberg-Marquardt over the whole recording (default: iSAM2)")
    parser.add_argument("--surface", choices=SURFACES, default="auto",
                        help="surface representation: one global gauge model, local surface "
                        "patches, or auto: the global model unless it does not fit its "
                        "contacts and the patches fit them better (default: auto; "
                        "docs/estimation.md)")
    parser.add_argument("--lag", type=int, default=EstimatorConfig.lag, metavar="K",
                        help="iSAM2 as a fixed-lag smoother over the last K keyframes, then "
                        "Gauss-Newton steps on the whole graph, so the cost per second of "
                        "data does not grow with the recording; 0: every keyframe stays "
                        "(a recording with a wrench dropout always gets 0) "
                        f"(default: {EstimatorConfig.lag}; docs/estimation.md)")
    parser.add_argument("--rerun", metavar="OUT.rrd", help="also write a rerun recording")
    parser.add_argument("--plot", metavar="DIR", help="also write summary plots")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:

    out = Path(args.out)
    if args.lag != EstimatorConfig.lag and (args.batch or args.surface == "patches"):
        raise UsageError("--lag is for the online global estimator (not with --batch or "
                         "--surface patches)")
    try:
        cfg = EstimatorConfig(lag=args.lag)
    except ValueError as exc:
        raise UsageError(f"--lag {args.lag}: {exc}") from None
    check_out_dir(args.out)
    if args.plot:
        check_out_dir(args.plot, "--plot")
    check_outputs({"--rerun": args.rerun}, {"RECORDING.mcap": args.recording},
                  overwrite_ok=("--rerun",))
    # every output is written under a temporary name and moved into place when all of them
    # are complete: a failure (or Ctrl-C) leaves no partial directory, figure or log behind
    failure = None
    with contextlib.ExitStack() as stack:
        tmp_out = stack.enter_context(replacing_dir(out))
        try:
            run_ = run_estimate(args.recording, tmp_out, batch=args.batch,
                                progress=not args.quiet, cfg=cfg,
                                surface=args.surface)
        except ConvergenceError as exc:
            # an estimate that does not fit its contacts: every file, the report saying so
            # included, is written; they are kept (and the message names their real place)
            failure = ConvergenceError(str(exc).replace(str(tmp_out), str(out)), exc.residual)
        if failure is None:
            if args.rerun:
                log_rerun(stack.enter_context(replacing(args.rerun)), run_.estimate,
                          run_.stream, run_.truth)
            if args.plot:
                same = Path(args.plot).resolve() == out.resolve()
                tmp_plot = tmp_out if same else stack.enter_context(replacing_dir(args.plot))
                plot_estimate(tmp_plot, run_.estimate, run_.stream, run_.truth)
    if failure is not None:
        raise failure
    report = run_.report
    line = (f"estimated {report['duration_s']:.1f} s ({report['mode']}, "
            f"{report['keyframes']} keyframes) in {report['seconds']:.2f} s "
            f"({report['realtime_factor']:.1f}x real time); rolled "
            f"{report['observability']['rolled_deg']:.0f} deg")
    print(line)
    if "chamfer_mm" in report:
        print(f"chamfer {report['chamfer_mm']:.3f} mm, F-score@1mm {report['fscore_1mm']:.3f}, "
              f"coverage {report['coverage']:.2f}, rotation RMS "
              f"{report['pose_rotation_rms_deg']:.3f} deg, translation RMS "
              f"{report['pose_translation_rms_mm']:.3f} mm")
    elif "pose_rotation_rms_deg" in report:
        print(f"rotation RMS {report['pose_rotation_rms_deg']:.3f} deg, translation RMS "
              f"{report['pose_translation_rms_mm']:.3f} mm")
    print(f"wrote {out}/surface.ply, contacts.ply, poses.csv, model.json, report.json")
    return 0
