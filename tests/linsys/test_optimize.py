"""Design gradients and the optimizer: second derivatives of the step map, the
GSN's gradient through its Lyapunov equation, the push-off policy and general disturbances."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from linsys.gait_sensitivity import gait_sensitivity_norm, inverse_gsn_mm
from linsys.optimize import DesignProblem, optimize_design
from linsys.step_to_step import Disturbance, Indicator, step_to_step_system
from symbolic.fixed_point import fixed_point
from symbolic.sensitivity import sensitivity_of
from symbolic.simple_walker import SimpleWalker


def test_the_step_map_parameters_are_named():
    walker = SimpleWalker(retraction_speed=-0.3, push_off_gain=0.5)
    p, at = walker.map_parameters, walker.map_parameter_index
    assert len(p) == len(walker.map_parameter_names) == 9
    assert p[at("push_off_gain")] == 0.5 and p[at("slope")] == 0.0
    assert p[at("nominal_step_time")] == walker.nominal_step_time
    assert p[at("retraction_rate")] == pytest.approx(walker.trajectory.rate)
    p[at("push_off_gain")] = 9.0  # a copy: the walker keeps its own
    assert walker.map_parameters[at("push_off_gain")] == 0.5
    with pytest.raises(KeyError, match="no parameter 'gain'"):
        at("gain")


def test_second_derivatives_of_the_step_map_match_finite_differences():
    walker = SimpleWalker(retraction_speed=-0.3, push_off_gain=0.5)
    gait = fixed_point(walker)
    S = sensitivity_of(walker.step_map)
    p = walker.map_parameters
    y, J, H, g = S(gait.state, 0.0, p, gait.step_time)
    assert abs(g) < 1e-12
    assert np.allclose(y, gait.step.values, atol=1e-12)
    assert np.allclose(J[:, :3], gait.step.jacobian, rtol=1e-5, atol=1e-5)

    def jacobian_at(v, p):
        raw = walker.step_map.evaluate(v, 0.0, p, gait.step_time, jacobian=False)
        return S(v, 0.0, p, raw.step_time)[1]

    eps = 1e-6
    for k in map(walker.map_parameter_index, ("retraction_rate", "push_off_gain")):
        up, down = p.copy(), p.copy()
        up[k] += eps
        down[k] -= eps
        fd = (jacobian_at(gait.state, up) - jacobian_at(gait.state, down)) / (2 * eps)
        assert np.max(np.abs(fd - H[:, :, 2 + k])) < 1e-6 * max(1.0, np.max(np.abs(fd)))
    for k in range(2):
        e = np.eye(2)[k] * eps
        fd = (jacobian_at(gait.state + e, p) - jacobian_at(gait.state - e, p)) / (2 * eps)
        assert np.max(np.abs(fd - H[:, :, k])) < 1e-6 * np.max(np.abs(fd))


def central_differences(problem, x, h=1e-5):
    """d(1/GSN)/dx by central differences of the whole chain (design, fixed point, GSN)."""
    x = np.asarray(x, dtype=float)
    return np.array(
        [
            (problem.evaluate(x + h * e).inverse_gsn_mm - problem.evaluate(x - h * e).inverse_gsn_mm) / (2 * h)
            for e in np.eye(len(x))
        ]
    )


@pytest.mark.parametrize("disturbances", [("floor_height",), ("floor_height", "hip_impulse")])
def test_the_gsn_gradient_matches_finite_differences(disturbances):
    problem = DesignProblem(
        names=("retraction_speed", "push_off_gain"),
        disturbances=[Disturbance(d, 0.05 if d == "hip_impulse" else 1.0) for d in disturbances],
    )
    x = np.array([-0.2, 0.6])
    e = problem.evaluate(x)
    assert e.residual < 1e-12
    assert e.gradient == pytest.approx(central_differences(problem, x), rel=1e-5)
    # and the value is the analysis chain's own (whose Jacobian sits at the event time
    # before the step map's last Newton correction, up to 1e-7 T away)
    walker = problem.walker(x)
    system = step_to_step_system(walker, fixed_point(walker), disturbances=problem.disturbances)
    assert e.inverse_gsn_mm == pytest.approx(inverse_gsn_mm(system), rel=1e-6)


def test_the_optimizer_finds_the_sweep_optimum_with_few_jacobians():
    optimum = optimize_design(names=("retraction_speed",))

    def minus_inverse_gsn(speed):
        walker = SimpleWalker(retraction_speed=speed)
        return -inverse_gsn_mm(step_to_step_system(walker, fixed_point(walker)))

    reference = minimize_scalar(minus_inverse_gsn, bounds=(-0.6, -0.1), method="bounded", options={"xatol": 1e-5}).x
    assert abs(optimum.parameters["retraction_speed"] - reference) < 0.005
    assert abs(optimum.parameters["retraction_speed"] - (-0.3666)) < 0.005  # the sweep's, README
    assert optimum.jacobian_evaluations <= 25
    assert optimum.success and optimum.gradient_norm < 1e-4


def test_a_state_dependent_push_off_optimized_with_retraction_beats_the_best_constant_one():
    constant = optimize_design(names=("retraction_speed",))
    both = optimize_design(names=("retraction_speed", "push_off_gain"), margin=0.3)
    assert both.inverse_gsn_mm >= 1.5 * constant.inverse_gsn_mm
    assert max(np.hypot(*m) for m in both.multipliers) <= 0.7 + 1e-6


@pytest.mark.parametrize("gain", [0.0, 1.5])
def test_a_push_off_policy_keeps_the_nominal_gait_and_its_limits(gain):
    walker = SimpleWalker(retraction_speed=-0.2, push_off_gain=gain, push_off_maximum=0.013)
    step = walker.step(walker.nominal_state)
    assert np.max(np.abs(step.next_state - walker.nominal_state)) < 1e-10
    assert step.output("push_off_energy") == pytest.approx(walker.nominal.push_off_energy, rel=1e-10)
    up = walker.step(walker.nominal_state, floor_height=-0.01)  # a step up: more energy needed
    down = walker.step(walker.nominal_state, floor_height=0.03)
    if gain:
        assert up.output("push_off_energy") == pytest.approx(0.013)  # at its maximum
        assert down.output("push_off_energy") == 0.0  # it cannot brake
    else:
        assert up.output("push_off_energy") == down.output("push_off_energy") == walker.nominal.push_off_energy
    with pytest.raises(ValueError, match="push_off_maximum"):
        SimpleWalker(push_off_maximum=0.001)


def test_a_gsn_of_several_disturbances_is_the_root_sum_of_squares():
    walker = SimpleWalker()
    gait = fixed_point(walker)
    both = step_to_step_system(walker, gait, disturbances=(Disturbance(), Disturbance("hip_impulse", 0.05)))
    floor = step_to_step_system(walker, gait)
    hip = step_to_step_system(walker, gait, disturbances=(Disturbance("hip_impulse", 0.05),))
    assert gait_sensitivity_norm(both) == pytest.approx(
        np.hypot(gait_sensitivity_norm(floor), gait_sensitivity_norm(hip)), rel=1e-10
    )
    two = step_to_step_system(walker, gait, indicators=(Indicator(), Indicator("step_length", 0.1)))
    assert two.C.shape == (2, 2) and two.D.shape == (2, 1)
    assert two.nominal[1] == pytest.approx(gait.step.output("step_length"))


def test_a_hip_impulse_keeps_the_part_across_the_stance_leg():
    walker = SimpleWalker(leg_length=0.8)
    v = walker.nominal_state
    g = walker.hip_impulse_direction(v)
    unit = np.sqrt(9.81 * 0.8)
    # hip horizontal velocity -thetadot cos(theta) [model units]: a forward jump dv adds dv cos^2(theta)
    assert -g[1] * np.cos(v[0]) * unit == pytest.approx(np.cos(v[0]) ** 2)
    assert g[0] == 0.0


def test_the_optimize_command(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "linsys.optimize", "--json", "--compare-sweep", "11"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["parameters"]["retraction_speed"] == pytest.approx(-0.3666, abs=0.005)
    assert out["sweep"]["points"] == 11 and out["sweep"]["best_inverse_gsn_mm"] <= out["inverse_gsn_mm"] + 1e-9
    bad = subprocess.run(
        [sys.executable, "-m", "linsys.optimize", "--parameters", "knee_stiffness"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "knee_stiffness" in bad.stderr


def test_the_spring_walkers_gradient_follows_its_redesigned_rest_angle():
    """d(1/GSN)/d kappa carries d rest / d kappa from the design condition T(v*, p) = T*."""
    problem = DesignProblem(names=("hip_stiffness", "push_off_gain"), model="spring")
    x = np.array([0.2, 0.3])
    e = problem.evaluate(x)
    assert e.gradient == pytest.approx(central_differences(problem, x), rel=1e-4)
    optimum = optimize_design(names=("hip_stiffness",), model="spring")
    scan = {
        k: DesignProblem(names=("hip_stiffness",), model="spring").evaluate([k]).inverse_gsn_mm
        for k in (optimum.parameters["hip_stiffness"] - 0.01, optimum.parameters["hip_stiffness"] + 0.01)
    }
    assert all(value < optimum.inverse_gsn_mm for value in scan.values())
    assert optimum.jacobian_evaluations <= 25


def test_gradients_with_respect_to_the_nominal_gait_follow_its_redesign():
    """Step length and step time move the gait: E0 and K* are re-designed, the fixed point
    moves and the weight 0.2 T* with it; the exact gradient must still match differences."""
    problem = DesignProblem(names=("retraction_speed", "step_length", "step_time", "push_off_gain"))
    x = np.array([-0.3, 0.6, 3.0, 0.4])
    e = problem.evaluate(x)
    assert e.residual < 1e-12
    assert e.gradient == pytest.approx(central_differences(problem, x), rel=1e-6)
    walker = problem.walker(x)
    assert walker.nominal.step_time == pytest.approx(3.0) and walker.nominal.step_length == pytest.approx(0.6)
    assert e.inverse_gsn_mm == pytest.approx(inverse_gsn_mm(step_to_step_system(walker, fixed_point(walker))), rel=1e-6)
