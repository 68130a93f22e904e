"""The simple walker's derivation, step map, falls and fixed points."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from symbolic import (
    Fall,
    FallKind,
    FixedPointNotFound,
    PassiveWalker,
    SimpleWalker,
    SimpleWalkerParameters,
    fixed_point,
)
from symbolic.simple_walker import (
    actuated_step_map,
    equations_of_motion,
    heel_strike_and_push_off,
    passive_gaits,
    swing_foot_height,
)
from symbolic.swing_leg import SwingLegTrajectory, desired_interleg_angle, normalized_retraction_speed

RNG = np.random.default_rng(7)


def test_transition_reproduces_eq3_on_level_floor():
    """Heel strike + push-off derived from impulse-momentum equals the paper's eq. (3).

    The paper's E_push-off is written in units where kinetic energy is thetadot**2,
    i.e. twice our energy in M g l: E_paper = 2 E.
    """
    transition = heel_strike_and_push_off()
    for _ in range(50):
        th = -RNG.uniform(0.05, 0.6)
        thd = -RNG.uniform(0.05, 1.0)
        energy = RNG.uniform(0.0, 0.05)
        th_p, thd_p, ph_p, phd_p, loss, impulse = (float(v) for v in transition(th, thd, 2 * th, energy))
        e_paper = 2 * energy
        assert th_p == pytest.approx(-th, abs=1e-14)
        assert ph_p == pytest.approx(-2 * th, abs=1e-14)
        assert thd_p == pytest.approx(-math.sqrt(e_paper + (math.cos(2 * th) * thd) ** 2), rel=1e-12)
        assert phd_p == pytest.approx(
            -(1 - math.cos(2 * th)) * math.sqrt(e_paper + (math.cos(2 * th) * thd) ** 2), rel=1e-12
        )
        assert loss == pytest.approx(0.5 * thd**2 * math.sin(2 * th) ** 2, rel=1e-12)
        assert impulse >= 0


def test_equations_of_motion_match_garcia():
    """CasADi's Lagrange derivation in the m/M -> 0 limit equals Garcia et al.'s eqs."""
    eom = equations_of_motion(0.0)
    for _ in range(20):
        th, ph, thd, phd = RNG.uniform(-0.6, 0.6, 4)
        gamma = RNG.uniform(0, 0.05)
        thdd, phdd = np.array(eom([th, ph], [thd, phd], gamma)).ravel()
        assert thdd == pytest.approx(math.sin(th - gamma), abs=1e-13)
        garcia = math.sin(th - gamma) + math.sin(ph) * (thd**2 - math.cos(th - gamma))
        assert phdd == pytest.approx(garcia, abs=1e-13)


def test_swing_trajectory_passes_the_nominal_point_with_the_retraction_slope():
    traj = SwingLegTrajectory(step_time=3.375, interleg_angle=-0.55, retraction_speed=-0.35)
    t = ca.SX.sym("t")
    phi = desired_interleg_angle(t, 0.5, -0.1, *traj.parameters())
    f = ca.Function("f", [t], [phi, ca.jacobian(phi, t)])
    value, slope = (float(v) for v in f(traj.step_time))
    assert value == pytest.approx(traj.interleg_angle, abs=1e-14)
    assert slope == pytest.approx(traj.rate, abs=1e-14)
    assert normalized_retraction_speed(slope, traj.step_time, traj.interleg_angle) == pytest.approx(-0.35)
    # negative phibar: |phi| shrinks at heel strike, the swing leg moves back
    assert traj.rate * traj.interleg_angle < 0
    tk = 0.8 * traj.step_time
    below, above = (np.array(f(tk + d)).ravel() for d in (-1e-7, 1e-7))
    assert below == pytest.approx(above, abs=1e-6)  # C1 at the knot
    start = np.array(f(0.0)).ravel()
    assert start == pytest.approx([0.5, -0.1], abs=1e-14)


def test_nominal_gait_is_the_designed_gait_for_every_speed():
    for speed in (-0.8, -0.35, 0.0, 0.1):
        walker = SimpleWalker(retraction_speed=speed)
        fp = fixed_point(walker)
        assert fp.residual < 1e-10
        assert fp.step_time == pytest.approx(0.54 / 0.16, abs=1e-10)
        assert fp.step.output("step_length") == pytest.approx(0.54, abs=1e-10)
        assert fp.state == pytest.approx(walker.nominal.fixed_point, abs=1e-10)


def test_newton_converges_from_a_perturbed_guess():
    walker = SimpleWalker(retraction_speed=-0.3)
    fp = fixed_point(walker, walker.nominal_state + [0.02, -0.02])
    assert fp.residual < 1e-10
    assert fp.state == pytest.approx(walker.nominal_state, abs=1e-10)
    with pytest.raises(FixedPointNotFound):
        fixed_point(walker, [0.27, 0.1])  # rotating backwards: the walker falls


def test_jacobian_matches_finite_differences():
    """Integrator sensitivities plus the event-time correction against central differences."""
    walker = SimpleWalker(retraction_speed=-0.5)
    v = walker.nominal_state + [0.004, -0.003]
    h = 0.002
    step = walker.step(v, h, jacobian=True)
    eps = 1e-6
    for col in range(3):
        dv = np.zeros(3)
        dv[col] = eps
        up, down = walker.step(v + dv[:2], h + dv[2]), walker.step(v - dv[:2], h - dv[2])
        fd = (up.values - down.values) / (2 * eps)
        assert step.jacobian[:, col] == pytest.approx(fd, rel=1e-6, abs=1e-7)


def test_step_map_agrees_with_solve_ivp():
    walker = SimpleWalker(retraction_speed=-0.3)
    v = walker.nominal_state + [0.01, -0.01]
    h = 0.003
    step = walker.step(v, h)
    traj = walker.trajectory
    phi0, phid0 = 2 * v[0], (1 - math.cos(2 * v[0])) * v[1]
    t = ca.SX.sym("t")
    phi_fun = ca.Function("p", [t], [desired_interleg_angle(t, phi0, phid0, *traj.parameters())])

    def strike(_, x):
        phi = float(phi_fun(_))
        return float(swing_foot_height(x[0], phi)) + h if phi < -0.1 else 1.0

    strike.terminal, strike.direction = True, -1
    sol = solve_ivp(lambda _, x: [x[1], math.sin(x[0])], (0, 10), v, events=strike, rtol=1e-12, atol=1e-12)
    # RK4 on 120 steps: the event time is good to about 1e-8 (the guard meets the floor at a
    # shallow angle, which amplifies the state error); see README, "Accuracy"
    assert step.step_time == pytest.approx(sol.t_events[0][0], abs=3e-8)
    assert step.output("stance_angle") == pytest.approx(sol.y_events[0][0][0], abs=3e-8)


def test_falls_are_typed_results():
    walker = SimpleWalker(retraction_speed=-0.3)
    slow = walker.step([0.27, -0.1])
    assert isinstance(slow, Fall) and slow.kind is FallKind.BACKWARD
    fast = walker.step([0.27, -1.2])
    assert isinstance(fast, Fall) and fast.kind is FallKind.FORWARD and fast.reason
    with pytest.raises(ValueError, match="finite"):
        walker.step([np.nan, -0.3])


def test_large_step_down_uses_the_robust_event_search():
    """A disturbance far from nominal still gives the first heel strike, not a later root."""
    walker = SimpleWalker(retraction_speed=-0.3)
    v = walker.nominal_state
    fast = walker.step_map
    step = walker.step(v, 0.05)
    T_scan = 4 * walker.nominal_step_time
    G, A, F = fast._scan(v, 0.05, walker.map_parameters, T_scan)
    k = np.argmax((G[:-1] > 0) & (G[1:] <= 0) & (A[1:] > 0))
    assert k * T_scan / fast.n_scan <= step.step_time <= (k + 1) * T_scan / fast.n_scan


def test_garcia_long_period_gait_and_both_multipliers():
    """Published gait at gamma = 0.009 (Garcia et al. 1998) to 1e-8."""
    gaits = passive_gaits()
    (_, long_fp), (_, short_fp) = gaits[0], gaits[1]
    assert long_fp.state == pytest.approx([0.20031090049483, -0.19983247291764], abs=1e-8)
    assert long_fp.residual < 1e-10
    lam_long = np.linalg.eigvals(long_fp.jacobian)
    assert np.all(np.abs(lam_long) < 1)  # stable
    assert lam_long.real == pytest.approx([-0.1901, -0.1901], abs=1e-3)  # complex pair
    assert short_fp.state == pytest.approx([0.19393736960624, -0.20386692731962], abs=1e-8)
    assert short_fp.step_time < long_fp.step_time
    assert np.max(np.abs(np.linalg.eigvals(short_fp.jacobian))) > 1  # unstable


def test_slope_lowers_the_push_off():
    level = SimpleWalker()
    downhill = SimpleWalker(slope=0.005)
    assert 0 < downhill.nominal.push_off_energy < level.nominal.push_off_energy
    assert fixed_point(downhill).residual < 1e-10


@pytest.mark.parametrize(
    "field, value",
    [("step_length", 2.5), ("step_length", 0.0), ("froude", -1.0), ("leg_length", 0.0), ("knot_fraction", 1.2)],
)
def test_bad_parameters_name_the_value(field, value):
    with pytest.raises(ValueError, match=field):
        SimpleWalkerParameters(**{field: value})


def test_compiled_code_equals_casadi_virtual_machine():
    walker = SimpleWalker(retraction_speed=-0.3)
    fast = actuated_step_map()._fast
    args = (walker.nominal_state + 0.001, 0.001, walker.map_parameters, walker.nominal_step_time)
    compiled = fast(*args)
    vm = fast.function(*[np.atleast_1d(a) for a in args])
    assert compiled[0] == pytest.approx(float(vm[0]), rel=1e-13)
    assert compiled[2] == pytest.approx(np.array(vm[2]), rel=1e-12, abs=1e-14)


def test_walker_survives_pickling():
    import pickle

    walker = pickle.loads(pickle.dumps(SimpleWalker(retraction_speed=-0.2)))
    assert fixed_point(walker).residual < 1e-10
    assert isinstance(pickle.loads(pickle.dumps(PassiveWalker())), PassiveWalker)


def test_spline_through_extra_knots_is_c2_and_ends_on_the_line():
    from symbolic.swing_leg import spline_interleg_angle

    t = ca.SX.sym("t")
    T, phi, rate, tk = 0.85, 0.5, -0.3, 0.68
    expr = spline_interleg_angle(t, -0.45, 0.2, [0.3], [0.35], T, phi, rate, tk)
    f = ca.Function("f", [t], [expr, ca.jacobian(expr, t), ca.jacobian(ca.jacobian(expr, t), t)])

    def at(x):
        return np.array([float(v) for v in f(x)])

    assert at(0.0)[:2] == pytest.approx([-0.45, 0.2])
    assert at(0.3)[0] == pytest.approx(0.35)
    eps = 1e-7
    assert at(0.3 - eps) == pytest.approx(at(0.3 + eps), abs=1e-4)  # C2 at the extra knot
    assert at(tk - eps)[:2] == pytest.approx(at(tk + eps)[:2], abs=1e-5)  # C1 into the line
    assert at(T)[:2] == pytest.approx([phi, rate])


def test_compiled_function_returns_sparse_outputs_dense():
    from symbolic.compiled import CompiledFunction

    x = ca.SX.sym("x", 3)
    jac = ca.jacobian(ca.vertcat(x[0] * x[1], ca.sin(x[2])), x)  # structural zeros
    f = CompiledFunction(ca.Function("sparse_jacobian", [x], [jac]))
    (out,) = f(np.array([2.0, 3.0, 0.5]))
    assert out == pytest.approx(np.array([[3.0, 2.0, 0.0], [0.0, 0.0, math.cos(0.5)]]))
