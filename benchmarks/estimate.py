"""Benchmark of ``dexroll estimate``: accuracy and speed against two baselines, same data.

For each dataset (30 s synthetic exploratory rolling from the simulator: the 30/25/20 mm
ellipsoid and a superquadric; and the shipped sample) this runs, in one process:

* dexroll's incremental estimator (iSAM2), timed on one core -> ``realtime_factor``;
* the accuracy reference: gtsam batch Levenberg-Marquardt on the same graph (``batch``);
* the raw baseline: contact points alone, nominal-sphere rolling poses and an open3d Poisson
  surface (``raw_baseline``);
* the planning check: the fitted ``model.json`` is planned with (``dexroll plan --object
  model:...  --rotate 0 0 30``) and the plan executed on the simulator's true object, open
  loop (the joints as written) and closed loop (``plan_execute``).

Then, on streams from an independent generator (:mod:`baselines.support_rolling`: shapes
given by support maps only, none of dexroll's bodies) -- an ellipsoid, a sum of two
ellipsoids, an egg, a capsule, a rounded box, and the ellipsoid with each of three sensor
faults (a 0.05 N tangential force bias, a 5 deg slip in 0.1 s, a 2 s dropout of the
contacts), and the capsule and the rounded box for three times as long (``*_3x``: more data
must never be worse) -- the surface-patch estimator (``patches``) against the global
49-coefficient one (``global``), both iSAM2, same stream, same process, and ``auto``: what
``dexroll estimate`` reports (the global model, or the patches where it does not fit its
contacts; ``estimation.run.estimate_surface``) (``shapes``). ``floor_chamfer_mm`` is the
chamfer of the best degree-6 gauge model of each shape (least squares on the true surface):
the global model's family floor.

Speed (``speed``): ``dataset synth`` recordings at 1 kHz of 30 s and ``--long`` s, each
estimator's (``global``: the default, a fixed-lag smoother of ``EstimatorConfig.lag``
keyframes; ``global_full``: the same graph with every keyframe kept, ``--lag 0``;
``patches``, the patch graph's fixed-lag smoother, ``PatchConfig.lag``; and ``patches_full``:
every keyframe kept, an update every 10, as the patch graph ran before it had a lag) CPU
real-time factor (``realtime_factor_30s``, ``realtime_factor_600s``) and the
ratio of its CPU cost per second of data, long over short (``cost_per_second_ratio_600_30``).

Figures are those of ``docs/evaluation.md`` (one implementation:
:mod:`dexroll.metrics.reconstruction`). ``--json`` prints one object keyed by dataset.

    python benchmarks/estimate.py [--json] [--duration 30] [--quick] [--long 600]
        [--no-speed] [--no-shapes]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import functools  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

TARGETS = {  # figure: (bound, "max" or "min")
    "chamfer_explored_mm": (1.0, "max"),
    "fscore_explored_1mm": (0.9, "min"),
    "pose_rotation_rms_deg": (1.0, "max"),
    "pose_translation_rms_mm": (1.0, "max"),
    "rotation_drift_deg_per_rev": (1.0, "max"),
    "realtime_factor": (5.0, "min"),
    "realtime_factor_cpu": (5.0, "min"),
}
COMPARED = ("chamfer_explored_mm", "pose_rotation_rms_deg", "pose_translation_rms_mm")
OBJECTS = {
    "ellipsoid": ["--object", "ellipsoid", "--axes", "0.03", "0.025", "0.02"],
    "superquadric": ["--object", "superquadric", "--axes", "0.03", "0.025", "0.02",
                     "--exponents", "0.7", "0.7"],
}


def _cli(argv: list[str]) -> int:
    from dexroll.app.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        return main(argv)


def datasets(tmp: Path, duration: float, quick: bool) -> dict[str, tuple[Path, list[str]]]:
    """name -> (recording, the true object's flags)."""
    from dexroll.datasets.sample import sample_path

    out = {}
    for name, flags in OBJECTS.items():
        if quick and name != "ellipsoid":
            continue
        path = tmp / f"{name}.mcap"
        rc = _cli(["dataset", "synth", *flags, "--duration", str(duration), "--seed", "0",
                   "--out", str(path), "--quiet"])
        if rc:
            raise SystemExit(f"dataset synth failed for {name}")
        out[f"synth_{name}_{duration:g}s"] = (path, flags)
    if not quick and sample_path().exists():
        out["sample_ellipsoid"] = (sample_path(), OBJECTS["ellipsoid"])
    return out


def plan_execute(model, flags: list[str], tmp: Path) -> dict:
    """Plan a 30 deg turn about the vertical with the fitted model; execute on the truth."""
    from dexroll.geometry import save_model

    model_path, plan = tmp / "model.json", tmp / "plan.csv"
    save_model(model, model_path)
    if _cli(["plan", "--object", f"model:{model_path}", "--rotate", "0", "0", "30",
             "--out", str(plan), "--quiet"]):
        return {"planned": False}
    out = {"planned": True}
    for mode, extra in (("open_loop", ["--open-loop"]), ("closed_loop", [])):
        rep = tmp / f"{mode}.json"
        rc = _cli(["execute", "--plan", str(plan), *flags, "--report", str(rep), "--quiet",
                   *extra])
        r = json.loads(rep.read_text()) if rep.exists() else {}
        out[mode] = {"ok": rc == 0, "position_error_mm": r.get("position_error_mm"),
                     "rotation_error_deg": r.get("rotation_error_deg")}
    return out


def run_dataset(path: Path, flags: list[str], tmp: Path) -> dict:
    from baselines.odometry import raw_baseline
    from dexroll.datasets import load_recording
    from dexroll.estimation.estimator import estimate
    from dexroll.estimation.io import stream_from_recording
    from dexroll.estimation.run import truth_figures
    from dexroll.metrics.reconstruction import reconstruction_figures

    stream, truth = stream_from_recording(load_recording(path))
    duration = float(stream.t[-1] - stream.t[0])
    inc = estimate(stream)
    res = truth_figures(inc, stream, truth).to_dict()
    res["realtime_factor"] = duration / inc.seconds
    res["seconds"] = inc.seconds
    res["realtime_factor_cpu"] = duration / inc.cpu_seconds
    res["duration_s"] = duration
    res["compliance_m_per_n"] = inc.compliance
    res["convexity"] = inc.model.convexity()
    bat = estimate(stream, batch=True)
    res["batch"] = truth_figures(bat, stream, truth).to_dict()
    res["batch"]["seconds"] = bat.seconds
    res["batch"]["realtime_factor"] = duration / bat.seconds
    res["batch"]["realtime_factor_cpu"] = duration / bat.cpu_seconds
    raw = raw_baseline(stream)
    contacts = np.stack([stream.upper, stream.lower], axis=1)
    res["raw_baseline"] = reconstruction_figures((raw["vertices"], raw["faces"]), raw["R"],
                                                 raw["p"], truth.body, truth.R, truth.p,
                                                 contacts).to_dict()
    res["raw_baseline"]["seconds"] = raw["seconds"]
    res["within_10pct_of_batch"] = {
        k: bool(res[k] <= 1.1 * res["batch"][k] + 1e-3) for k in COMPARED}
    res["better_than_raw"] = {k: bool(res[k] < res["raw_baseline"][k]) for k in COMPARED}
    res["plan_execute"] = plan_execute(inc.model, flags, tmp)
    return res


SHAPE_CASES = {  # case: (shape, fault keywords of baselines.support_rolling.roll, duration
    # in units of --duration; the *_3x cases: more data must never be worse)
    "ellipsoid": ("ellipsoid", {}, 1),
    "sum_of_ellipsoids": ("sum_of_ellipsoids", {}, 1),
    "egg": ("egg", {}, 1),
    "capsule": ("capsule", {}, 1),
    "rounded_box": ("rounded_box", {}, 1),
    "ellipsoid_force_bias_0.05N": ("ellipsoid", {"force_bias": (0.05, 0.0, 0.0)}, 1),
    "ellipsoid_slip_5deg": ("ellipsoid", {"slip": (12.0, np.radians(5.0), 0.1)}, 1),
    "ellipsoid_dropout_2s": ("ellipsoid", {"dropout": (12.0, 2.0)}, 1),
    "capsule_3x": ("capsule", {}, 3),
    "rounded_box_3x": ("rounded_box", {}, 3),
}
SHAPE_FIGURES = ("chamfer_mm", "chamfer_explored_mm", "fscore_1mm", "pose_rotation_rms_deg",
                 "pose_translation_rms_mm")


def gauge_floor_chamfer(mesh, degree: int = 6, count: int = 3000) -> float:
    """Chamfer (mm) of the degree-``degree`` gauge model fitted to the true surface itself:
    ``Phi = 1`` at the points and ``grad Phi`` along the normals, least squares (distance-
    and angle-scaled rows, refit twice with the current ``|grad Phi|``)."""
    from dexroll.geometry.fitted_model import GaugeModel, gauge_jet, sphere_coefficients
    from dexroll.metrics.reconstruction import chamfer_mm, sample_mesh, sample_surface

    ref = sample_mesh(*mesh, count=count, seed=3)
    x, n = ref.points, ref.normals
    r0 = float(np.median(np.linalg.norm(x, axis=1)))
    theta = sphere_coefficients(degree, r0)
    for _ in range(3):
        _, grad, _, basis, basis_grad = gauge_jet(x, theta, degree, with_basis=True)
        gn = np.linalg.norm(grad, axis=1)
        P = np.eye(3) - n[:, :, None] * n[:, None, :]
        An = (np.einsum("nij,npj->nip", P, basis_grad) / gn[:, None, None] * 0.01).reshape(
            -1, len(theta))
        A = np.vstack([basis / gn[:, None], An])
        b = np.concatenate([1.0 / gn, np.zeros(len(An))])
        theta = np.linalg.lstsq(A, b, rcond=None)[0]
    est = sample_surface(GaugeModel(degree, theta), 20000, 0)
    return chamfer_mm(est, sample_mesh(*mesh, count=20000, seed=1))


def run_shape(shape: str, fault: dict, duration: float) -> dict:
    """The estimators on one independently generated stream (module docstring)."""
    from baselines.support_rolling import SHAPES, roll, support_mesh
    from dexroll.estimation.estimator import EstimatorConfig, estimate
    from dexroll.estimation.patch_estimator import estimate_patches
    from dexroll.estimation.quality import fit_residual_mm
    from dexroll.estimation.run import estimate_surface
    from dexroll.estimation.stream import TactileStream
    from dexroll.metrics.reconstruction import reconstruction_figures

    def auto(stream):  # what `dexroll estimate` runs (--surface auto)
        return estimate_surface(stream, EstimatorConfig()).estimate

    t, q, lower, upper, grip, R, p = roll(SHAPES[shape], duration=duration, **fault)
    stream = TactileStream(t, q, lower, upper, grip, sensor_offset=0.01)  # roll()'s sensor
    mesh = support_mesh(SHAPES[shape])
    contacts = np.stack([upper, lower], axis=1)
    out = {"shape": shape, "fault": {k: np.asarray(v).tolist() for k, v in fault.items()},
           "duration_s": float(t[-1])}
    for name, run in (("global", estimate), ("patches", estimate_patches), ("auto", auto)):
        try:
            est = run(stream)
            fig = reconstruction_figures(est.model, est.R, est.p, mesh, R, p,
                                         contacts).to_dict()
            res = {k: fig[k] for k in SHAPE_FIGURES}
            res["fit_residual_mm"] = fit_residual_mm(est, stream)
            res["convexity"] = est.model.convexity()
            res["cpu_seconds"] = est.cpu_seconds
            res["failed"] = False
        except (ValueError, RuntimeError) as exc:  # a blown-up model cannot even be sampled
            res = {k: float("nan") for k in SHAPE_FIGURES}
            res.update(failed=True, reason=str(exc).splitlines()[0])
        out[name] = res
    if not fault:
        out["floor_chamfer_mm"] = gauge_floor_chamfer(mesh)
        for name in ("global", "patches", "auto"):
            out[name]["within_2x_floor"] = bool(
                out[name]["chamfer_mm"] <= 2 * out["floor_chamfer_mm"])
    out["patches_over_global"] = {
        k: out["patches"][k] / out["global"][k] if out["global"][k] else float("nan")
        for k in ("chamfer_mm", "pose_rotation_rms_deg", "pose_translation_rms_mm")}
    return out


def speed(tmp: Path, long: float) -> dict:
    """CPU real-time factors of the estimators on 1 kHz ``dataset synth`` recordings."""
    from dexroll.datasets import load_recording
    from dexroll.estimation.estimator import EstimatorConfig, estimate
    from dexroll.estimation.io import stream_from_recording
    from dexroll.estimation.patch_estimator import PatchConfig, estimate_patches

    full = functools.partial(estimate, cfg=EstimatorConfig(lag=0))
    patches_full = functools.partial(estimate_patches, pcfg=PatchConfig(lag=0, update_every=10))
    runs = (("global", estimate), ("global_full", full), ("patches", estimate_patches),
            ("patches_full", patches_full))
    cpu = {name: {} for name, _ in runs}
    for duration in (30.0, long):
        path = tmp / f"speed_{duration:g}.mcap"
        if _cli(["dataset", "synth", *OBJECTS["ellipsoid"], "--duration", str(duration),
                 "--rate", "1000", "--seed", "1", "--out", str(path), "--quiet"]):
            raise SystemExit("dataset synth failed for the speed recordings")
        stream, _ = stream_from_recording(load_recording(path))
        data = float(stream.t[-1] - stream.t[0])
        if duration == 30.0:  # compile (or load) every kernel first: not a cost of the data
            head = dataclasses.replace(stream, **{f: getattr(stream, f)[:5000] for f in (
                "t", "q", "lower", "upper", "grip") if getattr(stream, f) is not None})
            for _, run in runs:
                run(head)
        for name, run in runs:
            cpu[name][duration] = (data, run(stream).cpu_seconds)
        path.unlink()
    out = {}
    for name, c in cpu.items():
        (d30, c30), (dl, cl) = c[30.0], c[long]
        out[name] = {"realtime_factor_30s": d30 / c30, "realtime_factor_600s": dl / cl,
                     "cost_per_second_ratio_600_30": (cl / dl) / (c30 / d30),
                     "long_duration_s": dl, "cpu_seconds_30s": c30, "cpu_seconds_long": cl}
    out.update(out["patches"])  # the keys at the top level: the patch estimator's
    return out


def _fmt(v) -> str:
    return f"{v:8.3f}" if isinstance(v, float) else f"{v!s:>8}"


def shapes_report(shapes: dict) -> list[str]:
    lines = ["== shapes and faults (independent generator; iSAM2, global vs patches; auto:"
             " what dexroll estimate reports)",
             f"  {'case':28s} {'floor':>7s} | {'chamfer':>8s} {'rot deg':>8s} {'trans mm':>8s}"
             f" (global) | {'chamfer':>8s} {'rot deg':>8s} {'trans mm':>8s} (patches) | "
             f"{'chamfer':>8s} (auto)"]
    for case, r in shapes.items():
        g, p = r["global"], r["patches"]
        lines.append(f"  {case:28s} {_fmt(r.get('floor_chamfer_mm', float('nan')))[1:]} | "
                     f"{_fmt(g['chamfer_mm'])} {_fmt(g['pose_rotation_rms_deg'])} "
                     f"{_fmt(g['pose_translation_rms_mm'])}          | "
                     f"{_fmt(p['chamfer_mm'])} {_fmt(p['pose_rotation_rms_deg'])} "
                     f"{_fmt(p['pose_translation_rms_mm'])}           | "
                     f"{_fmt(r['auto']['chamfer_mm'])}")
    return lines


def speed_report(sp: dict) -> list[str]:
    lines = ["== speed (CPU, 1 kHz dataset synth recordings)"]
    for name in ("global", "global_full", "patches", "patches_full"):
        s = sp[name]
        lines.append(f"  {name:10s} realtime_factor_30s {s['realtime_factor_30s']:.1f}, "
                     f"realtime_factor_{s['long_duration_s']:.0f}s "
                     f"{s['realtime_factor_600s']:.1f}, cost per second long/30 s "
                     f"{s['cost_per_second_ratio_600_30']:.2f}  (targets >= 50, within 1.2)")
    return lines


def report(results: dict) -> str:
    lines = []
    for name, r in results.items():
        if name == "shapes":
            lines += shapes_report(r)
            continue
        if name == "speed":
            lines += speed_report(r)
            continue
        if not isinstance(r, dict):
            continue
        lines.append(f"== {name}: {r['duration_s']:.1f} s, incremental {r['seconds']:.2f} s "
                     f"({r['realtime_factor']:.1f}x real time; "
                     f"{r['realtime_factor_cpu']:.1f}x in CPU time), batch "
                     f"{r['batch']['seconds']:.2f} s")
        lines.append(f"  {'figure':28s} {'iSAM2':>8s} {'batch':>8s} {'raw':>8s} "
                     f"{'iSAM2/batch':>11s}  target")
        for k in ("accuracy_mm", "chamfer_mm", "chamfer_explored_mm", "fscore_1mm",
                  "fscore_explored_1mm", "coverage", "pose_rotation_rms_deg",
                  "pose_translation_rms_mm", "rotation_drift_deg_per_rev", "realtime_factor",
                  "realtime_factor_cpu"):
            b = r["batch"].get(k)
            ratio = f"{r[k] / b:11.2f}" if b else " " * 11
            tgt = ""
            if k in TARGETS:
                bound, kind = TARGETS[k]
                ok = r[k] <= bound if kind == "max" else r[k] >= bound
                tgt = f"{'<=' if kind == 'max' else '>='} {bound:g} {'ok' if ok else 'MISSED'}"
            lines.append(f"  {k:28s} {_fmt(r[k])} {_fmt(b)} "
                         f"{_fmt(r['raw_baseline'].get(k, float('nan')))} {ratio}  {tgt}")
        pe = r["plan_execute"]
        for mode, label in (("closed_loop", "closed loop: dexroll execute's default"),
                            ("open_loop", "open loop: the joints as written")):
            if mode in pe and pe[mode]["position_error_mm"] is not None:
                m = pe[mode]
                ok = m["position_error_mm"] <= 1.0 and m["rotation_error_deg"] <= 2.0
                lines.append(f"  fitted model plan -> execute on the truth ({label}): position "
                             f"{m['position_error_mm']:.3f} mm, rotation "
                             f"{m['rotation_error_deg']:.3f} deg  (<= 1 mm, 2 deg "
                             f"{'ok' if ok else 'MISSED'})")
        if not pe.get("planned"):
            lines.append("  fitted model: planning FAILED")
        lines.append(f"  within 10% of batch: {r['within_10pct_of_batch']}; better than raw: "
                     f"{r['better_than_raw']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--duration", type=float, default=30.0, help="seconds per synthetic run")
    ap.add_argument("--quick", action="store_true", help="the synthetic ellipsoid only")
    ap.add_argument("--long", type=float, default=600.0,
                    help="seconds of the long speed recording (default 600)")
    ap.add_argument("--no-speed", action="store_true", help="skip the speed recordings")
    ap.add_argument("--no-shapes", action="store_true", help="skip the shapes and faults")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        results = {}
        for name, (path, flags) in datasets(tmp, args.duration, args.quick).items():
            print(f"running {name} ...", file=sys.stderr)
            work = tmp / name
            work.mkdir()
            results[name] = run_dataset(path, flags, work)
        if not args.no_shapes:
            results["shapes"] = {}
            for case, (shape, fault, factor) in SHAPE_CASES.items():
                print(f"running shape {case} ...", file=sys.stderr)
                results["shapes"][case] = run_shape(shape, fault, args.duration * factor)
        if not args.no_speed:
            print(f"running speed (30 s and {args.long:g} s at 1 kHz) ...", file=sys.stderr)
            sp = speed(tmp, args.long)
            results["speed"] = sp
            for key in ("realtime_factor_30s", "realtime_factor_600s",
                        "cost_per_second_ratio_600_30"):
                results[key] = sp[key]
    if args.json:
        from dexroll.estimation.io import json_finite

        print(json.dumps(json_finite(results), indent=2))
    else:
        print(report(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
