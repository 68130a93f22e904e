"""Meta's drives as an FMI 2.0 co-simulation FMU: valid, runnable, and the same numbers as the derivation."""

import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from fmu.export import build_fmu
from hardware.dynamics import INPUT_NAMES, hardware_model
from hardware.parameters import SEA_STIFFNESS, MetaHardware


@pytest.fixture(scope="module", params=["2.0", "3.0"])
def fmu_path(request, tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("fmu"), fmi_version=request.param)


def test_the_fmu_passes_fmpys_validator_and_describes_every_variable(fmu_path):
    assert validate_fmu(str(fmu_path)) == []
    md = read_model_description(str(fmu_path))
    assert md.fmiVersion in ("2.0", "3.0") and md.coSimulation is not None
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["ankle.stiffness"].causality == "parameter" and by_name["ankle.stiffness"].variability == "fixed"
    assert float(by_name["ankle.stiffness"].start) == pytest.approx(SEA_STIFFNESS)
    assert all(v.unit and v.description for v in md.modelVariables if v.causality != "independent")
    assert {v.name for v in md.modelVariables if v.causality == "input"} == set(INPUT_NAMES)


def locked_ankle_run(fmu_path, volts, stop=1.5, **start):
    inputs = np.zeros(2, dtype=[("time", float), ("ankle_1.voltage", float)])
    inputs["time"] = [0.0, stop]
    inputs["ankle_1.voltage"] = volts
    return simulate_fmu(
        str(fmu_path),
        stop_time=stop,
        step_size=1e-3,
        input=inputs,
        start_values=start,
        output=["ankle_1.torque", "ankle_1.motor_current", "ankle_1.drive_angle"],
        fmi_call_logger=None,
        debug_logging=False,
    )


def test_a_locked_ankle_settles_at_the_stall_torque_of_the_drive(fmu_path):
    """Joint held at 0 and a constant voltage: the motor winds the series elastic element up until
    it stalls, with i = V/R and a joint torque of eta N k_t V / R on a spring deflection tau / k
    (without Coulomb friction, which would leave the stall point anywhere in its band)."""
    hw = MetaHardware()
    a, m = hw.ankle, hw.ankle.motor
    result = locked_ankle_run(fmu_path, 2.0, stop=6.0, **{"ankle.motor.coulomb_friction": 0.0})
    stall = a.efficiency * a.ratio * m.torque_constant * 2.0 / m.resistance
    assert result["ankle_1.motor_current"][-1] == pytest.approx(2.0 / m.resistance, rel=1e-3)
    assert result["ankle_1.torque"][-1] == pytest.approx(stall, rel=1e-3)
    assert result["ankle_1.drive_angle"][-1] == pytest.approx(stall / a.stiffness, rel=1e-3)
    stiffer = locked_ankle_run(
        fmu_path, 2.0, stop=6.0, **{"ankle.stiffness": 2 * SEA_STIFFNESS, "ankle.motor.coulomb_friction": 0.0}
    )
    assert stiffer["ankle_1.drive_angle"][-1] == pytest.approx(0.5 * stall / a.stiffness, rel=1e-3)


def test_the_fmu_computes_what_the_casadi_derivation_computes(fmu_path):
    """The compiled FMU and the CasADi Function it was generated from agree to rounding."""
    result = locked_ankle_run(fmu_path, 3.0, stop=0.05)
    model = hardware_model()
    x, p = np.zeros(9), model.parameters()
    u = np.zeros(9)
    u[1] = 3.0
    for _ in range(50):
        x, y = (np.array(v).ravel() for v in model.step(x, u, p, 1e-3))
    assert result["ankle_1.torque"][-1] == pytest.approx(y[1], rel=1e-10, abs=1e-12)


def test_the_current_limit_holds(fmu_path):
    result = locked_ankle_run(fmu_path, 24.0, stop=0.3)
    assert np.max(np.abs(result["ankle_1.motor_current"])) <= MetaHardware().supply.current_limit * (1 + 1e-6)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--set", "ankle.stifness=20"], "unknown hardware parameter"),
        (["--set", "ankle.stiffness=-1"], "must be a finite positive number"),
        (["--set", "ankle.stiffness"], "NAME=VALUE"),
        (["--fmi-version", "1.0"], "invalid choice"),
    ],
)
def test_cli_bad_options(args, message, tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "fmu.export", "--out", str(tmp_path), *args], capture_output=True, text=True
    )
    assert done.returncode == 2 and message in done.stderr


def test_states_can_be_set_before_initialization_only(fmu_path):
    """A master starts the drives in equilibrium with the joints; afterwards the FMU owns them."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu_path))
    if md.fmiVersion != "2.0":
        pytest.skip("the master uses the FMI 2.0 interface")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=extract(str(fmu_path)), modelIdentifier="MetaHardware", instanceName="t"
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([vr["ankle_1.motor_angle"]], [9.2])  # 0.1 rad at the joint (ratio 92)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    angle, torque = fmu.getReal([vr["ankle_1.drive_angle"], vr["ankle_1.torque"]])
    assert angle == pytest.approx(0.1) and torque == pytest.approx(0.1 * SEA_STIFFNESS)
    with pytest.raises(Exception):
        fmu.setReal([vr["ankle_1.motor_angle"]], [0.0])
    fmu.terminate()
    fmu.freeInstance()
