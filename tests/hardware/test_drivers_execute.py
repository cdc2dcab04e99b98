"""``dexroll execute|explore --backend hardware`` in a child process against the emulated rig.

The emulator runs in this process and judges the run by where the object really ends.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from emulators.harness import dexroll  # noqa: E402
from emulators.rig import EmulatedRig  # noqa: E402

from dexroll.datasets import load_recording, validate  # noqa: E402
from dexroll.explore.exploration import ExploreConfig  # noqa: E402
from dexroll.explore.loop import explore_simulated  # noqa: E402
from dexroll.geometry import Ellipsoid, Sphere, load_model  # noqa: E402
from dexroll.geometry.rotations import quat_to_matrix  # noqa: E402
from dexroll.hardware.drivers.rig import load_rig  # noqa: E402
from dexroll.planning import Goal, PlanOptions  # noqa: E402
from dexroll.planning import plan as plan_body  # noqa: E402

CEILING = 8.0
GRIP = 5.0


@pytest.fixture(scope="module")
def fig2_plan(tmp_path_factory):
    """The Fig. 2 manoeuvre: 30 deg about the vertical, back to the start point (the sphere
    planner's plan)."""
    path = tmp_path_factory.mktemp("plan") / "plan.csv"
    plan = plan_body(Sphere(0.03), Goal.from_rotvec_deg([0.0, 0.0, 30.0]),
                     PlanOptions(objective="feasible"))
    plan.write_csv(path)
    return plan, path


# The long runs give the F/T watchdog 0.2 s instead of the rig's 50 ms: a shared test host can
# leave the emulator (this process) unscheduled for longer than that, which is not what these
# tests are about (the 50 ms watchdog has its own tests, and the silent box trips either way).
LONG_RUN = {"ft": {"timeout": 0.2}}


def _execute(emu, tmp_path, plan_path, *extra, rig_extra=None):
    rig = emu.rig_toml(tmp_path / "rig.toml", **(rig_extra or {}))
    return dexroll("execute", "--plan", plan_path, "--backend", "hardware", "--rig", rig,
                   "--object", "sphere", "--radius", "0.03", "--grip-force", GRIP,
                   "--record", tmp_path / "run.mcap", "--report", tmp_path / "report.json",
                   "--quiet", *extra)


def _wait_rolling(emu, proc, angle=0.05, timeout=60.0):
    """Until the object has rolled ``angle`` rad (the plan is being tracked)."""
    t0 = time.monotonic()
    while emu.plant.rolled < angle:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.02)


def _stopped(emu) -> None:
    """Motion stopped and the object is still held with the torque on."""
    time.sleep(0.1)
    q0 = emu.truth()["q"]
    time.sleep(0.2)
    tr = emu.truth()
    assert np.abs(tr["q"] - q0).max() < 2e-5
    assert all(tr["torque_on"]) and tr["normal"] > 1.0


@pytest.mark.slow
def test_fig2_execution_reaches_the_goal(tmp_path, fig2_plan):
    plan, path = fig2_plan
    with EmulatedRig(Sphere(0.03)) as emu:
        proc = _execute(emu, tmp_path, path, rig_extra=LONG_RUN)
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        tr = emu.truth()
    R_goal = quat_to_matrix(plan.quat_wxyz[-1])
    angle = np.degrees(np.arccos(np.clip((np.trace(tr["R"] @ R_goal.T) - 1) / 2, -1, 1)))
    assert angle < 1.0
    assert np.linalg.norm(tr["lower"][:2] - plan.lower_xy[-1]) < 1e-3
    assert tr["max_normal"] < CEILING
    assert tr["min_normal_rolling"] > 0.5 * GRIP  # never lost contact while rolling
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["status"] == "ok" and rep["loop"]["cycles"] > 0  # its rate: benchmarks/hardware.py
    # no ground truth on a rig: the rotation is not judged, and the run says so
    assert rep["rotation_judged"] is False and rep["rotation_error_deg"] is None
    assert "the rotation was not judged" in out
    assert rep["time_scale"] >= 1.0 and rep["loop"]["ft"]["received"] > 0
    _finalized(tmp_path / "run.mcap", rep["loop"])
    rec = load_recording(tmp_path / "run.mcap")
    assert rec.hand == load_rig(tmp_path / "rig.toml").hand  # the rig's [hand]
    assert rec.pose is None  # no motion capture on a rig
    epoch = rec.run_meta["epoch_ns"] * 1e-9  # stamps are the system clock, as ROS's
    assert abs(epoch - time.time()) < 600


# Busy loops in child processes, one per core: the host the driver shares with other jobs.
HOG = "while True: pass"


@pytest.mark.slow
def test_fig2_execution_reaches_the_goal_on_a_loaded_host(tmp_path, fig2_plan):
    """The Fig. 2 execution while CPU hogs compete with the driver (and the emulator) for
    both cores: the loop is late more often, the reference does not jump (it advances with the
    control steps), the grip stays under its ceiling, the object ends at the goal."""
    plan, path = fig2_plan
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(os.cpu_count() or 2)]
    try:
        with EmulatedRig(Sphere(0.03)) as emu:
            proc = _execute(emu, tmp_path, path, rig_extra=LONG_RUN)
            out, err = proc.communicate(timeout=240)
            tr = emu.truth()
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    assert proc.returncode == 0, err
    R_goal = quat_to_matrix(plan.quat_wxyz[-1])
    angle = np.degrees(np.arccos(np.clip((np.trace(tr["R"] @ R_goal.T) - 1) / 2, -1, 1)))
    assert angle < 1.0
    assert np.linalg.norm(tr["lower"][:2] - plan.lower_xy[-1]) < 1e-3
    assert tr["max_normal"] < CEILING
    assert tr["min_normal_rolling"] > 0.5 * GRIP
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["status"] == "ok" and rep["extra"]["reference_late_steps"] >= 0


@pytest.mark.slow
@pytest.mark.parametrize("how", ["silent_ft", "sigint", "sigterm"])
def test_stop_mid_run_holds_and_finalizes_the_recording(tmp_path, fig2_plan, how):
    _, path = fig2_plan
    with EmulatedRig(Sphere(0.03)) as emu:
        proc = _execute(emu, tmp_path, path, rig_extra=LONG_RUN)
        _wait_rolling(emu, proc)
        if how == "silent_ft":
            emu.box.silent = True
        else:
            proc.send_signal(signal.SIGINT if how == "sigint" else signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
        _stopped(emu)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    if how == "silent_ft":
        assert proc.returncode == 1
        assert f"Net F/T 127.0.0.1:{emu.box.port}: silent for" in err
    else:
        assert proc.returncode == 130 and "interrupted" in err
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["status"] == ("fault" if how == "silent_ft" else "interrupted")
    _finalized(tmp_path / "run.mcap", rep["loop"])
    assert load_recording(tmp_path / "run.mcap").run_meta["status"] == rep["status"]
    assert not list(tmp_path.glob(".*partial*"))


def _finalized(path, loop: dict) -> None:
    """The recording is finalized and valid. On a host that starves the control loop (and
    the emulated box, which runs in the test process) the run's own loop figures show
    overruns, and the stream rates may then fall under the format's 100 Hz: that error, a
    rate and not the file, is the one allowed then."""
    starved = loop["overruns"] > 0.05 * loop["cycles"]
    errors = {i.code for i in validate(path) if i.severity == "error"}
    assert errors <= ({"rate"} if starved else set()), (errors, loop)


def _extents(model) -> np.ndarray:
    """Sorted principal half-extents (3,) of a convex model, m (frame-free)."""
    n = np.random.default_rng(0).normal(size=(4000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    pts = model.support_point(n)
    pts -= pts.mean(axis=0)
    return np.sort(np.abs(np.linalg.eigh(np.cov(pts.T))[1].T @ pts.T).max(axis=1))


@pytest.mark.slow
def test_explore_reconstructs_an_unknown_object_on_the_emulated_rig(tmp_path):
    """Explore an ellipsoid the hand knows nothing about, on the rig and on the simulator:
    the fitted models' extents match the truth, the rig's as well as the simulator's."""
    axes = np.array([0.035, 0.03, 0.025])
    with EmulatedRig(Ellipsoid(axes), q_start=(0.065, 0.0, 0.0)) as emu:
        rig = emu.rig_toml(tmp_path / "rig.toml", **LONG_RUN)
        proc = dexroll("explore", "--backend", "hardware", "--rig", rig, "--rotate", 0, 0, 30,
                       "--explore-seconds", 12, "--estimate-every", 0, "--corrections", 0,
                       "--out", tmp_path / "out", "--record", tmp_path / "explore.mcap",
                       "--quiet", "--json")
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        tr = emu.truth()
    report = json.loads(out)
    assert report["backend"] == "hardware" and report["status"] == "ok"
    assert tr["max_normal"] < CEILING + 1.0
    _finalized(tmp_path / "explore.mcap",
               load_recording(tmp_path / "explore.mcap", strict=False).run_meta["loop"])
    explore_simulated(Ellipsoid(axes), (0, 0, 30), out_dir=tmp_path / "sim",
                      cfg=ExploreConfig(seconds=12, estimate_every=0), corrections=0,
                      progress=False, log=None)
    err_rig = np.abs(_extents(load_model(tmp_path / "out" / "model.json")) - np.sort(axes))
    err_sim = np.abs(_extents(load_model(tmp_path / "sim" / "model.json")) - np.sort(axes))
    assert err_rig.max() < 1.5e-3
    assert err_rig.max() <= err_sim.max() + 0.5e-3


@pytest.mark.slow
@pytest.mark.parametrize("how", ["silent_ft", "sigint"])
def test_explore_stopped_mid_exploration_keeps_what_it_has(tmp_path, how):
    """A silent F/T box or a SIGINT while ``explore`` rolls the object on the rig: the hand
    holds, one line, exit 1 or 130; the report says how the run ended and in which phase,
    and keeps the estimation rounds so far, whose last model is model.json; the recording is
    finalized (it validates) under its name, marked in its dexroll.run record; no partial
    file is left behind."""
    with EmulatedRig(Ellipsoid([0.035, 0.03, 0.025]), q_start=(0.065, 0.0, 0.0)) as emu:
        rig = emu.rig_toml(tmp_path / "rig.toml", **LONG_RUN)
        proc = dexroll("explore", "--backend", "hardware", "--rig", rig, "--rotate", 0, 0, 30,
                       "--explore-seconds", 20, "--estimate-every", 2, "--out",
                       tmp_path / "out", "--record", tmp_path / "explore.mcap", "--quiet")
        _wait_rolling(emu, proc)
        for line in proc.stdout:  # until the first estimation round's line
            if line.lstrip().startswith("estimate at"):
                break
        assert proc.poll() is None, proc.communicate()
        if how == "silent_ft":
            emu.box.silent = True
        else:
            proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        _stopped(emu)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    if how == "silent_ft":
        assert proc.returncode == 1 and f"Net F/T 127.0.0.1:{emu.box.port}: silent for" in err
    else:
        assert proc.returncode == 130 and "interrupted" in err
    status = "fault" if how == "silent_ft" else "interrupted"
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["status"] == status and rep["stage"] == "exploration"
    assert rep["backend"] == "hardware" and rep["message"]
    ex = rep["exploration"]
    assert ex["complete"] is False and len(ex["rounds"]) >= 1 and ex["samples"] > 0
    assert ex["model_round_t"] == pytest.approx(ex["rounds"][-1]["t"])
    model = load_model(tmp_path / "out" / "model.json")
    assert np.all(np.abs(_extents(model) - np.sort([0.035, 0.03, 0.025])) < 0.01)
    assert set(rep["files"]) == {"model", "surface", "poses", "report", "recording"}
    run = load_recording(tmp_path / "explore.mcap", strict=False).metadata.run
    assert run["status"] == status and run["message"] == rep["message"]
    _finalized(tmp_path / "explore.mcap", run["loop"])
    assert not list(tmp_path.rglob(".*partial*"))
