"""Reading recordings: a streaming reader of typed records and the whole-run loader.

Both walk the file once with the tolerant scan of :mod:`dexroll.datasets._scan` (a file cut
off by a crash is read up to its last intact chunk, with a warning saying what was lost) and
decode the CDR messages with :mod:`dexroll.datasets._cdr`.
"""

from __future__ import annotations

import json
import math
import warnings
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from dexroll.datasets import _cdr
from dexroll.datasets._scan import ScanReport, scan
from dexroll.datasets.records import (
    HAND_KEY,
    JOINT_NAMES,
    JOINT_STATE_TYPE,
    OBJECT_KEY,
    POSE_ARRAY_TYPE,
    POSE_TYPE,
    RUN_KEY,
    TOPIC_TYPES,
    WRENCH_TYPE,
    ContactsSample,
    HandMetadata,
    JointSample,
    PoseSample,
    RecordingMetadata,
    WrenchSample,
)

_NAN3 = (math.nan,) * 3
# Absent velocity / effort: NaN values and a 0 presence flag (the last two columns).
_NOV, _NOE = _NAN3, _NAN3
_F00, _F10, _F01, _F11 = (0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)
_NS = 1_000_000_000
#: Messages per topic gathered before they are packed into arrays (see TopicData).
BLOCK = 1 << 16

#: Width of a normalized row per message type: (sec, nanosec, numbers...); joint rows are
#: (sec, nsec, q1..q3, v1..v3, e1..e3, has_velocity, has_effort).
ROW_WIDTH = {JOINT_STATE_TYPE: 13, WRENCH_TYPE: 8, POSE_TYPE: 9, POSE_ARRAY_TYPE: 8}


def _joint_row_fn(shape):
    """Row (sec, nsec, q1..q3, v1..v3, e1..e3, has_v, has_e) from a JointState, or None."""
    _frame, names, n_p, n_v, n_e = shape
    if (sorted(names) != sorted(JOINT_NAMES) or len(names) != 3 or n_p != 3
            or n_v not in (0, 3) or n_e not in (0, 3)):
        return None
    if tuple(names) == JOINT_NAMES:
        if n_v == 0 and n_e == 0:
            return lambda v: v + _NOV + _NOE + _F00
        if n_e == 0:
            return lambda v: v + _NOE + _F10
        if n_v == 0:
            return lambda v: v[:5] + _NOV + v[5:] + _F01
        return lambda v: v + _F11
    idx = [names.index(j) for j in JOINT_NAMES]

    def reorder(v):
        out = list(v[:2])
        o = 2
        for n in (n_p, n_v, n_e):
            out += [v[o + i] for i in idx] if n else _NAN3
            o += n
        return (*out, float(n_v > 0), float(n_e > 0))

    return reorder


def _row_fn(type_name: str, shape):
    if type_name == JOINT_STATE_TYPE:
        return _joint_row_fn(shape)
    if type_name == POSE_ARRAY_TYPE:
        return (lambda v: v[:5] + v[9:12]) if shape[1] == 2 else None
    return lambda v: v


class TopicData:
    """What the scan collected for one topic of the format (rows, times, shapes, faults)."""

    def __init__(self, topic: str):
        self.topic = topic
        self.type_name = TOPIC_TYPES[topic]
        # Rows are gathered in Python lists and packed into arrays every BLOCK messages,
        # so a long run costs ~ 8 bytes per number, not a Python object per number.
        self.rows: list[tuple] = []
        self.log: list[int] = []
        self.pub: list[int] = []
        self._blocks: list[np.ndarray] = []
        self._log_blocks: list[np.ndarray] = []
        self._pub_blocks: list[np.ndarray] = []
        self._packed = 0
        self.shapes: Counter = Counter()
        self.found_types: Counter = Counter()  # (schema name, schema enc, message enc)
        self.wrong_type = 0
        self.undecodable = 0
        self.nonconforming = 0
        self._fns: dict = {}

    def row_fn(self, shape):
        fn = self._fns.get(shape, False)
        if fn is False:
            fn = self._fns[shape] = _row_fn(self.type_name, shape)
        return fn

    @property
    def count(self) -> int:
        """Messages of this topic seen in the file (decodable or not)."""
        return (self._packed + len(self.rows) + self.wrong_type + self.undecodable
                + self.nonconforming)

    def pack(self) -> None:
        """Move the gathered rows and times into arrays."""
        if not self.rows:
            return
        w = ROW_WIDTH[self.type_name]
        self._blocks.append(np.array(self.rows, dtype=float).reshape(-1, w))
        self._log_blocks.append(np.array(self.log, dtype=np.int64))
        self._pub_blocks.append(np.array(self.pub, dtype=np.int64))
        self._packed += len(self.rows)
        self.rows, self.log, self.pub = [], [], []

    def array(self) -> np.ndarray:
        """(n, width) float: the conforming messages' rows."""
        self.pack()
        if not self._blocks:
            return np.empty((0, ROW_WIDTH[self.type_name]))
        if len(self._blocks) > 1:
            self._blocks = [np.concatenate(self._blocks)]
        return self._blocks[0]

    def times(self) -> tuple[np.ndarray, np.ndarray]:
        """(n,) int64 MCAP log_time and publish_time of the conforming messages."""
        self.pack()
        if not self._log_blocks:
            return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
        return np.concatenate(self._log_blocks), np.concatenate(self._pub_blocks)

    def stamps_ns(self, rows: np.ndarray) -> np.ndarray:
        """(n,) int64 header stamps in ns."""
        return rows[:, 0].astype(np.int64) * _NS + rows[:, 1].astype(np.int64)


class _Session:
    """Follows schemas, channels and metadata of a scan; maps channels to decoders."""

    def __init__(self, topics=None):
        self.schemas: dict[int, tuple] = {}
        self.handlers: dict[int, tuple] = {}
        self.data: dict[str, TopicData] = {}
        self.metadata: dict[str, dict] = {}
        self.other_topics: Counter = Counter()
        self.header: tuple | None = None
        self.unknown_channel = 0
        self.wanted = None if topics is None else set(topics)

    def event(self, rec) -> None:
        kind = rec[0]
        if kind == "schema":
            self.schemas[rec[1]] = (rec[2], rec[3])
        elif kind == "channel":
            _, cid, sid, topic, msg_enc, _meta = rec
            name, sch_enc = self.schemas.get(sid, ("", ""))
            if topic not in TOPIC_TYPES:
                self.handlers[cid] = (None, None, topic)
                return
            if self.wanted is not None and topic not in self.wanted:
                self.handlers[cid] = (None, None, None)
                return
            td = self.data.get(topic) or self.data.setdefault(topic, TopicData(topic))
            td.found_types[name, sch_enc, msg_enc] += 1
            ok = name == td.type_name and sch_enc == "ros2msg" and msg_enc == "cdr"
            self.handlers[cid] = (td, _cdr.Decoder(td.type_name) if ok else None, topic)
        elif kind == "metadata":
            self.metadata[rec[1]] = rec[2]
        elif kind == "header":
            self.header = (rec[1], rec[2])


def _loads(value: str):
    try:
        return json.loads(value)
    except ValueError:
        return value  # a bare string a writer did not JSON-encode


def _parse_json_meta(meta: dict, name: str):
    """The JSON object of a metadata record: each map value decoded as JSON.

    Also accepted: a single key ``"json"`` holding the whole object as one JSON string.
    """
    rec = meta.get(name)
    if rec is None:
        return None
    if set(rec) == {"json"}:
        return json.loads(rec["json"])
    return {k: _loads(v) for k, v in rec.items()}


def parse_metadata(meta: dict) -> tuple[RecordingMetadata, list[str]]:
    """RecordingMetadata from raw MCAP metadata records, and the problems found."""
    problems = []
    hand = obj = run = None
    try:
        d = _parse_json_meta(meta, HAND_KEY)
        hand = None if d is None else HandMetadata.from_dict(d)
    except ValueError as exc:
        problems.append(f"{HAND_KEY}: {exc}")
    for key in (OBJECT_KEY, RUN_KEY):
        try:
            d = _parse_json_meta(meta, key)
        except ValueError as exc:
            problems.append(f"{key}: {exc}")
            continue
        if d is not None and not isinstance(d, dict):
            problems.append(f"{key}: must be a JSON object")
            continue
        if key == OBJECT_KEY:
            obj = d
        else:
            run = d
    other = {k: v for k, v in meta.items() if k not in (HAND_KEY, OBJECT_KEY, RUN_KEY)}
    return RecordingMetadata(hand, obj, run, other), problems


def epoch_of(meta: RecordingMetadata) -> int:
    """The recording's epoch in ns (``dexroll.run`` ``epoch_ns``, else 0)."""
    try:
        return int((meta.run or {}).get("epoch_ns", 0))
    except (TypeError, ValueError):
        return 0


def warn_loss(report: ScanReport, path, stacklevel: int = 3) -> None:
    """Warn (UserWarning) if the scan dropped data."""
    text = report.summary()
    if text:
        warnings.warn(f"{path}: {text}", stacklevel=stacklevel)


def collect(path, topics=None) -> tuple[_Session, ScanReport]:
    """One pass over a file: per-topic rows of numbers, metadata, integrity report."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such file: {path}")
    if path.is_dir():
        raise IsADirectoryError(f"is a directory: {path}")
    report = ScanReport()
    s = _Session(topics)
    handlers = s.handlers
    for rec in scan(path, report):
        if rec[0] != "m":
            s.event(rec)
            continue
        h = handlers.get(rec[1])
        if h is None:
            s.unknown_channel += 1
            continue
        td, dec, topic = h
        if td is None:
            if topic is not None:
                s.other_topics[topic] += 1
            continue
        if dec is None:
            td.wrong_type += 1
            continue
        try:
            shape, vals = dec(rec[4])
        except _cdr.CdrError:
            td.undecodable += 1
            continue
        td.shapes[shape] += 1
        fn = td.row_fn(shape)
        if fn is None:
            td.nonconforming += 1
            continue
        rows = td.rows
        rows.append(fn(vals))
        td.log.append(rec[2])
        td.pub.append(rec[3])
        if len(rows) >= BLOCK:
            td.pack()
    return s, report


def _sample_fn(topic: str, type_name: str, epoch: int):
    def t_of(row):
        return (int(row[0]) * _NS + int(row[1]) - epoch) / _NS

    if type_name == JOINT_STATE_TYPE:
        def joint(row, shape):
            return JointSample(
                t_of(row), np.array(row[2:5]),
                np.array(row[5:8]) if shape[3] else None,
                np.array(row[8:11]) if shape[4] else None, topic)
        return joint
    if type_name == WRENCH_TYPE:
        return lambda row, shape: WrenchSample(
            t_of(row), np.array(row[2:5]), np.array(row[5:8]), shape[0])
    if type_name == POSE_TYPE:
        return lambda row, shape: PoseSample(
            t_of(row), np.array(row[2:5]), np.array((row[8], row[5], row[6], row[7])), shape[0])
    return lambda row, shape: ContactsSample(t_of(row), np.array(row[2:5]), np.array(row[5:8]))


class RecordingReader:
    """Streams a recording's messages as typed samples, in file order.

    >>> reader = RecordingReader("run.mcap")            # doctest: +SKIP
    >>> reader.metadata.hand                            # doctest: +SKIP
    >>> for s in reader.records({"/tactile/wrench"}):   # doctest: +SKIP
    ...     print(s.t, s.force)

    Only one chunk is held in memory at a time. Messages that do not follow the format
    (wrong type, undecodable, wrong joint names) are skipped and counted in
    :attr:`skipped`; use :func:`dexroll.datasets.validate` to see why. A truncated file
    ends the iteration at its last intact chunk with a warning.
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"no such file: {self.path}")
        pre = ScanReport()
        s = _Session()
        for rec in scan(self.path, pre, skip_chunks=True):
            if rec[0] != "m":
                s.event(rec)
        self.metadata, self.metadata_problems = parse_metadata(s.metadata)
        self.epoch_ns = epoch_of(self.metadata)
        self.report: ScanReport | None = None
        self.skipped: Counter = Counter()

    def records(self, topics=None) -> Iterator:
        """Yield JointSample / WrenchSample / PoseSample / ContactsSample in file order."""
        report = ScanReport()
        s = _Session(topics)
        makers: dict[str, object] = {}
        for rec in scan(self.path, report):
            if rec[0] != "m":
                s.event(rec)
                continue
            h = s.handlers.get(rec[1])
            if h is None or h[0] is None:
                continue
            td, dec, topic = h
            if dec is None:
                self.skipped[topic, "wrong type"] += 1
                continue
            try:
                shape, vals = dec(rec[4])
            except _cdr.CdrError:
                self.skipped[topic, "undecodable"] += 1
                continue
            fn = td.row_fn(shape)
            if fn is None:
                self.skipped[topic, "nonconforming"] += 1
                continue
            mk = makers.get(topic)
            if mk is None:
                mk = makers[topic] = _sample_fn(topic, td.type_name, self.epoch_ns)
            yield mk(fn(vals), shape)
        self.report = report
        warn_loss(report, self.path)


def iter_records(path, topics=None) -> Iterator:
    """Stream the typed samples of a recording (see :class:`RecordingReader`)."""
    return RecordingReader(path).records(topics)


__all__ = ["RecordingReader", "collect", "iter_records", "parse_metadata"]
