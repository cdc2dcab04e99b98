"""Write -> read is exact for every record type (property tests), through both readers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dexroll.datasets import (
    ContactsSample,
    JointSample,
    PoseSample,
    RecordingWriter,
    WrenchSample,
    iter_records,
    load_recording,
)
from dexroll.kinematics.hand import Hand

HAND = Hand(0.01, (0.05, 0.04), ((0.0, 0.1), (-0.05, 0.05), (-0.05, 0.05)), 0.8)
finite = st.floats(allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite)
stamps = st.lists(st.integers(0, 2**42), min_size=1, max_size=25, unique=True).map(sorted)
SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


def _bits(a) -> bytes:
    return np.asarray(a, dtype=float).tobytes()


def _write(path: Path, kind: str, ns_list, values, epoch_ns=0):
    with RecordingWriter(path, HAND, chunk_seconds=1e-6 * (1 + len(ns_list) % 7),
                         epoch_ns=epoch_ns) as w:
        for ns, v in zip(ns_list, values):
            t = ns / 1e9
            if kind == "joint":
                w.write_joint_state(t, v[0], velocity=v[1], effort=v[2])
            elif kind == "command":
                w.write_joint_command(t, v[0])
            elif kind == "wrench":
                w.write_wrench(t, v[0], v[1])
            elif kind == "pose":
                w.write_pose(t, v[0], v[1])
            else:
                w.write_contacts(t, v[0], v[1])


VALUES = {
    "joint": st.tuples(vec3, st.none() | vec3, st.none() | vec3),
    "command": st.tuples(vec3),
    "wrench": st.tuples(vec3, vec3),
    "pose": st.tuples(vec3, st.tuples(finite, finite, finite, finite)),
    "contacts": st.tuples(vec3, vec3),
}


@st.composite
def run(draw):
    kind = draw(st.sampled_from(sorted(VALUES)))
    ns_list = draw(stamps)
    values = [draw(VALUES[kind]) for _ in ns_list]
    epoch = draw(st.sampled_from([0, 1_700_000_000_000_000_000]))
    return kind, ns_list, values, epoch


def _fields(s):
    if isinstance(s, JointSample):
        return [s.position, s.velocity, s.effort]
    if isinstance(s, WrenchSample):
        return [s.force, s.torque]
    if isinstance(s, PoseSample):
        return [s.position, s.quat_wxyz]
    assert isinstance(s, ContactsSample)
    return [s.upper, s.lower]


@SETTINGS
@given(run())
def test_streaming_round_trip_is_exact(tmp_path, case):
    kind, ns_list, values, epoch = case
    path = tmp_path / f"{kind}.mcap"
    _write(path, kind, ns_list, values, epoch)
    got = list(iter_records(path))
    assert len(got) == len(ns_list)
    for s, ns, v in zip(got, ns_list, values):
        assert s.t == ns / 1e9
        if kind == "command":
            assert s.topic == "/hand/joint_commands" and s.velocity is None
        for a, b in zip(_fields(s), v):
            if b is None:
                assert a is None
            else:
                assert _bits(a) == _bits(b)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::UserWarning")  # single-topic files are not valid runs
@SETTINGS
@given(run())
def test_load_recording_round_trip_is_exact(tmp_path, case):
    kind, ns_list, values, epoch = case
    path = tmp_path / f"{kind}.mcap"
    _write(path, kind, ns_list, values, epoch)
    rec = load_recording(path, strict=False)
    stream = {"joint": rec.joint_states, "command": rec.joint_commands, "wrench": rec.wrench,
              "pose": rec.pose, "contacts": rec.contacts}[kind]
    assert list(stream.stamp_ns) == [epoch + ns for ns in ns_list]
    assert _bits(stream.t) == _bits([ns / 1e9 for ns in ns_list])
    cols = {"joint": ["position", "velocity", "effort"], "command": ["position"],
            "wrench": ["force", "torque"], "pose": ["position", "quat_wxyz"],
            "contacts": ["upper", "lower"]}[kind]
    for j, name in enumerate(cols):
        arr = getattr(stream, name)
        for i, v in enumerate(values):
            if v[j] is None:
                assert arr is None or np.isnan(arr[i]).all()
            else:
                assert _bits(arr[i]) == _bits(v[j])


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 1e5, allow_nan=False))
def test_float_times_round_to_the_nanosecond(t):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "t.mcap"
        with RecordingWriter(path, HAND) as w:
            w.write_wrench(t, [0, 0, 0], [0, 0, 0])
        (s,) = list(iter_records(path))
    assert abs(s.t - t) <= 0.5e-9 + 4 * np.spacing(t)  # nearest ns, then one rounding


def test_non_strict_writer_keeps_non_finite_values(tmp_path):
    path = tmp_path / "nan.mcap"
    with RecordingWriter(path, HAND, strict=False) as w:
        w.write_wrench(0.0, [np.nan, np.inf, -np.inf], [0, 0, 0])
    (s,) = list(iter_records(path))
    assert np.isnan(s.force[0]) and s.force[1] == np.inf and s.force[2] == -np.inf


def test_rosbags_reads_a_recording(run_file):
    """The rosbags library (shares no code with mcap or dexroll) decodes every message."""
    from rosbags.highlevel import AnyReader

    rec = load_recording(run_file)
    with AnyReader([Path(run_file)]) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        assert types == {
            "/hand/joint_states": "sensor_msgs/msg/JointState",
            "/hand/joint_commands": "sensor_msgs/msg/JointState",
            "/tactile/wrench": "geometry_msgs/msg/WrenchStamped",
            "/object/pose": "geometry_msgs/msg/PoseStamped",
            "/tactile/contacts": "geometry_msgs/msg/PoseArray",
        }
        got = {k: [] for k in types}
        for conn, ts, raw in r.messages():
            m = r.deserialize(raw, conn.msgtype)
            assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == ts
            got[conn.topic].append((ts, m))
    js = got["/hand/joint_states"]
    assert [ts for ts, _ in js] == list(rec.joint_states.stamp_ns)
    assert np.array_equal(np.array([m.position for _, m in js]), rec.joint_states.position)
    assert np.array_equal(np.array([m.velocity for _, m in js]), rec.joint_states.velocity)
    assert all(m.name == ["q1", "q2", "q3"] for _, m in js)
    wr = got["/tactile/wrench"]
    f = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for _, m in wr])
    assert np.array_equal(f, rec.wrench.force)
    assert {m.header.frame_id for _, m in wr} == {"tactile_sensor"}
    po = got["/object/pose"]
    q = np.array([[m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y,
                   m.pose.orientation.z] for _, m in po])
    assert np.array_equal(q, rec.pose.quat_wxyz)
    co = got["/tactile/contacts"]
    up = np.array([[m.poses[0].position.x, m.poses[0].position.y, m.poses[0].position.z]
                   for _, m in co])
    assert np.array_equal(up, rec.contacts.upper)


def test_mcap_ros2_decoder_agrees_with_the_fast_decoder(run_file):
    """Every message decoded by mcap's reader + mcap_ros2 equals our typed record."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    ours = list(iter_records(run_file))
    with open(run_file, "rb") as f:
        ref = list(make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages(log_time_order=False))
    assert len(ref) == len(ours)
    for s, (_sch, ch, msg, m) in zip(ours, ref):
        assert s.t * 1e9 == msg.log_time or abs(s.t * 1e9 - msg.log_time) < 1
        if ch.topic == "/hand/joint_states":
            assert list(s.position) == m.position and list(s.velocity) == m.velocity
        elif ch.topic == "/tactile/wrench":
            assert list(s.torque) == [m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z]
        elif ch.topic == "/object/pose":
            o = m.pose.orientation
            assert list(s.quat_wxyz) == [o.w, o.x, o.y, o.z]
        elif ch.topic == "/tactile/contacts":
            assert list(s.lower) == [m.poses[1].position.x, m.poses[1].position.y,
                                     m.poses[1].position.z]


@pytest.mark.slow
def test_chunking_changes_nothing(make_run, tmp_path):
    """One chunk per message or a few large chunks: the same recording."""
    fine = load_recording(make_run(tmp_path / "fine.mcap", chunk_seconds=1e-4))
    coarse = load_recording(make_run(tmp_path / "coarse.mcap", chunk_seconds=10.0))
    assert fine.report.intact_chunks > 400 and coarse.report.intact_chunks == 1
    for a, b in ((fine.joint_states, coarse.joint_states), (fine.wrench, coarse.wrench),
                 (fine.pose, coarse.pose), (fine.contacts, coarse.contacts)):
        assert np.array_equal(a.stamp_ns, b.stamp_ns)
        for f in ("position", "velocity", "force", "torque", "quat_wxyz", "upper", "lower"):
            if hasattr(a, f):
                assert np.array_equal(getattr(a, f), getattr(b, f))
    assert [s.t for s in iter_records(tmp_path / "fine.mcap")] == [
        s.t for s in iter_records(tmp_path / "coarse.mcap")]


@pytest.mark.slow
def test_rosbags_opens_the_shipped_sample():
    from rosbags.highlevel import AnyReader

    from dexroll.datasets.info import describe
    from dexroll.datasets.sample import sample_path

    info = describe(sample_path())
    counts: dict[str, int] = {}
    with AnyReader([sample_path()]) as r:
        for conn, _ts, raw in r.messages():
            r.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts == {t: e.messages for t, e in info.topics.items()}
