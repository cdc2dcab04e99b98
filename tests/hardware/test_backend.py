"""The Backend protocol, the simulator's determinism, its configuration file."""

import dataclasses

import numpy as np
import pytest

from dexroll.errors import UsageError
from dexroll.geometry.rotations import matrix_to_quat
from dexroll.hardware.backend import Backend, JointCommand, ObjectPose, Sample
from dexroll.hardware.sim.config import SimConfig, load_sim_config, to_dict
from dexroll.hardware.sim.simulator import Simulator
from dexroll.kinematics.hand import Hand


def test_simulator_is_a_backend(sphere):
    with Simulator(sphere) as sim:
        assert isinstance(sim, Backend)
        assert isinstance(sim.hand, Hand)
        s = sim.read()
        assert isinstance(s, Sample) and s.q.shape == (3,) and s.force.shape == (3,)
        s2 = sim.step(0.01)
        assert s2.t == pytest.approx(0.01)
        assert isinstance(sim.ground_truth(), ObjectPose)
        # the grip force loop holds 5 N; the plates sit the pad compression below the width
        assert s2.force[2] == pytest.approx(5.0, abs=0.1)
        assert 0.06 - 2e-3 < s2.q[0] < 0.06


@pytest.mark.parametrize("compiled", [True, False])
def test_samples_and_poses_are_snapshots(ellipsoid, compiled):
    """The compiled simulator's state lives in its kernel's arrays: what read() and
    ground_truth() return must not change with later steps, nor change the simulator."""
    sim = Simulator(ellipsoid, SimConfig(seed=2), compiled=compiled)
    sim.command(JointCommand(0.004, -0.003, 5.0))
    s, gt = sim.step(0.002), sim.ground_truth()
    kept = [s.q.copy(), s.force.copy(), s.torque.copy(), gt.position.copy(),
            gt.quat_wxyz.copy(), gt.lower_contact.copy()]
    p_before = sim.p
    for a in (s.q, s.force, s.torque, gt.position, gt.quat_wxyz, gt.lower_contact):
        a += 1.0  # the caller's arrays: not the simulator's
    np.testing.assert_array_equal(sim.p, p_before)
    for a, b in zip((s.q, s.force, s.torque, gt.position, gt.quat_wxyz, gt.lower_contact),
                    kept):
        np.testing.assert_array_equal(a, b + 1.0)
    for _ in range(20):
        sim.step(0.002)
    assert not np.array_equal(sim.p, p_before)
    gt = sim.ground_truth()
    np.testing.assert_array_equal(gt.quat_wxyz, matrix_to_quat(sim.R))
    np.testing.assert_array_equal(gt.position, sim.p)
    np.testing.assert_array_equal(gt.lower_contact, sim.true_contacts()[1])
    assert gt.t == sim.time


def _run(cfg, body, n=300):
    sim = Simulator(body, cfg)
    out = []
    for i in range(n):
        sim.command(JointCommand(1e-5 * i, -5e-6 * i, 5.0))
        s = sim.step(0.002)
        out.append(np.concatenate([s.q, s.force, s.torque, sim.p]))
    return np.array(out)


@pytest.mark.slow
def test_seeded_and_deterministic(sphere):
    a = _run(SimConfig(seed=3), sphere)
    b = _run(SimConfig(seed=3), sphere)
    c = _run(SimConfig(seed=4), sphere)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_rates(sphere):
    sim = Simulator(sphere, SimConfig(joint_rate=250.0))
    seen_q, seen_w = set(), set()
    for _ in range(100):
        s = sim.step(0.001)
        seen_q.add(tuple(s.q))
        seen_w.add(tuple(s.force))
    assert len(seen_w) == 100  # 1 kHz wrench: new every ms
    assert 20 <= len(seen_q) <= 26  # 250 Hz joints


def test_toml_config(tmp_path):
    p = tmp_path / "sim.toml"
    p.write_text('seed = 7\ngrip_force = 3.0\n[contact]\nfriction = 0.2\n'
                 '[wrench_sensor]\nforce_bias = [0.1, 0.0, 0.0]\n')
    cfg = load_sim_config(p)
    assert cfg.seed == 7 and cfg.hand.friction == 0.2 and cfg.grip_force == 3.0
    assert cfg.wrench_sensor.force_bias == [0.1, 0.0, 0.0]
    assert cfg.motor == SimConfig().motor
    assert cfg.hand.friction == 0.2
    assert dataclasses.is_dataclass(cfg) and to_dict(cfg)["contact"]["friction"] == 0.2


@pytest.mark.parametrize("text,msg", [
    ("bogus = 1\n", "unknown key"),
    ("[contact]\nfrixion = 0.2\n", "unknown key contact.frixion"),
    ("physics_rate = 700.0\n", "multiple"),
    ("[contact]\nfriction = -1.0\n", "friction"),
    ("seed = \n", "sim config"),
])
def test_bad_toml_is_a_usage_error(tmp_path, text, msg):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(UsageError, match=msg):
        load_sim_config(p)


def test_bad_command_rejected(sphere):
    sim = Simulator(sphere)
    with pytest.raises(UsageError):
        sim.command(JointCommand(float("nan"), 0.0, 5.0))
    with pytest.raises(UsageError):
        sim.command(JointCommand(0.0, 0.0, -1.0))
    sim.command(JointCommand(1.0, -1.0, 5.0))  # clipped to the joint range
    assert sim.target[1] == sim.hand.limits[1, 1] and sim.target[2] == sim.hand.limits[2, 0]


@pytest.mark.parametrize("g", [[0.0, 0.0, -9.81], [0.0, -9.81, 0.0], [3.0, -4.0, -8.0]])
def test_weighted_forces_balance(g):
    from dexroll.hardware.sim.contact import weighted_forces

    d = np.array([0.004, -0.002, 0.05])
    r = np.array([0.001, 0.003, 0.025])
    W = 0.2 * np.array(g)
    f_up, spin, n_l, t_l = weighted_forces(d, r, W, 5.0)
    F_u = -np.array(f_up)  # the upper finger's force on the object
    F_l = -F_u - W
    assert F_u[2] == pytest.approx(-5.0) and F_l[2] == pytest.approx(n_l)
    assert np.hypot(F_l[0], F_l[1]) == pytest.approx(t_l)
    moment = np.cross(d, F_u) + np.cross(r, W) + np.array([0.0, 0.0, spin])
    np.testing.assert_allclose(moment, 0.0, atol=1e-12)


def test_sideways_weight_shared_by_friction(sphere):
    cfg = SimConfig(noise=False, object_mass=0.1, gravity=[0.0, -9.81, 0.0])
    s = Simulator(sphere, cfg).step(0.05)
    assert s.force[1] == pytest.approx(-0.5 * 0.1 * 9.81, rel=1e-6)  # half the weight
