"""The driver against the emulated rig, in this process: readings, hw check, every fault."""

import json
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from emulators import protocol2 as p2  # noqa: E402
from emulators.harness import connect  # noqa: E402
from emulators.rig import BIAS_SI, EmulatedRig  # noqa: E402

from dexroll.app.cli import main  # noqa: E402
from dexroll.datasets import RecordingWriter, load_recording  # noqa: E402
from dexroll.geometry import Sphere  # noqa: E402
from dexroll.hardware.backend import Backend  # noqa: E402
from dexroll.hardware.drivers.dynamixel import ticks_to_q  # noqa: E402
from dexroll.hardware.drivers.faults import FTFault, MotorFault, RigInterrupted  # noqa: E402
from dexroll.hardware.drivers.session import grasp, retime_plan  # noqa: E402
from dexroll.planning.trajectories import fig2_like_plan  # noqa: E402

TICK = 0.04 / 4096  # the emulated lead screws: 40 mm per turn


@pytest.fixture
def emu():
    with EmulatedRig(Sphere(0.03)) as e:
        yield e


def _one_line(err: str) -> str:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.slow
def test_hw_check_reports_the_emulated_rig_in_si_units(tmp_path, capsys):
    # the box is mounted turned by 90 deg about z (the rig file says so)
    with EmulatedRig(Sphere(0.03), rotation_deg=(0, 0, 90)) as emu:
        _check(emu, tmp_path, capsys)


def _check(emu, tmp_path, capsys):
    rig = emu.rig_toml(tmp_path / "rig.toml")
    assert "rotation_deg = [0.0, 0.0, 90.0]" in rig.read_text()
    assert main(["hw", "check", "--rig", str(rig), "--seconds", "0.3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out["q"], emu.truth()["q"], atol=TICK)
    # hand open: the reading is the sensor's offset, in B's axes (not tared)
    expect = np.concatenate([emu.R_BS @ BIAS_SI[:3], emu.R_BS @ BIAS_SI[3:]])
    np.testing.assert_allclose(out["wrench_mean"], expect, atol=2e-3)
    assert out["wrench_rate_hz"] > 0 and out["ft_gaps"] == 0
    assert [(m["joint"], m["id"], m["model_number"], m["firmware"]) for m in out["motors"]] \
        == [("q1", 1, 1020, 48), ("q2", 2, 1020, 48), ("q3", 3, 1020, 48)]
    assert main(["hw", "check", "--rig", str(rig), "--seconds", "0.1"]) == 0
    assert "XM430-W350" in capsys.readouterr().out


@pytest.mark.slow
def test_hw_check_missing_servo(emu, tmp_path, capsys):
    del emu.bus.servos[3]
    assert main(["hw", "check", "--rig", str(emu.rig_toml(tmp_path / "r.toml")),
                 "--seconds", "0.1"]) == 1
    assert "motor q3 (ID 3)" in _one_line(capsys.readouterr().err)


def test_hw_check_wrong_model(tmp_path, capsys):
    with EmulatedRig(Sphere(0.03), model=1030) as e:
        assert main(["hw", "check", "--rig", str(e.rig_toml(tmp_path / "r.toml"))]) == 1
    err = _one_line(capsys.readouterr().err)
    assert "motor q1 (ID 1)" in err and "1030" in err


@pytest.mark.slow
def test_hw_check_unreachable_ft(emu, tmp_path, capsys):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there
    rig = emu.rig_toml(tmp_path / "r.toml")
    rig.write_text(rig.read_text().replace(f"port = {emu.box.port}", f"port = {port}"))
    assert main(["hw", "check", "--rig", str(rig), "--seconds", "0.1"]) == 1
    assert f"Net F/T 127.0.0.1:{port}" in _one_line(capsys.readouterr().err)


@pytest.mark.slow
def test_grasp_readings_match_the_emulator(emu, tmp_path):
    with connect(emu, tmp_path / "r.toml") as hw:
        assert [t for t in emu.truth()["mode"]] == [4, 4, 4]  # extended position mode
        assert all(emu.truth()["torque_on"])
        assert isinstance(hw, Backend)  # the same interface as the simulator
        grasp(hw, (0.06, 0.0, 0.0), 4.0)
        s = hw.step(0.1)
        tr = emu.truth()
        np.testing.assert_allclose(s.q, tr["q"], atol=3 * TICK + 2e-4 * 0.01)
        assert s.force[2] == pytest.approx(4.0, abs=0.4)
        assert s.force[2] == pytest.approx(tr["normal"], abs=0.1)  # tared at zero load
        assert abs(tr["q"][1]) < 2e-4 and abs(tr["q"][2]) < 2e-4


@pytest.mark.slow
def test_present_current_is_recorded_as_joint_effort(emu, tmp_path):
    """Each cycle's Sync Read brings Present Current; the recording's joint states carry it
    as efforts in N (the force each servo exerts on its joint along +axis of B): holding a
    4 N grip, q1's servo pushes the upper plate down with about 4 N, q2's and q3's hold ~0."""
    with connect(emu, tmp_path / "r.toml") as hw:
        with RecordingWriter(tmp_path / "run.mcap", hw.hand, epoch_ns=hw.epoch_ns) as w:
            grasp(hw, (0.06, 0.0, 0.0), 4.0)
            hw.writer = w
            hw.step(0.3)
            f = emu.truth()["normal"]
            hw.writer = None
    # not strict: a starved test host may record the streams below the format's 100 Hz,
    # which is not what this test is about
    js = load_recording(tmp_path / "run.mcap", strict=False).joint_states
    assert js.effort is not None and js.has_effort.all() and len(js.t) >= 10
    lsb = 2 * np.pi * 1.78 * 2.69e-3 / 0.04  # N per Present Current unit (40 mm lead)
    np.testing.assert_allclose(js.effort[-10:, 0], -f, atol=0.3 + lsb)
    np.testing.assert_allclose(js.effort[-10:, 1:], 0.0, atol=lsb)


def _held(emu) -> bool:
    """Every servo's goal is at its present position (motion stopped), torque on, once the
    servos have settled on the goals written in the stopping cycle."""
    time.sleep(0.1)
    with emu.lock:
        return all(s.get("torque") and abs(s.get("goal") - s.get("position")) <= 3
                   for s in emu.servos)


@pytest.mark.slow
def test_motor_not_answering_is_a_fault_after_bounded_retries(emu, tmp_path):
    with connect(emu, tmp_path / "r.toml", motors={"retries": 2}) as hw:
        hw.set_position(q2=0.01)
        hw.step(0.05)
        emu.servos[1].drop = 1  # one lost status packet: retried, no fault
        hw.step(0.02)
        assert hw.bus.retries_used >= 1
        emu.servos[1].muted = True
        with pytest.raises(MotorFault) as exc:
            hw.step(0.5)
        assert str(exc.value).startswith("motor q2 (ID 2): no status packet after 3 tries")
        emu.servos[1].muted = False
    assert all(emu.truth()["torque_on"])


def test_hardware_error_status_is_a_fault(emu, tmp_path):
    with connect(emu, tmp_path / "r.toml") as hw:
        hw.step(0.05)
        emu.servos[0].fault(0x01)  # input voltage: not in Shutdown, the torque stays on
        with pytest.raises(MotorFault) as exc:
            hw.step(0.1)
        assert str(exc.value) == "motor q1 (ID 1): hardware error status 0x01 (input voltage)"
        assert _held(emu)


@pytest.mark.parametrize("fault, value, words", [
    ("silent", True, "silent for"),
    ("stuck", True, "rdt_sequence stuck"),
    # the box's system status code: any set bit is an error it detected
    ("status", 0x80000000, "status 0x80000000 in RDT record"),
    ("status", 0x00000001, "status 0x00000001 in RDT record"),
])
def test_ft_watchdog(emu, tmp_path, fault, value, words):
    with connect(emu, tmp_path / "r.toml") as hw:
        hw.set_position(q2=0.02)
        hw.step(0.1)
        setattr(emu.box, fault, value)
        with pytest.raises(FTFault) as exc:
            hw.step(1.0)
        msg = str(exc.value)
        assert msg.startswith(f"Net F/T 127.0.0.1:{emu.box.port}: {words}")
        assert _held(emu)
        q = emu.truth()["q"]
    assert np.abs(emu.truth()["q"] - q).max() < 1e-4  # nothing moves any more


@pytest.mark.slow
def test_a_squeeze_is_held_back_below_the_grip_force_ceiling(emu, tmp_path):
    """q1 is never sent closer than the pads' stiffness allows under the ceiling: a squeeze
    of 15 N worth stops short of it, however late the cycles (the servo reaches each goal)."""
    with connect(emu, tmp_path / "r.toml", safety="grip_force_ceiling = 3.0") as hw:
        grasp(hw, (0.06, 0.0, 0.0), 2.0)
        hw.set_position(q1=float(hw.read().q[0]) - 0.003)  # squeeze 15 N worth
        hw.step(0.5)
        time.sleep(0.2)  # no cycle runs: the servos get to their last goals
        tr = emu.truth()
        assert hw.stats().grip_limited >= 1
        assert tr["normal"] < 3.0 and tr["max_normal"] < 3.0


@pytest.mark.slow
def test_grip_force_ceiling_stops_and_backs_off(emu, tmp_path):
    """A grip pushed over the ceiling from outside q1's goals (here the pads stiffen, as an
    object rolled to a wider side would push) stops q2, q3 and backs q1 off."""
    with connect(emu, tmp_path / "r.toml", safety="grip_force_ceiling = 3.0") as hw:
        grasp(hw, (0.06, 0.0, 0.0), 2.0)
        with emu.lock:
            emu.plant.k *= 4.0  # 2 N -> 8 N at the same opening
        hw.step(0.5)
        assert hw.stats().ceiling_events >= 1
        tr = emu.truth()
        assert tr["normal"] < 3.0


@pytest.mark.slow
def test_a_quiet_box_moves_no_joint_before_its_watchdog(emu, tmp_path):
    """A force the box stopped sending is not acted on again: with the grip near the ceiling
    (where q1 opens by the pads' stiffness) when the box goes quiet, q1 stays until the
    watchdog trips, and the object stays held (acting on the stale force each cycle had
    opened the hand and dropped the object)."""
    with connect(emu, tmp_path / "r.toml", safety="grip_force_ceiling = 3.0",
                 ft={"timeout": 0.3}) as hw:
        grasp(hw, (0.06, 0.0, 0.0), 2.0)
        with emu.lock:
            emu.plant.k *= 1.4  # 2 N -> 2.8 N at the same opening: above 0.9 of the ceiling
        hw.step(0.02)
        q1 = emu.truth()["q"][0]
        emu.box.silent = True
        with pytest.raises(FTFault, match="silent for"):
            hw.step(1.0)
        time.sleep(0.2)
        tr = emu.truth()
        assert abs(tr["q"][0] - q1) < 0.2e-3 and tr["normal"] > 1.0


@pytest.mark.slow
def test_goals_never_pass_the_limits_or_the_velocity_limit(emu, tmp_path):
    with connect(emu, tmp_path / "r.toml") as hw:
        log = []
        write = hw.bus.sync_write_goals
        hw.bus.sync_write_goals = lambda ticks: (log.append(list(ticks)), write(ticks))
        hw.set_position(q1=1.0, q2=-1.0, q3=0.5)  # far outside the joint ranges
        hw.step(0.3)
        q = np.array([ticks_to_q(hw.rig.motors, t) for t in log])
        lim = hw.hand.limits
        assert np.all(q >= lim[:, 0] - TICK) and np.all(q <= lim[:, 1] + TICK)
        step = np.abs(np.diff(q, axis=0)).max(axis=0)
        assert np.all(step <= hw.v_max / hw.rate + 1.5 * TICK)


def test_plans_are_time_scaled_to_the_velocity_limits():
    plan = fig2_like_plan(Sphere(0.03), 30.0, duration=2.0, rows=100)
    v_max = np.full(3, 0.03)
    slow, k = retime_plan(plan, v_max, 0.8)
    assert k > 1 and slow.t[-1] == pytest.approx(k * plan.t[-1])
    dq = np.abs(np.diff(slow.q[:, 1:], axis=0)) / np.diff(slow.t)[:, None]
    assert dq.max() <= 0.8 * 0.03 + 1e-12
    same, k1 = retime_plan(slow, v_max, 0.8)
    assert same is slow and k1 == 1.0


def test_hw_check_missing_serial_device(emu, tmp_path, capsys):
    rig = emu.rig_toml(tmp_path / "r.toml")
    rig.write_text(rig.read_text().replace(emu.bus.device, "/dev/tty-dexroll-missing"))
    assert main(["hw", "check", "--rig", str(rig)]) == 1
    assert "motor bus /dev/tty-dexroll-missing: cannot open" in _one_line(capsys.readouterr().err)


@pytest.mark.slow
def test_ft_sequence_gaps_are_counted_not_faults(emu, tmp_path):
    with connect(emu, tmp_path / "r.toml") as hw:
        emu.box.drop_every = 10  # every tenth RDT record is lost on the way
        hw.step(0.3)
        ft = hw.stats().ft
    assert ft["gaps"] > 0 and ft["lost"] == ft["gaps"]


def test_eeprom_is_locked_while_torque_is_on_and_the_driver_sets_mode_4(emu, tmp_path):
    s = emu.servos[1]
    assert s.write(64, b"\x01") == 0  # torque on, factory mode 3 (position)
    assert s.write(11, b"\x04") == p2.ERR_ACCESS  # EEPROM refused
    assert s.get("mode") == 3
    with connect(emu, tmp_path / "r.toml") as hw:
        hw.step(0.05)
    assert emu.truth()["mode"] == [4, 4, 4] and all(emu.truth()["torque_on"])


def test_a_joint_outside_its_range_at_connect_is_refused(tmp_path):
    with EmulatedRig(Sphere(0.03), q_start=(0.07, 0.095, 0.0)) as emu:  # q2 beyond 80 mm
        with pytest.raises(MotorFault) as exc:
            connect(emu, tmp_path / "r.toml")
        assert str(exc.value).startswith("motor q2 (ID 2): at 95.0 mm, outside q_limits")
        assert emu.truth()["torque_on"] == [False, False, False]  # nothing was switched on


@pytest.mark.slow
def test_a_stop_request_holds_the_hand_at_the_next_cycle(emu, tmp_path):
    with connect(emu, tmp_path / "r.toml") as hw:
        hw.set_position(q2=0.03)
        hw.step(0.2)  # moving
        hw.stop.set()  # what the SIGINT/SIGTERM handler does
        with pytest.raises(RigInterrupted):
            hw.step(0.1)
        assert hw.stats().cycles == round(0.2 * hw.rate)  # no cycle ran after the request
        assert _held(emu)
