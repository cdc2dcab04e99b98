"""Reconstruction figures (``docs/evaluation.md``): an estimated surface and poses against truth.

One implementation, used by ``report.json`` (``dexroll estimate``), ``benchmarks/estimate.py``
and the tests.

Surfaces are compared in B at the first timestamp: each body is placed there with its own
pose (estimated, true). Distances are point-to-surface, from points sampled uniformly by area:
the distance of ``x`` to a densely sampled reference surface is the distance to the tangent
plane at the nearest reference sample (exact to ``O(h^2 kappa)`` for sample spacing ``h``).

Pose figures compare relative motions and are independent of the estimator's (arbitrary)
object frame: the estimated motion ``D_est(t) = T_est(t) T_est(t0)^-1`` (a motion of B) is
compared with the true one, rotation by the angle of ``D_est_R D_true_R^T`` and translation by
where each moves the true object's origin at ``t0``. This equals the error of
``T(t0)^-1 T(t)`` once the estimated frame is aligned with the true one at ``t0``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dexroll.geometry.rotations import rotation_angle

THRESHOLD = 1e-3  # m: the 1 mm of fscore_1mm and coverage
REGION_RADIUS = 3e-3  # m: a surface point within this of a contact is "explored"


@dataclass(frozen=True)
class SurfaceSample:
    """Points sampled uniformly by area on a surface, with unit outward normals.

    Attributes
    ----------
    points, normals : (n, 3) float
    """

    points: np.ndarray
    normals: np.ndarray

    def transformed(self, R: np.ndarray, p: np.ndarray) -> SurfaceSample:
        """The sample moved by the pose ``(R (3, 3), p (3,))``."""
        return SurfaceSample(self.points @ R.T + p, self.normals @ R.T)

    def subset(self, mask: np.ndarray) -> SurfaceSample:
        return SurfaceSample(self.points[mask], self.normals[mask])


def sample_surface(body, count: int = 20000, seed: int = 0, subdivisions: int = 5) -> SurfaceSample:
    """Sample a convex body's surface uniformly by area, in O.

    Points are drawn on the triangles of ``body.mesh(subdivisions)`` by area and pushed
    radially onto the surface; normals interpolate the mesh's area-weighted vertex normals.

    Parameters
    ----------
    body : ConvexBody
    count : int
    seed : int

    Returns
    -------
    SurfaceSample
    """
    rng = np.random.default_rng(seed)
    V, F = body.mesh(subdivisions)
    tri = V[F]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # 2 * area * unit normal
    area = 0.5 * np.linalg.norm(fn, axis=1)
    vn = np.zeros_like(V)
    for k in range(3):
        np.add.at(vn, F[:, k], fn)
    vn /= np.linalg.norm(vn, axis=1, keepdims=True)
    idx = rng.choice(len(F), size=count, p=area / area.sum())
    s = np.sqrt(rng.random(count))
    r2 = rng.random(count)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    pts = np.einsum("nk,nki->ni", w, tri[idx])
    nrm = np.einsum("nk,nki->ni", w, vn[F[idx]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return SurfaceSample(body.radial_point(pts), nrm)


def sample_mesh(vertices: np.ndarray, faces: np.ndarray, count: int = 20000, seed: int = 0
                ) -> SurfaceSample:
    """Sample a triangle mesh uniformly by area (points on the triangles, face normals).

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
        Outward-oriented triangles.
    """
    rng = np.random.default_rng(seed)
    tri = np.asarray(vertices, float)[np.asarray(faces)]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(fn, axis=1)
    keep = area > 0
    tri, fn, area = tri[keep], fn[keep], area[keep]
    idx = rng.choice(len(tri), size=count, p=area / area.sum())
    s = np.sqrt(rng.random(count))
    r2 = rng.random(count)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    pts = np.einsum("nk,nki->ni", w, tri[idx])
    return SurfaceSample(pts, fn[idx] / (2 * area[idx, None]))


def surface_distance(points: np.ndarray, reference: SurfaceSample) -> np.ndarray:
    """Unsigned point-to-surface distances, ``(n,)`` metres.

    Parameters
    ----------
    points : (n, 3) float
    reference : SurfaceSample
        A dense sample of the reference surface.
    """
    from scipy.spatial import cKDTree

    pts = np.atleast_2d(points)
    _, j = cKDTree(reference.points).query(pts)
    d = pts - reference.points[j]
    return np.abs(np.einsum("ni,ni->n", d, reference.normals[j]))


def _masked(sample: SurfaceSample, mask) -> SurfaceSample:
    return sample if mask is None else sample.subset(np.asarray(mask, bool))


def accuracy_mm(estimate: SurfaceSample, truth: SurfaceSample, region=None) -> float:
    """Mean distance from the estimated surface's contacted region to the true surface, mm.

    Parameters
    ----------
    estimate, truth : SurfaceSample
        Both in the same frame (B at ``t0``).
    region : (n_est,) bool, optional
        The estimate's contacted region (all of it if omitted).
    """
    est = _masked(estimate, region)
    return float(np.mean(surface_distance(est.points, truth)) * 1e3)


def chamfer_mm(estimate: SurfaceSample, truth: SurfaceSample, est_region=None,
               true_region=None) -> float:
    """Symmetric mean distance (estimate to truth, truth to estimate), mm.

    ``est_region`` / ``true_region`` restrict the points each direction averages over (the
    explored region); the surfaces they are measured against are whole.
    """
    a = surface_distance(_masked(estimate, est_region).points, truth)
    b = surface_distance(_masked(truth, true_region).points, estimate)
    return float(0.5 * (np.mean(a) + np.mean(b)) * 1e3)


def fscore_1mm(estimate: SurfaceSample, truth: SurfaceSample, est_region=None,
               true_region=None, threshold: float = THRESHOLD) -> float:
    """F-score at ``threshold`` (1 mm): harmonic mean of precision and recall."""
    a = surface_distance(_masked(estimate, est_region).points, truth)
    b = surface_distance(_masked(truth, true_region).points, estimate)
    precision = float(np.mean(a <= threshold))
    recall = float(np.mean(b <= threshold))
    return 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)


def near_points(points: np.ndarray, contacts: np.ndarray, radius: float) -> np.ndarray:
    """``(n,)`` bool: which points lie within ``radius`` of any contact point."""
    from scipy.spatial import cKDTree

    contacts = np.asarray(contacts, float)
    contacts = contacts[np.all(np.isfinite(contacts), axis=1)]
    if len(contacts) == 0:
        return np.zeros(len(points), bool)
    d, _ = cKDTree(contacts).query(points, distance_upper_bound=radius)
    return np.isfinite(d)


def coverage(truth_O: SurfaceSample, contacts_O: np.ndarray, threshold: float = THRESHOLD) -> float:
    """Fraction of the true surface within ``threshold`` (1 mm) of a measured contact point.

    Parameters
    ----------
    truth_O : SurfaceSample
        The true surface in the true object frame.
    contacts_O : (m, 3) float
        Measured contact points mapped into the true object frame by the true poses.
    """
    return float(np.mean(near_points(truth_O.points, contacts_O, threshold)))


def _relative_rotations(R: np.ndarray) -> np.ndarray:
    R = np.asarray(R, float)
    return R @ R[0].T


def rotation_errors_deg(R_est: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    """Angle of ``(R_est(t) R_est(t0)^T) (R_true(t) R_true(t0)^T)^T`` per sample, deg, ``(m,)``."""
    E = _relative_rotations(R_est) @ np.swapaxes(_relative_rotations(R_true), -1, -2)
    return np.degrees(rotation_angle(E))


def pose_rotation_rms_deg(R_est: np.ndarray, R_true: np.ndarray) -> float:
    """RMS over time of the relative-rotation error, degrees.

    Parameters
    ----------
    R_est, R_true : (m, 3, 3) float
        Orientations ``R_BO`` at the same instants.
    """
    return float(np.sqrt(np.mean(rotation_errors_deg(R_est, R_true) ** 2)))


def pose_translation_rms_mm(R_est: np.ndarray, p_est: np.ndarray, R_true: np.ndarray,
                            p_true: np.ndarray) -> float:
    """RMS over time of the relative-translation error, mm.

    The estimated motion of B ``T_est(t) T_est(t0)^-1`` moves the true object's origin at
    ``t0``; the error is its distance from the true origin at ``t``.

    Parameters
    ----------
    R_est, R_true : (m, 3, 3) float
    p_est, p_true : (m, 3) float
    """
    R_est, p_est, p_true = (np.asarray(a, float) for a in (R_est, p_est, p_true))
    moved = np.einsum("nij,j->ni", _relative_rotations(R_est), p_true[0] - p_est[0]) + p_est
    return float(np.sqrt(np.mean(np.sum((moved - p_true) ** 2, axis=1))) * 1e3)


def rolled_angle_deg(R_true: np.ndarray) -> float:
    """Total angle rolled: the sum of the rotation angles between consecutive samples, deg."""
    R = np.asarray(R_true, float)
    return float(np.degrees(np.sum(rotation_angle(R[1:] @ np.swapaxes(R[:-1], -1, -2)))))


def rotation_drift_deg_per_rev(R_est: np.ndarray, R_true: np.ndarray) -> float:
    """Final relative-rotation error per 360 degrees rolled, degrees."""
    rolled = rolled_angle_deg(R_true)
    final = float(rotation_errors_deg(R_est[[0, -1]], R_true[[0, -1]])[-1])
    return final / max(rolled / 360.0, 1e-12)


@dataclass(frozen=True)
class PoseFigures:
    """The pose figures of ``evaluation.md`` (all that is computed when the true shape is
    unknown).

    Attributes
    ----------
    pose_rotation_rms_deg : float
        RMS relative-rotation error, deg.
    pose_translation_rms_mm : float
        RMS relative-translation error (of the true object's origin at ``t0``), mm.
    rotation_drift_deg_per_rev : float
        Final relative-rotation error per 360 deg rolled, deg.
    """

    pose_rotation_rms_deg: float
    pose_translation_rms_mm: float
    rotation_drift_deg_per_rev: float

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ReconstructionFigures:
    """All reconstruction figures of ``evaluation.md`` for one estimate.

    Attributes
    ----------
    accuracy_mm : float
        Mean distance of the explored estimated surface from the true surface, mm.
    chamfer_mm : float
        Symmetric Chamfer distance of the whole surfaces, mm.
    chamfer_explored_mm : float
        The same over the explored regions (within ``REGION_RADIUS`` of a contact), mm.
    fscore_1mm : float
        F-score at 1 mm of the whole surfaces, in [0, 1].
    fscore_explored_1mm : float
        The same over the explored regions, in [0, 1].
    coverage : float
        Fraction of the true surface within 1 mm of a contact, in [0, 1].
    pose_rotation_rms_deg, pose_translation_rms_mm, rotation_drift_deg_per_rev : float
        The pose figures, deg, mm and deg (:class:`PoseFigures`).
    rolled_true_deg : float
        The true angle rolled, deg (the estimate's own is the report's ``rolled_deg``).
    """

    accuracy_mm: float
    chamfer_mm: float
    chamfer_explored_mm: float
    fscore_1mm: float
    fscore_explored_1mm: float
    coverage: float
    pose_rotation_rms_deg: float
    pose_translation_rms_mm: float
    rotation_drift_deg_per_rev: float
    rolled_true_deg: float

    def to_dict(self) -> dict:
        """The figures by name, in ``evaluation.md``'s order (``report.json``'s keys)."""
        return dataclasses.asdict(self)


def pose_figures(R_est: np.ndarray, p_est: np.ndarray, R_true: np.ndarray,
                 p_true: np.ndarray) -> PoseFigures:
    """The pose figures of ``evaluation.md`` for poses ``T_B_O`` at the same ``m`` instants.

    Parameters
    ----------
    R_est, p_est, R_true, p_true : (m, 3, 3), (m, 3) float

    Returns
    -------
    PoseFigures
    """
    return PoseFigures(pose_rotation_rms_deg(R_est, R_true),
                       pose_translation_rms_mm(R_est, p_est, R_true, p_true),
                       rotation_drift_deg_per_rev(R_est, R_true))


def reconstruction_figures(
    est_body,
    R_est: np.ndarray,
    p_est: np.ndarray,
    true_body,
    R_true: np.ndarray,
    p_true: np.ndarray,
    contacts_B: np.ndarray,
    count: int = 20000,
    seed: int = 0,
) -> ReconstructionFigures:
    """All reconstruction figures of ``evaluation.md`` for one estimate.

    Parameters
    ----------
    est_body, true_body : ConvexBody
        The fitted model (in the estimator's O) and the true object (in its own O);
        either may also be a triangle mesh ``(vertices, faces)`` (a baseline's estimate, or
        a true shape known only by its support map, meshed over its normals).
    R_est, p_est, R_true, p_true : (m, 3, 3), (m, 3) float
        Poses ``T_B_O`` at the same ``m`` instants (the first is ``t0``).
    contacts_B : (m, k, 3) float
        Measured contact points in B at each instant (``k`` = 2: upper and lower; NaN = none).

    Returns
    -------
    ReconstructionFigures
    """
    R_est, p_est, R_true, p_true = (np.asarray(a, float) for a in (R_est, p_est, R_true, p_true))
    c = np.asarray(contacts_B, float)
    c = c.reshape(c.shape[0], -1, 3)
    # contacts in each object frame, by each frame's own poses
    c_est_O = np.einsum("nji,nkj->nki", R_est, c - p_est[:, None]).reshape(-1, 3)
    c_true_O = np.einsum("nji,nkj->nki", R_true, c - p_true[:, None]).reshape(-1, 3)
    est_O = (sample_mesh(*est_body, count=count, seed=seed) if isinstance(est_body, tuple)
             else sample_surface(est_body, count, seed))
    true_O = (sample_mesh(*true_body, count=count, seed=seed + 1) if isinstance(true_body, tuple)
              else sample_surface(true_body, count, seed + 1))
    est_region = near_points(est_O.points, c_est_O, REGION_RADIUS)
    true_region = near_points(true_O.points, c_true_O, REGION_RADIUS)
    est = est_O.transformed(R_est[0], p_est[0])
    tru = true_O.transformed(R_true[0], p_true[0])
    return ReconstructionFigures(
        accuracy_mm=accuracy_mm(est, tru, est_region),
        chamfer_mm=chamfer_mm(est, tru),
        chamfer_explored_mm=chamfer_mm(est, tru, est_region, true_region),
        fscore_1mm=fscore_1mm(est, tru),
        fscore_explored_1mm=fscore_1mm(est, tru, est_region, true_region),
        coverage=coverage(true_O, c_true_O),
        pose_rotation_rms_deg=pose_rotation_rms_deg(R_est, R_true),
        pose_translation_rms_mm=pose_translation_rms_mm(R_est, p_est, R_true, p_true),
        rotation_drift_deg_per_rev=rotation_drift_deg_per_rev(R_est, R_true),
        rolled_true_deg=rolled_angle_deg(R_true),
    )
