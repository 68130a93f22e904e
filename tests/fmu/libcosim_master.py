"""Run the drives' FMI 2.0 FMU under libcosim (libcosimpy), an independent master.

``python tests/fmu/libcosim_master.py FMU STOP STEP NAME=VALUE ... -- OUTPUT ...`` sets the
start values, simulates from 0 to STOP [s] at the communication step STEP [s] and prints one
JSON object: the sample times [s] after each step and each output's samples.  The tests compare it with fmpy.
"""

from __future__ import annotations

import json
import sys


def main(argv):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    path, stop, step, *rest = argv
    split = rest.index("--")
    starts = dict(item.split("=") for item in rest[:split])
    outputs = rest[split + 1 :]
    log_output_level(CosimLogLevel.WARNING)
    nanoseconds = round(float(step) * 1e9)  # libcosim's time is an integer count of ns
    steps = round(float(stop) / float(step))
    execution = CosimExecution.from_step_size(step_size=nanoseconds)
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name="drives"))
    vr = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    for name, value in starts.items():
        if not execution.real_initial_value(index, vr[name], float(value)):
            raise RuntimeError(f"libcosim refused the start value {name}={value}")
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    for name in outputs:
        observer.start_time_series(index, vr[name], CosimVariableType.REAL)
    if not execution.simulate_until(target_time=steps * nanoseconds):
        raise RuntimeError(f"libcosim stopped: {execution.status()}")
    result = {}
    for name in outputs:
        # from step 1: libcosimpy trims its sample buffers by counting step numbers of 0, so the
        # sample of step 0 would cost the last one
        times, _, values = observer.time_series_real_samples(index, vr[name], from_step=1, sample_count=steps)
        result["time"] = [t * 1e-9 for t in times]
        result[name] = values
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
