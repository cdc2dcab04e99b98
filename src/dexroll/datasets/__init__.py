"""dexroll.datasets: MCAP recordings of runs (docs/dataset-format.md).

Writer, tolerant reader, validation, synthetic runs and the shipped sample. Depends only on
numpy, mcap and mcap-ros2-support (imported inside the functions that use them).
"""

from dexroll.datasets.records import (
    ContactsSample,
    HandMetadata,
    JointSample,
    PoseSample,
    RecordingMetadata,
    WrenchSample,
)
from dexroll.datasets.writer import RecordingWriter

__all__ = [
    "ContactsSample",
    "HandMetadata",
    "JointSample",
    "PoseSample",
    "RecordingMetadata",
    "RecordingWriter",
    "WrenchSample",
]
