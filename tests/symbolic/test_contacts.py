"""Unilateral contact release and the impact iteration on a rod with two floor contacts."""

import math

import casadi as ca
import numpy as np
import pytest

from symbolic.contacts import Constraint, accelerations, constraint_terms, impact, release
from symbolic.multibody import Body, PlanarMultibody

G = 9.81
LEFT = Constraint("left", (0, 1), normal_row=1)
RIGHT = Constraint("right", (2, 3), normal_row=3)


def rod(mass=1.0, length=1.0, inertia=None, push=None):
    """A rod lying along +x (angle pi/2), both ends candidate floor contacts."""
    inertia = mass * length**2 / 12 if inertia is None else inertia
    mb = PlanarMultibody([Body("rod", mass, inertia, length, length / 2)], gravity=G)
    left, right = mb.point("rod", 0.0), mb.point("rod", length)
    rows = [left[0], left[1], right[0] - length, right[1]]
    force = None
    if push is not None:  # a vertical force at the right end
        force = ca.mtimes(ca.jacobian(right, mb.q).T, ca.vertcat(0, push))
    terms = constraint_terms(mb, rows, force)
    q = np.array([0.0, 0.0, math.pi / 2])
    return mb, terms, q


def evaluate(terms, q, qd):
    return [np.array(a) for a in terms(q, qd)]


def test_resting_rod_keeps_both_contacts_and_carries_its_weight():
    _, terms, q = rod()
    M, f, J, Jd = evaluate(terms, q, np.zeros(3))
    f, Jd = f.ravel(), Jd.ravel()
    assert release(M, f, J, Jd, [LEFT, RIGHT]) == [LEFT, RIGHT]
    qdd, force = accelerations(M, f, J, Jd, [LEFT, RIGHT])
    assert qdd == pytest.approx(np.zeros(3), abs=1e-12)
    assert force[[1, 3]] == pytest.approx([G / 2, G / 2])


def test_lifting_one_end_releases_that_contact_only():
    _, terms, q = rod(push=2 * G)  # twice the weight, upwards, at the right end
    M, f, J, Jd = evaluate(terms, q, np.zeros(3))
    assert release(M, f.ravel(), J, Jd.ravel(), [LEFT, RIGHT]) == [LEFT]


def test_impact_keeps_an_admissible_trailing_contact():
    """Uniform rod pivoting on its left end hits with its right end: P_L = m l w / 6, P_R = m l w / 3."""
    _, terms, q = rod()
    w = 2.0  # clockwise: the right end falls at w l
    qd = np.array([0.0, 0.0, -w])
    M, _, J, _ = evaluate(terms, q, qd)
    out = impact(M, J, qd, [LEFT], [RIGHT])
    assert out.released == () and out.qd == pytest.approx(np.zeros(3), abs=1e-12)
    assert out.impulses["left"][1] == pytest.approx(w / 6) and out.impulses["right"][1] == pytest.approx(w / 3)


def test_impact_releases_a_pulling_contact_and_solves_again():
    """With k^2 = I/m above c (l - c) the left end would have to pull: it is released, and the
    rod then pivots about the right end with its angular momentum about that point conserved."""
    m, length, inertia = 1.0, 1.0, 0.3
    _, terms, q = rod(m, length, inertia)
    w = 2.0
    qd = np.array([0.0, 0.0, -w])
    M, _, J, _ = evaluate(terms, q, qd)
    out = impact(M, J, qd, [LEFT], [RIGHT])
    assert out.released == ("left",) and [c.name for c in out.active] == ["right"]
    c = length / 2  # angular momentum about the right end, before and after:
    before = inertia * -w + m * c * (w * c)  # the CoM falls at w c, a lever arm c to the left of that end
    after = (inertia + m * c**2) * out.qd[2]
    assert after == pytest.approx(before)
    assert out.impulses["right"][1] > 0


def test_the_kkt_solve_is_numpys_to_the_bit():
    """The KKT solve on numpy's LAPACK gufuncs gives np.linalg.solve's and
    np.linalg.pinv(hermitian=True)'s numbers exactly, redundant rows included, and their
    error on a singular mass matrix."""
    from symbolic.contacts import _solve_kkt

    def public(M, Ja, top, bottom):
        Minv_top, Minv_JT = np.linalg.solve(M, top), np.linalg.solve(M, Ja.T)
        force = np.linalg.pinv(Ja @ Minv_JT, rcond=1e-10, hermitian=True) @ (bottom - Ja @ Minv_top)
        return Minv_top + Minv_JT @ force, force

    rng = np.random.default_rng(0)
    for k in range(2000):
        A = rng.normal(size=(9, 9))
        M = A @ A.T + rng.uniform(0.01, 9.0) * np.eye(9)
        Ja = rng.normal(size=(int(rng.integers(1, 10)), 9))
        if k % 3 == 0 and len(Ja) > 1:  # a redundant row (a flat foot's shared direction)
            Ja[-1] = Ja[0] * rng.choice([1.0, 2.0, -0.5])
        if k % 5 == 0 and len(Ja) > 2:
            Ja[1] = 0.0
        top, bottom = rng.normal(size=9), rng.normal(size=len(Ja))
        for got, want in zip(_solve_kkt(M, Ja, top, bottom), public(M, Ja, top, bottom)):
            assert np.array_equal(got, want)
    with pytest.raises(np.linalg.LinAlgError, match="Singular matrix"):
        _solve_kkt(np.zeros((9, 9)), np.ones((2, 9)), np.ones(9), np.ones(2))
