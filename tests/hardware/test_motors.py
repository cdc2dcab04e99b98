"""Motor and sensor models: limits, servo convergence, quantization, saturation."""

import numpy as np
import pytest

from dexroll.hardware.sim.config import (
    MotorConfig,
    PotentiometerConfig,
    ServoConfig,
    WrenchSensorConfig,
)
from dexroll.hardware.sim.motors import MotorParams, PIDBank, motor_step
from dexroll.hardware.sim.sensors import CHUNK, NoiseBlock, Potentiometers, WrenchSensor


def test_stall_force_is_current_limited():
    p = MotorParams.from_config(MotorConfig())
    q, v = 0.0, 0.0
    for _ in range(50):  # against a hard stop at 0: full voltage, zero speed
        q, v, i = motor_step(p, q, v, 24.0, 0.0, 1e-3, -1.0, 0.0)
    assert abs(i) == pytest.approx(MotorConfig().current_limit)


def test_free_running_speed_is_emf_limited():
    c = MotorConfig(coulomb_friction=0.0, viscous_friction=0.0)
    p = MotorParams.from_config(c)
    q, v = 0.0, 0.0
    for _ in range(3000):
        q, v, _ = motor_step(p, q, v, 12.0, 0.0, 1e-3, -10.0, 10.0)
    assert v == pytest.approx(12.0 / (c.gear * c.torque_constant), rel=1e-3)


def test_pid_servo_holds_a_load_without_error():
    c = MotorConfig()
    p = MotorParams.from_config(c)
    pid = PIDBank(ServoConfig(), c.voltage_limit, 1)
    q, v = 0.0, 0.0
    for _ in range(2000):
        (volts,) = pid([1e-3], [q], 1e-3)
        q, v, _ = motor_step(p, q, v, volts, -20.0, 1e-3, -1.0, 1.0)
    assert q == pytest.approx(1e-3, abs=1e-6)


def test_potentiometer_quantization_and_noise():
    rng = np.random.default_rng(0)
    pot = Potentiometers(PotentiometerConfig(noise=0.0, resolution=1e-5), rng)
    assert pot.read([1.23456e-3, 0.0, -2.5e-6]) == pytest.approx([1.23e-3, 0.0, 0.0], abs=1e-12)
    pot = Potentiometers(PotentiometerConfig(noise=1e-5, resolution=0.0), rng)
    x = np.array([pot.read([0.0, 0.0, 0.0]) for _ in range(4000)])
    assert x.std() == pytest.approx(1e-5, rel=0.1)


def test_wrench_sensor_bias_and_saturation():
    rng = np.random.default_rng(0)
    ft = WrenchSensor(WrenchSensorConfig(force_bias=[0.1, 0, 0], force_limit=10.0), rng,
                      noise=False)
    w = ft.read([1.0, 0.0, 30.0, 0.0, 0.0, 0.0])
    assert w[0] == pytest.approx(1.1) and w[2] == 10.0


@pytest.mark.parametrize("block", [7, CHUNK, 3 * CHUNK + 5])
def test_noise_block_serves_the_generators_stream(block):
    """next() converts a block to lists a chunk at a time: the rows are still the stream's,
    block after block, and the array holds the block being served."""
    nb = NoiseBlock(np.random.default_rng(5), 3, block)
    rows = [nb.next() for _ in range(4 * block + 3)]
    rng = np.random.default_rng(5)
    want = np.concatenate([rng.standard_normal((block, 3)) for _ in range(5)])
    np.testing.assert_array_equal(np.array(rows), want[:len(rows)])
    np.testing.assert_array_equal(nb.array, want[4 * block:5 * block])
