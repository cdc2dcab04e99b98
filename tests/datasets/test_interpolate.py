"""Interpolation onto a common clock, against numpy.interp and scipy's Slerp."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dexroll.datasets import load_recording
from dexroll.datasets.recording import bracket, lerp, slerp


@settings(max_examples=50, deadline=None)
@given(st.integers(2, 40), st.integers(0, 2**31))
def test_lerp_matches_numpy_interp(n, seed):
    rng = np.random.default_rng(seed)
    t_src = np.cumsum(rng.uniform(1e-3, 1.0, n))
    y = rng.normal(size=(n, 3))
    t = rng.uniform(t_src[0] - 1, t_src[-1] + 1, 30)
    got = lerp(y, *bracket(t_src, t), outside="clamp")
    want = np.stack([np.interp(t, t_src, y[:, k]) for k in range(3)], axis=1)
    assert np.allclose(got, want, atol=1e-12)
    nan = lerp(y, *bracket(t_src, t))
    outside = (t < t_src[0]) | (t > t_src[-1])
    assert np.isnan(nan[outside]).all() and np.allclose(nan[~outside], want[~outside])


def test_slerp_matches_scipy():
    from scipy.spatial.transform import Rotation, Slerp

    rng = np.random.default_rng(3)
    t_src = np.linspace(0, 1, 8)
    rots = Rotation.from_rotvec(np.cumsum(rng.normal(size=(8, 3)) * 0.4, axis=0))
    xyzw = rots.as_quat()
    wxyz = np.roll(xyzw, 1, axis=1)
    wxyz[::3] *= -1  # sign flips must not matter
    t = rng.uniform(0, 1, 50)
    got = slerp(wxyz, *bracket(t_src, t))
    want = Slerp(t_src, rots)(t)
    err = (Rotation.from_quat(np.roll(got, -1, axis=1)) * want.inv()).magnitude()
    assert err.max() < 1e-9


def test_recording_interpolate(make_run, tmp_path):
    rec = load_recording(make_run(tmp_path / "r.mcap", duration=0.5))
    t = rec.clock(rate=300.0)
    assert t[0] == 0.0 and t[-1] <= rec.joint_states.t[-1]
    a = rec.interpolate(t)
    assert a.q.shape == (len(t), 3) and np.isfinite(a.q).all()
    assert np.isfinite(a.force).all()
    in_pose = t <= rec.pose.t[-1]  # the pose stream (100 Hz) ends a little earlier
    assert np.isfinite(a.quat_wxyz[in_pose]).all() and np.isnan(a.quat_wxyz[~in_pose]).all()
    assert np.allclose(np.linalg.norm(a.quat_wxyz[in_pose], axis=1), 1)
    # at the recorded stamps, interpolation returns the samples
    b = rec.interpolate(rec.joint_states.t)
    assert np.array_equal(b.q, rec.joint_states.position)
    far = rec.interpolate([-1.0, 10.0])
    assert np.isnan(far.q).all()
    clamped = rec.interpolate([-1.0, 10.0], outside="clamp")
    assert np.array_equal(clamped.q, rec.joint_states.position[[0, -1]])
    with pytest.raises(ValueError):
        rec.interpolate(t, outside="extrapolate")
