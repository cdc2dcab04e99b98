"""The one interface every hand backend implements: simulator, recorded-data replay, drivers.

A backend is driven by a controller in a loop::

    with backend:
        while running:
            sample = backend.read()                 # latest joints + upper-finger wrench
            backend.command(JointCommand(q2, q3, grip_force))
            backend.step(dt)                        # simulate dt, or wait dt in real time

The controller never asks which backend it drives (docs/architecture.md). Frames and joints
are those of ``docs/conventions.md``; the wrench is that of ``docs/dataset-format.md``: the
wrench the object exerts on the upper finger, in the ``tactile_sensor`` frame (B's axes,
origin ``(q2, q3, q1 + sensor_offset)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, runtime_checkable

import numpy as np

from dexroll.kinematics.hand import Hand


def _vec(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} entries, got shape {np.shape(value)}")
    return arr


#: The hand's static description (the ``dexroll.hand`` metadata record): ``sensor_offset``,
#: ``finger_half_size`` (hx, hy), ``q_limits`` ((lo, hi) x 3, array via ``.limits``),
#: ``friction``. One type for recordings and backends.


@dataclass(frozen=True)
class Sample:
    """The latest measurement of a backend.

    Attributes
    ----------
    t : float
        Time of the measurement, s (backend clock; starts near 0).
    q : (3,) float
        Measured joint positions ``(q1, q2, q3)``, m (potentiometers).
    force : (3,) float
        Force (N) the object exerts on the upper finger, sensor axes (= B's axes).
    torque : (3,) float
        Torque (N m) of that wrench about the sensor origin, sensor axes.
    """

    t: float
    q: np.ndarray
    force: np.ndarray
    torque: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "q", _vec(self.q, 3, "q"))
        object.__setattr__(self, "force", _vec(self.force, 3, "force"))
        object.__setattr__(self, "torque", _vec(self.torque, 3, "torque"))

    @classmethod
    def of_arrays(cls, t: float, q: np.ndarray, force: np.ndarray,
                  torque: np.ndarray) -> Sample:
        """A sample of arrays the caller made for it, without the constructor's checks.

        A backend's hot path: the checks and copies cost as much as a compiled physics
        step. The caller guarantees what the constructor would make sure of.

        Parameters
        ----------
        t : float
            s.
        q, force, torque : (3,) float
            Fresh float64 arrays (the sample keeps them), m, N, N m.
        """
        sample = object.__new__(cls)
        sample.__dict__.update(t=t, q=q, force=force, torque=torque)
        return sample


@dataclass(frozen=True)
class JointCommand:
    """Set-points for the three joints.

    Attributes
    ----------
    q2, q3 : float
        Position targets (m) of the upper finger's translation along B's x and y.
    grip_force : float
        Target grip force (N, > 0) that the force loop on q1 keeps: the magnitude of the
        normal (z) component of the contact force on the upper finger.
    """

    q2: float
    q3: float
    grip_force: float


@dataclass(frozen=True)
class ObjectPose:
    """A ground-truth object pose ``T_B_O`` (conventions.md).

    Attributes
    ----------
    t : float
        Time, s (same clock as :class:`Sample`).
    position : (3,) float
        Position of O's origin in B, m.
    quat_wxyz : (4,) float
        Unit quaternion (w, x, y, z) rotating O's axes into B's.
    lower_contact : (3,) float or None
        The true contact point on the lower finger, in B, m (a simulator knows it; a replay
        or motion capture does not: None).
    """

    t: float
    position: np.ndarray
    quat_wxyz: np.ndarray
    lower_contact: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vec(self.position, 3, "position"))
        object.__setattr__(self, "quat_wxyz", _vec(self.quat_wxyz, 4, "quat_wxyz"))
        if self.lower_contact is not None:
            object.__setattr__(self, "lower_contact",
                               _vec(self.lower_contact, 3, "lower_contact"))

    @classmethod
    def of_arrays(cls, t: float, position: np.ndarray, quat_wxyz: np.ndarray,
                  lower_contact: np.ndarray | None = None) -> ObjectPose:
        """A pose of arrays the caller made for it, without the constructor's checks
        (:meth:`Sample.of_arrays`).

        Parameters
        ----------
        t : float
            s.
        position : (3,) float
            m.
        quat_wxyz : (4,) float
            Unit quaternion, w >= 0.
        lower_contact : (3,) float or None
            m.
        """
        pose = object.__new__(cls)
        pose.__dict__.update(t=t, position=position, quat_wxyz=quat_wxyz,
                             lower_contact=lower_contact)
        return pose


@runtime_checkable
class Backend(Protocol):
    """A hand: read samples, write joint commands, advance time.

    Implemented by :class:`dexroll.hardware.sim.simulator.Simulator`, the recorded-data replay
    (:mod:`dexroll.hardware.replay`) and the hardware drivers. A backend is a context manager;
    leaving the ``with`` block calls :meth:`close`.

    Attributes
    ----------
    hand : Hand
        The hand's static description (sensor offset, plate size, joint ranges, friction).
    """

    hand: Hand

    @property
    def time(self) -> float:
        """Current backend time, s."""
        ...

    def read(self) -> Sample:
        """The latest sample: joint positions and upper-finger wrench.

        Returns
        -------
        Sample
            The newest joint reading and the newest wrench reading; ``t`` is the newer of
            the two measurement times. Streams run at their own rates, so consecutive calls
            may return the same values.
        """
        ...

    def command(self, cmd: JointCommand) -> None:
        """Set new joint targets; they hold until the next call.

        Parameters
        ----------
        cmd : JointCommand
            Position targets for q2, q3 (clipped to the joint ranges) and the grip force
            that the q1 force loop keeps.
        """
        ...

    def step(self, dt: float) -> Sample:
        """Advance the backend by ``dt`` seconds and return the latest sample.

        A simulator integrates ``dt`` of simulated time as fast as it can; a replay moves
        its cursor; a hardware driver blocks until ``dt`` of wall-clock time has passed
        (real time).

        Parameters
        ----------
        dt : float
            Time step, s (> 0).

        Returns
        -------
        Sample
            Same as :meth:`read` after the step.
        """
        ...

    def ground_truth(self) -> ObjectPose | None:
        """The true object pose ``T_B_O`` now, or None when the backend has no truth
        (real hand without motion capture)."""
        ...

    def close(self) -> None:
        """Stop the motors (hold position) and release resources; idempotent."""
        ...

    def __enter__(self) -> Backend:
        ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        ...


class BackendBase:
    """Optional mixin giving the context-manager methods of :class:`Backend`."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def close(self) -> None:  # pragma: no cover - overridden
        pass
