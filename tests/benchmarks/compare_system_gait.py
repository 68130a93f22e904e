"""The whole virtual Meta as an SSP archive against co_simulate: heel strikes over STEPS steps.

    python tests/benchmarks/compare_system_gait.py [STEPS]

Builds the archive with the mechanics (``write_system(..., mechanics=True)``), walks STEPS
(default 20) steps from the designed gait's fixed point with ``co_simulate``, with the
archive's three FMUs in the in-house order on fmpy (``simulate_system(order="gauss-seidel")``)
and with libcosim (``from_ssp_file``, in ``tests/fmu/libcosim_system.py``), and prints each
master's heel strikes, their differences from co_simulate's, the mean step time, the mean
difference of successive steps and how often the long step changes legs (the limp; the table
of docs/fmi.md).

Then why the in-house order parts from co_simulate: the first sample where the mechanics'
states differ and by how much, and per step the state difference at its heel strike and the
samples where a reading of the sensors differs; and co_simulate itself started one ulp off
its fixed point in each angle and rate, which parts from co_simulate the same way.
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from fmu.cosimulation import co_simulate
from fmu.export import build_fmu
from fmu.mechanics_fmu import STATES, designed_start, drive_start
from fmu.ssp import simulate_system, write_system
from hardware.controller import SAMPLE_STATE, ControllerParameters, MetaController
from hardware.parameters import MetaHardware

HERE = Path(__file__).resolve().parent
#: the mechanics' state (q, qd) in the FMU's names
STATE = [f"mechanics.state.{name}" for name, *_ in STATES[:18]]
DRIVE_ANGLES = [f"drives.{d}.drive_angle" for d in ("hip", "ankle_1", "ankle_2")]


def strikes_of(stance, times):
    changes = np.nonzero(np.diff(stance))[0] + 1
    return np.r_[0.0, np.asarray(times)[changes]]


def readings(ctrl, states, drive_angles):
    """What the controller FMU reads per sample: the six leg links' encoders and rates, the drives'
    encoders (quantized; the drives' rates it reads are not)."""
    rows = []
    for x, drives in zip(states, drive_angles):
        q, qd = ctrl.read(x[:9], x[9:])
        rows.append(np.r_[q[3:9], qd[3:9], ctrl.read_drives(drives)])
    return np.array(rows)


def parting(strikes, times, states, other, ctrl, drives, other_drives):
    """Per step ``(heel strike [s], |state difference| there, samples with a reading that differs)``
    of two runs' states per sample (the hip's place along the floor left out: it is neutral)."""
    n = min(len(states), len(other))
    difference = np.abs(states[:n, 1:] - other[:n, 1:]).max(axis=1)
    differs = (readings(ctrl, states[:n], drives[:n]) != readings(ctrl, other[:n], other_drives[:n])).any(axis=1)
    rows = []
    for a, b in zip(strikes[:-1], strikes[1:]):
        k, m = round(a / 1e-3), slice(round(a / 1e-3), min(round(b / 1e-3), n))
        if k < n:
            rows.append((a, difference[k], int(differs[m].sum())))
    return difference, rows


def summary(name, strikes, reference):
    k = min(len(strikes), len(reference))
    steps = np.diff(strikes)
    # the limp: successive steps' difference, whichever leg takes the long step, and how often
    # the long step changes legs (two long or two short steps in a row)
    limp, turns = np.abs(np.diff(steps)).mean(), np.sign(np.diff(steps))
    changes = int(np.sum(turns[1:] == turns[:-1]))
    print(
        f"{name}: mean step time {steps.mean():.4f} s, successive steps {limp:.4f} s apart on average,"
        f" the long step changing legs {changes} times"
    )
    print("  heel strikes", strikes)
    print("  minus co_simulate's", strikes[:k] - reference[:k])


def main(steps: int = 20):
    walker, state = designed_start()
    ctrl = MetaController(walker.control, MetaHardware(), ControllerParameters())
    with tempfile.TemporaryDirectory() as tmp:
        archive = write_system(Path(tmp) / "system", mechanics=True)
        drives_fmu = build_fmu(Path(tmp))
        trace = []
        reference = co_simulate(drives_fmu, walker, state, steps=steps, trace=trace).heel_strikes
        n = round(reference[-1] / 1e-3) + 1500  # libcosim walks slower
        times = np.zeros(n)
        for k in range(1, n):  # co_simulate's clock: a sum of steps
            times[k] = times[k - 1] + 1e-3
        ordered = simulate_system(
            archive, {}, n, ["controller.stance", *STATE, *DRIVE_ANGLES], order="gauss-seidel", times=times
        )
        starts = [f"drives.{k}={v!r}" for k, v in drive_start(walker, state).items()]
        command = [sys.executable, str(HERE.parent / "fmu" / "libcosim_system.py"), str(archive), "1e-3", str(n)]
        done = subprocess.run([*command, *starts, "--", "controller.stance"], capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(done.stderr[-3000:])
        cosim = json.loads(done.stdout.strip().splitlines()[-1])
        nudged = {}
        for i, name in enumerate(walker.state_names[:3]):  # theta, phi, thetadot
            start = np.array(state, dtype=float)
            start[i] = np.nextafter(start[i], np.inf)
            nudged[name] = co_simulate(drives_fmu, walker, start, steps=steps).heel_strikes
    runs = {
        "co_simulate": reference,
        "in-house order (fmpy)": strikes_of(ordered["controller.stance"], times)[: steps + 1],
        "libcosim": strikes_of(cosim["controller.stance"], (np.arange(n) + 1) * 1e-3)[: steps + 1],
    }
    np.set_printoptions(linewidth=160, precision=3, suppress=True)
    for name, strikes in runs.items():
        summary(name, strikes, reference)
    for name, strikes in nudged.items():
        summary(f"co_simulate, {name} one ulp off", strikes, reference)

    # where the in-house order parts from co_simulate
    mine = np.array([x[SAMPLE_STATE] for _, x, *_ in trace])
    drives = np.array([x[25:28] for _, x, *_ in trace])
    theirs = np.column_stack([ordered[name] for name in STATE])
    their_drives = np.column_stack([ordered[name] for name in DRIVE_ANGLES])
    difference, rows = parting(reference, times, mine, theirs, ctrl, drives, their_drives)
    first = int(np.argmax(difference > 0))
    print(f"in-house order: the mechanics' state first differs at sample {first} ({difference[first]:.1e})")
    print("  heel strike [s]   state difference there   samples with a reading differing in the step")
    for a, size, count in rows:
        print(f"  {a:8.3f}   {size:10.1e}   {count:6d}")
    growth = [b[1] / a[1] for a, b in zip(rows[1:], rows[2:]) if a[1] > 0 and a[2] == 0 and b[2] == 0]
    if growth:
        print(f"  growth per step while no reading differs: {np.round(growth, 1)}")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
