"""The SSP system: the controller's and the drives' FMUs connected in one SSP 1.0 archive,
run by libcosim as written and by the in-house master on fmpy with the archive's connections.

The mechanics' inputs, the open slot, come from half a second of a recorded co-simulation.
"""

import json
import os
import subprocess
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fmu.controller_fmu import INPUTS, parameter_values, trace_inputs
from fmu.ssp import CONNECTIONS, MECHANICS_SLOT, parameter_set, read_system, simulate_system
from hardware.dynamics import INPUT_NAMES
from hardware.parameters import MetaHardware

HERE = Path(__file__).parent
TIMEOUT = 120
STEPS = 500  # 0.5 s: the push-off and the swing's start
OUTPUTS = [
    "controller.hip.voltage",
    "controller.ankle_2.voltage",
    "controller.phase",
    "drives.ankle_2.torque",
    "drives.hip.motor_current",
    "drives.hip.drive_angle",
]


#: a start value other than the designed gait's 3.1 N m, set on the command line
PUSH_OFF = 3.25


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """The archive and the controller's FMU as one ``python -m fmu.export --system DIR
    --controller FILE.fmu --set ...`` writes them: their paths."""
    out = tmp_path_factory.mktemp("system")
    command = [sys.executable, "-m", "fmu.export", "--system", str(out), "--controller", str(out / "c.fmu")]
    done = subprocess.run(
        [*command, "--set", f"control.push_off_torque={PUSH_OFF}"], capture_output=True, text=True, timeout=TIMEOUT
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return [Path(line) for line in done.stdout.strip().splitlines()]


@pytest.fixture(scope="session")
def system(built):
    return built[1]


@pytest.fixture(scope="session")
def open_inputs(recorded_trace):
    """The open slot's inputs, step by step: the legs and switches the controller read, the
    joints' angles and rates the drives were given."""
    trace, _ = recorded_trace
    _, inputs = trace_inputs(trace[:STEPS])
    joints = np.array([fmu_inputs[3:9] for _, _, fmu_inputs, *_ in trace[:STEPS]])
    columns = {f"controller.{n}": inputs[:, j] for j, (n, *_) in enumerate(INPUTS) if "drive_" not in n}
    columns.update({f"drives.{n}": joints[:, j] for j, n in enumerate(INPUT_NAMES[3:])})
    return columns


def libcosim(path, inputs, tmp_path):
    np.savez(tmp_path / "trace.npz", names=np.array(list(inputs)), inputs=np.column_stack(list(inputs.values())))
    command = [sys.executable, str(HERE / "libcosim_replay.py"), str(path), "1e-3", str(tmp_path / "trace.npz")]
    done = subprocess.run([*command, *OUTPUTS], capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, done.stderr[-3000:]
    return {k: np.array(v) for k, v in json.loads(done.stdout.strip().splitlines()[-1]).items()}


def test_the_command_line_sets_the_fmus_start_values(built):
    from fmpy import read_model_description

    controller, system = built
    assert controller.name == "c.fmu" and system.name == "MetaSystem.ssp"
    md = read_model_description(str(controller))
    assert float(next(v.start for v in md.modelVariables if v.name == "control.push_off_torque")) == PUSH_OFF
    bad = subprocess.run(
        [sys.executable, "-m", "fmu.export", "--controller", str(controller), "--set", "control.knot_fraction=2"],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "knot_fraction" in bad.stderr


def test_the_archive_holds_the_fmus_the_connections_and_the_parameters(system, walker):
    names = set(zipfile.ZipFile(system).namelist())
    assert names == {
        "SystemStructure.ssd",
        "resources/MetaController.fmu",
        "resources/MetaHardware.fmu",
        "resources/controller.ssv",
        "resources/drives.ssv",
    }
    read = read_system(system)
    assert read.connections == CONNECTIONS and len(CONNECTIONS) == 9
    assert read.sources == {"controller": "resources/MetaController.fmu", "drives": "resources/MetaHardware.fmu"}
    assert read.parameters["controller"] == parameter_values(replace(walker.control, push_off_torque=PUSH_OFF))
    assert read.parameters["drives"] == MetaHardware().flat()
    assert read.step_size == 1e-3
    assert read.connectors["controller"]["hip.voltage"] == ("output", "V")
    assert read.connectors["drives"]["hip.voltage"] == ("input", "V")
    # the open slot: every input no connection feeds, and the outputs for the mechanics
    assert read.slot == MECHANICS_SLOT and len(read.slot) == 33
    fed = {(c, d) for _, _, c, d in CONNECTIONS}
    unfed = {(e, n) for e, conn in read.connectors.items() for n, (kind, _) in conn.items() if kind == "input"} - fed
    assert unfed == {(e, n) for e, n, kind, _ in read.slot if kind == "input"}


@pytest.mark.skipif(not os.environ.get("SSP_SCHEMA_DIR"), reason="SSP_SCHEMA_DIR: the SSP 1.0 schema's folder")
def test_the_archive_is_valid_under_the_ssp_1_0_schema(system):
    from lxml import etree

    folder = Path(os.environ["SSP_SCHEMA_DIR"])
    archive = zipfile.ZipFile(system)
    for schema, member in (
        ("SystemStructureDescription.xsd", "SystemStructure.ssd"),
        ("SystemStructureParameterValues.xsd", "resources/controller.ssv"),
        ("SystemStructureParameterValues.xsd", "resources/drives.ssv"),
    ):
        checker = etree.XMLSchema(etree.parse(str(folder / schema)))
        assert checker.validate(etree.fromstring(archive.read(member))), (member, checker.error_log)


def test_libcosim_runs_the_archive_as_the_in_house_master_does(system, open_inputs, tmp_path):
    """libcosim loads the archive as written (from_ssp_file) and runs it with the open inputs
    from the trace; fmpy, with the connections and parameters read from the archive, gives the
    same numbers to the bit."""
    cosim = libcosim(system, open_inputs, tmp_path)
    reference = simulate_system(system, open_inputs, STEPS, OUTPUTS)
    for name in OUTPUTS:
        assert len(cosim[name]) == STEPS and np.array_equal(cosim[name], reference[name]), name
    # the loop is closed: the controller drives the hip motor at its current limit, then
    # follows its encoder; the swing has started
    assert np.max(reference["drives.hip.motor_current"]) > 29.0 and set(reference["controller.phase"]) == {1.0, 2.0}
    assert np.ptp(reference["drives.hip.drive_angle"]) > 0.3


def test_the_parameter_bindings_are_applied(system, open_inputs, tmp_path):
    """A push-off torque bound in the archive (the FMU's start value unchanged) changes the
    ankle's torque the same way under both masters."""
    bound = tmp_path / "bound.ssp"
    values = read_system(system).parameters["controller"]
    with zipfile.ZipFile(system) as source, zipfile.ZipFile(bound, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "resources/controller.ssv":
                data = parameter_set("controller", {**values, "control.push_off_torque": 2.0}).encode()
            target.writestr(item, data)
    assert read_system(bound).parameters["controller"]["control.push_off_torque"] == 2.0
    cosim = libcosim(bound, open_inputs, tmp_path)
    reference = simulate_system(bound, open_inputs, STEPS, OUTPUTS)
    for name in OUTPUTS:
        assert np.array_equal(cosim[name], reference[name]), name
    # the SEA winds up to the bound torque in the push-off, not to the FMU's start value
    default = simulate_system(system, open_inputs, STEPS, OUTPUTS)
    push_off = reference["controller.phase"] == 1
    assert np.median(reference["drives.ankle_2.torque"][push_off][100:]) == pytest.approx(-2.0, abs=0.2)
    assert np.median(default["drives.ankle_2.torque"][push_off][100:]) == pytest.approx(-PUSH_OFF, abs=0.2)


def test_in_the_in_house_order_the_archive_is_the_virtual_metas_controller_and_drives(
    system, recorded_trace, walker, tmp_path
):
    """Run in the in-house master's order (the drives' encoders to the controller, its
    voltages to the drives, then both step), the mechanics from the trace and the drives
    started as co_simulate starts them: the archive's two FMUs give the co-simulation's
    voltages and drive outputs, to the bit, at every millisecond of its three steps."""
    from hardware.controller import ControllerParameters, MetaController, joint_angles
    from hardware.dynamics import STATE_NAMES

    trace, _ = recorded_trace
    designed = tmp_path / "designed.ssp"  # the trace's push-off torque, bound
    with zipfile.ZipFile(system) as source, zipfile.ZipFile(designed, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "resources/controller.ssv":
                data = parameter_set("controller", parameter_values(walker.control)).encode()
            target.writestr(item, data)
    hardware = MetaHardware()
    q, qd = trace[0][1][1:10], trace[0][1][10:19]
    ctrl = MetaController(walker.control, hardware, ControllerParameters())
    ctrl.stance = "B"
    ctrl.heel_strike(0.0, q)
    angles, rates = joint_angles(q, qd)
    start = []
    for d, a, r, tau in zip(
        (hardware.hip, hardware.ankle, hardware.ankle), angles, rates, ctrl.desired_torques(0, q, qd)
    ):
        start += [
            tau / (d.efficiency * d.ratio * d.motor.torque_constant),
            d.ratio * (a + tau / d.stiffness),
            d.ratio * r,
        ]
    _, inputs = trace_inputs(trace)
    joints = np.array([fmu_inputs[3:9] for _, _, fmu_inputs, *_ in trace])
    columns = {f"controller.{n}": inputs[:, j] for j, (n, *_) in enumerate(INPUTS) if "drive_" not in n}
    columns.update({f"drives.{n}": joints[:, j] for j, n in enumerate(INPUT_NAMES[3:])})
    voltages = [f"controller.{d}.voltage" for d in ("hip", "ankle_1", "ankle_2")]
    drives = [f"drives.{d}.{k}" for k in ("drive_angle", "drive_rate") for d in ("hip", "ankle_1", "ankle_2")]
    run = simulate_system(
        designed,
        columns,
        len(trace),
        voltages + drives,
        order="gauss-seidel",
        start_values={f"drives.{n}": v for n, v in zip(STATE_NAMES, start)},
        times=[t for t, *_ in trace],
    )
    assert np.array_equal(np.column_stack([run[n] for n in voltages]), np.array([v[:3] for _, _, v, *_ in trace]))
    assert np.array_equal(np.column_stack([run[n] for n in drives]), np.array([x[25:31] for _, x, *_ in trace]))
