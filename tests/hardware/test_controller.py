"""Meta's 1 kHz controller: torque through the compliant couplings, and the sensors' quantization."""

import numpy as np
import pytest

from hardware.controller import ControllerParameters, MetaController, SensorParameters
from hardware.parameters import MetaHardware
from symbolic.realistic_walker import RealisticControl


@pytest.fixture(scope="module")
def controller():
    return MetaController(RealisticControl(), MetaHardware(), ControllerParameters())


def test_a_held_torque_at_rest_asks_for_the_stall_voltage(controller):
    """Drives deflected by torque/stiffness and at rest: V = R tau / (eta N k_t), the voltage
    whose stall current gives that torque through the gearhead (the drive model's equilibrium)."""
    meta = MetaHardware()
    torques = np.array([2.0, 7.0, -3.0])
    joints = np.array([0.3, -0.1, 0.05])
    stiffness = np.array([meta.hip.stiffness, meta.ankle.stiffness, meta.ankle.stiffness])
    v = controller.voltages(torques, joints, np.zeros(3), joints + torques / stiffness, np.zeros(3))
    for k, drive in enumerate((meta.hip, meta.ankle, meta.ankle)):
        m = drive.motor
        assert v[k] == pytest.approx(
            m.resistance * torques[k] / (drive.efficiency * drive.ratio * m.torque_constant), rel=1e-12
        )


def test_no_torque_follows_the_joint_with_its_back_emf(controller):
    """A drive asked for no torque, moving with its joint, gets the back-emf of that motion."""
    meta = MetaHardware()
    rates = np.array([1.0, -0.5, 0.2])
    angles = np.array([0.1, 0.2, 0.3])
    v = controller.voltages(np.zeros(3), angles, rates, angles, rates)
    ratios = np.array([meta.hip.ratio, meta.ankle.ratio, meta.ankle.ratio])
    assert v == pytest.approx(meta.hip.motor.torque_constant * ratios * rates, rel=1e-12)


def test_voltages_are_clipped_to_the_supply(controller):
    v = controller.voltages(np.array([500.0, -500.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    assert list(v) == [36.0, -36.0, 0.0]


def test_encoders_quantize_to_the_papers_resolutions(controller):
    """Joint angles q[2:] at 2e-4 rad, the lower legs' (knees', q[4] and q[7]) at 3e-3 rad."""
    q = np.array([0.123456, 0.5, 0.00031, 0.00049, 0.0051, 0.00051, 0.00011, 0.0016, 0.00029])
    qd = np.array([0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    q_read, qd_read = controller.read(q, qd)
    assert np.array_equal(q_read[:2], q[:2])  # the hip position is not a joint
    assert q_read[2:] == pytest.approx([4e-4, 4e-4, 6e-3, 6e-4, 2e-4, 3e-3, 2e-4], rel=1e-12)
    assert qd_read[2] == pytest.approx(0.2, rel=1e-12)  # 2e-4 rad per 1 ms sample
    plain = MetaController(
        RealisticControl(), MetaHardware(), ControllerParameters(sensors=SensorParameters(quantize=False))
    )
    q_plain, qd_plain = plain.read(q, qd)
    assert np.array_equal(q_plain, q) and np.array_equal(qd_plain, qd)
