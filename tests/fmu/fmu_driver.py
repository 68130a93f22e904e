"""Drive the drives' FMU through fmpy's low-level FMI 2.0 or 3.0 slave, one scenario a process.

``python tests/fmu/fmu_driver.py FMU SCENARIO [ARG ...]`` runs the scenario and prints one JSON
object: each FMI call made with its status (0 OK ... 3 error), the messages the FMU logged and
the values the scenario read.  The tests run it in a subprocess with a timeout, so that a call
that crashes or hangs the FMU fails its own test and the suite goes on.
"""

from __future__ import annotations

import json
import math
import sys
from ctypes import byref

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException

STATUS_NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")


class Driver:
    """One instance of the FMU, whatever its FMI version; every call returns its status."""

    def __init__(self, path: str):
        self.md = read_model_description(path)
        self.version = self.md.fmiVersion
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.calls: list = []
        self.log: list = []
        self.start_time = 0.0
        directory = extract(path)
        identifier = self.md.coSimulation.modelIdentifier
        if self.version == "2.0":
            from fmpy import calloc, free
            from fmpy.fmi2 import (
                FMU2Slave,
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )
            from fmpy.logging import addLoggerProxy

            self.fmu = FMU2Slave(
                guid=self.md.guid, unzipDirectory=directory, modelIdentifier=identifier, instanceName="driver"
            )
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log2)
            self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(byref(self._callbacks))  # formats the variadic message in C
            self.fmu.instantiate(callbacks=self._callbacks)
        else:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(
                guid=self.md.guid, unzipDirectory=directory, modelIdentifier=identifier, instanceName="driver"
            )
            self.fmu.instantiate(logMessage=self._log3)
            self.vr["time"] = next(v.valueReference for v in self.md.modelVariables if v.causality == "independent")

    def _log2(self, env, name, status, category, message):
        self.log.append(message.decode())

    def _log3(self, env, status, category, message):
        self.log.append(message.decode())

    def call(self, name, function, *args):
        try:
            result = function(*args)
            status = 0
        except FMICallException as exc:
            result, status = None, exc.status
        self.calls.append([name, status])
        return status, result

    # the calls both versions share, by the FMI 2.0 sequence
    def setup(self, start=0.0):
        self.start_time = start
        if self.version == "2.0":
            return self.call("setupExperiment", self.fmu.setupExperiment, None, start)[0]
        return 0

    def enter(self):
        if self.version == "2.0":
            return self.call("enterInitializationMode", self.fmu.enterInitializationMode)[0]
        return self.call("enterInitializationMode", self.fmu.enterInitializationMode, None, self.start_time)[0]

    def exit(self):
        return self.call("exitInitializationMode", self.fmu.exitInitializationMode)[0]

    def initialize(self, **values):
        self.setup()
        if values:
            self.set(values)
        self.enter()
        return self.exit()

    def do_step(self, t, h):
        return self.call(f"doStep({t!r}, {h!r})", self.fmu.doStep, t, h)[0]

    def set(self, values: dict):
        refs = [self.vr[n] for n in values]
        setter = self.fmu.setReal if self.version == "2.0" else self.fmu.setFloat64
        return self.call(f"set({sorted(values)})", setter, refs, list(values.values()))[0]

    def get(self, names):
        getter = self.fmu.getReal if self.version == "2.0" else self.fmu.getFloat64
        status, values = self.call(f"get({list(names)})", getter, [self.vr[n] for n in names])
        return None if status else list(values)

    def time(self):
        if self.version == "2.0":
            from fmpy.fmi2 import fmi2LastSuccessfulTime

            return self.call("getRealStatus", self.fmu.getRealStatus, fmi2LastSuccessfulTime)[1]
        values = self.get(["time"])
        return None if values is None else values[0]

    def terminate(self):
        return self.call("terminate", self.fmu.terminate)[0]

    def reset(self):
        return self.call("reset", self.fmu.reset)[0]


def bad_step(d, h):
    d.initialize()
    status = d.do_step(0.0, float(h))
    return {"status": status, "time": d.time(), "then": d.do_step(0.0, 1e-3), "time_then": d.time()}


def zero_step(d):
    d.initialize(**{"ankle_1.voltage": 2.0})
    d.do_step(0.0, 1e-3)
    before = d.get(["ankle_1.torque", "ankle_1.motor_current"])
    status = d.do_step(1e-3, 0.0)
    return {
        "status": status,
        "time": d.time(),
        "before": before,
        "after": d.get(["ankle_1.torque", "ankle_1.motor_current"]),
    }


def long_step(d, h):
    import time

    d.initialize(**{"ankle_1.voltage": 2.0})
    tick = time.perf_counter()
    status = d.do_step(0.0, float(h))
    return {
        "status": status,
        "seconds": time.perf_counter() - tick,
        "time": d.time(),
        "values": d.get(["ankle_1.torque", "ankle_1.motor_current"]),
    }


def wrong_point(d):
    d.initialize()
    first = d.do_step(0.0, 0.01)
    wrong = d.do_step(5.0, 0.01)
    time_after_wrong = d.time()
    right = d.do_step(0.01, 0.01)
    return {"first": first, "wrong": wrong, "time_after_wrong": time_after_wrong, "right": right, "time": d.time()}


def after_terminate(d):
    d.initialize(**{"ankle_1.voltage": 2.0})
    d.do_step(0.0, 1e-3)
    out = {"terminate": d.terminate()}
    out["torque"] = d.get(["ankle_1.torque"])
    out["step"] = d.do_step(1e-3, 1e-3)
    out["set_input"] = d.set({"ankle_1.voltage": 1.0})
    out["set_parameter"] = d.set({"ankle.stiffness": 30.0})
    out["terminate_again"] = d.terminate()
    out["time"] = d.time()
    out["torque_after"] = d.get(["ankle_1.torque"])
    out["reset"] = d.reset()
    out["initialize_after_reset"] = d.initialize()
    return out


def out_of_order(d):
    output = next(v.name for v in d.md.modelVariables if v.causality == "output")
    out = {
        "step_before_initialization": d.do_step(0.0, 1e-3),
        "get_before_initialization": d.get([output]) is None,
        "exit_before_enter": d.exit(),
        "terminate_before_initialization": d.terminate(),
    }
    d.setup()
    out["enter"] = d.enter()
    out["enter_again"] = d.enter()
    out["step_in_initialization"] = d.do_step(0.0, 1e-3)
    out["exit"] = d.exit()
    out["exit_again"] = d.exit()
    out["enter_after_initialization"] = d.enter()
    if d.version == "2.0":
        out["setup_after_initialization"] = d.setup(1.0)
    else:
        out["enter_step_mode"] = d.call("enterStepMode", d.fmu.enterStepMode)[0]
    out["set_parameter_in_step_mode"] = d.set({"hip.stiffness": 1000.0})  # a parameter of every FMU here
    out["step"] = d.do_step(0.0, 1e-3)
    return out


def bad_parameter(d, name, value):
    d.setup()
    out = {"set": d.set({name: float(value)}), "enter": d.enter()}
    out["exit"] = d.exit()
    out["step"] = d.do_step(0.0, 1e-3)
    return out


def parameter_sweep(d, *probes):
    """Every parameter at every probe value, set before initialization: the exit's status."""
    out = {}
    for name in (v.name for v in d.md.modelVariables if v.causality == "parameter"):
        out[name] = {}
        for probe in probes:
            d.reset()
            d.setup()
            d.set({name: float(probe)})
            d.enter()
            out[name][probe] = d.exit()
    return out


def initial_outputs(d):
    """Outputs read in initialization mode follow the start states, inputs and parameters."""
    d.setup()
    d.set({"hip.motor_angle": -10.3})  # -0.1 rad at the joint (ratio 103)
    d.enter()
    out = {"start_state": d.get(["hip.torque", "hip.drive_angle"])}
    d.set({"hip.joint_angle": 0.1})
    out["input"] = d.get(["hip.torque"])
    d.set({"hip.stiffness": 1000.0})
    out["parameter"] = d.get(["hip.torque"])
    d.exit()
    out["after_exit"] = d.get(["hip.torque"])
    return out


def finite_values(d):
    """The FMU's last, second last and first inputs: huge values are accepted, NaN and infinity not."""
    inputs = [v.name for v in d.md.modelVariables if v.causality == "input"]
    d.initialize()
    out = {
        "large": d.set({inputs[-1]: 1e301}),
        "read": d.get([inputs[-1]]),
        "largest": d.set({inputs[-2]: -sys.float_info.max}),
        "nan": d.set({inputs[0]: math.nan}),
        "inf": d.set({inputs[0]: math.inf}),
        "voltage": d.get([inputs[0]]),
    }
    return out


def sample_steps(d, *steps):
    """A sampled FMU: each step's status and the FMU's time after it, from 0."""
    d.initialize()
    out, t = [], 0.0
    for h in map(float, steps):
        status = d.do_step(t, h)
        t = d.time()
        out.append([status, t])
    return out


def direct_feedthrough(d):
    """For each input: which outputs change, without a step, when it changes."""
    d.initialize()
    outputs = [v.name for v in d.md.modelVariables if v.causality == "output"]
    changed = {}
    for name in (v.name for v in d.md.modelVariables if v.causality == "input"):
        before = d.get(outputs)
        d.set({name: 0.3})
        after = d.get(outputs)
        d.set({name: 0.0})
        changed[name] = [o for o, a, b in zip(outputs, after, before) if a != b]
    return changed


SCENARIOS = {
    f.__name__: f
    for f in (
        bad_step,
        zero_step,
        long_step,
        wrong_point,
        after_terminate,
        out_of_order,
        bad_parameter,
        parameter_sweep,
        initial_outputs,
        finite_values,
        direct_feedthrough,
        sample_steps,
    )
}


def main(argv):
    path, scenario, *args = argv
    driver = Driver(path)
    result = SCENARIOS[scenario](driver, *args)
    print(json.dumps({"result": result, "calls": driver.calls, "log": driver.log}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
