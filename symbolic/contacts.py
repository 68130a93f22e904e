"""Rigid unilateral contacts and their impacts, as section II-B of the paper describes.

The model supplies every candidate constraint at once: a CasADi Function
``terms(q, qd) -> (M, h, J, Jdot_qd, gap)`` (see :func:`constraint_terms`) with
the rows of all constraints stacked.  A :class:`Constraint` names a block of rows:

* **bilateral** (a bisecting hip, a latched knee): always kept while active;
* **unilateral** (a heel or toe on the floor): a tangential row and a normal
  row; the floor can only push (normal force and impulse >= 0) and the contact
  point can only leave upwards.

The rules, in the paper's words made exact:

* **release** (:func:`release`), in every integration step: for each active
  unilateral contact, the accelerations are computed once more *without* it
  (the other contacts kept); if its contact point would then accelerate away
  from the floor (normal acceleration > 0) the contact is released.
* **creation and impact** (:func:`impact`): when a constraint's gap becomes
  negative the contact is created and an impact computed in which the existing
  unilateral contacts are initially kept; the impulses of those existing
  contacts are then checked in the given order, the first with a negative
  normal impulse (pulling on the floor) is released and the impact solved again,
  until every impulse is admissible.  Continuous forces are left out of the
  impact, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class Constraint:
    """A named block of constraint rows.

    Attributes
    ----------
    name : str
    rows : tuple of int
        Rows of the stacked constraint vector.
    normal_row : int or None
        For a unilateral contact, the row whose force must be >= 0 and whose
        gap must stay >= 0 (the others are tangential); None for bilateral.
    """

    name: str
    rows: tuple
    normal_row: int | None = None

    @property
    def unilateral(self) -> bool:
        return self.normal_row is not None


def constraint_terms(multibody, constraints, generalized_force=None, inputs=()):
    """CasADi Function ``(q, qd, *inputs) -> (M, Q - h, J, Jdot qd)`` for stacked constraints."""
    J, Jd = multibody.constraint_terms(constraints)
    Q = ca.SX.zeros(multibody.n) if generalized_force is None else generalized_force
    return ca.Function(
        "terms",
        [multibody.q, multibody.qd, *inputs],
        [multibody.mass_matrix, Q - multibody.bias, J, Jd],
        ["q", "qd", *[str(i) for i in range(len(inputs))]],
        ["M", "f", "J", "Jdqd"],
    )


def _rows(active):
    return [r for c in active for r in c.rows]


def _solve_kkt(M, Ja, top, bottom):
    """Solve M x = top + Jaᵀ force with Ja x = bottom, for (x, force).

    With redundant rows (the heel and toe of a flat foot share the horizontal
    direction; two flat feet close a loop) the forces are not unique; the
    minimum-norm forces are taken, which share a load evenly between contacts.
    """
    if _lapack is None:
        Minv_top = np.linalg.solve(M, top)
        Minv_JT = np.linalg.solve(M, Ja.T)
        schur = Ja @ Minv_JT
        force = np.linalg.pinv(schur, rcond=1e-10, hermitian=True) @ (bottom - Ja @ Minv_top)
        return Minv_top + Minv_JT @ force, force
    with np.errstate(call=_singular, invalid="call", over="ignore", divide="ignore", under="ignore"):
        Minv_top = _lapack.solve1(M, top, signature="dd->d")
        Minv_JT = _lapack.solve(M, Ja.T, signature="dd->d")
    schur = Ja @ Minv_JT
    force = _hermitian_pinv(schur, 1e-10) @ (bottom - Ja @ Minv_top)
    return Minv_top + Minv_JT @ force, force


# numpy.linalg's own LAPACK gufuncs: solve, solve1 and eigh_lo are what np.linalg.solve and
# np.linalg.pinv(hermitian=True) call for real 2-D arrays, under about 25 us of checks and
# dispatch per call, three times per KKT solve (the impacts and release tests of a walk)
try:
    from numpy.linalg import _umath_linalg as _lapack
except ImportError:  # another numpy: its public functions
    _lapack = None


def _singular(*_):
    raise np.linalg.LinAlgError("Singular matrix")


def _not_converged(*_):
    raise np.linalg.LinAlgError("Eigenvalues did not converge")


def _hermitian_pinv(a, rcond):
    """``np.linalg.pinv(a, rcond, hermitian=True)`` for a real symmetric matrix, operation
    for operation (the eigendecomposition, the singular values sorted descending with their
    signs moved into the right vectors, the cut below ``rcond`` times the largest, the same
    array layouts into the product), so that the numbers are numpy's bit for bit."""
    a = a.conjugate()
    with np.errstate(call=_not_converged, invalid="call", over="ignore", divide="ignore", under="ignore"):
        s, u = _lapack.eigh_lo(a, signature="d->dd")
    sign = np.copysign(1.0, s)
    s = abs(s)
    order = np.argsort(s)[::-1]
    sign, s, u = sign[order], s[order], u[:, order]
    vt = np.transpose(u * sign[None, :]).conjugate()
    large = s > rcond * np.amax(s, axis=-1, keepdims=True)
    s = np.divide(1, s, where=large, out=s)
    s[~large] = 0
    return np.matmul(np.transpose(vt), np.multiply(s[:, None], np.transpose(u)))


def accelerations(M, f, J, Jdqd, active):
    """``(qdd, force)`` with the ``active`` constraints: M qdd = f + Jᵀ force, J qdd = -Jdot qd."""
    rows = _rows(active)
    if not rows:
        return np.linalg.solve(M, f), np.zeros(0)
    return _solve_kkt(M, J[rows], f, -Jdqd[rows])


#: normal accelerations [m/s^2] below this count as zero: with redundant contacts (two flat
#: feet in a closed chain) the others hold a removed contact in place up to rounding
RELEASE_TOLERANCE = 1e-8


def _subsets(items):
    """All subsets of ``items``, largest first, each in the given order."""
    return [list(c) for k in range(len(items), -1, -1) for c in combinations(items, k)]


def release(M, f, J, Jdqd, active):
    """The active set that the floor can hold this instant; return the kept list.

    First the paper's test: each active unilateral contact is tested on its own
    (the others kept) and released if its point would then accelerate away.  The
    result must be consistent: every kept contact pushes (normal force >= 0) and
    no released one accelerates into the floor.  When it is not (contacts that
    share a load, such as the heel and toe of one foot, can each pass the test
    alone but not together) the largest consistent subset is taken instead, in
    the given order (the complementarity conditions of rigid contact, solved by
    enumeration; a walker has at most four floor contacts).
    """
    return choose_release(active, kkt_solver(M, f, J, Jdqd))


def kkt_solver(M, f, J, Jdqd):
    """The solver :func:`choose_release` asks, from the model terms at one instant:
    ``solve(kept) -> (normal_force, normal_rate)``, the normal force [N] on a kept
    unilateral contact and the normal acceleration [m/s^2] of any contact's point."""

    def solve(kept):
        qdd, force = accelerations(M, f, J, Jdqd, kept)
        normal, i = {}, 0
        for c in kept:
            if c.unilateral:
                normal[c.name] = force[i + c.rows.index(c.normal_row)]
            i += len(c.rows)
        return (lambda c: normal[c.name]), (lambda c: J[c.normal_row] @ qdd + Jdqd[c.normal_row])

    return solve


def choose_release(active, solve):
    """:func:`release`'s decision on any ``solve(kept) -> (normal_force, normal_rate)``
    (see :func:`kkt_solver`), so that a model that has the forces and rates of some
    sets already (a compiled step computes them) can serve those without a solve."""
    active = list(active)
    unilateral = [c for c in active if c.unilateral]
    bilateral = [c for c in active if not c.unilateral]
    leaving = []
    for c in unilateral:
        _, rate = solve([o for o in active if o is not c])
        if rate(c) > RELEASE_TOLERANCE:
            leaving.append(c)
    first = [c for c in unilateral if c not in leaving]
    for kept in [first] + _subsets(unilateral):
        force, rate = solve(bilateral + kept)
        if _admissible(bilateral + kept, force, [c for c in unilateral if c not in kept], rate, RELEASE_TOLERANCE):
            return bilateral + kept
    return bilateral + first


def _admissible(active, normal_force, released, normal_rate, tolerance):
    if any(c.unilateral and normal_force(c) < -tolerance for c in active):
        return False
    return all(normal_rate(c) >= -tolerance for c in released)


@dataclass(frozen=True)
class ImpactResult:
    """Velocities after an impact, the contacts that remain, and their impulses."""

    qd: np.ndarray
    active: tuple
    impulses: dict  #: constraint name -> impulse rows (floor on the body)
    released: tuple  #: names of existing contacts released by the iteration


#: impulses [N s] and separation velocities [m/s] below this count as zero
IMPACT_TOLERANCE = 1e-9


def impact(M, J, qd_minus, existing, new, order=None) -> ImpactResult:
    """Plastic impact that creates ``new`` constraints and keeps admissible ``existing`` ones.

    The paper's iteration first: the existing unilateral contacts are kept, and
    checked in ``order``; the first with a negative normal impulse is released and
    the impact solved again.  Its result must leave every released contact
    separating (normal velocity >= 0); if it does not, the largest admissible set
    of the touching contacts is taken instead (impulses >= 0, released contacts
    separating), as for :func:`release`.

    Parameters
    ----------
    M : ndarray (n, n)
    J : ndarray (m, n)
        All constraint rows.
    qd_minus : ndarray (n,)
    existing, new : sequences of Constraint
    order : sequence of str, optional
        The order in which existing unilateral contacts are checked (default: as given).
    """
    active = list(existing) + [c for c in new if c not in existing]
    check = [c for c in existing if c.unilateral]
    if order is not None:
        rank = {name: i for i, name in enumerate(order)}
        check.sort(key=lambda c: rank.get(c.name, len(rank)))

    def solve(constraints):
        rows = _rows(constraints)
        qd, impulse = _solve_kkt(M, J[rows], M @ qd_minus, np.zeros(len(rows)))
        by_name, i = {}, 0
        for c in constraints:
            by_name[c.name] = impulse[i : i + len(c.rows)]
            i += len(c.rows)
        return qd, impulse, by_name

    released = []
    while True:
        qd, impulse, by_name = solve(active)
        wrong = next(
            (c for c in check if c in active and by_name[c.name][c.rows.index(c.normal_row)] < -IMPACT_TOLERANCE), None
        )
        if wrong is None:
            break
        active.remove(wrong)
        released.append(wrong)
    touching = [c for c in active + released if c.unilateral]
    if all(J[c.normal_row] @ qd >= -IMPACT_TOLERANCE for c in released):
        return ImpactResult(qd, tuple(active), by_name, tuple(c.name for c in released))
    bilateral = [c for c in active if not c.unilateral]
    for kept in _subsets(touching):
        qd, impulse, by_name = solve(bilateral + kept)
        gone = [c for c in touching if c not in kept]
        normal = {c.name: by_name[c.name][c.rows.index(c.normal_row)] for c in bilateral + kept if c.unilateral}
        if _admissible(
            bilateral + kept, lambda c: normal[c.name], gone, lambda c: J[c.normal_row] @ qd, IMPACT_TOLERANCE
        ):
            return ImpactResult(qd, tuple(bilateral + kept), by_name, tuple(c.name for c in gone if c in existing))
    raise RuntimeError("no admissible set of contacts for this impact")
