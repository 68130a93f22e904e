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

That is rigid no-slip contact, the paper's.  A friction-limited (Coulomb) option with a
coefficient ``mu`` keeps these rules and adds the cone (see the section "Friction" of
``docs/walkers/realistic.md``):

* a floor contact **sticks** (its tangential row is a constraint) while the tangential
  force of its group (the contacts of one foot: a flat foot's heel and toe share their
  tangential direction, so only their sum is defined) stays within ``mu`` times the
  group's normal force; beyond it the group **slides** (:func:`sliding`): the tangential
  row is dropped and the floor's force on each contact is ``lambda_n (n - mu s t)``, its
  tangential part ``-mu lambda_n s`` against the slip direction ``s``.  A sliding group
  sticks again where its slip velocity reaches zero with the sticking force inside the
  cone (:func:`friction_release`).  Where rigid contact has no admissible set (the Painlevé
  case: a kept contact pulls, released it would accelerate into the floor) the friction
  states are searched for a consistent one, such as a heel that slides with the floor
  pushing it;
* an **impact** (:func:`friction_impact`) is first the rigid one; if an impulse of it
  lies outside its cone, the contact states are enumerated (each touching contact kept
  or released, each group of kept floor contacts sticking or sliding either way) and the
  first admissible one taken: normal impulses >= 0, released contacts separating,
  sticking impulses inside the cone, a sliding impulse on the cone's edge against its
  contact's *post-impact* slip.  That is the plastic velocity-level Coulomb law
  (Moreau's, as in Glocker and Pfeiffer), and it never adds energy (the proof is in the
  docs).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from itertools import combinations, product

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
    #: a sliding floor contact (:func:`sliding`): the sign of its slip velocity, +1 or -1;
    #: 0 for every other constraint
    sliding: int = 0
    #: a sliding contact's rows when it sticks (its tangential row is not a constraint now)
    sticking_rows: tuple = ()

    @property
    def unilateral(self) -> bool:
        return self.normal_row is not None

    @property
    def floor(self) -> bool:
        """A floor contact: unilateral with a tangential row (sticking or sliding)."""
        return self.normal_row is not None and (self.sliding != 0 or len(self.rows) == 2)

    @property
    def tangential_row(self) -> int:
        rows = self.sticking_rows if self.sliding else self.rows
        return next(r for r in rows if r != self.normal_row)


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


def _pinv(a, rcond):
    """``np.linalg.pinv(a, rcond)`` for a real matrix, operation for operation (its reduced
    SVD, the cut below ``rcond`` times the largest singular value, the same product), without
    its checks and dispatch: a fifth of its 28 us on the small matrices of a friction set."""
    if _lapack is None:
        return np.linalg.pinv(a, rcond=rcond)
    with np.errstate(call=_not_converged, invalid="call", over="ignore", divide="ignore", under="ignore"):
        u, s, vt = _lapack.svd_s(a, signature="d->ddd")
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


def kkt_solver(M, f, J, Jdqd, mu=None):
    """The solver :func:`choose_release` asks, from the model terms at one instant:
    ``solve(kept) -> (normal_force, normal_rate)``, the normal force [N] on a kept
    unilateral contact and the normal acceleration [m/s^2] of any contact's point.
    ``mu``: the Coulomb coefficient of sliding contacts in ``kept`` (None: rigid), whose
    sets share one :class:`SharedInverse` (``solve.shared``)."""
    shared = None if mu is None else SharedInverse(M, J, f)

    def solve(kept):
        if mu is None:
            qdd, force = accelerations(M, f, J, Jdqd, kept)
        else:
            qdd, force = friction_accelerations(M, f, J, Jdqd, kept, mu, shared)
        normal, i = {}, 0
        for c in kept:
            if c.unilateral:
                normal[c.name] = force[i + c.rows.index(c.normal_row)]
            i += len(c.rows)
        return (lambda c: normal[c.name]), (lambda c: J[c.normal_row] @ qdd + Jdqd[c.normal_row])

    solve.shared = shared
    return solve


def choose_release(active, solve):
    """:func:`release`'s decision on any ``solve(kept) -> (normal_force, normal_rate)``
    (see :func:`kkt_solver`), so that a model that has the forces and rates of some
    sets already (a compiled step computes them) can serve those without a solve."""
    return _choice(active, solve)[0]


def _choice(active, solve):
    """:func:`choose_release`'s kept set and whether it is admissible (False: no set was, and
    the paper's test decided)."""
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
            return bilateral + kept, True
    return bilateral + first, False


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


# --------------------------------------------------------------------------- friction


def check_friction(mu) -> float | None:
    """The Coulomb coefficient ``mu`` [-] as a float, or None for rigid no-slip contact
    (``mu`` None or infinite); a ValueError naming the value for anything else."""
    if mu is None:
        return None
    if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not mu > 0:
        raise ValueError(f"friction (the Coulomb coefficient mu) must be a positive number or None, got {mu!r}")
    return None if mu == float("inf") else float(mu)


@functools.lru_cache(maxsize=None)
def sticking(c: Constraint) -> Constraint:
    """The contact ``c`` sticking (itself unless it slides); one object per contact."""
    return Constraint(c.name, c.sticking_rows, c.normal_row) if c.sliding else c


@functools.lru_cache(maxsize=None)
def sliding(c: Constraint, sign: int) -> Constraint:
    """The floor contact ``c`` sliding with its slip velocity of sign ``sign`` (+1 or -1): its
    normal row only, the floor's tangential force ``-mu lambda_n sign`` carried with it."""
    base = sticking(c)
    if not base.floor:
        raise ValueError(f"{c.name!r} is not a floor contact (a tangential and a normal row): it cannot slide")
    if sign not in (1, -1):
        raise ValueError(f"a sliding contact's sign must be +1 or -1, got {sign!r}")
    return Constraint(base.name, (base.normal_row,), base.normal_row, int(sign), base.rows)


class SharedInverse:
    """``M⁻¹`` applied to a right-hand side and to every constraint row at one instant, once
    (one LAPACK solve with ``1 + m`` columns), for every contact set a friction decision
    tries: a release decision or an impact tries up to a few dozen sets, each a few rows of
    the same ``M⁻¹ Jᵀ`` (solving ``M`` per set was two thirds of a frictional step's Python).

    ``free``: ``M⁻¹ top`` when it is known already (an impact's ``M⁻¹ M qd⁻`` is ``qd⁻``)."""

    def __init__(self, M, J, top=None, free=None):
        self.J = J
        if free is None:
            solved = np.linalg.solve(M, np.column_stack([top, J.T]))
            self.free, self.JT = solved[:, 0], solved[:, 1:]
        else:
            self.free, self.JT = np.asarray(free, dtype=float), np.linalg.solve(M, J.T)

    def solve(self, active, mu, bottom):
        """``(x, force)`` with ``M x = top + Baᵀ force`` and ``Ja x = bottom`` for the rows of
        ``active``, ``Ba`` their forces' directions (a sliding contact's normal row turned into
        ``n - mu s t``; ``Ba = Ja`` without sliding): minimum-norm forces where rows are
        redundant, as :func:`_solve_kkt` takes them."""
        rows = _rows(active)
        if not rows:
            return self.free.copy(), np.zeros(0)
        Ja, Minv_BT = self.J[rows], self.JT[:, rows]
        sliders = [(rows.index(c.normal_row), c) for c in active if c.sliding]
        if sliders:
            Minv_BT = Minv_BT.copy()
            for i, c in sliders:
                Minv_BT[:, i] -= mu * c.sliding * self.JT[:, c.tangential_row]
            inverse = _pinv(Ja @ Minv_BT, 1e-10)
        else:  # symmetric: the rigid rule's pseudo-inverse
            inverse = _hermitian_pinv(Ja @ Minv_BT, 1e-10)
        force = inverse @ (bottom - Ja @ self.free)
        return self.free + Minv_BT @ force, force


def friction_accelerations(M, f, J, Jdqd, active, mu, shared=None):
    """:func:`accelerations` with sliding contacts (their friction in the force): ``(qdd,
    force)``.  ``shared``: a :class:`SharedInverse` of ``(M, J, f)`` to reuse."""
    shared = shared or SharedInverse(M, J, f)
    return shared.solve(active, mu, -Jdqd[_rows(active)])


def floor_forces(active, force, mu) -> dict:
    """``name -> (tangential, normal)`` force (or impulse) of each floor contact in ``active``,
    from the stacked force rows of ``active`` (a sliding contact's tangential one is
    ``-mu s lambda_n``)."""
    out, i = {}, 0
    for c in active:
        if c.floor:
            normal = force[i + c.rows.index(c.normal_row)]
            tangential = -mu * c.sliding * normal if c.sliding else force[i + c.rows.index(c.tangential_row)]
            out[c.name] = (tangential, normal)
        i += len(c.rows)
    return out


def _groups(active, group):
    """Floor contacts of ``active`` by friction group, in order of appearance."""
    out = {}
    for c in active:
        if c.floor:
            out.setdefault(group(c), []).append(c.name)
    return out


def group_forces(active, force, mu, group=None) -> dict:
    """``group -> (tangential, normal)`` force (or impulse) summed over each group of floor
    contacts in ``active`` (``group(c)``, default one group per contact), from the stacked
    force rows of ``active``."""
    group = group or (lambda c: c.name)
    pairs = floor_forces(active, force, mu)
    return {
        key: (sum(pairs[n][0] for n in names), sum(pairs[n][1] for n in names))
        for key, names in _groups(active, group).items()
    }


def cone_margins(active, force, mu, group=None) -> dict:
    """``group -> mu * |normal force| - |tangential force|`` summed over each group of floor
    contacts (``group(c)``, default one group per contact): >= 0 inside the friction cone.

    The normal force's magnitude: friction changes the tangential law only, so a contact
    that the rigid rules keep while it pulls (a new contact in the paper's impact
    iteration, or a set without a consistent subset) keeps its rigid tangential force
    while that lies within ``mu`` times its pull."""
    return {key: mu * abs(n) - abs(t) for key, (t, n) in group_forces(active, force, mu, group).items()}


#: slip velocities [m/s] of a sliding contact within this of zero (against its sign) still
#: count as sliding: a contact that has just started to slide has none yet
SLIP_TOLERANCE = 1e-9


def friction_release(M, f, J, Jdqd, qd, active, mu, group=None) -> list:
    """:func:`release` with Coulomb friction: the active set the floor can hold this
    instant, each floor contact sticking or sliding.

    The release decision of :func:`choose_release` (with the current contact states'
    forces; where no set is admissible with them, the first consistent set of contacts and
    friction states, :func:`_consistent_states`, and only if there is none the paper's
    rule), then each group of floor contacts (``group(c)``, default one per contact):
    a sliding group whose slip velocity has not reversed slides on; any other group
    sticks if its sticking force lies inside the cone, and else slides against that
    force (``s = -sign`` of the tangential force it would need).  Repeated (at most four
    times) while a change of states changes the release decision."""
    group = group or (lambda c: c.name)
    solve = kkt_solver(M, f, J, Jdqd, mu)
    state = list(active)
    for _ in range(4):
        kept, admissible = _choice(state, solve)
        if not admissible:  # the Painlevé case of these friction states: others may be consistent
            kept = _consistent_states(state, J, Jdqd, qd, mu, group, solve.shared) or kept
        for key in _groups(kept, group):
            members = [c for c in kept if c.floor and group(c) == key]
            s = members[0].sliding
            if s and s * (J[members[0].tangential_row] @ qd) + SLIP_TOLERANCE >= 0:
                continue  # still sliding the same way
            trial = [sticking(c) if c in members else c for c in kept]
            force = friction_accelerations(M, f, J, Jdqd, trial, mu, solve.shared)[1]
            if cone_margins(trial, force, mu, group)[key] >= 0:
                kept = trial
            else:
                sign = -1 if group_forces(trial, force, mu, group)[key][0] > 0 else 1
                kept = [sliding(c, sign) if c in members else c for c in kept]
        if kept == state:
            return kept
        state = kept
    return state


def _state_trials(bilateral, touching, group):
    """The contact states :func:`friction_impact` and :func:`_consistent_states` try, in order:
    the kept subsets of ``touching`` (largest first) and, within one, each group of its floor
    contacts sticking, sliding forwards (+1) or backwards (-1), the first group varying
    slowest. Yields ``(gone, sign, trial)``: the touching contacts left out, ``group -> sign``,
    and the trial set (``bilateral``, then the kept contacts in their states)."""
    for kept in _subsets(touching):
        gone = [c for c in touching if c not in kept]
        keys = list(_groups(kept, group))
        for states in product((0, 1, -1), repeat=len(keys)):
            sign = dict(zip(keys, states))
            kept_states = [
                sliding(sticking(c), sign[group(c)]) if c.floor and sign[group(c)] else sticking(c) for c in kept
            ]
            yield gone, sign, bilateral + kept_states


def _consistent_states(state, J, Jdqd, qd, mu, group, shared):
    """The Painlevé case resolved by friction: where no subset of ``state``'s contacts is
    admissible in their current friction states (rigid contact's paradox: a kept heel pulls,
    released it would accelerate into the floor), the first consistent set of contacts and
    friction states, or None.

    The states in :func:`_state_trials`' order, as :func:`friction_impact` tries them.  Consistent: every
    kept normal force >= 0 and every released contact's normal acceleration >= 0 (to
    :data:`RELEASE_TOLERANCE`); a sticking group at rest (its slip velocity within
    :data:`SLIP_TOLERANCE`) with its force inside the cone; a sliding group moving along its
    sign, or at rest and accelerating along it."""
    state = list(state)
    unilateral = [c for c in state if c.unilateral]
    bilateral = [c for c in state if not c.unilateral]
    slips = {}
    for c in state:
        if c.floor:
            slips.setdefault(group(c), J[c.tangential_row] @ qd)
    for gone, sign, trial in _state_trials(bilateral, unilateral, group):
        # a sticking group must be at rest, a sliding one not moving against its sign
        if any(
            abs(slips[k]) > SLIP_TOLERANCE if s == 0 else s * slips[k] + SLIP_TOLERANCE < 0 for k, s in sign.items()
        ):
            continue
        qdd, force = shared.solve(trial, mu, -Jdqd[_rows(trial)])
        normal, i = [], 0
        for c in trial:
            if c.unilateral:
                normal.append(force[i + c.rows.index(c.normal_row)])
            i += len(c.rows)
        if min(normal, default=0.0) < -RELEASE_TOLERANCE:
            continue
        if any(J[c.normal_row] @ qdd + Jdqd[c.normal_row] < -RELEASE_TOLERANCE for c in gone):
            continue
        margins = cone_margins(trial, force, mu, group)
        if any(s == 0 and margins[k] < 0 for k, s in sign.items()):
            continue
        accelerations = {}
        for c in trial:
            if c.floor:
                accelerations.setdefault(group(c), J[c.tangential_row] @ qdd + Jdqd[c.tangential_row])
        if any(
            s != 0 and abs(slips[k]) <= SLIP_TOLERANCE and s * accelerations[k] < -RELEASE_TOLERANCE
            for k, s in sign.items()
        ):
            continue
        return trial
    return None


def _friction_impulses(shared, constraints, mu):
    """Post-impact velocities and the impulses (stacked, and :func:`impulses_by_name`) with
    ``constraints`` kept, from the impact's :class:`SharedInverse` (its ``free`` the
    velocities before)."""
    qd, impulse = shared.solve(constraints, mu, np.zeros(len(_rows(constraints))))
    return qd, impulse, impulses_by_name(constraints, impulse, mu)


def impulses_by_name(constraints, impulse, mu) -> dict:
    """``name -> impulse rows`` of the impulses stacked by the rows of ``constraints``: a
    sliding contact's in its sticking rows' order, its tangential impulse ``-mu s lambda_n``."""
    by_name, i = {}, 0
    for c in constraints:
        values = impulse[i : i + len(c.rows)]
        if c.sliding:
            pair = {c.normal_row: values[0], c.tangential_row: -mu * c.sliding * values[0]}
            values = np.array([pair[r] for r in c.sticking_rows])
        by_name[c.name] = values
        i += len(c.rows)
    return by_name


def impulse_groups(result: ImpactResult, group=None) -> dict:
    """``group -> (tangential, normal)`` impulse [N s] of an impact's result, summed over each
    group of its floor contacts (``group(c)``, default one group per contact)."""
    group = group or (lambda c: c.name)
    out = {}
    for c in result.active:
        if c.floor:
            rows, values = sticking(c).rows, result.impulses[c.name]
            t, n = out.get(group(c), (0.0, 0.0))
            out[group(c)] = (t + values[rows.index(c.tangential_row)], n + values[rows.index(c.normal_row)])
    return out


def friction_impact(M, J, qd_minus, existing, new, mu, order=None, group=None) -> ImpactResult:
    """:func:`impact` with Coulomb friction of coefficient ``mu``.

    The rigid impact first (sliding contacts made to stick), taken when the impulses of
    every group of floor contacts (``group(c)``, default one per contact) lie inside the
    cone, so that a large ``mu`` gives the rigid numbers.  Otherwise the states of the
    touching contacts are enumerated, the largest kept sets first and, within one, every
    group sticking before any slides: the first admissible one is taken (kept normal
    impulses >= 0, released contacts separating, a sticking group's impulse inside the
    cone, a sliding group's on the cone's edge with its post-impact slip velocity of the
    group's sign or zero).  A sliding group leaves the impact sliding.  Its impulses
    never add energy (see the module's docstring)."""
    group = group or (lambda c: c.name)
    existing = [sticking(c) for c in existing]
    try:
        result = impact(M, J, qd_minus, existing, new, order)
    except RuntimeError:
        result = None
    if result is not None:
        force = np.concatenate([result.impulses[c.name] for c in result.active]) if result.active else np.zeros(0)
        if all(m >= -IMPACT_TOLERANCE for m in cone_margins(result.active, force, mu, group).values()):
            return result
    active = existing + [c for c in new if c not in existing]
    bilateral = [c for c in active if not c.unilateral]
    touching = [c for c in active if c.unilateral]
    shared = SharedInverse(M, J, free=qd_minus)
    for gone, sign, trial in _state_trials(bilateral, touching, group):
        qd, impulse, by_name = _friction_impulses(shared, trial, mu)
        if not all(J[c.normal_row] @ qd >= -IMPACT_TOLERANCE for c in gone):
            continue
        normal = [by_name[c.name][sticking(c).rows.index(c.normal_row)] for c in trial if c.unilateral]
        if min(normal, default=0.0) < -IMPACT_TOLERANCE:
            continue
        margins = cone_margins(trial, impulse, mu, group)
        if any(s == 0 and margins[k] < -IMPACT_TOLERANCE for k, s in sign.items()):
            continue
        slips = {group(c): J[c.tangential_row] @ qd for c in trial if c.floor}
        if any(s != 0 and s * slips[k] < -IMPACT_TOLERANCE for k, s in sign.items()):
            continue
        return ImpactResult(qd, tuple(trial), by_name, tuple(c.name for c in gone if c in existing))
    raise RuntimeError("no admissible set of contacts for this impact, with friction")
