"""Shape and pose from local surface patches, in a sparse gtsam factor graph.

The variables are the keyframes' ``X_k = T_O_B`` and the pads' compliance (as in
:mod:`.estimator`, with the same keyframes, rolling odometry and gauge: O's axes are B's at
``t0``, its origin the midpoint of the first two contacts), and one 6-parameter quadric
height-field patch per region of the surface that contact has explored
(:mod:`.patch_factors`). The regions are the cells of a fixed set of ``cells`` directions
on the sphere (Fibonacci): a convex body's surface is parametrized by its outward normal, and
a contact whose estimated normal in O, ``R_X u_B``, is nearest to direction ``d_j`` belongs
to cell ``j``. A patch is created the first time a contact lands in its cell: its anchor is
the mean of those first contacts and their mean normal, both in O at the estimated pose.

Factors, each on few variables, so the graph is sparse (each keyframe's factors touch its
pose, the compliance and the few patches its contacts fall in; a patch touches the keyframes
that saw it and its neighbours):

* a contact factor per (keyframe, patch) with the keyframe's contacts in that cell;
* a weak prior on each new patch: the sphere whose diameter is the median finger separation
  (the data's own scale; no shape family is favoured beyond it);
* continuity (height and normal) between each patch and the already-created patches of the
  ``neighbours`` nearest cells, both ways: the patches form one smooth surface;
* a convexity hinge on each patch's curvature matrix (a barrier: kept during the fit).

Association is fixed when a keyframe enters (online: at the pose iSAM2 predicts for it); the
batch mode runs the graph twice, associating the second time at the first pass's poses.

The planner's model is fitted from the patches afterwards (:func:`fit_gauge_model`): the
gauge model of :mod:`~dexroll.geometry.fitted_model` through points and normals sampled on
each patch over its cell, by linear least squares with the roughness prior, then made
strictly convex (:func:`~dexroll.geometry.fitted_model.convexify`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dexroll.estimation.estimator import (
    MM_PER_N,
    NUISANCE_UNITS,
    Estimate,
    EstimatorConfig,
    Problem,
    Uncertainty,
    build_problem,
    dropouts,
    fixed_lag_update,
    gauss_newton,
    levenberg_marquardt,
    nuisance0,
    nuisance_prior,
    odometry_measurement,
    pose_sigma,
    sample_poses,
)
from dexroll.estimation.factors import odometry_factor
from dexroll.estimation.patch_factors import (
    height_jet,
    patch_contact_factor,
    patch_continuity_factor,
    patch_convexity_factor,
    patch_curvature_factor,
)
from dexroll.estimation.stream import TactileStream
from dexroll.geometry.body import fibonacci_directions
from dexroll.geometry.fitted_model import (
    GaugeModel,
    convexify,
    gauge_jet,
    roughness_matrix,
    sphere_coefficients,
)


@dataclass(frozen=True)
class PatchConfig:
    """Settings of the patch graph (defaults: measured on 30 s synthetic runs).

    Attributes
    ----------
    cells : int
        Directions (Fibonacci) whose cells on the sphere of normals are the patches' regions.
    neighbours : int
        Continuity factors join a patch to the patches of this many nearest cells.
    length : float
        ``L``, the patches' length scale, m.
    prior_sigma : (3,) float
        Prior on a new patch: height, slopes, curvature (dimensionless; ``L`` units).
    continuity_sigma : float
        Height mismatch between neighbouring patches, m.
    continuity_normal_sigma : float
        Normal mismatch between neighbouring patches, rad.
    curvature_sigma : float
        Curvature mismatch between neighbouring patches (dimensionless, ``L`` units; 0:
        no curvature factor).
    convex_margin : float
        Smallest allowed eigenvalue of a patch's curvature matrix times ``L``.
    convex_sigma : float
        The convexity hinge's scale.
    passes : int
        Batch mode: graphs built (each associating at the previous pass's poses).
    degree : int
        Degree of the fitted gauge model.
    samples : int
        Points sampled on each patch for the fitted model (rings of 8 about the anchor).
    update_every : int
        Online: keyframes between smoother updates (the first update also gets the global
        estimator's Levenberg-Marquardt start).
    lag : int
        Online: keyframes kept in the smoother (0: all), more than ``update_every``. Older
        keyframes' poses are marginalized (gtsam's ``IncrementalFixedLagSmoother``), each
        kept at its last estimate; the patches and the nuisance vector never leave. Their
        marginals join the patches the old keyframes saw into one dense clique, whose size
        is bounded by ``cells``; an update's cost grows until every cell has its patch, then
        stays. Once every sample is in, Gauss-Newton steps on the whole graph
        (``EstimatorConfig.polish_steps``, at most) relinearize the factors the old keyframes
        left with; iSAM2's own final relinearizations are then skipped. Measured on 1 kHz
        ``dataset synth`` recordings of an ellipsoid (CPU real-time factor, 30 s / 120 s /
        600 s, before the polish, which costs 10-15 %): every 10 keyframes without a lag
        9.7x / 3.1x / 1.5x; with a lag of 40, 22x / 15x; every 40 with a lag of 80, 29x /
        31x / 33x; with the polish and without the final relinearizations (30 s / 600 s)
        31x / 31x. With the polish the accuracy is that of the full smoother.
    """

    cells: int = 150
    neighbours: int = 6
    length: float = 0.025
    prior_sigma: tuple = (0.2, 0.5, 1.0)
    continuity_sigma: float = 1e-4
    continuity_normal_sigma: float = 0.02
    curvature_sigma: float = 0.2
    convex_margin: float = 0.02
    convex_sigma: float = 1e-3
    passes: int = 2
    degree: int = 6
    samples: int = 25
    update_every: int = 40
    lag: int = 80

    def __post_init__(self):
        if self.cells < 12 or self.neighbours < 1 or self.length <= 0 or self.passes < 1:
            raise ValueError("patch graph: cells >= 12, neighbours >= 1, length > 0, passes >= 1")
        if self.degree < 2 or self.degree % 2:
            raise ValueError("patch graph: the fitted model's degree must be even, >= 2")
        if self.update_every < 1 or self.lag < 0 or 0 < self.lag <= self.update_every:
            raise ValueError("patch graph: update_every >= 1, lag 0 or more than update_every")


@dataclass(frozen=True)
class Patches:
    """The estimated patches, in O.

    Attributes
    ----------
    cells : (J,) int
        Each patch's cell.
    origins : (J, 3) float
        Anchors, m.
    axes : (J, 3, 3) float
        Anchor frames (columns ``t1, t2, n``).
    params : (J, 6) float
        Height-field parameters (:mod:`.patch_factors`).
    contacts : (J,) int
        Contacts on each patch.
    length : float
        ``L``, m.
    """

    cells: np.ndarray
    origins: np.ndarray
    axes: np.ndarray
    params: np.ndarray
    contacts: np.ndarray
    length: float

    def __len__(self) -> int:
        return len(self.cells)

    def sample(self, radius: float, count: int = 25) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
        """Points and outward normals on every patch within ``radius`` (m) of its anchor.

        Returns
        -------
        points, normals : (J * count, 3) float
        patch : (J * count,) int
        """
        rings = max(1, (count - 1) // 8)
        rho = np.concatenate([[0.0], np.repeat(np.arange(1, rings + 1) / rings, 8)])[:count]
        ang = np.concatenate([[0.0], np.tile(np.arange(8) * np.pi / 4, rings)])[:count]
        ang = ang + np.concatenate([[0.0], np.repeat(np.arange(rings) * np.pi / 8, 8)])[:count]
        u = rho * np.cos(ang) * radius / self.length
        v = rho * np.sin(ang) * radius / self.length
        pts, nrm = [], []
        for o, E, p in zip(self.origins, self.axes, self.params):
            f, fu, fv = height_jet(p, u, v)[:3]
            pts.append(o + self.length * np.column_stack([u, v, f]) @ E.T)
            n = np.column_stack([-fu, -fv, np.ones_like(fu)])
            nrm.append((n / np.linalg.norm(n, axis=1, keepdims=True)) @ E.T)
        patch = np.repeat(np.arange(len(self)), len(u))
        return np.concatenate(pts), np.concatenate(nrm), patch

    def to_dict(self) -> dict:
        return {"cells": self.cells.tolist(), "origins_m": self.origins.tolist(),
                "axes": self.axes.tolist(), "params": self.params.tolist(),
                "contacts": self.contacts.tolist(), "length_m": self.length}


def _frame(n: np.ndarray) -> np.ndarray:
    """An orthonormal frame ``(t1, t2, n)`` (columns) with the given unit third axis."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(a, n)
    t1 /= np.linalg.norm(t1)
    return np.column_stack([t1, np.cross(n, t1), n])


class PatchGraph:
    """The patch graph's factors and values, built keyframe by keyframe (module docstring)."""

    def __init__(self, P: Problem, cfg: EstimatorConfig, pcfg: PatchConfig):
        import gtsam  # heavy: only when estimating

        self.P, self.cfg, self.pcfg = P, cfg, pcfg
        self.X = lambda k: gtsam.symbol("x", k)
        self.Q = lambda j: gtsam.symbol("p", j)
        self.C = gtsam.symbol("c", 0)
        self.dirs = fibonacci_directions(pcfg.cells)
        cosines = self.dirs @ self.dirs.T
        self.near = np.argsort(-cosines, axis=1)[:, 1:pcfg.neighbours + 1]
        self.patch_of = {}  # cell -> patch index
        self.origins, self.axes, self.counts, self.cells = [], [], [], []
        sr, st = cfg.odom_sigma
        self.odom_noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(cfg.odom_huber),
            gtsam.noiseModel.Diagonal.Sigmas(np.array([sr, sr, sr, st, st, st])))
        L = pcfg.length
        self.p0 = np.array([0.0, 0.0, 0.0, L / P.radius0, 0.0, L / P.radius0])
        h, g, k = pcfg.prior_sigma
        self.prior_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([h, g, g, k, k, k]))

    def start(self):
        import gtsam

        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        X0 = gtsam.Pose3(gtsam.Rot3(self.P.X0_R), self.P.X0_t)
        g.add(gtsam.PriorFactorPose3(self.X(0), X0, gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
        g.add(nuisance_prior(self.C, self.cfg))
        v.insert(self.X(0), X0)
        v.insert(self.C, nuisance0(self.P))
        return g, v

    def odometry(self, g, k: int):
        M0, J_c = odometry_measurement(self.P, k)
        g.add(odometry_factor(self.X(k), self.X(k + 1), self.C, M0, J_c * NUISANCE_UNITS,
                              nuisance0(self.P), self.odom_noise))
        return M0

    def _new_patch(self, g, v, cell: int, x: np.ndarray, n: np.ndarray) -> int:
        import gtsam

        j = len(self.origins)
        n = n / np.linalg.norm(n)
        self.patch_of[cell] = j
        self.origins.append(x)
        self.axes.append(_frame(n))
        self.counts.append(0)
        self.cells.append(cell)
        g.add(gtsam.PriorFactorVector(self.Q(j), self.p0, self.prior_noise))
        g.add(patch_convexity_factor(self.Q(j), self.pcfg.convex_margin, self.pcfg.convex_sigma))
        v.insert(self.Q(j), self.p0.copy())
        L = self.pcfg.length
        for other in self.near[cell]:
            i = self.patch_of.get(int(other))
            if i is None:
                continue
            mid = 0.5 * (self.origins[i] + x)
            for a, b in ((j, i), (i, j)):
                uv0 = self.axes[a][:, :2].T @ (mid - self.origins[a]) / L
                g.add(patch_continuity_factor(
                    self.Q(a), self.Q(b), self.origins[a], self.axes[a], self.origins[b],
                    self.axes[b], uv0, L, self.pcfg.continuity_sigma,
                    self.pcfg.continuity_normal_sigma))
            if self.pcfg.curvature_sigma > 0:
                g.add(patch_curvature_factor(self.Q(j), self.Q(i), self.axes[j], self.axes[i],
                                             self.pcfg.curvature_sigma))
        return j

    def contacts(self, g, v, k: int, X) -> None:
        """Keyframe ``k``'s contacts, associated at its pose ``X`` (``gtsam.Pose3``)."""
        pts, nrm, dpts = self.P.points[k], self.P.normals[k], self.P.dpoints[k]
        if not len(pts):
            return
        R, t = X.rotation().matrix(), X.translation()
        x_O = pts @ R.T + t
        u_O = nrm @ R.T
        cell = np.argmax(u_O @ self.dirs.T, axis=1)
        for c in np.unique(cell):
            sel = cell == c
            j = self.patch_of.get(int(c))
            if j is None:
                j = self._new_patch(g, v, int(c), x_O[sel].mean(0), u_O[sel].mean(0))
            self.counts[j] += int(sel.sum())
            g.add(patch_contact_factor(
                self.X(k), self.Q(j), self.C, self.origins[j], self.axes[j], pts[sel],
                nrm[sel], dpts[sel] * NUISANCE_UNITS, nuisance0(self.P),
                self.pcfg.length, self.cfg.noise))

    def patches(self, values) -> Patches:
        J = len(self.origins)
        return Patches(np.array(self.cells, int), np.array(self.origins).reshape(J, 3),
                       np.array(self.axes).reshape(J, 3, 3),
                       np.array([values.atVector(self.Q(j)) for j in range(J)]).reshape(J, 6),
                       np.array(self.counts, int), self.pcfg.length)


def fit_gauge_model(patches: Patches, pcfg: PatchConfig, cfg: EstimatorConfig,
                    radius0: float) -> GaugeModel:
    """The planner's smooth model through the patches (module docstring).

    Each patch is sampled over a disc of the radius of its cell (``0.6`` of the cells'
    spacing, times ``radius0``); the gauge model's ``Phi = 1`` at each point and its
    gradient along the patch's normal there, weighted by the patch's share of the data, in
    linear least squares with the roughness factor of :mod:`.factors` and a weak prior on the
    sphere of ``radius0``; refit twice with each row scaled by the current ``|grad Phi|``
    (so that a row measures a distance, in m, and an angle), then made strictly convex.
    """
    L = pcfg.degree
    scale = cfg.scale
    spacing = np.sqrt(4 * np.pi / pcfg.cells)
    pts, nrm, which = patches.sample(0.6 * spacing * radius0, pcfg.samples)
    w = np.minimum(1.0, patches.contacts[which] / 10.0)
    theta0 = sphere_coefficients(L, radius0) * scale**2
    W = roughness_matrix(L) / cfg.smooth_sigma
    prior = np.eye(len(theta0)) / cfg.shape_prior_sigma
    theta = theta0
    for _ in range(3):
        phi, grad, _, basis, basis_grad = gauge_jet(pts, theta / scale**2, L, with_basis=True)
        gn = np.linalg.norm(grad, axis=1)
        # Phi - 1 over |grad Phi|: the distance to first order
        Ad = (basis / scale**2) / gn[:, None] * (w / cfg.noise.sigma_d)[:, None]
        bd = (1.0 / gn) * (w / cfg.noise.sigma_d)
        # (I - n n^T) grad Phi / |grad Phi|: the normal's error, 3 rows per point
        Pn = np.eye(3) - nrm[:, :, None] * nrm[:, None, :]
        An = np.einsum("nij,npj->nip", Pn, basis_grad) / scale**2 / gn[:, None, None]
        An = (An * (w / cfg.noise.sigma_n)[:, None, None]).reshape(-1, len(theta))
        A = np.vstack([Ad, An, W, prior])
        b = np.concatenate([bd, np.zeros(len(An) + len(W)), prior @ theta0])
        theta = np.linalg.lstsq(A, b, rcond=None)[0]
    theta = convexify(theta, L, cfg.convex_margin)
    return GaugeModel(L, theta / scale**2)


def _isam2(cfg: EstimatorConfig, lag: int):
    import gtsam

    params = gtsam.ISAM2Params()
    thresholds = gtsam.ISAM2ThresholdMap()
    thresholds.insert(("x", np.full(6, cfg.relinearize_threshold)))
    thresholds.insert(("c", np.full(3, cfg.relinearize_threshold)))
    thresholds.insert(("p", np.full(6, cfg.relinearize_threshold)))
    params.setRelinearizeThreshold(thresholds)
    params.relinearizeSkip = cfg.relinearize_skip
    if lag:
        return gtsam.IncrementalFixedLagSmoother(float(lag), params)
    return gtsam.ISAM2(params)


def _height_variances(graph, values, G: PatchGraph) -> np.ndarray | None:
    """Marginal variance of every patch's height, (J,), from the dense information matrix
    of ``graph`` linearized at ``values`` (a bounded window: poses, nuisance, patches); None
    where that matrix is not positive definite."""
    import gtsam

    order, offsets, at = gtsam.Ordering(), {}, 0
    dims = values.dims()
    for key in values.keys():
        order.push_back(key)
        offsets[key] = at
        at += dims[key]
    Lam, _ = graph.linearize(values).hessian(order)
    rows = np.array([offsets[G.Q(j)] for j in range(len(G.cells))], int)
    E = np.zeros((at, len(rows)))
    E[rows, np.arange(len(rows))] = 1.0
    try:
        C = np.linalg.cholesky(Lam)
    except np.linalg.LinAlgError:  # not positive definite at these values: the Bayes tree's
        return None
    Y = np.linalg.solve(C, E)  # e^T Lam^-1 e = |C^-1 e|^2 with Lam = C C^T
    return np.einsum("ij,ij->j", Y, Y)


def _build(P: Problem, cfg, pcfg, poses=None):
    """The whole graph, associating at ``poses`` (values holding every ``X_k``) or at the
    odometry's."""
    G = PatchGraph(P, cfg, pcfg)
    g, v = G.start()
    X = v.atPose3(G.X(0))
    for k in range(len(P.keyframes)):
        if k:
            X = X.compose(G.odometry(g, k - 1))
            v.insert(G.X(k), X)
        G.contacts(g, v, k, X if poses is None else poses.atPose3(G.X(k)))
    if poses is not None:
        for k in range(len(P.keyframes)):
            v.update(G.X(k), poses.atPose3(G.X(k)))
        v.update(G.C, poses.atVector(G.C))
    return G, g, v


def estimate_patches(stream: TactileStream, cfg: EstimatorConfig | None = None,
                     pcfg: PatchConfig | None = None, batch: bool = False) -> Estimate:
    """Shape and poses from a stream with the patch graph (module docstring).

    Parameters
    ----------
    stream : TactileStream
    cfg : EstimatorConfig, optional
        Keyframes, noise, odometry, compliance, iSAM2 settings and the fitted model's
        regularization (shared with :func:`~.estimator.estimate`).
    pcfg : PatchConfig, optional
    batch : bool
        Levenberg-Marquardt over the whole graph (``passes`` times) instead of iSAM2.

    Returns
    -------
    Estimate
        ``mode`` is ``"patches-isam2-lag"`` (``"patches-isam2"`` with ``pcfg.lag = 0``) or
        ``"patches-batch"``; ``patches`` holds them.
    """
    import gtsam

    cfg = cfg or EstimatorConfig()
    pcfg = pcfg or PatchConfig()
    t0, c0 = time.perf_counter(), time.process_time()
    if not stream.valid.any():
        raise ValueError("no contact sensed: nothing to estimate")
    P = build_problem(stream, cfg)
    K = len(P.keyframes)
    lag = 0
    if batch:
        values = None
        for _ in range(pcfg.passes):
            G, g, v = _build(P, cfg, pcfg, values)
            values = levenberg_marquardt(g, v)
    else:
        G = PatchGraph(P, cfg, pcfg)
        g, v = G.start()
        # after a dropout the window can be far from converged when its keyframes leave (as
        # in the global estimator): such a stream is smoothed in full
        lag = 0 if dropouts(stream) else pcfg.lag
        smoother = _isam2(cfg, lag)
        isam = smoother.getISAM2() if lag else smoother
        frozen = {}  # with a lag: keyframes 0.. -> their poses when they left the window
        whole = gtsam.NonlinearFactorGraph()  # every factor, for the final polish
        last = v.atPose3(G.X(0))
        pending = 0
        for k in range(K):
            if k:
                last = last.compose(G.odometry(g, k - 1))
                v.insert(G.X(k), last)
            G.contacts(g, v, k, last)
            pending += 1
            if pending >= pcfg.update_every or k == K - 1:
                if k <= max(cfg.warm_start, pcfg.update_every):
                    # a robust start (the first updates), as in the global estimator
                    graph = gtsam.NonlinearFactorGraph(
                        smoother.getFactors() if lag else isam.getFactorsUnsafe())
                    graph.push_back(g)
                    start = gtsam.Values(smoother.calculateEstimate()) if isam.size() else \
                        gtsam.Values()
                    start.insert(v)
                    opt = levenberg_marquardt(graph, start)
                    for key in v.keys():
                        v.update(key, opt.atPose3(key) if gtsam.Symbol(key).chr() == ord("x")
                                 else opt.atVector(key))
                whole.push_back(g)
                if lag:  # only poses leave: the patches and the nuisance vector are kept
                    fixed_lag_update(smoother, g, v, k, lag,
                                     (G.C, *(G.Q(j) for j in range(len(G.cells)))), G.X, frozen)
                else:
                    isam.update(g, v)
                g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
                last = smoother.calculateEstimatePose3(G.X(k))
                pending = 0
        # iSAM2's last relinearizations, unless the polish below relinearizes everything
        # anyway (a third of a 30 s estimate, for the same result)
        for _ in range(0 if frozen else cfg.final_updates):
            res = isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), force_relinearize=True)
            if res.getVariablesRelinearized() == 0:
                break
        values = smoother.calculateEstimate()
        # the surface's 1 sigma: each patch's height along its normal (its anchor's radius);
        # with a lag from the window's dense information matrix (bounded; one marginal per
        # patch from the Bayes tree cost 28 ms each, three quarters of a 30 s estimate)
        heights = _height_variances(smoother.getFactors(), values, G) if lag else None
        if heights is None:
            heights = [smoother.marginalCovariance(G.Q(j))[0, 0] for j in range(len(G.cells))]
        for j, X in frozen.items():
            values.insert(G.X(j), X)
        if frozen:
            # marginalized keyframes keep their factors linearized at the patches of their
            # time: Gauss-Newton steps on the whole graph relinearize everything (on 8 s of
            # rolling, lag 40: rotation RMS 0.36 deg without, against 0.22 deg kept in full)
            values = gauss_newton(whole, values, cfg.polish_steps)
        marginals = smoother
    if batch:
        marginals = gtsam.Marginals(g, values)
        heights = [marginals.marginalCovariance(G.Q(j))[0, 0] for j in range(len(G.cells))]
    patches = G.patches(values)
    model = fit_gauge_model(patches, pcfg, cfg, P.radius0)
    R, p = sample_poses(P, values, G.X)
    mode = "patches-batch" if batch else ("patches-isam2-lag" if lag else "patches-isam2")
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    sh = np.sqrt(np.maximum(np.asarray(heights, float), 0.0)) * pcfg.length * 1e3
    rot, tr = pose_sigma(marginals.marginalCovariance(G.X(K - 1)))
    return Estimate(stream.t, R, p, model, mode, seconds, cpu, K,
                    int(sum(len(x) for x in P.points)), float(np.degrees(P.rolled)),
                    float(values.atVector(G.C)[0] * MM_PER_N), patches,
                    Uncertainty(rot, tr, float(np.sqrt(np.mean(sh**2))), float(sh.max())),
                    force_bias=np.array(values.atVector(G.C)[1:3]))
