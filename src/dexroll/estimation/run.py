"""One estimation run: a recording in, the files of ``conventions.md`` out (dexroll estimate)."""

from __future__ import annotations

import dataclasses
import sys
import warnings as pywarnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexroll.datasets import load_recording
from dexroll.errors import ConvergenceError
from dexroll.estimation.estimator import Estimate, EstimatorConfig, estimate
from dexroll.estimation.io import (
    contact_cloud,
    stream_from_recording,
    write_contacts,
    write_json,
    write_poses,
    write_surface,
)
from dexroll.estimation.patch_estimator import estimate_patches
from dexroll.estimation.quality import FIT_FAIL_MM, fit_residual_mm, width_residual_mm
from dexroll.estimation.stream import GroundTruth, TactileStream
from dexroll.geometry import save_model
from dexroll.geometry.body import fibonacci_directions
from dexroll.metrics.reconstruction import (
    PoseFigures,
    ReconstructionFigures,
    near_points,
    pose_figures,
    reconstruction_figures,
)

MIN_ROLL_DEG = 20.0  # below this the object "barely moved"
POOR_FIT_SIGMA = 3.0  # a residual over this many sigma of the sensor noise is a poor fit


def reported_compliance(compliance: float, warnings: list) -> float:
    """The pad compliance for a report, m/N: a negative estimate (pads cannot stretch) is
    not observable from the run; it is reported as 0 with a warning appended."""
    if compliance >= 0:
        return float(compliance)
    warnings.append(f"the pad compliance estimate is negative ({compliance:.3g} m/N): not "
                    "observable from this run, reported as 0")
    return 0.0


@dataclass(frozen=True)
class Observability:
    """What a run could observe (``report.json["observability"]``).

    Attributes
    ----------
    rolled_deg : float
        The estimated angle rolled, deg.
    normals_touched : float
        Fraction of the directions in O within 15 deg of a contact normal, in [0, 1].
    contact_samples : int
        Samples with both contacts sensed.
    """

    rolled_deg: float
    normals_touched: float
    contact_samples: int

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def observability(est: Estimate, stream: TactileStream, count: int = 600) -> Observability:
    """What the run could observe: the angle rolled and the object normals touched.

    ``normals_touched`` is the fraction of directions (in the estimated O) within 15 degrees
    of a contact normal (not evaluation.md's ``coverage``, which needs the true surface):
    only there is the surface measured; elsewhere it is the prior's smooth extrapolation.
    Rotation about B's vertical is never sensed directly: it follows from the no-spin contact
    model.
    """

    ok = stream.valid
    zO = est.R[ok, 2, :]  # R^T e_z: the upper finger normal in O
    normals = np.concatenate([zO, -zO])
    dirs = fibonacci_directions(count)
    cover = near_points(dirs, normals, 2 * np.sin(np.radians(15) / 2)).mean() if ok.any() else 0.0
    return Observability(est.rolled_deg, float(cover), int(ok.sum()))


def truth_figures(est: Estimate, stream: TactileStream,
                  truth: GroundTruth) -> ReconstructionFigures | PoseFigures:
    """The figures of ``evaluation.md`` against the ground truth (pose figures only when the
    true shape is unknown)."""

    if truth.body is not None:
        contacts = np.stack([stream.upper, stream.lower], axis=1)
        return reconstruction_figures(est.model, est.R, est.p, truth.body, truth.R, truth.p,
                                      contacts)
    return pose_figures(est.R, est.p, truth.R, truth.p)


@dataclass(frozen=True)
class FitFigures:
    """The estimate against its own data (:mod:`.quality`), and the noise it assumed
    (``report.json["fit"]``).

    Attributes
    ----------
    contact_residual_mm : float
        RMS distance of the sensed contacts from the fitted surface, mm.
    contact_noise_mm : float
        The contact noise the estimator assumed (``sigma_d``), mm.
    residual_over_noise : float
        The first over the second.
    width_residual_mm : float
        RMS difference of the model's width along the finger normal from the measured finger
        separations, mm.
    fits_contacts : bool
        ``contact_residual_mm`` is at most ``FIT_FAIL_MM``.
    """

    contact_residual_mm: float
    contact_noise_mm: float
    residual_over_noise: float
    width_residual_mm: float
    fits_contacts: bool

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def fit_figures(est: Estimate, stream: TactileStream, cfg: EstimatorConfig) -> FitFigures:
    """The estimate against its own data (:mod:`.quality`), and the noise it assumed."""
    noise_mm = cfg.noise.sigma_d * 1e3
    res = fit_residual_mm(est, stream)
    return FitFigures(res, noise_mm, res / noise_mm, width_residual_mm(est, stream),
                      bool(res <= FIT_FAIL_MM))


def fit_warnings(est: Estimate, obs: Observability, fit: FitFigures) -> list[str]:
    """What the estimate says about itself that a user must know before trusting it."""
    out = []
    if est.rolled_deg < MIN_ROLL_DEG:
        out.append(
            f"the object barely moved (rolled {est.rolled_deg:.1f} deg): only "
            f"{100 * obs.normals_touched:.0f}% of its surface normals were touched; the "
            "shape elsewhere is the prior's extrapolation and the width scale (pad compliance) "
            "is not observable")
    bound = POOR_FIT_SIGMA * fit.contact_noise_mm
    if not fit.contact_residual_mm <= bound:
        out.append(f"poor fit: the contacts' RMS distance from the surface is "
                   f"{fit.contact_residual_mm:.3g} mm, over {POOR_FIT_SIGMA:g} sigma of the "
                   f"sensor noise ({bound:.3g} mm)")
    if not fit.width_residual_mm <= bound:
        out.append(f"the model's size is inconsistent with the measured finger separations "
                   f"(RMS {fit.width_residual_mm:.3g} mm, over {bound:.3g} mm)")
    if est.model.convexity() <= 0:
        out.append("the fitted model is not strictly convex: do not plan with it")
    for e in est.events:
        if e.kind == "slip":
            out.append(f"slip at t = {e.t:.2f} s: the motion departs from the rolling odometry "
                       f"by {e.size_deg:.2f} deg within {e.duration:.2f} s; the no-slip factor "
                       "was released there")
        else:
            out.append(f"dropout at t = {e.t:.2f} s: no contact sensed for {e.duration:.2f} s; "
                       "the odometry there turns about the fitted model's lower contact")
    return out


def distrust(est: Estimate, stream: TactileStream) -> str | None:
    """Why a planner must not use ``est``'s model, or None: it is not strictly convex, its
    contacts are further than ``FIT_FAIL_MM`` (RMS) from its surface, or its width along the
    finger normal disagrees with the measured finger separations by as much."""
    check = getattr(est.model, "convexity", None)  # fitted models; analytic bodies are convex
    if check is not None and not check() > 0:
        return "the fitted model is not strictly convex"
    res = fit_residual_mm(est, stream)
    if not res <= FIT_FAIL_MM:
        return f"the estimate does not fit the contacts (RMS {res:.3g} mm > {FIT_FAIL_MM:g} mm)"
    width = width_residual_mm(est, stream)
    if not width <= FIT_FAIL_MM:
        return (f"the model's size is inconsistent with the measured finger separations "
                f"(RMS {width:.3g} mm > {FIT_FAIL_MM:g} mm)")
    return None


@dataclass(frozen=True)
class EstimateRun:
    """One estimation run: its report (also ``report.json``) and what it was computed from.

    Attributes
    ----------
    report : dict
        The JSON report (``docs/evaluation.md`` figures where the recording has truth).
    estimate : Estimate
    stream : TactileStream
    truth : GroundTruth or None
    """

    report: dict
    estimate: Estimate
    stream: TactileStream
    truth: GroundTruth | None


SURFACES = ("auto", "global", "patches")  # run_estimate's (and dexroll estimate's) choices


@dataclass(frozen=True)
class SurfaceEstimate:
    """:func:`estimate_surface`'s result.

    Attributes
    ----------
    estimate : Estimate
        The estimate reported.
    warnings : tuple of str
        Why it is not the one asked for first (``"auto"`` setting the global model aside).
    """

    estimate: Estimate
    warnings: tuple = ()

    def to_dict(self) -> dict:
        return {"mode": self.estimate.mode, "warnings": list(self.warnings)}


def estimate_surface(stream: TactileStream, cfg: EstimatorConfig, surface: str = "auto",
                     batch: bool = False, progress: bool = False) -> SurfaceEstimate:
    """The estimate of one surface representation, and the warnings its choice raised.

    ``surface``: ``"global"`` (:func:`~.estimator.estimate`), ``"patches"``
    (:func:`~.patch_estimator.estimate_patches`), or ``"auto"``: the global model, unless a
    planner must not use it (:func:`distrust`: not strictly convex, or its contacts or its
    width more than ``FIT_FAIL_MM`` off) and the patch graph's estimate fits the contacts
    better; then that one, with a warning saying why. (The global model's 49 coefficients
    describe the whole surface at once: on 90 s of rolling a rounded box, with the fixed-lag
    smoother, they went unbounded in unexplored directions and the poses followed, 130 mm of
    chamfer, where the patch graph's local quadrics gave 0.48 mm; :func:`~.estimator.estimate`
    now smooths such a run again in full first.) The times reported are both runs'.
    """
    if surface not in SURFACES:
        raise ValueError(f"surface must be one of {SURFACES}, got {surface!r}")
    if surface == "patches":
        return SurfaceEstimate(estimate_patches(stream, cfg, batch=batch))
    est = estimate(stream, cfg, batch=batch, progress=progress)
    why = distrust(est, stream) if surface == "auto" else None
    if why is None:
        return SurfaceEstimate(est)
    alt = estimate_patches(stream, cfg, batch=batch)
    before, after = fit_residual_mm(est, stream), fit_residual_mm(alt, stream)
    if not after < before:
        return SurfaceEstimate(est)
    alt = dataclasses.replace(alt, seconds=alt.seconds + est.seconds,
                              cpu_seconds=alt.cpu_seconds + est.cpu_seconds)
    return SurfaceEstimate(alt, (
        f"the global surface model was not used ({why}): the surface-patch estimate is "
        f"reported (contact residual {after:.3g} mm against {before:.3g} mm)",))


def run_estimate(recording, out_dir, batch: bool = False, progress: bool = True,
                 cfg: EstimatorConfig | None = None, surface: str = "auto") -> EstimateRun:
    """Estimate shape and poses from a recording and write ``surface.ply``, ``contacts.ply``,
    ``poses.csv``, ``model.json`` and ``report.json`` into ``out_dir``. ``surface``: the
    representation (:func:`estimate_surface`).

    Python warnings raised on the way (a truncated recording, ...) join the report's
    ``warnings``; each warning is printed as one ``dexroll estimate: warning: ...`` line.

    Returns
    -------
    EstimateRun

    Raises
    ------
    ConvergenceError
        The estimate does not fit its contacts (RMS over ``FIT_FAIL_MM``); every file,
        the report included, is written first.
    """

    cfg = cfg or EstimatorConfig()
    with pywarnings.catch_warnings(record=True) as caught:
        pywarnings.simplefilter("always")
        rec = load_recording(recording)
        stream, truth = stream_from_recording(rec)
        chosen = estimate_surface(stream, cfg, surface, batch, progress)
        est = chosen.estimate
        obs = observability(est, stream)
        fit = fit_figures(est, stream, cfg)
        figures = truth_figures(est, stream, truth).to_dict() if truth is not None else {}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    duration = float(stream.t[-1] - stream.t[0])
    warnings = list(dict.fromkeys(str(w.message) for w in caught))  # once each, in order
    warnings += chosen.warnings
    compliance = reported_compliance(est.compliance, warnings)
    warnings += fit_warnings(est, obs, fit)
    report = {
        "recording": str(recording),
        "mode": est.mode,
        "duration_s": duration,
        "samples": len(stream),
        "keyframes": est.keyframes,
        "contacts": est.contacts,
        "seconds": est.seconds,
        "cpu_seconds": est.cpu_seconds,
        "realtime_factor": duration / est.seconds if est.seconds > 0 else float("inf"),
        "realtime_factor_cpu": duration / est.cpu_seconds if est.cpu_seconds > 0 else float("inf"),
        "compliance_m_per_n": compliance,
        "force_bias_n": [float(b) for b in est.force_bias],
        "model": {"shape": est.model.shape, "degree": est.model.degree,
                  "convexity": est.model.convexity(),
                  "bounding_radius_m": float(np.max(np.linalg.norm(
                      est.model.radial_point(fibonacci_directions(200)), axis=1)))},
        "observability": obs.to_dict(),
        "patches": 0 if est.patches is None else len(est.patches),
        "fit": fit.to_dict(),
        "uncertainty": None if est.uncertainty is None else est.uncertainty.to_dict(),
        "events": [e.to_dict() for e in est.events],
        "warnings": warnings,
        "ground_truth": truth is not None,
    }
    report.update(figures)
    save_model(est.model, out / "model.json",
               fitted={"recording": str(recording), "mode": est.mode})
    write_surface(out / "surface.ply", est.model)
    write_contacts(out / "contacts.ply", *contact_cloud(est, stream))
    write_poses(out / "poses.csv", est.t, est.R, est.p)
    write_json(out / "report.json", report)
    for w in warnings:
        print(f"dexroll estimate: warning: {w}", file=sys.stderr)
    if not fit.fits_contacts:
        raise ConvergenceError(
            f"the estimate does not fit the contacts (RMS {fit.contact_residual_mm:.3g} mm > "
            f"{FIT_FAIL_MM:g} mm): see {out / 'report.json'}", fit.contact_residual_mm)
    return EstimateRun(report, est, stream, truth)
