"""Phase 1 of the loop: roll the unknown object along the exploratory trajectory and estimate.

The exploration policy is the exploratory rolling of :mod:`dexroll.app.synth`
(:func:`~dexroll.planning.trajectories.exploration_trajectory`: a seeded Lissajous figure in
``(q2, q3)`` that rolls the object about both horizontal axes and, by rolling holonomy, turns it
about the vertical), with its amplitude set from the measured grasp width, and tapered back to
``q2 = q3 = 0`` at the end so that the plan that follows starts from the conventional joint
origin (``conventions.md``: a plan starts at q2 = q3 = 0).

Estimation is online: the samples are streamed into a
:class:`~dexroll.explore.buffer.SampleBuffer` (tactile sensing, 100 Hz bins) as they arrive,
and every ``feed_every`` seconds the new bins go to the incremental estimator
(:class:`dexroll.estimation.estimator.IncrementalEstimator`, iSAM2: a keyframe's factors enter
the graph as soon as they are complete). Every ``estimate_every`` seconds of exploration (and
at the end) its current estimate is taken as a "round": timed (the online estimator's wall
clock and process CPU since the previous round), its shape change reported; the last-but-one
round's model can seed the warm-start replanning (:mod:`dexroll.explore.planning`,
``seed="previous"``). All rounds share the estimator's object frame (O's axes are B's at the
first sample, origin at the midpoint of the first two contacts). Should the online estimator
be missing or fail, rounds are computed on the accumulated stream instead (the round's
``mode`` says which).

Each round checks its estimate against the data (:func:`fit_residual_mm`: the sensed
contacts' distance from the fitted surface). iSAM2 (Gauss-Newton) occasionally diverged on a
prefix of a run (measured with the estimator of 17:40 UTC: seed 1, 11 s and 14 s of
exploration of the 30/25/20 mm ellipsoid); such a round is redone with batch
Levenberg-Marquardt on the accumulated stream (:func:`robust_estimate`), and the round's
``mode`` says which one was kept.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from dexroll.errors import ConvergenceError, UsageError
from dexroll.estimation.estimator import IncrementalEstimator, estimate
from dexroll.estimation.quality import fit_residual_mm
from dexroll.estimation.stream import TactileStream
from dexroll.explore.buffer import SampleBuffer
from dexroll.geometry.body import fibonacci_directions
from dexroll.hardware.backend import JointCommand
from dexroll.kinematics.tactile import contact_from_wrench_1
from dexroll.planning.trajectories import exploration_trajectory

MIN_SECONDS = 4.0  # shortest exploration accepted (ramp up and down)
MAX_SECONDS = 600.0
RESIDUAL_OK_MM = 0.1  # contacts' RMS distance from the fitted surface below which iSAM2 is kept


@dataclass(frozen=True)
class ExploreConfig:
    """Settings of the exploration phase.

    Attributes
    ----------
    seconds : float
        Duration of the exploratory rolling, s (plus ``settle`` before and after).
    seed : int
        Seeds the trajectory's frequencies and phase.
    grip_force : float
        Grip force, N.
    rate : float
        Control (and sample) rate, Hz: the backend's joint rate.
    bin_rate : float
        Rate of the estimator's stream, Hz (samples are averaged into bins).
    estimate_every : float
        Seconds of exploration between estimation rounds (0: one round at the end).
    settle : float
        Holding time at the start and at the end, s.
    ramp : float
        Amplitude ramp-up (and taper-down) time, s; at most a quarter of ``seconds``.
    feed_every : float
        Seconds between hand-overs of new samples to the online estimator; 0: only at the
        estimation rounds (and at the end), the hand holding still meanwhile (a real-time
        backend: the estimator never runs between two control cycles of a moving hand).
    """

    seconds: float = 30.0
    seed: int = 0
    grip_force: float = 5.0
    rate: float = 500.0
    bin_rate: float = 100.0
    estimate_every: float = 10.0
    settle: float = 0.5
    ramp: float = 4.0
    feed_every: float = 0.5

    def validate(self) -> ExploreConfig:
        if not (math.isfinite(self.seconds) and MIN_SECONDS <= self.seconds <= MAX_SECONDS):
            raise UsageError(f"--explore-seconds must be in [{MIN_SECONDS:g}, {MAX_SECONDS:g}], "
                             f"got {self.seconds:g}")
        if not (math.isfinite(self.grip_force) and self.grip_force > 0):
            raise UsageError(f"grip force must be positive, got {self.grip_force:g}")
        if not (math.isfinite(self.estimate_every) and self.estimate_every >= 0):
            raise UsageError(f"--estimate-every must be >= 0, got {self.estimate_every:g}")
        return self


@dataclass(frozen=True)
class EstimateRound:
    """One estimation round: when, how much data, how long it took, what changed."""

    t: float
    samples: int
    keyframes: int
    rolled_deg: float
    seconds: float
    cpu_seconds: float
    width_mm: float
    shape_change_mm: float | None = None
    mode: str = "isam2"
    residual_mm: float = float("nan")

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Exploration:
    """What the exploration phase produced.

    Attributes
    ----------
    stream : TactileStream
    truth : GroundTruth or None
        True poses at the stream's times and the true body (simulator).
    estimate : Estimate
        The final round's estimate.
    previous_model : GaugeModel or None
        The last-but-one round's model (None with a single round).
    rounds : list of EstimateRound
    amplitude : float
        Trajectory amplitude, m.
    drive_seconds, drive_cpu_seconds : float
        Time spent driving the backend (without estimation).
    end_xy : (2,) float
        Tactile-measured lower contact at the end (mean over the final hold), m.
    slip_events : int or None
    buffer : SampleBuffer
        Every sample so far (keeps filling when the backend is tapped after exploring).
    """

    stream: object
    truth: object
    estimate: object
    previous_model: object
    rounds: list = field(default_factory=list)
    amplitude: float = 0.0
    drive_seconds: float = 0.0
    drive_cpu_seconds: float = 0.0
    end_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    slip_events: int | None = None
    buffer: SampleBuffer | None = None

    @property
    def estimation_seconds(self) -> float:
        return float(sum(r.seconds for r in self.rounds))

    @property
    def estimation_cpu_seconds(self) -> float:
        return float(sum(r.cpu_seconds for r in self.rounds))


def exploration_amplitude(width: float, hand) -> float:
    """Amplitude of the exploratory (q2, q3) figure for a grasp width (m), within the hand.

    The rule of :func:`dexroll.app.synth.synth`: 1.3 widths, at most 75 % of the joint
    range and 1.4 times the plate half size less 10 mm.
    """
    lim = hand.limits
    plate = min(hand.finger_half_size)
    return float(min(1.3 * width, 0.75 * min(lim[1, 1], -lim[1, 0], lim[2, 1], -lim[2, 0]),
                     1.4 * (plate - 0.01)))


def exploration_targets(t: np.ndarray, seconds: float, amplitude: float, seed: int,
                        ramp: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """The (q2, q3) set-points at exploration times ``t (m,)``: 0 at both ends, smooth.

    :func:`dexroll.planning.trajectories.exploration_trajectory` times a raised-cosine taper over
    the last ``ramp`` seconds.

    Returns
    -------
    q2, q3 : (m,) float
    """

    ramp = min(ramp, seconds / 4.0)
    q2, q3 = exploration_trajectory(t, amplitude, seed, ramp)
    left = np.clip(seconds - np.asarray(t, float), 0.0, ramp)
    taper = 0.5 * (1.0 - np.cos(np.pi * left / ramp))
    return q2 * taper, q3 * taper


def _shape_change_mm(a, b, count: int = 400) -> float:
    """RMS difference of two models' support functions over ``count`` directions, mm."""

    d = fibonacci_directions(count)
    return float(np.sqrt(np.mean((a.support_function(d) - b.support_function(d)) ** 2)) * 1e3)


@dataclass(frozen=True)
class RobustEstimate:
    """The estimate :func:`robust_estimate` kept, and what the check cost.

    Attributes
    ----------
    estimate : Estimate
    residual_mm : float
        Its :func:`~dexroll.estimation.quality.fit_residual_mm`.
    seconds, cpu_seconds : float
        Both attempts together (wall, CPU).
    """

    estimate: object
    residual_mm: float
    seconds: float
    cpu_seconds: float

    def to_dict(self) -> dict:
        return {"mode": self.estimate.mode, "residual_mm": self.residual_mm,
                "seconds": self.seconds, "cpu_seconds": self.cpu_seconds}


def robust_estimate(stream, est_cfg=None, first=None) -> RobustEstimate:
    """iSAM2, checked by its :func:`fit_residual_mm`; batch LM when iSAM2 looks diverged.

    The incremental estimate (``first``, e.g. the online estimator's, or computed here) is
    kept when its residual is at most ``RESIDUAL_OK_MM`` and the model is strictly convex;
    otherwise the batch Levenberg-Marquardt estimate of the same graph (the accuracy
    reference) is computed and the better of the two kept.

    Returns
    -------
    RobustEstimate
    """

    tried = []
    for batch in (False, True):
        try:
            est = first if first is not None and not batch else \
                estimate(stream, est_cfg, batch=batch)
        except (ValueError, RuntimeError):  # non-finite coefficients, singular system
            tried.append((None, float("inf"), 0.0, 0.0))
            continue
        res = fit_residual_mm(est, stream)
        tried.append((est, res, est.seconds, est.cpu_seconds))
        if res <= RESIDUAL_OK_MM and _convex(est.model):
            break
    best = min((t for t in tried if t[0] is not None), key=lambda t: t[1], default=None)
    if best is None:
        raise ConvergenceError("the estimator diverged (iSAM2 and batch)", float("inf"))
    return RobustEstimate(best[0], best[1], sum(t[2] for t in tried),
                          sum(t[3] for t in tried))


def _convex(model) -> bool:
    check = getattr(model, "convexity", None)  # fitted models; analytic bodies are convex
    return check is None or check() > 0


def _slice(stream, start: int, stop: int | None = None):
    """The samples ``start:stop`` of ``stream``."""

    sl = slice(start, stop)
    grip = None if stream.grip is None else stream.grip[sl]
    return TactileStream(stream.t[sl], stream.q[sl], stream.lower[sl], stream.upper[sl], grip)


@dataclass(frozen=True)
class RoundEstimate:
    """One estimation round of :meth:`OnlineEstimate.estimate`.

    Attributes
    ----------
    stream : TactileStream
        The samples the estimate covers (what the online estimator has been fed).
    estimate : Estimate
        The checked estimate (:func:`robust_estimate`) of ``stream``.
    round : EstimateRound
        Its record (time, data, cost, shape change).
    """

    stream: TactileStream
    estimate: object
    round: EstimateRound

    def to_dict(self) -> dict:
        return self.round.to_dict()


class OnlineEstimate:
    """The estimator fed as the samples arrive, with a fallback.

    Uses :class:`dexroll.estimation.estimator.IncrementalEstimator` (iSAM2: :meth:`feed`
    appends the new 100 Hz bins of the buffer); every estimate it hands out is checked by
    :func:`robust_estimate` (batch LM on the accumulated stream if it looks diverged). If the
    online estimator fails (or is absent), estimates are computed on the accumulated stream.
    """

    def __init__(self, buffer: SampleBuffer, est_cfg=None):
        self.buffer, self.est_cfg = buffer, est_cfg
        self.fed = 0
        self.inc = None
        self.online_error: str | None = None
        self._seconds = self._cpu = 0.0

        self.inc = IncrementalEstimator(est_cfg)

    @property
    def online(self) -> bool:
        return self.inc is not None

    def feed(self) -> None:
        """Hand the bins completed since the last call to the online estimator."""
        if self.inc is None:
            return
        stream = self.buffer.stream()
        if len(stream) <= self.fed:
            return
        try:
            self.inc.add(_slice(stream, self.fed))
        except (RuntimeError, ValueError) as exc:  # gtsam: indeterminant system, ...
            self.inc, self.online_error = None, str(exc)
        self.fed = len(stream)

    def estimate(self, previous, t: float, final: bool = False) -> RoundEstimate:
        """The (checked) estimate of every sample so far and its round record.

        Parameters
        ----------
        previous : Estimate or None
            The previous round's (its model gives the shape change).
        t : float
            The round's time, backend s.
        final : bool
            The last round: the online estimator is finished (its final smoothing).

        Returns
        -------
        RoundEstimate
        """
        stream = self.buffer.stream()
        first, sec0, cpu0 = None, self._seconds, self._cpu
        if self.inc is not None:
            self.feed()
            try:
                first = self.inc.finish() if final else self.inc.current()
            except (RuntimeError, ValueError) as exc:
                self.inc, self.online_error = None, str(exc)
            else:
                self._seconds, self._cpu = self.inc.seconds, self.inc.cpu_seconds
                stream = _slice(stream, 0, len(first.t))  # what the online estimator has
        rob = robust_estimate(stream, self.est_cfg, first)
        est, res, sec, cpu = rob.estimate, rob.residual_mm, rob.seconds, rob.cpu_seconds
        if first is not None:  # the online time since the last round, plus any fallback
            sec += self._seconds - sec0 - first.seconds
            cpu += self._cpu - cpu0 - first.cpu_seconds
        width = float((stream.q[:, 0] + est.compliance * stream.grip_or_zero())[-1])  # now
        change = None if previous is None else _shape_change_mm(est.model, previous.model)
        mode = f"{est.mode} online" if first is not None and est is first else est.mode
        info = EstimateRound(t, len(stream), est.keyframes, est.rolled_deg, sec, cpu,
                             width * 1e3, change, mode, res)
        return RoundEstimate(stream, est, info)


def explore(backend, cfg: ExploreConfig | None = None, est_cfg=None, writer=None,
            progress: bool = True, log=print, on_round=None) -> Exploration:
    """Drive ``backend`` along the exploratory trajectory and estimate shape and poses.

    Parameters
    ----------
    backend : Backend
        At the start (the object held between the fingers, q2 = q3 = 0).
    cfg : ExploreConfig, optional
    est_cfg : EstimatorConfig, optional
    writer : RecordingWriter, optional
        Receives ``/hand/joint_commands`` and ``/tactile/contacts`` (the backend records its
        own streams).
    progress : bool
        tqdm bar on stderr.
    log : callable
        Where the per-round lines go (``print``; ``None`` for silence).
    on_round : callable, optional
        ``on_round(round, estimate, samples)`` after each estimation round, the final one
        included: a caller whose run stops mid-exploration (a fault, an interruption) keeps
        what was estimated so far.

    Returns
    -------
    Exploration
    """

    cfg = (cfg or ExploreConfig()).validate()
    hand = backend.hand
    dt = 1.0 / cfg.rate
    per_bin = max(1, round(cfg.rate / cfg.bin_rate))
    buffer = SampleBuffer(hand.sensor_offset, per_bin)
    sample = backend.read()
    amp = exploration_amplitude(float(sample.q[0]), hand)
    n_settle = round(cfg.settle / dt)
    n = round(cfg.seconds / dt)
    q2s, q3s = exploration_targets(np.arange(1, n + 1) * dt, cfg.seconds, amp, cfg.seed,
                                   cfg.ramp)
    every = round(cfg.estimate_every / dt) if cfg.estimate_every > 0 else 0
    feed_every = max(1, round(cfg.feed_every / dt)) if cfg.feed_every > 0 else 0
    online = OnlineEstimate(buffer, est_cfg)
    total = 2 * n_settle + n
    has_truth = backend.ground_truth() is not None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="explore", unit="tick", mininterval=0.5, leave=False)
    say = (bar.write if bar is not None else log) if log is not None else (lambda *_: None)
    rounds: list[EstimateRound] = []
    est = prev = None
    drive_wall = drive_cpu = 0.0
    hold_xy = []
    try:
        for k in range(total):
            i = k - n_settle
            q2, q3 = (float(q2s[i]), float(q3s[i])) if 0 <= i < n else (0.0, 0.0)
            w0, c0 = time.perf_counter(), time.process_time()
            backend.command(JointCommand(q2, q3, cfg.grip_force))
            s = backend.step(dt)
            buffer.add(s, backend.ground_truth() if has_truth and buffer.wants_truth else None)
            if writer is not None or k >= total - n_settle // 2:
                up, lo, fz, _ = contact_from_wrench_1(s.q, s.force, s.torque, hand.sensor_offset)
                if fz > 0.05:
                    if writer is not None:
                        writer.write_joint_command(backend.time, (float(s.q[0]), q2, q3))
                        writer.write_contacts(backend.time, up, lo)
                    if k >= total - n_settle // 2:
                        hold_xy.append(lo[:2])
            drive_wall += time.perf_counter() - w0
            drive_cpu += time.process_time() - c0
            if bar is not None:
                bar.update()
            if feed_every and (k + 1) % feed_every == 0:
                online.feed()
            if every and 0 < i + 1 < n and (i + 1) % every == 0:
                prev = est
                got = online.estimate(prev, s.t)
                est = got.estimate
                rounds.append(got.round)
                say(_round_line(got.round))
                if on_round is not None:
                    on_round(got.round, est, got.stream)
    finally:
        if bar is not None:
            bar.close()
    prev = est
    got = online.estimate(prev, backend.time, final=True)
    stream, est = got.stream, got.estimate
    rounds.append(got.round)
    if log is not None:
        log(_round_line(got.round, final=True))
    if on_round is not None:
        on_round(got.round, est, stream)
    truth = buffer.truth(getattr(backend, "body", None)) if has_truth else None
    end_xy = (np.mean(hold_xy, axis=0) if hold_xy
              else stream.lower[np.isfinite(stream.lower[:, 0])][-1, :2])
    return Exploration(stream, truth, est, None if prev is None else prev.model, rounds, amp,
                       drive_wall, drive_cpu, np.asarray(end_xy, float),
                       getattr(backend, "slip_count", None), buffer)


def _round_line(r: EstimateRound, final: bool = False) -> str:
    change = "" if r.shape_change_mm is None else f", shape change {r.shape_change_mm:.2f} mm"
    return (f"  {'final estimate' if final else 'estimate'} at t={r.t:.1f} s ({r.mode}): "
            f"{r.samples} samples, {r.keyframes} keyframes, rolled {r.rolled_deg:.0f} deg, "
            f"width {r.width_mm:.2f} mm, residual {r.residual_mm:.3f} mm{change} "
            f"({r.seconds:.2f} s, {r.cpu_seconds:.2f} s CPU)")
