"""Shape and pose of an unknown object from tactile streams, in a gtsam factor graph.

The object is the map and the hand moves around it: the variables are ``X_k = T_O_B`` (the
inverse of the object's pose ``T_B_O``) at keyframes, the surface coefficients ``theta`` and
the finger pads' compliance ``c`` (the object's width is ``q1 + c * grip``: pads compress,
and the rolling's lever arm is the width, not ``q1``). Rolling odometry (:mod:`.rolling`) is a
motion of B applied on the left of ``T_B_O``; in the inverse it is a right increment, i.e. a
between-factor. It is preintegrated over the samples between keyframes together with its
sensitivity to ``c`` (as gtsam's IMU factors carry their bias Jacobians), so it enters as
:func:`~.factors.odometry_factor`: the between-factor error plus ``J_c (c - c0)``, with
gtsam's Huber noise model so a slip does not wreck the estimate. The samples between two
keyframes are carried into the keyframe's hand frame by the same odometry, and each
keyframe's contacts form one vectorized :func:`~.factors.contact_factor`. A weak prior on
``theta`` (the sphere whose diameter is the initial finger separation) and the roughness
factor regularize the shape; a tight prior on ``X_0`` fixes the (arbitrary) object frame: O's
axes are B's at ``t0`` and its origin is the midpoint of the first two contacts. The fitted
model is the estimate's surface made strictly convex (:func:`~.fitted_model.convexify`).

:func:`estimate` runs it incrementally (iSAM2, updated every few keyframes as the samples
arrive) or in batch (Levenberg-Marquardt over the whole recording) on the same graph.
"""

from __future__ import annotations

import time
import warnings as pywarnings
from dataclasses import dataclass, field, replace

import numpy as np

from dexroll.estimation.factors import (
    ContactNoise,
    contact_factor,
    odometry_factor,
    smoothness_factor,
)
from dexroll.estimation.quality import FIT_FAIL_MM, fit_residual_mm
from dexroll.estimation.rolling import fill_missing, rolled_angles, rolling_increments
from dexroll.estimation.stream import TactileStream
from dexroll.geometry.fitted_model import (
    GaugeModel,
    convexify,
    monomial_jet,
    sphere_coefficients,
)
from dexroll.geometry.jit import njit
from dexroll.geometry.rotations import rotation_angle

EZ = np.array([0.0, 0.0, 1.0])
MM_PER_N = 1e-3  # the compliance variable is in mm/N (commensurate with iSAM2's thresholds)
# the nuisance vector c = (compliance in mm/N, force bias x, y in N): SI units per unit of c
NUISANCE_UNITS = np.array([MM_PER_N, 1.0, 1.0])
NUISANCE_EPS = np.array([1e-5, 1e-3, 1e-3])  # forward differences of the odometry: m/N, N, N
MIN_GRIP = 0.05  # N: below this a sample's contacts carry no bias sensitivity
POLISH_RTOL = 1e-3  # the polish stops at a step that lowers the graph's error by less


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the estimator (defaults: tuned on 30 s synthetic runs, benchmarks/estimate.py).

    Attributes
    ----------
    degree : int
        Even degree of the surface model (``(degree + 1)^2`` coefficients).
    scale : float
        Length scale of the coefficients, m.
    keyframe_angle : float
        A new keyframe after this much rolling, rad.
    keyframe_max_dt : float
        ... or after this long, s.
    contacts_per_keyframe : int
        Samples (each with two contacts) kept per keyframe, evenly spaced.
    noise : ContactNoise
    odom_sigma : (2,) float
        Rolling odometry between keyframes: rotation (rad) and translation (m).
    odom_huber : float
    compliance_sigma : float
        Prior on the finger pads' compliance (width minus q1 per newton of grip), m/N,
        around 0.
    bias_sigma : float
        Prior on the force sensor's tangential bias, N, around 0 (estimated only when the
        stream says how its contacts were sensed: ``TactileStream.sensor_offset``).
    shape_prior_sigma : float
        Prior on the scaled coefficients around the initial sphere.
    smooth_sigma : float
        Roughness factor scale (smaller is smoother).
    convex_margin : float
        The fitted model's smallest eigenvalue of the scaled ``hess Phi`` (2 for the sphere of
        radius ``scale``): :func:`~.fitted_model.convexify`.
    update_every : int
        iSAM2: keyframes per update.
    relinearize_threshold : float
    shape_relinearize_threshold : float
        iSAM2: the same for the (scaled) surface coefficients; every contact factor depends
        on them, so relinearizing them is what costs.
    relinearize_skip : int
        iSAM2: updates between relinearization checks.
    warm_start : int
        iSAM2: new values are started from Levenberg-Marquardt while there are at most this
        many keyframes (a robust start; then plain iSAM2).
    final_updates : int
        iSAM2: at most this many extra updates (relinearize and solve) once every sample is
        in, until no variable moves more than ``relinearize_threshold``.
    dogleg : float
        iSAM2's Powell dogleg trust region (initial radius; 0 for plain Gauss-Newton).
    lag : int
        Online: keyframes kept in the smoother (0: all). With a lag, older keyframes are
        marginalized (gtsam's ``IncrementalFixedLagSmoother``): their information stays in
        the graph as a prior on the surface, the nuisance vector and the window's oldest
        pose, so the online cost per keyframe and the smoother's memory stop growing with
        the recording; their poses are kept from their estimate when they leave. After
        a wrench dropout the window can be far from converged when its keyframes leave (on
        a 1 s dropout in 8 s of rolling the rotation error locked in at tens of degrees,
        where the full smoother recovers to 0.5 deg), so :func:`estimate` smooths a stream
        with a dropout in full; on clean streams the polished result is the full
        smoother's.
    polish_steps : int
        With a lag: at most this many Gauss-Newton steps on the whole graph once every
        sample is in, until one lowers its error by less than ``POLISH_RTOL``
        (:meth:`IncrementalEstimator.polish`: linear in the keyframes per step). Two fixed
        steps left 90 s of rolling a capsule at 3.0 deg of rotation RMS (error 23925 ->
        8262 -> 7873, then 7863, 7860, ...); stopping at the 1e-3 step takes four there
        (0.85 deg) and two on 600 s of ``dataset synth``, whose second step already gains
        1e-4.
    """

    degree: int = 6
    scale: float = 0.025
    keyframe_angle: float = np.radians(8.0)
    keyframe_max_dt: float = 0.5
    contacts_per_keyframe: int = 20
    noise: ContactNoise = field(default_factory=ContactNoise)
    odom_sigma: tuple = (1e-3, 2e-4)
    odom_huber: float = 3.0
    compliance_sigma: float = 3e-4
    bias_sigma: float = 0.1
    shape_prior_sigma: float = 2.0
    smooth_sigma: float = 2.0
    convex_margin: float = 0.05
    update_every: int = 10
    relinearize_threshold: float = 1e-3
    shape_relinearize_threshold: float = 1e-2
    relinearize_skip: int = 1
    final_updates: int = 8
    warm_start: int = 20
    dogleg: float = 0.0
    lag: int = 40
    polish_steps: int = 10

    def __post_init__(self):
        if self.lag < 0 or 0 < self.lag <= self.warm_start + self.update_every:
            raise ValueError(f"0 (keep every keyframe) or more than warm_start + update_every "
                             f"= {self.warm_start + self.update_every} keyframes")


@dataclass
class Problem:
    """The graph's ingredients, built from a stream (pure numpy, no gtsam).

    Attributes
    ----------
    keyframes : (K,) int
        Sample index of each keyframe.
    owner : (n,) int
        Keyframe of each sample.
    A_R, A_t : (n, 3, 3), (n, 3) float
        Motion of B from the sample's keyframe to the sample (``T_i = A_i T_k``).
    steps : list of ((3, 3), (3,)) float
        Motion of B from each keyframe to the next, at the compliance ``compliance0``.
    steps_eps : list of tuples
        For each step, the same with each nuisance variable (compliance, bias x, bias y) moved
        by ``eps`` in turn (the odometry's sensitivity to them).
    eps : (3,) float
    compliance0 : float
    points, normals : list of (m_k, 3) float
        Each keyframe's contacts and object normals in its hand frame.
    dpoints : list of (m_k, 3, 3) float
        The contacts' derivatives with respect to the nuisance variables (m/N of compliance,
        m/N of bias).
    X0_R, X0_t : (3, 3), (3,) float
        Initial ``X_0``.
    radius0 : float
        Radius of the initial sphere, m.
    rolled : float
        Total angle rolled by the odometry, rad.
    cum_rolled : (n,) float
        Angle rolled from the first sample to each, rad.
    """

    keyframes: np.ndarray
    owner: np.ndarray
    A_R: np.ndarray
    A_t: np.ndarray
    steps: list
    steps_eps: list
    eps: float
    compliance0: float
    points: list
    normals: list
    dpoints: list
    X0_R: np.ndarray
    X0_t: np.ndarray
    radius0: float
    rolled: float
    cum_rolled: np.ndarray


@dataclass(frozen=True)
class Uncertainty:
    """The estimate's marginal 1-sigma uncertainty (from the graph's information, so only as
    right as its noise models).

    Attributes
    ----------
    rotation_deg, translation_mm : float
        The last keyframe's pose (the first is fixed by the gauge, so this is the
        uncertainty of the motion since then): RMS norm of the rotation and translation
        parts of the marginal covariance.
    surface_mm : float
        RMS over the explored region (the contacts' directions from O's origin) of the
        surface's radial 1 sigma.
    surface_max_mm : float
        Its largest value there.
    """

    rotation_deg: float
    translation_mm: float
    surface_mm: float
    surface_max_mm: float

    def __post_init__(self):
        for name in ("rotation_deg", "translation_mm", "surface_mm", "surface_max_mm"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"uncertainty: {name} must be a non-negative number")

    def to_dict(self) -> dict:
        return {"pose_rotation_1sigma_deg": self.rotation_deg,
                "pose_translation_1sigma_mm": self.translation_mm,
                "surface_1sigma_mm": self.surface_mm,
                "surface_1sigma_max_mm": self.surface_max_mm}


def pose_sigma(cov: np.ndarray) -> tuple[float, float]:
    """``(rotation deg, translation mm)``: RMS norms of a ``Pose3`` covariance's blocks."""
    return (float(np.degrees(np.sqrt(max(np.trace(cov[:3, :3]), 0.0)))),
            float(1e3 * np.sqrt(max(np.trace(cov[3:, 3:]), 0.0))))


def explored_directions(est, stream, count: int = 300) -> np.ndarray:
    """Unit directions in O of up to ``count`` sensed contacts spread over the run."""
    ok = np.flatnonzero(stream.valid)
    idx = ok[np.linspace(0, len(ok) - 1, min(count, len(ok))).round().astype(int)]
    x = np.concatenate([np.einsum("nji,nj->ni", est.R[idx], stream.lower[idx] - est.p[idx]),
                        np.einsum("nji,nj->ni", est.R[idx], stream.upper[idx] - est.p[idx])])
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def gauge_uncertainty(est, stream, cov_pose: np.ndarray, cov_shape: np.ndarray,
                      cfg: EstimatorConfig) -> Uncertainty:
    """:class:`Uncertainty` of the global model: ``r(d) = G(d)^-1/2`` is linear to first
    order in the scaled coefficients, ``dr = -G^-3/2 m(d) . dtheta / (2 scale^2)``."""
    d = explored_directions(est, stream)
    m = monomial_jet(d, cfg.degree, order=0)[0]
    G = m @ est.model.coefficients
    J = -0.5 * np.maximum(G, 1e-300)[:, None] ** -1.5 * m / cfg.scale**2
    sr = np.sqrt(np.maximum(np.einsum("np,pq,nq->n", J, cov_shape, J), 0.0)) * 1e3
    rot, tr = pose_sigma(cov_pose)
    return Uncertainty(rot, tr, float(np.sqrt(np.mean(sr**2))), float(sr.max()))


SLIP_MIN_DEG = 0.2  # a keyframe step whose motion departs from the odometry by more ...
SLIP_OVER_MEDIAN = 5.0  # ... and by this many times the median departure is a slip
GAP_MIN_S = 0.05  # contacts missing for longer than this is a dropout
REFINE_PASSES = 3  # solves across a dropout, each predicting its contacts from the last
SLIP_RELEASE_SIGMA = (0.1, 0.01)  # rad, m: the odometry factor across a slip
SLIP_MAX_DEG = 15.0  # a re-solve that turns the object further than this from the first
# estimate anywhere found no slip it could model (an unobservable rotation): it is discarded


@dataclass(frozen=True)
class Event:
    """A sensing fault the estimator found and modelled.

    Attributes
    ----------
    kind : str
        ``"slip"`` (the no-slip odometry factor was released across it) or ``"dropout"``
        (no contact sensed: the odometry turned about the fitted model's lower contact).
    t : float
        Start, s (a slip: the start of the keyframe step it lies in).
    duration : float
        s.
    size_deg : float
        A slip: the departure of the estimated motion from the odometry across it (once the
        factor is released), deg; else 0.
    """

    kind: str
    t: float
    duration: float
    size_deg: float = 0.0

    def __post_init__(self):
        if self.kind not in ("slip", "dropout") or not self.duration >= 0:
            raise ValueError(f"bad estimation event {self.kind!r} ({self.duration} s)")

    def to_dict(self) -> dict:
        return {"kind": self.kind, "t_s": self.t, "duration_s": self.duration,
                "size_deg": self.size_deg}


def slip_steps(P: Problem, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe steps whose estimated rotation departs from the rolling odometry's.

    The estimated motion of B between keyframes, ``R_{k+1} R_k^T``, against the odometry's
    ``dR_k``: rolling without slip makes them agree to the noise (hundredths of a degree);
    where the finger slid, the contacts pull the estimate away from the odometry.

    Returns
    -------
    steps : (s,) int
    departure_deg : (s,) float
    """
    if len(P.steps) < 3:
        return np.empty(0, int), np.empty(0)
    Rk = R[P.keyframes]
    moved = Rk[1:] @ np.swapaxes(Rk[:-1], 1, 2)
    odo = np.array([step[0] for step in P.steps])
    err = np.degrees(rotation_angle(moved @ np.swapaxes(odo, 1, 2)))
    bad = np.flatnonzero((err > SLIP_MIN_DEG) & (err > SLIP_OVER_MEDIAN * np.median(err)))
    return bad, err[bad]


def dropouts(stream: TactileStream) -> list[tuple[int, int]]:
    """Runs ``[a, b)`` of samples without both contacts, between two contacts (not before the
    first or after the last: the grasp and the release) and longer than ``GAP_MIN_S``."""
    ok = stream.valid
    if not ok.any():
        return []
    first = int(np.argmax(ok))
    last = len(ok) - int(np.argmax(ok[::-1]))
    edges = np.flatnonzero(np.diff(np.concatenate([[0], (~ok[first:last]).astype(int), [0]])))
    runs = [(first + a, first + b) for a, b in zip(edges[::2], edges[1::2])]
    return [(a, b) for a, b in runs if stream.t[b] - stream.t[a] > GAP_MIN_S]


@dataclass
class Estimate:
    """The estimator's result.

    Attributes
    ----------
    t : (n,) float
    R, p : (n, 3, 3), (n, 3) float
        Estimated ``T_B_O`` at every sample.
    model : GaugeModel
        The fitted surface, in the estimated O.
    mode : str
        ``"isam2"``, ``"isam2-lag"`` (the fixed-lag smoother, :attr:`EstimatorConfig.lag`),
        ``"batch"``, or the patch graph's ``"patches-isam2-lag"``, ``"patches-isam2"`` /
        ``"patches-batch"``.
    seconds : float
        Optimization wall time (graph building and solving).
    cpu_seconds : float
        The same in process CPU time (the figure for one core on a shared machine).
    keyframes : int
    contacts : int
    rolled_deg : float
    compliance : float
        Estimated finger-pad compliance, m/N (the object's width is ``q1 + compliance grip``).
    patches : Patches or None
        The surface patches (:mod:`.patch_estimator`; None for the global model).
    uncertainty : Uncertainty or None
        Marginal 1-sigma uncertainty (:func:`estimate` fills it in).
    events : tuple of Event
        Slips and dropouts found and modelled (:func:`estimate`).
    force_bias : (2,) float
        Estimated tangential bias of the force sensor (B's x, y), N.
    """

    t: np.ndarray
    R: np.ndarray
    p: np.ndarray
    model: GaugeModel
    mode: str
    seconds: float
    cpu_seconds: float
    keyframes: int
    contacts: int
    rolled_deg: float
    compliance: float
    patches: object = None
    uncertainty: Uncertainty | None = None
    events: tuple = ()
    force_bias: np.ndarray = field(default_factory=lambda: np.zeros(2))


def _keyframes(t: np.ndarray, angles: np.ndarray, cfg: EstimatorConfig) -> np.ndarray:
    """Sample indices of the keyframes: one every ``keyframe_angle`` rolled or
    ``keyframe_max_dt`` elapsed, ``(K,)`` int (the first is 0)."""
    keyframes, acc = [0], 0.0
    for i in range(1, len(t)):
        acc += angles[i - 1]
        if acc >= cfg.keyframe_angle or t[i] - t[keyframes[-1]] >= cfg.keyframe_max_dt:
            keyframes.append(i)
            acc = 0.0
    return np.array(keyframes)


def _accumulate(dR: np.ndarray, dt: np.ndarray, keyframes: np.ndarray):
    """Compose the increments from each sample's keyframe: ``T_i = A_i T_k``.

    Returns
    -------
    A_R, A_t : (n, 3, 3), (n, 3) float
    owner : (n,) int
    steps : list of ((3, 3), (3,))
        The motion from each keyframe to the next.
    """
    n = len(dR) + 1
    owner = np.searchsorted(keyframes, np.arange(n), side="right") - 1
    A_R, A_t, S_R, S_t = _accumulate_kernel(np.ascontiguousarray(dR, float),
                                            np.ascontiguousarray(dt, float), owner)
    return A_R, A_t, owner, list(zip(S_R, S_t))


@njit(cache=True)
def _accumulate_kernel(dR, dt, owner):  # pragma: no cover - compiled
    """:func:`_accumulate`'s products, compiled: a 3 x 3 product per sample in a Python loop
    was 7 % of a 600 s estimate (four passes over 600 000 samples)."""
    n = dR.shape[0] + 1
    A_R, A_t = np.empty((n, 3, 3)), np.empty((n, 3))
    S_R, S_t = np.empty((n, 3, 3)), np.empty((n, 3))
    steps = 0
    R, t = np.eye(3), np.zeros(3)
    A_R[0], A_t[0] = R, t
    for i in range(1, n):
        D = dR[i - 1]
        Rn, tn = np.empty((3, 3)), np.empty(3)
        for a in range(3):
            for b in range(3):
                Rn[a, b] = D[a, 0] * R[0, b] + D[a, 1] * R[1, b] + D[a, 2] * R[2, b]
            tn[a] = D[a, 0] * t[0] + D[a, 1] * t[1] + D[a, 2] * t[2] + dt[i - 1, a]
        R, t = Rn, tn
        if owner[i] != owner[i - 1]:
            S_R[steps], S_t[steps] = R, t
            steps += 1
            R, t = np.eye(3), np.zeros(3)
        A_R[i], A_t[i] = R, t
    return A_R, A_t, S_R[:steps].copy(), S_t[:steps].copy()


def build_problem(stream: TactileStream, cfg: EstimatorConfig, compliance0: float = 0.0,
                  odometry_lower: np.ndarray | None = None) -> Problem:
    """Keyframes, odometry (and its sensitivity to the pads' compliance), contact batches.

    ``odometry_lower (n, 3)``: the lower contacts the odometry turns about (default the
    stream's, NaN rows filled from earlier ones; :func:`extend_problem` passes them filled
    from before the stream's start).
    """
    n = len(stream)
    grip = stream.grip_or_zero()
    lower = stream.lower if odometry_lower is None else odometry_lower
    dR, dt = rolling_increments(stream.q, lower, compliance0 * grip)
    angles = rolled_angles(dR)
    keyframes = _keyframes(stream.t, angles, cfg)
    A_R, A_t, owner, steps = _accumulate(dR, dt, keyframes)
    # a tangential force bias b moves the sensed contacts by -(h + q1) b / grip (lower) and
    # -h b / grip (upper) in B's x, y: per newton of bias, the true ones are there
    h = stream.sensor_offset
    inv_grip = np.where(grip > MIN_GRIP, 1.0 / np.maximum(grip, MIN_GRIP), 0.0)
    k_low = np.zeros(n) if h is None else (h + stream.q[:, 0]) * inv_grip
    k_up = np.zeros(n) if h is None else h * inv_grip
    eps = NUISANCE_EPS
    # the odometry's sensitivity to each nuisance variable, by a forward difference
    moved = [rolling_increments(stream.q, lower, (compliance0 + eps[0]) * grip)]
    for j in (0, 1):
        shifted = np.array(lower, float, copy=True)
        shifted[:, j] += eps[1 + j] * k_low
        moved.append(rolling_increments(stream.q, shifted, compliance0 * grip))
    steps_eps = list(zip(*(_accumulate(*m, keyframes)[3] for m in moved)))
    valid = stream.valid
    zk = np.einsum("nji,j->ni", A_R, EZ)  # e_z of the sample's hand frame, in the keyframe's
    xk = np.einsum("nji,j->ni", A_R, np.array([1.0, 0.0, 0.0]))
    yk = np.einsum("nji,j->ni", A_R, np.array([0.0, 1.0, 0.0]))
    upper = stream.upper.copy()
    upper[:, 2] = stream.q[:, 0] + compliance0 * grip
    low = np.einsum("nji,nj->ni", A_R, stream.lower - A_t)
    up = np.einsum("nji,nj->ni", A_R, upper - A_t)
    points, normals, dpoints = [], [], []
    bounds = np.append(keyframes, n)
    for k in range(len(keyframes)):
        idx = np.arange(bounds[k], bounds[k + 1])
        idx = idx[valid[idx]]
        if len(idx) > cfg.contacts_per_keyframe:
            idx = idx[np.linspace(0, len(idx) - 1, cfg.contacts_per_keyframe).round().astype(int)]
        points.append(np.concatenate([low[idx], up[idx]]))
        normals.append(np.concatenate([-zk[idx], zk[idx]]))
        d_low = np.stack([np.zeros((len(idx), 3)), k_low[idx, None] * xk[idx],
                          k_low[idx, None] * yk[idx]], axis=2)
        d_up = np.stack([grip[idx, None] * zk[idx], k_up[idx, None] * xk[idx],
                         k_up[idx, None] * yk[idx]], axis=2)
        dpoints.append(np.concatenate([d_low, d_up]))
    first = np.argmax(valid) if valid.any() else 0
    centre = np.nan_to_num(0.5 * (stream.lower[first] + upper[first]))
    width = float(np.nanmedian(stream.q[:, 0] + compliance0 * grip))
    cum = np.concatenate([[0.0], np.cumsum(angles)])
    return Problem(keyframes, owner, A_R, A_t, steps, steps_eps, eps, compliance0, points,
                   normals, dpoints, np.eye(3), -centre, 0.5 * width, float(cum[-1]), cum)


def _tail(stream: TactileStream, start: int) -> TactileStream:
    grip = None if stream.grip is None else stream.grip[start:]
    return TactileStream(stream.t[start:], stream.q[start:], stream.lower[start:],
                         stream.upper[start:], grip, stream.sensor_offset)


def extend_problem(P: Problem, stream: TactileStream, cfg: EstimatorConfig) -> Problem:
    """:func:`build_problem` of a longer ``stream``, given ``P`` of its first samples.

    Everything up to the last (open) keyframe is causal and kept; only the samples from that
    keyframe on are processed (the cost is that of the new samples, not of the stream), and
    the frame, the gauge and the initial sphere are ``P``'s. The result equals
    ``build_problem(stream)`` up to those.
    """
    s0 = int(P.keyframes[-1])
    j = s0  # the odometry's lower contact at s0, filled from the last one sensed before
    while j > 0 and not np.all(np.isfinite(stream.lower[j])):
        j -= 1
    lower = fill_missing(stream.lower[j:])[s0 - j:]
    tail = build_problem(_tail(stream, s0), cfg, P.compliance0, odometry_lower=lower)
    closed = len(P.keyframes) - 1
    cum = np.concatenate([P.cum_rolled[:s0], P.cum_rolled[s0] + tail.cum_rolled])
    return Problem(np.concatenate([P.keyframes[:-1], s0 + tail.keyframes]),
                   np.concatenate([P.owner[:s0], closed + tail.owner]),
                   np.concatenate([P.A_R[:s0], tail.A_R]), np.concatenate([P.A_t[:s0], tail.A_t]),
                   P.steps + tail.steps, P.steps_eps + tail.steps_eps, P.eps, P.compliance0,
                   P.points[:-1] + tail.points, P.normals[:-1] + tail.normals,
                   P.dpoints[:-1] + tail.dpoints, P.X0_R, P.X0_t, P.radius0, float(cum[-1]),
                   cum)


def _pose(R, t):
    import gtsam

    return gtsam.Pose3(gtsam.Rot3(R), t)


def odometry_measurement(P: Problem, k: int):
    """``M0 = X_k^-1 X_{k+1} = A^-1`` and ``J_c = d Log(M0^-1 M(c)) / dc`` (6, 3) at the
    nuisance variables' initial values, in SI units (compliance m/N, bias N)."""
    import gtsam

    R, t = P.steps[k]
    M0 = _pose(R.T, -R.T @ t)
    J = np.empty((6, len(P.eps)))
    for j, (Re, te) in enumerate(P.steps_eps[k]):
        Me = _pose(Re.T, -Re.T @ te)
        J[:, j] = -gtsam.Pose3.Logmap(M0.inverse().compose(Me)) / P.eps[j]
    return M0, J


class _Graph:
    """Factories for the graph's factors and initial values."""

    def __init__(self, P: Problem, cfg: EstimatorConfig):
        import gtsam

        self.P, self.cfg = P, cfg
        self.X = lambda k: gtsam.symbol("x", k)
        self.S = gtsam.symbol("s", 0)
        self.C = gtsam.symbol("c", 0)
        sr, st = cfg.odom_sigma
        self.odom_noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(cfg.odom_huber),
            gtsam.noiseModel.Diagonal.Sigmas(np.array([sr, sr, sr, st, st, st])))
        self.theta0 = sphere_coefficients(cfg.degree, P.radius0) * cfg.scale**2

    def start(self):
        import gtsam

        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        X0 = gtsam.Pose3(gtsam.Rot3(self.P.X0_R), self.P.X0_t)
        g.add(gtsam.PriorFactorPose3(self.X(0), X0, gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
        g.add(gtsam.PriorFactorVector(self.S, self.theta0, gtsam.noiseModel.Isotropic.Sigma(
            len(self.theta0), self.cfg.shape_prior_sigma)))
        g.add(smoothness_factor(self.S, self.cfg.degree, self.cfg.smooth_sigma))
        g.add(nuisance_prior(self.C, self.cfg))
        v.insert(self.X(0), X0)
        v.insert(self.S, self.theta0)
        v.insert(self.C, nuisance0(self.P))
        return g, v

    def contacts(self, g, k: int) -> None:
        if len(self.P.points[k]):
            g.add(contact_factor(self.X(k), self.S, self.C, self.P.points[k], self.P.normals[k],
                                 self.P.dpoints[k] * NUISANCE_UNITS, nuisance0(self.P),
                                 self.cfg.degree, self.cfg.scale, self.cfg.noise))

    def odometry(self, g, k: int, released: bool = False):
        """Keyframe ``k``'s odometry factor; ``released``: across a slip, loose (0.1 rad,
        1 cm) so that the contacts decide where they can, while a rotation they cannot see
        (about a body's axis of symmetry) stays near the odometry's."""
        import gtsam

        sr, st = SLIP_RELEASE_SIGMA
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([sr, sr, sr, st, st, st])) \
            if released else self.odom_noise
        M0, J_c = odometry_measurement(self.P, k)
        g.add(odometry_factor(self.X(k), self.X(k + 1), self.C, M0, J_c * NUISANCE_UNITS,
                              nuisance0(self.P), noise))
        return M0


def nuisance0(P: Problem) -> np.ndarray:
    """The nuisance vector's initial value ``(compliance mm/N, bias x N, bias y N)``."""
    return np.array([P.compliance0 / MM_PER_N, 0.0, 0.0])


def nuisance_prior(key: int, cfg: EstimatorConfig):
    """The prior on the nuisance vector: compliance and force bias around 0."""
    import gtsam

    sigmas = np.array([cfg.compliance_sigma / MM_PER_N, cfg.bias_sigma, cfg.bias_sigma])
    return gtsam.PriorFactorVector(key, np.zeros(3), gtsam.noiseModel.Diagonal.Sigmas(sigmas))


def sample_poses(P: Problem, values, key) -> tuple[np.ndarray, np.ndarray]:
    """``T_B_O`` at every sample from the keyframes' ``X_k = T_O_B`` in ``values``.

    ``key(k)`` is keyframe ``k``'s gtsam key. Returns ``R (n, 3, 3)``, ``p (n, 3)``.
    """
    K = len(P.keyframes)
    XR = np.empty((K, 3, 3))
    Xt = np.empty((K, 3))
    for k in range(K):
        X = values.atPose3(key(k))
        XR[k], Xt[k] = X.rotation().matrix(), X.translation()
    # T_k = X_k^-1, T_i = A_i T_k
    TR = np.swapaxes(XR, 1, 2)
    Tp = -np.einsum("kij,kj->ki", TR, Xt)
    o = P.owner
    R = P.A_R @ TR[o]
    p = np.einsum("nij,nj->ni", P.A_R, Tp[o]) + P.A_t
    return R, p


def _result(P: Problem, stream, values, G: _Graph, cfg, mode, seconds, cpu) -> Estimate:
    R, p = sample_poses(P, values, G.X)
    K = len(P.keyframes)
    theta = convexify(values.atVector(G.S), cfg.degree, cfg.convex_margin) / cfg.scale**2
    model = GaugeModel(cfg.degree, theta)
    return Estimate(stream.t, R, p, model, mode, seconds, cpu, K,
                    int(sum(len(x) for x in P.points)), float(np.degrees(P.rolled)),
                    float(values.atVector(G.C)[0] * MM_PER_N),
                    force_bias=np.array(values.atVector(G.C)[1:3]))


def _isam2(cfg: EstimatorConfig, shape_dim: int):
    import gtsam

    params = gtsam.ISAM2Params()
    thresholds = gtsam.ISAM2ThresholdMap()
    thresholds.insert(("x", np.full(6, cfg.relinearize_threshold)))
    thresholds.insert(("c", np.full(3, cfg.relinearize_threshold)))
    thresholds.insert(("s", np.full(shape_dim, cfg.shape_relinearize_threshold)))
    params.setRelinearizeThreshold(thresholds)
    params.relinearizeSkip = cfg.relinearize_skip
    if cfg.dogleg:
        dl = gtsam.ISAM2DoglegParams()
        dl.setInitialDelta(cfg.dogleg)
        params.setOptimizationParams(dl)
    if cfg.lag:
        return gtsam.IncrementalFixedLagSmoother(float(cfg.lag), params)
    return gtsam.ISAM2(params)


def fixed_lag_update(smoother, graph, values, now: int, lag: int, kept, pose_key,
                     frozen: dict) -> None:
    """One update of a fixed-lag smoother on keyframe indices (its timestamps).

    The new poses in ``values`` are stamped with their keyframe, the ``kept`` keys with
    ``now``, so they never leave; the poses of the keyframes about to be marginalized (stamped
    before ``now - lag``) are recorded in ``frozen`` (keyframe -> ``gtsam.Pose3``, from 0 on)
    at their last estimate. ``pose_key(k)``: keyframe ``k``'s key.
    """
    import gtsam  # heavy: only when estimating

    stamps = {key: float(now) for key in kept}
    for key in values.keys():
        if gtsam.Symbol(key).chr() == ord("x"):
            stamps[key] = float(gtsam.Symbol(key).index())
    while len(frozen) < now - lag:
        k = len(frozen)
        frozen[k] = smoother.calculateEstimatePose3(pose_key(k))
    smoother.update(graph, values, stamps)


class IncrementalEstimator:
    """iSAM2 fed as the samples arrive: :meth:`add` chunks, :meth:`current`, :meth:`finish`.

    A keyframe's odometry enters the graph as soon as the next keyframe starts, and its
    contacts once it is closed (every sample up to the next keyframe is in); iSAM2 updates
    every ``update_every`` keyframes. The graph's ingredients are causal (a keyframe's
    factors never change once closed), so each :meth:`add` processes only the samples from
    the open keyframe on (:func:`extend_problem`); the object frame and the initial sphere
    of the shape prior (its diameter the median finger separation) are those of the first
    chunk with a contact: fed in chunks it builds :func:`estimate`'s graph up to those.

    With ``cfg.lag`` the smoother is a fixed-lag one on keyframe indices (the timestamps):
    the surface and the nuisance vector are stamped with the newest keyframe at every update,
    so they never leave; a keyframe's pose is kept from its last estimate in the window.
    """

    def __init__(self, cfg: EstimatorConfig | None = None):
        self.cfg = cfg or EstimatorConfig()
        self._stream: TactileStream | None = None
        self._isam = None
        self._G: _Graph | None = None
        self._P: Problem | None = None
        self._odometry = 0  # odometry factors in the graph (keyframes 0..this have values)
        self._contacts = 0  # keyframes whose contacts are in the graph
        self._pending = 0  # keyframes added since the last iSAM2 update
        self._last = None  # the newest keyframe's pose
        self._frozen: dict = {}  # keyframes 0.. -> their poses when they left (cfg.lag)
        self._polished = None  # polish()'s values, until the next add
        self.seconds = 0.0
        self.cpu_seconds = 0.0

    def add(self, chunk: TactileStream, closing: bool = False, progress=None) -> None:
        """Append samples (later than the ones so far) and update the estimate."""
        import gtsam

        t0, c0 = time.perf_counter(), time.process_time()
        self._polished = None
        self._stream = chunk if self._stream is None else _concat([self._stream, chunk])
        if not self._stream.valid.any():
            return
        P = build_problem(self._stream, self.cfg) if self._P is None else \
            extend_problem(self._P, self._stream, self.cfg)
        if self._isam is None:
            self._G = _Graph(P, self.cfg)
            self._g, self._v = self._G.start()
            self._last = self._v.atPose3(self._G.X(0))
            self._isam = _isam2(self.cfg, len(self._G.theta0))
        G = self._G
        G.P = self._P = P
        K = len(P.keyframes)
        closed = K if closing else K - 1
        while self._contacts < closed or self._odometry < K - 1:
            if self._odometry < min(K - 1, self._contacts + 1):
                k = self._odometry
                self._last = self._last.compose(G.odometry(self._g, k))
                self._v.insert(G.X(k + 1), self._last)
                self._odometry += 1
                self._pending += 1
            if self._contacts < closed and self._contacts <= self._odometry:
                G.contacts(self._g, self._contacts)
                self._contacts += 1
                if progress is not None:
                    progress.update()
            if self._pending >= self.cfg.update_every:
                self._flush()
        if closing or self._pending:
            self._flush()
        if closing:
            isam = self._isam.getISAM2() if self.cfg.lag else self._isam
            for _ in range(self.cfg.final_updates):  # relinearize what moved, until nothing does
                res = isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(),
                                  force_relinearize=True)
                if res.getVariablesRelinearized() == 0:
                    break
        self.seconds += time.perf_counter() - t0
        self.cpu_seconds += time.process_time() - c0

    def _flush(self) -> None:
        import gtsam

        if self._odometry <= self.cfg.warm_start:
            # the first keyframes: the shape is barely determined and Gauss-Newton from the
            # initial sphere can overshoot; Levenberg-Marquardt gives iSAM2 its starting point
            graph = gtsam.NonlinearFactorGraph(
                self._isam.getFactors() if self.cfg.lag else self._isam.getFactorsUnsafe())
            graph.push_back(self._g)
            start = gtsam.Values(self._isam.calculateEstimate())  # empty before the first
            start.insert(self._v)
            opt = gtsam.LevenbergMarquardtOptimizer(graph, start).optimize()
            for key in self._v.keys():
                self._v.update(key, opt.atPose3(key) if gtsam.Symbol(key).chr() == ord("x")
                               else opt.atVector(key))
        if self.cfg.lag:
            self._update_window()
        else:
            self._isam.update(self._g, self._v)
        self._g, self._v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        self._last = self._isam.calculateEstimatePose3(self._G.X(self._odometry))
        self._pending = 0

    def _update_window(self) -> None:
        """A fixed-lag update (the class docstring): stamps for the new poses, the surface
        and the nuisance vector; keep the poses about to leave the window."""
        G = self._G
        fixed_lag_update(self._isam, self._g, self._v, self._odometry, self.cfg.lag,
                         (G.S, G.C), G.X, self._frozen)

    def current(self) -> Estimate:
        """The estimate of every sample so far (the open keyframe's contacts not yet in)."""
        if self._isam is None:
            raise ValueError("no contact sensed yet: nothing to estimate")
        return _result(self._P, self._stream, self.values(), self._G, self.cfg,
                       "isam2-lag" if self.cfg.lag else "isam2", self.seconds, self.cpu_seconds)

    def values(self):
        """Every variable's estimate (``gtsam.Values``): the smoother's, and with a lag the
        poses of the keyframes that left its window (or :meth:`polish`'s, until more
        samples arrive)."""
        import gtsam  # heavy: only when estimating

        if self._polished is not None:
            return gtsam.Values(self._polished)
        values = self._isam.calculateEstimate()
        for k, X in self._frozen.items():
            values.insert(self._G.X(k), X)
        return values

    def polish(self) -> None:
        """With a lag, Gauss-Newton steps (``cfg.polish_steps``) on the whole graph.

        Marginalized keyframes keep their factors linearized at the surface of their time
        (on 120 s of rolling the final surface was 10 % further from the truth for it); the
        steps relinearize every factor at the final estimate. Each is linear in the
        keyframes: the graph is a chain joined by one surface and one nuisance vector.
        """
        if not self._frozen:  # nothing marginalized: iSAM2 has relinearized everything
            return
        t0, c0 = time.perf_counter(), time.process_time()
        _, g, _ = _batch_graph(self._P, self.cfg)
        self._polished = gauss_newton(g, self.values(), self.cfg.polish_steps)
        self.seconds += time.perf_counter() - t0
        self.cpu_seconds += time.process_time() - c0

    @property
    def problem(self) -> Problem:
        """The graph's ingredients built from the samples so far."""
        return self._P

    @property
    def window(self) -> int:
        """Keyframe poses in the smoother (all of them without a lag)."""
        return self._odometry + 1 - len(self._frozen)

    def uncertainty(self, est: Estimate) -> Uncertainty:
        """Marginal 1-sigma uncertainty of ``est`` (this estimator's current estimate)."""
        K = self._odometry
        return gauge_uncertainty(est, self._stream, self._isam.marginalCovariance(self._G.X(K)),
                                 self._isam.marginalCovariance(self._G.S), self.cfg)

    def finish(self, progress=None) -> Estimate:
        """Close the last keyframe, converge, and return the estimate."""
        empty = TactileStream(np.empty(0), np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 3)),
                              None if self._stream is None or self._stream.grip is None
                              else np.empty(0),
                              None if self._stream is None else self._stream.sensor_offset)
        self.add(empty, closing=True, progress=progress)
        self.polish()
        return self.current()


def _concat(chunks: list[TactileStream]) -> TactileStream:
    if len(chunks) == 1:
        return chunks[0]
    grip = None if any(c.grip is None for c in chunks) else np.concatenate([c.grip for c in chunks])
    return TactileStream(*(np.concatenate([getattr(c, f) for c in chunks])
                           for f in ("t", "q", "lower", "upper")), grip,
                         chunks[0].sensor_offset)


def levenberg_marquardt(graph, values):
    """gtsam's Levenberg-Marquardt with damping proportional to ``diag(J^T J)``.

    The graph's columns differ in scale by orders of magnitude (one shape vector on every
    contact, hundreds of poses on a few each). With gtsam's default uniform damping
    ``lambda I`` and its default ceiling ``lambda <= 1e5``, a long recording (120 s of
    exploratory rolling: the odometry's drift makes the start poor) hit the ceiling before
    any step lowered the error, and the optimizer returned its initial values: the initial
    sphere, silently. Damping along ``diag(J^T J)`` is invariant to those scales (the first
    step already succeeds there); the ceiling is raised so that giving up is the exception.
    """
    import gtsam  # heavy: only when estimating

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    params.setRelativeErrorTol(1e-7)
    params.setAbsoluteErrorTol(1e-9)
    params.setDiagonalDamping(True)
    params.setlambdaUpperBound(1e12)
    return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()


def estimate(stream: TactileStream, cfg: EstimatorConfig | None = None, batch: bool = False,
             progress: bool = False) -> Estimate:
    """Estimate shape and poses from a stream.

    Parameters
    ----------
    stream : TactileStream
    cfg : EstimatorConfig, optional
    batch : bool
        Levenberg-Marquardt over the whole graph instead of incremental iSAM2.
    progress : bool
        A tqdm bar (stderr) over the keyframes.

    Returns
    -------
    Estimate
    """
    import gtsam  # heavy: only when estimating
    from tqdm import tqdm

    cfg = cfg or EstimatorConfig()
    bar = tqdm(desc="estimate", unit="kf", disable=not progress, leave=False)
    if not batch:
        gaps = dropouts(stream)
        if cfg.lag and gaps:  # a window far from converged would leave (EstimatorConfig.lag)
            cfg = replace(cfg, lag=0)
        inc, est = _online(stream, cfg, bar)
        bar.close()
        residual = fit_residual_mm(est, stream)
        if cfg.lag and not residual <= FIT_FAIL_MM:
            # keyframes that left the window with a wrong estimate lock it in (90 s of
            # rolling a rounded box: 130 mm of chamfer with the lag, 0.55 mm in full)
            pywarnings.warn(f"the fixed-lag estimate does not fit its contacts (RMS "
                            f"{residual:.3g} mm): smoothed again with every keyframe kept",
                            stacklevel=2)
            spent = (est.seconds, est.cpu_seconds)
            cfg = replace(cfg, lag=0)
            inc, est = _online(stream, cfg, None)
            est.seconds, est.cpu_seconds = est.seconds + spent[0], est.cpu_seconds + spent[1]
        values = inc.values()
        est.uncertainty = inc.uncertainty(est)
        slips = slip_steps(inc.problem, est.R)
        if not len(slips[0]) and not gaps:
            return est
        return _refine(stream, cfg, inc.problem, values, est, slips, gaps)
    t0, c0 = time.perf_counter(), time.process_time()
    P = build_problem(stream, cfg)
    G, g, v = _batch_graph(P, cfg, progress=bar)
    values = levenberg_marquardt(g, v)
    bar.close()
    est = _result(P, stream, values, G, cfg, "batch", time.perf_counter() - t0,
                  time.process_time() - c0)
    marginals = gtsam.Marginals(g, values)
    est.uncertainty = gauge_uncertainty(
        est, stream, marginals.marginalCovariance(G.X(len(P.keyframes) - 1)),
        marginals.marginalCovariance(G.S), cfg)
    gaps = dropouts(stream)
    slips = slip_steps(P, est.R)
    if len(slips[0]) or gaps:
        return _refine(stream, cfg, P, values, est, slips, gaps)
    return est


def _online(stream: TactileStream, cfg: EstimatorConfig, progress):
    """iSAM2 over the whole stream, polished: ``(IncrementalEstimator, Estimate)``."""
    inc = IncrementalEstimator(cfg)
    inc.add(stream, closing=True, progress=progress)
    inc.polish()
    return inc, inc.current()


def gauss_newton(graph, values, steps: int, rtol: float = POLISH_RTOL):
    """At most ``steps`` Gauss-Newton steps from ``values``, each kept only if it lowers the
    graph's error, until one lowers it by less than ``rtol`` of it (a polish from a nearby
    solution: no damping, no line search)."""
    error = graph.error(values)
    for _ in range(steps):
        trial = values.retract(graph.linearize(values).optimize())
        trial_error = graph.error(trial)
        if not trial_error < error:
            break
        values, error, gain = trial, trial_error, error - trial_error
        if gain < rtol * error:
            break
    return values


def _batch_graph(P: Problem, cfg: EstimatorConfig, released=(), progress=None):
    """The whole graph and its odometry-chain start; ``released`` steps across slips."""
    G = _Graph(P, cfg)
    g, v = G.start()
    G.contacts(g, 0)
    X = v.atPose3(G.X(0))
    released = set(int(k) for k in released)
    for k in range(len(P.keyframes) - 1):
        X = X.compose(G.odometry(g, k, released=k in released))
        v.insert(G.X(k + 1), X)
        G.contacts(g, k + 1)
        if progress is not None:
            progress.update()
    return G, g, v


def _refine(stream, cfg, P: Problem, values, est: Estimate, slips, gaps) -> Estimate:
    """Model the faults found in a first estimate and solve again (batch, from it).

    Across a slip the odometry factor is released; in a dropout the odometry turns about
    the lower contact the first estimate's model predicts (its support point along the
    finger's normal, at the estimated pose) instead of the last one sensed. A re-solve that
    turns the object by over ``SLIP_MAX_DEG`` from the first estimate anywhere released a
    rotation the contacts cannot see (a false slip on a body of revolution): it is discarded
    with its slips, and ``est`` (with its uncertainty) kept.
    """
    import gtsam

    t0, c0 = time.perf_counter(), time.process_time()
    out = est
    first_values = values
    for _ in range(REFINE_PASSES if gaps else 1):  # a better pose predicts a better contact
        lower = fill_missing(stream.lower)
        for a, b in gaps:
            u = -out.R[a:b, 2, :]  # -R^T e_z: the lower finger's normal in O
            c = np.einsum("nij,nj->ni", out.R[a:b], out.model.support_point(u)) + out.p[a:b]
            lower[a:b, :2] = c[:, :2]
        P2 = build_problem(stream, cfg, P.compliance0, odometry_lower=lower)
        G, g, v = _batch_graph(P2, cfg, released=slips[0])
        for key in v.keys():
            if gtsam.Symbol(key).chr() == ord("x"):
                v.update(key, values.atPose3(key))
            else:
                v.update(key, values.atVector(key))
        values = levenberg_marquardt(g, v)
        out = _result(P2, stream, values, G, cfg, est.mode,
                      est.seconds + time.perf_counter() - t0,
                      est.cpu_seconds + time.process_time() - c0)
    solved = values
    if len(slips[0]):
        moved = np.degrees(rotation_angle(out.R @ np.swapaxes(est.R, 1, 2)))
        if moved.max() > SLIP_MAX_DEG:
            if not gaps:
                return est
            return _refine(stream, cfg, P, first_values, est, (np.empty(0, int), np.empty(0)),
                           gaps)
    marginals = gtsam.Marginals(g, solved)
    out.uncertainty = gauge_uncertainty(
        out, stream, marginals.marginalCovariance(G.X(len(P2.keyframes) - 1)),
        marginals.marginalCovariance(G.S), cfg)
    kf = P.keyframes
    # the slip's size: the released step's departure from the odometry, once released
    Rk = out.R[kf]
    moved = Rk[1:] @ np.swapaxes(Rk[:-1], 1, 2)
    events = [Event("slip", float(stream.t[kf[k]]), float(stream.t[kf[k + 1]] - stream.t[kf[k]]),
                    float(np.degrees(rotation_angle(moved[k] @ P.steps[k][0].T))))
              for k in slips[0]]
    events += [Event("dropout", float(stream.t[a]),
                     float(stream.t[min(b, len(stream) - 1)] - stream.t[a])) for a, b in gaps]
    out.events = tuple(sorted(events, key=lambda e: e.t))
    return out
