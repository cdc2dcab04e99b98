"""Synthetic tactile streams from the chart-free rollout, for development, tests and benchmarks.

Exploratory rolling: the object's angular velocity in B follows a Lissajous curve
``Omega(t) = w (sin(2 pi f1 t), sin(2 pi f2 t + phase))``, so the object rocks back and forth
about changing axes while the loops of the joint path turn it about the vertical
(the nonholonomy of rolling) and bring new parts of its surface to both fingers.
Sensor noise is added to the truth: Gaussian on the contact points (in the finger plane) and
on the joints.
"""

from __future__ import annotations

import numpy as np

from dexroll.estimation.stream import GroundTruth, TactileStream
from dexroll.kinematics.rollout import rollout_omega


def exploratory_omega(rate: float = 1.2, f1: float = 0.21, f2: float = 0.29,
                      phase: float = 1.0):
    """The Lissajous angular velocity ``t -> (Ox, Oy)`` of exploratory rolling, rad/s."""
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2

    def omega(t):
        return rate * np.sin(w1 * t), rate * np.sin(w2 * t + phase)

    return omega


def synthetic_stream(body, duration: float = 30.0, rate: float = 200.0, seed: int = 0,
                     contact_noise: float = 3e-4, joint_noise: float = 5e-6,
                     omega=None, rtol: float = 1e-9, compliance: float = 0.0,
                     grip: float = 5.0) -> tuple[TactileStream, GroundTruth]:
    """Roll ``body`` exploratorily and sense it with noise.

    Parameters
    ----------
    body : ConvexBody
    duration : float
        Seconds.
    rate : float
        Sample rate, Hz.
    seed : int
    contact_noise : float
        Standard deviation of each in-plane coordinate of a sensed contact point, m.
    joint_noise : float
        Standard deviation of each joint reading, m.
    omega : callable, optional
        ``t -> (Ox, Oy)``; :func:`exploratory_omega` by default.
    compliance : float
        Finger pads' compliance, m/N: the measured ``q1`` is the object's width minus
        ``compliance * grip``.
    grip : float
        Mean grip force, N (varying by 20 % over the run).

    Returns
    -------
    stream : TactileStream
    truth : GroundTruth
    """
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration * rate)) + 1) / rate
    ro = rollout_omega(body, t, omega or exploratory_omega(), rtol=rtol, atol=1e-12)
    n = len(t)
    force = grip * (1.0 + 0.2 * np.sin(2 * np.pi * 0.13 * t))
    q = ro.q + rng.normal(0.0, joint_noise, (n, 3))
    q[:, 0] -= compliance * force
    lower = ro.lower.copy()
    upper = ro.upper.copy()
    lower[:, :2] += rng.normal(0.0, contact_noise, (n, 2))
    upper[:, :2] += rng.normal(0.0, contact_noise, (n, 2))
    lower[:, 2] = 0.0
    upper[:, 2] = q[:, 0]
    return TactileStream(t, q, lower, upper, force), GroundTruth(body, t, ro.R, ro.p)
