"""``report.json`` of ``dexroll explore`` as frozen records, and the staged output directory.

The report is built phase by phase, each phase replacing the record with one more part
(:func:`dataclasses.replace`), never mutating it: at any moment the record is exactly what
the run has reached, which is what a failed or interrupted run writes. :meth:`ExploreReport.to_dict`
gives the documented JSON (``evaluation.md``, ``hardware.md``): the keys of the parts that
exist, in a fixed order.

:class:`StagedOutputs` writes every output file under a temporary name in ``--out``
(``.model.partial.json``) and moves them into place together when the run ends: a run that
is killed leaves no half-written file under an output's name, and no mix of this run's and an
earlier run's files appears while it runs. A run that fails or is interrupted still moves
what it completed (the estimate so far, the plans) and its report, which says how it ended.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

from dexroll.metrics.reconstruction import PoseFigures, ReconstructionFigures

#: The order of the report's top-level keys (older reports had this order).
KEYS = ("object", "backend", "seed", "goal", "exploration", "reconstruction", "plan",
        "self_assessment", "corrections", "execution", "status", "reorientation",
        "reached_goal", "message", "stage", "files")


def _drop_none(d: dict) -> dict:
    return {k: v for k, v in d.items() if v is not None}


@dataclass(frozen=True)
class ExplorationSummary:
    """The exploration phase's figures (``report.json["exploration"]``).

    Attributes
    ----------
    seconds : float
        Data time explored, s.
    amplitude_m : float
    samples, keyframes, contacts : int
    rolled_deg : float
    slip_events : int or None
    compliance_m_per_n : float or None
    model : dict
        ``shape``, ``degree``, ``convexity`` of the fitted model.
    drive_seconds, drive_cpu_seconds : float
        Driving the backend (without estimation), s.
    estimation_seconds, estimation_cpu_seconds : float
        Every round together, s.
    final_estimate_seconds, final_estimate_cpu_seconds : float
    realtime_factor_final_estimate, realtime_factor_final_estimate_cpu : float
        Data seconds per second of the final round.
    rounds : tuple of dict
        Each :class:`~dexroll.explore.exploration.EstimateRound`.
    warnings : tuple of str
    """

    seconds: float
    amplitude_m: float
    samples: int
    keyframes: int
    contacts: int
    rolled_deg: float
    slip_events: int | None
    compliance_m_per_n: float | None
    model: dict
    drive_seconds: float
    drive_cpu_seconds: float
    estimation_seconds: float
    estimation_cpu_seconds: float
    final_estimate_seconds: float
    final_estimate_cpu_seconds: float
    realtime_factor_final_estimate: float
    realtime_factor_final_estimate_cpu: float
    rounds: tuple = ()
    warnings: tuple = ()

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["rounds"], d["warnings"] = list(self.rounds), list(self.warnings)
        return d


@dataclass(frozen=True)
class PartialExploration:
    """An exploration that stopped before its end: what it had estimated
    (``report.json["exploration"]`` of a failed or interrupted run).

    Attributes
    ----------
    samples : int
        Tactile samples gathered (100 Hz bins).
    rounds : tuple of dict
        The estimation rounds completed (none: nothing was estimated).
    model_round_t : float or None
        Time (s) of the round whose model was written as ``model.json`` (None: none).
    complete : bool
        False: the exploration did not end.
    """

    samples: int
    rounds: tuple = ()
    model_round_t: float | None = None
    complete: bool = False

    def to_dict(self) -> dict:
        return {"complete": self.complete, "samples": self.samples,
                "rounds": list(self.rounds), "model_round_t": self.model_round_t}


@dataclass(frozen=True)
class SelfAssessment:
    """The result as the hand itself sees it, without ground truth
    (:func:`~dexroll.explore.loop.self_assessment`; ``report.json["self_assessment"]``).

    Attributes
    ----------
    rotation_error_deg : float
        The estimator's final orientation against the goal, in the estimator's frame.
    position_error_mm : float
        The tactile lower contact against the goal contact.
    residual_mm : float
        The estimate's fit residual.
    mode : str
        The estimator that gave it (``isam2``, ``isam2-lag``, ``batch``).
    seconds, cpu_seconds : float
        The estimate's cost.
    samples : int
        Samples of the stream it was made from.
    """

    rotation_error_deg: float
    position_error_mm: float
    residual_mm: float
    mode: str
    seconds: float
    cpu_seconds: float
    samples: int

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class CorrectionStep:
    """One corrective plan (``report.json["corrections"][k]``).

    Attributes
    ----------
    before : SelfAssessment
        The hand's own estimate of its errors before it.
    planned : bool or None
    message : str or None
        Why there is no plan.
    rows, plan_ms, duration_s : int, float, float or None
    after : SelfAssessment or None
        The self-assessment after executing it.
    before_true : dict or None
        The first plan's reorientation figures against the truth (on the first step only).
    """

    before: SelfAssessment
    planned: bool | None = None
    message: str | None = None
    rows: int | None = None
    plan_ms: float | None = None
    duration_s: float | None = None
    after: SelfAssessment | None = None
    before_true: dict | None = None

    def to_dict(self) -> dict:
        return _drop_none({"before": _part(self.before), "planned": self.planned,
                           "message": self.message, "rows": self.rows,
                           "plan_ms": self.plan_ms, "duration_s": self.duration_s,
                           "after": _part(self.after), "before_true": self.before_true})


@dataclass(frozen=True)
class ExecutionSummary:
    """The executed plans' figures (``report.json["execution"]``).

    Attributes
    ----------
    status, message : str
        The last plan's (``ok``, ``slip``, ``lost_contact``, ...).
    mode : str or None
    plans_executed : int
    duration_s : float
        All plans, s.
    realtime_factor, tracking_rms_tactile_mm, tracking_rms_reference_mm : float or None
        The first plan's.
    scale, tare_offset_mm : float or None
    max_cone_ratio : float
        Over every plan.
    """

    status: str
    message: str
    mode: str | None
    plans_executed: int
    duration_s: float
    realtime_factor: float | None
    tracking_rms_tactile_mm: float | None
    tracking_rms_reference_mm: float | None
    scale: float | None
    tare_offset_mm: float | None
    max_cone_ratio: float

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def _part(x):
    return x.to_dict() if hasattr(x, "to_dict") else x


@dataclass(frozen=True)
class ExploreReport:
    """``report.json`` of one run of the loop (:func:`dexroll.explore.loop.run_explore`).

    Attributes
    ----------
    object : dict or None
        The true object (simulator); None on a rig.
    backend : str
    seed : int
    goal : dict
        ``rotate_deg``, ``contact_xy``, ``relative_to``.
    exploration : ExplorationSummary, PartialExploration or None
    reconstruction : ReconstructionFigures, PoseFigures or None
        ``evaluation.md``'s figures against the truth (simulator only; the pose figures
        only when the true shape is unknown).
    plan : dict or None
        The plan on the fitted model (its summary, warm start, timings; ``converged`` False
        when none was found).
    self_assessment : SelfAssessment or None
        The errors as the hand estimates them, after the last plan.
    corrections : tuple of CorrectionStep or None
    execution : ExecutionSummary or None
    status : str or None
        ``ok`` or the execution's stop reason; ``estimate_failed``, ``plan_failed``,
        ``failed``, ``fault`` (a device of the rig), ``interrupted`` (SIGINT/SIGTERM).
    reorientation : dict or None
        Against the truth (``{}`` without one).
    reached_goal : bool or None
    message : str or None
        Why the run stopped.
    stage : str or None
        The phase it stopped in (``grasp``, ``exploration``, ``estimate``, ``plan``,
        ``execution``, ``correction``, ``report``).
    files : dict or None
        ``{name: path}`` of the files this run wrote.
    """

    object: dict | None
    backend: str
    seed: int
    goal: dict
    exploration: ExplorationSummary | PartialExploration | None = None
    reconstruction: ReconstructionFigures | PoseFigures | None = None
    plan: dict | None = None
    self_assessment: SelfAssessment | None = None
    corrections: tuple | None = None
    execution: ExecutionSummary | None = None
    status: str | None = None
    reorientation: dict | None = None
    reached_goal: bool | None = None
    message: str | None = None
    stage: str | None = None
    files: dict | None = field(default=None)

    def replace(self, **changes) -> ExploreReport:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        out = {}
        for k in KEYS:
            v = getattr(self, k)
            if v is None and k != "object":  # "object" is null on a rig, not absent
                continue
            if k == "corrections":
                v = [_part(c) for c in v]
            out[k] = _part(v)
        return out


class StagedOutputs:
    """The files of one run in ``out``, written under temporary names, moved in together.

    Parameters
    ----------
    out : Path
        The output directory (created).
    """

    def __init__(self, out):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self._staged: dict[str, Path] = {}

    @staticmethod
    def partial_name(path) -> Path:
        """``dir/.NAME.partial.EXT`` for ``dir/NAME.EXT``."""
        p = Path(path)
        return p.with_name(f".{p.stem}.partial{p.suffix}")

    def write(self, name: str, write) -> Path:
        """``write(tmp_path)`` writes the file ``name`` under its temporary name; kept for
        :meth:`commit` only if it returns (a writer that raises leaves nothing)."""
        tmp = self.partial_name(self.out / name)
        try:
            write(tmp)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        self._staged[name] = tmp
        return self.out / name

    @property
    def staged(self) -> list[str]:
        """Names of the files written so far (in order)."""
        return list(self._staged)

    def commit(self) -> dict[str, str]:
        """Move every staged file to its name (replacing an earlier run's); ``{name: path}``."""
        done = {}
        for name, tmp in self._staged.items():
            os.replace(tmp, self.out / name)
            done[name] = str(self.out / name)
        self._staged.clear()
        return done

    def discard(self) -> None:
        """Remove the staged files (nothing moved)."""
        for tmp in self._staged.values():
            tmp.unlink(missing_ok=True)
        self._staged.clear()
