"""The planar multibody derivation against textbook cases."""

import math

import casadi as ca
import numpy as np
import pytest

from symbolic.multibody import Body, PlanarMultibody
from symbolic.seven_link import (
    RealisticWalkerParameters,
    bisecting_hip,
    foot_circle_centres,
    knee_latch,
    multibody,
    rolling_contact,
)

RNG = np.random.default_rng(3)


def test_compound_double_pendulum_matches_the_textbook():
    """Two uniform rods on a fixed pivot (pinned by constraints): the classical equations."""
    m1, m2, l1, l2, g = 1.3, 0.7, 0.9, 0.6, 9.81
    mb = PlanarMultibody(
        [Body("a", m1, m1 * l1**2 / 12, l1, l1 / 2), Body("b", m2, m2 * l2**2 / 12, l2, l2 / 2, parent="a")], gravity=g
    )
    qdd, lam = mb.forward_dynamics(ca.SX.zeros(4), [mb.q[:2]])
    f = ca.Function("f", [mb.q, mb.qd], [qdd, lam])
    for _ in range(10):
        t1, t2, w1, w2 = RNG.uniform(-1.5, 1.5, 4)
        acc, _ = (np.array(v).ravel() for v in f([0, 0, t1, t2], [0, 0, w1, w2]))
        a1, a2 = acc[2], acc[3]
        d = t1 - t2
        eq1 = (
            (m1 / 3 + m2) * l1**2 * a1
            + m2 * l1 * l2 / 2 * math.cos(d) * a2
            + m2 * l1 * l2 / 2 * math.sin(d) * w2**2
            + (m1 / 2 + m2) * g * l1 * math.sin(t1)
        )
        eq2 = (
            m2 * l2**2 / 3 * a2
            + m2 * l1 * l2 / 2 * math.cos(d) * a1
            - m2 * l1 * l2 / 2 * math.sin(d) * w1**2
            + m2 / 2 * g * l2 * math.sin(t2)
        )
        assert abs(eq1) < 1e-10 and abs(eq2) < 1e-10
        assert acc[:2] == pytest.approx([0, 0], abs=1e-12)


def test_pivot_force_of_a_hanging_pendulum_is_its_weight():
    mb = PlanarMultibody([Body("a", 2.0, 0.1, 1.0, 0.5)], gravity=9.81)
    _, lam = mb.forward_dynamics(ca.SX.zeros(3), [mb.q[:2]])
    f = ca.Function("f", [mb.q, mb.qd], [lam])
    assert np.array(f([0, 0, 0], [0, 0, 0])).ravel() == pytest.approx([0, 2 * 9.81])


def test_bias_is_lagranges():
    """The bias in d'Alembert's form against Lagrange's ``d/dt(M qd) - dT/dq + dV/dq``, derived
    from the model's own energies, at random states of the seven-link walker."""
    mb = multibody()
    q, qd = mb.q, mb.qd
    M, T, V = mb.mass_matrix, mb.kinetic_energy, mb.potential_energy
    lagrange = ca.jtimes(ca.mtimes(M, qd), q, qd) - ca.gradient(T, q) + ca.gradient(V, q)
    f = ca.Function("h", [q, qd], [mb.bias, lagrange])
    for _ in range(50):
        ours, theirs = (np.array(a).ravel() for a in f(RNG.uniform(-2, 2, mb.n), RNG.uniform(-5, 5, mb.n)))
        assert np.max(np.abs(ours - theirs)) < 1e-13 * max(1.0, np.max(np.abs(theirs)))


@pytest.mark.parametrize("order", [None, "elimination"])
def test_mass_matrix_solve_in_the_elimination_order(order):
    """``spd_solve`` in :attr:`PlanarMultibody.elimination_order` solves ``M x = b`` as the
    listed order does (to rounding), and in fewer operations: that order creates no fill-in."""
    from symbolic.seven_link import spd_solve

    mb = multibody()
    b = ca.SX.sym("b", mb.n, 6)
    listed = ca.Function("x", [mb.q, b], [spd_solve(mb.mass_matrix, b)], {"cse": True})
    x = spd_solve(mb.mass_matrix, b, None if order is None else mb.elimination_order)
    ordered = ca.Function("x", [mb.q, b], [x], {"cse": True})
    M = ca.Function("M", [mb.q], [mb.mass_matrix])
    for _ in range(20):
        qs, rhs = RNG.uniform(-1, 1, mb.n), RNG.normal(size=(mb.n, 6))
        solved = np.array(ordered(qs, rhs))
        assert np.max(np.abs(np.array(M(qs)) @ solved - rhs)) < 1e-12
        assert np.max(np.abs(solved - np.array(listed(qs, rhs)))) < 1e-12 * max(1.0, np.max(np.abs(solved)))
    if order is not None:
        assert ordered.n_instructions() < 0.7 * listed.n_instructions()


def test_seven_link_walker_conserves_energy_in_flight():
    """Passive, unactuated, no contacts: RK4 keeps the derived energy to 1e-9 (relative)."""
    mb = multibody()
    qdd, _ = mb.forward_dynamics(ca.SX.zeros(mb.n))
    f = ca.Function("f", [mb.q, mb.qd], [qdd])
    energy = ca.Function("E", [mb.q, mb.qd], [mb.kinetic_energy + mb.potential_energy])
    q = np.concatenate([[0.0, 0.62], RNG.uniform(-0.4, 0.4, 7)])
    qd = RNG.uniform(-1, 1, mb.n)
    e0 = float(energy(q, qd))
    h = 1e-4

    def rhs(x):
        return np.concatenate([x[mb.n :], np.array(f(x[: mb.n], x[mb.n :])).ravel()])

    x = np.concatenate([q, qd])
    for _ in range(2000):  # 0.2 s
        k1 = rhs(x)
        k2 = rhs(x + h / 2 * k1)
        k3 = rhs(x + h / 2 * k2)
        k4 = rhs(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert abs(float(energy(x[: mb.n], x[mb.n :])) - e0) < 1e-9 * abs(e0)


def test_plastic_end_impact_of_a_falling_rod():
    """A level rod falling at v hits the floor with one end: omega = 3 v / (2 l)."""
    m, length, v = 1.0, 0.8, 1.7
    mb = PlanarMultibody([Body("rod", m, m * length**2 / 12, length, length / 2)])
    rod_angle = math.pi / 2  # axis along +x: the proximal end is the one that hits
    qd_plus, impulse = mb.impact([mb.q[:2]], ca.DM([0, -v, 0]))
    f = ca.Function("f", [mb.q], [qd_plus, impulse])
    qd, imp = (np.array(a).ravel() for a in f([0, 0, rod_angle]))
    assert qd[2] == pytest.approx(-3 * v / (2 * length))  # clockwise: the free end keeps falling
    assert imp[1] > 0  # the floor pushes up
    ke = ca.Function("T", [mb.q, mb.qd], [mb.kinetic_energy])
    assert float(ke([0, 0, rod_angle], qd)) < 0.5 * m * v**2


def test_walker_constraints_have_the_stated_geometry():
    p = RealisticWalkerParameters()
    mb = multibody(p)
    q = ca.DM([0.1, p.leg_length] + [0.0] * 7)
    heel, toe = foot_circle_centres(mb, p, "1")
    geometry = ca.Function(
        "g",
        [mb.q],
        [heel, toe, bisecting_hip(mb), knee_latch(mb, "1"), rolling_contact(mb, p, heel, "1", 0.1 - p.heel_ankle)],
    )
    h, t, bis, knee, roll = (np.array(a).ravel() for a in geometry(q))
    assert h == pytest.approx([0.1 - 0.025, 0.02])  # heel centre r_f above the floor, behind the ankle
    assert t == pytest.approx([0.1 + 0.06, 0.02])
    assert bis == pytest.approx([0.0]) and knee == pytest.approx([0.0])
    assert roll == pytest.approx([0.0, 0.0], abs=1e-15)
    com = ca.Function("c", [mb.q], [mb.com("foot_1"), mb.com("body")])(q)
    assert np.array(com[0]).ravel() == pytest.approx([0.1 + 0.0175, 0.02])
    assert np.array(com[1]).ravel() == pytest.approx([0.1 - 0.02, p.leg_length + 0.2])


def test_the_delassus_algebra_is_the_kkt_systems():
    """symbolic.seven_link.Delassus (forward substitutions on M's LDLᵀ, one backward one for the
    accelerations) against numpy's solves of the same M, f and J at random states: J M⁻¹ Jᵀ,
    J M⁻¹ f and M⁻¹ (f + Jᵀ λ) on a subset of the rows, to 1e-12 of their size."""
    from symbolic.seven_link import Delassus, candidate_rows

    p = RealisticWalkerParameters()
    mb = multibody(p)
    anchors = ca.SX.sym("x0", 6)
    J = ca.jacobian(candidate_rows(mb, p, anchors), mb.q)
    f = ca.SX.sym("f", mb.n)
    rows = [0, 1, 4, 5, 6]
    kkt = Delassus(mb.mass_matrix, f, J, rows, mb.elimination_order)
    force = ca.SX.sym("force", len(rows))
    algebra = ca.Function(
        "d", [mb.q, f, anchors, force], [kkt.matrix(rows), kkt.free(rows), kkt.acceleration(rows, force)]
    )
    terms = ca.Function("t", [mb.q, anchors], [mb.mass_matrix, J[rows, :]])
    for _ in range(20):
        q, fs, a, lam = RNG.uniform(-1, 1, mb.n), RNG.normal(size=mb.n), RNG.uniform(-0.1, 0.1, 6), RNG.normal(size=5)
        S, free, acc = (np.array(v) for v in algebra(q, fs, a, lam))
        M, Jr = (np.array(v) for v in terms(q, a))
        Minv_JT, Minv_f = np.linalg.solve(M, Jr.T), np.linalg.solve(M, fs)
        assert np.max(np.abs(S - Jr @ Minv_JT)) < 1e-12 * np.max(np.abs(S))
        assert np.max(np.abs(free.ravel() - Jr @ Minv_f)) < 1e-12 * max(1.0, np.max(np.abs(free)))
        expected = Minv_f + Minv_JT @ lam
        assert np.max(np.abs(acc.ravel() - expected)) < 1e-12 * max(1.0, np.max(np.abs(expected)))
