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
  unilateral contact, the accelerations are computed once more *without* it;
  if its contact point would then accelerate away from the floor (normal
  acceleration > 0) the contact is released.  Contacts are checked in the
  given order, one release per pass, until none is released.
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
    return ca.Function("terms", [multibody.q, multibody.qd, *inputs],
                       [multibody.mass_matrix, Q - multibody.bias, J, Jd],
                       ["q", "qd", *[str(i) for i in range(len(inputs))]], ["M", "f", "J", "Jdqd"])


def _rows(active):
    return [r for c in active for r in c.rows]


def _solve_kkt(M, Ja, top, bottom):
    """Solve [[M, -Jaᵀ], [Ja, 0]] [x; force] = [top; bottom], dropping dependent rows.

    A body with two floor contacts has two parallel horizontal rows (the paper
    keeps one horizontal and two vertical constraints for a flat foot); the later
    of two dependent rows is dropped and its force reported as zero.
    """
    n = M.shape[0]
    keep = []
    for i in range(Ja.shape[0]):
        trial = keep + [i]
        if np.linalg.matrix_rank(Ja[trial], tol=1e-9 * max(1.0, np.abs(Ja).max())) == len(trial):
            keep = trial
    Jk = Ja[keep]
    m = len(keep)
    kkt = np.block([[M, -Jk.T], [Jk, np.zeros((m, m))]])
    sol = np.linalg.solve(kkt, np.concatenate([top, bottom[keep]]))
    force = np.zeros(Ja.shape[0])
    force[keep] = sol[n:]
    return sol[:n], force


def accelerations(M, f, J, Jdqd, active):
    """``(qdd, force)`` with the ``active`` constraints: M qdd = f + Jᵀ force, J qdd = -Jdot qd."""
    rows = _rows(active)
    if not rows:
        return np.linalg.solve(M, f), np.zeros(0)
    return _solve_kkt(M, J[rows], f, -Jdqd[rows])


#: normal accelerations [m/s^2] below this count as zero: with redundant contacts (two flat
#: feet in a closed chain) the others hold a removed contact in place up to rounding
RELEASE_TOLERANCE = 1e-8


def release(M, f, J, Jdqd, active):
    """Drop unilateral contacts whose point would accelerate away without them; return the kept list."""
    active = list(active)
    changed = True
    while changed:
        changed = False
        for c in active:
            if not c.unilateral:
                continue
            others = [o for o in active if o is not c]
            qdd, _ = accelerations(M, f, J, Jdqd, others)
            normal_acceleration = J[c.normal_row] @ qdd + Jdqd[c.normal_row]
            if normal_acceleration > RELEASE_TOLERANCE:
                active = others
                changed = True
                break
    return active


@dataclass(frozen=True)
class ImpactResult:
    """Velocities after an impact, the contacts that remain, and their impulses."""

    qd: np.ndarray
    active: tuple
    impulses: dict  #: constraint name -> impulse rows (floor on the body)
    released: tuple  #: names of existing contacts released by the iteration


def impact(M, J, qd_minus, existing, new, order=None) -> ImpactResult:
    """Plastic impact that creates ``new`` constraints and keeps admissible ``existing`` ones.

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
    released = []
    while True:
        rows = _rows(active)
        qd, impulse = _solve_kkt(M, J[rows], M @ qd_minus, np.zeros(len(rows)))
        by_name, i = {}, 0
        for c in active:
            by_name[c.name] = impulse[i:i + len(c.rows)]
            i += len(c.rows)
        wrong = next((c for c in check if c in active and by_name[c.name][c.rows.index(c.normal_row)] < 0), None)
        if wrong is None:
            return ImpactResult(qd, tuple(active), by_name, tuple(released))
        active.remove(wrong)
        released.append(wrong.name)
