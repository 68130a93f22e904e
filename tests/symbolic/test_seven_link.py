"""The seven-link walker's mode-switching mechanics: energy, contacts, impacts, time steps."""

import math

import numpy as np
import pytest

from symbolic.seven_link import HEEL, HIP, KNEE_LATCH, TOE, RealisticWalkerParameters, SevenLinkMechanics


@pytest.fixture(scope="module")
def mechanics():
    return SevenLinkMechanics()


def single_stance(mechanics, lean=0.05, trailing=-0.25):
    """Foot 1 flat on the floor, both knees latched, leg 2 swung back off the floor, at rest."""
    p = mechanics.parameters
    q = np.zeros(9)
    q[0], q[1] = -0.6 * math.sin(lean), p.foot_radius + 0.6 * math.cos(lean)
    q[3] = q[4] = lean
    q[6] = q[7] = trailing
    q[2] = 0.5 * (q[3] + q[6])
    anchors = np.array([-p.heel_ankle, p.foot_length - p.heel_ankle, 0.0, 0.0, 0.0, 0.0])
    return q, np.zeros(9), [HIP, KNEE_LATCH["1"], KNEE_LATCH["2"], HEEL["1"], TOE["1"]], anchors


def test_continuous_phase_conserves_energy_on_its_constraints(mechanics):
    q, qd, active, anchors = single_stance(mechanics)
    e0 = mechanics.energy(q, qd)
    q1, qd1, active1, anchors1, events = mechanics.simulate(q, qd, active, anchors, 0.06)
    assert events == []  # no contact change yet
    assert abs(mechanics.energy(q1, qd1) - e0) < 1e-6 * abs(e0)
    phi = mechanics.terms(q1, qd1, np.zeros(3), anchors1)[4]
    rows = [r for c in active1 for r in c.rows]
    assert np.max(np.abs(phi[rows])) < 1e-9
    assert qd1[3] > 0  # it falls forwards over the stance foot


def test_trailing_toe_strikes_and_impacts_only_dissipate(mechanics):
    q, qd, active, anchors = single_stance(mechanics)
    e0 = mechanics.energy(q, qd)
    q1, qd1, _, _, events = mechanics.simulate(q, qd, active, anchors, 0.07)
    assert events and events[0][1] == "impact" and events[0][2][0] == "toe_2"
    assert 0.06 < events[0][0] < 0.07
    assert mechanics.energy(q1, qd1) < e0


def test_double_support_on_two_flat_feet_does_not_chatter(mechanics):
    """Both feet flat, knees latched, ankles free: a closed chain with redundant contacts.
    The legs tip about the ankles with the feet flat; no contact is released or re-made."""
    p = mechanics.parameters
    q = np.array([0.0, p.leg_length, 0, 0, 0, 0, 0, 0, 0.0])
    anchors = np.array([-p.heel_ankle, p.foot_length - p.heel_ankle] * 2 + [0.0, 0.0])
    active = [HIP, KNEE_LATCH["1"], KNEE_LATCH["2"], HEEL["1"], TOE["1"], HEEL["2"], TOE["2"]]
    e0 = mechanics.energy(q, np.zeros(9))
    q1, qd1, active1, _, events = mechanics.simulate(q, np.zeros(9), active, anchors, 0.2)
    assert events == [] and len(active1) == len(active)
    assert q1[0] < 0  # the upper body's CoM is behind the hip: it tips backwards
    assert abs(mechanics.energy(q1, qd1) - e0) < 1e-9 * abs(e0)


def test_realistic_walker_start_state_and_trajectory():
    """A consistent heel-strike start state, and the hip trajectory through the nominal point."""
    from symbolic.realistic_walker import RealisticWalker, desired_interleg

    walker = RealisticWalker()
    q, qd, active, anchors = walker.initial_state()
    phi = walker.mechanics.terms(q, qd, np.zeros(3), anchors)[4]
    rows = [r for c in active for r in c.rows]
    assert np.max(np.abs(phi[rows])) < 1e-10
    J = walker.mechanics.terms(q, qd, np.zeros(3), anchors)[2]
    assert np.max(np.abs(J[rows] @ qd)) < 1e-10
    c = walker.control
    angle, rate = desired_interleg(c, c.step_time, -0.3, 0.0)
    assert angle == pytest.approx(c.interleg_angle)
    assert rate == pytest.approx(c.retraction_speed * c.interleg_angle / c.step_time)


def test_realistic_walker_converges_to_a_limit_cycle():
    """From the start state the walker settles, step after step, into a gait: every step goes
    through push-off, swing, knee impact and heel strike, and the step time converges."""
    from symbolic.realistic_walker import RealisticWalker, WalkingStep

    walker = RealisticWalker()
    q, qd, active, anchors = walker.initial_state(0.3)
    times = []
    for _ in range(12):
        step = walker.walk_step(q, qd, active, anchors)
        assert isinstance(step, WalkingStep), step
        assert "swing" in [e[1] for e in step.events]
        assert any(e[1] == "impact" and "knee_2" in e[2] for e in step.events)  # knee impact
        times.append(step.step_time)
        q, qd, active, anchors = step.q, step.qd, list(step.active), step.anchors
    assert 0.8 < times[-1] < 0.95
    assert abs(times[-1] - times[-2]) < 1e-4 < abs(times[1] - times[0])


def test_a_walking_step_is_converged_in_the_time_step():
    """Events are located by bisection and each phase starts at its exact time, so one step
    gives the same step time at 1 ms and 0.5 ms."""
    from symbolic.realistic_walker import RealisticWalker

    steps = []
    for dt in (1e-3, 5e-4):
        walker = RealisticWalker(dt=dt)
        steps.append(walker.walk_step(*walker.initial_state(0.3)))
    assert steps[0].step_time == pytest.approx(steps[1].step_time, abs=1e-5)
    assert steps[0].qd == pytest.approx(steps[1].qd, abs=1e-4)


def test_a_diverging_integration_is_an_error_not_a_nan(mechanics):
    """A non-finite state stops the run with a reason (the walkers turn it into a typed fall)."""
    q, qd, active, anchors = single_stance(mechanics)
    with pytest.raises(RuntimeError, match="diverged"):
        mechanics.simulate(q, qd, active, anchors, 0.01, law_parameters=[np.nan, 0.0, 0.0])


def test_a_knee_stop_and_its_latch_get_their_own_mode_views(mechanics):
    """Same name, same row: the stop is unilateral (the release test covers it), the latch is not."""
    from symbolic.seven_link import KNEE_STOP

    q, _, active, anchors = single_stance(mechanics)
    latched = mechanics.masks(q, active, anchors)
    stopped = mechanics.masks(q, [KNEE_STOP["2"] if c.name == "knee_2" else c for c in active], anchors)
    assert len(latched.floor) == 2 and len(stopped.floor) == 3
    assert KNEE_STOP["2"].normal_row in stopped.floor


def test_a_knee_meets_its_flexion_stop_with_an_impact_and_never_passes_it(mechanics):
    """A free swing knee flexing at 8 rad/s from 1.2 rad: energy is conserved until it meets
    the stop at 1.75 rad, where an impact only dissipates; the knee never flexes further."""
    from symbolic.seven_link import KNEE_FLEXION, KNEE_FLEXION_LIMIT

    assert KNEE_FLEXION_LIMIT == mechanics.parameters.knee_flexion_limit == 1.75
    q, qd, active, anchors = single_stance(mechanics)
    active = [c for c in active if c is not KNEE_LATCH["2"]]
    q[7] = q[8] = q[6] - 1.2
    qd[7] = -8.0
    e0 = mechanics.energy(q, qd)
    record = []
    q1, qd1, _, _, events, _ = mechanics.simulate_until(q, qd, active, anchors, 0.15, record=record)
    t_stop, kind, names, loss = events[0]
    assert kind == "impact" and names[0] == KNEE_FLEXION["2"].name and loss > 0
    assert 0.1 < t_stop < 0.12
    before = [mechanics.energy(r[1], r[2]) for r in record if r[0] < t_stop]
    assert np.max(np.abs(np.array(before) - e0)) < 1e-6 * abs(e0)
    flexion = np.array([r[1][6] - r[1][7] for r in record])
    assert flexion.max() == pytest.approx(KNEE_FLEXION_LIMIT, abs=1e-8)  # reached, never passed
    assert all(e[3] >= 0 for e in events) and mechanics.energy(q1, qd1) < e0
    with pytest.raises(ValueError, match="knee_flexion_limit"):
        type(mechanics.parameters)(knee_flexion_limit=4.0)


def test_the_flexion_stops_are_closing_candidates_and_too_many_contacts_are_an_error(mechanics):
    from symbolic.seven_link import KNEE_FLEXION, KNEE_STOP

    q, _, active, anchors = single_stance(mechanics)
    view = mechanics.masks(q, active, anchors)
    assert {KNEE_FLEXION["1"].normal_row, KNEE_FLEXION["2"].normal_row} <= set(view.closing)
    crowded = [HIP, KNEE_LATCH["1"], KNEE_STOP["2"], HEEL["1"], TOE["1"], HEEL["2"], TOE["2"]]
    with pytest.raises(RuntimeError, match="5 unilateral contacts"):
        mechanics.masks(q, crowded, anchors)


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("gravity", 0.0, "gravity must be a positive finite number"),
        ("body_mass", -8.0, "body_mass must be a positive finite number"),
        ("foot_radius", float("nan"), "foot_radius must be a positive finite number"),
        ("upper_leg_com", -0.1, "upper_leg_com must be a non-negative finite number"),
        ("body_com_offset", float("inf"), "body_com_offset must be a finite number"),
    ],
)
def test_table_one_parameters_are_checked_by_name(name, value, message):
    with pytest.raises(ValueError, match=message):
        RealisticWalkerParameters(**{name: value})
    # a centre of mass at its joint and an offset of either sign are physical
    RealisticWalkerParameters(upper_leg_com=0.0, body_com_offset=0.02, foot_com_offset=-0.01)


def test_the_quiet_end_flag_decides_as_simulate_until():
    """The compiled quiet test (one flag from the start's and the step's ends) against
    simulate_until's own rules: the start's release margin, the end's closing gap and release
    margin (a tolerance past the threshold), and finite numbers; NaNs and infinities anywhere
    give no quiet end."""
    import math

    import casadi as ca

    from symbolic.compiled import CompiledFunction
    from symbolic.contacts import RELEASE_TOLERANCE
    from symbolic.seven_link import quiet_end

    start, end = ca.MX.sym("start", 5), ca.MX.sym("end", 5)
    flag = CompiledFunction(ca.Function("quiet_end_check", [start, end], [quiet_end(start, end)]))

    def rules(s, e):
        with np.errstate(invalid="ignore"):
            finite = math.isfinite(s.sum() + e.sum())
        return bool(s[-1] >= 0 and min(e[-2], e[-1] + RELEASE_TOLERANCE) >= 0 and finite)

    rng = np.random.default_rng(0)
    for k in range(600):
        s, e = rng.normal(size=5), rng.normal(size=5)
        if k % 5 == 0:
            s[rng.integers(5)] = rng.choice([np.nan, np.inf, -np.inf])
        if k % 7 == 0:
            e[rng.integers(5)] = rng.choice([np.nan, np.inf, -np.inf])
        if k % 11 == 0:
            e[-1] = -RELEASE_TOLERANCE
        if k % 13 == 0:
            s[-1] = 0.0
        assert bool(flag(s, e)[0]) == rules(s, e)


def test_a_saved_graph_is_built_once_and_read_back_as_built(tmp_path, monkeypatch, recwarn):
    """symbolic.compiled.saved_functions: the first call builds and saves, the next one reads the
    file back without building (Functions that give the built ones' numbers bit for bit), a new
    key is a new file, and a damaged file is built again with a warning."""
    import casadi as ca

    from symbolic.compiled import saved_functions

    monkeypatch.setenv("SWINGLEG_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 3)
    built = []

    def build():
        built.append(1)
        return [ca.Function("f", [x], [ca.sin(x) * x[0] + ca.exp(x[2])]), ca.Function("g", [x], [ca.sumsqr(x)])]

    first = saved_functions("graph", b"one", build)
    again = saved_functions("graph", b"one", build)
    assert len(built) == 1 and [f.name() for f in again] == ["f", "g"]
    value = np.array([0.3, -1.7, 2.2])
    for a, b in zip(first, again):
        assert np.array_equal(np.array(a(value)), np.array(b(value)))
    saved_functions("graph", b"two", build)
    files = sorted(tmp_path.glob("graph_*.casadi"))
    assert len(built) == 2 and len(files) == 2
    for path in files:
        path.write_text("not a serialized Function")
    assert [f.name() for f in saved_functions("graph", b"one", build)] == ["f", "g"] and len(built) == 3
    assert any("could not be read back" in str(w.message) for w in recwarn.list)


def test_the_saved_step_graph_is_the_one_the_model_builds(mechanics):
    """The seven-link step and start that SevenLinkMechanics reads from the cache give the numbers
    of the graph built from the model's terms now, bit for bit, at random inputs."""
    from symbolic.compiled import cache_dir

    assert list(cache_dir().glob("seven_link_graph_*.casadi"))  # saved when the fixture was made
    loaded = SevenLinkMechanics(mechanics.parameters)  # so this one reads it back
    step, start = loaded._step_function(loaded._terms_function)
    rng = np.random.default_rng(3)
    for built, saved in ((step, loaded._step.function), (start, loaded._start.function)):
        assert built.n_instructions() == saved.n_instructions()
        for _ in range(5):
            args = [rng.normal(size=built.size1_in(i)) for i in range(built.n_in())]
            assert np.array_equal(np.array(built(*args)), np.array(saved(*args)))
