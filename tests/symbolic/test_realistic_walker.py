"""The realistic walker as a step map: its section, its Jacobian, its gait and its Floquet modes."""

import numpy as np
import pytest

from linsys.floquet import floquet_analysis
from linsys.gait_sensitivity import gait_sensitivity_norm, gsn_by_sum
from linsys.step_to_step import step_to_step_system
from symbolic import seven_link
from symbolic.fixed_point import fixed_point
from symbolic.realistic_walker import (
    FALL_HIP_HEIGHT,
    GaitTarget,
    RealisticControl,
    RealisticSetup,
    RealisticWalker,
    RealisticWalkerParameters,
    design_gait,
    designed_walker,
    desired_interleg,
    swing_knots,
)
from symbolic.swing_leg import interleg_rate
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
    assert np.max(np.abs(gaps[rows])) < 1e-12  # trailing foot flat, knees latched, hip bisected
    assert abs(gaps[pending[0].normal_row]) < 1e-12  # the leading heel touches its floor
    assert np.max(np.abs(J[rows] @ qd)) < 1e-12
    assert designed.coordinates(q, qd, anchors) == pytest.approx(v, abs=1e-14)


def test_bad_states_get_clear_errors(designed):
    with pytest.raises(ValueError, match="6 entries"):
        designed.section_state(np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        designed.section_state([np.nan] * 6)
    with pytest.raises(ValueError, match="no configuration"):
        designed.section_state([0.3, 0.5, 0.0, 0.0, 0.0, 0.0])  # the trailing leg ahead: no foot reaches
    step = designed.step(np.array([0.3, 0.5, 0.0, 0.0, 0.0, 0.0]))
    assert isinstance(step, Fall) and step.kind is FallKind.OFF_SECTION and "no configuration" in step.reason


def test_the_designed_gait_has_the_nominal_step_length_and_froude_number(designed, gait):
    table = RealisticWalkerParameters()
    assert table.leg_length == pytest.approx(0.62)
    assert gait.step_time == pytest.approx(GaitTarget().step_time(table), abs=1e-8)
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
    assert all(abs(m.multiplier) < 0.05 for m in floquet.modes[1:])  # the extra modes: close to zero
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
    assert 3.0 < 1000 / gait_sensitivity_norm(system) < 4.5  # mm, near the paper's 4.1 mm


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


@pytest.mark.parametrize("start_rate", [0.0, 0.35, -1.0])
def test_the_hip_trajectory_is_well_posed_for_every_swing_start(start_rate):
    """Swing starts from heel strike to 0.8 T* (push-offs that end late, as after a step-up,
    among them 0.38, 0.42 and 0.44 s, where knots fixed at 0.5 T* made the reference peak at
    1.0 and 8.4 rad or start at -0.70 rad): the reference starts at the actual angle and rate,
    stays within its documented bounds and joins the final line with C1 continuity."""
    c = RealisticControl(retraction_speed=-0.5, step_time=0.8485, interleg_angle=0.5554)
    T, phi_star, a0 = c.step_time, c.interleg_angle, -0.45
    line_rate = interleg_rate(c.retraction_speed, T, phi_star)

    def line(t):
        return phi_star + line_rate * (t - T)

    for s in sorted([*np.linspace(0.0, 0.8 * T, 13), 0.216, 0.38, 0.42, 0.44]):
        join = max(0.8 * T, s + 0.2 * T)
        assert s + swing_knots(c, a0, s)[0] == pytest.approx(join, abs=1e-15)
        assert desired_interleg(c, s, a0, start_rate, s) == pytest.approx((a0, start_rate), abs=1e-12)
        ts = np.linspace(s, join, 300)
        angle, rate = np.array([desired_interleg(c, t, a0, start_rate, s) for t in ts]).T
        span = abs(line(join) - a0)
        assert angle.min() >= min(a0, line(join)) - 0.1 * span
        assert angle.max() <= max(a0, line(join)) + 0.1 * span
        assert np.max(np.abs(rate)) <= 3.2 * span / (join - s) + abs(start_rate) + abs(line_rate)
        # the rate is the angle's derivative
        h = 1e-6
        for t in ts[1:-1:37]:
            up, down = desired_interleg(c, t + h, a0, start_rate, s), desired_interleg(c, t - h, a0, start_rate, s)
            assert (up[0] - down[0]) / (2 * h) == pytest.approx(desired_interleg(c, t, a0, start_rate, s)[1], abs=1e-6)
        # C1 into the line at the join, and on it from there
        before = desired_interleg(c, join - 1e-7, a0, start_rate, s)
        assert before[0] == pytest.approx(line(join - 1e-7), abs=1e-9)
        assert before[1] == pytest.approx(line_rate, abs=1e-4)
        for t in (join, join + 0.05, T):
            assert desired_interleg(c, t, a0, start_rate, s) == pytest.approx((line(t), line_rate), abs=1e-12)


def test_the_extra_knot_reproduces_the_nominal_knot_and_bad_knots_are_refused():
    """On the nominal gait (swing start 0.2157 s, interleg angle -0.5573 rad) the knot at 0.5 T*,
    65 % of the way to phi*, is the knot at 0.5 T* with 0.3 phi*; from a swing start of 0.37 T*
    on it lies 30 % of the swing's time after the start."""
    c = RealisticControl(step_time=0.8485, interleg_angle=0.5554)
    T, a0 = c.step_time, -0.5573
    _, knot_time, knot_angle = swing_knots(c, a0, 0.2157)
    assert 0.2157 + knot_time == pytest.approx(0.5 * T, abs=1e-15)
    assert knot_angle == pytest.approx(0.3 * c.interleg_angle, abs=1e-3)
    for s in (0.38 * T, 0.5 * T, 0.7 * T):
        join, knot_time, _ = swing_knots(c, a0, s)
        assert knot_time == pytest.approx(0.3 * join, abs=1e-15)
    with pytest.raises(ValueError, match="extra_knot"):
        RealisticControl(extra_knot=(0.5, 1.3))
    with pytest.raises(ValueError, match="minimum_swing"):
        RealisticControl(minimum_swing=0.0)
    with pytest.raises(ValueError, match="swing start"):
        swing_knots(c, a0, float("nan"))


def test_a_state_that_is_not_finite_is_an_error_not_a_fall(designed, gait):
    for bad in ([np.nan] + [0.0] * 5, [0.3, -0.5, np.inf, 0.0, 0.0, 0.0]):
        with pytest.raises(ValueError, match="finite"):
            designed.step(bad)
        with pytest.raises(ValueError, match="finite"):
            designed.walk(bad, [0.0])
    with pytest.raises(ValueError, match="floor_height"):
        designed.step(gait.state, float("nan"))
    with pytest.raises(ValueError, match="heights"):
        designed.walk(gait.state, [0.0, np.nan])


def test_a_numerical_failure_is_its_own_outcome_at_the_time_it_happens(designed, gait, monkeypatch):
    """An impact with no admissible contact set, or a diverging integration, is a NUMERICAL
    result with its reason and the time it happened, not a fall at the swing start."""
    start = designed.section_state(gait.state)
    events = designed.walk_step(*start).events
    swing = next(e[0] for e in events if e[1] == "swing")
    knee = next(e[0] for e in events if e[1] == "impact" and "knee_2" in e[2])
    mechanics = designed.mechanics
    real_impact = mechanics.impact

    def no_admissible_knee_impact(q, qd, active, new, anchors):
        if any(c.name.startswith("knee") for c in new):
            raise RuntimeError("no admissible set of contacts for this impact")
        return real_impact(q, qd, active, new, anchors)

    monkeypatch.setattr(mechanics, "impact", no_admissible_knee_impact)
    # the events in Python, whose impact is patched here (the C run meets a real one in
    # tests/symbolic/test_step_loop.py)
    monkeypatch.setattr(seven_link, "PYTHON_EVENTS", True)
    failed = designed.walk_step(*start)
    assert isinstance(failed, Fall) and failed.kind is FallKind.NUMERICAL
    assert "no admissible set" in failed.reason
    assert failed.time == pytest.approx(knee, abs=designed.dt)  # where it happened
    monkeypatch.undo()

    from dataclasses import replace

    # a hip servo far too stiff for the 4 ms RK4 step blows up in the first steps of the swing:
    # its rates pass MAX_RATE before the state turns non-finite, and before its wild state can
    # meet the hip's witness (a forward fall, under some BLAS kernels' rounding, before the rate
    # test); a divergence is dated at the start of the time step that blew up
    diverging = designed.with_control(replace(designed.control, hip_gains=(1e12, 15.0)))
    failed = diverging.step(gait.state)
    assert failed.kind is FallKind.NUMERICAL and "diverged" in failed.reason
    assert swing <= failed.time < swing + 3 * designed.dt


def test_a_fall_decided_at_the_fall_height_falls_at_the_old_rule_too(designed, gait):
    """FALL_HIP_HEIGHT ends a fall where its collapse begins: on random floors the same steps
    fall as under the old 0.3 m, of the same kinds and earlier, and the steps are bit for bit."""
    start = designed.section_state(gait.state)
    heights = np.random.default_rng(3).normal(size=40) * 9e-3
    walks = {}
    for fall_height in (FALL_HIP_HEIGHT, 0.3):
        state, outcomes = start, []
        for h in heights:
            step = designed.walk_step(*state, floor_height=h, fall_height=fall_height)
            outcomes.append(step)
            fell = isinstance(step, Fall)
            state = start if fell else (step.q, step.qd, list(step.active), step.anchors, step.pending)
        walks[fall_height] = outcomes
    falls = 0
    for new, old in zip(walks[FALL_HIP_HEIGHT], walks[0.3]):
        assert isinstance(new, Fall) == isinstance(old, Fall)
        if isinstance(new, Fall):
            if "hip dropped" in old.reason:
                falls += 1
                assert new.kind is old.kind and new.time < old.time
                assert new.reason == f"the hip dropped below {FALL_HIP_HEIGHT} m"
        else:
            assert np.array_equal(new.q, old.q) and np.array_equal(new.qd, old.qd)
            assert new.step_time == old.step_time
    assert falls >= 5  # the floors are rough enough to compare falls


@pytest.mark.parametrize("fall_height", [0.0, -0.1, 0.62, float("nan"), float("inf")])
def test_a_fall_height_off_the_leg_is_an_error(designed, gait, fall_height):
    with pytest.raises(ValueError, match="fall_height must lie between 0 and the leg length 0.62 m"):
        designed.walk_step(*designed.section_state(gait.state), fall_height=fall_height)


@pytest.mark.parametrize("tolerance", [0.0, -1e-12, float("nan"), float("inf")])
def test_an_event_tolerance_that_is_no_time_is_an_error(tolerance):
    with pytest.raises(ValueError, match="event_tolerance must be a positive finite time"):
        RealisticWalker(event_tolerance=tolerance)


def test_a_fall_carries_the_kind_and_time_of_the_fall(designed, gait):
    """A step-up throws the walker backwards: the hip reaches FALL_HIP_HEIGHT at the fall's time."""
    q, qd, active, anchors, pending = designed.section_state(gait.state)
    for h in (0.0, -0.01, 0.0, 0.0):
        record = []
        step = designed.walk_step(q, qd, active, anchors, pending, floor_height=h, record=record)
        if isinstance(step, Fall):
            break
        q, qd, active, anchors, pending = step.q, step.qd, list(step.active), step.anchors, step.pending
    assert step.kind is FallKind.BACKWARD and "hip dropped" in step.reason
    t_last, q_last, qd_last = record[-1][:3]
    assert step.time == pytest.approx(t_last, abs=designed.dt)
    assert q_last[1] == pytest.approx(FALL_HIP_HEIGHT, abs=0.02) and qd_last[0] < 0


def test_a_step_up_the_swing_foot_never_clears_is_a_trip(designed, gait):
    """A 100 mm step-up is higher than the swing foot lifts: the foot comes down on the old
    level, which the trial's floor does not have there, so the step is a forward fall (it once
    counted as a flat step), while a 10 mm step-up is cleared and walked."""
    q, qd, active, anchors, pending = designed.section_state(gait.state)
    trip = designed.walk_step(q, qd, active, anchors, pending, floor_height=-0.1)
    assert isinstance(trip, Fall) and trip.kind is FallKind.FORWARD and "tripped on a 100.0 mm step-up" in trip.reason
    assert trip.time == pytest.approx(gait.step_time, abs=0.05)
    cleared = designed.walk_step(q, qd, active, anchors, pending, floor_height=-0.01)
    assert not isinstance(cleared, Fall) and cleared.anchors[5] == pytest.approx(-0.01, abs=1e-15)


def test_the_nominal_gait_does_not_meet_the_knee_flexion_stop(gait):
    """The fixed point at -0.5 stored before the flexion stop existed (on OpenBLAS's SkylakeX
    kernels, every event located on the event value): the same to the rounding those two move
    (5e-10), and to 1e-10 this code's own on the Haswell kernels of tests/conftest.py, with the
    events located by symbolic.roots.event_root (which moved it by up to 2.6e-10 from the
    search before it, as far as the 1e-12 s of the event tolerance reach: see test_step_loop)."""
    before = [0.3217090498262509, -0.5585447974556546, -1.0494050343883583, 0.32564197315093524, -1.08282558923066, 0.0]
    now = [0.3217090498260179, -0.5585447974556549, -1.0494050343806463, 0.3256419731456766, -1.0828255892231036, 0.0]
    assert gait.state == pytest.approx(before, abs=5e-10)
    assert gait.state == pytest.approx(now, abs=1e-10)
    assert gait.step_time == pytest.approx(0.8484673176147111, abs=1e-10)


def test_a_falling_step_stops_its_knee_at_the_flexion_stop(designed, gait):
    """A 2 cm step-up: the walker falls backwards in the steps after it, its swing knee meets
    the flexion stop (without one it flexed on, as falling knees did to 6 rad and more) and
    never passes it."""
    from symbolic.seven_link import KNEE_FLEXION_LIMIT

    q, qd, active, anchors, pending = designed.section_state(gait.state)
    flexion = []
    for h in (0.0, -0.02, 0.0, 0.0):
        record = []
        step = designed.walk_step(q, qd, active, anchors, pending, floor_height=h, record=record)
        flexion += [max(r[1][6] - r[1][7], r[1][3] - r[1][4]) for r in record]
        if isinstance(step, Fall):
            break
        q, qd, active, anchors, pending = step.q, step.qd, list(step.active), step.anchors, step.pending
    assert isinstance(step, Fall) and step.kind is FallKind.BACKWARD
    assert max(flexion) == pytest.approx(KNEE_FLEXION_LIMIT, abs=1e-8)


@pytest.mark.parametrize(
    "options, message",
    [
        ({"max_iterations": -1}, "max_iterations"),
        ({"max_iterations": 2.5}, "max_iterations"),
        ({"tol": 0.0}, "tol"),
        ({"tol": float("nan")}, "tol"),
    ],
)
def test_the_gait_design_refuses_bad_options(options, message):
    with pytest.raises(ValueError, match=message):
        design_gait(RealisticWalker(), **options)


def test_a_setup_carries_controller_changes_in_one_written_form():
    given = RealisticSetup(control={"hip_gains": [211, 18.8], "push_off_range": 0.4})
    assert given.control == (("hip_gains", (211, 18.8)), ("push_off_range", 0.4))
    assert RealisticSetup(control=[["push_off_range", 0.4], ["hip_gains", (211, 18.8)]]) == given
    for bad, match in (
        ({"retraction_speed": 0.1}, "not a RealisticControl field"),
        ({"knee_gain": 1.0}, "not a RealisticControl field"),
        ([("push_off_range", 0.4), ("push_off_range", 0.5)], "changed twice"),
        ({"ankle_gains": (0.5, float("nan"))}, "ankle_gains must be two finite gains"),
        ({"extra_knot": (0.9, 0.5)}, "must come before the join"),
        (3.0, "pairs or a dict"),
    ):
        with pytest.raises(ValueError, match=match):
            RealisticSetup(control=bad)
    with pytest.raises(ValueError, match="hip spring"):
        RealisticSetup(hip_stiffness=10.0, control={"hip_spring": 5.0})


def test_a_setups_controller_changes_reach_the_designed_walker():
    """The changes replace the default controller's fields before the gait design; the design then
    solves the push-off torque and phi* for them, as for the default."""
    from symbolic.realistic_probe import ControlVariant

    changes = {"hip_gains": (211.0, 18.8), "extra_knot": (0.401, 0.616), "push_off_range": 0.402}
    walker = designed_walker(RealisticSetup(retraction_speed=-0.4, control=changes))
    assert walker.control.hip_gains == (211.0, 18.8) and walker.control.push_off_range == 0.402
    default = designed_walker(RealisticSetup(retraction_speed=-0.4))
    assert abs(walker.control.push_off_torque - default.control.push_off_torque) > 1e-3
    step = walker.step(walker.nominal_state)
    assert np.max(np.abs(step.next_state - walker.nominal_state)) < 1e-9
    same = ControlVariant.of(**changes)(-0.4)
    assert same.control == walker.control and np.array_equal(same.nominal_state, walker.nominal_state)


def test_a_design_that_converges_at_its_last_newton_step_is_a_gait(monkeypatch):
    """``max_iterations`` counts Newton steps, and the residual after the last one is tested
    too: a design that needs N steps succeeds with max_iterations = N and fails with N - 1
    (the test had been skipped after the last step, so the controller study counted gaits
    converged to 3e-12 as "no gait" edges)."""
    import symbolic.realistic_walker as realistic_walker
    from symbolic.realistic_walker import GaitDesignFailed

    updates = []
    lstsq = np.linalg.lstsq

    walker = RealisticWalker(RealisticWalkerParameters(), RealisticControl(retraction_speed=-0.5))
    unknowns = len(walker.nominal_state) + 2  # the state, the push-off torque and phi*

    def counted(a, *args, **kwargs):
        if np.shape(a) == (unknowns, unknowns):  # a Newton step's (the projections solve 9 columns)
            updates.append(1)
        return lstsq(a, *args, **kwargs)

    monkeypatch.setattr(realistic_walker.np.linalg, "lstsq", counted)
    design_gait(walker)
    n = len(updates)
    monkeypatch.setattr(realistic_walker.np.linalg, "lstsq", lstsq)
    assert n >= 2
    designed, v = design_gait(walker, max_iterations=n)
    assert np.max(np.abs(designed.step(v).next_state - v)) < 1e-9
    with pytest.raises(GaitDesignFailed, match=f"no convergence in {n - 1} iterations"):
        design_gait(walker, max_iterations=n - 1)
