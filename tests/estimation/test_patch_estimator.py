"""The surface-patch estimator on rollout-generated streams (truth from the chart-free
rollout), and its pieces against closed forms."""

import numpy as np
import pytest

from dexroll.estimation.estimator import EstimatorConfig
from dexroll.estimation.patch_estimator import (
    PatchConfig,
    Patches,
    estimate_patches,
    fit_gauge_model,
)
from dexroll.estimation.synthetic import synthetic_stream
from dexroll.geometry import Ellipsoid
from dexroll.geometry.body import fibonacci_directions
from dexroll.metrics.reconstruction import (
    pose_rotation_rms_deg,
    reconstruction_figures,
    rotation_errors_deg,
)

BODY = Ellipsoid([0.03, 0.025, 0.02])
L = 0.025


@pytest.fixture(scope="module")
def run():
    return synthetic_stream(BODY, duration=8.0, rate=100.0, seed=3)


@pytest.fixture(scope="module")
def online(run):
    return estimate_patches(run[0])


def _figures(est, stream, truth):
    c = np.stack([stream.upper, stream.lower], 1)
    return reconstruction_figures(est.model, est.R, est.p, truth.body, truth.R, truth.p, c,
                                  count=8000)


@pytest.mark.slow
def test_accuracy_online(run, online):
    stream, truth = run
    f = _figures(online, stream, truth)
    assert f.chamfer_explored_mm < 0.5
    assert f.fscore_explored_1mm > 0.95
    assert f.pose_rotation_rms_deg < 1.0
    assert f.pose_translation_rms_mm < 1.0
    assert online.model.convexity() > 0
    assert online.mode == "patches-isam2-lag"


@pytest.mark.slow
def test_patches_are_convex_and_cover_the_contacts(online):
    P = online.patches
    assert len(P) >= 20 and P.contacts.sum() == online.contacts
    K = np.stack([P.params[:, [3, 4]], P.params[:, [4, 5]]], axis=1)
    assert np.linalg.eigvalsh(K)[:, 0].min() > PatchConfig().convex_margin - 0.01
    np.testing.assert_allclose(np.linalg.det(P.axes), 1.0, atol=1e-9)


@pytest.mark.slow
def test_patches_lie_on_the_true_surface(run, online):
    """The patches' points, carried into the true O by the poses at t0, are on the body."""
    stream, truth = run
    pts, nrm, which = online.patches.sample(0.004, 9)
    B = pts @ online.R[0].T + online.p[0]
    x = (B - truth.p[0]) @ truth.R[0]
    r = np.linalg.norm(x, axis=1)
    rt = np.linalg.norm(BODY.radial_point(x / r[:, None]), axis=1)
    well_seen = online.patches.contacts[which] >= 10
    assert np.sqrt(np.mean((r - rt)[well_seen] ** 2)) < 0.3e-3


@pytest.mark.slow
def test_batch_agrees_with_online(run, online):
    stream, truth = run
    b = estimate_patches(stream, batch=True)
    assert b.mode == "patches-batch"
    assert pose_rotation_rms_deg(b.R, truth.R) < 1.0
    assert pose_rotation_rms_deg(b.R, online.R) < 0.5


def _sphere_patches(r, centre, count=60):
    n = fibonacci_directions(count)
    axes = []
    for d in n:
        a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        t1 = np.cross(a, d)
        t1 /= np.linalg.norm(t1)
        axes.append(np.column_stack([t1, np.cross(d, t1), d]))
    params = np.tile([0.0, 0.0, 0.0, L / r, 0.0, L / r], (count, 1))
    return Patches(np.arange(count), centre + r * n, np.array(axes), params,
                   np.full(count, 50), L)


def test_patch_samples_of_a_sphere():
    r, c = 0.02, np.array([0.001, 0.0, -0.002])
    pts, nrm, _ = _sphere_patches(r, c).sample(0.003, 25)
    d = np.linalg.norm(pts - c, axis=1)
    # the second-order expansion of r - sqrt(r^2 - rho^2): off by rho^4 / (8 r^3) at rho
    assert np.abs(d - r).max() < 1.05 * 0.003**4 / (8 * r**3)
    np.testing.assert_allclose(np.einsum("ni,ni->n", nrm, (pts - c) / d[:, None]), 1.0,
                               atol=1e-3)


@pytest.mark.slow
def test_the_fitted_model_of_sphere_patches_is_the_sphere():
    r = 0.021
    model = fit_gauge_model(_sphere_patches(r, np.zeros(3), 150), PatchConfig(),
                            EstimatorConfig(), 0.025)
    radii = np.linalg.norm(model.radial_point(fibonacci_directions(200)), axis=1)
    np.testing.assert_allclose(radii, r, atol=0.02e-3)
    assert model.convexity() > 0


@pytest.mark.parametrize("kwargs", [{"cells": 4}, {"neighbours": 0}, {"length": 0.0},
                                    {"passes": 0}, {"degree": 5}, {"update_every": 0},
                                    {"lag": -1}, {"lag": 40, "update_every": 40}])
def test_bad_patch_config(kwargs):
    with pytest.raises(ValueError):
        PatchConfig(**kwargs)


@pytest.mark.slow
def test_marginal_uncertainty(run, online):
    stream, truth = run
    u = online.uncertainty
    assert 0 < u.surface_mm <= u.surface_max_mm
    assert 0 < u.rotation_deg and 0 < u.translation_mm
    assert rotation_errors_deg(online.R, truth.R)[-1] < 3 * u.rotation_deg


@pytest.mark.slow
def test_the_fixed_lag_smoother_agrees_with_the_full_one(run):
    """A lag of 10 keyframes (most of the 64 marginalized), polished by Gauss-Newton on the
    whole graph at the end, against every keyframe kept."""
    stream, truth = run
    short = estimate_patches(stream, pcfg=PatchConfig(update_every=5, lag=10))
    full = estimate_patches(stream, pcfg=PatchConfig(update_every=5, lag=0))
    assert short.mode == "patches-isam2-lag" and full.mode == "patches-isam2"
    assert short.keyframes > 30
    err_short, err_full = (pose_rotation_rms_deg(e.R, truth.R) for e in (short, full))
    assert err_short < err_full + 0.1  # 0.89 deg against 0.22 before the final polish
    # the window's dense information against the Bayes tree's marginals
    assert short.uncertainty.surface_mm == pytest.approx(full.uncertainty.surface_mm, rel=0.5)
