"""The exploration policy and the sample buffer (tactile sensing into 100 Hz bins)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dexroll.explore.buffer import SampleBuffer
from dexroll.explore.exploration import (
    ExploreConfig,
    exploration_amplitude,
    exploration_targets,
)
from dexroll.hardware.backend import ObjectPose, Sample
from dexroll.kinematics.hand import Hand


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), seconds=st.floats(4.0, 60.0), amp=st.floats(0.005, 0.06))
def test_targets_start_and_end_at_the_joint_origin(seed, seconds, amp):
    dt = 1.0 / 500
    t = np.arange(1, round(seconds / dt) + 1) * dt
    q2, q3 = exploration_targets(t, seconds, amp, seed)
    assert abs(q2[0]) < 1e-3 * amp and abs(q3[0]) < 1e-3 * amp
    # the taper brings both joints back to 0 at the end (the plan's start, conventions.md)
    end = np.hypot(q2[-1], q3[-1])
    assert end < 1e-3 * amp
    assert np.max(np.abs(q2)) <= amp + 1e-12 and np.max(np.abs(q3)) <= 2 * amp + 1e-12
    # smooth: no jump larger than the fastest sine allows at the sample rate
    assert np.max(np.abs(np.diff(q2))) < 2 * np.pi * 0.15 * amp * dt * 3
    assert np.max(np.abs(np.diff(q3))) < 2 * np.pi * 0.25 * amp * dt * 6


def test_amplitude_respects_the_hand():
    hand = Hand(sensor_offset=0.01, finger_half_size=(0.06, 0.06),
                        q_limits=((0.0, 0.12), (-0.04, 0.04), (-0.05, 0.05)), friction=0.8)
    assert exploration_amplitude(0.040, hand) == pytest.approx(0.75 * 0.04)
    assert exploration_amplitude(0.010, hand) == pytest.approx(0.013)


@pytest.mark.parametrize("cfg, match", [
    (ExploreConfig(seconds=2.0), "explore-seconds"),
    (ExploreConfig(seconds=float("nan")), "explore-seconds"),
    (ExploreConfig(grip_force=0.0), "grip force"),
    (ExploreConfig(estimate_every=-1.0), "estimate-every"),
])
def test_config_rejects_bad_values(cfg, match):
    from dexroll.errors import UsageError

    with pytest.raises(UsageError, match=match):
        cfg.validate()


def _wrench(q, upper, lower, grip, h):
    """The wrench on the upper finger of a force along the contact line (written here with
    numpy's cross product, independent of dexroll's tactile code)."""
    d = upper - lower
    f = grip * d / d[2]  # the object pushes the upper finger up: f_z = grip
    origin = np.array([q[1], q[2], q[0] + h])
    return f, np.cross(upper - origin, f)


def test_buffer_recovers_contacts_bins_and_truth():
    h = 0.012
    buf = SampleBuffer(h, per_bin=5)
    rng = np.random.default_rng(0)
    n = 53  # 10 complete bins and 3 left over
    ts, lowers, uppers, qs = [], [], [], []
    for i in range(n):
        t = 0.002 * (i + 1)
        q = np.array([0.04, 0.001 * i, -0.0005 * i])
        lower = np.array([0.002 + 1e-4 * i, -0.001, 0.0])
        upper = np.array([lower[0] + 0.003, lower[1] + 0.001, q[0]])
        f, tau = _wrench(q, upper, lower, 5.0, h)
        truth = None
        if buf.wants_truth:
            truth = ObjectPose(t, rng.normal(size=3), np.array([1.0, 0.0, 0.0, 0.0]))
        buf.add(Sample(t, q, f, tau), truth)
        ts.append(t)
        lowers.append(lower)
        uppers.append(upper)
        qs.append(q)
    s = buf.stream()
    assert len(s) == 10 and len(buf) == n
    idx = np.arange(50).reshape(10, 5)
    np.testing.assert_allclose(s.t, np.array(ts)[idx[:, 2]])
    np.testing.assert_allclose(s.q, np.array(qs)[idx].mean(axis=1), atol=1e-15)
    np.testing.assert_allclose(s.lower, np.array(lowers)[idx].mean(axis=1), atol=1e-12)
    np.testing.assert_allclose(s.upper, np.array(uppers)[idx].mean(axis=1), atol=1e-12)
    np.testing.assert_allclose(s.grip, 5.0)
    truth = buf.truth(body=None)
    np.testing.assert_allclose(truth.t, s.t)
    np.testing.assert_allclose(truth.R, np.broadcast_to(np.eye(3), (10, 3, 3)))


def test_buffer_marks_bins_without_contact():
    buf = SampleBuffer(0.01, per_bin=2)
    for i in range(4):
        buf.add(Sample(0.01 * i, [0.04, 0, 0], [0, 0, 0.0 if i < 2 else 5.0], [0, 0, 0]))
    s = buf.stream()
    assert not s.valid[0] and s.valid[1]
    assert buf.truth(None) is None


def _sphere_estimate(radius_model: float, compliance: float = 0.0):
    """Contacts of a 20 mm sphere rolled about the origin, with a sphere model of another
    radius and the exact poses (an Estimate-like value)."""
    from types import SimpleNamespace

    from dexroll.estimation.stream import TactileStream
    from dexroll.geometry import Sphere
    from dexroll.geometry.rotations import exp_so3

    n, r = 40, 0.02
    R = exp_so3(np.column_stack([np.linspace(0, 1.0, n), np.linspace(0, -0.5, n), np.zeros(n)]))
    p = np.tile([0.0, 0.0, r], (n, 1))
    lower = np.zeros((n, 3))
    upper = np.tile([0.0, 0.0, 2 * r], (n, 1))
    stream = TactileStream(np.arange(n) * 0.01, np.tile([2 * r, 0.0, 0.0], (n, 1)), lower,
                           upper, np.full(n, 5.0))
    est = SimpleNamespace(R=R, p=p, model=Sphere(radius_model), compliance=compliance)
    return est, stream


@pytest.mark.parametrize("radius, expected_mm", [(0.02, 0.0), (0.0205, 0.5), (0.019, 1.0)])
def test_fit_residual_is_the_distance_from_the_model(radius, expected_mm):
    from dexroll.explore.exploration import fit_residual_mm

    est, stream = _sphere_estimate(radius)
    assert fit_residual_mm(est, stream, every=1) == pytest.approx(expected_mm, abs=1e-9)


def test_diverged_isam2_round_is_redone_in_batch(monkeypatch):
    import dexroll.explore.exploration as exploration
    from dexroll.explore.exploration import robust_estimate

    good, stream = _sphere_estimate(0.02)
    bad, _ = _sphere_estimate(0.03)
    calls = []

    def fake_estimate(s, cfg=None, batch=False, progress=False):
        calls.append(batch)
        est = good if batch else bad
        est.mode, est.seconds, est.cpu_seconds = ("batch" if batch else "isam2"), 1.0, 0.5
        return est

    monkeypatch.setattr(exploration, "estimate", fake_estimate)
    rob = robust_estimate(stream)
    assert calls == [False, True]
    assert rob.estimate.mode == "batch" and rob.residual_mm == pytest.approx(0.0, abs=1e-9)
    assert rob.seconds == 2.0 and rob.cpu_seconds == 1.0
    assert rob.to_dict()["mode"] == "batch"
    # a good incremental estimate is kept without a batch run
    calls.clear()
    monkeypatch.setattr(exploration, "estimate",
                        lambda s, cfg=None, batch=False, progress=False: (
                            calls.append(batch), good)[1])
    assert robust_estimate(stream).estimate is good and calls == [False]


@pytest.mark.slow
@pytest.mark.parametrize("fail", [False, True])
def test_online_estimate_and_its_fallback(fail, monkeypatch):
    """4 s on the simulator: the online estimator's rounds, or (when it fails) rounds on the
    accumulated stream; either way an estimate that fits the contacts."""
    import dexroll.estimation.estimator as estimator
    from dexroll.explore.exploration import explore
    from dexroll.geometry import Ellipsoid
    from dexroll.hardware.sim.simulator import Simulator

    if fail:
        def broken(self, *a, **k):
            raise RuntimeError("Indeterminant linear system (test)")

        monkeypatch.setattr(estimator.IncrementalEstimator, "add", broken)
    sim = Simulator(Ellipsoid([0.03, 0.025, 0.02]))
    ex = explore(sim, ExploreConfig(seconds=4.0, estimate_every=2.0), progress=False, log=None)
    assert len(ex.rounds) == 2
    assert all(("online" in r.mode) != fail for r in ex.rounds)
    assert ex.rounds[-1].residual_mm < 0.1
    assert len(ex.stream) == len(ex.estimate.t)
    assert np.all(np.isfinite(ex.end_xy))
