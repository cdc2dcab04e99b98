"""Montana's forms: the paper's sphere, and independent finite differences of the embedding."""

import numpy as np
import pytest

from dexroll.geometry import Ellipsoid, Sphere, Superquadric, TorusChart, montana_forms
from dexroll.geometry.surface import ParametricSurface

R = 0.03


class PaperSphereChart(ParametricSurface):
    """The paper's sphere chart: coordinates in the order (latitude, longitude)."""

    def evaluate(self, uv):
        a, b = np.atleast_2d(uv).T
        return R * np.stack([np.cos(a) * np.cos(b), np.cos(a) * np.sin(b), np.sin(a)], -1)

    def derivatives(self, uv):
        # swap the coordinates of dexroll's chart 0 (longitude, latitude)
        uv = np.atleast_2d(uv)[:, ::-1]
        fu, fv, fuu, fuv, fvv = Sphere(R).charts[0].derivatives(uv)
        return fv, fu, fvv, fuv, fuu


def test_sphere_forms_equal_the_papers():
    lat = np.linspace(-1.2, 1.2, 7)
    lon = np.linspace(-3, 3, 7)
    uv = np.stack(np.meshgrid(lat, lon), -1).reshape(-1, 2)
    f = PaperSphereChart().forms(uv)
    # M_s = diag(R, R cos u_s), T_s = [0, -tan(u_s) / R] exactly as printed
    np.testing.assert_allclose(f.M[:, 0, 0], R)
    np.testing.assert_allclose(f.M[:, 1, 1], R * np.cos(uv[:, 0]))
    np.testing.assert_allclose(f.M[:, 0, 1], 0, atol=1e-15)
    np.testing.assert_allclose(f.T[:, 0], 0, atol=1e-12)
    np.testing.assert_allclose(f.T[:, 1], -np.tan(uv[:, 0]) / R, rtol=1e-12)
    # this ordering makes f_u x f_v point inward: K = -I/R; with the outward normal, K = I/R
    np.testing.assert_allclose(f.K, -np.eye(2) / R * np.ones((len(uv), 1, 1)), atol=1e-9)


def test_dexroll_sphere_chart_forms():
    v = np.linspace(-1.3, 1.3, 9)
    uv = np.stack([np.linspace(-3, 3, 9), v], -1)
    f = Sphere(R).charts[0].forms(uv)
    np.testing.assert_allclose(f.M[:, 0, 0], R * np.cos(v))
    np.testing.assert_allclose(f.M[:, 1, 1], R)
    np.testing.assert_allclose(f.K, np.eye(2) / R * np.ones((9, 1, 1)), atol=1e-9)
    np.testing.assert_allclose(f.T[:, 0], np.tan(v) / R, rtol=1e-12)
    np.testing.assert_allclose(f.T[:, 1], 0, atol=1e-12)
    # the outward normal is the position direction
    np.testing.assert_allclose(f.frame[..., 2], Sphere(R).charts[0].evaluate(uv) / R, atol=1e-14)


def fd_forms(chart, uv, h=1e-5):
    """Forms from finite differences of chart.evaluate() only (no analytic partials)."""

    def pt(a):
        return chart.evaluate(a)

    du, dv = np.array([h, 0.0]), np.array([0.0, h])
    fu = (pt(uv + du) - pt(uv - du)) / (2 * h)
    fv = (pt(uv + dv) - pt(uv - dv)) / (2 * h)

    def frame(a):
        gu = (pt(a + du) - pt(a - du)) / (2 * h)
        gv = (pt(a + dv) - pt(a - dv)) / (2 * h)
        n = np.cross(gu, gv)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        x = gu / np.linalg.norm(gu, axis=1, keepdims=True)
        return x, np.cross(n, x), n

    H = 1e-4
    x, y, n = frame(uv)
    xp, _, npu = frame(uv + [H, 0])
    xm, _, nmu = frame(uv - [H, 0])
    xpv, _, npv = frame(uv + [0, H])
    xmv, _, nmv = frame(uv - [0, H])
    nu, nv = (npu - nmu) / (2 * H), (npv - nmv) / (2 * H)
    xu, xv = (xp - xm) / (2 * H), (xpv - xmv) / (2 * H)
    XY = np.stack([x, y], 1)  # (n, 2, 3)
    M = XY @ np.stack([fu, fv], -1)
    Minv = np.linalg.inv(M)
    K = XY @ np.stack([nu, nv], -1) @ Minv
    T = np.einsum("ni,nij->nj", np.stack([np.einsum("ni,ni->n", y, xu),
                                          np.einsum("ni,ni->n", y, xv)], -1), Minv)
    return M, K, T


CHARTS = [
    ("ellipsoid-0", Ellipsoid([0.03, 0.025, 0.02]).charts[0]),
    ("ellipsoid-1", Ellipsoid([0.03, 0.025, 0.02]).charts[1]),
    ("superquadric-0", Superquadric([0.03, 0.025, 0.02], [0.8, 1.2]).charts[0]),
    ("superquadric-1", Superquadric([0.03, 0.02, 0.025], [0.5, 1.4]).charts[1]),
    ("torus", TorusChart(0.05, 0.02)),
]


@pytest.mark.parametrize("name,chart", CHARTS, ids=[c[0] for c in CHARTS])
def test_forms_match_finite_differences_of_the_embedding(name, chart):
    rng = np.random.default_rng(3)
    uv = np.column_stack([rng.uniform(-3, 3, 20), rng.uniform(-1.2, 1.2, 20)])
    f = chart.forms(uv)
    M, K, T = fd_forms(chart, uv)
    scale = np.abs(f.K).max()
    np.testing.assert_allclose(f.M, M, atol=1e-8 * np.abs(M).max())
    np.testing.assert_allclose(f.K, K, atol=2e-4 * scale)
    np.testing.assert_allclose(f.T, T, atol=2e-5 * np.abs(T).max() + 1e-6)


@pytest.mark.parametrize("name,chart", CHARTS, ids=[c[0] for c in CHARTS])
def test_partials_match_finite_differences(name, chart):
    rng = np.random.default_rng(4)
    uv = np.column_stack([rng.uniform(-3, 3, 10), rng.uniform(-1.2, 1.2, 10)])
    h = 1e-6
    fu, fv, fuu, fuv, fvv = chart.derivatives(uv)
    e = [np.array([h, 0.0]), np.array([0.0, h])]
    d = [(chart.evaluate(uv + ei) - chart.evaluate(uv - ei)) / (2 * h) for ei in e]
    dd = [[(chart.derivatives(uv + ej)[i] - chart.derivatives(uv - ej)[i]) / (2 * h)
           for ej in e] for i in range(2)]
    s = np.abs(fu).max()
    np.testing.assert_allclose(fu, d[0], atol=1e-7 * s)
    np.testing.assert_allclose(fv, d[1], atol=1e-7 * s)
    np.testing.assert_allclose(fuu, dd[0][0], atol=1e-6 * s)
    np.testing.assert_allclose(fuv, dd[0][1], atol=1e-6 * s)
    np.testing.assert_allclose(fuv, dd[1][0], atol=1e-6 * s)
    np.testing.assert_allclose(fvv, dd[1][1], atol=1e-6 * s)


def test_torus_curvature_negative_inside_positive_outside():
    chart = TorusChart(0.05, 0.02)
    v = np.array([np.pi, 0.8 * np.pi, -0.8 * np.pi, 0.0, 0.3, -0.3])
    uv = np.column_stack([np.zeros_like(v), v])
    gauss = np.linalg.det(chart.forms(uv).K)
    assert np.all(gauss[:3] < 0)
    assert np.all(gauss[3:] > 0)
    # principal curvatures: 1/r around the tube and cos v / (R + r cos v) around the axis
    k = np.sort(np.linalg.eigvalsh(chart.forms(uv[:1]).K[0]))
    np.testing.assert_allclose(k, [-1 / (0.05 - 0.02), 1 / 0.02], rtol=1e-9)


def test_non_orthogonal_chart_gives_frame_independent_curvature():
    base = Sphere(R).charts[0]

    class Sheared(ParametricSurface):
        def evaluate(self, uv):
            uv = np.atleast_2d(uv)
            return base.evaluate(np.column_stack([uv[:, 0] + 0.4 * uv[:, 1], uv[:, 1]]))

        def derivatives(self, uv):
            uv = np.atleast_2d(uv)
            w = np.column_stack([uv[:, 0] + 0.4 * uv[:, 1], uv[:, 1]])
            gu, gv, guu, guv, gvv = base.derivatives(w)
            return gu, 0.4 * gu + gv, guu, 0.4 * guu + guv, 0.16 * guu + 0.8 * guv + gvv

    uv = np.array([[0.2, 0.3], [1.0, -0.7], [-2.0, 0.9]])
    f = Sheared().forms(uv)
    fu, fv, *_ = Sheared().derivatives(uv)
    assert np.all(np.abs(np.einsum("ni,ni->n", fu, fv)) > 1e-5)  # really non-orthogonal
    np.testing.assert_allclose(f.K, np.eye(2) / R * np.ones((3, 1, 1)), atol=1e-9)
    # M^T M is the first fundamental form
    I = np.stack([np.stack([np.einsum("ni,ni->n", fu, fu), np.einsum("ni,ni->n", fu, fv)], -1),
                  np.stack([np.einsum("ni,ni->n", fv, fu), np.einsum("ni,ni->n", fv, fv)], -1)], -2)
    np.testing.assert_allclose(np.swapaxes(f.M, 1, 2) @ f.M, I, atol=1e-15)
    M, K, T = fd_forms(Sheared(), uv)
    np.testing.assert_allclose(f.T, T, atol=1e-3)


def test_montana_forms_is_the_single_kernel():
    chart = Ellipsoid([0.03, 0.025, 0.02]).charts[0]
    uv = np.array([[0.3, 0.2]])
    a = chart.forms(uv)
    b = montana_forms(*chart.derivatives(uv))
    np.testing.assert_array_equal(a.K, b.K)


@pytest.mark.parametrize("exponents", [(0.8, 0.9), (0.3, 1.5), (1.4, 0.5)])
@pytest.mark.parametrize("warm", [False, True])
def test_superquadric_compiled_radial_jet_equals_the_generic_one(exponents, warm):
    """The compiled per-point kernel against ImplicitConvexBody's array implementation."""
    from dexroll.geometry.charts import direction_jet
    from dexroll.geometry.implicit import ImplicitConvexBody

    body = Superquadric([0.03, 0.02, 0.025], exponents)
    rng = np.random.default_rng(5)
    uv = np.column_stack([rng.uniform(-3, 3, 50), rng.uniform(-1.3, 1.3, 50)])
    jet = direction_jet(uv, body.charts[0].P)
    guess = None
    if warm:  # radii of slightly different directions, as the planner's warm start gives
        guess = body.radial_distance(jet[0]) * (1 + 1e-3 * rng.standard_normal(50))
    r, parts = body.radial_jet(jet, guess)
    r_ref, parts_ref = ImplicitConvexBody.radial_jet(body, jet)
    np.testing.assert_allclose(r, r_ref, rtol=1e-13)
    for a, b in zip(parts, parts_ref):
        np.testing.assert_allclose(a, b, atol=1e-11 * np.abs(b).max())
    np.testing.assert_allclose(body.refine_radius(jet[0], r_ref * 1.01), r_ref, rtol=1e-13)
