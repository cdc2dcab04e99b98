"""The estimator on rollout-generated streams (truth from the chart-free rollout)."""

import dataclasses

import numpy as np
import pytest

from dexroll.estimation.estimator import EstimatorConfig, build_problem, estimate
from dexroll.estimation.rolling import integrate, rolling_increments
from dexroll.estimation.synthetic import synthetic_stream
from dexroll.geometry import Ellipsoid
from dexroll.metrics.reconstruction import (
    pose_rotation_rms_deg,
    pose_translation_rms_mm,
    reconstruction_figures,
)

BODY = Ellipsoid([0.03, 0.025, 0.02])


@pytest.fixture(scope="module")
def run():
    return synthetic_stream(BODY, duration=8.0, rate=100.0, seed=3)


def test_rolling_odometry_against_rollout():
    stream, truth = synthetic_stream(BODY, 8.0, rate=100.0, seed=1, contact_noise=0.0,
                                     joint_noise=0.0)
    dR, dt = rolling_increments(stream.q, stream.lower)
    R, p = integrate(dR, dt, truth.R[0], truth.p[0])
    assert pose_rotation_rms_deg(R, truth.R) < 0.05
    assert pose_translation_rms_mm(R, p, truth.R, truth.p) < 0.05


def test_keyframes_cover_the_stream(run):
    stream, _ = run
    cfg = EstimatorConfig()
    P = build_problem(stream, cfg)
    assert P.keyframes[0] == 0 and np.all(np.diff(P.keyframes) > 0)
    assert len(P.steps) == len(P.keyframes) - 1
    assert all(len(x) <= 2 * cfg.contacts_per_keyframe for x in P.points)
    np.testing.assert_allclose(P.A_R[P.keyframes], np.eye(3)[None].repeat(len(P.keyframes), 0))


def _figures(est, stream, truth):
    c = np.stack([stream.upper, stream.lower], 1)
    return reconstruction_figures(est.model, est.R, est.p, truth.body, truth.R, truth.p, c,
                                  count=8000)


def assert_meets_targets(est, stream, truth):
    """The accuracy targets every estimate in this file is held to."""
    f = _figures(est, stream, truth)
    assert f.chamfer_explored_mm < 0.5
    assert f.fscore_explored_1mm > 0.95
    assert f.pose_rotation_rms_deg < 1.0
    assert f.pose_translation_rms_mm < 1.0
    assert est.model.convexity() > 0


@pytest.mark.parametrize("batch", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_accuracy(run, batch):
    stream, truth = run
    est = estimate(stream, batch=batch)
    assert_meets_targets(est, stream, truth)


@pytest.mark.slow
def test_incremental_matches_batch(run):
    stream, _ = run
    a = estimate(stream)
    b = estimate(stream, batch=True)
    assert pose_rotation_rms_deg(a.R, b.R) < 0.3
    assert pose_translation_rms_mm(a.R, a.p, b.R, b.p) < 0.3
    d = np.linalg.norm(a.model.radial_point(np.eye(3)) - b.model.radial_point(np.eye(3)), axis=1)
    assert d.max() < 0.5e-3


@pytest.mark.slow
def test_outlier_contacts_do_not_wreck_it(run):
    stream, truth = run
    rng = np.random.default_rng(0)
    bad = rng.random(len(stream)) < 0.05  # 5 % of the samples: contacts off by 5 mm
    lower, upper = stream.lower.copy(), stream.upper.copy()
    lower[bad, :2] += rng.normal(0, 5e-3, (bad.sum(), 2))
    upper[bad, :2] += rng.normal(0, 5e-3, (bad.sum(), 2))
    noisy = dataclasses.replace(stream, lower=lower, upper=upper)
    f = _figures(estimate(noisy), noisy, truth)
    assert f.chamfer_explored_mm < 0.5
    assert f.pose_rotation_rms_deg < 1.0


@pytest.mark.slow
def test_finger_pad_compliance_is_estimated():
    stream, truth = synthetic_stream(BODY, duration=8.0, rate=100.0, seed=4, compliance=2e-4)
    est = estimate(stream)
    assert est.compliance == pytest.approx(2e-4, rel=0.15)
    f = _figures(est, stream, truth)
    assert f.pose_rotation_rms_deg < 1.0
    assert f.chamfer_explored_mm < 0.5


@pytest.mark.slow
def test_a_slip_is_partly_corrected(run):
    """The finger slides 2 mm (2.9 deg of rolling that did not happen): the contacts pull the
    orientation back as far as the shape makes rolling observable."""
    stream, truth = run
    q = stream.q.copy()
    q[:, 1] += np.clip((stream.t - 3.0) / 0.2, 0, 1) * 2e-3
    slipped = dataclasses.replace(stream, q=q)
    dR, dt = rolling_increments(q, stream.lower)
    R, _ = integrate(dR, dt, truth.R[0], truth.p[0])
    est = estimate(slipped)
    assert pose_rotation_rms_deg(est.R, truth.R) < 0.7 * pose_rotation_rms_deg(R, truth.R)
    assert _figures(est, slipped, truth).chamfer_explored_mm < 0.5


@pytest.mark.slow
def test_superquadric():
    from dexroll.geometry import Superquadric

    body = Superquadric([0.03, 0.025, 0.02], (0.7, 0.7))
    stream, truth = synthetic_stream(body, duration=8.0, rate=100.0, seed=8, rtol=1e-8,
                                     compliance=2e-4)
    est = estimate(stream)
    assert_meets_targets(est, stream, truth)


@pytest.mark.slow
def test_samples_fed_as_they_arrive(run):
    from dexroll.estimation.estimator import IncrementalEstimator

    stream, truth = run
    inc = IncrementalEstimator()
    edges = np.linspace(0, len(stream), 9).astype(int)
    for a, b in zip(edges[:-1], edges[1:]):
        chunk = dataclasses.replace(stream, t=stream.t[a:b], q=stream.q[a:b],
                                    lower=stream.lower[a:b], upper=stream.upper[a:b],
                                    grip=stream.grip[a:b])
        inc.add(chunk)
        now = inc.current()
        assert len(now.t) == b
    est = inc.finish()
    ref = estimate(stream)
    assert est.keyframes == ref.keyframes
    assert pose_rotation_rms_deg(est.R, truth.R) < 1.0
    assert pose_rotation_rms_deg(est.R, ref.R) < 0.2
    assert _figures(est, stream, truth).chamfer_explored_mm < 0.5


@pytest.mark.slow
def test_marginal_uncertainty(run):
    """iSAM2's marginals and batch's (gtsam.Marginals on the whole graph) agree; the last
    keyframe's 1 sigma bounds its actual rotation error on this run."""
    from dexroll.metrics.reconstruction import rotation_errors_deg

    stream, truth = run
    a = estimate(stream).uncertainty
    b = estimate(stream, batch=True).uncertainty
    for k in ("pose_rotation_1sigma_deg", "pose_translation_1sigma_mm", "surface_1sigma_mm"):
        assert 0 < a.to_dict()[k] == pytest.approx(b.to_dict()[k], rel=0.1)
    assert a.surface_max_mm >= a.surface_mm
    est = estimate(stream)
    assert rotation_errors_deg(est.R, truth.R)[-1] < 3 * a.rotation_deg


def test_extending_the_problem_equals_building_it(run):
    """Fed in chunks (with a contact dropout across a chunk boundary), the problem extended
    from the open keyframe on equals the one built from the whole stream."""
    from dexroll.estimation.estimator import extend_problem

    stream, _ = run
    lower, upper = stream.lower.copy(), stream.upper.copy()
    lower[300:340] = np.nan
    upper[300:340] = np.nan
    gap = dataclasses.replace(stream, lower=lower, upper=upper)
    cfg = EstimatorConfig()
    edges = [0, 120, 310, 330, 500, 501, len(gap)]
    P = None
    for b in edges[1:]:
        part = dataclasses.replace(gap, t=gap.t[:b], q=gap.q[:b], lower=gap.lower[:b],
                                   upper=gap.upper[:b], grip=gap.grip[:b])
        P = build_problem(part, cfg) if P is None else extend_problem(P, part, cfg)
    ref = build_problem(gap, cfg)
    np.testing.assert_array_equal(P.keyframes, ref.keyframes)
    np.testing.assert_array_equal(P.owner, ref.owner)
    np.testing.assert_allclose(P.A_R, ref.A_R, atol=1e-12)
    np.testing.assert_allclose(P.A_t, ref.A_t, atol=1e-12)
    np.testing.assert_allclose(P.cum_rolled, ref.cum_rolled, atol=1e-9)
    assert len(P.steps) == len(ref.steps) and len(P.points) == len(ref.points)
    flat = [pair for moved in P.steps_eps for pair in moved]
    flat_ref = [pair for moved in ref.steps_eps for pair in moved]
    for a, b in zip(P.steps + flat, ref.steps + flat_ref):
        np.testing.assert_allclose(a[0], b[0], atol=1e-12)
        np.testing.assert_allclose(a[1], b[1], atol=1e-12)
    for a, b in zip(P.points + P.normals + P.dpoints, ref.points + ref.normals + ref.dpoints):
        np.testing.assert_allclose(a, b, atol=1e-12)


def _slipped(stream, t_slip, deg, dt=0.1):
    """The upper finger slides by ``deg`` of rolling within ``dt`` s: joints that record
    rolling which did not happen."""
    q = stream.q.copy()
    q[:, 1] += np.clip((stream.t - t_slip) / dt, 0, 1) * np.radians(deg) * np.median(q[:, 0])
    return dataclasses.replace(stream, q=q)


@pytest.mark.slow
def test_a_slip_is_detected_released_and_reported(run):
    stream, truth = run
    clean = estimate(stream)
    assert not clean.events
    est = estimate(_slipped(stream, 3.0, 5.0))
    slips = [e for e in est.events if e.kind == "slip"]
    assert slips and all(2.4 <= e.t <= 3.2 for e in slips)
    assert max(e.size_deg for e in slips) == pytest.approx(5.0, abs=1.0)
    assert pose_rotation_rms_deg(est.R, truth.R) < pose_rotation_rms_deg(clean.R, truth.R) + 0.3


@pytest.mark.slow
def test_a_dropout_is_reported_and_bridged_by_the_model(run):
    stream, truth = run
    lower, upper = stream.lower.copy(), stream.upper.copy()
    gap = (stream.t >= 3.0) & (stream.t < 4.0)
    lower[gap] = np.nan
    upper[gap] = np.nan
    est = estimate(dataclasses.replace(stream, lower=lower, upper=upper))
    (event,) = est.events
    assert event.kind == "dropout" and event.t == pytest.approx(3.0)
    assert event.duration == pytest.approx(1.0, abs=0.02)
    assert pose_translation_rms_mm(est.R[gap], est.p[gap], truth.R[gap], truth.p[gap]) < 0.5
    assert pose_rotation_rms_deg(est.R, truth.R) < 1.0


@pytest.mark.slow
def test_a_force_sensor_bias_is_estimated(run):
    """A 0.05 N tangential bias of the force reading, the contacts sensed from the biased
    wrench (dexroll's intrinsic sensing): the bias variable finds it, and the estimate stays
    within 0.1 mm and 0.3 deg of the unbiased one's accuracy."""
    from dexroll.kinematics.tactile import contacts_from_wrench, wrench_from_contact

    stream, truth = run
    h = 0.01
    rng = np.random.default_rng(9)
    # the true contacts (the rollout's, without the stream's noise) and their wrench
    clean, _ = synthetic_stream(BODY, duration=8.0, rate=100.0, seed=3, contact_noise=0.0)
    truth_up, truth_low = clean.upper, clean.lower
    d = truth_up - truth_low
    force = clean.grip[:, None] * d / d[:, 2:3]
    tau = wrench_from_contact(clean.q, truth_up, force, h)
    bias = np.array([0.05, -0.03, 0.0])
    sensed = contacts_from_wrench(clean.q, force + bias, tau, h)
    lower, upper = sensed.lower.copy(), sensed.upper.copy()
    lower[:, :2] += rng.normal(0, 3e-4, (len(lower), 2))
    upper[:, :2] += rng.normal(0, 3e-4, (len(upper), 2))
    biased = dataclasses.replace(clean, lower=lower, upper=upper, sensor_offset=h)
    est = estimate(biased)
    np.testing.assert_allclose(est.force_bias, bias[:2], atol=0.01)
    ref = _figures(estimate(dataclasses.replace(stream, sensor_offset=h)), stream, truth)
    f = _figures(est, biased, truth)
    assert f.chamfer_explored_mm < ref.chamfer_explored_mm + 0.1
    assert f.pose_rotation_rms_deg < ref.pose_rotation_rms_deg + 0.3


def test_dropouts_are_gaps_between_contacts(run):
    from dexroll.estimation.estimator import dropouts

    stream, _ = run
    lower = stream.lower.copy()
    lower[:30] = np.nan  # before the grasp
    lower[100:103] = np.nan  # 0.03 s: noise, not a dropout
    lower[200:260] = np.nan
    lower[-40:] = np.nan  # after the release
    assert dropouts(dataclasses.replace(stream, lower=lower)) == [(200, 260)]


@pytest.mark.slow
def test_a_fixed_lag_bounds_the_window_and_keeps_the_accuracy(run):
    """With a lag the smoother holds at most lag + one update of keyframes whatever the
    length, and after the final Gauss-Newton steps the estimate is the full smoother's."""
    from dexroll.estimation.estimator import IncrementalEstimator

    stream, truth = run
    cfg = EstimatorConfig(lag=31)
    inc = IncrementalEstimator(cfg)
    edges = np.linspace(0, len(stream), 9).astype(int)
    windows = []
    for a, b in zip(edges[:-1], edges[1:]):
        inc.add(dataclasses.replace(stream, t=stream.t[a:b], q=stream.q[a:b],
                                    lower=stream.lower[a:b], upper=stream.upper[a:b],
                                    grip=stream.grip[a:b]))
        windows.append(inc.window)
    est = inc.finish()
    assert max(windows) <= cfg.lag + cfg.update_every + 1 < est.keyframes
    ref = estimate(stream)
    assert est.mode == "isam2-lag" and est.keyframes == ref.keyframes
    assert_meets_targets(est, stream, truth)
    f, g = _figures(est, stream, truth), _figures(ref, stream, truth)
    assert f.chamfer_explored_mm < 1.1 * g.chamfer_explored_mm + 0.005
    assert f.pose_rotation_rms_deg < g.pose_rotation_rms_deg + 0.05


@pytest.mark.parametrize("lag", [-1, 1, 25])
def test_a_lag_shorter_than_the_warm_start_is_refused(lag):
    with pytest.raises(ValueError, match="warm_start"):
        EstimatorConfig(lag=lag)


def test_a_fixed_lag_estimate_that_does_not_fit_is_smoothed_again_in_full(run, monkeypatch):
    """A fixed-lag estimate whose contacts are off its surface (here: reported so) is
    re-estimated with every keyframe kept, with a warning."""
    import dexroll.estimation.estimator as module

    stream, truth = run
    real = module.fit_residual_mm
    calls = []

    def first_off(est, s, *args, **kwargs):
        calls.append(est.mode)
        return 5.0 if len(calls) == 1 else real(est, s, *args, **kwargs)

    monkeypatch.setattr(module, "fit_residual_mm", first_off)
    with pytest.warns(UserWarning, match="smoothed again with every keyframe kept"):
        est = estimate(stream, EstimatorConfig(lag=31))
    assert calls == ["isam2-lag"] and est.mode == "isam2"
    assert_meets_targets(est, stream, truth)
