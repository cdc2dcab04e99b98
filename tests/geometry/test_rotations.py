"""The single-matrix quaternion equals the batch one bit for bit, in all four Shepperd cases."""

import numpy as np

from dexroll.geometry.rotations import exp_so3, matrix_to_quat, matrix_to_quat_1


def test_matrix_to_quat_1_equals_the_batch_conversion_bit_for_bit():
    rng = np.random.default_rng(1)
    r = rng.normal(size=(4000, 3))
    # angles up to pi (the trace case near 0, the diagonal cases near pi) and exact axes
    r *= rng.uniform(0.0, np.pi, (4000, 1)) / np.linalg.norm(r, axis=1, keepdims=True)
    r[:3] = np.pi * np.eye(3)
    R = np.concatenate([exp_so3(r), np.eye(3)[None]])
    ref = matrix_to_quat(R)
    got = np.array([matrix_to_quat_1(m.tolist()) for m in R])
    assert np.array_equal(got, ref)
    w, x, y, z = np.abs(ref).T
    cases = np.argmax(np.stack([w, x, y, z]), axis=0)
    assert set(cases.tolist()) == {0, 1, 2, 3}  # every case ran
