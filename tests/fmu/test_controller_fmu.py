"""Meta's controller as an FMU: valid, conforming, and the in-house controller's numbers.

The agreement is checked on a recorded trace of the virtual Meta (three steps of
``co_simulate``): fed what the in-house controller read, the FMU commands what it commanded.
"""

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu, validate_model_description

from fmu.controller_fmu import (
    CONSISTENCY,
    INPUTS,
    OUTPUTS,
    PARAMETERS,
    controller_spec,
    fmu_replay,
    from_values,
    parameter_values,
    replay,
    trace_inputs,
)
from fmu.export import spec_guid

HERE = Path(__file__).parent
TIMEOUT = 60
ERROR = 3
VOLTAGES = ("hip.voltage", "ankle_1.voltage", "ankle_2.voltage")


def run(fmu_path, scenario, *args):
    command = [sys.executable, str(HERE / "fmu_driver.py"), str(fmu_path), scenario, *map(str, args)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, f"{scenario} {args}: the process ended with {done.returncode}\n{done.stderr[-3000:]}"
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(params=["2.0", "3.0"])
def controller_fmu(request, controller_fmus):
    return controller_fmus[request.param]


def test_fmpys_validator_finds_no_problem_and_every_variable_has_a_unit(controller_fmu):
    assert validate_fmu(str(controller_fmu)) == []
    md = read_model_description(str(controller_fmu))
    assert validate_model_description(md, validate_variable_names=True, validate_model_structure=True) == []
    by_causality = {}
    for v in md.modelVariables:
        by_causality.setdefault(v.causality, []).append(v.name)
    assert by_causality["input"] == [n for n, *_ in INPUTS] and by_causality["output"] == [n for n, *_ in OUTPUTS]
    assert len(by_causality["parameter"]) == len(PARAMETERS) == 35
    assert all(v.unit and v.description for v in md.modelVariables if v.causality != "independent")
    root = ElementTree.fromstring(zipfile.ZipFile(controller_fmu).read("modelDescription.xml"))
    units = {u.get("name"): u.find("BaseUnit") for u in root.iter("Unit")}
    assert {k: int(v) for k, v in units["V.s/rad"].attrib.items()} == {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}
    assert md.version == "0.1.0" and md.license == "MIT" and md.generationDateAndTime.endswith("Z")


def test_the_outputs_dependencies_are_the_expressions(controller_fmus):
    md = read_model_description(str(controller_fmus["2.0"]))
    declared = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    # a motor loop reads its drive; the phase logic reads the legs and switches, never a drive
    assert {"hip.drive_angle", "hip.drive_rate", "heel_2.contact", "knee_1.latched"} <= declared["hip.voltage"]
    assert "ankle_1.drive_angle" not in declared["hip.voltage"]
    switches = {"heel_1.contact", "heel_2.contact", "knee_1.latched", "knee_2.latched"}
    # the stance changes on the switches alone; the swing starts on the ankles' readings
    assert declared["stance"] == switches
    assert declared["phase"] == switches | {f"{x}.angle" for x in ("lower_leg_1", "foot_1", "lower_leg_2", "foot_2")}


def test_the_fmu_reproduces_the_in_house_controller_bit_for_bit(controller_fmu, recorded_trace, walker):
    """Every sample's three voltages are the in-house controller's, to the bit, and so are the
    samples where the swing starts and the heel strikes."""
    trace, result = recorded_trace
    recorded = np.array([inputs[:3] for _, _, inputs, *_ in trace])
    reference = replay(trace, walker.control)
    assert np.array_equal(reference["voltages"], recorded)
    times, inputs = trace_inputs(trace)
    out = fmu_replay(controller_fmu, times, inputs, 1e-3)
    voltages = np.column_stack([out[n] for n in VOLTAGES])
    assert np.array_equal(voltages, recorded), np.max(np.abs(voltages - recorded))
    assert np.array_equal(out["stance"], reference["stance"]) and np.array_equal(out["phase"], reference["phase"])
    # three push-offs, swings and heel strikes, at the in-house heel strikes
    changes = np.flatnonzero(np.diff(out["stance"])) + 1
    assert np.allclose(times[changes], result.heel_strikes[1:], rtol=0, atol=1e-12) and len(changes) == 3
    assert len(np.flatnonzero(np.diff(out["phase"]))) == 6
    assert np.max(np.abs(voltages)) > 10.0
    # the swing knee's latch is released exactly in the swings
    swing_1 = (out["phase"] == 2) & (out["stance"] == 2)
    assert np.array_equal(out["knee_1.release"] == 1, swing_1) and swing_1.any()


def test_other_parameters_too_exact_readings_and_other_gains(controller_fmus, recorded_trace, walker):
    """The same trace with unquantized readings, other loop gains and another push-off, set as
    the FMU's start values and in the Python objects: still the in-house numbers to the bit."""
    trace, _ = recorded_trace
    changes = {"sensors.quantize": 0.0, "gains.hip": 500.0, "gains.damping": 4.0, "control.push_off_torque": 2.5}
    control, hardware, parameters = from_values(changes, walker.control)
    reference = replay(trace, control, hardware, parameters)
    times, inputs = trace_inputs(trace)
    out = fmu_replay(controller_fmus["2.0"], times, inputs, 1e-3, start_values=changes)
    assert np.array_equal(np.column_stack([out[n] for n in VOLTAGES]), reference["voltages"])
    assert np.array_equal(out["phase"], reference["phase"])
    recorded = np.array([fmu_inputs[:3] for _, _, fmu_inputs, *_ in trace])
    assert not np.array_equal(reference["voltages"], recorded)


def test_libcosim_runs_the_controller_as_fmpy_does(controller_fmus, recorded_trace, tmp_path):
    """The FMI 2.0 FMU under libcosim, the trace's inputs overridden every step, outputs read
    after each step; fmpy in the same order and at libcosim's times (integer nanoseconds, a
    step the difference of its ends in seconds): the same numbers to the bit."""
    trace, _ = recorded_trace
    _, inputs = trace_inputs(trace)
    inputs = inputs[:1000]
    np.savez(tmp_path / "trace.npz", names=np.array([f"controller.{n}" for n, *_ in INPUTS]), inputs=inputs)
    outputs = [f"controller.{n}" for n in (*VOLTAGES, "phase")]
    command = [sys.executable, str(HERE / "libcosim_replay.py"), str(controller_fmus["2.0"]), "1e-3"]
    done = subprocess.run(
        [*command, str(tmp_path / "trace.npz"), *outputs], capture_output=True, text=True, timeout=TIMEOUT
    )
    assert done.returncode == 0, done.stderr[-3000:]
    cosim = json.loads(done.stdout.strip().splitlines()[-1])
    ends = np.arange(len(inputs) + 1) * 1_000_000 / 1e9
    reference = fmu_replay(controller_fmus["2.0"], ends[:-1], inputs, np.diff(ends), read_first=False)
    for name in outputs:
        assert np.array_equal(cosim[name], reference[name.partition(".")[2]]), name
    assert set(cosim["controller.phase"]) == {1.0, 2.0}


# ---- the FMI rules, each sequence in its own process


@pytest.mark.parametrize("step, message", [("nan", "finite"), ("-1e-3", "not negative"), ("1e16", "longer than")])
def test_a_step_that_is_not_finite_and_positive_is_refused(controller_fmu, step, message):
    out = run(controller_fmu, "bad_step", step)
    assert out["result"]["status"] == ERROR and out["result"]["then"] == 0
    assert any(message in line for line in out["log"]), out["log"]


def test_a_step_is_a_whole_number_of_samples(controller_fmu):
    out = run(controller_fmu, "sample_steps", 1e-3, 5e-3, 1.5e-3, 0.0, 1e-3)
    statuses = [s for s, _ in out["result"]]
    assert statuses == [0, 0, ERROR, 0, 0]
    assert out["result"][-1][1] == pytest.approx(7e-3, rel=1e-12)
    assert any("not a whole number of samples of 0.001" in line for line in out["log"]), out["log"]


def test_calls_out_of_order_and_a_wrong_communication_point_are_refused(controller_fmu):
    out = run(controller_fmu, "out_of_order")
    r = out["result"]
    allowed = {"enter", "exit", "step"}
    assert {k for k, v in r.items() if v is True or v == ERROR} == set(r) - allowed
    assert all(r[k] == 0 for k in allowed)
    wrong = run(controller_fmu, "wrong_point")
    assert wrong["result"]["wrong"] == ERROR and wrong["result"]["right"] == 0  # 10 ms steps: 10 samples
    assert wrong["result"]["first"] == 0


def test_every_finite_input_is_accepted_and_no_other(controller_fmu):
    out = run(controller_fmu, "finite_values")
    r = out["result"]
    assert r["large"] == 0 and r["read"] == [1e301] and r["largest"] == 0
    assert r["nan"] == ERROR and r["inf"] == ERROR and r["voltage"] == [0.0]
    assert sum("values must be finite" in line for line in out["log"]) == 2


def test_an_input_changes_only_the_outputs_declared_on_it(controller_fmus):
    """Without a step: a drive's encoder moves its own voltage, and nothing changes that the
    model description does not declare."""
    md = read_model_description(str(controller_fmus["2.0"]))
    declared = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    changed = run(controller_fmus["2.0"], "direct_feedthrough")["result"]
    for name, outputs in changed.items():
        assert all(name in declared[o] for o in outputs), name
    # ankle 2 pushes off at the supply's limit, which a moved encoder leaves where it is
    for drive in ("hip", "ankle_1"):
        assert changed[f"{drive}.drive_angle"] == [f"{drive}.voltage"]
    assert changed["ankle_2.drive_angle"] == []


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("control.knot_fraction", 1.25, "parameter control.knot_fraction must be a number in (0, 1), got 1.25"),
        ("control.step_time", -0.75, "parameter control.step_time must be a finite positive number, got -0.75"),
        ("sensors.quantize", 0.5, "parameter sensors.quantize must be 0 (exact readings) or 1 (quantized), got 0.5"),
        ("gains.hip", -1.0, "parameter gains.hip must be a finite non-negative number, got -1"),
        ("control.extra_knot_time", 0.85, CONSISTENCY),
    ],
)
def test_a_bad_parameter_is_named_at_the_end_of_initialization(controller_fmu, name, value, message):
    out = run(controller_fmu, "bad_parameter", name, value)
    r = out["result"]
    assert r["set"] == 0 and r["enter"] == 0 and r["exit"] == ERROR and r["step"] == ERROR
    assert message in out["log"], out["log"]
    with pytest.raises(ValueError):
        from_values({name: value})


PROBES = (-1.0, 0.0, 0.5, 0.85, 1.0, 1.5, 1e301)


def test_the_fmus_parameter_checks_are_the_python_rules(controller_fmus, walker):
    """Every parameter at every probe: the FMU accepts exactly what the Python objects accept
    (RealisticControl, ControllerParameters, MetaHardware)."""
    table = run(controller_fmus["2.0"], "parameter_sweep", *PROBES)["result"]
    assert set(table) == {p.name for p in PARAMETERS}
    rejected = 0
    for name, statuses in table.items():
        for probe in PROBES:
            try:
                from_values({name: probe}, walker.control)
                python_accepts = True
            except ValueError:
                python_accepts = False
            assert (statuses[str(probe)] == 0) == python_accepts, (name, probe)
            rejected += not python_accepts
    assert rejected > 50


def test_the_guid_changes_with_the_parameters(walker):
    spec = controller_spec(walker.control)
    guid = spec_guid(spec)
    assert spec_guid(controller_spec(walker.control)) == guid and spec_guid(spec, "3.0") != guid
    from dataclasses import replace

    assert spec_guid(controller_spec(replace(walker.control, push_off_torque=3.5))) != guid


def test_the_parameters_round_trip(walker):
    values = parameter_values(walker.control)
    control, hardware, parameters = from_values(values, walker.control)
    assert control == walker.control and parameter_values(control, hardware, parameters) == values
    assert math.isclose(values["ankle.stiffness"], 20.0)
