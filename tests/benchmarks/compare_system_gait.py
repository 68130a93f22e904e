"""The whole virtual Meta as an SSP archive against co_simulate: heel strikes over STEPS steps.

    python tests/benchmarks/compare_system_gait.py [STEPS]

Builds the archive with the mechanics (``write_system(..., mechanics=True)``), walks STEPS
(default 20) steps from the designed gait's fixed point with ``co_simulate``, with the
archive's three FMUs in the in-house order on fmpy (``simulate_system(order="gauss-seidel")``)
and with libcosim (``from_ssp_file``, in ``tests/fmu/libcosim_system.py``), and prints each
master's heel strikes, their differences from co_simulate's and the mean step time (the table
of docs/fmi.md).
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from fmu.cosimulation import co_simulate
from fmu.export import build_fmu
from fmu.mechanics_fmu import designed_start, drive_start
from fmu.ssp import simulate_system, write_system

HERE = Path(__file__).resolve().parent


def strikes_of(stance, times):
    changes = np.nonzero(np.diff(stance))[0] + 1
    return np.r_[0.0, np.asarray(times)[changes]]


def main(steps: int = 20):
    walker, state = designed_start()
    with tempfile.TemporaryDirectory() as tmp:
        archive = write_system(Path(tmp) / "system", mechanics=True)
        reference = co_simulate(build_fmu(Path(tmp)), walker, state, steps=steps).heel_strikes
        n = round(reference[-1] / 1e-3) + 1500  # libcosim walks slower
        times = np.zeros(n)
        for k in range(1, n):  # co_simulate's clock: a sum of steps
            times[k] = times[k - 1] + 1e-3
        ordered = simulate_system(archive, {}, n, ["controller.stance"], order="gauss-seidel", times=times)
        starts = [f"drives.{k}={v!r}" for k, v in drive_start(walker, state).items()]
        command = [sys.executable, str(HERE.parent / "fmu" / "libcosim_system.py"), str(archive), "1e-3", str(n)]
        done = subprocess.run([*command, *starts, "--", "controller.stance"], capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(done.stderr[-3000:])
        cosim = json.loads(done.stdout.strip().splitlines()[-1])
    runs = {
        "co_simulate": reference,
        "in-house order (fmpy)": strikes_of(ordered["controller.stance"], times)[: steps + 1],
        "libcosim": strikes_of(cosim["controller.stance"], (np.arange(n) + 1) * 1e-3)[: steps + 1],
    }
    np.set_printoptions(linewidth=160, precision=3, suppress=True)
    for name, strikes in runs.items():
        k = min(len(strikes), len(reference))
        print(f"{name}: mean step time {np.diff(strikes).mean():.4f} s")
        print("  heel strikes", strikes)
        print("  minus co_simulate's", strikes[:k] - reference[:k])


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
