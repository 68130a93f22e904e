"""The exact Jacobian of the realistic walker's step map against central differences."""

import pickle
from dataclasses import replace

import numpy as np
import pytest

from linsys.floquet import floquet_analysis
from linsys.gait_sensitivity import gait_sensitivity_norm
from linsys.step_to_step import step_to_step_system
from symbolic.fixed_point import fixed_point
from symbolic.realistic_walker import RealisticSetup, designed_walker

#: |exact - differences| <= TOLERANCE max(1, |differences|): the differences' own error.  The
#: map is accurate to about 1e-11 (events located to 1e-12 s), so a Richardson-extrapolated
#: central difference with steps 1e-5 and 2e-5 carries about 1e-11 / 1e-5 = 1e-6 of rounding
#: (measured up to 3.5e-6 at the states below); its truncation error (the step to the fourth
#: power) is far below that.
TOLERANCE = 2e-5
STEP = 1e-5


def richardson(walker, v, h):
    """Fourth-order central differences of the step's values in ``(v, h)``."""
    base = np.append(v, h)

    def central(i, e):
        up, down = base.copy(), base.copy()
        up[i] += e
        down[i] -= e
        return (walker.step(up[:-1], up[-1]).values - walker.step(down[:-1], down[-1]).values) / (2 * e)

    return np.column_stack([(4 * central(i, STEP) - central(i, 2 * STEP)) / 3 for i in range(len(base))])


@pytest.fixture(scope="module")
def designed():
    walker = designed_walker(RealisticSetup(retraction_speed=-0.5))
    walker.jacobian_method = "exact"
    return walker


@pytest.fixture(scope="module")
def gait(designed):
    return fixed_point(designed)


@pytest.mark.parametrize(
    "offset, h",
    [
        # the nominal gait, on its own floor: the trailing floor is the landing floor (to 1e-20
        # m), so the swing foot's change of floor is located where it has already cleared it
        ((0.0,) * 6, None),
        ((0.01, -0.01, 0.05, 0.05, 0.05, 0.002), 0.003),  # a step down after a raised trailing floor
        ((-0.005, 0.01, -0.05, 0.02, 0.0, -0.001), -0.001),  # a step up
    ],
)
def test_the_exact_jacobian_agrees_with_central_differences(designed, gait, offset, h):
    v = gait.state + np.array(offset)
    exact = designed.step(v, h or 0.0, jacobian=True)
    reference = richardson(designed, v, h or 0.0)
    assert exact.jacobian.shape == reference.shape == (len(exact.values), 7)
    error = np.abs(exact.jacobian - reference) / np.maximum(1.0, np.abs(reference))
    assert error.max() < TOLERANCE
    # the values themselves are those of the step without its trace, and the Jacobian is the
    # exact one, not the differences' it falls back to
    designed.jacobian_method = "differences"
    try:
        differences = designed.step(v, h or 0.0, jacobian=True)
    finally:
        designed.jacobian_method = "exact"
    assert np.array_equal(exact.values, differences.values)
    assert not np.array_equal(exact.jacobian, differences.jacobian)


@pytest.mark.parametrize("speed", [-0.5, 0.0])
def test_the_fixed_point_its_multipliers_and_the_gsn_agree_with_the_differences_version(speed):
    walker = designed_walker(RealisticSetup(retraction_speed=speed))
    results = {}
    for method in ("differences", "exact"):
        walker.jacobian_method = method
        fp = fixed_point(walker, guess=walker.nominal_state + np.array([2e-3, -2e-3, 1e-2, 1e-2, 0.0, 0.0]))
        multipliers = sorted((m.multiplier for m in floquet_analysis(walker, fp).modes), key=abs)[-3:]
        gsn = gait_sensitivity_norm(step_to_step_system(walker, fp))
        results[method] = fp.state, np.array(multipliers), gsn
    # both converge to the same fixed point (to Newton's tolerance) with the same leading
    # multipliers, to the differences' error: the numerical map jumps by its RK4 error (about
    # 1e-11) where a perturbation moves an event across a grid point, so differences with
    # steps of 1e-5 carry a few 1e-6 of noise (4.5e-6 at -0.5), the exact Jacobian none
    assert np.max(np.abs(results["exact"][0] - results["differences"][0])) < 1e-9
    assert np.max(np.abs(results["exact"][1] - results["differences"][1])) < TOLERANCE
    # and the same gait sensitivity norm (3e-8 and 2e-6 apart at -0.5 and 0)
    assert results["exact"][2] == pytest.approx(results["differences"][2], rel=TOLERANCE)


def test_verify_jacobian_reports_the_distance_from_the_differences(designed, gait):
    designed.verify_jacobian = True
    try:
        step = designed.step(gait.state + np.array([0.01, -0.01, 0.05, 0.05, 0.05, 0.002]), 0.003, jacobian=True)
    finally:
        designed.verify_jacobian = False
    assert 0 < step.jacobian_error < 1e-3  # differences with steps 1e-6 to 1e-5: their rounding


def test_a_push_off_policy_falls_back_to_central_differences(designed, gait):
    walker = designed.with_control(replace(designed.control, push_off_gain=0.5, nominal_kinetic_energy=1.0))
    walker.jacobian_method = "exact"
    exact = walker.step(gait.state, jacobian=True)
    walker.jacobian_method = "differences"
    assert np.array_equal(exact.jacobian, walker.step(gait.state, jacobian=True).jacobian)


def test_an_unknown_jacobian_method_is_a_clear_error(designed, gait):
    walker = designed.with_control(designed.control)
    walker.jacobian_method = "adjoint"
    with pytest.raises(ValueError, match="jacobian_method.*'adjoint'"):
        walker.step(gait.state, jacobian=True)


def test_a_pickled_walker_keeps_its_jacobian_method(designed):
    # a sweep's workers receive the walker pickled: they must form the same Jacobian
    assert pickle.loads(pickle.dumps(designed)).jacobian_method == "exact"
    plain = designed.with_control(designed.control)
    assert pickle.loads(pickle.dumps(plain)).jacobian_method == "differences"
