"""The drives' FMU against the FMI standard, for both versions: step sizes, parameter ranges,
outputs in initialization mode, the state machine, finite values, the model structure and the
metadata; and the FMI 2.0 FMU under an independent master (libcosim).

Every call sequence runs in its own process (``fmu_driver.py``, through fmpy's low-level
slave) with a timeout, so that a call that crashes or hangs the FMU fails its own test.
"""

import json
import math
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu, validate_model_description

from fmu import writer
from fmu.export import base_unit, build_fmu, fmu_guid
from hardware.dynamics import DRIVES, INPUT_NAMES, OUTPUT_NAMES, hardware_model
from hardware.parameters import PARAMETER_RANGES, MetaHardware

HERE = Path(__file__).parent
ROOT = HERE.parent.parent
#: generous for a loaded machine: the longest scenario takes well under a second
TIMEOUT = 60
ERROR = 3  # fmi2Error and fmi3Error


@pytest.fixture(scope="module", params=["2.0", "3.0"])
def fmu_path(request, tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("fmu"), fmi_version=request.param)


def run(fmu_path, scenario, *args):
    """One scenario of fmu_driver.py in its own process: its result, calls and log."""
    command = [sys.executable, str(HERE / "fmu_driver.py"), str(fmu_path), scenario, *map(str, args)]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{scenario} {args}: the FMU hung (no answer in {TIMEOUT} s)")
    assert done.returncode == 0, f"{scenario} {args}: the process ended with {done.returncode}\n{done.stderr[-3000:]}"
    return json.loads(done.stdout.strip().splitlines()[-1])


def casadi_run(h, n, volts=2.0):
    """The ankle-1 torque and current after n calls of the derivation's step over h, 2 V held."""
    model = hardware_model()
    x, p, u = np.zeros(9), model.parameters(), np.zeros(9)
    u[1] = volts
    for _ in range(n):
        x, y = (np.array(v).ravel() for v in model.step(x, u, p, h))
    return y[1], y[4]


# ---- step sizes


@pytest.mark.parametrize(
    "step, message",
    [("nan", "finite"), ("inf", "finite"), ("-1e-3", "not negative"), ("1e16", "longer than the longest")],
)
def test_a_step_that_is_not_finite_and_positive_is_refused_and_logged(fmu_path, step, message):
    out = run(fmu_path, "bad_step", step)
    r = out["result"]
    assert r["status"] == ERROR and r["time"] == 0.0
    assert any(message in line and "step" in line for line in out["log"]), out["log"]
    # the refused call changed nothing: the FMU steps on from 0
    assert r["then"] == 0 and r["time_then"] == pytest.approx(1e-3, rel=1e-15)


def test_a_zero_step_is_ok_and_changes_nothing(fmu_path):
    r = run(fmu_path, "zero_step")["result"]
    assert r["status"] == 0 and r["time"] == pytest.approx(1e-3, rel=1e-15)
    assert r["after"] == r["before"] and r["before"][1] > 1.0


@pytest.mark.parametrize("step, substeps", [(2.5, 2500), (0.0105, 11)])
def test_a_long_step_is_split_into_equal_counted_substeps(fmu_path, step, substeps):
    """A step of 2.5 s is 2500 calls of the step function over 1 ms; 10.5 ms is 11 equal calls."""
    r = run(fmu_path, "long_step", step)["result"]
    assert r["status"] == 0 and r["time"] == step
    torque, current = casadi_run(step / substeps, substeps)
    assert r["values"] == pytest.approx([torque, current], rel=1e-10)
    assert abs(torque) > 1e-3


# ---- parameters


@pytest.mark.parametrize(
    "name, value, rule",
    [
        ("hip.gear_ratio", -103.0, "a finite positive number"),
        ("ankle.motor.resistance", 0.0, "a finite positive number"),
        ("ankle.efficiency", 1.5, "a number in (0, 1]"),
        ("supply.voltage", -36.0, "a finite positive number"),
        ("ankle.stiffness", -20.0, "a finite positive number"),
    ],
)
def test_a_parameter_out_of_its_range_is_named_at_the_end_of_initialization(fmu_path, name, value, rule):
    out = run(fmu_path, "bad_parameter", name, value)
    r = out["result"]
    assert r["set"] == 0 and r["enter"] == 0
    assert r["exit"] == ERROR and r["step"] == ERROR
    assert f"parameter {name} must be {rule}, got {value:g}" in out["log"]


PROBES = (-1.0, 0.0, 0.5, 1.0, 1.5, 1e301)


def test_the_fmus_parameter_checks_are_the_hardware_parameters_rules(fmu_path):
    """Every parameter at every probe: the FMU's exit accepts exactly what
    hardware.parameters accepts (its ranges and its dataclasses)."""
    table = run(fmu_path, "parameter_sweep", *PROBES)["result"]
    assert set(table) == set(MetaHardware().flat())
    accepted = set()
    for name, statuses in table.items():
        rule = PARAMETER_RANGES[name.rpartition(".")[2]]
        for probe in PROBES:
            fmu_accepts = statuses[str(probe)] == 0
            assert fmu_accepts == rule.admits(probe), (name, probe)
            try:
                MetaHardware.from_flat({name: probe})
                python_accepts = True
            except ValueError:
                python_accepts = False
            assert fmu_accepts == python_accepts, (name, probe)
            accepted.add((rule.describe(), probe, fmu_accepts))
    # the probes tell the three kinds of range apart at 0 and above 1
    assert ("a finite non-negative number", 0.0, True) in accepted
    assert ("a finite positive number", 0.0, False) in accepted
    assert ("a number in (0, 1]", 1.5, False) in accepted and ("a number in (0, 1]", 1.0, True) in accepted


def test_every_parameter_has_a_range():
    assert {n.rpartition(".")[2] for n in MetaHardware().flat()} == set(PARAMETER_RANGES)


# ---- initialization


def test_outputs_read_in_initialization_mode_follow_states_inputs_and_parameters(fmu_path):
    """The hip motor at -10.3 rad is -0.1 rad at the joint (ratio 103): -200 N m on the 2000 N m/rad
    cable; the joint at 0.1 rad doubles it; half the stiffness halves it again."""
    r = run(fmu_path, "initial_outputs")["result"]
    assert r["start_state"] == pytest.approx([-200.0, -0.1], rel=1e-12)
    assert r["input"] == pytest.approx([-400.0], rel=1e-12)
    assert r["parameter"] == pytest.approx([-200.0], rel=1e-12)
    assert r["after_exit"] == pytest.approx([-200.0], rel=1e-12)


# ---- the state machine


def test_calls_out_of_the_state_machines_order_are_refused(fmu_path):
    out = run(fmu_path, "out_of_order")
    r = out["result"]
    allowed = {"enter", "exit", "step"}
    assert {k for k, v in r.items() if v is True or v == ERROR} == set(r) - allowed
    assert all(r[k] == 0 for k in allowed)
    assert "doStep is not allowed when the FMU is instantiated (not yet initialized)" in out["log"]


def test_after_terminate_the_fmu_can_only_be_read_reset_or_freed(fmu_path):
    out = run(fmu_path, "after_terminate")
    r = out["result"]
    assert r["terminate"] == 0
    assert r["step"] == r["set_input"] == r["set_parameter"] == r["terminate_again"] == ERROR
    assert r["time"] == pytest.approx(1e-3, rel=1e-15) and r["torque_after"] == r["torque"]
    assert r["reset"] == 0 and r["initialize_after_reset"] == 0
    assert "doStep is not allowed when the FMU is terminated" in out["log"]


def test_a_communication_point_other_than_the_fmus_time_is_refused(fmu_path):
    out = run(fmu_path, "wrong_point")
    r = out["result"]
    assert r["first"] == 0 and r["wrong"] == ERROR and r["time_after_wrong"] == pytest.approx(0.01, rel=1e-15)
    assert r["right"] == 0 and r["time"] == pytest.approx(0.02, rel=1e-15)
    assert any("communication point 5 s is not the FMU's time 0.01 s" in line for line in out["log"])


# ---- values


def test_every_finite_value_is_accepted_and_no_other(fmu_path):
    out = run(fmu_path, "finite_values")
    r = out["result"]
    assert r["large"] == 0 and r["read"] == [1e301] and r["largest"] == 0
    assert r["nan"] == ERROR and r["inf"] == ERROR and r["voltage"] == [0.0]
    assert sum("values must be finite" in line for line in out["log"]) == 2


# ---- model structure


def test_each_outputs_dependencies_are_the_casadi_sparsity_and_the_binarys(fmu_path):
    md = read_model_description(str(fmu_path))
    declared = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert set(declared) == set(OUTPUT_NAMES)
    assert sum(not d for d in declared.values()) == 9
    for drive in DRIVES:
        assert declared[f"{drive}.torque"] == [f"{drive}.joint_angle", f"{drive}.joint_rate"]
        kinds = next(u.dependenciesKind for u in md.outputs if u.variable.name == f"{drive}.torque")
        assert kinds == ["fixed", "fixed"]  # -k and -d: parameters only
    # the binary agrees: an input changes, without a step, exactly the outputs declared on it
    changed = run(fmu_path, "direct_feedthrough")["result"]
    assert set(changed) == set(INPUT_NAMES)
    for name in INPUT_NAMES:
        assert sorted(changed[name]) == sorted(o for o, d in declared.items() if name in d), name


def test_each_initial_unknowns_dependencies_are_its_knowns(fmu_path):
    md = read_model_description(str(fmu_path))
    if md.fmiVersion == "2.0":
        initial = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    else:
        root = ElementTree.fromstring(zipfile.ZipFile(fmu_path).read("modelDescription.xml"))
        by_vr = {v.valueReference: v.name for v in md.modelVariables}
        initial = {
            by_vr[int(e.get("valueReference"))]: {by_vr[int(k)] for k in e.get("dependencies").split()}
            for e in root.iter("InitialUnknown")
        }
    assert initial["hip.torque"] == {
        "hip.gear_ratio",
        "hip.cable_ratio",
        "hip.stiffness",
        "hip.damping",
        "hip.joint_angle",
        "hip.joint_rate",
        "hip.motor_angle",
        "hip.motor_speed",
    }
    assert initial["ankle_2.motor_current"] == {"ankle_2.current"}
    assert initial["ankle_1.drive_rate"] == {"ankle.gear_ratio", "ankle.cable_ratio", "ankle_1.motor_speed"}


# ---- metadata


def test_fmpys_validator_finds_no_problem_even_in_the_names_and_the_structure(fmu_path):
    assert validate_fmu(str(fmu_path)) == []
    md = read_model_description(str(fmu_path))
    assert validate_model_description(md, validate_variable_names=True, validate_model_structure=True) == []


def _model_description_xml(fmu_path):
    return ElementTree.fromstring(zipfile.ZipFile(fmu_path).read("modelDescription.xml"))


def test_every_unit_has_its_base_units(fmu_path):
    root = _model_description_xml(fmu_path)
    units = {u.get("name"): u.find("BaseUnit") for u in root.iter("Unit")}
    assert len(units) == 13 and all(base is not None for base in units.values())
    assert {k: int(v) for k, v in units["N.m/A"].attrib.items()} == {"kg": 1, "m": 2, "s": -2, "A": -1}
    assert {k: int(v) for k, v in units["Ohm"].attrib.items()} == {"kg": 1, "m": 2, "s": -3, "A": -2}
    assert units["1"].attrib == {}


def test_base_units_of_the_unit_symbols():
    assert base_unit("N.m.s/rad") == {"kg": 1, "m": 2, "s": -1, "rad": -1}
    assert base_unit("kg.m2") == {"kg": 1, "m": 2}
    assert base_unit("V") == {"kg": 1, "m": 2, "s": -3, "A": -1}
    assert base_unit("1") == {}
    with pytest.raises(ValueError, match="unknown symbol 'furlong'"):
        base_unit("furlong/s")


def test_the_model_description_carries_the_projects_metadata(fmu_path):
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    md = read_model_description(str(fmu_path))
    assert md.version == project["version"] == "0.1.0"
    assert md.license == project["license"]["text"] == "MIT"
    assert md.author == project["authors"][0]["name"] and md.author in md.copyright
    assert md.generationDateAndTime.endswith("Z")
    by_name = {v.name: v for v in md.modelVariables}
    for drive in DRIVES:
        assert by_name[f"{drive}.voltage"].description.startswith(f"{drive.replace('_', ' ')}: commanded motor voltage")
    assert by_name["supply.voltage"].description.startswith("supply: supply voltage")


def test_the_same_sources_give_the_same_archive(tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    first = build_fmu(tmp_path / "a", fmi_version="3.0").read_bytes()
    second = build_fmu(tmp_path / "b", fmi_version="3.0")
    assert first == second.read_bytes()
    assert read_model_description(str(second)).generationDateAndTime == "2023-11-14T22:13:20Z"


def test_the_guid_changes_with_the_model_and_its_sources(tmp_path, monkeypatch):
    hardware = MetaHardware()
    guid = fmu_guid(hardware)
    assert fmu_guid(hardware) == guid
    assert fmu_guid(hardware, "3.0") != guid
    assert fmu_guid(MetaHardware.from_flat({"ankle.stiffness": 25.0})) != guid
    with monkeypatch.context() as m:
        m.setattr(writer, "MAX_STEP", 5e-4)
        assert fmu_guid(hardware) != guid
    with monkeypatch.context() as m:
        m.setattr(writer, "MAX_SUBSTEPS", 1000)
        assert fmu_guid(hardware) != guid
    sources = tmp_path / "c"
    sources.mkdir()
    for f in writer.C_SOURCES.iterdir():
        (sources / f.name).write_bytes(f.read_bytes())
    with (sources / "fmu_core.h").open("a") as f:
        f.write("/* a changed source */\n")
    monkeypatch.setattr(writer, "C_SOURCES", sources)
    assert fmu_guid(hardware) != guid
    # the generation time is not part of the model
    monkeypatch.setattr(writer, "C_SOURCES", HERE.parent.parent / "fmu" / "c")
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")
    assert fmu_guid(hardware) == guid


def test_the_readme_counts_the_parameters():
    assert f"the {len(MetaHardware().flat())} parameters can be changed" in (ROOT / "docs" / "hardware.md").read_text()


# ---- an independent master


def test_libcosim_computes_what_fmpy_computes(tmp_path):
    """The same FMI 2.0 FMU, start values and 1 ms steps under libcosim and under fmpy: a locked
    ankle at 0.05 rad driven at 2 V for 0.3 s, torque (a direct output) and current."""
    path = build_fmu(tmp_path, fmi_version="2.0")
    starts = {"ankle_1.voltage": 2.0, "ankle_1.joint_angle": 0.05}
    outputs = ["ankle_1.torque", "ankle_1.motor_current"]
    command = [
        sys.executable,
        str(HERE / "libcosim_master.py"),
        str(path),
        "0.3",
        "1e-3",
        *(f"{k}={v}" for k, v in starts.items()),
        "--",
        *outputs,
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, done.stderr[-3000:]
    cosim = json.loads(done.stdout.strip().splitlines()[-1])
    reference = simulate_fmu(str(path), stop_time=0.3, step_size=1e-3, start_values=starts, output=outputs)
    assert len(cosim["time"]) == 300
    assert np.allclose(cosim["time"], reference["time"][1:], rtol=0, atol=1e-12)
    for name in outputs:
        difference = np.max(np.abs(np.array(cosim[name]) - reference[name][1:]))
        assert difference < 1e-12, (name, difference)
    # and the run is not trivially zero: the SEA winds up against the locked joint
    assert reference["ankle_1.torque"][-1] > 2.0 and not math.isclose(
        reference["ankle_1.torque"][1], reference["ankle_1.torque"][-1]
    )


def test_libcosim_reports_the_fmus_error_for_a_parameter_out_of_range(tmp_path):
    """The FMU's logged error reaches the independent master, which stops (libcosim ends the
    process: an error in initialization is not returned to Python)."""
    path = build_fmu(tmp_path, fmi_version="2.0")
    command = [
        sys.executable,
        str(HERE / "libcosim_master.py"),
        str(path),
        "0.01",
        "1e-3",
        "hip.gear_ratio=-103",
        "--",
        "hip.torque",
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode != 0
    assert "parameter hip.gear_ratio must be a finite positive number, got -103" in done.stderr
