"""Why the SSP system follows co_simulate to the millisecond for about ten steps and not twenty.

The archive's FMUs in the in-house order first differ from co_simulate by rounding (the C
mechanics stand in for numpy's LAPACK in the first millisecond's contact change, 5e-15 in a
rate). co_simulate does the same to itself: started 1e-12 rad off its fixed point it keeps
its heel strikes, no reading of its sensors changes, and the difference grows and turns
over every step, until a reading flips (about ten steps on from a rounding difference) and
a heel strike moves by a sample. docs/fmi.md's system table rests on this.
"""

import numpy as np

from fmu.cosimulation import co_simulate
from hardware.controller import SAMPLE_STATE, ControllerParameters, MetaController
from hardware.parameters import MetaHardware
from symbolic.fixed_point import fixed_point

STEPS = 4
#: the start's offset from the fixed point [rad]: a rounding difference. The fourth step's heel
#: strike is marginal on these numbers (OpenBLAS's Haswell kernels, tests/conftest.py, each event
#: located on its part): started 1e-13 off, the walker lands 3 ms earlier there (3.209 s against
#: 3.212 s), started 1e-12 off it does not, and on the SkylakeX kernels neither did
NUDGE = 1e-12


def _walk(drives_fmu, walker, state):
    trace = []
    result = co_simulate(drives_fmu, walker, state, steps=STEPS, trace=trace)
    assert result.fall is None
    return result, np.array([x for _, x, *_ in trace])


def _readings(ctrl, inputs):
    """The quantized numbers the controller reads per sample: the six leg links' encoders and
    rates, the drives' encoders (the inputs of the controller's FMU but the drives' rates)."""
    rows = []
    for x in inputs:
        q, qd = ctrl.read(x[1:10], x[10:19])
        rows.append(np.r_[q[3:9], qd[3:9], ctrl.read_drives(x[25:28])])
    return np.array(rows)


def test_a_difference_below_the_sensors_resolution_grows_and_turns_over_every_step(walker, drives_fmu):
    """Below the encoders' resolution no reading of the controller changes (it sees the
    difference in the drives' rates alone, which damp the motors): the walker and its drives
    then run on nearly the same commands, and the gait's step-to-step multiplier there is
    about -6 (a difference grows 4 to 8 times a step and changes sign each step: the limp's
    two-step period). So a rounding difference is not damped: it reaches a resolution after
    about ten steps, and the gaits part by a sample."""
    state = fixed_point(walker).state
    nudged = np.array(state, dtype=float)
    nudged[0] += NUDGE  # theta, the stance leg's angle [rad]
    reference, start = _walk(drives_fmu, walker, state)
    other, moved = _walk(drives_fmu, walker, nudged)
    assert np.array_equal(other.heel_strikes, reference.heel_strikes)
    ctrl = MetaController(walker.control, MetaHardware(), ControllerParameters())
    n = min(len(start), len(moved))
    assert np.array_equal(_readings(ctrl, start[:n]), _readings(ctrl, moved[:n]))
    at = [round(t / 1e-3) for t in reference.heel_strikes[1:]]
    # the state at each heel strike; the hip's place along the floor is a neutral direction
    difference = moved[at][:, SAMPLE_STATE][:, 1:] - start[at][:, SAMPLE_STATE][:, 1:]
    size = np.linalg.norm(difference, axis=1)
    turn = np.sum(difference[1:] * difference[:-1], axis=1) / (size[1:] * size[:-1])
    # measured (a 1e-12 nudge, SkylakeX kernels): 1.2e-8 at the first heel strike, then 6.9, 4.6
    # and 8.1 times a step (3e-6 at the fourth, the readings still the same); cosines -0.85,
    # -0.96, -0.95 between steps
    assert np.all(size[1:] / size[:-1] > 3.0), size
    assert np.all(turn < -0.8), turn
    # the limp: long and short steps alternate
    steps = reference.step_times
    assert np.all(np.sign(np.diff(steps)) == [1, -1, 1][: len(steps) - 1]), steps
