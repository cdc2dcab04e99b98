"""No silent wrong answer, no traceback, no lost or clobbered file (beyond the bad-input table).

Execution checks its plan before moving and judges its own result; models are validated on
load; goals beyond 180 degrees are refused and the zero goal is the empty plan; recordings of
failed or interrupted runs are kept and say so; warnings are one line.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dexroll.app.cli import main
from dexroll.datasets import load_recording
from dexroll.datasets.sample import sample_path
from dexroll.errors import ConvergenceError, UsageError
from dexroll.geometry import Ellipsoid, Sphere, body_from_dict, load_model
from dexroll.geometry.fitted_model import GaugeModel, sphere_coefficients
from dexroll.geometry.models import save_model
from dexroll.hardware.execution import ExecutionResult, check_plan, judge_result
from dexroll.hardware.sim.config import SimConfig
from dexroll.planning import Goal
from dexroll.planning import plan as plan_body
from dexroll.planning.goals import PlanOptions, check_object
from dexroll.planning.plan import Plan, read_plan_csv
from dexroll.planning.sphere.planner import plan_sphere
from dexroll.planning.trajectories import fig2_like_plan

HAND = SimConfig().hand
SPHERE = Sphere(0.03)


@pytest.fixture(scope="module")
def good_plan():
    return fig2_like_plan(SPHERE, angle_deg=30.0, duration=6.0, rows=500)


def _check(plan, body=SPHERE):
    check_plan(plan, body, HAND.limits, HAND.finger_half_size, name="p")


# ---------------------------------------------------------------- item 1: execute's checks
def _q2_jump(p):
    """The reported defect: q2 jumps by the equivalent of 10 degrees at a row, stays offset."""
    q = p.q.copy()
    q[250:, 1] += np.radians(10.0) * q[250, 0]
    return dataclasses.replace(p, q=q)


def _scaled_q1(p):
    q = p.q.copy()
    q[100:, 0] *= 1.05
    return dataclasses.replace(p, q=q)


def _p_jump(p):
    pp = p.p.copy()
    pp[200:, 0] += 0.01
    return dataclasses.replace(p, p=pp)


def _not_unit(p):
    quat = p.quat_wxyz.copy()
    quat[10] *= 1.01
    return dataclasses.replace(p, quat_wxyz=quat)


@pytest.mark.parametrize("corrupt,msg", [
    (_q2_jump, "the joints or the poses jump"),
    (_scaled_q1, "wide at the predicted orientation"),
    (_p_jump, "predicted position jumps"),
    (_not_unit, "not a unit quaternion"),
    (lambda p: dataclasses.replace(p, t=p.t + 1.0), "t starts at 1"),
    (lambda p: fig2_like_plan(SPHERE, angle_deg=30.0, duration=6.0, rows=200),
     "deg of rotation between two rows"),
])
def test_execute_checks_the_plan_before_moving(good_plan, corrupt, msg):
    _check(good_plan)
    with pytest.raises(UsageError, match=msg):
        _check(corrupt(good_plan))


def test_the_reported_plan_is_refused_by_the_command(tmp_path, good_plan, capsys):
    path = tmp_path / "jump.csv"
    _q2_jump(good_plan).write_csv(path)
    assert main(["execute", "--plan", str(path), "--quiet", "--record",
                 str(tmp_path / "r.mcap")]) == 2
    assert "jump" in capsys.readouterr().err
    assert not (tmp_path / "r.mcap").exists()  # nothing moved, nothing recorded


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(-60, 60), min_size=3, max_size=3),
       st.lists(st.floats(-0.01, 0.01), min_size=2, max_size=2))
def test_the_exact_planners_plans_pass_the_checks(rot, xy):
    goal = Goal.from_rotvec_deg(rot, xy)
    assume(not goal.is_start(PlanOptions()))
    try:  # the exact planner only (milliseconds; its fallback can take a minute)
        plan = plan_sphere(SPHERE.radius, goal, PlanOptions())
    except ConvergenceError:
        assume(False)
    _check(plan)


@pytest.mark.parametrize("body,rot", [
    (Sphere(0.03), [0.0, 0.0, 30.0]),
    (Ellipsoid([0.03, 0.025, 0.02]), [0.0, 0.0, 30.0]),
    (Ellipsoid([0.03, 0.025, 0.02]), [20.0, -10.0, 45.0]),
])
def test_the_planners_plans_pass_the_checks(body, rot):
    _check(plan_body(body, Goal.from_rotvec_deg(rot)), body)


def _result(rot, pos, truth=True, status="ok"):
    figs = {"rotation_error_deg": rot, "position_error_mm": pos, "truth": truth,
            "status": status, "mode": "closed_loop"}
    z = np.zeros((0, 2))
    return ExecutionResult(figs, np.zeros(0), z, z, z, status)


@pytest.mark.parametrize("rot,pos,truth,status", [
    (0.5, 0.5, True, "ok"),
    (27.6, 13.7, True, "missed_goal"),   # the reported run: it said "ok"
    (1.5, 0.2, True, "missed_goal"),
    (0.2, 1.5, True, "missed_goal"),
    (None, 0.5, False, "ok"),            # no truth: judged on the tactile contact only
    (None, 3.0, False, "missed_goal"),
    (float("nan"), 0.1, True, "missed_goal"),
])
def test_judge_result(rot, pos, truth, status):
    res = judge_result(_result(rot, pos, truth), 1.0, 1.0)
    assert res.status == status and res.figures["status"] == status
    assert res.figures["rotation_judged"] is (rot is not None)
    if status == "missed_goal":
        assert res.message.startswith("missed the goal by")
        assert ("tactile estimate" if not truth else "ground truth") in res.message
    elif rot is None:  # met the position tolerance: it does not claim the rotation
        assert res.message == "the rotation was not judged (no ground truth on this backend)"


def test_a_stopped_run_is_not_rejudged():
    res = _result(50.0, 50.0, status="slip")
    assert judge_result(res) is res


@pytest.mark.slow
def test_execute_exits_1_on_a_missed_goal(tmp_path, good_plan, capsys):
    """A run outside the tolerance: exit 1, the figures in the report, the recording kept
    and marked; ``--force`` needed to record over an existing file."""
    plan, rep, run = tmp_path / "plan.csv", tmp_path / "rep.json", tmp_path / "run.mcap"
    good_plan.write_csv(plan)
    run.write_bytes(b"old")
    args = ["execute", "--plan", str(plan), "--quiet", "--report", str(rep), "--record",
            str(run), "--tolerance-deg", "0.001", "--tolerance-mm", "0.001"]
    assert main(args) == 2 and run.read_bytes() == b"old"
    capsys.readouterr()
    assert main([*args, "--force"]) == 1
    err = capsys.readouterr().err
    assert "missed the goal by" in err and len(err.strip().splitlines()) == 1
    report = json.loads(rep.read_text())
    assert report["status"] == "missed_goal" and report["tolerance_mm"] == 0.001
    meta = load_recording(run).metadata.run
    assert meta["status"] == "failed" and meta["reason"] == "missed_goal"
    assert meta["source"] == "dexroll execute (simulator)"  # the first record's keys kept
    assert main(args[:-4] + ["--force"]) == 0  # the defaults: 1 deg, 1 mm
    assert json.loads(rep.read_text())["status"] == "ok"
    assert load_recording(run).metadata.run["status"] == "ok"


# ---------------------------------------------------------------- item 3: model files
def _gauge(perturb: float, seed: int = 0) -> GaugeModel:
    th = sphere_coefficients(4, 0.03)
    rng = np.random.default_rng(seed)
    return GaugeModel(4, th + perturb * np.abs(th).max() * rng.normal(size=th.shape) * 0.1)


def test_non_convex_gauge_model_is_refused(tmp_path, capsys):
    """The reported model (its own convexity() < -0.3) planned and hung analyze and synth."""
    bad = _gauge(2.0)
    assert bad.convexity() == pytest.approx(-0.32, abs=0.01)
    path = tmp_path / "nonconvex.json"
    save_model(bad, path)
    for argv in (["analyze", "--samples", "1"], ["plan", "--rotate", "0", "0", "30"],
                 ["dataset", "synth", "--duration", "1", "--out", str(tmp_path / "s.mcap")]):
        assert main([*argv, "--object", f"model:{path}"]) == 2
        err = capsys.readouterr().err
        assert "not strictly convex" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s.mcap").exists()


def test_gauge_without_a_surface_is_refused(tmp_path):
    """G <= 0 in some direction (a ZeroDivisionError traceback before)."""
    d = GaugeModel(4, sphere_coefficients(4, 0.03)).to_dict()
    d["coefficients"] = [-c for c in d["coefficients"]]
    with pytest.raises(UsageError, match="no closed surface"):
        body_from_dict(d)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 2, 3, 5])
def test_a_fitted_model_the_estimator_would_write_loads(tmp_path, seed):
    """The estimator's convexification of a non-convex fit (convexity about 0.005) loads."""
    from dexroll.geometry.fitted_model import convexify

    raw = _gauge(2.0, seed)
    model = GaugeModel(4, convexify(raw.coefficients * 0.03**2, 4, 0.05) / 0.03**2)
    assert raw.convexity() < 0 < model.convexity() < 0.02
    path = tmp_path / "m.json"
    save_model(model, path)
    assert load_model(path).convexity() == pytest.approx(model.convexity())


# ---------------------------------------------------------------- items 4, 5: goals, objects
@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e7, 1e7), min_size=3, max_size=3))
def test_rotations_over_180_deg_are_refused(rot):
    angle = float(np.linalg.norm(rot))
    if angle > 180.0 + 1e-6:
        with pytest.raises(UsageError, match="at most 180 deg"):
            Goal.from_rotvec_deg(rot)
    elif angle < 180.0 - 1e-6:
        Goal.from_rotvec_deg(rot)


@pytest.mark.slow
def test_zero_goal_is_the_empty_plan(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    assert main(["plan", "--rotate", "0", "0", "0", "--out", str(out)]) == 0
    assert "the goal is the start" in capsys.readouterr().out
    lines = out.read_text().splitlines()
    assert len(lines) == 2  # the header and the start row
    plan = read_plan_csv(out)
    assert len(plan) == 1 and plan.t[0] == 0.0 and np.all(plan.q[0, 1:] == 0.0)
    assert plan.q[0, 0] == pytest.approx(0.06)
    _check(plan)
    assert main(["execute", "--plan", str(out), "--quiet"]) == 0  # nothing to do: holds


@pytest.mark.parametrize("body,ok", [(Sphere(0.03), True), (Sphere(0.075), True),
                                     (Sphere(0.08), False), (Sphere(30.0), False)])
def test_object_checked_against_the_hand(body, ok):
    if ok:
        check_object(body, PlanOptions())
    else:
        with pytest.raises(UsageError, match=r"object width \d+ mm exceeds the q1 range 0-150"):
            check_object(body, PlanOptions())


@pytest.mark.parametrize("body,rotate,opts,match", [
    # the width at the goal orientation, not only at the start: 40 mm standing, 160 lying
    (Ellipsoid([0.08, 0.02, 0.02]), (0, 90, 0), {}, "at the goal: object width 160 mm"),
    (Ellipsoid([0.07, 0.02, 0.02]), (0, 90, 0), {}, None),
    # tilted 45 deg, the upper contact is 72 mm beside the lower one: beyond a finger of
    # +-10 mm moved by at most 5 mm, within reach of the default hand
    (Ellipsoid([0.06, 0.02, 0.02]), (0, 45, 0),
     {"finger_half_size": (0.01, 0.01), "q2_limits": (-0.005, 0.005),
      "q3_limits": (-0.005, 0.005)}, "upper contact, \\(-71.6, 0.0\\) mm in B, is beyond"),
    (Ellipsoid([0.06, 0.02, 0.02]), (0, 45, 0), {}, None),
    # a start orientation whose upper contact is off a small finger already
    (Ellipsoid([0.06, 0.02, 0.02]), None,
     {"finger_half_size": (0.01, 0.01), "R_start": Goal.from_rotvec_deg((0, 45, 0)).R_goal},
     "upper contact at the start, \\(-71.6, 0.0\\) mm, is off the upper finger"),
])
def test_object_checked_at_the_goal_and_against_the_fingers(body, rotate, opts, match):
    options = PlanOptions(**opts)
    goals = [] if rotate is None else [Goal.from_rotvec_deg(rotate, (0, 0), options.R_start)]
    if match is None:
        check_object(body, options, goals)
    else:
        with pytest.raises(UsageError, match=match):
            check_object(body, options, goals)


def test_width_is_the_support_width():
    """The checked width against a formula sharing no code: 2 sqrt(n^T A^2 n) for an
    ellipsoid with semi-axes A, n the direction of B's z in O."""
    axes = np.array([0.074, 0.03, 0.02])
    R = Goal.from_rotvec_deg((20, 70, 0)).R_goal
    n = R[2]
    width = 2 * np.sqrt(np.sum((axes * n) ** 2))
    q1_hi = width * 1.001
    check_object(Ellipsoid(axes), PlanOptions(R_start=R, q1_limits=(0.0, q1_hi)))
    with pytest.raises(UsageError, match="exceeds the q1 range"):
        check_object(Ellipsoid(axes), PlanOptions(R_start=R, q1_limits=(0.0, width * 0.999)))


def test_suite_object_too_big_for_the_hand_is_rejected_before_any_case(tmp_path, capsys):
    suite = tmp_path / "s.toml"
    suite.write_text('task = "reorient"\nobjects = [{object = "sphere", radius = 0.03}, '
                     '{object = "sphere", radius = 0.2, name = "big"}]\n'
                     '[goals]\nrotate = [[0, 0, 10]]\n')
    assert main(["evaluate", str(suite), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "objects[1]: big: object width 400 mm exceeds the q1 range 0-150 mm" in err
    assert not (tmp_path / "out").exists()


def test_execute_checks_the_object_against_the_hand_first(tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    Plan.at_start(Sphere(0.03)).write_csv(plan)
    assert main(["execute", "--plan", str(plan), "--object", "ellipsoid", "--axes", "0.08",
                 "0.03", "0.08", "--quiet"]) == 2
    assert "object width 160 mm exceeds the q1 range 0-150 mm" in capsys.readouterr().err


# ---------------------------------------------------------------- item 8: failed runs
@pytest.mark.slow
def test_failed_run_recording_is_kept_and_marked(tmp_path, capsys):
    """A slip stops the run: exit 1, the recording finalized and marked with the failure."""
    body = Ellipsoid([0.035, 0.03, 0.025])
    plan = tmp_path / "plan.csv"
    fig2_like_plan(body, angle_deg=30.0, duration=6.0, rows=500).write_csv(plan)
    cfg = tmp_path / "lowmu.toml"
    cfg.write_text("[contact]\nfriction = 0.1\n")
    run = tmp_path / "run.mcap"
    assert main(["execute", "--plan", str(plan), "--object", "ellipsoid", "--axes", "0.035",
                 "0.03", "0.025", "--sim-config", str(cfg), "--quiet", "--record",
                 str(run)]) == 1
    assert "slip" in capsys.readouterr().err
    rec = load_recording(run)  # strict: a finalized, valid file
    assert rec.metadata.run["status"] == "failed" and rec.metadata.run["reason"] == "slip"
    assert len(rec.wrench) > 0


def _default_sigint():
    # a shell without job control starts background commands with SIGINT ignored, and Python
    # keeps an ignored SIGINT ignored: the child must get the default to be interruptible
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
def test_sigint_marks_the_recording_interrupted(tmp_path):
    plan = tmp_path / "plan.csv"
    fig2_like_plan(SPHERE, angle_deg=30.0, duration=20.0, rows=800).write_csv(plan)
    run = tmp_path / "run.mcap"
    partial = tmp_path / ".run.partial.mcap"  # recorded under this name until finalized
    proc = subprocess.Popen(
        [sys.executable, "-m", "dexroll", "execute", "--plan", str(plan), "--record", str(run),
         "--realtime", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        preexec_fn=_default_sigint)
    try:
        deadline = time.monotonic() + 60
        while ((not partial.exists() or partial.stat().st_size < 5000)
               and time.monotonic() < deadline):
            time.sleep(0.05)
        assert not run.exists()  # a process killed now would leave no torn file at --record
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    rec = load_recording(run)
    assert rec.metadata.run["status"] == "interrupted"
    assert not partial.exists()


def test_forced_recording_is_not_lost_when_the_run_cannot_start(tmp_path, good_plan, capsys):
    """--force over an existing recording, and the simulator refuses the object (a truth 3x
    the planning model): exit 2, the old recording intact (it was opened for writing and
    truncated before), no temporary file."""
    plan, run, cfg = tmp_path / "plan.csv", tmp_path / "run.mcap", tmp_path / "big.toml"
    good_plan.write_csv(plan)
    run.write_bytes(sample_path().read_bytes())
    cfg.write_text("object_scale = 3.0\n")
    before = run.read_bytes()
    assert main(["execute", "--plan", str(plan), "--record", str(run), "--force",
                 "--sim-config", str(cfg), "--quiet"]) == 2
    assert "q1 range" in capsys.readouterr().err
    assert run.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.toml", "plan.csv", "run.mcap"]


def test_interrupted_synth_is_kept_and_marked(tmp_path, monkeypatch, capsys):
    """Ctrl-C during dataset synth: exit 130, the recording finalized at --out and its
    metadata says interrupted; no temporary file."""
    from dexroll.hardware.sim.simulator import Simulator

    step, count = Simulator.step, [0]

    def interrupted_step(self, dt):
        count[0] += 1
        if count[0] > 200:
            raise KeyboardInterrupt
        return step(self, dt)

    monkeypatch.setattr(Simulator, "step", interrupted_step)
    out = tmp_path / "s.mcap"
    assert main(["dataset", "synth", "--duration", "5", "--quiet", "--out", str(out)]) == 130
    assert "kept the incomplete recording" in capsys.readouterr().err
    rec = load_recording(out)
    assert rec.metadata.run["status"] == "interrupted" and len(rec.wrench) > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.mcap"]


def test_failed_estimate_leaves_no_output_directory(tmp_path, monkeypatch, capsys):
    """A failure after some files were written (a full disk): nothing at --out."""
    from dexroll.app.commands import estimate as estimate_cmd

    def full_disk(recording, out_dir, **kwargs):
        (Path(out_dir) / "model.json").write_text("{}")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(estimate_cmd, "run_estimate", full_disk)
    out = tmp_path / "a" / "est"
    assert main(["estimate", str(sample_path()), "--out", str(out), "--quiet"]) == 1
    assert "No space left" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_estimate_that_does_not_fit_keeps_its_report(tmp_path, monkeypatch, capsys):
    """The fit check fails after every file is written: exit 1, the files in --out (the
    report says why), the message naming --out, not the temporary directory."""
    from dexroll.app.commands import estimate as estimate_cmd

    def misfit(recording, out_dir, **kwargs):
        (Path(out_dir) / "report.json").write_text("{}")
        raise ConvergenceError("the estimate does not fit the contacts (RMS 3 mm > 1 mm): "
                               f"see {Path(out_dir) / 'report.json'}", 3.0)

    monkeypatch.setattr(estimate_cmd, "run_estimate", misfit)
    out = tmp_path / "est"
    assert main(["estimate", str(sample_path()), "--out", str(out), "--quiet"]) == 1
    assert f"see {out / 'report.json'}" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est"]
    assert (out / "report.json").exists()


def test_interrupted_batch_leaves_no_output_directory(tmp_path, monkeypatch, capsys):
    from dexroll.app.commands import plan as plan_cmd

    calls = [0]

    def interrupt_second(plan, path, goal):
        calls[0] += 1
        if calls[0] == 2:
            raise KeyboardInterrupt
        Path(path).write_bytes(b"png")

    monkeypatch.setattr(plan_cmd, "plot_plan", interrupt_second)
    goals = tmp_path / "goals.csv"
    goals.write_text("rx,ry,rz,x,y\n0,0,10,0,0\n0,0,20,0,0\n")
    assert main(["plan", "--goals", str(goals), "--out", str(tmp_path / "out"), "--plot",
                 str(tmp_path / "figs"), "--quiet"]) == 130
    assert sorted(p.name for p in tmp_path.iterdir()) == ["goals.csv"]


# ---------------------------------------------------------------- items 11, 12, 13
def test_synth_with_no_flags_writes_a_valid_file(tmp_path, capsys):
    out = tmp_path / "s.mcap"
    assert main(["dataset", "synth", "--duration", "1", "--quiet", "--out", str(out)]) == 0
    assert main(["dataset", "validate", str(out), "--quiet"]) == 0
    assert load_recording(out).metadata.object == {"shape": "ellipsoid",
                                                   "axes": [0.03, 0.025, 0.02]}
    assert not list(tmp_path.glob(".*partial*"))


@pytest.mark.parametrize("rate", ["50", "300", "2000"])
def test_synth_rate_errors_name_the_flag(tmp_path, capsys, rate):
    assert main(["dataset", "synth", "--rate", rate, "--out", str(tmp_path / "s.mcap")]) == 2
    err = capsys.readouterr().err
    assert f"--rate {rate}" in err and "sim config" not in err


HEADER = "t,q1,q2,q3,x_lower,y_lower,px,py,pz,qw,qx,qy,qz"
ROW0 = "0,0.06,0,0,0,0,0,0,0.03,1,0,0,0"


@pytest.mark.parametrize("text,msg", [
    (f"{HEADER}\n{ROW0}\n1,-0.06,0,0,0,0,0,0,0.03,1,0,0,0\n", "q1 = -0.06"),
    (f"{HEADER}\n{ROW0}\n1,0.06,0,0,0,0,0,0,0.03,0.9,0,0,0\n", "norm 0.9"),
])
def test_plan_file_rows_are_checked(tmp_path, text, msg):
    p = tmp_path / "p.csv"
    p.write_text(text)
    with pytest.raises(UsageError, match=msg):
        read_plan_csv(p)


def test_plan_file_with_a_bom_is_accepted(tmp_path, good_plan):
    p = tmp_path / "p.csv"
    good_plan.write_csv(p)
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    back = read_plan_csv(p)
    np.testing.assert_array_equal(back.q, good_plan.q)


def test_empty_plan_round_trips(tmp_path):
    plan = Plan.at_start(SPHERE)
    plan.write_csv(tmp_path / "p.csv")
    assert read_plan_csv(tmp_path / "p.csv").q.tolist() == plan.q.tolist()


def test_warnings_are_one_line(monkeypatch, capsys):
    from dexroll.app.commands import analyze

    def warn(args):
        warnings.warn("the estimate\n  is poor", UserWarning, stacklevel=1)
        return 0

    monkeypatch.setattr(analyze, "run", warn)
    assert main(["analyze"]) == 0
    assert capsys.readouterr().err == "dexroll analyze: warning: the estimate is poor\n"


# ---------------------------------------------------------------- item 14: report figures
def test_negative_compliance_is_not_reported():
    from dexroll.estimation.run import reported_compliance

    notes: list = []
    assert reported_compliance(-2e-5, notes) == 0.0 and "negative" in notes[0]
    assert reported_compliance(1e-4, notes) == 1e-4 and len(notes) == 1


@pytest.mark.slow
def test_interrupted_explore_keeps_its_estimate(tmp_path, monkeypatch, capsys):
    """Ctrl-C while executing: the estimate stays on disk, the report and the recording say
    the run was interrupted (exit 130, one line)."""
    import dexroll.explore.loop as loop

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(loop, "_execute", interrupt)
    out, run = tmp_path / "out", tmp_path / "run.mcap"
    rc = main(["explore", "--object", "ellipsoid", "--axes", "0.03", "0.025", "0.02",
               "--rotate", "0", "0", "30", "--explore-seconds", "4", "--estimate-every", "0",
               "--out", str(out), "--record", str(run), "--quiet"])
    assert rc == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "dexroll explore: interrupted"
    assert load_model(out / "model.json").convexity() > 0
    assert (out / "poses.csv").exists() and (out / "plan.csv").exists()
    assert json.loads((out / "report.json").read_text())["status"] == "interrupted"
    assert load_recording(run).metadata.run["status"] == "interrupted"


def test_failed_figure_leaves_no_plan_file(tmp_path, monkeypatch, capsys):
    from dexroll.app.commands import plan as plan_cmd

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(plan_cmd, "plot_plan", broken)
    out, fig = tmp_path / "plan.csv", tmp_path / "fig.png"
    assert main(["plan", "--rotate", "0", "0", "30", "--out", str(out), "--plot",
                 str(fig)]) == 1  # a runtime failure
    err = capsys.readouterr().err
    assert "No space left" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_zero_goals_in_a_batch_are_empty_plans(tmp_path, capsys):
    goals = tmp_path / "goals.csv"
    goals.write_text("rx,ry,rz,x,y\n0,0,0,0,0\n0,0,20,0,0\n")
    out = tmp_path / "out"
    assert main(["plan", "--goals", str(goals), "--out", str(out), "--quiet"]) == 0
    assert len(read_plan_csv(out / "plan_0000.csv")) == 1
    assert len(read_plan_csv(out / "plan_0001.csv")) > 10


@pytest.mark.slow
def test_too_small_fingers_say_why(capsys):
    """A plan that reaches the goal only off the fingers: exit 1 with the reason (it read
    "best residual 0")."""
    assert main(["plan", "--rotate", "0", "0", "30", "--finger-half-size", "0.001", "0.001",
                 "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "leave the workspace (fingers +-1 x +-1 mm" in err
    assert len(err.strip().splitlines()) == 1


def test_failed_replay_plot_leaves_neither_output(tmp_path, monkeypatch, capsys):
    """The rerun log is written, then a figure fails: neither the log nor the plot directory."""
    from dexroll.app.commands import replay as replay_cmd

    def broken(rec, out_dir, contacts=None):
        (Path(out_dir) / "joints.png").write_bytes(b"png")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(replay_cmd, "log_rerun", lambda rec, out, c: Path(out).write_bytes(b"r"))
    monkeypatch.setattr(replay_cmd, "plot_summary", broken)
    assert main(["replay", str(sample_path()), "--rerun", str(tmp_path / "r.rrd"), "--plot",
                 str(tmp_path / "figs")]) == 1
    assert "No space left" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_batch_figures_into_the_output_directory(tmp_path, capsys):
    goals = tmp_path / "goals.csv"
    goals.write_text("rx,ry,rz,x,y\n0,0,10,0,0\n")
    out = tmp_path / "out"
    assert main(["plan", "--goals", str(goals), "--out", str(out), "--plot", str(out),
                 "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["plan_0000.csv", "plan_0000.png",
                                                     "summary.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["goals.csv", "out"]


def test_batch_into_the_current_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "goals.csv").write_text("rx,ry,rz,x,y\n0,0,10,0,0\n")
    assert main(["plan", "--goals", "goals.csv", "--out", ".", "--quiet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["goals.csv", "plan_0000.csv",
                                                          "summary.csv"]
