"""Meta's controller: the compiled sample against the numpy methods it stands for."""

import casadi as ca
import numpy as np

from hardware.controller import (
    SAMPLE_INPUTS,
    SAMPLE_READ_Q,
    SAMPLE_READ_QD,
    SAMPLE_TRAILING_ANKLE,
    ControllerParameters,
    MetaController,
    SensorParameters,
    _rint,
    joint_angles,
)
from hardware.parameters import MetaHardware
from symbolic.compiled import CompiledFunction
from symbolic.realistic_walker import RealisticSetup, designed_walker, swing_parameters


def test_the_compiled_sample_is_the_controller_methods_bit_for_bit():
    """The controller's compiled sample gives the numbers of read, read_drives,
    desired_torques and voltages exactly, for both stances, quantized or not, in the
    push-off and the swing, with voltages inside and at the supply's limits."""
    walker = designed_walker(RealisticSetup(retraction_speed=-0.45))
    rng = np.random.default_rng(3)
    for quantize in (True, False):
        ctrl = MetaController(
            walker.control, MetaHardware(), ControllerParameters(sensors=SensorParameters(quantize=quantize))
        )
        for trial in range(400):
            ctrl.stance = "AB"[trial % 2]
            ctrl.heel_strike_time = rng.uniform(0.0, 5.0)
            if trial % 3 == 0:
                ctrl.law = swing_parameters(walker.control, 0.3 * rng.normal(), rng.normal(), rng.uniform(0.1, 0.4))
            scale = 0.05 if trial % 4 else 1.0  # small errors (unclipped voltages) and large ones
            q, qd, y = scale * rng.normal(size=9), scale * rng.normal(size=9), scale * rng.normal(size=12)
            if trial % 5 == 0:  # a hip at zero, readings at zero
                q[3], q[4], qd[2] = q[6], 0.0, 0.0
            t = ctrl.heel_strike_time + rng.uniform(0.0, 0.8)
            out = ctrl.sample(t, q, qd, y).copy()
            q_read, qd_read = ctrl.read(q, qd)
            angles_read, rates_read = joint_angles(q_read, qd_read)
            volts = ctrl.voltages(
                ctrl.desired_torques(t, q_read, qd_read), angles_read, rates_read, ctrl.read_drives(y[6:9]), y[9:12]
            )
            labelled = ctrl._labelled(q_read)
            expected = np.concatenate([volts, *joint_angles(q, qd)])
            for got, want in (
                (out[SAMPLE_INPUTS], expected),
                (out[SAMPLE_READ_Q], q_read),
                (out[SAMPLE_READ_QD], qd_read),
                (out[[SAMPLE_TRAILING_ANKLE]], [labelled[8] - labelled[7]]),
            ):
                assert np.array_equal(np.asarray(got).view(np.int64), np.asarray(want, dtype=float).view(np.int64))


def test_the_compiled_rounding_is_numpys_rint():
    """Halves to even, the sign kept (also of a zero), integers and large values unchanged."""
    x = ca.SX.sym("x")
    rounded = CompiledFunction(ca.Function("rint_check", [x], [_rint(x)]))
    noise = 50 * np.random.default_rng(0).normal(size=200)
    values = np.concatenate(
        [
            np.arange(-6, 6) + 0.5,
            np.arange(-3.0, 4.0),
            noise,
            [-0.0, -0.3, 0.49999999999999994, -0.49999999999999994, 2.0**52 + 1, 1e300],
        ]
    )
    got = np.array([rounded(v)[0] for v in values])
    assert np.array_equal(got.view(np.int64), np.rint(values).view(np.int64))
