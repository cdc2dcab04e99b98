"""Executing plans in the simulator: accuracy, model error, slip, the command, the recording."""

import json

import numpy as np
import pytest

from dexroll.app.cli import main
from dexroll.hardware.control import contact_to_joint_jacobians
from dexroll.hardware.execution import ExecutionError, run_plan
from dexroll.hardware.sim.config import SimConfig
from dexroll.hardware.sim.simulator import Simulator

MODEL_ERROR = {
    "object_scale": 1.05,
    "wrench_sensor.force_bias": [0.05, -0.03, 0.0],
    "wrench_sensor.torque_bias": [5e-4, -3e-4, 0.0],
}


def test_sphere_jacobian_is_two(sphere, sphere_plan):
    J = contact_to_joint_jacobians(sphere, sphere_plan.R[::50], sphere_plan.p[::50])
    np.testing.assert_allclose(J, np.broadcast_to(2 * np.eye(2), J.shape), atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("which", ["sphere", "ellipsoid"])
def test_closed_loop_meets_targets(request, which):
    body = request.getfixturevalue(which)
    plan = request.getfixturevalue(f"{which}_plan")
    assert np.degrees(2 * np.arccos(min(1.0, abs(plan.quat_wxyz[-1, 0])))) > 20.0
    res = run_plan(Simulator(body, SimConfig(seed=1)), plan, body)
    f = res.figures
    assert res.status == "ok"
    assert f["position_error_mm"] < 0.5
    assert f["rotation_error_deg"] < 1.0
    assert f["tracking_rms_mm"] < 0.2


@pytest.mark.slow
def test_closed_loop_beats_open_loop_under_model_error(sphere, sphere_plan):
    cfg = SimConfig(seed=2).replace(**MODEL_ERROR)
    closed = run_plan(Simulator(sphere, cfg), sphere_plan, sphere).figures
    opened = run_plan(Simulator(sphere, cfg), sphere_plan, sphere, open_loop=True).figures
    assert closed["rotation_error_deg"] < 1.0
    assert opened["rotation_error_deg"] > 2 * closed["rotation_error_deg"]
    assert closed["position_error_mm"] < 0.5


@pytest.mark.slow
def test_low_friction_slip_stops_safely(ellipsoid, ellipsoid_plan):
    sim = Simulator(ellipsoid, SimConfig().replace(**{"contact.friction": 0.1}))
    stopped = "slip detected at t=.* run stopped, hand holding"
    with pytest.raises(ExecutionError, match=stopped) as ei:
        run_plan(sim, ellipsoid_plan, ellipsoid)
    res = ei.value.result
    assert res.status == "slip" and res.figures["status"] == "slip"
    assert res.t[-1] < ellipsoid_plan.t[-1]  # stopped early
    # the safe reaction: the hand holds still and keeps the grip; the object stays put
    q_before, p_before = sim.q.copy(), sim.p.copy()
    sim.step(0.2)
    assert np.max(np.abs(sim.q[1:] - q_before[1:])) < 2e-5
    assert np.max(np.abs(sim.p - p_before)) < 2e-5
    assert sim.read().force[2] > 4.5  # the grip is kept


@pytest.mark.slow
def test_simulated_slip_is_coulomb(ellipsoid, ellipsoid_plan):
    """Without the watch, a low-friction contact really slips and stays on the cone."""
    from dexroll.hardware.control import ControlConfig

    sim = Simulator(ellipsoid, SimConfig(noise=False).replace(**{"contact.friction": 0.1}))
    res = run_plan(sim, ellipsoid_plan, ellipsoid,
                   ControlConfig(slip_margin=100.0, settle_time=0.05), open_loop=True)
    assert res.status == "ok" and sim.slip_count >= 1
    assert res.extra["max_cone_ratio"] < 0.1 * 1.05


@pytest.mark.slow
def test_execute_command_records_and_reports(tmp_path, sphere_plan):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    plan = tmp_path / "plan.csv"
    sphere_plan.write_csv(plan)
    run, rep, fig = tmp_path / "run.mcap", tmp_path / "report.json", tmp_path / "fig3.png"
    rc = main(["execute", "--plan", str(plan), "--backend", "sim", "--object", "sphere",
               "--radius", "0.03", "--record", str(run), "--report", str(rep), "--plot",
               str(fig), "--quiet"])
    assert rc == 0
    report = json.loads(rep.read_text())
    for key in ("position_error_mm", "rotation_error_deg", "tracking_rms_mm", "path_length_m"):
        assert np.isfinite(report[key])
    assert report["position_error_mm"] < 0.5 and report["rotation_error_deg"] < 1.0
    assert fig.stat().st_size > 10_000

    topics, counts, frames = {}, {}, set()
    with open(run, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        # dataset-format.md: metadata maps whose string values are JSON
        meta = {m.name: {k: json.loads(v) for k, v in m.metadata.items()}
                for m in reader.iter_metadata()}
        for schema, channel, message, ros in reader.iter_decoded_messages():
            topics[channel.topic] = schema.name
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert message.log_time == message.publish_time
            stamp = ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec
            assert stamp == message.log_time
            if channel.topic == "/tactile/wrench":
                frames.add(ros.header.frame_id)
            if channel.topic == "/hand/joint_states":
                assert list(ros.name) == ["q1", "q2", "q3"]
    assert topics == {
        "/hand/joint_states": "sensor_msgs/msg/JointState",
        "/hand/joint_commands": "sensor_msgs/msg/JointState",
        "/tactile/wrench": "geometry_msgs/msg/WrenchStamped",
        "/object/pose": "geometry_msgs/msg/PoseStamped",
        "/tactile/contacts": "geometry_msgs/msg/PoseArray",
    }
    assert frames == {"tactile_sensor"}
    duration = sphere_plan.t[-1] + 0.6
    assert counts["/tactile/wrench"] >= 100 * duration
    assert counts["/hand/joint_states"] >= 100 * duration
    assert meta["dexroll.hand"]["sensor_offset"] == pytest.approx(0.01)
    assert meta["dexroll.object"] == {"shape": "sphere", "radius": 0.03}


@pytest.mark.slow
def test_execute_command_slip_exit_code(tmp_path, ellipsoid_plan, capsys):
    plan = tmp_path / "plan.csv"
    ellipsoid_plan.write_csv(plan)
    cfg = tmp_path / "lowmu.toml"
    cfg.write_text("[contact]\nfriction = 0.1\n")
    rc = main(["execute", "--plan", str(plan), "--object", "ellipsoid", "--axes", "0.035",
               "0.03", "0.025", "--sim-config", str(cfg), "--quiet"])
    assert rc == 1
    err = capsys.readouterr().err
    assert "slip detected" in err and "Traceback" not in err


@pytest.mark.parametrize("args,msg", [
    (["--object", "ellipsoid", "--axes", "0.035", "0.03", "0.025"], "wrong --object"),
    (["--sim-config", "/nonexistent.toml"], "not found"),
])
def test_execute_bad_input_exit_2(tmp_path, sphere_plan, capsys, args, msg):
    plan = tmp_path / "plan.csv"
    sphere_plan.write_csv(plan)
    assert main(["execute", "--plan", str(plan), "--quiet", *args]) == 2
    assert msg in capsys.readouterr().err


@pytest.mark.slow
def test_killed_execute_leaves_a_readable_recording(tmp_path, sphere):
    """SIGKILL during `dexroll execute --record`: the final name is never written, and all but
    the last chunk of the partial file stays readable."""
    import os
    import signal
    import subprocess
    import sys
    import time
    import warnings

    from dexroll.datasets import load_recording
    from dexroll.planning.trajectories import loop_trajectory, plan_from_joints

    t, q2, q3 = loop_trajectory(0.01, 20.0, 200)
    plan = tmp_path / "plan.csv"
    plan_from_joints(sphere, t, q2, q3).write_csv(plan)
    run = tmp_path / "run.mcap"
    partial = tmp_path / ".run.partial.mcap"  # where a recording grows until it is finalized
    proc = subprocess.Popen(
        [sys.executable, "-m", "dexroll", "execute", "--plan", str(plan), "--record", str(run),
         "--realtime", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while ((not partial.exists() or partial.stat().st_size < 2000)
               and time.monotonic() < deadline):
            time.sleep(0.05)
        t_first = time.monotonic()
        time.sleep(1.5)
        wall = time.monotonic() - t_first
        assert proc.poll() is None  # killed mid-run (the plan is 20 s of real time)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert not run.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_recording(partial, strict=False)
    tw = rec.wrench.t
    assert len(tw) > 100 and np.all(np.diff(tw) > 0)
    assert len(rec.joint_states.t) > 50
    # lost at most the unflushed chunk (0.1 s of data) plus scheduling slack
    assert tw[-1] > wall - 0.6


@pytest.mark.slow
@pytest.mark.parametrize("mu,slips", [(0.08, False), (0.02, True)])
def test_tilted_hand_adaptive_grip_or_slip(sphere, sphere_plan, mu, slips):
    """Weight along -y: half of it on each contact. At the nominal 5 N it needs mu = 0.098:
    the adaptive grip keeps >= 12 N for mu = 0.08; mu = 0.02 would need 25 N > 15 N: stop."""
    cfg = SimConfig(object_mass=0.1, gravity=[0.0, -9.81, 0.0], grip_force=10.0).replace(
        **{"contact.friction": mu})  # the hand closed on the object with 10 N
    sim = Simulator(sphere, cfg)
    if slips:
        with pytest.raises(ExecutionError, match="slip"):
            run_plan(sim, sphere_plan, sphere)
    else:
        f = run_plan(sim, sphere_plan, sphere).figures
        assert sim.slip_count == 0
        assert sim.read().force[2] > 9.0  # squeezed harder than the nominal 5 N
        assert f["rotation_error_deg"] < 1.0 and f["position_error_mm"] < 0.5


@pytest.mark.slow
@pytest.mark.parametrize("which", ["sphere", "ellipsoid"])
def test_planned_reorientation_meets_targets(which):
    """Integration: the project's planners' 30 deg plans executed in closed loop."""
    from dexroll.geometry import Ellipsoid, Sphere
    from dexroll.planning import Goal
    from dexroll.planning import plan as plan_body

    body = Sphere(0.03) if which == "sphere" else Ellipsoid([0.03, 0.025, 0.02])
    plan = plan_body(body, Goal.from_rotvec_deg([0.0, 0.0, 30.0]))
    sim = Simulator(body, SimConfig(seed=5), R0=plan.R[0], contact_xy=plan.lower_xy[0])
    f = run_plan(sim, plan, body).figures
    assert f["position_error_mm"] < 0.5
    assert f["rotation_error_deg"] < 1.0
    assert f["tracking_rms_mm"] < 0.2


@pytest.mark.slow
def test_lost_contact_stops(sphere, sphere_plan):
    from dexroll.hardware.control import ControlConfig

    with pytest.raises(ExecutionError, match="lost contact"):
        run_plan(Simulator(sphere), sphere_plan, sphere, ControlConfig(min_force=6.0))


@pytest.mark.slow
def test_plan_time_offset_is_ignored(sphere, sphere_plan):
    import dataclasses

    shifted = dataclasses.replace(sphere_plan, t=sphere_plan.t + 10.0)
    a = run_plan(Simulator(sphere, SimConfig(seed=1)), sphere_plan, sphere).figures
    b = run_plan(Simulator(sphere, SimConfig(seed=1)), shifted, sphere).figures
    assert a["rotation_error_deg"] == pytest.approx(b["rotation_error_deg"], abs=1e-3)


def test_execute_rejects_plan_outside_joint_range(tmp_path, sphere_plan, capsys):
    import dataclasses

    q = sphere_plan.q.copy()
    q[:, 1] *= 10.0
    plan = tmp_path / "plan.csv"
    dataclasses.replace(sphere_plan, q=q).write_csv(plan)
    assert main(["execute", "--plan", str(plan), "--quiet"]) == 2
    assert "outside the joint range" in capsys.readouterr().err


class _Stalling:
    """A simulator whose clock jumps once, as a starved real-time backend's does."""

    def __init__(self, sim, at_step: int, jump: float):
        self._sim, self._at, self._jump, self._steps, self._offset = sim, at_step, jump, 0, 0.0

    def __getattr__(self, name):
        return getattr(self._sim, name)

    @property
    def time(self) -> float:
        return self._sim.time + self._offset

    def step(self, dt):
        self._steps += 1
        if self._steps == self._at:
            self._offset += self._jump
        return self._sim.step(dt)


@pytest.mark.slow
@pytest.mark.parametrize("jump, stalls", [(0.2, True), (0.02, False)])
def test_a_stalled_control_loop_stops_the_run(sphere, sphere_plan, jump, stalls):
    """A step during which the backend's clock ran far ahead (the host did not run the
    loop) stops the run safely instead of tracking a reference that moved on unseen."""
    backend = _Stalling(Simulator(sphere, SimConfig(seed=1)), at_step=200, jump=jump)
    if stalls:
        with pytest.raises(ExecutionError, match="stalled for 20[0-9] ms") as exc:
            run_plan(backend, sphere_plan, sphere)
        assert exc.value.status == "stalled"
    else:
        assert run_plan(backend, sphere_plan, sphere).status == "ok"
