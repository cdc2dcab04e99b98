"""The estimator's input: time-aligned joints and sensed contact points, plus optional truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TactileStream:
    """Samples of the hand: joints and both sensed contact points, on one time base.

    Attributes
    ----------
    t : (n,) float
        Seconds since the recording's first message, strictly increasing.
    q : (n, 3) float
        Joints ``(q1, q2, q3)``, m.
    lower, upper : (n, 3) float
        Sensed contact points in B (lower on ``z = 0``, upper on ``z = q1``); NaN where the
        object is not touched.
    grip : (n,) float, optional
        Grip (normal) force, N: the finger pads' compression is proportional to it, so the
        object's width is ``q1 + compliance * grip`` (the estimator finds the compliance).
    """

    t: np.ndarray
    q: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    grip: np.ndarray | None = None

    def grip_or_zero(self) -> np.ndarray:
        """``grip`` with NaN (and a missing stream) as 0, ``(n,)``."""
        if self.grip is None:
            return np.zeros(len(self.t))
        return np.nan_to_num(np.asarray(self.grip, float))

    def __len__(self) -> int:
        return len(self.t)

    @property
    def valid(self) -> np.ndarray:
        """``(n,)`` bool: both contacts sensed."""
        return np.all(np.isfinite(self.lower), 1) & np.all(np.isfinite(self.upper), 1)

    def subset(self, idx) -> TactileStream:
        grip = None if self.grip is None else self.grip[idx]
        return TactileStream(self.t[idx], self.q[idx], self.lower[idx], self.upper[idx], grip)


@dataclass(frozen=True)
class GroundTruth:
    """The true object and its poses ``T_B_O`` at the stream's instants.

    Attributes
    ----------
    body : ConvexBody or None
        The true shape (None when the recording has poses but no shape).
    t : (m,) float
    R : (m, 3, 3) float
    p : (m, 3) float
    """

    body: object
    t: np.ndarray
    R: np.ndarray
    p: np.ndarray

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses interpolated at times ``t (k,)``: nearest-sample rotation refined by slerp."""
        from dexroll.geometry.rotations import exp_so3, log_so3

        t = np.asarray(t, float)
        i = np.clip(np.searchsorted(self.t, t) - 1, 0, len(self.t) - 2)
        span = self.t[i + 1] - self.t[i]
        a = np.clip((t - self.t[i]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
        dR = log_so3(self.R[i + 1] @ np.swapaxes(self.R[i], -1, -2))
        R = exp_so3(a[:, None] * dR) @ self.R[i]
        p = self.p[i] + a[:, None] * (self.p[i + 1] - self.p[i])
        return R, p
