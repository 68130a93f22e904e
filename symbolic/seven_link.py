"""The realistic seven-link walker of Table I (section II-B): its parameters and mechanics.

The candidate constraints (bisecting hip, knee stops and latches, knee flexion stops,
rolling heels and toes) and :class:`SevenLinkMechanics`, which integrates them with
contact release, creation and impacts in one compiled C call per time step.

Reading of Table I, stated once:

* upper body: 8 kg, 0.11 kg m^2, CoM 0.2 m above the hip and 0.02 m behind it (w < 0);
* upper and lower legs: 0.7 kg, 0.005 kg m^2, 0.3 m, CoM halfway;
* feet: 0.1 kg, 1e-4 kg m^2.  Each has a round heel and a round toe of radius
  ``r_f = 0.02`` m; their centres lie ``l_f = 0.085`` m apart on a line through the
  ankle, the heel centre ``h_f = 0.025`` m behind the ankle, so the toe centre is
  0.06 m ahead of it; the CoM is on that line ``w = 0.0175`` m ahead of the ankle
  (``c = 0``), which is exactly midway between the two centres.  The ankle is thus
  ``r_f`` above a flat floor, and the leg length (hip to floor, knee straight) is
  0.3 + 0.3 + 0.02 = 0.62 m.

Not in Table I: each knee also has a flexion stop at :data:`KNEE_FLEXION_LIMIT`
(1.75 rad, 100 degrees), a rigid unilateral constraint that closes with an impact
like the hyperextension stop.  The paper gives no angle, so this one is an
assumption: the nominal swing flexes its knee to at most 1.13 rad (at retraction
speeds from -1.2 to 0.3), so a walking step stays 0.6 rad clear of the stop, while
without one a falling step spins the free knee through full turns (to 6 rad and
more), which the links of a knee like Meta's, the lower leg folding behind the
upper leg, cannot; 100 degrees is a stop well short of that fold and of a human
knee's 140 degrees.

Also not in Table I: ``friction``, the feet's Coulomb coefficient.  The default (None) is the
paper's rigid no-slip contact, and its numbers are unchanged.  With a coefficient, a foot slides
when its tangential force would leave the cone, and impacts follow the Coulomb law of
:mod:`symbolic.contacts`.  That step is compiled apart, with the friction inputs at the end of
its mode; a sliding foot's columns of its contact solve are added to the symmetric one by
Woodbury's identity.  Sliding and sticking are located events of the compiled step's release
margin, so the compiled loop runs them too, with the Python loop's numbers.  The decisions
(:func:`~symbolic.contacts.friction_release`, :func:`~symbolic.contacts.friction_impact`) are
made between the runs by their C twins in ``mechanics_core.c``, with numpy's arithmetic and so
the Python's numbers to the bit (the Python ones without numpy's LAPACK there, or with
:data:`PYTHON_EVENTS`).

Angles are absolute (see :mod:`symbolic.multibody`): a leg at angle 0 hangs straight
down; positive angles turn counter-clockwise, with the walker walking towards +x.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import logging
import math
import os
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import NamedTuple

import casadi as ca
import numpy as np

from .compiled import compile_library, compile_library_later, dense, generate_source, saved_functions
from .contacts import (
    RELEASE_TOLERANCE,
    SLIP_TOLERANCE,
    Constraint,
    ImpactResult,
    accelerations,
    check_friction,
    choose_release,
    friction_impact,
    friction_release,
    impact,
    impulses_by_name,
    kkt_solver,
    release,
    sliding,
    sticking,
)
from .multibody import Body, PlanarMultibody
from .roots import event_root


class SimulationFailure(RuntimeError):
    """The integration cannot go on: an impact with no admissible contact set, a singular
    contact set, a non-finite state.  ``reason`` says why, ``time`` when [s, on the run's
    clock]: a numerical failure, not a fall."""

    def __init__(self, reason: str, time: float):
        super().__init__(f"{reason} (at t = {time:.6g} s)")
        self.reason, self.time = reason, float(time)


def _forgetting_views_on_failure(method):
    """``method`` of a :class:`SevenLinkMechanics` that forgets the cached views when it fails
    (:meth:`SevenLinkMechanics.forget_views`)."""

    @functools.wraps(method)
    def run(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except EventListFull:  # not a failure of the walker: the run goes again on a longer list
            raise
        except SimulationFailure:
            self.forget_views()
            raise

    return run


#: the knees' flexion stop: the largest angle between the upper and lower leg [rad]
KNEE_FLEXION_LIMIT = 1.75
#: a Coulomb coefficient for rubber soles on a dry hard floor [-] (a rubber-on-concrete or
#: -wood value of 0.6 to 1.0 in engineering tables; the low end taken), for the friction option
FRICTION_RUBBER = 0.6
#: Table I's parameters that may be negative or zero (centre-of-mass offsets)
SIGNED_PARAMETERS = ("body_com_offset", "foot_com_offset")
#: distances of a centre of mass from its joint along the body (zero allowed)
COM_DISTANCES = ("body_com_height", "upper_leg_com", "lower_leg_com")


@dataclass(frozen=True)
class RealisticWalkerParameters:
    """Table I of the paper (SI units).

    Attributes
    ----------
    body_mass, body_inertia : float            [kg], [kg m^2]
    body_com_height, body_com_offset : float   CoM above the hip, and ahead of it [m]
    upper_leg_mass, upper_leg_inertia, upper_leg_length, upper_leg_com : float
        [kg], [kg m^2], [m], CoM below the hip [m]
    lower_leg_mass, lower_leg_inertia, lower_leg_length, lower_leg_com : float
        [kg], [kg m^2], [m], CoM below the knee [m]
    foot_mass, foot_inertia : float            [kg], [kg m^2]
    foot_length : float                        heel-to-toe centre distance [m]
    foot_com_offset : float                    CoM ahead of the ankle [m]
    foot_radius : float                        heel and toe radius r_f [m]
    heel_ankle : float                         heel centre behind the ankle h_f [m]
    gravity : float                            [m/s^2]
    knee_flexion_limit : float                 the knees' flexion stop [rad] (not in Table I;
                                               :data:`KNEE_FLEXION_LIMIT`)
    friction : float or None                   the Coulomb coefficient mu [-] of the feet on the
                                               floor (not in Table I): the largest ratio of the
                                               tangential to the normal floor force before a foot
                                               slides.  None (or inf), the default, is the paper's
                                               rigid no-slip contact; a finite value is the
                                               friction-limited option (:mod:`symbolic.contacts`;
                                               :data:`FRICTION_RUBBER` for rubber soles)
    """

    body_mass: float = 8.0
    body_inertia: float = 0.11
    body_com_height: float = 0.2
    body_com_offset: float = -0.02
    upper_leg_mass: float = 0.7
    upper_leg_inertia: float = 0.005
    upper_leg_length: float = 0.3
    upper_leg_com: float = 0.15
    lower_leg_mass: float = 0.7
    lower_leg_inertia: float = 0.005
    lower_leg_length: float = 0.3
    lower_leg_com: float = 0.15
    foot_mass: float = 0.1
    foot_inertia: float = 0.0001
    foot_length: float = 0.085
    foot_com_offset: float = 0.0175
    foot_radius: float = 0.02
    heel_ankle: float = 0.025
    gravity: float = 9.81
    knee_flexion_limit: float = KNEE_FLEXION_LIMIT
    friction: float | None = None

    def __post_init__(self):
        check_friction(self.friction)
        for f in fields(self):
            if f.name == "friction":
                continue
            value = getattr(self, f.name)
            finite = isinstance(value, (int, float)) and math.isfinite(value)
            # offsets may take either sign, a centre of mass may sit at its joint; every mass,
            # inertia, length, radius and gravity is positive
            if f.name in SIGNED_PARAMETERS:
                ok, need = finite, "a finite number"
            elif f.name in COM_DISTANCES:
                ok, need = finite and value >= 0, "a non-negative finite number [m]"
            else:
                ok, need = finite and value > 0, "a positive finite number"
            if not ok:
                raise ValueError(f"{f.name} must be {need}, got {value!r}")
        if not 0.0 < self.knee_flexion_limit < math.pi:
            raise ValueError(f"knee_flexion_limit must lie in (0, pi) rad, got {self.knee_flexion_limit!r}")

    @property
    def leg_length(self) -> float:
        """Hip to floor with the knee straight and the foot flat [m]."""
        return self.upper_leg_length + self.lower_leg_length + self.foot_radius


BODIES = ("body", "upper_leg_1", "lower_leg_1", "foot_1", "upper_leg_2", "lower_leg_2", "foot_2")


def multibody(p: RealisticWalkerParameters | None = None) -> PlanarMultibody:
    """The seven bodies as a tree hanging from the hip (the upper body's proximal point)."""
    p = p or RealisticWalkerParameters()
    # the upper body's axis points down at angle 0, so its CoM sits at a negative "along"
    bodies = [Body("body", p.body_mass, p.body_inertia, p.body_com_height, -p.body_com_height, p.body_com_offset)]
    for side in ("1", "2"):
        bodies += [
            Body(
                f"upper_leg_{side}",
                p.upper_leg_mass,
                p.upper_leg_inertia,
                p.upper_leg_length,
                p.upper_leg_com,
                0.0,
                "body",
                0.0,
            ),
            Body(
                f"lower_leg_{side}",
                p.lower_leg_mass,
                p.lower_leg_inertia,
                p.lower_leg_length,
                p.lower_leg_com,
                0.0,
                f"upper_leg_{side}",
            ),
            Body(f"foot_{side}", p.foot_mass, p.foot_inertia, 0.0, 0.0, p.foot_com_offset, f"lower_leg_{side}"),
        ]
    return PlanarMultibody(bodies, gravity=p.gravity)


def bisecting_hip(mb: PlanarMultibody):
    """The hip mechanism keeps the upper body midway between the upper legs.

    All angles are absolute and 0 is upright for the body (its CoM sits at a negative
    ``along``) as it is straight down for a leg, so "midway" is the mean angle."""
    return mb.angle("body") - 0.5 * (mb.angle("upper_leg_1") + mb.angle("upper_leg_2"))


def knee_latch(mb: PlanarMultibody, side: str):
    """A latched knee: the lower leg in line with the upper leg."""
    return mb.angle(f"lower_leg_{side}") - mb.angle(f"upper_leg_{side}")


def foot_circle_centres(mb: PlanarMultibody, p: RealisticWalkerParameters, side: str):
    """Heel and toe circle centres of a foot (ankle at along = 0)."""
    foot = f"foot_{side}"
    heel = mb.point(foot, 0.0, -p.heel_ankle)
    toe = mb.point(foot, 0.0, p.foot_length - p.heel_ankle)
    return heel, toe


def rolling_contact(mb: PlanarMultibody, p: RealisticWalkerParameters, centre, side: str, x0, floor=0.0):
    """A circle of the foot rolling without slip on a flat floor at height ``floor``.

    Vertical: the centre stays ``r_f`` above the floor.  Horizontal: the contact point
    has no velocity, ``xdot_c + r_f thetadot_foot = 0``, integrated to
    ``x_c + r_f theta_foot = x0``.
    """
    theta = mb.angle(f"foot_{side}")
    return ca.vertcat(centre[0] + p.foot_radius * theta - x0, centre[1] - p.foot_radius - floor)


# --------------------------------------------------------------------------- contact modes

#: Candidate constraint rows of the seven-link walker, in this order.
HIP = Constraint("hip", (0,))
KNEE_STOP = {s: Constraint(f"knee_{s}", (r,), normal_row=r) for s, r in (("1", 1), ("2", 2))}
KNEE_LATCH = {s: Constraint(f"knee_{s}", (r,)) for s, r in (("1", 1), ("2", 2))}
HEEL = {"1": Constraint("heel_1", (3, 4), normal_row=4), "2": Constraint("heel_2", (7, 8), normal_row=8)}
TOE = {"1": Constraint("toe_1", (5, 6), normal_row=6), "2": Constraint("toe_2", (9, 10), normal_row=10)}
#: a knee at its flexion stop: unilateral (the stop can only push the knee open), released
#: by the release test when the knee extends again
KNEE_FLEXION = {s: Constraint(f"flexion_{s}", (r,), normal_row=r) for s, r in (("1", 11), ("2", 12))}
#: a gap counts as a violation below this [m or rad]: a contact released at rest must not be
#: re-made by the rounding of the projection
GAP_TOLERANCE = 1e-9
#: a constraint met slower than this [m/s or rad/s] is joined without an impact: it ends the
#: Zeno cascade of ever smaller impacts between a landing flat foot and the trailing foot
CONTACT_SPEED = 1e-3
#: the four floor circles, in the order of the rolling anchors
CIRCLES = ("heel_1", "toe_1", "heel_2", "toe_2")
#: existing floor contacts are checked for a pulling impulse in this order (section II-B)
IMPACT_ORDER = ("toe_1", "toe_2", "heel_1", "heel_2")


#: length of the contact constants: the rolling anchors x0 of heel 1, toe 1, heel 2 and toe 2
#: [m], then the floor level under foot 1 and under foot 2 [m, up positive]
N_ANCHORS = 6


def candidate_rows(mb: PlanarMultibody, p: RealisticWalkerParameters, anchors):
    """All 13 candidate constraint functions for the contact constants ``anchors``
    (see :data:`N_ANCHORS`): the hip, the knees' flexion (the hyperextension stops and
    latches), the heels' and toes' rolling rows, then the knees' distance from their
    flexion stops.  A floor contact's second row is its gap."""
    rows = [bisecting_hip(mb)]
    rows += [mb.angle(f"upper_leg_{s}") - mb.angle(f"lower_leg_{s}") for s in ("1", "2")]  # knee flexion >= 0
    k = 0
    for j, side in enumerate(("1", "2")):
        for centre in foot_circle_centres(mb, p, side):
            roll = rolling_contact(mb, p, centre, side, anchors[k], floor=anchors[4 + j])
            rows += [roll[0], roll[1]]
            k += 1
    rows += [p.knee_flexion_limit - (mb.angle(f"upper_leg_{s}") - mb.angle(f"lower_leg_{s}")) for s in ("1", "2")]
    return ca.vertcat(*rows)


#: at most this many unilateral constraints are active at once (heels, toes and knee stops)
MAX_FLOOR_CONTACTS = 4
N_ROWS = 13


class ModeView(NamedTuple):
    """An active set as the compiled step sees it.

    ``mask``: the independent rows of the active constraints; column i of
    ``release_masks`` the same for the set without its i-th floor contact, whose
    normal row column i of ``release_rows`` selects; ``closing``: the normal rows of
    the inactive candidates (floor contacts and knee stops that may close);
    ``floor``: the normal rows of the active floor contacts and knee stops;
    ``exact``: per set (the whole one, then column i's) whether it keeps the normal
    rows of all its floor contacts, so that its compiled normal forces are the
    release test's (with a normal row dropped as dependent, its load is shared)."""

    mask: np.ndarray
    release_masks: np.ndarray
    release_rows: np.ndarray
    closing: np.ndarray
    floor: np.ndarray
    packed: np.ndarray  #: all of it as the compiled step reads it (see :func:`_pack`)
    exact: tuple = ()


def _pack(mask, release_masks, release_rows, closing, floor) -> np.ndarray:
    """Masks, release columns and the event rows in the compiled step's layout."""
    closing_mask, floor_mask, used = np.zeros(N_ROWS), np.zeros(N_ROWS), np.zeros(MAX_FLOOR_CONTACTS)
    closing_mask[closing] = floor_mask[floor] = 1.0
    used[: len(floor)] = 1.0
    return np.concatenate(
        [mask, release_masks.ravel(order="F"), release_rows.ravel(order="F"), closing_mask, floor_mask, used]
    )


# the compiled step's flat output: the next start (q, qd, qdd), the gaps of every
# candidate row, the release rates, the forces, the torques, the forces of each release
# set, then the closing gap and the release margin
_Q, _QD = slice(0, 9), slice(9, 18)
_GAPS = slice(27, 27 + N_ROWS)
_RATES = slice(_GAPS.stop, _GAPS.stop + MAX_FLOOR_CONTACTS)
_FORCES = slice(_RATES.stop, _RATES.stop + N_ROWS)
_U = slice(_FORCES.stop, _FORCES.stop + 3)
_RELEASE_FORCES = slice(_U.stop, _U.stop + N_ROWS * MAX_FLOOR_CONTACTS)
#: where a compiled end holds q and the gaps of the candidate rows (indices for :class:`Affine`)
END_Q, END_GAPS = _Q.start, _GAPS.start

#: True runs every :meth:`SevenLinkMechanics.simulate_until` on the Python loop, the baseline
#: the compiled loop (``symbolic/c/step_loop.c``) is measured and tested against;
#: ``SWINGLEG_PYTHON_LOOP=1`` sets it in every process (a sweep's workers too)
PYTHON_LOOP = os.environ.get("SWINGLEG_PYTHON_LOOP", "") not in ("", "0")
#: True keeps the compiled time steps but handles every event in Python (the loop of
#: ``step_loop.c`` returning to Python at each release, contact and impact): the
#: configuration before the events moved to C (``mechanics_run.c``), for the benchmark, and a
#: frictional walker's decisions in Python (``contacts.friction_release`` and
#: ``friction_impact`` in place of their C twins); ``SWINGLEG_PYTHON_EVENTS=1`` sets it in every
#: process
PYTHON_EVENTS = os.environ.get("SWINGLEG_PYTHON_EVENTS", "") not in ("", "0")
#: True walks the realistic walker's phases in Python between the C runs (one C call per phase)
#: instead of the whole step in one call of ``walk_step.c``: the configuration before, for the
#: benchmark and the tests; ``SWINGLEG_PYTHON_PHASES=1`` sets it in every process
PYTHON_PHASES = os.environ.get("SWINGLEG_PYTHON_PHASES", "") not in ("", "0")
#: True runs :meth:`SevenLinkMechanics.simulate_until` on the generic step (every active set
#: by its masks over all candidate rows) instead of the step specialized to each set, the
#: baseline the specialized steps are measured and tested against; ``SWINGLEG_GENERIC_STEP=1``
#: sets it in every process
GENERIC_STEP = os.environ.get("SWINGLEG_GENERIC_STEP", "") not in ("", "0")
#: a set gets a step of its own (compiled in the background) once the C runs have entered it
#: this often: the sets a walk keeps meeting, not those of a single fall, which would cost more
#: compiling than they save; 0 never specializes (``SWINGLEG_SPECIALIZE_AFTER`` sets it)
SPECIALIZE_AFTER = int(os.environ.get("SWINGLEG_SPECIALIZE_AFTER", "10"))
#: True waits for a set's specialized step to be compiled instead of running the generic one
#: meanwhile (the numbers are the same; a benchmark or a test of the specialized steps wants them)
WAIT_FOR_STEPS = os.environ.get("SWINGLEG_WAIT_FOR_STEPS", "") not in ("", "0")
_log = logging.getLogger(__name__)
_FAILURE_LOGGED = False

#: the compiled loop's return codes
_RUN_END, _RUN_RELEASE, _RUN_EVENT, _RUN_WITNESS, _RUN_DIVERGED = range(5)
_C = Path(__file__).with_name("c")
#: the hand-written C of the step library, in the order they are compiled, and their headers:
#: the time steps (``step_loop.c``), the decisions between them (``mechanics_core.c``: mode
#: views, the exact release test, impacts and contacts) and the run around both
#: (``mechanics_run.c``: ``simulate_until`` with its events); the mechanics' FMU builds from
#: the same files
C_SOURCES = (_C / "step_loop.c", _C / "mechanics_core.c", _C / "mechanics_run.c")
C_HEADERS = (_C / "mechanics_core.h", _C / "mechanics_run.h")
#: the realistic walker's whole step on those runs (``walk_step.c``:
#: :meth:`SevenLinkMechanics.walk_in_c`), in the step library only (the mechanics' FMU runs
#: its own controller's steps)
WALK_SOURCES = (_C / "walk_step.c", _C / "walk_step.h")


@dataclass(frozen=True)
class Affine:
    """``sum(weight * end[index]) + sum(constants)`` of a compiled step's flat end, summed in
    this order (so that Python and the compiled loop round alike)."""

    terms: tuple  #: ``((index, weight), ...)``, indices from :data:`END_Q`, :data:`END_GAPS`
    constants: tuple = ()

    def value(self, end) -> float:
        acc = 0.0
        for index, weight in self.terms:
            acc += weight * end[index]
        for constant in self.constants:
            acc += constant
        return acc


@dataclass(frozen=True)
class Witness:
    """A witness for :meth:`SevenLinkMechanics.simulate_until` as data, which the compiled loop
    evaluates itself: the smallest over ``groups`` of the largest of each group's
    :class:`Affine` values, of a compiled step's flat end."""

    groups: tuple  #: ``((Affine, ...), ...)``

    @classmethod
    def affine(cls, terms, constants=()) -> "Witness":
        """One :class:`Affine` function as the witness."""
        return cls(((Affine(tuple(terms), tuple(constants)),),))

    @classmethod
    def largest(cls, *affines: Affine) -> "Witness":
        """The largest of several :class:`Affine` functions."""
        return cls((tuple(affines),))

    def smallest(self, other: "Witness") -> "Witness":
        """The smaller of the two witnesses."""
        return Witness(self.groups + other.groups)

    def value(self, end) -> float:
        best = math.inf
        for group in self.groups:
            largest = -math.inf
            for row in group:
                value = row.value(end)
                if value > largest:
                    largest = value
            if largest < best:
                best = largest
        return best

    @functools.cached_property
    def packed(self) -> np.ndarray:
        """The layout ``step_loop.c`` reads: the number of groups, per group its number of rows,
        per row its number of terms, their (index, weight) pairs, its number of constants and
        the constants."""
        flat = [len(self.groups)]
        for group in self.groups:
            flat.append(len(group))
            for row in group:
                flat.append(len(row.terms))
                for index, weight in row.terms:
                    flat += [index, weight]
                flat.append(len(row.constants))
                flat += list(row.constants)
        return np.array(flat, dtype=float)


#: every candidate constraint in the C core's numbering (``MC_HIP`` ... ``MC_FLEXION_2``)
C_CONSTRAINTS = (
    HIP,
    KNEE_STOP["1"],
    KNEE_STOP["2"],
    KNEE_LATCH["1"],
    KNEE_LATCH["2"],
    HEEL["1"],
    TOE["1"],
    HEEL["2"],
    TOE["2"],
    KNEE_FLEXION["1"],
    KNEE_FLEXION["2"],
)
# by equality: a knee's stop and its latch differ in their normal row
_C_ID = {c: i for i, c in enumerate(C_CONSTRAINTS)}
#: the largest rate of a running walker [rad/s, m/s]: past it a run has diverged (a servo too
#: stiff for the time step blows up within a step or two, and its wild state could meet a
#: fall's witness before it turns non-finite); a falling walker's knees spin at tens of rad/s
MAX_RATE = 1e4
DIVERGED = f"the integration diverged (a non-finite state, or a rate beyond {MAX_RATE:g} rad/s or m/s)"
#: the C core's failure codes (``mechanics_core.h``), as the reasons of a SimulationFailure
C_FAILURES = {
    1: "a generated function failed",
    2: "a singular contact set",
    3: "more unilateral contacts than the compiled step's four",
    4: "no admissible set of contacts for this impact",
    5: DIVERGED,
    6: "more contact events in one run than its event list holds",
    7: "no configuration on the section",
}
#: the C failure code of a run whose events outgrow its list (simulate_until then runs it
#: again on a longer list, and past the longest on Python's events)
C_EVENT_LIST_FULL = 6


def _diverged(end) -> bool:
    """Whether a compiled end has diverged, as ``step_loop.c`` tests it: a NaN or an infinity
    anywhere in its state (it makes the sum one), or a rate beyond :data:`MAX_RATE`."""
    return not math.isfinite(end[:27].sum()) or bool(np.max(np.abs(end[9:18])) > MAX_RATE)


class EventListFull(SimulationFailure):
    """A compiled run logged more events than its list holds (:data:`MAX_RUN_EVENTS`, grown up
    to :data:`LARGEST_RUN_EVENTS`)."""


#: the C run's event kinds (``MR_EVENT_*``), as simulate_until names them, and the swing's start
#: in a whole step's list (``walk_step.h``)
_C_EVENTS = {1: "release", 2: "impact", 3: "contact", 4: "witness", 5: "pending", 6: "swing"}
_N_PACKED = N_ROWS + 2 * N_ROWS * MAX_FLOOR_CONTACTS + 2 * N_ROWS + MAX_FLOOR_CONTACTS
#: how many events one compiled run may log at first (a step has about 15)
MAX_RUN_EVENTS = 1024
#: a run whose events outgrow its list runs again in C on a list this many times longer, up to
#: :data:`LARGEST_RUN_EVENTS` (a falling walker's chattering contacts log thousands)
EVENT_LIST_GROWTH = 16
LARGEST_RUN_EVENTS = 1 << 18
#: past this many events one run on Python's events (where it goes past :data:`LARGEST_RUN_EVENTS`)
#: is a numerical failure: contacts that chatter without end (a Zeno sequence of impacts) would
#: otherwise run on for hours and fill the memory
MAX_PYTHON_EVENTS = 1 << 18


class CImpact(ctypes.Structure):
    """``MC_Impact`` of ``symbolic/c/mechanics_core.h``: an impact's result."""

    _fields_ = [
        ("qd", ctypes.c_double * 9),
        ("active", ctypes.c_int * len(C_CONSTRAINTS)),
        ("n_active", ctypes.c_int),
        ("released", ctypes.c_int * len(C_CONSTRAINTS)),
        ("n_released", ctypes.c_int),
        ("impulse", ctypes.c_double * N_ROWS),
    ]


class CFrictionImpact(ctypes.Structure):
    """``MC_FrictionImpact`` of ``symbolic/c/mechanics_core.h``: a frictional impact's result."""

    _fields_ = [
        ("qd", ctypes.c_double * 9),
        ("active", ctypes.c_int * len(C_CONSTRAINTS)),
        ("slide", ctypes.c_int * len(C_CONSTRAINTS)),
        ("n_active", ctypes.c_int),
        ("released", ctypes.c_int * len(C_CONSTRAINTS)),
        ("n_released", ctypes.c_int),
        ("impulse", ctypes.c_double * N_ROWS),
    ]


class CView(ctypes.Structure):
    """``MC_View`` of ``symbolic/c/mechanics_core.h``: a :class:`ModeView` as the C core keeps it."""

    _fields_ = [
        ("packed", ctypes.c_double * _N_PACKED),
        ("exact", ctypes.c_int * (1 + MAX_FLOOR_CONTACTS)),
        ("floor", ctypes.c_int * MAX_FLOOR_CONTACTS),
        ("n_floor", ctypes.c_int),
    ]


class CMechanics(ctypes.Structure):
    """``MR_Mechanics`` of ``symbolic/c/mechanics_run.h``: the state of a compiled run."""

    _fields_ = [
        ("active", ctypes.c_int * len(C_CONSTRAINTS)),
        ("n_active", ctypes.c_int),
        ("anchors", ctypes.c_double * N_ANCHORS),
        ("law", ctypes.c_double * 13),
        ("view", CView),
        ("mode", ctypes.c_double * 256),
        ("n_end", ctypes.c_int),
        ("event_tolerance", ctypes.c_double),
        ("swing_side", ctypes.c_int),
        ("level_set", ctypes.c_int),
        ("swings", ctypes.c_int),
        ("n_floor_heights", ctypes.c_int),
        ("floor_heights", ctypes.c_double * 4096),
        ("n_events", ctypes.c_long),
        ("last_event", ctypes.c_int),
        ("last_event_time", ctypes.c_double),
        ("last_impact_time", ctypes.c_double),
        ("dissipated", ctypes.c_double),
        ("failure_time", ctypes.c_double),
    ]


class _CEvent(ctypes.Structure):
    _fields_ = [
        ("time", ctypes.c_double),
        ("loss", ctypes.c_double),
        ("kind", ctypes.c_int),
        ("n_names", ctypes.c_int),
        ("names", ctypes.c_int * (2 * len(C_CONSTRAINTS))),
    ]


class _CUntil(ctypes.Structure):
    _fields_ = [
        ("law", ctypes.c_void_p),
        ("n_law", ctypes.c_int),
        ("hold", ctypes.c_int),
        ("witness", ctypes.c_void_p),
        ("stop_off_floor", ctypes.c_int),
        ("landing", ctypes.c_int),
        ("upper_leg_length", ctypes.c_double),
        ("lower_leg_length", ctypes.c_double),
        ("dt", ctypes.c_double),
        ("project", ctypes.c_int),
        ("events", ctypes.POINTER(_CEvent)),
        ("max_events", ctypes.c_int),
        ("n_events", ctypes.c_int),
        ("outcome", ctypes.c_int),
        ("time", ctypes.c_double),
    ]


#: the length of the torque law's parameters in a whole step (``MR_WALK_LAW``)
WALK_LAW = 15


class CWalk(ctypes.Structure):
    """``MR_Walk`` of ``symbolic/c/walk_step.h``: the controller, the step's settings and what
    happened, for :meth:`SevenLinkMechanics.walk_in_c`."""

    _fields_ = [
        ("push_law", ctypes.c_double * WALK_LAW),
        ("swing_law", ctypes.c_double * WALK_LAW),
        ("spring", ctypes.c_int),
        *((name, ctypes.c_double) for name in ("step_time", "knot_fraction", "minimum_swing", "extra_knot_time")),
        *((name, ctypes.c_double) for name in ("extra_knot_way", "extra_knot_share", "interleg_angle")),
        *((name, ctypes.c_double) for name in ("push_off_range", "foot_radius", "floor_height", "max_time")),
        ("fall_height", ctypes.c_double),
        ("pending", ctypes.c_int * 4),
        ("n_pending", ctypes.c_int),
        ("until", _CUntil),
        ("events", ctypes.POINTER(_CEvent)),
        ("max_events", ctypes.c_int),
        ("n_events", ctypes.c_int),
        ("outcome", ctypes.c_int),
        ("failure", ctypes.c_int),
        *((name, ctypes.c_double) for name in ("time", "swing_start", "loss", "step_length")),
        *((name, ctypes.c_double) for name in ("interleg_angle_at_strike", "fall_rate", "landing_floor")),
        ("foot_floor", ctypes.c_double),
    ]


@functools.lru_cache(maxsize=1)
def _numpy_lapack():
    """The addresses of cblas dgemm, dgemv and ddot and LAPACK dgesv, dsyevd and dgelsd in the
    BLAS numpy itself calls (its bundled scipy-openblas), or None when numpy is built
    otherwise: with them the compiled impacts and projections use numpy's arithmetic, and give
    :func:`~symbolic.contacts.impact`'s and :meth:`SevenLinkMechanics.project`'s numbers bit
    for bit."""
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"]
    except (KeyError, TypeError):
        return None
    folder = Path(np.__file__).parent.parent / "numpy.libs"
    found = sorted(folder.glob("libscipy_openblas64_*.so"))
    if blas != "scipy-openblas" or len(found) != 1 or _lapack_missing():
        return None
    lib = ctypes.CDLL(str(found[0]))  # numpy's _umath_linalg has it loaded: the same copy
    names = (
        "scipy_cblas_dgemm64_",
        "scipy_cblas_dgemv64_",
        "scipy_dgesv_64_",
        "scipy_dsyevd_64_",
        "scipy_cblas_ddot64_",
        "scipy_dgelsd_64_",
    )
    try:
        return tuple(ctypes.cast(getattr(lib, n), ctypes.c_void_p).value for n in names)
    except AttributeError:
        return None


def _numpy_svd():
    """The address of LAPACK dgesdd in numpy's own BLAS (what ``np.linalg.svd`` calls), for the
    C core's friction decisions, or None (see :func:`_numpy_lapack`)."""
    if _numpy_lapack() is None:
        return None
    (found,) = sorted((Path(np.__file__).parent.parent / "numpy.libs").glob("libscipy_openblas64_*.so"))
    try:
        return ctypes.cast(ctypes.CDLL(str(found)).scipy_dgesdd_64_, ctypes.c_void_p).value
    except AttributeError:
        return None


def _lapack_missing() -> bool:
    from . import contacts

    return contacts._lapack is None


#: a constraint id in an event of the C run: its name, an impact's released one as ``-name``
_C_NAMES = {
    **{i: c.name for i, c in enumerate(C_CONSTRAINTS)},
    **{-1 - i: f"-{c.name}" for i, c in enumerate(C_CONSTRAINTS)},
}
#: ``_CEvent`` as numpy reads it, for an event list read in one piece (ctypes reads fields one by one)
_EVENT_DTYPE = np.dtype(
    [("time", "f8"), ("loss", "f8"), ("kind", "i4"), ("n_names", "i4"), ("names", "i4", (2 * len(C_CONSTRAINTS),))]
)


def _events_of(buffer, n: int) -> list:
    """The first ``n`` events of a C run's event list, as simulate_until lists them."""
    return _decoded(np.frombuffer(buffer, _EVENT_DTYPE, count=n))


def _decoded(records: np.ndarray) -> list:
    return [
        (time, _C_EVENTS[kind], tuple(_C_NAMES[i] for i in names[:count]), loss)
        for time, loss, kind, count, names in records.tolist()
    ]


class EventLog(Sequence):
    """A compiled step's events as :func:`_events_of` lists them (a tuple of ``(time, kind,
    names, dissipated energy)``), decoded when first read: a walk seldom reads them, and
    decoding costs about a twentieth of the step.  Equal to the tuple of the same events."""

    __slots__ = ("_records", "_events")

    def __init__(self, records: np.ndarray):
        self._records, self._events = records, None

    def _tuple(self) -> tuple:
        if self._events is None:
            self._events, self._records = tuple(_decoded(self._records)), None
        return self._events

    def __getitem__(self, index):
        return self._tuple()[index]

    def __len__(self) -> int:
        return len(self._tuple()) if self._records is None else len(self._records)

    def __iter__(self):
        return iter(self._tuple())

    def __eq__(self, other) -> bool:
        if isinstance(other, (EventLog, tuple, list)):
            return self._tuple() == tuple(other)
        return NotImplemented

    def __hash__(self) -> int:
        return hash(self._tuple())

    def __repr__(self) -> str:
        return repr(self._tuple())

    def __getstate__(self):
        return self._tuple()

    def __setstate__(self, events):
        self._records, self._events = None, events


@dataclass(frozen=True)
class FootOffFloor:
    """A ``stop`` rule of :meth:`SevenLinkMechanics.simulate_until` as data, which the compiled
    run applies itself: the run ends after an event that leaves leg ``side``'s foot (its heel
    and its toe) off the floor."""

    side: int = 2

    def __call__(self, q, qd, active, event) -> bool:
        return not ({f"heel_{self.side}", f"toe_{self.side}"} & {c.name for c in active})


@dataclass(frozen=True)
class Landing:
    """A ``before_contact`` rule of :meth:`SevenLinkMechanics.simulate_until` as data, which the
    compiled run applies itself: the heel strike of leg ``side``, its heel or toe among the new
    contacts with its knee latched and its ankle ahead of the other leg's (a foot that meets the
    floor earlier, with its knee still bent, is a scuff, not a step)."""

    side: int
    upper_leg_length: float
    lower_leg_length: float

    def ankle_ahead(self, q, side: int) -> float:
        """Leg ``side``'s ankle ahead of the hip [m], as the compiled run rounds it."""
        upper = 3 if side == 1 else 6
        return self.upper_leg_length * math.sin(q[upper]) + self.lower_leg_length * math.sin(q[upper + 1])

    def __call__(self, q, qd, active, new) -> bool:
        s = self.side
        return (
            bool({f"heel_{s}", f"toe_{s}"} & {c.name for c in new})
            and KNEE_LATCH[str(s)] in active
            and self.ankle_ahead(q, s) > self.ankle_ahead(q, 3 - s)
        )


def _unpack(packed) -> ModeView:
    """The :class:`ModeView` of a packed one (its ``closing`` sorted, ``exact`` left out):
    what the step specialized to its set is built from."""
    m, k = N_ROWS, MAX_FLOOR_CONTACTS
    packed = np.asarray(packed, dtype=float)
    mask, at = packed[:m], m
    release_masks = packed[at : at + m * k].reshape((m, k), order="F")
    release_rows = packed[at + m * k : at + 2 * m * k].reshape((m, k), order="F")
    at += 2 * m * k
    closing, used = np.flatnonzero(packed[at : at + m]), int(packed[at + 2 * m :].sum())
    floor = np.array([int(np.argmax(release_rows[:, i])) for i in range(used)], dtype=int)
    return ModeView(mask, release_masks, release_rows, closing, floor, packed.copy())


#: per step library (its path): the packed views of the sets with a specialized step -> its
#: loaded functions (None where its compile failed), and those compiling -> their
#: :class:`~symbolic.compiled.Later`; shared by the mechanics on one library, whose C table
#: of specialized steps is one
_SPECIALIZED: dict = {}


def spd_solve(A, b, order=None):
    """``A \\ b`` for a symmetric positive definite ``A`` by a symbolic LDL^T factorization
    (half the operations of the QR that ``casadi.solve`` expands to, and no square roots),
    eliminating the unknowns in ``order`` (a permutation of their indices; None: as listed),
    which saves the operations on entries that are exact zeros when it creates no fill-in."""
    if order is not None:
        x = spd_solve(A[order, order], b[order, :])
        solved = ca.SX(x.shape[0], x.shape[1])
        solved[order, :] = x
        return solved
    D, LT, p = ca.ldl(ca.densify(A), False)
    return ca.ldl_solve(ca.densify(b), D, LT, p)


def _dot(a, b):
    """``sum a_k b_k`` in index order (exact zeros drop out as CasADi builds it)."""
    total = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        total = total + x * y
    return total


class Delassus:
    """The constrained dynamics' algebra at one state, on the mass matrix's LDLᵀ in its
    elimination order: ``M[order, order] = Uᵀ diag(D) U`` with ``U = I + LT`` (CasADi's
    :func:`casadi.ldl`).  Forward substitutions alone give ``z = U⁻ᵀ f`` and, for each of the
    constraint rows ``rows`` of ``J``, ``y_r = U⁻ᵀ J_rᵀ``; from them the Delassus entries
    ``(J M⁻¹ Jᵀ)_ab = y_a · (y_b / D)`` (``a <= b``: the matrix is symmetric), the rows' free
    accelerations ``J_r M⁻¹ f = y_r · (z / D)``, and the accelerations ``M⁻¹ (f + Σ J_rᵀ λ_r)
    = U⁻¹ ((z + Σ y_r λ_r) / D)`` with one backward substitution.  That is about a quarter less
    than solving ``M`` for ``f`` and every row (both substitutions each) and forming ``J M⁻¹ Jᵀ``
    whole.  Every sum runs in index order and each row's terms are the same whichever other
    rows take part, so a step on a subset of the rows computes each entry it shares with the
    generic step as the generic step does, bit for bit."""

    def __init__(self, M, f, J, rows, order):
        D, LT, p = ca.ldl(ca.densify(M[order, order]), False)
        if list(p) != list(range(len(order))):
            raise RuntimeError(f"casadi.ldl permuted the rows ({p}) where it was asked not to")
        n = len(order)
        self.n, self.order, self.LT = n, list(order), LT
        self.D = [D[k] for k in range(n)]
        self.z = self._forward([f[o] for o in order])
        self.z_D = [v / d for v, d in zip(self.z, self.D)]
        self.y = {r: self._forward([J[r, o] for o in order]) for r in rows}
        self.y_D = {r: [v / d for v, d in zip(y, self.D)] for r, y in self.y.items()}
        self._entries = {}

    def _forward(self, b) -> list:
        """``U⁻ᵀ b`` (``Uᵀ`` is unit lower triangular)."""
        y = list(b)
        for i in range(self.n):
            for k in range(i):
                y[i] = y[i] - self.LT[k, i] * y[k]
        return y

    def _backward(self, b) -> list:
        """``U⁻¹ b``."""
        x = list(b)
        for i in reversed(range(self.n)):
            for k in range(i + 1, self.n):
                x[i] = x[i] - self.LT[i, k] * x[k]
        return x

    def matrix(self, rows):
        """``J M⁻¹ Jᵀ`` on ``rows`` (a sorted list of rows given to the constructor)."""
        for a in rows:
            for b in rows:
                if a <= b and (a, b) not in self._entries:
                    self._entries[a, b] = _dot(self.y[a], self.y_D[b])
        return ca.vertcat(*[ca.horzcat(*[self._entries[min(a, b), max(a, b)] for b in rows]) for a in rows])

    def free(self, rows):
        """``J M⁻¹ f`` on ``rows``."""
        return ca.vertcat(*[_dot(self.y[r], self.z_D) for r in rows])

    def acceleration(self, rows, force):
        """``M⁻¹ (f + Σ J_rᵀ force_r)`` over ``rows``, in their order, and ``force`` aligned with them."""
        v = list(self.z)
        for j, r in enumerate(rows):
            v = [a + b * force[j] for a, b in zip(v, self.y[r])]
        x = self._backward([a / d for a, d in zip(v, self.D)])
        out = [None] * self.n
        for i, o in enumerate(self.order):
            out[o] = x[i]
        return ca.vertcat(*out)


def _flat_end(q1, qd1, qdd1, phi1, rates, force1, u1, release_forces, closing, floor, used, extra=()):
    """A compiled step's end as one flat vector (a call then costs about 3 us of Python), with
    the two event values the loop needs, so that it reads two numbers per step: the smallest
    gap of a constraint that may close, and the quick release test's margin (negative when an
    active floor contact pulls or would lift off on its own, or at one of the ``extra``
    margins: friction's cone edges and slip reversals)."""
    big = 1e10
    closing_gap = ca.mmin(phi1 + big * (1 - closing)) + GAP_TOLERANCE
    margin = ca.mmin(
        ca.vertcat(
            RELEASE_TOLERANCE - ca.vertcat(*rates) + big * (1 - used),
            force1 + RELEASE_TOLERANCE + big * (1 - floor),
            *extra,
        )
    )
    return ca.vertcat(q1, qd1, qdd1, phi1, ca.vertcat(*rates), force1, u1, *release_forces, closing_gap, margin)


def _step_and_start(suffix, start, mode, rhs, finish) -> tuple:
    """The compiled step ``seven_link_step{suffix}`` (RK4 of the accelerations ``rhs(tau, q,
    qd)`` from ``start = (q, qd, qdd, h, t)``, then ``finish(q1, qd1, t1)``) and the start
    ``seven_link_start{suffix}``, the same end evaluation with no integration (a run's first
    state, or one just after an impact)."""
    q0, qd0, qdd0, h, t0 = start
    v2 = qd0 + h / 2 * qdd0
    a2 = rhs(h / 2, q0 + h / 2 * qd0, v2)
    v3 = qd0 + h / 2 * a2
    a3 = rhs(h / 2, q0 + h / 2 * v2, v3)
    v4 = qd0 + h * a3
    a4 = rhs(h, q0 + h * v3, v4)
    q1 = q0 + h / 6 * (qd0 + 2 * v2 + 2 * v3 + v4)
    qd1 = qd0 + h / 6 * (qdd0 + 2 * a2 + 2 * a3 + a4)
    start = ca.vertcat(*start)
    step = ca.Function(f"seven_link_step{suffix}", [start, mode], [finish(q1, qd1, t0 + h)], {"cse": True})
    begin = ca.Function(f"seven_link_start{suffix}", [start, mode], [finish(q0, qd0, t0)], {"cse": True})
    return step.expand(), begin.expand()


def _specialized_step(terms, torque_law, n_mode: int, layout: tuple, order: list, view: ModeView, suffix: str) -> tuple:
    """The step and start of :meth:`SevenLinkMechanics._step_function` for the one active set
    ``view``, from the mechanics' model terms, torque law, mode length,
    :meth:`~SevenLinkMechanics.mode_layout` and the mass matrix's elimination order: the same
    inputs and the same end.

    Only the set's independent rows enter the KKT solves and the projections, and only
    its own release sets are solved, so a step costs a fraction of the generic one.  The
    rows keep the generic order and are weighted by the mode's own mask entries (ones at
    run time), as the generic step weights them: CasADi then builds the same operations on
    them (with the rows as constants it simplifies them into other roundings), and a
    dropped row's terms are exact zeros in the generic step.  Same numbers, bit for bit."""
    n, m, k = 9, N_ROWS, MAX_FLOOR_CONTACTS
    rows = [int(r) for r in np.flatnonzero(view.mask)]
    n_floor = len(view.floor)
    release_rows = [[int(r) for r in np.flatnonzero(view.release_masks[:, i])] for i in range(n_floor)]
    normal_rows = [int(np.flatnonzero(view.release_rows[:, i])[0]) for i in range(n_floor)]
    # the Delassus algebra is needed for every row any of the sets keeps, in the generic order
    columns = sorted(set(rows).union(*release_rows))
    q0, qd0, qdd0 = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
    h, t0 = ca.SX.sym("h"), ca.SX.sym("t")
    mode = ca.SX.sym("mode", n_mode)
    head, law, hold_at = layout
    anchors, p, hold = mode[head:law], mode[law:hold_at], mode[hold_at]
    mask = mode[:m]
    release_masks = ca.reshape(mode[m : m + m * k], m, k)
    release_weights = ca.reshape(mode[m + m * k : head], m, k)
    closing, floor = mode[hold_at + 1 : hold_at + 1 + m], mode[hold_at + 1 + m : hold_at + 1 + 2 * m]
    used = mode[hold_at + 1 + 2 * m : hold_at + 1 + 2 * m + k]

    def constrained(Jd, kkt, kept, weights):
        # the generic masked solve on the kept rows of the Delassus algebra ``kkt``
        if not kept:
            return kkt.acceleration([], []), ca.DM.zeros(m)
        w = weights[kept]
        D = ca.diag(w)
        schur = D @ kkt.matrix(kept) @ D + ca.diag(1 - w)
        force_a = w * spd_solve(schur, w * (-Jd[kept] - kkt.free(kept)))
        force = ca.SX.zeros(m)
        force[kept] = force_a
        return kkt.acceleration(kept, force_a), force

    def projected(q1, qd1):
        zero_u = ca.DM.zeros(3)
        if not rows:
            return q1, qd1, terms(q1, qd1, zero_u, anchors)[4]
        w = mask[rows]
        for _ in range(2):
            _, _, J1, _, phi1 = terms(q1, qd1, zero_u, anchors)[:5]
            Jm = ca.diag(w) @ J1[rows, :]
            q1 = q1 - Jm.T @ spd_solve(Jm @ Jm.T + ca.diag(1 - w), w * phi1[rows])
        _, _, J1, _, phi1 = terms(q1, qd1, zero_u, anchors)[:5]
        Jm = ca.diag(w) @ J1[rows, :]
        return q1, qd1 - Jm.T @ spd_solve(Jm @ Jm.T + ca.diag(1 - w), Jm @ qd1), phi1

    u_start = torque_law(t0, q0, qd0, p)

    def torque(tau, q, qd):
        return hold * u_start + (1 - hold) * torque_law(t0 + tau, q, qd, p)

    def rhs(tau, q, qd):
        M, f, J, Jd = terms(q, qd, torque(tau, q, qd), anchors)[:4]
        return constrained(Jd, Delassus(M, f, J, rows, order), rows, mask)[0]

    def finish(q1, qd1, t1):
        q1, qd1, phi1 = projected(q1, qd1)
        u1 = torque_law(t1, q1, qd1, p)
        M, f, J, Jd = terms(q1, qd1, u1, anchors)[:4]
        kkt = Delassus(M, f, J, columns, order)
        qdd1, force1 = constrained(Jd, kkt, rows, mask)
        rates, release_forces = [], []
        for i in range(k):
            if i < n_floor:
                kept = release_rows[i]
                qdd_i, force_i = constrained(Jd, kkt, kept, release_masks[:, i])
                r = normal_rows[i]
                rates.append(release_weights[r, i] * (J[r, :] @ qdd_i + Jd[r]))
                release_forces.append(force_i)
            else:  # an unused column: the generic step solves the whole set there
                rates.append(ca.SX(0.0))
                release_forces.append(force1)
        ends = (q1, qd1, qdd1, phi1, rates, force1, u1, release_forces)
        return _flat_end(*ends, closing, floor, used)

    return _step_and_start(f"_{suffix}", (q0, qd0, qdd0, h, t0), mode, rhs, finish)


def _write_specialized(folder):
    """The background half of :meth:`SevenLinkMechanics.specialize`: the C of a set's step and
    start generated into ``folder`` from the request the mechanics wrote there."""
    folder = Path(folder)
    request = json.loads((folder / "request.json").read_text())
    terms, law = (ca.Function.load(request[kind]) for kind in ("terms", "law"))
    view = _unpack(np.array(request["packed"], dtype=float))
    layout, order = tuple(request["layout"]), request["order"]
    functions = _specialized_step(terms, law, request["n_mode"], layout, order, view, request["suffix"])
    generate_source([dense(f) for f in functions], request["name"], folder)


def held_torque_law():
    """The default torque law: ``u = p``, torques given from outside and held over a step."""
    t, q, qd, p = ca.SX.sym("t"), ca.SX.sym("q", 9), ca.SX.sym("qd", 9), ca.SX.sym("p", 3)
    return ca.Function("held_torque", [t, q, qd, p], [p])


class SevenLinkMechanics:
    """Numeric mode-switching dynamics of the passive or actuated seven-link walker.

    ``inputs u = [hip torque on leg 2 relative to leg 1, ankle 1 torque, ankle 2 torque]``
    [N m], given by a torque law, a CasADi Function ``(t, q, qd, p) -> u`` that the
    integration step is compiled with (default :func:`held_torque_law`, ``u = p``).
    The state is ``(q, qd)`` with the active constraints and the contact constants
    ``anchors`` (rolling anchors and floor levels, :data:`N_ANCHORS`).

    One time step (RK4, the projection back onto the constraints, every gap after
    the step and the release test before it) is one compiled C call.  Active sets
    enter it as masks over the 13 candidate rows: a mask keeps only independent
    rows (the heel and toe of a flat foot share their horizontal row), which gives
    the same accelerations as the minimum-norm solution of all rows.
    """

    def __init__(self, parameters: RealisticWalkerParameters | None = None, torque_law: ca.Function | None = None):
        self.parameters = p = parameters or RealisticWalkerParameters()
        self.torque_law = torque_law or held_torque_law()
        #: the Coulomb coefficient, None for rigid no-slip contact (the compiled step then has
        #: no friction inputs at all, so that its numbers are the rigid model's to the bit)
        self.friction = check_friction(p.friction)
        mb = self.mb = multibody(p)
        u = ca.SX.sym("u", 3)
        anchors = ca.SX.sym("x0", N_ANCHORS)
        Q = (
            mb.joint_torque_force("upper_leg_2", u[0])
            - mb.joint_torque_force("upper_leg_1", u[0])
            + mb.joint_torque_force("foot_1", u[1])
            + mb.joint_torque_force("foot_2", u[2])
        )
        phi = candidate_rows(mb, p, anchors)
        J = ca.jacobian(phi, mb.q)
        Jd = ca.jtimes(ca.mtimes(J, mb.qd), mb.q, mb.qd)
        energy = mb.kinetic_energy + mb.potential_energy
        centres = ca.horzcat(*[c for s in ("1", "2") for c in foot_circle_centres(mb, p, s)])
        thetas = ca.vertcat(mb.angle("foot_1"), mb.angle("foot_1"), mb.angle("foot_2"), mb.angle("foot_2"))
        rolled = centres[0, :].T + p.foot_radius * thetas
        terms = ca.Function(
            "seven_link_terms", [mb.q, mb.qd, u, anchors], [mb.mass_matrix, Q - mb.bias, J, Jd, phi, energy, rolled]
        )
        # joint and contact-circle positions, for drawing
        drawn = [mb.point("body", -2 * p.body_com_height, 0.0), mb.point("body", 0.0)]
        for side in ("1", "2"):
            drawn += [
                mb.point(f"lower_leg_{side}", 0.0),
                mb.point(f"foot_{side}", 0.0),
                *foot_circle_centres(mb, p, side),
            ]
        self._points = ca.Function("seven_link_points", [mb.q], [ca.horzcat(*drawn)])
        self._terms_function = terms
        # the step's graph follows from the parameters (friction among them), the model's terms,
        # the torque law and this package's code
        graph_key = repr(p).encode() + terms.serialize().encode() + self.torque_law.serialize().encode()
        step, begin = saved_functions("seven_link_graph", graph_key, lambda: self._step_function(terms))
        compiled = compile_library(
            [step, begin, terms], "seven_link_step", sources=C_SOURCES + C_HEADERS + WALK_SOURCES
        )
        self._step, self._start = compiled[step.name()], compiled[begin.name()]
        self._terms = compiled[terms.name()]
        self._run = self._until = self._forget_views = None  # the compiled loop and run, with a compiler
        self._numpy_arithmetic = False  # whether the C core has numpy's BLAS and LAPACK
        self._c_friction = None
        lib = self._step.library
        if lib is not None:
            self._run = lib.seven_link_run
            self._run.restype = ctypes.c_int
            self._run.argtypes = [ctypes.c_void_p] * 5
            numpy_lapack = _numpy_lapack()
            if numpy_lapack is not None:
                lib.mc_use_numpy_lapack.argtypes = [ctypes.c_void_p] * 6
                lib.mc_use_numpy_lapack(*numpy_lapack)
            self._numpy_arithmetic = bool(lib.mc_has_numpy_lapack())
            # the C core's friction decisions, with numpy's SVD there too
            numpy_svd = _numpy_svd() if self._numpy_arithmetic else None
            if numpy_svd is not None:
                lib.mc_use_numpy_svd.argtypes = [ctypes.c_void_p]
                lib.mc_use_numpy_svd(numpy_svd)
                release, impact = lib.mc_friction_release, lib.mc_friction_impact
                release.restype = impact.restype = ctypes.c_int
                release.argtypes = [ctypes.c_void_p] * 6 + [ctypes.c_int, ctypes.c_double] + [ctypes.c_void_p] * 3
                impact.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_double]
                impact.argtypes += [ctypes.c_void_p]
                self._c_friction = (release, impact)
            self._strike = lib.mr_strike
            self._section = lib.mc_section_state
            self._section.restype = ctypes.c_int
            self._section.argtypes = [ctypes.c_void_p, ctypes.c_double] + [ctypes.c_void_p] * 3
            self._strike.restype = ctypes.c_int
            self._strike.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int, ctypes.c_void_p]
            self._forget_views = lib.mr_forget_views
            self._forget_views.restype = None
            self._forget_views.argtypes = []
            self.cached_views = lib.mr_cached_views  # this thread's C runs' views (for the tests)
            self.cached_views.restype = ctypes.c_int
            self.cached_views.argtypes = []
            self._until = lib.mr_simulate_until
            self._until.restype = ctypes.c_int
            self._until.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_double] * 2 + [ctypes.c_void_p]
            self._walk = lib.mr_walk_step
            self._walk.restype = ctypes.c_int
            self._walk.argtypes = [ctypes.c_void_p] * 4
            self._walk_steps = lib.mr_walk_steps
            self._walk_steps.restype = ctypes.c_int
            self._walk_steps.argtypes = [ctypes.c_void_p] * 5 + [ctypes.c_int, ctypes.c_void_p]
            lib.mr_walk_size.restype = ctypes.c_long
            if lib.mr_walk_size() != ctypes.sizeof(CWalk):
                raise RuntimeError("symbolic.seven_link.CWalk does not match walk_step.h's MR_Walk")
            self._add_variant = lib.mr_add_variant
            self._add_variant.restype = ctypes.c_int
            self._add_variant.argtypes = [ctypes.c_void_p] * 5
            self._request = lib.mr_request
            self._request.restype = ctypes.c_int
            self._request.argtypes = [ctypes.c_int, ctypes.c_void_p]
            self._n_requests = ctypes.c_int.in_dll(lib, "mr_n_requests")
            self._generic_only = ctypes.c_int.in_dll(lib, "mr_generic_only")
            self._specialize_after = ctypes.c_int.in_dll(lib, "mr_specialize_after")
            self._specialized_runs = ctypes.c_long.in_dll(lib, "mr_specialized_runs")
            self._specialized, self._pending = _SPECIALIZED.setdefault(lib._name, ({}, {}))
        self._requests_seen = 0  # of the library's requests for specialized steps
        self._next_poll = 0.0  # when to look at the background compiles again
        self._c_state = threading.local()  # a compiled run's structures, one set per thread
        self._n_end = self._step.function.size1_out(0)
        self.n = mb.n
        self.n_law_parameters = self.torque_law.size1_in(3)
        self._mask_cache = {}
        #: a list to receive ``(time, names of the contacts made, ImpactResult or None)`` for
        #: every impact (None: no admissible contact set), for studies of the contact laws
        self.impact_log = None

    def _step_function(self, terms: ca.Function) -> tuple:
        """The compiled step and start: ``(start, mode) -> end``, flat vectors.

        ``start = (q, qd, qdd, h, t)``, ``mode`` the packed :class:`ModeView` with the
        anchors, the law's parameters and the hold flag; ``end`` (see ``_Q`` and the
        slices after it) the next start (q1, qd1, qdd1), the gaps of every candidate
        row, the release tests' normal accelerations, the contact forces, the torques,
        each release set's forces, the closing gap and the release margin.

        ``qdd`` is the acceleration at the start (the previous call's ``qdd1``), so each
        step evaluates the dynamics four times: three RK4 stages and the end state.
        The start function is the step of zero length without its stages: the
        projection and the end evaluation at ``(q, qd)``, for a run's first state and
        the state just after an event."""
        n, m, k = 9, N_ROWS, MAX_FLOOR_CONTACTS
        q0, qd0, qdd0 = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
        h, t0, hold = ca.SX.sym("h"), ca.SX.sym("t"), ca.SX.sym("hold")
        mask, anchors = ca.SX.sym("mask", m), ca.SX.sym("anchors", N_ANCHORS)
        release_masks, release_rows = ca.SX.sym("release_masks", m, k), ca.SX.sym("release_rows", m, k)
        p = ca.SX.sym("p", self.torque_law.size1_in(3))
        # with friction: per normal row, -mu s of a sliding contact there (its tangential row
        # is the row before); per foot, 1 while it sticks; per row, the weight s of the slip
        # velocity of a sliding foot; mu
        friction = self.friction is not None
        slide, stick, slip = ca.SX.sym("slide", m), ca.SX.sym("stick", 2), ca.SX.sym("slip", m)
        mu = ca.SX.sym("mu")

        order, every_row = self.mb.elimination_order, list(range(m))

        # the floor contacts' normal rows, the only ones that can slide (their tangential row
        # is the row before)
        sliding_rows = [c.normal_row for c in (*HEEL.values(), *TOE.values())]
        sliding_rows.sort()

        def constrained(M, f, J, Jd, row_mask, kkt=None):
            # masked rows get a unit diagonal and zero right-hand side: their force is zero; the
            # Delassus algebra once, shared by the release sets: a 0/1 mask scales rows
            # exactly, so this gives the same numbers as masking J first
            kkt = kkt or Delassus(M, f, J, every_row, order)
            D = ca.diag(row_mask)
            G = kkt.matrix(every_row)
            schur = D @ G @ D + ca.diag(1 - row_mask)
            rhs = row_mask * (-Jd - kkt.free(every_row))
            if not friction:
                force = row_mask * spd_solve(schur, rhs)
                return kkt.acceleration(every_row, force), force
            # A sliding contact's force pushes along B_r = J_r + slide_r J_(r-1) (n - mu s t),
            # so the Schur matrix is the symmetric one plus one column per sliding row r:
            # mask * G[:, r-1] * slide_r * mask_r.  Woodbury's identity keeps the symmetric
            # LDLᵀ and adds a 4 x 4 solve (an exact identity when nothing slides, which leaves
            # the rigid step's numbers); the general 13 x 13 solve cost 5,200 instructions.
            U = ca.horzcat(*[row_mask * G[:, r - 1] * (slide[r] * row_mask[r]) for r in sliding_rows])
            solved = spd_solve(schur, ca.horzcat(rhs, U))
            y, Z = solved[:, 0], solved[:, 1:]
            capacitance = ca.DM.eye(len(sliding_rows)) + Z[sliding_rows, :]
            force = row_mask * (y - Z @ ca.solve(capacitance, y[sliding_rows]))
            # the forces along B as forces along J's rows: a sliding row's also on the row before
            along_J = force + ca.vertcat(slide[1:] * force[1:], 0)
            return kkt.acceleration(every_row, along_J), force

        u_start = self.torque_law(t0, q0, qd0, p)

        def torque(tau, q, qd):
            return hold * u_start + (1 - hold) * self.torque_law(t0 + tau, q, qd, p)

        def rhs(tau, q, qd):
            M, f, J, Jd = terms(q, qd, torque(tau, q, qd), anchors)[:4]
            return constrained(M, f, J, Jd, mask)[0]

        closing, floor, used = ca.SX.sym("closing", m), ca.SX.sym("floor", m), ca.SX.sym("used", k)
        mode = ca.vertcat(mask, ca.vec(release_masks), ca.vec(release_rows), anchors, p, hold, closing, floor, used)
        if friction:
            mode = ca.vertcat(mode, slide, stick, slip, mu)

        def finish(q1, qd1, t1):
            """Projection onto the active constraints, then everything the next step needs."""
            # two Gauss-Newton steps (the drift of one step is tiny, so this converges to
            # rounding) and the velocity's projection on their null space
            zero_u = ca.DM.zeros(3)
            for _ in range(2):
                _, _, J1, _, phi1 = terms(q1, qd1, zero_u, anchors)[:5]
                Jm = ca.diag(mask) @ J1
                q1 = q1 - Jm.T @ spd_solve(Jm @ Jm.T + ca.diag(1 - mask), mask * phi1)
            _, _, J1, _, phi1 = terms(q1, qd1, zero_u, anchors)[:5]
            Jm = ca.diag(mask) @ J1
            qd1 = qd1 - Jm.T @ spd_solve(Jm @ Jm.T + ca.diag(1 - mask), Jm @ qd1)
            # the end state: the next step's start (a held torque is re-sampled there too)
            u1 = self.torque_law(t1, q1, qd1, p)
            M, f, J, Jd = terms(q1, qd1, u1, anchors)[:4]
            # shared by the release tests
            inverted = Delassus(M, f, J, every_row, order)
            qdd1, force1 = constrained(M, f, J, Jd, mask, inverted)
            rates, release_forces = [], []
            for i in range(k):
                qdd_i, force_i = constrained(M, f, J, Jd, release_masks[:, i], inverted)
                rates.append(ca.dot(release_rows[:, i], J @ qdd_i + Jd))
                release_forces.append(force_i)
            extra = []
            if friction:
                # a sticking foot at its cone's edge (the sum over its heel and toe: a flat
                # foot's tangential force is shared), a sliding one whose slip turns back
                big = 1e10
                rates1 = J @ qd1
                for k_, (heel, toe) in enumerate(((3, 5), (7, 9))):
                    tangential = force1[heel] + force1[toe]
                    normal = force1[heel + 1] + force1[toe + 1]
                    extra.append(mu * ca.fabs(normal) - ca.fabs(tangential) + big * (1 - stick[k_]))
                    rows_ = slice(heel, toe + 2)
                    sliding_ = ca.sum1(ca.fabs(slip[rows_]))
                    extra.append(ca.dot(slip[rows_], rates1[rows_]) + SLIP_TOLERANCE + big * (1 - sliding_))
            ends = (q1, qd1, qdd1, phi1, rates, force1, u1, release_forces)
            return _flat_end(*ends, closing, floor, used, extra)

        return _step_and_start("", (q0, qd0, qdd0, h, t0), mode, rhs, finish)

    def _specialized_functions(self, view: ModeView, suffix: str) -> tuple:
        """:func:`_specialized_step` of this mechanics for the one active set ``view``."""
        n_mode = self._step.function.size1_in(1)
        order = self.mb.elimination_order
        return _specialized_step(self._terms_function, self.torque_law, n_mode, self.mode_layout(), order, view, suffix)

    @functools.cached_property
    def _variant_key(self) -> bytes:
        """What a specialized step depends on besides its set: the generic step's library (its
        name holds the hash of the model, the torque law and the C sources) and the code that
        specializes it."""
        code = Path(__file__).read_bytes() + Path(__file__).with_name("compiled.py").read_bytes()
        return Path(self._step.library._name).name.encode() + hashlib.sha256(code).digest()

    @functools.cached_property
    def _saved_model(self) -> tuple:
        """The model terms and the torque law saved beside the step library (once: saving the
        terms costs a fifth of a second), for the background builds of the specialized steps."""
        saved = []
        for function, kind in ((self._terms_function, "terms"), (self.torque_law, "law")):
            path = Path(f"{self._step.library._name}.{kind}.casadi")
            if not path.exists():
                partial = path.with_suffix(f".{os.getpid()}.tmp")
                function.save(str(partial))
                os.replace(partial, path)  # atomic: a build never reads half a file
            saved.append(str(path))
        return tuple(saved)

    @staticmethod
    def _variant_names(key: bytes) -> tuple:
        suffix = hashlib.sha256(key).hexdigest()[:12]
        return suffix, f"seven_link_step_{suffix}", f"seven_link_start_{suffix}"

    def _serve_requests(self):
        """Start compiling the sets the C runs asked for, and register those compiled."""
        n, packed = self._n_requests.value, np.empty(_N_PACKED)
        for i in range(self._requests_seen, n):
            if self._request(i, packed.ctypes.data) == 0:
                self.specialize(packed, wait=WAIT_FOR_STEPS)
        self._requests_seen = n
        for key, later in list(self._pending.items()):
            if WAIT_FOR_STEPS or later.done():
                self._register(key)
        self._next_poll = time.monotonic() + 0.05  # a look at the compiles costs a file test each

    def specialize(self, view, wait: bool = False) -> bool:
        """Compile the step specialized to the set of ``view`` (a :class:`ModeView`, or its
        packed array) in the background, or now with ``wait``, and have the C runs take it
        from then on: whether they take it now.  The C runs ask for the sets they enter
        :data:`SPECIALIZE_AFTER` times on their own; a compile that fails leaves the set on
        the generic step (the same numbers), logged once."""
        if self._until is None:
            return False
        packed = np.ascontiguousarray(getattr(view, "packed", view), dtype=float)
        key = packed.tobytes()
        if key in self._specialized:
            return self._specialized[key] is not None
        if key not in self._pending:
            suffix, *names = self._variant_names(key)
            unpacked = _unpack(packed)
            name = f"seven_link_set_{suffix}"

            def generator(folder):  # the background process builds the Functions from these
                n_mode, layout = self._step.function.size1_in(1), self.mode_layout()
                request = {"packed": packed.tolist(), "n_mode": n_mode, "layout": layout, "suffix": suffix}
                request["order"] = self.mb.elimination_order
                request["terms"], request["law"] = self._saved_model
                (folder / "request.json").write_text(json.dumps({**request, "name": name}))
                code = "import sys; from symbolic.seven_link import _write_specialized; _write_specialized(sys.argv[1])"
                return [sys.executable, "-c", code, str(folder)]

            try:
                self._pending[key] = compile_library_later(
                    lambda: list(self._specialized_functions(unpacked, suffix)),
                    name,
                    self._variant_key + key,
                    self._placeholders(names),
                    background=not wait,
                    generator=generator,
                )
            except (RuntimeError, OSError) as exc:  # CasADi's build, or the compiler not starting
                self._failed(key, exc)
                return False
        if wait or self._pending[key].done():
            self._register(key)
        return self._specialized.get(key) is not None

    def wait_for_specialized_steps(self) -> int:
        """Wait for every specialized step compiling, register them: how many the C runs take."""
        if self._until is None:
            return 0
        self._serve_requests()
        for key in list(self._pending):
            self._register(key)
        return sum(1 for v in self._specialized.values() if v is not None)

    def _register(self, key: bytes):
        later = self._pending.pop(key, None)
        if later is None:  # another thread registered it
            return
        try:
            compiled = later.result()
            step, start = (compiled[name] for name in self._variant_names(key)[1:])
            lib = step.library
            names = (step.name, f"{step.name}_work", start.name, f"{start.name}_work")
            addresses = [ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in names]
        except (RuntimeError, OSError, AttributeError) as exc:  # a failed compile, a library that does not load
            self._failed(key, exc)
            return
        packed = np.frombuffer(key, dtype=float).copy()
        if self._add_variant(packed.ctypes.data, *addresses):
            self._failed(key, RuntimeError("the table of specialized steps is full"))
            return
        self._specialized[key] = compiled  # keeps the library loaded

    def _failed(self, key: bytes, exc: Exception):
        """The set ``key`` keeps the generic step (the same numbers); the first failure is logged."""
        global _FAILURE_LOGGED
        self._specialized[key] = None
        if not _FAILURE_LOGGED:
            _FAILURE_LOGGED = True
            _log.warning("a specialized step failed to compile or load; its set keeps the generic step: %s", exc)

    def _placeholders(self, names) -> list:
        """Functions of the generic step's sizes named ``names``, for a library that loads from
        the cache without its Functions built."""
        f = self._step.function
        args = [ca.MX.sym(f.name_in(i), *f.size_in(i)) for i in range(f.n_in())]
        return [ca.Function(name, args, [ca.MX.zeros(*f.size_out(0))]) for name in names]

    def terms(self, q, qd, u, anchors):
        """``(M, f, J, Jdot qd, phi, energy, rolling anchors of the four circles now)``."""
        return self._terms(q, qd, u, anchors)

    def points(self, q) -> np.ndarray:
        """Positions [m], shape (2, 10): top of the upper body, hip, then per leg the knee,
        the ankle and the heel and toe circle centres."""
        return np.array(self._points(q))

    def energy(self, q, qd):
        return self.terms(q, qd, np.zeros(3), np.zeros(N_ANCHORS))[5]

    def acceleration(self, q, qd, u, active, anchors):
        M, f, J, Jd = self.terms(q, qd, u, anchors)[:4]
        return accelerations(M, f, J, Jd, active)[0]

    def project(self, q, qd, active, anchors, iterations=5):
        """Put (q, qd) back on the active constraints (Gauss-Newton, then the velocity null space)."""
        rows = [r for c in active for r in c.rows]
        if not rows:
            return q, qd
        for _ in range(iterations):
            _, _, J, _, phi = self.terms(q, qd, np.zeros(3), anchors)[:5]
            if np.max(np.abs(phi[rows])) < 1e-12:
                break
            q = q - np.linalg.lstsq(J[rows], phi[rows], rcond=None)[0]
        J = self.terms(q, qd, np.zeros(3), anchors)[2][rows]
        qd = qd - np.linalg.lstsq(J, J @ qd, rcond=None)[0]
        return q, qd

    def release(self, q, qd, u, active, anchors):
        M, f, J, Jd = self.terms(q, qd, u, anchors)[:4]
        return release(M, f, J, Jd, active)

    def impact(self, q, qd, active, new, anchors):
        if self.friction is not None and self._friction_in_c:
            return self._friction_impact_in_c(q, qd, active, new, anchors)
        M, _, J = self.terms(q, qd, np.zeros(3), anchors)[:3]
        if self.friction is not None:
            return friction_impact(M, J, qd, list(active), list(new), self.friction, IMPACT_ORDER, _foot)
        return impact(M, J, qd, list(active), list(new), IMPACT_ORDER)

    def friction_release(self, q, qd, u, active, anchors):
        """:func:`~symbolic.contacts.friction_release` at ``(q, qd)`` with the torques ``u``:
        the active set the floor holds, each foot sticking or sliding."""
        if self._friction_in_c:
            return self._friction_release_in_c(q, qd, u, active, anchors)
        M, f, J, Jd = self.terms(q, qd, u, anchors)[:4]
        return friction_release(M, f, J, Jd, qd, active, self.friction, _foot)

    @property
    def _friction_in_c(self) -> bool:
        """Whether the friction decisions go to ``mechanics_core.c`` (``mc_friction_release``,
        ``mc_friction_impact``): with numpy's BLAS, LAPACK and SVD there, and not
        :data:`PYTHON_EVENTS`.  They give the Python's decisions and numbers to the bit
        (``tests/symbolic/test_friction.py``), at about a tenth of its cost."""
        return self._c_friction is not None and not PYTHON_EVENTS

    @staticmethod
    def _c_states(contacts) -> tuple:
        """The C core's ids and slide signs of ``contacts``, as ctypes arrays."""
        ids = (ctypes.c_int * len(C_CONSTRAINTS))(*[_C_ID[sticking(c)] for c in contacts])
        slides = (ctypes.c_int * len(C_CONSTRAINTS))(*[c.sliding for c in contacts])
        return ids, slides

    @staticmethod
    def _from_c_states(ids, slides, n) -> list:
        out = []
        for i in range(n):
            c = C_CONSTRAINTS[ids[i]]
            out.append(sliding(c, slides[i]) if slides[i] else c)
        return out

    def _c_failure(self, code, what):
        if code == 4:
            raise RuntimeError(f"no admissible set of contacts for this {what}, with friction")
        if code == 2:
            raise np.linalg.LinAlgError(f"a singular contact set in the {what}, with friction")
        raise RuntimeError(f"the C core's friction {what} failed: {C_FAILURES.get(code, code)}")

    def _friction_release_in_c(self, q, qd, u, active, anchors):
        release = self._c_friction[0]
        q, qd, u, anchors = (np.ascontiguousarray(x, dtype=float) for x in (q, qd, u, anchors))
        ids, slides = self._c_states(active)
        kept, kept_slides = (ctypes.c_int * len(C_CONSTRAINTS))(), (ctypes.c_int * len(C_CONSTRAINTS))()
        n = ctypes.c_int()
        code = release(
            q.ctypes.data,
            qd.ctypes.data,
            u.ctypes.data,
            anchors.ctypes.data,
            ids,
            slides,
            len(active),
            self.friction,
            kept,
            kept_slides,
            ctypes.byref(n),
        )
        if code:
            self._c_failure(code, "release test")
        return self._from_c_states(kept, kept_slides, n.value)

    def _friction_impact_in_c(self, q, qd, active, new, anchors):
        impact_c = self._c_friction[1]
        q, qd, anchors = (np.ascontiguousarray(x, dtype=float) for x in (q, qd, anchors))
        ids, _ = self._c_states(active)  # the impact makes every existing contact stick first
        new_ids, _ = self._c_states(new)
        out = CFrictionImpact()
        code = impact_c(
            q.ctypes.data,
            qd.ctypes.data,
            anchors.ctypes.data,
            ids,
            len(active),
            new_ids,
            len(new),
            self.friction,
            ctypes.byref(out),
        )
        if code:
            self._c_failure(code, "impact")
        kept = self._from_c_states(out.active, out.slide, out.n_active)
        by_name = impulses_by_name(kept, np.array(out.impulse[:]), self.friction)
        released = tuple(C_CONSTRAINTS[out.released[k]].name for k in range(out.n_released))
        return ImpactResult(np.array(out.qd[:]), tuple(kept), by_name, released)

    def restick(self, q, qd, before, after, anchors):
        """Set the rolling anchors of the contacts that slid in ``before`` and stick in
        ``after`` where their circles are now (in place): a sliding contact has moved."""
        slid = {c.name for c in before if c.sliding}
        again = [c.name for c in after if c.floor and not c.sliding and c.name in slid]
        if again:
            rolled = self.terms(q, qd, np.zeros(3), anchors)[6]
            for name in again:
                anchors[CIRCLES.index(name)] = rolled[CIRCLES.index(name)]

    def make_contacts(self, q, qd, active, new, anchors, time=0.0):
        """Create the constraints ``new`` at ``(q, qd)``: ``(qd after, active after, event)``.

        A constraint met slower than :data:`CONTACT_SPEED` simply joins the active set
        (the release test then decides whether it holds); otherwise the impact
        iteration of :meth:`impact` runs.  ``anchors`` must hold the new contacts'
        rolling constants."""
        # the energy does not depend on the anchors: one evaluation serves both
        _, _, J, _, _, energy = self.terms(q, qd, np.zeros(3), anchors)[:6]
        if max(abs(J[c.rows[-1]] @ qd) for c in new) < CONTACT_SPEED:
            return qd, list(active) + list(new), (time, "contact", tuple(c.name for c in new), 0.0)
        try:
            result = self.impact(q, qd, active, new, anchors)
        except RuntimeError:
            if self.impact_log is not None:
                self.impact_log.append((time, tuple(c.name for c in new), None))
            raise
        if self.impact_log is not None:
            self.impact_log.append((time, tuple(c.name for c in new), result))
        if self.friction is not None:
            self.restick(q, qd, active, result.active, anchors)
        loss = energy - self.energy(q, result.qd)
        names = tuple(c.name for c in new) + tuple(f"-{n}" for n in result.released)
        return result.qd, list(result.active), (time, "impact", names, loss)

    # -- simulation --------------------------------------------------------------
    def masks(self, q, active, anchors) -> "ModeView":
        """The compiled step's view of an active set (a :class:`ModeView`).

        ``mask`` keeps the independent rows of the active constraints (rank decided at
        ``q``, rows taken in order); column i of the release masks is the same for the
        set without its i-th unilateral contact, whose normal row column i selects."""
        # keyed by the constraints' identities (a knee's stop and its latch share a name and a
        # row); each entry keeps its constraints, so that an identity is never reused
        key = tuple(map(id, active))
        hit = self._mask_cache.get(key)
        if hit is not None:  # the rank pattern of a contact set does not change within it
            return hit[1]
        if not np.all(np.isfinite(q)):  # a diverging run must not leave its state's view for later runs
            raise SimulationFailure(DIVERGED, 0.0)
        J = self.terms(q, np.zeros(self.n), np.zeros(3), anchors)[2]

        def independent(constraints):
            out, kept = np.zeros(N_ROWS), []
            for r in (r for c in constraints for r in c.rows):
                if np.linalg.matrix_rank(J[kept + [r]], tol=1e-8) > len(kept):
                    kept.append(r)
            out[kept] = 1.0
            return out

        unilateral = [c for c in active if c.unilateral]
        if len(unilateral) > MAX_FLOOR_CONTACTS:
            listed = ", ".join(c.name for c in unilateral)
            raise RuntimeError(
                f"{len(unilateral)} unilateral contacts at once ({listed}), more than the compiled "
                f"step's {MAX_FLOOR_CONTACTS}"
            )
        mask = independent(active)
        release_masks = np.tile(mask[:, None], (1, MAX_FLOOR_CONTACTS))
        release_rows = np.zeros((N_ROWS, MAX_FLOOR_CONTACTS))
        for i, c in enumerate(c for c in active if c.unilateral):
            release_masks[:, i] = independent([o for o in active if o is not c])
            release_rows[c.normal_row, i] = 1.0
        names = {c.name for c in active}
        closing = [
            c.normal_row
            for side in ("1", "2")
            for c in (HEEL[side], TOE[side], KNEE_STOP[side], KNEE_FLEXION[side])
            if c.name not in names
        ]
        floor = [c.normal_row for c in active if c.unilateral]
        closing, floor = np.array(closing, dtype=int), np.array(floor, dtype=int)
        exact = (bool(np.all(mask[floor] == 1.0)),) + tuple(
            bool(np.all(release_masks[[r for r in floor if r != floor[i]], i] == 1.0)) for i in range(len(floor))
        )
        packed = _pack(mask, release_masks, release_rows, closing, floor)
        if self.friction is not None:
            packed = np.concatenate([packed, self._friction_mode(active)])
        view = ModeView(mask, release_masks, release_rows, closing, floor, packed, exact)
        self._mask_cache[key] = (tuple(active), view)
        return view

    def _friction_mode(self, active) -> np.ndarray:
        """The compiled step's friction inputs for an active set: ``slide`` (-mu s at a sliding
        contact's normal row), ``stick`` (per foot), ``slip`` (s at the tangential row of one
        sliding contact per foot) and mu."""
        slide, stick, slip = np.zeros(N_ROWS), np.zeros(2), np.zeros(N_ROWS)
        for c in active:
            if not c.floor:
                continue
            if c.tangential_row != c.normal_row - 1:  # the compiled step's layout (HEEL, TOE)
                raise ValueError(f"{c.name}: a tangential row must precede its normal row")
            foot = _foot(c)
            if c.sliding:
                slide[c.normal_row] = -self.friction * c.sliding
                if not slip[4 * foot + 3 : 4 * foot + 7].any():
                    slip[c.tangential_row] = c.sliding
            else:
                stick[foot] = 1.0
        return np.concatenate([slide, stick, slip, [self.friction]])

    def simulate(self, q, qd, active, anchors, duration, dt=1e-3, law_parameters=None, event_tolerance=1e-9, hold=True):
        """Integrate with contact release, creation and impacts (section II-B).

        The torque law's parameters ``law_parameters`` (zero torques by default) are
        fixed for the run; its torques are held over each step of ``dt`` (a discrete
        controller) or, with ``hold=False``, evaluated at every Runge-Kutta stage (ideal
        continuous actuators).  Returns ``(q, qd, active, anchors, events)``; ``events``
        lists ``(time, kind, names, dissipated energy [J])`` with kinds ``"release"``,
        ``"impact"``, ``"contact"`` (an impact's names: the contacts made, then ``-name``
        for those it released).  A floor contact is created where its circle touches the floor, a
        knee latches where it reaches full extension and meets its flexion stop at
        :data:`KNEE_FLEXION_LIMIT`, with an impact.
        """
        return self.simulate_until(q, qd, active, anchors, duration, dt, law_parameters, event_tolerance, hold)[:5]

    def forget_views(self):
        """Forget every contact set's cached view (:meth:`masks`, and the C runs' of this thread):
        a failed run may have met a set first at a diverging walker's wild state, where the rank
        decided need not be the set's, and the runs after it would inherit that."""
        self._mask_cache.clear()
        if self._forget_views is not None:
            self._forget_views()

    @_forgetting_views_on_failure
    def simulate_until(
        self,
        q,
        qd,
        active,
        anchors,
        duration,
        dt=1e-3,
        law_parameters=None,
        event_tolerance=1e-9,
        hold=True,
        witness=None,
        stop=None,
        start_time=0.0,
        before_contact=None,
        record=None,
        consistent=False,
        trace=None,
    ):
        """:meth:`simulate` that may end early; returns ``(..., events, time)``.

        ``witness``: a :class:`Witness` of the compiled step's end, or a callable
        ``witness(q, qd) -> float``; the run ends where it first becomes <= 0, located
        to ``event_tolerance`` (a ``"witness"`` event).  ``stop(q, qd, active, event)``:
        checked after every contact event; the run ends there when it returns True.
        ``start_time``: the clock at the start (the torque law's ``t``, and event times).
        ``before_contact(q, qd, active, new) -> bool``: asked when contacts ``new`` are
        about to be made; when it returns True the run ends just before, with the
        pre-impact state (a ``"pending"`` event naming them; the anchors already hold
        their rolling constants).  ``record``: a list that receives ``(t, q, qd, active,
        anchors)`` after every time step, for drawing.  ``consistent=True`` skips the
        projection of the start state onto the constraints (a state this method returned).
        ``trace``: a list that receives the run's smooth pieces in order, for the step map's
        exact Jacobian (:mod:`symbolic.step_sensitivity`): ``("until", dt, end time,
        witness)``, ``("start", t, q, qd, mode, end)`` per start evaluation, ``("run", t,
        end, skip, code, t after, end after, mode)`` per call of the compiled loop and
        ``("contact", q, qd before, qd after, rolled anchors set, kind, mask after)`` per
        contact made; with it the events are Python's (the same numbers).

        With a compiler the whole run is one C call (``mechanics_run.c``: the time steps of
        ``step_loop.c`` and every event's handling) when ``witness`` is None or a
        :class:`Witness`, ``stop`` None or a :class:`FootOffFloor` and ``before_contact``
        None or a :class:`Landing`. With callables, with ``record`` or with
        :data:`PYTHON_EVENTS` the events are Python's between calls of the compiled loop;
        without a compiler, or with :data:`PYTHON_LOOP`, the loop is Python's too
        (:meth:`_run_python`). All give the same numbers.

        Every event is located in time to ``event_tolerance``: a gap closing, the
        witness, and a floor contact that starts to pull or whose point would lift
        off on its own (the release test is part of each compiled step's end state),
        so the result does not depend on where the time grid falls.

        Raises
        ------
        SimulationFailure
            When the run cannot go on (an impact with no admissible contact set, a singular
            contact set, a non-finite state), with the time it happened.
        """
        active, anchors = list(active), np.array(anchors, dtype=float)
        if anchors.shape != (N_ANCHORS,):
            raise ValueError(
                f"anchors must hold {N_ANCHORS} contact constants (four rolling anchors and two "
                f"floor levels), got shape {anchors.shape}"
            )
        p = np.zeros(self.n_law_parameters) if law_parameters is None else np.asarray(law_parameters, float)
        if p.shape != (self.n_law_parameters,):
            raise ValueError(f"law_parameters must have {self.n_law_parameters} entries, got shape {p.shape}")
        hold_flag = 1.0 if hold else 0.0
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        t, events = float(start_time), []
        whole = self._in_c and record is None and trace is None
        if whole and isinstance(witness, (Witness, type(None))) and isinstance(stop, (FootOffFloor, type(None))):
            if isinstance(before_contact, (Landing, type(None))):
                room = MAX_RUN_EVENTS
                while room <= LARGEST_RUN_EVENTS:
                    try:
                        return self._simulate_in_c(
                            q,
                            qd,
                            active,
                            anchors,
                            t,
                            duration,
                            dt,
                            p,
                            hold,
                            event_tolerance,
                            witness,
                            stop,
                            before_contact,
                            project=not consistent,
                            events=room,
                        )
                    except EventListFull:
                        # a run with more events than the C list holds (a falling walker's
                        # chattering contacts) runs again from its start on a longer list; past
                        # the longest, on Python's events, which have no limit and give the
                        # same numbers, so that a fall keeps its kind and time
                        room *= EVENT_LIST_GROWTH
        if not consistent:
            q, qd = self.project(q, qd, active, anchors)
        end_time = t + duration
        masks = self.masks(q, active, anchors)

        def mode_vector():
            v = masks.packed
            head = 2 * N_ROWS * MAX_FLOOR_CONTACTS + N_ROWS
            return np.concatenate([v[:head], anchors, p, [hold_flag], v[head:]])

        mode = mode_vector()
        Q, QD, GAPS = _Q, _QD, _GAPS  # of the compiled step's flat output
        buffer = np.empty(29)  # the start (q, qd, qdd, h, t), refilled for every call
        start_call = self._start.call_flat
        if isinstance(witness, Witness):
            witness_of = witness.value
        elif witness is not None:
            witness_of = lambda end: witness(end[Q], end[QD])  # noqa: E731
        else:
            witness_of = None
        compiled = self._run is not None and record is None and not PYTHON_LOOP
        compiled = compiled and (witness is None or isinstance(witness, Witness))
        if compiled:
            settings = np.array(
                [end_time, dt, event_tolerance, RELEASE_TOLERANCE, 0.0, self._n_end, self._floor_rows_at()]
            )
            clock = np.zeros(1)
            packed = witness.packed.ctypes.data if witness is not None else None

            def run(now, t, skip):
                now = now.copy()  # the loop writes its end into it
                clock[0], settings[4] = t, 1.0 if skip else 0.0
                code = self._run(now.ctypes.data, mode.ctypes.data, clock.ctypes.data, settings.ctypes.data, packed)
                if code == _RUN_DIVERGED:
                    raise SimulationFailure(DIVERGED, clock[0])
                if code > _RUN_DIVERGED:
                    raise RuntimeError("seven_link_step returned an error code")
                return code, now, float(clock[0])

        else:

            def run(now, t, skip):
                return self._run_python(
                    now, t, skip, mode, end_time, dt, event_tolerance, witness_of, record, active, anchors
                )

        def fresh(q_, qd_):
            buffer[:9], buffer[9:18], buffer[18:27] = q_, qd_, 0.0
            buffer[27], buffer[28] = 0.0, t
            out = start_call(buffer, mode)
            if _diverged(out):
                raise SimulationFailure(DIVERGED, t)
            if trace is not None:
                trace.append(("start", t, np.array(q_), np.array(qd_), mode, out))
            return out

        if trace is not None:
            trace.append(("until", dt, end_time, witness))
        idle = None  # the last impact that changed nothing: (time, names)
        try:
            now, skip = fresh(q, qd), False
            while True:
                if len(events) > MAX_PYTHON_EVENTS:
                    raise SimulationFailure(
                        f"more than {MAX_PYTHON_EVENTS} contact events in one run (contacts chattering without end)", t
                    )
                before = (t, now, skip)
                code, now, t = run(now, t, skip)
                if trace is not None:
                    trace.append(("run", *before, code, t, now, mode))
                skip = False
                if code == _RUN_END:
                    return now[Q].copy(), now[QD].copy(), active, anchors, events, t
                if code == _RUN_WITNESS:
                    events.append((t, "witness", (), 0.0))
                    return now[Q], now[QD], active, anchors, events, t
                if code == _RUN_RELEASE:
                    q, qd = now[Q], now[QD]
                    if self.friction is None:
                        kept = self._release_at(now, active, anchors, masks)
                        unchanged = len(kept) == len(active)
                    else:
                        kept = self.friction_release(q, qd, now[_U], active, anchors)
                        unchanged = kept == active
                    if unchanged:
                        # the quick test is stricter than the exact one here (redundant contacts
                        # share a load): test again at the next step
                        skip = True
                        continue
                    if self.friction is None:
                        events.append((t, "release", tuple(c.name for c in active if c not in kept), 0.0))
                    else:
                        events += _friction_events(t, active, kept)
                        self.restick(q, qd, active, kept, anchors)
                    active = kept
                    masks = self.masks(q, active, anchors)
                    mode = mode_vector()
                    if stop is not None and stop(q, qd, active, events[-1]):
                        return q, qd, active, anchors, events, t
                    now = fresh(q, qd)
                    continue
                # a located event at t, its end in now
                hits = self._violations(now[GAPS], active)
                if not hits:  # a release: handled at the start of the next step
                    continue
                q1, qd1 = now[Q], now[QD]
                new, set_anchors = [], []
                rolled = None
                for c in hits:
                    if c.name in CIRCLES:
                        if rolled is None:
                            rolled = self.terms(q1, qd1, np.zeros(3), anchors)[6]
                        new.append(c)
                        k = CIRCLES.index(c.name)
                        anchors[k] = rolled[k]
                        set_anchors.append(k)
                    elif c is KNEE_STOP[c.name[-1]]:  # full extension: the knee latches
                        new.append(KNEE_LATCH[c.name[-1]])
                    else:  # the flexion stop
                        new.append(c)
                if before_contact is not None and before_contact(q1, qd1, active, new):
                    events.append((t, "pending", tuple(c.name for c in new), 0.0))
                    return q1, qd1, active, anchors, events, t
                qd_before, before = qd1, list(active)
                qd1, active, event = self.make_contacts(q1, qd1, active, new, anchors, t)
                events.append(event)
                if active == before:
                    # an impact that made no contact and released none (a frictional one can
                    # release the contacts it met; its velocities are then the bilateral
                    # constraints' own, to rounding): met again at the same instant, it is
                    # located there again and again, up to MAX_PYTHON_EVENTS
                    if idle == (t, event[2]):
                        raise SimulationFailure(
                            f"contacts {', '.join(event[2])} met again at the same instant without effect", t
                        )
                    idle = (t, event[2])
                masks = self.masks(q1, active, anchors)
                if trace is not None:
                    trace.append(("contact", np.array(q1), np.array(qd_before), qd1, set_anchors, event[1], masks.mask))
                mode = mode_vector()
                # the compiled step of zero length projects onto the new contacts (the impact
                # left the velocities on them; the positions penetrate by the gap tolerance)
                now = fresh(q1, qd1)
                q1, qd1 = now[Q].copy(), now[QD].copy()
                if stop is not None and stop(q1, qd1, active, events[-1]):
                    return q1, qd1, active, anchors, events, t
                if record is not None:
                    record.append((t, now[Q].copy(), now[QD].copy(), tuple(active), anchors.copy()))
        except SimulationFailure:
            raise
        except (RuntimeError, np.linalg.LinAlgError) as exc:  # an impact with no admissible set, a singular one
            raise SimulationFailure(str(exc), t) from exc

    @property
    def _in_c(self) -> bool:
        """Whether runs and heel strikes go to ``mechanics_run.c``: with a compiler, with numpy's
        own BLAS and LAPACK for the C core (without them its solves agree to rounding only, and
        the events stay Python's), and neither :data:`PYTHON_LOOP` nor :data:`PYTHON_EVENTS`.
        Friction's stick and slide decisions are Python's only, so a frictional walker's events
        stay there too (its compiled loop still runs between them)."""
        return (
            self._until is not None
            and self._numpy_arithmetic
            and self.friction is None
            and not (PYTHON_LOOP or PYTHON_EVENTS)
        )

    def _c_run(self, active, anchors, events=MAX_RUN_EVENTS):
        """This thread's structures of a C run, holding ``active`` and ``anchors``, with room
        for at least ``events`` events."""
        state = self._c_state
        if not hasattr(state, "mechanics"):
            state.mechanics, state.until = CMechanics(), _CUntil()
            state.until.max_events = 0
        if state.until.max_events < events:
            state.events = (_CEvent * events)()
            state.until.events = ctypes.cast(state.events, ctypes.POINTER(_CEvent))
            state.until.max_events = events
        m = state.mechanics
        m.active[: len(active)] = [_C_ID[c] for c in active]
        m.n_active = len(active)
        m.anchors[:] = np.asarray(anchors, dtype=float).tolist()
        return state

    def section_state_in_c(self, v, leg_length: float):
        """``(q, qd, anchors)`` of :meth:`RealisticWalker.section_state
        <symbolic.realistic_walker.RealisticWalker.section_state>` at ``v`` in one C call with
        numpy's arithmetic (the same numbers bit for bit), or None where the C core has no numpy
        LAPACK. Raises ValueError when no configuration exists, LinAlgError for a singular solve."""
        if not self._in_c:
            return None
        v = np.ascontiguousarray(v, dtype=float)
        q, qd, anchors = np.empty(9), np.empty(9), np.empty(N_ANCHORS)
        code = self._section(v.ctypes.data, leg_length, q.ctypes.data, qd.ctypes.data, anchors.ctypes.data)
        if code == 7:
            raise ValueError(f"no configuration on the section for v = {v.tolist()}")
        if code == 2:
            raise np.linalg.LinAlgError("Singular matrix")
        if code:
            raise SimulationFailure(C_FAILURES.get(code, f"the compiled section state failed (code {code})"), 0.0)
        return q, qd, anchors

    @_forgetting_views_on_failure
    def strike(self, q, qd, active, new, anchors):
        """:meth:`make_contacts` of ``new`` at ``(q, qd)`` (at time 0), then :meth:`project` onto
        the contacts it leaves: ``(q, qd, active, event)``, in one C call where the C core has
        numpy's arithmetic (the same numbers bit for bit), else in Python."""
        if not self._in_c:
            qd, active, event = self.make_contacts(q, qd, active, new, anchors)
            q, qd = self.project(q, qd, active, anchors)
            return q, qd, active, event
        state = self._c_run(active, anchors)
        m = state.mechanics
        q, qd = np.array(q, dtype=float), np.array(qd, dtype=float)
        numbers = (ctypes.c_int * len(new))(*[_C_ID[c] for c in new])
        code = self._strike(
            ctypes.addressof(m),
            q.ctypes.data,
            qd.ctypes.data,
            ctypes.addressof(numbers),
            len(new),
            ctypes.addressof(state.events),
        )
        if code:
            raise SimulationFailure(C_FAILURES.get(code, f"the compiled heel strike failed (code {code})"), 0.0)
        return q, qd, self._active_of(state), _events_of(state.events, 1)[0]

    def _simulate_in_c(
        self,
        q,
        qd,
        active,
        anchors,
        t,
        duration,
        dt,
        law,
        hold,
        tolerance,
        witness,
        stop,
        before,
        project=False,
        events=MAX_RUN_EVENTS,
    ):
        """:meth:`simulate_until` as one call of ``mechanics_run.c``: the start's projection
        (``project``), the time steps, every event and the rules given as data, with the C
        core's decisions, which are Python's (and its numbers too where it has numpy's
        arithmetic), with room for ``events`` events."""
        state = self._c_run(active, anchors, events)
        m, u = state.mechanics, state.until
        u.project = int(bool(project))
        m.n_end, m.event_tolerance = self._n_end, tolerance
        law = np.ascontiguousarray(law, dtype=float)
        u.law, u.n_law, u.hold, u.dt = law.ctypes.data, len(law), int(bool(hold)), dt
        u.witness = None if witness is None else witness.packed.ctypes.data
        u.stop_off_floor = 0 if stop is None else stop.side
        u.landing = 0 if before is None else before.side
        if before is not None:
            u.upper_leg_length, u.lower_leg_length = before.upper_leg_length, before.lower_leg_length
        q, qd = np.array(q, dtype=float), np.array(qd, dtype=float)  # the run's end overwrites them
        self._use_step_settings()
        code = self._until(ctypes.addressof(m), q.ctypes.data, qd.ctypes.data, t, duration, ctypes.addressof(u))
        self._serve_due_requests()
        if code == C_EVENT_LIST_FULL:
            raise EventListFull(C_FAILURES[code], m.failure_time)
        if code:
            raise SimulationFailure(C_FAILURES.get(code, f"the compiled run failed (code {code})"), m.failure_time)
        events = _events_of(state.events, u.n_events)
        return q, qd, self._active_of(state), np.array(m.anchors[:]), events, u.time

    def walk_in_c(self, q, qd, active, anchors, walk: CWalk, pending, tolerance: float):
        """One whole step of the realistic walker (``walk_step.c``) from ``(q, qd)`` with the
        contacts ``active`` and ``anchors``, its heel strike making ``pending``, on ``walk``'s
        controller and settings: ``(q, qd, active, anchors, events)`` after it, relabelled (the
        outcome, its numbers and the next step's pending contacts in ``walk``), or None where
        the step cannot run in C (no compiler or numpy's arithmetic, :data:`PYTHON_LOOP`,
        :data:`PYTHON_EVENTS` or :data:`PYTHON_PHASES`, friction) or logged more events than its
        list holds (the caller then walks it in Python, which gives the same numbers and has no
        limit)."""
        state = self._walk_state(active, anchors, walk, pending, tolerance)
        if state is None:
            return None
        q, qd = np.array(q, dtype=float), np.array(qd, dtype=float)  # the step's end overwrites them
        code = self._walk(ctypes.addressof(state.mechanics), q.ctypes.data, qd.ctypes.data, ctypes.addressof(walk))
        self._serve_due_requests()
        if code == C_EVENT_LIST_FULL:
            return None
        events = EventLog(np.frombuffer(state.walk_events, _EVENT_DTYPE, count=walk.n_events).copy())
        return q, qd, self._active_of(state), np.array(state.mechanics.anchors[:]), events

    def walk_steps_in_c(self, q, qd, active, anchors, walk: CWalk, pending, tolerance: float, floors):
        """:meth:`walk_in_c` step after step over the floors ``floors`` [m, step-down positive]
        in one C call, each step from where the one before ended (the same numbers bit for bit),
        until one does not end in a step: ``(steps walked, q, qd, active, anchors)`` after the
        last step walked (the outcome of the one after it in ``walk``, and the next step's
        pending contacts), and whether that next step logged more events than its list holds
        (put back as it started: the caller walks it in Python and calls again for the rest).
        None where :meth:`walk_in_c` would be."""
        state = self._walk_state(active, anchors, walk, pending, tolerance)
        if state is None:
            return None
        floors = np.ascontiguousarray(floors, dtype=float)
        q, qd = np.array(q, dtype=float), np.array(qd, dtype=float)
        done = ctypes.c_int(0)
        code = self._walk_steps(
            ctypes.addressof(state.mechanics),
            q.ctypes.data,
            qd.ctypes.data,
            ctypes.addressof(walk),
            floors.ctypes.data,
            len(floors),
            ctypes.byref(done),
        )
        self._serve_due_requests()
        anchors = np.array(state.mechanics.anchors[:])
        return done.value, q, qd, self._active_of(state), anchors, code == C_EVENT_LIST_FULL

    def _walk_state(self, active, anchors, walk: CWalk, pending, tolerance: float):
        """This thread's C run holding ``active``, ``anchors`` and the walk's event list, with
        ``walk`` pointing at it and holding ``pending``; None where steps do not walk in C."""
        if not self._in_c or PYTHON_PHASES:
            return None
        state = self._c_run(active, anchors)
        if not hasattr(state, "walk_events"):
            state.walk_events = (_CEvent * MAX_RUN_EVENTS)()
        m = state.mechanics
        m.n_end, m.event_tolerance = self._n_end, tolerance
        walk.events = ctypes.cast(state.walk_events, ctypes.POINTER(_CEvent))
        walk.max_events = MAX_RUN_EVENTS
        walk.pending[: len(pending)] = [_C_ID[c] for c in pending]
        walk.n_pending = len(pending)
        self._use_step_settings()
        return state

    def _use_step_settings(self):
        """Hand :data:`GENERIC_STEP` and :data:`SPECIALIZE_AFTER` to the C runs, as they are now."""
        if self._generic_only.value != GENERIC_STEP or self._specialize_after.value != SPECIALIZE_AFTER:
            self._generic_only.value, self._specialize_after.value = GENERIC_STEP, SPECIALIZE_AFTER

    def _serve_due_requests(self):
        """Serve the specialized steps the C runs asked for, after every C run."""
        if self._n_requests.value != self._requests_seen or (self._pending and time.monotonic() >= self._next_poll):
            self._serve_requests()

    @staticmethod
    def _active_of(state) -> list:
        """The contacts a C run of ``state`` left active."""
        m = state.mechanics
        return [C_CONSTRAINTS[i] for i in m.active[: m.n_active]]

    def _floor_rows_at(self) -> int:
        """Where a run's ``mode`` holds its floor-contact rows, followed by its release tests in
        use (the loop locates an event on the one part of it that turns negative, see
        :func:`_negative_parts`), or 0 with friction, whose cone margins are not parts."""
        if self.friction is not None:
            return 0
        return self.mode_layout()[2] + 1 + N_ROWS  # after the hold flag and the closing rows

    def _run_python(self, now, t, skip, mode, end_time, dt, event_tolerance, witness_of, record, active, anchors):
        """The time-stepping loop of :meth:`simulate_until` in Python, as ``step_loop.c`` runs it:
        from the end ``now`` at time ``t`` to the next thing the caller decides,
        ``(code, end, time)``.  ``skip``: the first step goes without the quick release test
        (the exact one has just kept every contact)."""
        Q, QD = _Q, _QD
        buffer = np.empty(29)
        step_call = self._step.call_flat

        def advance(end, h):
            buffer[:27] = end[:27]
            buffer[27], buffer[28] = h, t
            out = step_call(buffer, mode)
            if _diverged(out):
                raise SimulationFailure(DIVERGED, t)
            return out

        at = self._floor_rows_at()
        floor = mode[at : at + N_ROWS + MAX_FLOOR_CONTACTS] if at else None

        def event_value(out, with_release):
            if not with_release:
                return out[-2]
            # located a tolerance past the quick test's threshold, so that the exact test
            # (the same threshold on slightly different rounding) agrees there
            return min(out[-2], out[-1] + RELEASE_TOLERANCE)

        while t < end_time - 1e-12:
            with_release = now[-1] >= 0
            if not with_release and not skip:
                return _RUN_RELEASE, now, t
            skip = False
            h = min(dt, end_time - t)
            out = advance(now, h)
            value = event_value(out, with_release)
            if value < 0:
                start = now
                negative = _negative_parts(out, floor, with_release) if event_value(now, with_release) > 0 else []
                located, end, last = h, out, None
                for k in negative:  # each located in turn, on the span before the ones located so far
                    if not _part_value(end, k) > 0:
                        last = k
                        g = lambda s, k=k: _part_value(advance(start, s), k)  # noqa: E731
                        located = _locate(g, located, event_tolerance, _part_value(now, k), _part_value(end, k))
                        end = advance(now, located)
                if last is None or not all(_part_value(end, k) > 0 for k in _parts(floor) if k != last):
                    # the smallest, the event value (a part turned negative and back within the step)
                    g = lambda s: event_value(advance(start, s), with_release)  # noqa: E731
                    if negative:
                        value = event_value(advance(now, h), with_release)
                    located = _locate(g, h, event_tolerance, event_value(now, with_release), value)
                    end = advance(now, located)
                return _RUN_EVENT, end, t + located
            if witness_of is not None and witness_of(out) <= 0:
                start = now
                h = _locate(
                    lambda s: witness_of(advance(start, s)), h, event_tolerance, witness_of(now), witness_of(out)
                )
                return _RUN_WITNESS, advance(now, h), t + h
            now, t = out, t + h
            if record is not None:
                record.append((t, now[Q].copy(), now[QD].copy(), tuple(active), anchors.copy()))
        return _RUN_END, now, t

    @property
    def step_functions(self) -> tuple:
        """The compiled start and step as CasADi Functions ``(start, mode) -> end`` (flat
        vectors, see :meth:`_step_function`), for a caller that composes them into a compiled
        call of its own; :meth:`fill_mode` writes their ``mode``, :func:`quiet_end` reads
        their ends."""
        return self._start.function, self._step.function

    def mode_layout(self) -> tuple:
        """Where the ``mode`` vector of :attr:`step_functions` holds the anchors, the torque
        law's parameters and the hold flag: ``(anchors start, parameters start, hold flag)``."""
        head = 2 * N_ROWS * MAX_FLOOR_CONTACTS + N_ROWS
        return head, head + N_ANCHORS, head + N_ANCHORS + self.n_law_parameters

    def fill_mode(self, mode, view: ModeView, anchors, law_parameters, hold: bool):
        """Write the ``mode`` vector of :attr:`step_functions` in place: the active set's
        view (:meth:`masks`), the anchors, the law's parameters and the hold flag, as
        :meth:`simulate_until` lays them out."""
        head, law, hold_at = self.mode_layout()
        mode[:head] = view.packed[:head]
        mode[hold_at + 1 :] = view.packed[head:]
        mode[head:law] = anchors
        mode[law:hold_at] = law_parameters
        mode[hold_at] = 1.0 if hold else 0.0

    def _release_at(self, out, active, anchors, view):
        """:func:`~symbolic.contacts.release` at a compiled step's end state ``out``.

        The whole active set and the sets without one floor contact are served from
        the step's own forces and rates (no solve) where ``view.exact`` allows; any
        other set the decision asks for is solved from the model terms."""
        floor = [c for c in active if c.unilateral]
        names = frozenset(c.name for c in active)
        solved = []

        def kkt(kept):
            if not solved:
                M, f, J, Jd = self.terms(out[_Q], out[_QD], out[_U], anchors)[:4]
                solved.append(kkt_solver(M, f, J, Jd))
            return solved[0](kept)

        def exact_or_kkt(kept):
            missing = names - {c.name for c in kept}
            if not missing and view.exact[0]:
                forces = out[_FORCES]
                return (lambda c: forces[c.normal_row]), (lambda c: kkt(kept)[1](c))
            if len(missing) == 1 and len(kept) == len(active) - 1:
                i = next(j for j, c in enumerate(floor) if c.name in missing)
                if view.exact[1 + i]:
                    column = out[_RELEASE_FORCES][N_ROWS * i : N_ROWS * (i + 1)]
                    rate = out[_RATES][i]
                    return (lambda c: column[c.normal_row]), (lambda c: rate if c is floor[i] else kkt(kept)[1](c))
            return kkt(kept)

        return choose_release(active, exact_or_kkt)

    @staticmethod
    def _violations(gaps, active):
        """Inactive candidates whose gap is negative (a floor contact below the floor,
        an unlatched knee past full extension or past its flexion stop)."""
        names = {c.name for c in active}
        return [
            c
            for side in ("1", "2")
            for c in (HEEL[side], TOE[side], KNEE_STOP[side], KNEE_FLEXION[side])
            if c.name not in names and gaps[c.normal_row] < -GAP_TOLERANCE
        ]


def _foot(c) -> int:
    """The foot of a floor contact (0 or 1): its heel and toe form one friction group."""
    return int(c.name[-1]) - 1


def _friction_events(t, before, after) -> list:
    """The events of a friction release decision: ``"release"`` with the contacts that left,
    ``"slide"`` and ``"stick"`` with those that changed state (each only if any)."""
    was, now = {c.name: c.sliding for c in before}, {c.name for c in after}
    released = tuple(c.name for c in before if c.name not in now)
    slide = tuple(c.name for c in after if c.sliding and was.get(c.name) != c.sliding)
    stick = tuple(c.name for c in after if c.floor and not c.sliding and was.get(c.name, 0) != 0)
    changes = (("release", released), ("slide", slide), ("stick", stick))
    return [(t, kind, names, 0.0) for kind, names in changes if names]


def quiet_end(start, end):
    """Whether a time step shows no event, as a CasADi expression (1 or 0) of the compiled
    start at its beginning and the compiled step over it (the flat ends of
    :attr:`SevenLinkMechanics.step_functions`, SX or MX): no floor contact to release at the
    start, no gap closing and no release due at the end, every number finite.  Then
    :meth:`SevenLinkMechanics.simulate_until` over that one step would take the step's end as
    it is.  A NaN fails every comparison, so it, or an infinity, anywhere in the two ends
    gives 0."""
    total = ca.sum1(start) + ca.sum1(end)
    finite = (total < ca.inf) * (total > -ca.inf)
    return finite * (start[-1] >= 0) * (ca.fmin(end[-2], end[-1] + RELEASE_TOLERANCE) >= 0)


@functools.lru_cache(maxsize=None)
def shared_mechanics(parameters: RealisticWalkerParameters, law_factory) -> SevenLinkMechanics:
    """One compiled mechanics per parameter set and torque law (``law_factory()`` gives the
    CasADi Function), shared by every walker of a sweep or a co-simulation."""
    return SevenLinkMechanics(parameters, law_factory())


def _parts(floor) -> list:
    """The parts of an event in use (``step_loop.c``'s numbering): 0 the closing gap, 1 to 4 the
    release tests' rates (``floor[N_ROWS:]``, those in use), then the floor contacts' forces
    (``floor[:N_ROWS]``, the floor rows)."""
    rates = [1 + i for i in range(MAX_FLOOR_CONTACTS) if floor[N_ROWS + i] != 0.0]
    return [0, *rates, *(1 + MAX_FLOOR_CONTACTS + j for j in range(N_ROWS) if floor[j] != 0.0)]


def _part_value(end, k: int) -> float:
    """Part ``k`` of the event value at a compiled end, as the event value counts it (the event
    value is the smallest): the closing gap, a release test's rate margin, a floor force's."""
    if k == 0:
        return end[-2]
    if k <= MAX_FLOOR_CONTACTS:
        return (RELEASE_TOLERANCE - end[_RATES.start + k - 1]) + RELEASE_TOLERANCE
    return (end[_FORCES.start + k - 1 - MAX_FLOOR_CONTACTS] + RELEASE_TOLERANCE) + RELEASE_TOLERANCE


#: an event with more parts negative at a step's end is located on the event value
MAX_NEGATIVE = 3


def _negative_parts(end, floor, with_release: bool) -> list:
    """The parts of the event in use that are negative at ``end``, in order, or none (more than
    :data:`MAX_NEGATIVE`, no release test, or friction). ``step_loop.c`` locates an event on
    each in turn: the event value, their smallest, has a kink where another part comes within
    the tolerance of it, which leaves an interpolating search a bisection (35 trials, twice a step at
    the nominal gait, where a part alone takes about 6)."""
    if not with_release or floor is None:
        return []
    negative = [k for k in _parts(floor) if _part_value(end, k) < 0]
    return negative if len(negative) <= MAX_NEGATIVE else []


def _locate(g, h, tolerance, g_start, g_end):
    """The first ``s`` in ``(0, h]`` where ``g(s) <= 0``, given ``g(0) = g_start > 0 >= g(h) = g_end``,
    to ``tolerance``: the right end of the final bracket, where ``g <= 0``
    (:func:`~symbolic.roots.event_root`, as ``step_loop.c`` locates it)."""
    return event_root(g, h, g_start, g_end, tolerance)
