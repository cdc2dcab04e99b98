"""A recording's summary: topics, rates, duration, metadata, gaps (``dexroll dataset info``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from dexroll.datasets.reader import collect
from dexroll.datasets.recording import build_recording
from dexroll.datasets.records import TOPIC_TYPES


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a recording (``dataset info``'s ``topics``).

    Attributes
    ----------
    type : str
        The message type (``(not in the format)`` for a topic the format does not define).
    messages : int
    rate_hz, start, end, duration : float or None
        The stream's rate (Hz), first and last stamps and their span (s); None when the
        topic holds no readable stream.
    gaps : int or None
        Gaps in the stream (:meth:`~dexroll.datasets.recording.Stream.gaps`).
    longest_gap_s : float or None
        The longest of them, s.
    unreadable_messages : int or None
        Messages of the wrong type, undecodable or off the format (None: none).
    """

    type: str
    messages: int
    rate_hz: float | None = None
    start: float | None = None
    end: float | None = None
    duration: float | None = None
    gaps: int | None = None
    longest_gap_s: float | None = None
    unreadable_messages: int | None = None

    def to_dict(self) -> dict:
        """The figures the topic has (no null entries)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclass(frozen=True)
class RecordingInfo:
    """Figures of a recording (``dexroll dataset info``).

    Attributes
    ----------
    file : str
    bytes : int
        File size.
    profile, library : str or None
        The MCAP header's (None without a header).
    complete : bool
        The file ends with an intact footer.
    loss : str or None
        What a truncation lost (None when nothing was).
    messages, chunks : int
        Messages read, intact chunks.
    start, end : float or None
        First and last stamps, s (None without a stream).
    duration : float
        s (0 without a stream).
    epoch_ns : int
        The recording's time origin, ns since the Unix epoch.
    topics : dict of str to TopicInfo
    metadata : dict
        ``dexroll.hand``, ``dexroll.object``, ``dexroll.run`` (None when missing), then any
        other metadata record.
    """

    file: str
    bytes: int
    profile: str | None
    library: str | None
    complete: bool
    loss: str | None
    messages: int
    chunks: int
    start: float | None
    end: float | None
    duration: float
    epoch_ns: int
    topics: dict
    metadata: dict

    def to_dict(self) -> dict:
        """Plain JSON data (``dataset info --json``)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["topics"] = {t: e.to_dict() for t, e in self.topics.items()}
        return out


def describe(path) -> RecordingInfo:
    """Figures of a recording (tolerant: works on invalid files too).

    Raises FileNotFoundError or DatasetError (not MCAP) only.
    """

    path = Path(path)
    session, report = collect(path)
    rec = build_recording(session, report, path)
    topics = {}
    for topic, td in session.data.items():
        stream = rec.streams().get(topic)
        figures = {}
        if stream is not None:
            gaps = stream.gaps()
            figures = dict(rate_hz=round(stream.rate, 3), start=float(stream.t[0]),
                           end=float(stream.t[-1]), duration=round(stream.duration, 6),
                           gaps=len(gaps),
                           longest_gap_s=round(max((g for _, g in gaps), default=0.0), 6))
        skipped = td.wrong_type + td.undecodable + td.nonconforming
        topics[topic] = TopicInfo(td.type_name, td.count, **figures,
                                  unreadable_messages=skipped or None)
    for topic, n in session.other_topics.items():
        topics[topic] = TopicInfo("(not in the format)", n)
    streams = rec.streams()
    meta = rec.metadata
    return RecordingInfo(
        file=str(path),
        bytes=report.file_size,
        profile=session.header[0] if session.header else None,
        library=session.header[1] if session.header else None,
        complete=report.complete,
        loss=report.summary(),
        messages=report.messages,
        chunks=report.intact_chunks,
        start=rec.start if streams else None,
        end=rec.end if streams else None,
        duration=round(rec.duration, 6) if streams else 0.0,
        epoch_ns=rec.epoch_ns,
        topics=topics,
        metadata={
            "dexroll.hand": None if meta.hand is None else meta.hand.to_dict(),
            "dexroll.object": meta.object,
            "dexroll.run": meta.run,
            **{k: v for k, v in meta.other.items()},
        },
    )


def format_info(info: RecordingInfo) -> str:
    """Human-readable text of :func:`describe`'s figures."""
    lines = [f"{info.file}: {info.bytes} bytes, {info.messages} messages in "
             f"{info.chunks} chunks, {info.duration:.3f} s"]
    if info.start is not None:
        lines.append(f"  time: {info.start:.6f} .. {info.end:.6f} s "
                     f"(epoch {info.epoch_ns} ns), profile {info.profile!r}")
    if not info.complete or info.loss:
        lines.append(f"  INCOMPLETE: {info.loss or 'no footer'}")
    lines.append(f"  {'topic':<22} {'type':<34} {'msgs':>7} {'rate Hz':>9} {'gaps':>5}"
                 f" {'longest gap s':>13}")
    order = list(TOPIC_TYPES) + [t for t in info.topics if t not in TOPIC_TYPES]
    for topic in order:
        e = info.topics.get(topic)
        if e is None:
            continue
        rate = "-" if e.rate_hz is None else f"{e.rate_hz:.1f}"
        gaps = "-" if e.gaps is None else str(e.gaps)
        longest = f"{e.longest_gap_s:.3f}" if e.gaps else "-"
        extra = "" if e.unreadable_messages is None else f"  ({e.unreadable_messages} unreadable)"
        lines.append(f"  {topic:<22} {e.type:<34} {e.messages:>7} {rate:>9} {gaps:>5}"
                     f" {longest:>13}{extra}")
    for key in ("dexroll.hand", "dexroll.object", "dexroll.run"):
        v = info.metadata.get(key)
        lines.append(f"  {key}: {'(missing)' if v is None else v}")
    for key, v in info.metadata.items():
        if key not in ("dexroll.hand", "dexroll.object", "dexroll.run"):
            lines.append(f"  {key}: {v}")
    return "\n".join(lines)
