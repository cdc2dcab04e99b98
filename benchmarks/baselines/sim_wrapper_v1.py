"""The compiled simulator's Python wrapper before it kept views of the kernel's state: a
baseline of ``benchmarks/execute.py``.

:class:`WrapperV1Simulator` is :class:`dexroll.hardware.sim.simulator.Simulator` with the
compiled step (the same kernel, packed the same way) and the wrapper as it was when the
simulator ran at about 63-77x real time (CPU): after every kernel call the whole state is
mirrored into the simulator's attributes as lists and tuples, :meth:`read` builds a validated
:class:`~dexroll.hardware.backend.Sample` from them, :meth:`ground_truth` converts the
orientation with the batch ``matrix_to_quat``, and the kernel is called through its lazy
wrapper. Frozen here so that the benchmark measures the current wrapper against it in the
same process, on the same plan and seeds. No real-time pacing (the benchmark does not pace).
"""

from __future__ import annotations

import numpy as np

from dexroll.geometry.rotations import matrix_to_quat
from dexroll.hardware.backend import ObjectPose, Sample
from dexroll.hardware.sim import kernel as K
from dexroll.hardware.sim.simulator import CompiledStep, SimulationError, Simulator


class WrapperV1Step(CompiledStep):
    """The compiled step with the state mirrored back into lists after every call."""

    def _bind(self) -> None:
        pass  # this wrapper copies the whole state back instead (_mirror)

    def run(self, n: int) -> None:
        sim, F, I = self.sim, self.F, self.I
        F[K.F_TARGET + 1], F[K.F_TARGET + 2], F[K.F_GRIP] = sim.target[1], sim.target[2], sim.grip
        if self.Q[K.Q_RECORD] and len(self.events) < 3 * n:
            self.events = np.zeros((3 * n, K.EVENT_WIDTH))
        if self.Q[K.Q_TRACE] and len(self.trace) < n:
            self.trace = np.zeros((n, K.TRACE_WIDTH))
        pots, ft = sim._pots._noise, sim._ft._noise
        done = 0
        while done < n:
            k = K.advance(F, I, self.P, self.Q, pots.array, ft.array, self.E, self.theta,
                          n - done, self.events, self.trace)
            if self.Q[K.Q_RECORD]:
                self._write(int(I[K.I_EVENTS]))
            if self.Q[K.Q_TRACE]:
                self._trace(k)
            if I[K.I_FAIL]:
                raise SimulationError(f"t = {sim.time:.3f} s: the support map of the "
                                      f"{type(sim.body).__name__} did not converge")
            done += k
            if done < n:
                self.refill()  # rare (one step in thousands): the same code as today's
        self._mirror()

    def _mirror(self) -> None:
        sim = self.sim
        st = self.F.tolist()
        sim._q, sim._v, sim.target = st[0:3], st[3:6], st[6:9]
        sim._R = [st[9:12], st[12:15], st[15:18]]
        sim._p, sim.c_u, sim.c_l = tuple(st[18:21]), tuple(st[21:24]), tuple(st[24:27])
        sim._pen_prev, sim.normal, sim.force = st[27], st[28], tuple(st[29:32])
        sim.cone_ratio, sim.spin_torque, sim.grip = st[32], st[33], st[34]
        sim._w_meas, sim._q_meas, sim._t_w, sim._t_q = st[35:41], st[41:44], st[44], st[45]
        ii = self.I.tolist()
        sim.steps, sim.slipping, sim.slip_count = ii[0], bool(ii[1]), ii[2]


class WrapperV1Simulator(Simulator):
    """The simulator with the compiled step's former wrapper (ellipsoids, spheres,
    superquadrics and fitted models)."""

    def __init__(self, *args, **kwargs):
        kwargs["compiled"] = False  # the construction's own compiled step is replaced below
        super().__init__(*args, **kwargs)
        self._v1 = WrapperV1Step(self)

    def step(self, dt: float) -> Sample:
        self._v1.run(max(1, round(dt / self._h)))
        return self.read()

    def read(self) -> Sample:
        w = self._w_meas
        return Sample(t=max(self._t_q, self._t_w), q=np.array(self._q_meas),
                      force=np.array(w[:3]), torque=np.array(w[3:]))

    def ground_truth(self) -> ObjectPose:
        return ObjectPose(t=self.time, position=self.p, quat_wxyz=matrix_to_quat(self.R),
                          lower_contact=np.array(self.c_l))
