"""Run an SSP archive under libcosim (libcosimpy) as written, nothing overridden.

``python tests/fmu/libcosim_system.py SSP STEP STEPS [instance.NAME=VALUE ...] -- OUTPUT ...``
loads the system (``CosimExecution.from_ssp_file``), sets the start values given (libcosim
applies a parameter set's values to parameters and inputs only: a component's start state is
set here), takes up to STEPS communication steps of STEP [s] and reads the outputs
(``instance.variable``) after each.  It prints one JSON object: each output's
values, and ``stopped``, the step at which libcosim stopped (None if it ran them all).
libcosim ends the process on some errors, hence a process of its own.
"""

from __future__ import annotations

import json
import sys


def main(argv):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    path, step, steps, *rest = argv
    split = rest.index("--")
    starts = dict(item.split("=") for item in rest[:split])
    outputs = rest[split + 1 :]
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(path, step_size=round(float(step) * 1e9))
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = {}
    for instance, k in index.items():
        for v in execution.slave_variables(k):
            refs[f"{instance}.{v.name.decode()}"] = (k, v.reference)
    for name, value in starts.items():
        k, ref = refs[name]
        if not execution.real_initial_value(k, ref, float(value)):
            raise RuntimeError(f"libcosim refused the start value {name}={value}")
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    result, stopped = {name: [] for name in outputs}, None
    for n in range(int(steps)):
        if not execution.step():
            stopped = n
            break
        for name in outputs:
            k, ref = refs[name]
            result[name].append(observer.last_real_values(k, [ref])[0])
    print(json.dumps({**result, "stopped": stopped}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
