"""Sensor models of the simulated hand: potentiometers and the 6-axis tactile sensor.

Noise is drawn from one seeded generator in blocks (fast, and deterministic for a seed).
Values are plain float lists on the simulator's hot path.
"""

from __future__ import annotations

import numpy as np

from dexroll.hardware.sim.config import PotentiometerConfig, WrenchSensorConfig

#: Rows of a block that the Python path converts to lists at a time: converting a whole
#: block costs milliseconds (a tenth of a short run), and the compiled path, which reads the
#: array, needs only the rows its simulator's construction reads.
CHUNK = 64


class NoiseBlock:
    """Standard normal vectors of size k, drawn ``block`` at a time from ``rng``.

    ``next()`` serves the Python path from ``buf`` (lists, :data:`CHUNK` rows of the block at
    a time); the compiled path (:mod:`dexroll.hardware.sim.kernel`) reads ``array`` (the same
    block) and, when it runs out, has the next block appended by :meth:`draw_ahead` in the
    order the reads would have drawn it.
    """

    def __init__(self, rng: np.random.Generator, k: int, block: int = 4096):
        self.rng, self.k, self.block = rng, k, block
        self.buf: list[list[float]] = []
        self.array = np.empty((0, k))
        self.i = 0
        self._row0 = 0  # the block's row of buf[0]
        self._rows = 0  # rows of the block that next() serves (0: draw a block first)

    def next(self) -> list[float]:
        j = self.i - self._row0
        if j >= len(self.buf):
            if self.i >= self._rows:
                self.array = self.rng.standard_normal((self.block, self.k))
                self._rows = self.block
                self.i = 0
            self._row0 = self.i
            self.buf = self.array[self.i:self.i + CHUNK].tolist()
            j = 0
        row = self.buf[j]
        self.i += 1
        return row

    def draw_ahead(self, i: int) -> None:
        """Keep ``array[i:]`` (rows not read yet) and append the next block (``i`` becomes 0)."""
        self.array = np.concatenate([self.array[i:],
                                     self.rng.standard_normal((self.block, self.k))])
        self.buf = []  # the Python path's copy is stale from here on
        self._rows = self._row0 = 0
        self.i = 0


class Potentiometers:
    """Linear potentiometers: gain error, offset, Gaussian noise, quantization."""

    def __init__(self, cfg: PotentiometerConfig, rng: np.random.Generator, noise: bool = True):
        self.cfg = cfg
        self.gain = 1.0 + cfg.gain_error
        self.offset = [float(x) for x in cfg.offset]
        self.sigma = cfg.noise if noise else 0.0
        self.lsb = cfg.resolution
        self._noise = NoiseBlock(rng, 3)

    def read(self, q_true) -> list[float]:
        """Reading of the true joint positions (3 floats) -> 3 floats."""
        g, o, sig, lsb = self.gain, self.offset, self.sigma, self.lsb
        if sig > 0:
            n = self._noise.next()
            y = [q_true[0] * g + o[0] + sig * n[0], q_true[1] * g + o[1] + sig * n[1],
                 q_true[2] * g + o[2] + sig * n[2]]
        else:
            y = [q_true[0] * g + o[0], q_true[1] * g + o[1], q_true[2] * g + o[2]]
        if lsb > 0:
            y = [round(v / lsb) * lsb for v in y]
        return y


class WrenchSensor:
    """6-axis force/torque sensor: bias, Gaussian noise, per-axis saturation."""

    def __init__(self, cfg: WrenchSensorConfig, rng: np.random.Generator, noise: bool = True):
        self.cfg = cfg
        self.bias = [float(x) for x in cfg.force_bias] + [float(x) for x in cfg.torque_bias]
        s = [cfg.force_noise] * 3 + [cfg.torque_noise] * 3
        self.sigma = s if noise else [0.0] * 6
        self.limit = [cfg.force_limit] * 3 + [cfg.torque_limit] * 3
        self._noise = NoiseBlock(rng, 6)

    def read(self, wrench) -> list[float]:
        """Reading of the true wrench (fx, fy, fz, tx, ty, tz) -> 6 floats."""
        n = self._noise.next()
        out = [w + b + s * e for w, b, s, e in zip(wrench, self.bias, self.sigma, n)]
        for i, lim in enumerate(self.limit):  # saturation (rare)
            v = out[i]
            if v > lim:
                out[i] = lim
            elif v < -lim:
                out[i] = -lim
        return out
