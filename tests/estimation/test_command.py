"""``dexroll estimate`` end to end: files per conventions.md, errors, the barely-moving warning."""

import json

import numpy as np
import pytest

from dexroll.app.cli import main
from dexroll.datasets import RecordingWriter
from dexroll.estimation.io import read_poses, stream_from_recording
from dexroll.estimation.synthetic import synthetic_stream
from dexroll.geometry import Ellipsoid, load_model
from dexroll.geometry.rotations import matrix_to_quat
from dexroll.kinematics.hand import Hand
from dexroll.kinematics.tactile import wrench_from_contact

HAND = Hand(sensor_offset=0.01, finger_half_size=(0.06, 0.06),
                    q_limits=((0.0, 0.15), (-0.15, 0.15), (-0.15, 0.15)), friction=0.8)
BODY = Ellipsoid([0.03, 0.025, 0.02])


def write_recording(path, stream, truth, wrench=True, grip=5.0):
    """A recording whose wrench puts the sensed contacts exactly where ``stream`` has them."""
    d = stream.upper - stream.lower
    force = grip * d / d[:, 2:3]  # on the upper finger, along the line of the contacts
    torque = wrench_from_contact(stream.q, stream.upper, force, HAND.sensor_offset)
    with RecordingWriter(path, HAND, object_meta=BODY.to_dict()) as w:
        for i, t in enumerate(stream.t):
            w.write_joint_state(t, stream.q[i])
            if wrench:
                w.write_wrench(t, force[i], torque[i])
            w.write_pose(t, truth.p[i], matrix_to_quat(truth.R[i]))
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    stream, truth = synthetic_stream(BODY, duration=6.0, rate=200.0, seed=5)
    return write_recording(tmp_path_factory.mktemp("rec") / "run.mcap", stream, truth), stream


@pytest.mark.slow
def test_stream_from_recording_round_trip(recording):
    from dexroll.datasets import load_recording

    path, stream = recording
    back, truth = stream_from_recording(load_recording(path), rate=200.0)
    assert truth is not None and isinstance(truth.body, Ellipsoid)
    n = min(len(back), len(stream))
    np.testing.assert_allclose(back.lower[:n], stream.lower[:n], atol=1e-9)
    np.testing.assert_allclose(back.upper[:n], stream.upper[:n], atol=1e-9)
    np.testing.assert_allclose(back.grip[:n], 5.0)


@pytest.mark.slow
def test_estimate_writes_the_files(recording, tmp_path, capsys):
    path, _ = recording
    out = tmp_path / "est"
    assert main(["estimate", str(path), "--out", str(out), "--quiet",
                 "--plot", str(tmp_path / "plots"), "--rerun", str(tmp_path / "e.rrd")]) == 0
    assert (out / "poses.csv").read_text().splitlines()[0] == "t,px,py,pz,qw,qx,qy,qz"
    t, R, p = read_poses(out / "poses.csv")
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    import trimesh

    mesh = trimesh.load(out / "surface.ply")
    assert mesh.is_watertight
    model = load_model(out / "model.json")
    assert model.convexity() > 0
    report = json.loads((out / "report.json").read_text())
    for key in ("accuracy_mm", "chamfer_mm", "fscore_1mm", "coverage", "pose_rotation_rms_deg",
                "pose_translation_rms_mm", "realtime_factor"):
        assert np.isfinite(report[key])
    assert report["chamfer_explored_mm"] < 0.5
    assert report["pose_rotation_rms_deg"] < 1.0
    assert (tmp_path / "plots" / "estimate.png").stat().st_size > 0
    assert (tmp_path / "e.rrd").stat().st_size > 0


def test_missing_streams_is_a_one_line_error(tmp_path, capsys):
    stream, truth = synthetic_stream(BODY, duration=1.0, rate=200.0, seed=6)
    path = write_recording(tmp_path / "nowrench.mcap", stream, truth, wrench=False)
    assert main(["estimate", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error" in err


@pytest.mark.slow
def test_barely_moving_object_warns(tmp_path, capsys):
    stream, truth = synthetic_stream(BODY, duration=3.0, rate=200.0, seed=7,
                                     omega=lambda t: (0.02, 0.0))
    path = write_recording(tmp_path / "still.mcap", stream, truth)
    assert main(["estimate", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert "barely moved" in capsys.readouterr().err
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["observability"]["normals_touched"] < 0.1
    assert report["warnings"]
    # one figure per name: the estimate's rolled angle, evaluation.md's coverage (the true
    # angle is rolled_true_deg, the normals touched are not a coverage figure)

    def keys(d):
        return [k for k, v in d.items() for k in [k, *(keys(v) if isinstance(v, dict) else [])]]

    assert keys(report).count("rolled_deg") == 1 and "rolled_true_deg" in report
    assert [k for k in keys(report) if "coverage" in k] == ["coverage"]
    assert report["compliance_m_per_n"] >= 0


@pytest.mark.slow
def test_batch_mode(recording, tmp_path):
    path, _ = recording
    assert main(["estimate", str(path), "--out", str(tmp_path), "--batch", "--quiet"]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["mode"] == "batch"
    assert report["pose_rotation_rms_deg"] < 1.0


def test_out_must_be_a_directory(recording, tmp_path, capsys):
    path, _ = recording
    (tmp_path / "file").write_text("x")
    assert main(["estimate", str(path), "--out", str(tmp_path / "file"), "--quiet"]) == 2
    assert "not a directory" in capsys.readouterr().err


def _read_ply_cloud(path):
    """A PLY point cloud's vertices as a dict of columns: parsed here from the header and the
    data (ascii or binary little-endian), sharing no code with the writer (open3d)."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode("ascii").splitlines()
    assert header[0] == "ply"
    fmt = header[1].split()[1]
    count, props, in_vertex = 0, [], False
    types = {"float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8",
             "uchar": "u1", "uint8": "u1"}
    for line in header[2:]:
        words = line.split()
        if words[0] == "element":
            in_vertex = words[1] == "vertex"
            if in_vertex:
                count = int(words[2])
        elif words[0] == "property" and in_vertex:
            props.append((words[2], types[words[1]]))
    if fmt == "ascii":
        rows = np.loadtxt(raw[end:].decode().splitlines()[:count], ndmin=2)
        return {name: rows[:, i] for i, (name, _) in enumerate(props)}
    assert fmt == "binary_little_endian"
    data = np.frombuffer(raw[end:], dtype=np.dtype(props), count=count)
    return {name: data[name].astype(float) for name, _ in props}


@pytest.mark.slow
def test_estimate_writes_the_contact_cloud(recording, tmp_path):
    from dexroll.datasets import load_recording

    path, _ = recording
    out = tmp_path / "est"
    assert main(["estimate", str(path), "--out", str(out), "--quiet"]) == 0
    cloud = _read_ply_cloud(out / "contacts.ply")
    pts = np.column_stack([cloud["x"], cloud["y"], cloud["z"]])
    nrm = np.column_stack([cloud["nx"], cloud["ny"], cloud["nz"]])
    stream, _ = stream_from_recording(load_recording(path))
    m = int(stream.valid.sum())
    assert pts.shape == (2 * m, 3)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(nrm[:m], -nrm[m:], atol=1e-6)  # the fingers are parallel
    # in O, on the fitted surface, and each normal points out of it (the model's own normal)
    model = load_model(out / "model.json")
    r = np.linalg.norm(pts, axis=1)
    rm = np.linalg.norm(model.radial_point(pts / r[:, None]), axis=1)
    assert np.sqrt(np.mean((r - rm) ** 2)) < 0.5e-3
    g = model.phi_grad(pts)
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    assert np.median(np.einsum("ni,ni->n", g, nrm)) > 0.99


@pytest.mark.slow
def test_python_warnings_are_one_line_each(recording, tmp_path, capsys):
    """A recording cut short by a crash is read up to its last intact chunk, with a warning:
    printed as one ``warning:`` line (no Python source path) and kept in the report."""
    path, _ = recording
    raw = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: int(0.8 * len(raw))])
    out = tmp_path / "est"
    assert main(["estimate", str(cut), "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "Warning" not in err and ".py:" not in err
    lines = [x for x in err.splitlines() if x]
    assert lines and all(x.startswith("dexroll estimate: warning: ") for x in lines)
    report = json.loads((out / "report.json").read_text())
    assert any(str(cut) in w for w in report["warnings"])


@pytest.fixture
def inflated_global(monkeypatch):
    """The global estimator's surface made 20 % too large (as a solver that never left its
    start would leave it)."""
    import dexroll.estimation.run as run_module
    from dexroll.geometry.fitted_model import GaugeModel

    real = run_module.estimate

    def inflated(*args, **kwargs):
        est = real(*args, **kwargs)
        est.model = GaugeModel(est.model.degree, est.model.coefficients / 1.2**2)
        return est

    monkeypatch.setattr(run_module, "estimate", inflated)


@pytest.mark.slow
def test_an_estimate_that_does_not_fit_exits_1(recording, tmp_path, capsys, inflated_global):
    """An estimate whose surface is 20 % too large (as a solver that never left its start
    would leave it) is written, reported and refused: exit 1 and one stderr line."""
    path, _ = recording
    out = tmp_path / "est"
    assert main(["estimate", str(path), "--out", str(out), "--quiet", "--surface", "global"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("dexroll estimate: error: the estimate does not fit the contacts")
    assert not [x for x in err if "error" in x][1:]
    report = json.loads((out / "report.json").read_text())
    assert report["fit"]["fits_contacts"] is False
    assert report["fit"]["contact_residual_mm"] > 1.0
    assert any(w.startswith("poor fit") for w in report["warnings"])
    assert any("inconsistent with the measured" in w for w in report["warnings"])


@pytest.mark.slow
def test_auto_surface_reports_the_patches_where_the_global_model_does_not_fit(
        recording, tmp_path, capsys, inflated_global):
    """The same inflated global model under the default ``--surface auto``: the patch
    graph's estimate is reported instead (it fits), with a warning naming why, exit 0."""
    path, _ = recording
    out = tmp_path / "est"
    assert main(["estimate", str(path), "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["mode"].startswith("patches")
    assert report["fit"]["fits_contacts"] is True
    assert any(w.startswith("the global surface model was not used (the estimate does not fit")
               for w in report["warnings"])
    assert "the global surface model was not used" in capsys.readouterr().err


#: ``report.json`` of ``dexroll estimate`` with ground truth: its keys, in order (consumers
#: read it as JSON and ``dexroll evaluate`` turns it into Parquet columns).
REPORT_KEYS = [
    "recording", "mode", "duration_s", "samples", "keyframes", "contacts", "seconds",
    "cpu_seconds", "realtime_factor", "realtime_factor_cpu", "compliance_m_per_n",
    "force_bias_n", "model", "observability", "patches", "fit", "uncertainty", "events",
    "warnings", "ground_truth", "accuracy_mm", "chamfer_mm", "chamfer_explored_mm",
    "fscore_1mm", "fscore_explored_1mm", "coverage", "pose_rotation_rms_deg",
    "pose_translation_rms_mm", "rotation_drift_deg_per_rev", "rolled_true_deg"]


@pytest.mark.slow
def test_fit_figures_of_a_good_estimate(recording, tmp_path):
    path, _ = recording
    out = tmp_path / "est"
    assert main(["estimate", str(path), "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "report.json").read_text())
    fit = report["fit"]
    assert fit["fits_contacts"] is True
    for key in ("pose_rotation_1sigma_deg", "pose_translation_1sigma_mm", "surface_1sigma_mm",
                "surface_1sigma_max_mm"):
        assert report["uncertainty"][key] > 0
    assert fit["contact_residual_mm"] < fit["contact_noise_mm"]
    assert fit["width_residual_mm"] < fit["contact_noise_mm"]
    assert list(report) == REPORT_KEYS
    assert list(fit) == ["contact_residual_mm", "contact_noise_mm", "residual_over_noise",
                         "width_residual_mm", "fits_contacts"]
    assert list(report["observability"]) == ["rolled_deg", "normals_touched", "contact_samples"]


@pytest.mark.slow
def test_batch_on_a_long_recording_leaves_the_initial_sphere(tmp_path):
    """120 s of ``dataset synth``: gtsam's Levenberg-Marquardt with its default uniform
    damping returned the initial sphere (chamfer 2.1 mm, exit 0); 60 and 90 s were fine."""
    rec = tmp_path / "long.mcap"
    assert main(["dataset", "synth", "--axes", "0.03", "0.025", "0.02", "--duration", "120",
                 "--out", str(rec), "--quiet"]) == 0
    out = tmp_path / "est"
    assert main(["estimate", str(rec), "--out", str(out), "--batch", "--quiet"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["chamfer_mm"] < 0.2
    assert report["pose_rotation_rms_deg"] < 1.0
    assert report["fit"]["contact_residual_mm"] < 0.1
    assert not report["warnings"]


@pytest.mark.slow
def test_patch_surface(recording, tmp_path):
    path, _ = recording
    out = tmp_path / "est"
    assert main(["estimate", str(path), "--out", str(out), "--surface", "patches",
                 "--quiet"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["mode"] == "patches-isam2-lag"
    assert report["patches"] > 10
    assert report["fit"]["fits_contacts"] and report["pose_rotation_rms_deg"] < 1.0
    assert load_model(out / "model.json").convexity() > 0


@pytest.mark.slow
@pytest.mark.parametrize("change, reason", [
    ("none", None),
    ("inflated", "does not fit the contacts"),
])
def test_distrust_names_why_a_model_must_not_be_planned_with(recording, change, reason):
    """``distrust`` (what ``explore`` checks before planning) on the estimate of a clean run
    and on the same estimate with its model 20 % too large."""
    import dataclasses

    from dexroll.estimation.estimator import estimate
    from dexroll.estimation.run import distrust
    from dexroll.geometry.fitted_model import GaugeModel

    _, stream = recording
    est = estimate(stream)
    th = est.model.coefficients
    model = {"none": est.model,
             "inflated": GaugeModel(est.model.degree, th / 1.2**2)}[change]
    spoiled = dataclasses.replace(est, model=model)
    got = distrust(spoiled, stream)
    assert (got is None) if reason is None else (reason in got)


@pytest.mark.parametrize("flags", [["--lag", "5"], ["--lag", "-1"], ["--lag", "60", "--batch"],
                                   ["--lag", "60", "--surface", "patches"]])
def test_a_bad_lag_is_a_usage_error(tmp_path, capsys, flags):
    path = tmp_path / "run.mcap"  # refused before the recording is read
    assert main(["estimate", str(path), "--out", str(tmp_path / "o"), "--quiet", *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--lag" in err[0]
    assert not (tmp_path / "o").exists()
