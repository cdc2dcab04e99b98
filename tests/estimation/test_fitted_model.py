"""The fitted gauge model: exact ellipsoids, derivatives, model files, planner-facing maps."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dexroll.geometry import Ellipsoid, load_model, save_model
from dexroll.geometry.fitted_model import (
    GaugeModel,
    gauge_jet,
    gauge_jet_compiled,
    monomial_exponents,
    monomial_jet,
    roughness_matrix,
    sphere_coefficients,
)


def ellipsoid_model(axes, degree=6):
    rng = np.random.default_rng(0)
    d = rng.normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    target = np.sum((d / np.asarray(axes)) ** 2, axis=1)
    M = monomial_jet(d, degree, order=0)[0]
    return GaugeModel(degree, np.linalg.lstsq(M, target, rcond=None)[0])


@pytest.mark.parametrize("degree", [2, 4, 6, 8])
def test_basis_size_and_sphere(degree):
    assert len(monomial_exponents(degree)) == (degree + 1) ** 2
    model = GaugeModel(degree, sphere_coefficients(degree, 0.02))
    d = np.random.default_rng(1).normal(size=(50, 3))
    np.testing.assert_allclose(np.linalg.norm(model.radial_point(d), axis=1), 0.02, rtol=1e-12)
    assert model.convexity() == pytest.approx(1.0)


def test_ellipsoid_is_exact_and_not_rough():
    axes = [0.03, 0.025, 0.02]
    model = ellipsoid_model(axes)
    normals = np.random.default_rng(2).normal(size=(20, 3))
    np.testing.assert_allclose(model.support_point(normals), Ellipsoid(axes).support_point(normals),
                               atol=1e-10)
    assert np.abs(roughness_matrix(6) @ model.coefficients).max() < 1e-6 * np.abs(
        model.coefficients).max()
    assert model.convexity() > 0


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_jet_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    theta = sphere_coefficients(6, 0.02) * (1 + 0.1 * rng.normal(size=49))
    x = rng.normal(size=(4, 3)) * 0.02
    phi, g, H, basis, basis_grad = gauge_jet(x, theta, 6, with_basis=True)
    eps = 1e-7
    gn = np.stack([(gauge_jet(x + eps * e, theta, 6)[0] - gauge_jet(x - eps * e, theta, 6)[0])
                   / (2 * eps) for e in np.eye(3)], 1)
    Hn = np.stack([(gauge_jet(x + eps * e, theta, 6)[1] - gauge_jet(x - eps * e, theta, 6)[1])
                   / (2 * eps) for e in np.eye(3)], 2)
    np.testing.assert_allclose(g, gn, rtol=1e-6, atol=1e-8 * np.abs(g).max())
    np.testing.assert_allclose(H, Hn, rtol=1e-5, atol=1e-6 * np.abs(H).max())
    np.testing.assert_allclose(basis @ theta, phi, rtol=1e-12)
    np.testing.assert_allclose(np.einsum("npi,p->ni", basis_grad, theta), g, rtol=1e-10)


def test_model_file_round_trip(tmp_path):
    model = ellipsoid_model([0.03, 0.025, 0.02])
    save_model(model, tmp_path / "model.json")
    back = load_model(tmp_path / "model.json")
    assert isinstance(back, GaugeModel)
    np.testing.assert_array_equal(back.coefficients, model.coefficients)


@pytest.mark.parametrize("degree, count", [(5, 36), (6, 10), (6, 49)])
def test_bad_parameters(degree, count):
    coef = np.full(count, 1.0)
    if degree == 6 and count == 49:
        coef[3] = np.nan
    with pytest.raises(ValueError):
        GaugeModel(degree, coef)


@pytest.mark.slow
def test_convexify_repairs_and_leaves_convex_models_alone():
    from dexroll.geometry.fitted_model import convexify

    model = ellipsoid_model([0.03, 0.025, 0.02])
    scale = 0.025**2
    theta = model.coefficients * scale
    np.testing.assert_array_equal(convexify(theta, 6, 0.05), theta)
    bumpy = theta + 0.15 * np.random.default_rng(3).normal(size=theta.shape) * np.abs(theta).max()
    assert GaugeModel(6, bumpy / scale).convexity() < 0
    fixed = GaugeModel(6, convexify(bumpy, 6, 0.05) / scale)
    assert fixed.convexity() > 0


@pytest.mark.slow
@pytest.mark.parametrize("power", [4.0, 8.0])
def test_convexify_moves_a_boxy_model_little(power):
    """A degree-6 fit of a rounded box (the superellipsoid ``sum |x_i / a_i|^power = 1``)
    ripples concave on its faces; the convex model stays within 2 mm of it (a convexify
    linearized once at the start took such models to radii of 100 mm and more)."""
    from dexroll.geometry.body import fibonacci_directions
    from dexroll.geometry.fitted_model import convexify

    d = fibonacci_directions(600)
    r = np.sum(np.abs(d / np.array([0.016, 0.013, 0.011])) ** power, axis=1) ** (-1 / power)
    scale = 0.025**2
    theta = np.linalg.lstsq(monomial_jet(d, 6, order=0)[0], scale / r**2, rcond=None)[0]
    raw = GaugeModel(6, theta / scale)
    assert raw.convexity() < 0
    fixed = GaugeModel(6, convexify(theta, 6, 0.05) / scale)
    assert fixed.convexity() > 0
    probe = fibonacci_directions(3000)
    moved = np.linalg.norm(fixed.radial_point(probe), axis=1) - np.linalg.norm(
        raw.radial_point(probe), axis=1)
    assert np.abs(moved).max() < 2e-3


@pytest.mark.parametrize("degree", [2, 4, 6])
def test_compiled_jets_equal_the_array_ones(degree):
    """The planner-facing compiled kernels against gauge_jet and the generic radial chart."""
    from dexroll.geometry.charts import direction_jet
    from dexroll.geometry.implicit import ImplicitConvexBody

    rng = np.random.default_rng(degree)
    theta = sphere_coefficients(degree, 0.025) * (1 + 0.1 * rng.standard_normal(
        (degree + 1) ** 2))
    body = GaugeModel(degree, theta)
    x = rng.normal(scale=0.02, size=(60, 3))
    for a, b in zip(body.phi_jet(x), gauge_jet(x, theta, degree)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    uv = np.column_stack([rng.uniform(-3, 3, 60), rng.uniform(-1.3, 1.3, 60)])
    jet = direction_jet(uv, body.charts[1].P)
    r, parts = body.radial_jet(jet)
    r_ref, parts_ref = ImplicitConvexBody.radial_jet(body, jet)
    np.testing.assert_allclose(r, r_ref, rtol=1e-12)
    for a, b in zip(parts, parts_ref):
        np.testing.assert_allclose(a, b, atol=1e-11 * np.abs(b).max())


def test_compiled_gauge_jet_with_basis_matches_the_array_version():
    rng = np.random.default_rng(11)
    x = rng.normal(size=(30, 3)) * 0.02
    theta = sphere_coefficients(6, 0.022) + rng.normal(0, 100, 49)
    for a, b in zip(gauge_jet_compiled(x, theta, 6, True), gauge_jet(x, theta, 6, True)):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * np.abs(b).max())
