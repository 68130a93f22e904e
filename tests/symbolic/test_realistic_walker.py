"""The realistic walker as a step map: its section, its Jacobian, its gait and its Floquet modes."""
import numpy as np
import pytest

from linsys.floquet import floquet_analysis
from linsys.gait_sensitivity import gait_sensitivity_norm, gsn_by_sum
from linsys.step_to_step import step_to_step_system
from symbolic.fixed_point import fixed_point
from symbolic.realistic_walker import (NominalGait, RealisticSetup, RealisticWalker, RealisticWalkerParameters,
                                       designed_walker)
from symbolic.walker import Fall, FallKind


@pytest.fixture(scope="module")
def designed():
    return designed_walker(RealisticSetup(retraction_speed=-0.5))


@pytest.fixture(scope="module")
def gait(designed):
    return fixed_point(designed)


def test_the_section_state_is_consistent_and_its_coordinates_round_trip(designed):
    v = designed.nominal_state
    q, qd, active, anchors, pending = designed.section_state(v)
    terms = designed.mechanics.terms(q, qd, np.zeros(3), anchors)
    J, gaps = terms[2], terms[4]
    rows = [r for c in active for r in c.rows]
    assert np.max(np.abs(gaps[rows])) < 1e-12          # trailing foot flat, knees latched, hip bisected
    assert abs(gaps[pending[0].normal_row]) < 1e-12     # the leading heel touches its floor
    assert np.max(np.abs(J[rows] @ qd)) < 1e-12
    assert designed.coordinates(q, qd, anchors) == pytest.approx(v, abs=1e-14)


def test_bad_states_get_clear_errors(designed):
    with pytest.raises(ValueError, match="6 entries"):
        designed.section_state(np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        designed.section_state([np.nan] * 6)
    with pytest.raises(ValueError, match="no configuration"):
        designed.section_state([0.3, 0.5, 0.0, 0.0, 0.0, 0.0])       # the trailing leg ahead: no foot reaches
    step = designed.step(np.array([0.3, 0.5, 0.0, 0.0, 0.0, 0.0]))
    assert isinstance(step, Fall) and step.kind is FallKind.OFF_SECTION and "no configuration" in step.reason


def test_the_designed_gait_has_the_nominal_step_length_and_froude_number(designed, gait):
    table = RealisticWalkerParameters()
    assert table.leg_length == pytest.approx(0.62)
    assert gait.step_time == pytest.approx(NominalGait().step_time(table), abs=1e-8)
    assert gait.step_time == pytest.approx(0.54 * 0.62 / (0.16 * np.sqrt(9.81 * 0.62)), abs=1e-8)
    assert gait.step.output("step_length") == pytest.approx(0.54 * 0.62, abs=1e-8)
    assert gait.residual < 1e-9


def test_the_finite_difference_jacobian_is_verified_by_a_four_times_larger_step(designed, gait):
    walker = RealisticWalker(designed.parameters, designed.control)
    walker.verify_jacobian = True
    step = walker.step(gait.state, jacobian=True)
    assert step.jacobian_error < 5e-4
    assert step.jacobian_error < 1e-3 * np.max(np.abs(step.jacobian))


def test_the_map_is_smooth_in_the_floor_height_and_the_floor_offset(designed, gait):
    """One-sided differences agree: no event snaps to the time grid and the swing foot never
    lands on the wrong floor (both once made kinks at h = 0)."""
    v = gait.state
    base = designed.step(v).values
    for column, eps in ((None, 1e-6), (5, 1e-6)):
        def at(d):
            if column is None:
                return designed.step(v, d).values
            x = v.copy()
            x[column] += d
            return designed.step(x).values
        forward = (at(eps) - base) / eps
        backward = (base - at(-eps)) / eps
        assert forward == pytest.approx(backward, abs=2e-3 * max(1.0, np.max(np.abs(forward))))


def test_a_step_does_not_depend_on_the_time_step(designed, gait):
    fine = RealisticWalker(designed.parameters, designed.control, dt=5e-4)
    coarse, refined = designed.step(gait.state), fine.step(gait.state)
    assert refined.step_time == pytest.approx(coarse.step_time, abs=1e-6)
    assert refined.next_state == pytest.approx(coarse.next_state, abs=1e-5)


def test_floquet_multipliers_predict_the_decay_of_a_perturbation(designed, gait):
    """The dominant multiplier (the totter mode at -0.5) against the nonlinear walker: a small
    perturbation along its eigenvector shrinks by that factor each step and changes sign."""
    floquet = floquet_analysis(designed, gait)
    dominant = floquet.dominant
    assert floquet.stable and dominant.name == "totter"
    assert -0.4 < dominant.multiplier.real < -0.2
    assert all(abs(m.multiplier) < 0.05 for m in floquet.modes[1:])   # the extra modes: close to zero
    w = np.zeros(len(gait.state))
    w[:5] = dominant.eigenvector
    v = gait.state + 1e-5 * w
    deviation = []
    for _ in range(3):
        step = designed.step(v)
        v = step.next_state
        deviation.append((v - gait.state)[:5] @ dominant.eigenvector)
    ratios = np.array(deviation[1:]) / np.array(deviation[:-1])
    assert ratios == pytest.approx(dominant.multiplier.real, abs=0.01)


def test_the_gait_sensitivity_norm_matches_its_series(designed, gait):
    system = step_to_step_system(designed, gait)
    assert gait_sensitivity_norm(system) == pytest.approx(gsn_by_sum(system, terms=200), rel=1e-9)
    assert 3.0 < 1000 / gait_sensitivity_norm(system) < 4.5      # mm, near the paper's 4.1 mm


def test_the_walker_walks_random_floors_with_its_full_state(designed, gait):
    rng = np.random.default_rng(1)
    done, fall = designed.walk(gait.state, rng.normal(0.0, 0.5e-3, size=5))
    assert (done, fall) == (5, None)
    # a 1 cm step-down (about three times 1/GSN) throws it forwards in the step after; a step-up backwards
    done, fall = designed.walk(gait.state, [0.0, 0.01, 0.0, 0.0])
    assert done == 2 and fall.kind is FallKind.FORWARD
    done, fall = designed.walk(gait.state, [0.0, -0.01, 0.0, 0.0])
    assert done == 2 and fall.kind is FallKind.BACKWARD


def test_a_push_off_policy_keeps_the_realistic_gait_and_changes_its_gsn():
    """A push-off policy on the seven-link walker adds the nominal work on the nominal gait."""
    from linsys.gait_sensitivity import inverse_gsn_mm

    constant = designed_walker(RealisticSetup(retraction_speed=0.0))
    policy = designed_walker(RealisticSetup(retraction_speed=0.0, push_off_gain=1.0))
    assert policy.control.nominal_kinetic_energy > 0
    step = policy.step(constant.nominal_state)
    assert np.max(np.abs(step.next_state - constant.nominal_state)) < 1e-9
    gains = [inverse_gsn_mm(step_to_step_system(w, fixed_point(w))) for w in (constant, policy)]
    assert gains[1] > 1.5 * gains[0]


def test_a_hip_spring_instead_of_the_trajectory_walks_the_nominal_gait():
    """Passive retraction by design on the seven-link walker: the rest angle is solved."""
    walker = designed_walker(RealisticSetup(hip_stiffness=10.0, hip_damping=1.0))
    gait = fixed_point(walker)
    assert gait.residual < 1e-8
    assert gait.step_time == pytest.approx(walker.control.step_time, rel=1e-8)
    assert walker.control.hip_spring == 10.0 and 0.0 < walker.control.hip_spring_rest < 0.6
    assert gait.step.output("interleg_angle") == pytest.approx(walker.control.interleg_angle, rel=1e-9)


def test_a_hip_impulse_on_the_realistic_walker_matches_a_perturbed_step():
    from linsys.step_to_step import Disturbance

    walker = designed_walker(RealisticSetup(retraction_speed=-0.45))
    gait = fixed_point(walker)
    system = step_to_step_system(walker, gait, disturbances=(Disturbance("hip_impulse", 0.05),))
    G = walker.hip_impulse_direction(gait.state)
    eps = 1e-4
    up, down = walker.step(gait.state + eps * G), walker.step(gait.state - eps * G)
    fd = (up.next_state - down.next_state) / (2 * eps)
    assert np.allclose(system.B[:, 0], fd, rtol=1e-4, atol=1e-6)
    # the stance leg tips forward, and the bisecting hip (the heavy upper body hardly turns)
    # makes the leading leg mirror it: its foot swings further ahead
    assert G[0] == G[1] == G[5] == 0.0 and G[2] > 0
