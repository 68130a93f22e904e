"""Meta's drive equations (the FMU's source): stall equilibrium, voltage and current limits."""

import numpy as np
import pytest

from hardware.dynamics import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES, hardware_model
from hardware.parameters import MetaHardware


@pytest.fixture(scope="module")
def model():
    return hardware_model()


def test_the_signal_lists(model):
    assert len(STATE_NAMES) == len(INPUT_NAMES) == 9 and len(OUTPUT_NAMES) == 12
    assert model.parameter_names == tuple(MetaHardware().flat())
    assert model.parameters().shape == (26,)


def test_a_locked_ankle_at_stall_is_an_equilibrium_with_the_stall_torque(model):
    """At w_m = 0: i = V/R, and the spring holds tau = eta N k_t V/R (7.4 N m at 2 V)."""
    a = MetaHardware().ankle
    voltage = 2.0
    current = voltage / a.motor.resistance
    torque = a.efficiency * a.ratio * a.motor.torque_constant * current
    assert torque == pytest.approx(7.366, abs=1e-3)
    x = np.zeros(9)
    x[3:6] = (current, a.ratio * torque / a.stiffness, 0.0)  # ankle 1, joint locked at 0
    u = np.zeros(9)
    u[1] = voltage
    xdot = np.array(model.rhs(x, u, model.parameters())).ravel()
    assert np.abs(xdot[3:6]).max() < 1e-9
    y = np.array(model.output(x, u, model.parameters())).ravel()
    assert y[1] == pytest.approx(torque, rel=1e-12)  # ankle 1's torque
    assert y[4] == pytest.approx(current, rel=1e-12)  # its current
    assert y[7] == pytest.approx(torque / a.stiffness, rel=1e-12)  # its drive angle at the joint


def test_the_voltage_is_clipped_by_the_supply_and_by_the_current_limit(model):
    """At rest with no current, di/dt = V_eff / L: V_eff is the smaller of the supply and R i_max."""
    meta = MetaHardware()
    m = meta.hip.motor
    p = model.parameters()
    u = np.zeros(9)
    u[0] = 5.0  # below both limits
    assert np.array(model.rhs(np.zeros(9), u, p)).ravel()[0] == pytest.approx(5.0 / m.inductance, rel=1e-12)
    u[0] = 100.0  # clipped: R i_max = 18.3 V < 36 V
    limit = min(meta.supply.voltage, m.resistance * meta.supply.current_limit)
    assert limit == pytest.approx(18.33, abs=1e-9)
    assert np.array(model.rhs(np.zeros(9), u, p)).ravel()[0] == pytest.approx(limit / m.inductance, rel=1e-12)
    u[0] = -100.0
    assert np.array(model.rhs(np.zeros(9), u, p)).ravel()[0] == pytest.approx(-limit / m.inductance, rel=1e-12)
