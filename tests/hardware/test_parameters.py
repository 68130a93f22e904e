"""Meta's drive parameters: their values and sources, the flat names the FMU uses, bad values refused."""

import math

import pytest

from hardware.parameters import (
    ENCODER_RESOLUTION,
    PARAMETER_UNITS,
    SEA_STIFFNESS,
    SEA_TORQUE_RESOLUTION,
    DriveParameters,
    MetaHardware,
    MotorParameters,
    SupplyParameters,
)


def test_the_sea_stiffness_is_derived_from_the_papers_sensor_figures():
    # 4e-3 N m of torque resolution read from an elongation resolved to 2e-4 rad
    assert SEA_TORQUE_RESOLUTION == 4e-3 and ENCODER_RESOLUTION == 2e-4
    assert SEA_STIFFNESS == pytest.approx(20.0, rel=1e-12)
    assert MetaHardware().ankle.stiffness == pytest.approx(20.0, rel=1e-12)


def test_the_papers_gear_ratios_and_the_stated_supply():
    meta = MetaHardware()
    assert meta.hip.ratio == 103.0  # 103:1 planetary, 1:1 cable (assumed)
    assert meta.ankle.ratio == 92.0  # 23:1 planetary and a 4:1 cable
    assert (meta.supply.voltage, meta.supply.current_limit) == (36.0, 30.0)
    assert meta.hip.motor == meta.ankle.motor == MotorParameters()
    assert meta.hip.motor.resistance == 0.611 and meta.hip.motor.torque_constant == 30.2e-3


def test_flat_names_every_parameter_once_with_a_unit():
    flat = MetaHardware().flat()
    assert len(flat) == 2 * (6 + 6) + 2  # per drive: 6 motor and 6 drive fields; the supply's 2
    assert flat["hip.motor.resistance"] == 0.611
    assert flat["ankle.cable_ratio"] == 4.0
    assert flat["supply.current_limit"] == 30.0
    assert all(name.rsplit(".", 1)[-1] in PARAMETER_UNITS for name in flat)
    assert all(isinstance(value, float) for value in flat.values())


def test_from_flat_round_trips_and_changes_only_what_it_names():
    meta = MetaHardware()
    assert MetaHardware.from_flat(meta.flat()) == meta
    assert MetaHardware.from_flat({}) == meta
    changed = MetaHardware.from_flat({"ankle.stiffness": 40, "hip.motor.inductance": 1e-4})
    assert changed.ankle.stiffness == 40.0 and changed.hip.motor.inductance == 1e-4
    assert changed.hip.stiffness == meta.hip.stiffness and changed.ankle.motor == meta.ankle.motor
    assert changed.supply == meta.supply
    assert changed.flat() == {**meta.flat(), "ankle.stiffness": 40.0, "hip.motor.inductance": 1e-4}


def test_an_unknown_name_is_refused_by_name():
    with pytest.raises(ValueError, match=r"unknown hardware parameter\(s\) \['ankle.stifness'\]"):
        MetaHardware.from_flat({"ankle.stifness": 20})


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("supply.voltage", -1.0, "supply.voltage must be a finite positive number, got -1.0"),
        ("supply.current_limit", 0.0, "supply.current_limit must be a finite positive number, got 0.0"),
        ("hip.motor.resistance", math.nan, "motor.resistance must be a finite positive number, got nan"),
        ("ankle.motor.viscous_friction", -1e-6, "motor.viscous_friction must be a finite non-negative number"),
        ("ankle.stiffness", math.inf, "drive.stiffness must be a finite positive number, got inf"),
        ("hip.damping", -1.0, "drive.damping must be a finite non-negative number, got -1.0"),
        ("hip.efficiency", 1.5, r"drive.efficiency must be a number in \(0, 1\], got 1.5"),
    ],
)
def test_a_bad_value_is_refused_naming_it(name, value, message):
    with pytest.raises(ValueError, match=message):
        MetaHardware.from_flat({name: value})


def test_zero_friction_and_zero_damping_are_allowed():
    motor = MotorParameters(viscous_friction=0.0, coulomb_friction=0.0)
    drive = DriveParameters(motor=motor, damping=0.0, gear_inertia=0.0)
    assert drive.motor.coulomb_friction == 0.0 and drive.damping == 0.0
    assert SupplyParameters(voltage=24.0).voltage == 24.0
