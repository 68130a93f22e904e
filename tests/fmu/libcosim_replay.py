"""Run an FMI 2.0 FMU or an SSP archive under libcosim (libcosimpy), inputs fed from a trace.

``python tests/fmu/libcosim_replay.py FMU_OR_SSP STEP TRACE.npz OUTPUT ...`` loads one FMU (as
the instance ``controller``) or the system of an ``.ssp`` archive
(``CosimExecution.from_ssp_file``), and per communication step overrides the trace's inputs
(``TRACE.npz``: ``names``, each ``instance.variable``, and ``inputs``, one row per step), takes
the step, and reads the outputs (``instance.variable``) after it.  It prints one JSON object:
each output's values after each step.  The tests compare it with fmpy; libcosim ends the
process on some errors, hence a process of its own.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main(argv):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    path, step, trace_path, *outputs = argv
    log_output_level(CosimLogLevel.WARNING)
    nanoseconds = round(float(step) * 1e9)  # libcosim's time is an integer count of ns
    if path.endswith(".ssp"):
        execution = CosimExecution.from_ssp_file(path, step_size=nanoseconds)
    else:
        execution = CosimExecution.from_step_size(step_size=nanoseconds)
        execution.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name="controller"))
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = {}
    for instance, k in index.items():
        for v in execution.slave_variables(k):
            refs[f"{instance}.{v.name.decode()}"] = (k, v.reference)
    trace = np.load(trace_path)
    names, inputs = [str(n) for n in trace["names"]], trace["inputs"]
    manipulator = CosimManipulator.create_override()
    execution.add_manipulator(manipulator)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    by_slave: dict = {}
    for column, name in enumerate(names):
        k, ref = refs[name]
        by_slave.setdefault(k, ([], []))
        by_slave[k][0].append(ref)
        by_slave[k][1].append(column)
    result = {name: [] for name in outputs}
    for row in inputs:
        for k, (vrs, columns) in by_slave.items():
            manipulator.slave_real_values(k, vrs, [float(row[c]) for c in columns])
        if not execution.step():
            raise RuntimeError(f"libcosim stopped: {execution.status()}")
        for name in outputs:
            k, ref = refs[name]
            result[name].append(observer.last_real_values(k, [ref])[0])
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
