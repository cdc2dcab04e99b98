"""The compiled simulator step equals the Python step: same states, samples and recordings
(ellipsoids and spheres bit for bit; superquadrics and fitted models to round-off).

Both paths run the same commands from the same seed; with tiny noise blocks the compiled
path's look-ahead refills run many times, so the noise stream is checked too. (Against an
independent reference, the rollout, see test_sim_rollout.py.)
"""

import numpy as np
import pytest

from dexroll.errors import UsageError
from dexroll.geometry import Ellipsoid, Sphere, Superquadric
from dexroll.geometry.body import ConvexBody
from dexroll.geometry.fitted_model import GaugeModel, monomial_jet, sphere_coefficients
from dexroll.hardware.backend import JointCommand
from dexroll.hardware.sim import sensors
from dexroll.hardware.sim.config import SimConfig
from dexroll.hardware.sim.simulator import Simulator

TOL = 1e-12


class CallLog:
    """A writer stand-in that keeps every call the simulator makes."""

    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        if not name.startswith("write_"):
            raise AttributeError(name)
        return lambda *args: self.calls.append((name, [np.asarray(a, float) for a in args]))


def drive(body, cfg, compiled, T=1.5, record=False, make=None):
    writer = CallLog() if record else None
    if make is None:
        sim = Simulator(body, cfg, trace=True, writer=writer, compiled=compiled)
    else:
        sim = make(body, cfg, trace=True, writer=writer)
    samples = []
    while sim.time < T - 1e-9:
        t = sim.time
        # a wide circle and a grip ramp: rolling, and slipping where friction is low
        sim.command(JointCommand(0.02 * np.sin(3 * t), 0.015 * (1 - np.cos(2 * t)),
                                 4.0 + 2.0 * t))
        s = sim.step(0.002)
        samples.append(np.concatenate([[s.t], s.q, s.force, s.torque]))
    return sim, np.array(samples), writer


CONFIGS = {
    "default": SimConfig(seed=3),
    "no-noise": SimConfig(noise=False),
    "quiet-pots": SimConfig(seed=1).replace(**{"potentiometer.noise": 0.0}),
    "slip": SimConfig(seed=2).replace(**{"contact.friction": 0.15}),
    "weight": SimConfig(seed=4, object_mass=0.08, gravity=[1.0, -2.0, -9.5]),
    "derivative": SimConfig(seed=5).replace(**{"servo.kd": 2.0, "object_scale": 1.05}),
    "saturating": SimConfig(seed=6).replace(**{"wrench_sensor.force_limit": 4.5}),
}
BODIES = {"sphere": Sphere(0.03), "ellipsoid": Ellipsoid([0.035, 0.03, 0.025])}


@pytest.mark.slow
@pytest.mark.parametrize("cfg_name", list(CONFIGS))
@pytest.mark.parametrize("body_name", list(BODIES))
def test_compiled_step_equals_python_step(monkeypatch, body_name, cfg_name):
    monkeypatch.setattr(sensors.NoiseBlock.__init__, "__defaults__", (7,))  # many refills
    body, cfg = BODIES[body_name], CONFIGS[cfg_name]
    ref, ref_samples, _ = drive(body, cfg, compiled=False)
    new, new_samples, _ = drive(body, cfg, compiled=True)
    assert new._compiled is not None and ref._compiled is None
    np.testing.assert_allclose(new_samples, ref_samples, rtol=0, atol=TOL)
    a, b = new.trace.arrays(), ref.trace.arrays()
    for k in ("t", "q", "R", "p", "lower", "upper"):
        np.testing.assert_allclose(a[k], b[k], rtol=0, atol=TOL, err_msg=k)
    assert np.array_equal(a["slipping"], b["slipping"])
    assert new.slip_count == ref.slip_count
    if cfg_name == "slip" and body_name == "ellipsoid":  # a sphere's contacts stay aligned
        assert ref.slip_count > 0  # the case exercises slipping
    np.testing.assert_allclose(new.R, ref.R, atol=TOL)
    assert new.ground_truth().t == ref.ground_truth().t


def test_compiled_step_records_what_the_python_step_records():
    body, cfg = BODIES["ellipsoid"], CONFIGS["default"]
    _, _, ref = drive(body, cfg, compiled=False, T=0.5, record=True)
    _, _, new = drive(body, cfg, compiled=True, T=0.5, record=True)
    assert [c[0] for c in new.calls] == [c[0] for c in ref.calls]
    for (name, x), (_, y) in zip(new.calls, ref.calls):
        for u, v in zip(x, y):
            np.testing.assert_allclose(u, v, rtol=0, atol=TOL, err_msg=name)


@pytest.mark.parametrize("cfg_name", ["default", *(pytest.param(c, marks=pytest.mark.slow)
                                                  for c in ("slip", "weight", "derivative"))])
@pytest.mark.parametrize("exponents", [(0.7, 0.9),
                                       pytest.param((1.3, 0.6), marks=pytest.mark.slow)])
def test_compiled_superquadric_step_equals_python_step_to_round_off(exponents, cfg_name):
    """The superquadric's support map is Newton's method in both paths, each converged to
    round-off from its own warm start: the runs agree to round-off, not bit for bit."""
    body, cfg = Superquadric([0.03, 0.028, 0.024], exponents), CONFIGS[cfg_name]
    ref, ref_samples, _ = drive(body, cfg, compiled=False, T=1.0)
    new, new_samples, _ = drive(body, cfg, compiled=True, T=1.0)
    assert new._compiled is not None
    a, b = new.trace.arrays(), ref.trace.arrays()
    for k in ("q", "R", "p", "lower", "upper"):
        np.testing.assert_allclose(a[k], b[k], rtol=0, atol=1e-10, err_msg=k)
    np.testing.assert_allclose(new_samples, ref_samples, rtol=0, atol=1e-7)  # N: 1e-7 of 5
    assert np.array_equal(a["slipping"], b["slipping"])
    assert np.degrees(np.abs(a["R"][-1] - a["R"][0]).max()) > 1.0  # it rolled


def fitted(kind):
    """Fitted models: an exact ellipsoid (degree 4, from a least-squares fit of ``G``), and a
    lopsided one (a sphere with random coefficients of every degree, odd ones included: not
    centrally symmetric, so the two contacts' support points are solved apart)."""
    if kind == "ellipsoid":
        d = np.random.default_rng(0).normal(size=(400, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        target = np.sum((d / np.array([0.032, 0.028, 0.024])) ** 2, axis=1)
        return GaugeModel(4, np.linalg.lstsq(monomial_jet(d, 4, order=0)[0], target,
                                             rcond=None)[0])
    th = sphere_coefficients(4, 0.03)
    rng = np.random.default_rng(0)
    return GaugeModel(4, th + 0.04 * np.abs(th).max() * rng.normal(size=th.shape))


@pytest.mark.parametrize("cfg_name", ["default", "weight",
                                      pytest.param("slip", marks=pytest.mark.slow),
                                      pytest.param("derivative", marks=pytest.mark.slow)])
@pytest.mark.parametrize("kind", ["ellipsoid", "lopsided"])
def test_compiled_fitted_model_step_equals_python_step_to_round_off(kind, cfg_name):
    """A fitted model's support map is Newton's method in both paths (the Python path's warm
    start of SupportMap; with a model error, the scaled body's cold solve), each converged to
    round-off: the runs agree to round-off. The "derivative" config scales the object."""
    body, cfg = fitted(kind), CONFIGS[cfg_name]
    assert body.convexity() > 0.1
    if kind == "lopsided":  # odd terms: s(-n) != -s(n)
        n = np.array([[0.3, -0.2, 0.93]])
        assert np.abs(body.support_point(n) + body.support_point(-n)).max() > 1e-3
    ref, ref_samples, _ = drive(body, cfg, compiled=False, T=1.0)
    new, new_samples, _ = drive(body, cfg, compiled=True, T=1.0)
    assert new._compiled is not None and ref._compiled is None
    a, b = new.trace.arrays(), ref.trace.arrays()
    for k in ("q", "R", "p", "lower", "upper"):
        np.testing.assert_allclose(a[k], b[k], rtol=0, atol=1e-10, err_msg=k)
    np.testing.assert_allclose(new_samples, ref_samples, rtol=0, atol=1e-7)  # N: 1e-7 of 5
    assert np.array_equal(a["slipping"], b["slipping"])
    assert np.degrees(np.abs(a["R"][-1] - a["R"][0]).max()) > 1.0  # it rolled


class SupportOnly(ConvexBody):
    """A body known only by its support map (a sphere's), as a user's own body could be."""

    def support_point(self, normals, guess=None):
        n = np.atleast_2d(np.asarray(normals, float))
        return 0.03 * n / np.linalg.norm(n, axis=1, keepdims=True)

    def radial_point(self, directions):
        return self.support_point(directions)

    def to_dict(self):
        return {"shape": "support_only"}


def test_other_bodies_take_the_python_step():
    assert Simulator(SupportOnly(), SimConfig())._compiled is None
    with pytest.raises(UsageError, match="a superquadric or a fitted model"):
        Simulator(SupportOnly(), SimConfig(), compiled=True)


def baseline(name):
    """A module of benchmarks/baselines/, loaded from its file (benchmarks is no package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "baselines" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"{name}_baseline", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_compiled_step_equals_the_benchmarks_frozen_baseline():
    """benchmarks/baselines/sim_python.py: the stepping path as it was before compilation."""
    mod = baseline("sim_python")
    body, cfg = BODIES["ellipsoid"], CONFIGS["weight"]
    new, new_samples, _ = drive(body, cfg, compiled=True)
    old, old_samples, _ = drive(body, cfg, compiled=False, make=mod.PythonStepSimulator)
    assert old._compiled is None
    np.testing.assert_allclose(new_samples, old_samples, rtol=0, atol=TOL)
    np.testing.assert_allclose(new.trace.arrays()["p"], old.trace.arrays()["p"], atol=TOL)


def test_compiled_step_equals_the_benchmarks_former_wrapper():
    """benchmarks/baselines/sim_wrapper_v1.py: the compiled step's wrapper before the views,
    bit for bit (the same kernel)."""
    mod = baseline("sim_wrapper_v1")
    body, cfg = BODIES["ellipsoid"], CONFIGS["slip"]
    new, new_samples, _ = drive(body, cfg, compiled=True)
    old, old_samples, _ = drive(body, cfg, compiled=False, make=mod.WrapperV1Simulator)
    assert old._compiled is None and isinstance(old._v1, mod.WrapperV1Step)
    np.testing.assert_array_equal(new_samples, old_samples)
    a, b = new.trace.arrays(), old.trace.arrays()
    for k in ("t", "q", "R", "p", "lower", "upper", "slipping"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert new.slip_count == old.slip_count > 0
    gt_new, gt_old = new.ground_truth(), old.ground_truth()
    assert gt_new.t == gt_old.t
    np.testing.assert_array_equal(gt_new.quat_wxyz, gt_old.quat_wxyz)
