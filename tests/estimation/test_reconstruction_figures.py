"""The reconstruction figures of evaluation.md, on cases with known answers."""

import numpy as np
import pytest

from dexroll.geometry import Ellipsoid, Sphere
from dexroll.geometry.rotations import exp_so3
from dexroll.metrics.reconstruction import (
    accuracy_mm,
    chamfer_mm,
    coverage,
    fscore_1mm,
    pose_figures,
    pose_rotation_rms_deg,
    pose_translation_rms_mm,
    reconstruction_figures,
    rotation_drift_deg_per_rev,
    sample_surface,
)


@pytest.fixture(scope="module")
def truth():
    return sample_surface(Sphere(0.02), 20000, seed=1)


@pytest.mark.slow
@pytest.mark.parametrize("dr, chamfer, fscore", [
    (0.0, 0.0, 1.0),
    (0.5e-3, 0.5, 1.0),
    (2.0e-3, 2.0, 0.0),
])
def test_concentric_spheres(truth, dr, chamfer, fscore):
    est = sample_surface(Sphere(0.02 + dr), 20000, seed=2)
    assert chamfer_mm(est, truth) == pytest.approx(chamfer, abs=0.02)
    assert accuracy_mm(est, truth) == pytest.approx(chamfer, abs=0.02)
    assert fscore_1mm(est, truth) == pytest.approx(fscore, abs=1e-9)


def test_coverage_of_a_band():
    body = Sphere(0.02)
    tru = sample_surface(body, 20000, seed=3)
    a = np.linspace(0, 2 * np.pi, 4000)
    ring = 0.02 * np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1)
    # a 2 mm band (|z| <= 1 mm) on a sphere of radius 20 mm covers sin(asin(1/20)) = 1/20
    assert coverage(tru, ring) == pytest.approx(1 / 20, abs=0.005)


def _motion(m=50, seed=0):
    rng = np.random.default_rng(seed)
    R = exp_so3(np.cumsum(rng.normal(0, 0.05, (m, 3)), axis=0))
    p = np.cumsum(rng.normal(0, 1e-3, (m, 3)), axis=0)
    return R, p


def test_pose_figures_are_zero_for_any_object_frame():
    R, p = _motion()
    G = exp_so3(np.array([0.3, -1.0, 2.0]))
    g = np.array([0.01, -0.02, 0.005])
    # the same motion described in another object frame O' = O G (origin moved by g)
    R2 = R @ G
    p2 = p + np.einsum("nij,j->ni", R, g)
    assert pose_rotation_rms_deg(R2, R) == pytest.approx(0.0, abs=1e-9)
    assert pose_translation_rms_mm(R2, p2, R, p) == pytest.approx(0.0, abs=1e-9)


def test_pose_figures_measure_a_known_error():
    R, p = _motion()
    E = exp_so3(np.array([0.0, 0.0, np.radians(1.0)]))
    # a constant 1 degree error of every relative rotation after t0
    R2 = np.concatenate([R[:1], np.einsum("ij,njk->nik", E, R[1:] @ R[0].T) @ R[0]])
    expected = np.sqrt((len(R) - 1) / len(R))
    assert pose_rotation_rms_deg(R2, R) == pytest.approx(expected, rel=1e-6)
    p2 = p + np.array([0.0, 1e-3, 0.0])
    p2[0] = p[0]
    assert pose_translation_rms_mm(R, p2, R, p) == pytest.approx(expected, rel=1e-6)
    assert rotation_drift_deg_per_rev(R2, R) > 0


def test_figures_of_a_perfect_estimate_in_another_frame():
    body = Ellipsoid([0.03, 0.025, 0.02])
    R, p = _motion(20)
    G = exp_so3(np.array([0.5, 0.2, -0.1]))
    # the same body described in O' = O G: its axes turned by G^T
    contacts = p[:, None] + np.einsum("nij,kj->nki", R, body.sample_points(2, seed=1))
    f = reconstruction_figures(
        _Rotated(body, G), R @ G, p, body, R, p, contacts, count=8000)
    assert f.chamfer_mm < 0.02
    assert f.fscore_1mm == pytest.approx(1.0)
    assert f.pose_rotation_rms_deg < 1e-6
    assert f.pose_translation_rms_mm < 1e-6
    # the JSON figures (report.json keys and Parquet columns), in evaluation.md's order
    assert list(f.to_dict()) == [
        "accuracy_mm", "chamfer_mm", "chamfer_explored_mm", "fscore_1mm",
        "fscore_explored_1mm", "coverage", "pose_rotation_rms_deg", "pose_translation_rms_mm",
        "rotation_drift_deg_per_rev", "rolled_true_deg"]
    assert f.to_dict()["chamfer_mm"] == f.chamfer_mm
    poses = pose_figures(R @ G, p, R, p)
    assert poses.to_dict() == {k: f.to_dict()[k] for k in (
        "pose_rotation_rms_deg", "pose_translation_rms_mm", "rotation_drift_deg_per_rev")}


class _Rotated:
    """``body`` seen from a frame rotated by ``G`` (points ``x' = G^T x``)."""

    def __init__(self, body, G):
        self.body, self.G = body, G

    def mesh(self, subdivisions=4):
        V, F = self.body.mesh(subdivisions)
        return V @ self.G, F

    def radial_point(self, d):
        return self.body.radial_point(np.atleast_2d(d) @ self.G.T) @ self.G
