"""``dexroll dataset``: inspect, validate, synthesize and ship recordings (dataset-format.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dexroll.app.commands.args import (
    add_force_argument,
    add_object_arguments,
    check_outputs,
    positive_float,
    replacing,
    seed_int,
)
from dexroll.app.synth import synth_from_args
from dexroll.datasets import is_valid, validate
from dexroll.datasets.info import describe, format_info
from dexroll.datasets.mcap.scan import McapFormatError
from dexroll.datasets.recover import recover
from dexroll.datasets.sample import write_sample
from dexroll.errors import UsageError

NAME = "dataset"
HELP = ("recordings: info, validate, synth (simulated run), recover (a crashed one), sample "
        "(the shipped dataset)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="dataset_command", metavar="SUBCOMMAND", required=True)
    p = sub.add_parser("info", help="topics, rates, duration, metadata and gaps of a recording")
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(_dataset=_info)

    p = sub.add_parser("validate", help="check a recording against dataset-format.md "
                       "(exit 0 valid, 1 invalid, 2 unreadable)")
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--json", action="store_true", help="print the issues as JSON")
    p.add_argument("--quiet", action="store_true", help="print errors only")
    p.set_defaults(_dataset=_validate)

    p = sub.add_parser("synth", help="simulate an exploratory rolling run and record it")

    add_object_arguments(p, default="ellipsoid")  # without --axes: the sample's 30/25/20 mm
    p.add_argument("--duration", type=positive_float, default=30.0, help="seconds (default 30)")
    p.add_argument("--seed", type=seed_int, default=0, help="random seed (default 0)")
    p.add_argument("--rate", type=positive_float, default=200.0,
                   help="joint/wrench rate, Hz (default 200)")
    p.add_argument("--out", required=True, metavar="RUN.mcap", help="output recording")
    add_force_argument(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(_dataset=_synth)

    p = sub.add_parser("recover", help="rewrite every intact message of a truncated or "
                       "damaged recording into a finalized file (as `mcap recover` does)")
    p.add_argument("src", metavar="IN.mcap", help="the damaged recording (read only)")
    p.add_argument("dst", metavar="OUT.mcap", help="the recovered recording")
    add_force_argument(p)
    p.set_defaults(_dataset=_recover)

    p = sub.add_parser("sample", help="write the shipped sample dataset (an ellipsoid, ~30 s)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.set_defaults(_dataset=_sample)


def run(args: argparse.Namespace) -> int:
    return args._dataset(args)


def _info(args) -> int:


    info = describe(args.file)
    print(json.dumps(info.to_dict(), indent=1) if args.json else format_info(info))
    return 0


def _validate(args) -> int:


    issues = validate(args.file)
    ok = is_valid(issues)
    if args.json:
        print(json.dumps({"file": str(args.file), "valid": ok, "issues": [
            {"severity": i.severity, "code": i.code, "message": i.message, "topic": i.topic}
            for i in issues]}, indent=1))
        return 0 if ok else 1
    shown = [i for i in issues if i.severity == "error" or not args.quiet]
    for i in shown:
        print(f"{args.file}: {i}")
    n_err = sum(i.severity == "error" for i in issues)
    n_warn = len(issues) - n_err
    verdict = "valid" if ok else "INVALID"
    print(f"{args.file}: {verdict} ({n_err} errors, {n_warn} warnings)")
    return 0 if ok else 1


def _synth(args) -> int:

    synth_from_args(args)
    return 0


def _recover(args) -> int:
    if not Path(args.src).is_file():
        raise UsageError(f"{args.src}: " + ("is a directory" if Path(args.src).is_dir()
                                            else "file not found"))
    check_outputs({"OUT.mcap": args.dst}, {"IN.mcap": args.src}, force=args.force)
    try:
        with replacing(args.dst) as tmp:
            res = recover(args.src, tmp)
    except McapFormatError as exc:
        raise UsageError(f"{args.src}: {exc}") from None
    state = "was complete" if res.complete else f"lost: {res.loss or 'nothing'}"
    print(f"recovered {res.messages} messages ({res.seconds:.3f} s) of {args.src} into "
          f"{args.dst} ({state})")
    if res.skipped:
        print(f"  {res.skipped} messages on undeclared channels not written")
    return 0


def _sample(args) -> int:

    path = write_sample(args.out)
    print(f"wrote {path}")
    return 0
