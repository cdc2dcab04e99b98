"""Typed values of a recording: the hand's metadata and one sample per message type.

The topics, message types and units are those of ``docs/dataset-format.md``; times are
seconds (float) since the recording's epoch (``dexroll.run`` key ``epoch_ns``, 0 if absent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dexroll.errors import UsageError

JOINT_STATES = "/hand/joint_states"
JOINT_COMMANDS = "/hand/joint_commands"
WRENCH = "/tactile/wrench"
POSE = "/object/pose"
CONTACTS = "/tactile/contacts"

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
POSE_ARRAY_TYPE = "geometry_msgs/msg/PoseArray"

#: topic -> ROS 2 message type, for every topic of the format.
TOPIC_TYPES = {
    JOINT_STATES: JOINT_STATE_TYPE,
    JOINT_COMMANDS: JOINT_STATE_TYPE,
    WRENCH: WRENCH_TYPE,
    POSE: POSE_TYPE,
    CONTACTS: POSE_ARRAY_TYPE,
}
REQUIRED_TOPICS = (JOINT_STATES, WRENCH)
JOINT_NAMES = ("q1", "q2", "q3")
SENSOR_FRAME = "tactile_sensor"
HAND_FRAME = "hand"

HAND_KEY = "dexroll.hand"
OBJECT_KEY = "dexroll.object"
RUN_KEY = "dexroll.run"


class DatasetError(UsageError):
    """A recording that cannot be read or does not follow dataset-format.md (exit 2)."""


def _finite(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x


@dataclass(frozen=True)
class HandMetadata:
    """The hand's geometry, stored as the ``dexroll.hand`` metadata record.

    Parameters
    ----------
    sensor_offset : float
        Distance (m) from the upper finger's contact surface back to the sensor origin.
    finger_half_size : (2,) float
        Half extents (m) of the finger plates along x and y.
    q_limits : 3 pairs (lo, hi)
        Joint limits (m) of q1, q2, q3.
    friction : float
        Coulomb friction coefficient at the contacts.
    """

    sensor_offset: float
    finger_half_size: tuple[float, float]
    q_limits: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    friction: float

    def __post_init__(self):
        object.__setattr__(self, "sensor_offset", _finite("sensor_offset", self.sensor_offset))
        object.__setattr__(self, "friction", _finite("friction", self.friction))
        hs = tuple(self.finger_half_size)
        if len(hs) != 2:
            raise ValueError(f"finger_half_size must have 2 entries, got {len(hs)}")
        object.__setattr__(
            self, "finger_half_size", tuple(_finite("finger_half_size", h) for h in hs)
        )
        lim = tuple(self.q_limits)
        if len(lim) != 3 or any(len(p) != 2 for p in lim):
            raise ValueError("q_limits must be 3 pairs [lo, hi]")
        lim = tuple(
            (_finite(f"q_limits[{i}]", lo), _finite(f"q_limits[{i}]", hi))
            for i, (lo, hi) in enumerate(lim)
        )
        for i, (lo, hi) in enumerate(lim):
            if lo > hi:
                raise ValueError(f"q_limits[{i}]: lo {lo} > hi {hi}")
        object.__setattr__(self, "q_limits", lim)

    def to_dict(self) -> dict:
        """The JSON object of ``dexroll.hand`` (dataset-format.md)."""
        return {
            "sensor_offset": self.sensor_offset,
            "finger_half_size": list(self.finger_half_size),
            "q_limits": [list(p) for p in self.q_limits],
            "friction": self.friction,
        }

    @classmethod
    def from_dict(cls, d: dict) -> HandMetadata:
        """Inverse of :meth:`to_dict`; raises ValueError naming a missing or bad key."""
        if not isinstance(d, dict):
            raise ValueError(f"hand metadata must be a JSON object, got {type(d).__name__}")
        missing = [k for k in ("sensor_offset", "finger_half_size", "q_limits", "friction")
                   if k not in d]
        if missing:
            raise ValueError(f"hand metadata lacks {', '.join(missing)}")
        try:
            return cls(
                sensor_offset=d["sensor_offset"],
                finger_half_size=tuple(d["finger_half_size"]),
                q_limits=tuple(tuple(p) for p in d["q_limits"]),
                friction=d["friction"],
            )
        except TypeError as exc:
            raise ValueError(f"hand metadata malformed: {exc}") from None

    @property
    def limits(self) -> np.ndarray:
        """(3, 2) float: the joint limits as an array."""
        return np.array(self.q_limits, dtype=float)


@dataclass(frozen=True, slots=True)
class JointSample:
    """One ``sensor_msgs/msg/JointState`` (states or commands).

    ``position`` (3,) in m, ordered q1, q2, q3; ``velocity``/``effort`` (3,) or None.
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray | None = None
    effort: np.ndarray | None = None
    topic: str = JOINT_STATES


@dataclass(frozen=True, slots=True)
class WrenchSample:
    """One ``/tactile/wrench``: force (3,) N and torque (3,) N m in the sensor frame."""

    t: float
    force: np.ndarray
    torque: np.ndarray
    frame_id: str = SENSOR_FRAME


@dataclass(frozen=True, slots=True)
class PoseSample:
    """One ``/object/pose``: ``T_B_O`` as position (3,) m and quaternion (4,) (w, x, y, z)."""

    t: float
    position: np.ndarray
    quat_wxyz: np.ndarray
    frame_id: str = HAND_FRAME


@dataclass(frozen=True, slots=True)
class ContactsSample:
    """One ``/tactile/contacts``: contact points (3,) in B on the upper and lower finger."""

    t: float
    upper: np.ndarray
    lower: np.ndarray


@dataclass(frozen=True)
class RecordingMetadata:
    """The metadata records of a file: hand (None if absent), object and run dicts."""

    hand: HandMetadata | None
    object: dict | None = None
    run: dict | None = None
    other: dict = field(default_factory=dict)
