"""Coulomb friction at the floor contacts: the cone, the impact law, its energy, and the rigid limit."""

import math
import re

import numpy as np
import pytest

import symbolic.seven_link as seven_link
from symbolic.contacts import (
    IMPACT_TOLERANCE,
    Constraint,
    SharedInverse,
    check_friction,
    cone_margins,
    friction_accelerations,
    friction_impact,
    friction_release,
    impulse_groups,
    sliding,
    sticking,
)
from symbolic.realistic_walker import (
    RealisticSetup,
    RealisticWalker,
    RealisticWalkerParameters,
    WalkingStep,
    designed_walker,
)
from symbolic.seven_link import _FORCES, _Q, _QD, _U

G = 9.81
POINT = Constraint("point", (0, 1), normal_row=1)


def point_mass(mass=2.0, push=0.0):
    """A point mass on the floor: q = (x, y), row 0 the tangential, row 1 the normal one."""
    return np.diag([mass, mass]), np.array([push, -mass * G]), np.eye(2), np.zeros(2)


@pytest.mark.parametrize("bad", [0.0, -0.5, float("nan"), "0.6", True])
def test_the_coefficient_is_positive_and_a_bad_one_is_named(bad):
    for build in (RealisticWalkerParameters, RealisticSetup):
        with pytest.raises(ValueError, match=f"friction .*got {re.escape(repr(bad))}"):
            build(friction=bad)
    # None, the default, and infinity are rigid no-slip contact
    assert RealisticWalkerParameters(friction=None) == RealisticWalkerParameters()
    assert check_friction(math.inf) is None and check_friction(0.6) == 0.6


@pytest.mark.parametrize(
    ("before", "after", "impulse"),
    [
        ((1.0, -3.0), (0.0, 0.0), (-2.0, 6.0)),  # inside the cone (|1| <= 0.5 |-3|): it sticks
        ((3.0, -1.0), (2.5, 0.0), (-1.0, 2.0)),  # steep: slides on, slowed by mu |vy| = 0.5
        ((-3.0, -1.0), (-2.5, 0.0), (1.0, 2.0)),
    ],
)
def test_a_point_mass_hitting_the_floor_sticks_or_slides_with_the_analytic_velocity(before, after, impulse):
    """Plastic Coulomb impact of a mass m: P_n = -m vy; it sticks when |vx| <= mu |vy|, else it
    slides with vx+ = vx - mu |vy| sign(vx), the impulse on the cone's edge."""
    M, _, J, _ = point_mass()
    out = friction_impact(M, J, np.array(before), [], [POINT], 0.5)
    assert out.qd == pytest.approx(after, abs=1e-12)
    assert out.impulses["point"] == pytest.approx(impulse, abs=1e-12)
    assert out.active[0].sliding == int(np.sign(after[0]))


def test_a_sliding_mass_decelerates_at_mu_g_then_sticks_and_a_strong_push_slides_it():
    mu = 0.5
    M, f, J, Jd = point_mass()
    sliding_right = sliding(POINT, 1)
    # sliding: friction -mu m g against the slip, the normal row kept
    assert friction_release(M, f, J, Jd, np.array([1.0, 0.0]), [sliding_right], mu) == [sliding_right]
    qdd, force = friction_accelerations(M, f, J, Jd, [sliding_right], mu)
    assert qdd == pytest.approx([-mu * G, 0.0]) and force == pytest.approx([2.0 * G])
    # its slip has just turned back: with no push the sticking force (zero) is inside the cone
    assert friction_release(M, f, J, Jd, np.array([-1e-6, 0.0]), [sliding_right], mu) == [POINT]
    # from rest, a push below mu m g is held, one above it slides the mass along the push
    for push, expected in ((0.9 * mu * 2 * G, [POINT]), (1.1 * mu * 2 * G, [sliding_right])):
        M, f, J, Jd = point_mass(push=push)
        assert friction_release(M, f, J, Jd, np.zeros(2), [POINT], mu) == expected
    qdd = friction_accelerations(M, f, J, Jd, [sliding_right], mu)[0]
    assert qdd[0] == pytest.approx((1.1 - 1.0) * mu * G)
    assert sticking(sliding_right) == POINT and sliding(POINT, 1) is sliding_right


def _rod(angle):
    """A rod (mass 1, length 1) at ``angle`` from the vertical with its lower end on the floor:
    q = (x, y, angle) of its centre, rows: the end's horizontal and vertical positions."""
    M = np.diag([1.0, 1.0, 1.0 / 12])
    # end = centre + 0.5 (sin angle, -cos angle)
    J = np.array([[1.0, 0.0, 0.5 * math.cos(angle)], [0.0, 1.0, 0.5 * math.sin(angle)]])
    return M, J


def test_every_friction_impact_lies_in_the_cone_and_never_adds_energy():
    """A tilted rod striking the floor with its end, over angles, velocities and coefficients:
    the impulse lies in the cone (on its edge when sliding, against the post-impact slip),
    the end stops vertically, and the kinetic energy never grows."""
    rng = np.random.default_rng(3)
    end = Constraint("end", (0, 1), normal_row=1)
    slid = 0
    for _ in range(300):
        M, J = _rod(rng.uniform(-1.2, 1.2))
        qd = rng.normal(size=3)
        if J[1] @ qd > -0.05:  # the end must strike
            qd[1] -= J[1] @ qd + rng.uniform(0.05, 2.0)
        mu = rng.choice([0.1, 0.4, 0.8, 2.0])
        out = friction_impact(M, J, qd, [], [end], mu)
        t, n = out.impulses["end"]
        assert n >= -IMPACT_TOLERANCE and abs(t) <= mu * n + 1e-12
        assert J[1] @ out.qd == pytest.approx(0.0, abs=1e-12)
        contact = out.active[0]
        if contact.sliding:
            slid += 1
            assert t == pytest.approx(-mu * contact.sliding * n)
            assert contact.sliding * (J[0] @ out.qd) >= -1e-12  # friction opposes the slip after
        else:
            assert J[0] @ out.qd == pytest.approx(0.0, abs=1e-12)
        assert 0.5 * out.qd @ M @ out.qd <= 0.5 * qd @ M @ qd + 1e-12
    assert 50 < slid < 250  # both laws were exercised


def test_a_shared_inverse_solves_every_sliding_set_of_a_random_system():
    """One ``M⁻¹ [f, Jᵀ]`` serves every set a decision tries: for random masses and rows, each
    set's answer satisfies its KKT equations (M x = f + Baᵀ force, Ja x = bottom, the sliding
    rows' forces along n - mu s t) to rounding."""
    rng = np.random.default_rng(7)
    contacts = [Constraint(f"c{k}", (2 * k, 2 * k + 1), normal_row=2 * k + 1) for k in range(2)]
    for _ in range(20):
        a = rng.normal(size=(6, 6))
        M, J, f = a @ a.T + 6 * np.eye(6), rng.normal(size=(4, 6)), rng.normal(size=6)
        bottom = rng.normal(size=4)
        shared, mu = SharedInverse(M, J, f), rng.uniform(0.2, 1.5)
        for s0, s1 in [(0, 0), (1, 0), (0, -1), (-1, 1)]:
            active = [sliding(c, s) if s else c for c, s in zip(contacts, (s0, s1))]
            rows = [r for c in active for r in c.rows]
            x, force = shared.solve(active, mu, bottom[: len(rows)])
            B = np.array(J[rows])
            for i, c in enumerate(active):
                if c.sliding:
                    B[rows.index(c.normal_row)] -= mu * c.sliding * J[c.tangential_row]
            assert np.max(np.abs(M @ x - f - B.T @ force)) < 1e-12 * np.max(np.abs(M))
            assert np.max(np.abs(J[rows] @ x - bottom[: len(rows)])) < 1e-12


@pytest.fixture(scope="module")
def rigid():
    return designed_walker(RealisticSetup(retraction_speed=-0.4))


def _walk_step(walker, rigid):
    return walker.walk_step(*walker.section_state(rigid._nominal_state))


def test_a_very_large_coefficient_walks_the_rigid_step_up_to_the_painleve_case(rigid):
    """With mu = 1e6 no contact slides and the step is the rigid one (the continuous phases
    differ only by the sliding columns' solve), event for event to 1e-9 s, up to the knee
    impact. There the rigid rule keeps the stance heel pulling on the floor (the Painlevé
    case: no admissible set); friction finds it sliding forwards with the floor pushing, until
    the toe lands about 9 ms later: the one slide of the step."""
    frictional = RealisticWalker(RealisticWalkerParameters(friction=1e6), rigid.control, dt=rigid.dt)
    a, b = _walk_step(rigid, rigid), _walk_step(frictional, rigid)
    knee = next(i for i, e in enumerate(a.events) if e[1] == "impact" and e[2][0] == "knee_2")
    assert [e[1:3] for e in a.events[: knee + 1]] == [e[1:3] for e in b.events[: knee + 1]]
    assert np.max(np.abs([x[0] - y[0] for x, y in zip(a.events[: knee + 1], b.events[: knee + 1])])) < 1e-9
    slides = [e for e in b.events if e[1] in ("slide", "stick")]
    assert [e[1:3] for e in slides] == [("slide", ("heel_1",))]
    assert slides[0][0] == b.events[knee][0]
    toe = b.events[knee + 2]
    assert toe[1:3] == ("impact", ("toe_1",)) and 0 < toe[0] - slides[0][0] < 0.015


def test_a_frictional_step_keeps_its_forces_in_the_cone_and_both_loops_agree(rigid, monkeypatch):
    """mu = 2 on the rigid gait's first step (its impacts slide): every sticking foot's force at
    every time step lies within the cone (to the event location's tolerance), every impact
    dissipates, and the compiled loop gives the Python loop's numbers to the bit."""
    mu = 2.0
    walker = RealisticWalker(RealisticWalkerParameters(friction=mu), rigid.control, dt=rigid.dt)
    m = walker.mechanics
    monkeypatch.setattr(m, "impact_log", [])
    compiled = _walk_step(walker, rigid)
    assert {"slide", "stick"} & {e[1] for e in compiled.events}
    assert all(e[3] >= -1e-12 for e in compiled.events if e[1] == "impact")
    # every impact's foot impulses lie in the cone, and some on its edge (a foot slid)
    feet = [impulse_groups(r, lambda c: c.name[-1]) for _, _, r in m.impact_log]
    assert len(feet) >= 5 and all(mu * abs(n) - abs(t) >= -1e-9 for f in feet for t, n in f.values())
    assert any(abs(mu * abs(n) - abs(t)) < 1e-12 for f in feet for t, n in f.values())
    margins = []

    class Spy:
        def __init__(self, inner):
            self.inner = inner

        def call_flat(self, start, mode):
            out = self.inner.call_flat(start, mode)
            stick = mode[-16:-14]  # the friction inputs end the mode: slide (13), stick (2), slip (13), mu
            forces = out[_FORCES]
            for foot, (heel, toe) in enumerate(((3, 5), (7, 9))):
                if stick[foot]:
                    margins.append(mu * abs(forces[heel + 1] + forces[toe + 1]) - abs(forces[heel] + forces[toe]))
            assert np.all(np.isfinite(out[_U]))
            return out

    monkeypatch.setattr(seven_link, "PYTHON_LOOP", True)
    monkeypatch.setattr(m, "_step", Spy(m._step))
    python = _walk_step(walker, rigid)
    assert np.array_equal(python.q, compiled.q) and np.array_equal(python.qd, compiled.qd)
    assert len(margins) > 100 and min(margins) > -1e-6


def test_cone_margins_sum_a_flat_foot_and_use_the_normal_force_magnitude():
    heel, toe = Constraint("heel_1", (3, 4), normal_row=4), Constraint("toe_1", (5, 6), normal_row=6)
    # a flat foot's tangential force sits on one row (the rows are dependent): only the sum counts
    margins = cone_margins([heel, toe], np.array([3.0, 2.0, 0.0, 2.0]), 0.5, lambda c: c.name[-1])
    assert margins == {"1": pytest.approx(0.5 * 4.0 - 3.0)}
    with pytest.raises(ValueError, match="not a floor contact"):
        sliding(Constraint("knee_1", (1,), normal_row=1), 1)


def test_the_commands_take_a_coefficient_for_the_realistic_walker_only(tmp_path):
    from linsys.cli import BadInput
    from linsys.commands import gsn_parser, run_gsn
    from linsys.rejection import build_parser, run_rejection
    from symbolic.models import build_walker, parameters_of

    args = build_parser().parse_args(["--model", "simple", "--friction", "0.8", "--out", str(tmp_path)])
    assert args.friction == 0.8
    with pytest.raises(BadInput, match="--friction applies to the realistic model only"):
        run_rejection(args)
    with pytest.raises(BadInput, match="--friction applies to the realistic model only"):
        run_gsn(gsn_parser().parse_args(["--friction", "0.8", "--no-figures"]))
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--friction", "0"])
    # the coefficient travels by name, as every parameter of a task
    walker = build_walker("realistic", {"retraction_speed": -0.4, "friction": 5.0})
    assert parameters_of(walker)["friction"] == 5.0 and walker.mechanics.friction == 5.0


def test_a_rubber_sole_has_a_gait_with_a_stronger_push_off(monkeypatch):
    """At FRICTION_RUBBER (0.6) the sliding feet take more push-off: designed from the rigid
    gait's torque (3.09 N m) the walker falls backward, so the design tries stronger push-offs
    (realistic_walker.PUSH_OFF_RETRIES) and finds a gait with 5.075 N m, a fixed point to 1e-9
    with both section multipliers inside the unit circle."""
    from symbolic import realistic_walker
    from symbolic.fixed_point import fixed_point
    from symbolic.realistic_walker import GaitDesignFailed
    from symbolic.seven_link import FRICTION_RUBBER
    from symbolic.walker import FallKind

    setup = RealisticSetup(retraction_speed=0.0, friction=FRICTION_RUBBER)
    walker = designed_walker(setup)
    gait = fixed_point(walker)
    assert gait.residual < 1e-9
    assert walker.control.push_off_torque == pytest.approx(5.075, abs=1e-3)
    multipliers = np.linalg.eigvals(walker.step(gait.state, jacobian=True).derivative("next_state")[:, :-1])
    assert np.max(np.abs(multipliers)) < 0.25
    monkeypatch.setattr(realistic_walker, "PUSH_OFF_RETRIES", ())
    with pytest.raises(GaitDesignFailed, match="falls during the design") as failed:
        designed_walker(setup)
    assert failed.value.fall is FallKind.BACKWARD


@pytest.mark.parametrize("foot_1", [0, 1, -1])
@pytest.mark.parametrize("foot_2", [0, 1, -1])
def test_the_compiled_step_solves_each_friction_state_as_the_python_algebra(rigid, foot_1, foot_2):
    """The compiled step's accelerations and floor forces at a double stance (the heel strike's
    three floor contacts) with each foot sticking or sliding either way are
    :func:`friction_accelerations`' (its Woodbury form of the sliding columns against the
    general solve), to rounding: the normal forces and each foot's tangential sum (a flat foot's
    two tangential rows share one direction, which only their sum has)."""
    mu = 0.6
    walker = RealisticWalker(RealisticWalkerParameters(friction=mu), rigid.control, dt=rigid.dt)
    m = walker.mechanics
    q, qd, active, anchors, pending = walker.section_state(rigid._nominal_state)
    signs = {"1": foot_1, "2": foot_2}
    active = [sliding(c, signs[c.name[-1]]) if c.floor and signs[c.name[-1]] else c for c in active + list(pending)]
    q, qd = m.project(q, qd, active, anchors)
    mode = np.empty(m.step_functions[0].size1_in(1))
    m.fill_mode(mode, m.masks(q, active, anchors), anchors, np.zeros(m.n_law_parameters), True)
    out = m._start.call_flat(np.concatenate([q, qd, np.zeros(9), [0.0, 0.0]]), mode)
    M, f, J, Jd = m.terms(out[_Q], out[_QD], out[_U], anchors)[:4]
    qdd, force = friction_accelerations(M, f, J, Jd, active, mu)
    rows = [r for c in active for r in c.rows]
    python, compiled = np.zeros(seven_link.N_ROWS), out[_FORCES]
    python[rows] = force
    assert np.max(np.abs(out[18:27] - qdd)) < 1e-10 * np.max(np.abs(qdd))
    scale = np.max(np.abs(python))
    normals = [4, 6, 8, 10]
    assert np.max(np.abs(compiled[normals] - python[normals])) < 1e-10 * scale
    for heel, toe in ((3, 5), (7, 9)):
        assert compiled[heel] + compiled[toe] == pytest.approx(python[heel] + python[toe], abs=1e-10 * scale)


def test_the_c_friction_decisions_walk_as_the_python_ones(monkeypatch):
    """The friction release test and impact of ``mechanics_core.c`` against
    :func:`~symbolic.contacts.friction_release` and :func:`~symbolic.contacts.friction_impact`
    on a rubber sole's random-floor walk (sliding and sticking feet, about a hundred decisions):
    the same states, events and impacts, bit for bit."""
    walker = designed_walker(RealisticSetup(retraction_speed=-0.4, friction=seven_link.FRICTION_RUBBER))
    m = walker.mechanics
    if m._c_friction is None:
        pytest.skip("the C core has no numpy LAPACK here: the decisions are Python's")
    heights = np.random.default_rng(4).uniform(-0.002, 0.002, 6)

    def walk():
        monkeypatch.setattr(m, "impact_log", [])
        q, qd, active, anchors, pending = walker.section_state(walker.nominal_state)
        steps = []
        for h in heights:
            step = walker.walk_step(q, qd, active, anchors, pending, floor_height=float(h))
            steps.append(step)
            assert isinstance(step, WalkingStep), step
            q, qd, active, anchors, pending = step.q, step.qd, list(step.active), step.anchors, step.pending
        return steps, m.impact_log

    in_c, c_impacts = walk()
    monkeypatch.setattr(seven_link, "PYTHON_EVENTS", True)
    in_python, python_impacts = walk()
    assert {"slide", "stick"} <= {e[1] for s in in_c for e in s.events}
    for a, b in zip(in_c, in_python):
        assert np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd) and a.events == b.events
    assert len(c_impacts) == len(python_impacts) > 20
    for (_, _, a), (_, _, b) in zip(c_impacts, python_impacts):
        assert a.active == b.active and a.released == b.released and np.array_equal(a.qd, b.qd)
        assert a.impulses.keys() == b.impulses.keys()
        assert all(np.array_equal(a.impulses[k], b.impulses[k]) for k in a.impulses)


def test_friction_resolves_the_painleve_case_by_a_sliding_heel():
    """Rigid contact keeps the stance heel pulling on the floor after the knee impact (about
    -60 N; released it would accelerate into the floor: no admissible set). With MU = 2 the
    release decision searches the friction states there and finds the heel sliding forwards
    with a pushing floor: every decision of the step keeps only contacts the floor pushes, one
    by that search, and the step logs the heel's slide."""
    from symbolic.contacts import RELEASE_TOLERANCE, _choice, kkt_solver

    walker = designed_walker(RealisticSetup(retraction_speed=-0.4, friction=2.0))
    m = walker.mechanics
    decisions = []
    decide = m.friction_release

    def recorded(q, qd, u, active, anchors):
        kept = decide(q, qd, u, active, anchors)
        decisions.append((m.terms(q, qd, u, anchors)[:4], list(active), kept))
        return kept

    m.friction_release = recorded
    try:
        step = walker.walk_step(*walker.section_state(walker.nominal_state))
    finally:
        del m.friction_release
    searched = 0
    for (M, f, J, Jd), active, kept in decisions:
        solve = kkt_solver(M, f, J, Jd, 2.0)
        force, _ = solve(kept)
        assert all(force(c) >= -RELEASE_TOLERANCE for c in kept if c.unilateral)
        if not _choice(active, solve)[1]:
            searched += 1
            assert any(c.name == "heel_1" and c.sliding == 1 for c in kept)
    assert searched >= 1
    assert any(e[1] == "slide" and e[2] == ("heel_1",) for e in step.events)


def test_an_impact_that_makes_no_contact_twice_at_one_instant_is_a_numerical_failure(monkeypatch):
    """A frictional impact can release the very contacts it met. Where it makes no contact and
    releases none, the same gap is located again at the same instant, and before, the run went
    round that 262,144 times (about two minutes) before it failed; one controller of the
    rubber-sole study met it in a design. Now the second such impact at one instant fails the
    run, at that instant, with its reason."""
    walker = designed_walker(RealisticSetup(retraction_speed=-0.4, friction=seven_link.FRICTION_RUBBER))
    m = walker.mechanics
    made = []

    def no_contact(q, qd, active, new, anchors, time=0.0):
        made.append(time)
        return qd, list(active), (time, "impact", tuple(c.name for c in new), 0.0)

    monkeypatch.setattr(m, "make_contacts", no_contact)
    q, qd, active, anchors, _ = walker.section_state(walker.nominal_state)
    with pytest.raises(seven_link.SimulationFailure, match="met again at the same instant without effect") as failure:
        m.simulate_until(q, qd, active, anchors, 1.0, dt=walker.dt)
    assert len(made) == 2 and made[0] == made[1] == failure.value.time
