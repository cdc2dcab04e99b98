"""dexroll.datasets: MCAP recordings of runs (docs/dataset-format.md).

Writer, tolerant reader, validation, synthetic runs and the shipped sample. Depends only on
numpy, mcap and mcap-ros2-support (imported inside the functions that use them).
"""

from dexroll.datasets._scan import ScanReport
from dexroll.datasets.reader import RecordingReader, iter_records
from dexroll.datasets.recording import (
    Aligned,
    ContactsStream,
    JointStream,
    PoseStream,
    Recording,
    WrenchStream,
    load_recording,
)
from dexroll.datasets.records import (
    ContactsSample,
    DatasetError,
    HandMetadata,
    JointSample,
    PoseSample,
    RecordingMetadata,
    WrenchSample,
)
from dexroll.datasets.validate import Issue, is_valid, validate
from dexroll.datasets.writer import RecordingWriter

__all__ = [
    "Aligned",
    "ContactsSample",
    "ContactsStream",
    "DatasetError",
    "HandMetadata",
    "Issue",
    "JointStream",
    "PoseStream",
    "Recording",
    "RecordingReader",
    "ScanReport",
    "WrenchStream",
    "is_valid",
    "iter_records",
    "load_recording",
    "validate",
    "JointSample",
    "PoseSample",
    "RecordingMetadata",
    "RecordingWriter",
    "WrenchSample",
]
