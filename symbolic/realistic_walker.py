"""The controlled seven-link walker: hip trajectory tracking, ankle push-off, one walking step.

The walker is a step map for the analysis chain (:class:`RealisticWalker`); its nominal
gait (step length 0.54 l, Froude number 0.16) is solved at every retraction speed by
:func:`design_gait`, and :func:`designed_walker` builds it from a :class:`RealisticSetup`.

Each step starts at heel strike of the leading leg, which is relabelled leg 1
(stance); leg 2 trails.  Section II-B's control, as implemented:

* push-off: from heel strike the trailing ankle applies a constant plantar-flexing
  torque until it has turned through a fixed range; the hip is free meanwhile;
* then the swing phase starts (as on Meta, section II-C): the trailing knee's latch
  is released, its ankle is held at a fixed angle by a PD controller, and the hip
  follows the desired interleg angle ``phi = theta_upper_2 - theta_upper_1`` with a
  high-gain PD controller;
* the swing knee latches at full extension (knee impact); it cannot flex beyond
  its flexion stop (:data:`~symbolic.seven_link.KNEE_FLEXION_LIMIT`); the step ends
  when the swing foot touches the floor.

The desired interleg angle has the paper's three knot points: the actual angle and
rate ``(phi_0, phidot_0)`` at the swing start ``s``, one extra knot, and the join
with the final line ``phi* + phidot_r (t - T*)`` (slope ``phidot_r`` from the
retraction speed, eq. (1)), C2 at the extra knot and C1 at the join.  Times count
from heel strike.  The knots follow the swing start, so that the trajectory is well
posed however long the push-off lasts:

* join: ``t_j = max(0.8 T*, s + 0.2 T*)``: at 0.8 T* as in the paper while the
  swing starts before 0.6 T*, and never less than 0.2 T* after the swing start
  (``RealisticControl.knot_fraction`` and ``minimum_swing``);
* extra knot: at ``t_1 = max(0.5 T*, s + 0.3 (t_j - s))``: at 0.5 T* while the swing
  starts before 0.37 T*, and never closer to the swing start than 30 % of the
  swing's time; its angle is ``phi_0 + 0.65 (phi* - phi_0)``, 65 % of the way from
  the start angle to phi* (``RealisticControl.extra_knot`` and ``extra_knot_share``).

On the nominal gait (``s = 0.254 T*``, ``phi_0 = -1.0 phi*``) the extra knot is the
one at 0.5 T* with the angle 0.3 phi*; its time does not follow small changes of the
swing start there (a knot that did would raise the second Floquet multiplier from
0.03 to 0.11).  A late swing start compresses the trajectory into the time that is
left, never less than 0.2 T*: for a swing leg that starts behind (``phi_0 <= 0``) at
up to 1 rad/s its angle stays within 10 % of ``|phi_j - phi_0|`` of the interval
between the start angle and the join's angle ``phi_j``, and its rate below
``3.2 |phi_j - phi_0| / (t_j - s) + |phidot_0| + |phidot_r|``.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from .contacts import accelerations, check_friction, sliding
from .push_off import PushOffPolicy
from .seven_link import (
    C_CONSTRAINTS,
    C_FAILURES,
    END_GAPS,
    END_Q,
    HEEL,
    HIP,
    KNEE_FLEXION,
    KNEE_LATCH,
    KNEE_STOP,
    N_ANCHORS,
    TOE,
    Affine,
    CWalk,
    FootOffFloor,
    Landing,
    RealisticWalkerParameters,
    Witness,
    shared_mechanics,
)
from .step_sensitivity import SensitivityUnavailable, walker_jacobian
from .swing_leg import interleg_rate, spline_interleg_angle
from .walker import Fall, FallKind, Step, Walker


@dataclass(frozen=True)
class RealisticControl:
    """Controller and gait parameters of the realistic walker (SI units).

    The defaults come from a grid search for a sustained gait; :func:`design_gait` then
    solves ``push_off_torque`` and ``interleg_angle`` for the nominal gait.  The swing's
    trajectory (module docstring) starts at the swing start ``s`` from the actual angle
    ``phi_0``, passes the extra knot at ``max(extra_knot[0] T*, s + extra_knot_share
    (t_j - s))`` with the angle ``phi_0 + extra_knot[1] (phi* - phi_0)``, and joins the
    final line at ``t_j = max(knot_fraction T*, s + minimum_swing T*)``: well posed for
    every swing start.

    Attributes
    ----------
    retraction_speed : float        normalized, eq. (1) [-]
    step_time : float               nominal T* [s]
    interleg_angle : float          nominal phi* at heel strike [rad]
    knot_fraction : float           start of the final line, the join [fraction of T* after
                                    heel strike] (0.8, the paper's)
    minimum_swing : float           the join lies at least this long after the swing start
                                    [fraction of T*] (0.2)
    extra_knot : tuple              (time [fraction of T* after heel strike], angle [fraction
                                    of the way from the start angle to phi*]) (0.5, 0.65): on
                                    the nominal gait the knot at 0.5 T* with 0.3 phi*
    extra_knot_share : float        the extra knot lies at least this fraction of the swing's
                                    time (from its start to the join) after the start [-] (0.3)
    hip_gains : tuple               (Kp [N m/rad], Kd [N m s/rad])
    ankle_gains : tuple             swing ankle (Kp, Kd)
    swing_ankle_angle : float       foot angle relative to the lower leg in swing [rad]
    push_off_torque : float         [N m] (the nominal one, with a push-off policy)
    push_off_range : float          ankle rotation during push-off [rad]
    push_off_gain : float           the push-off policy's gain [-] (:mod:`symbolic.push_off`;
                                    0: constant torque, as in the paper)
    push_off_maximum : float|None   the policy's largest push-off energy [J]; None for no limit
    nominal_kinetic_energy : float  K* just after the nominal heel strike [J] (set by
                                    :func:`designed_walker`)
    hip_spring : float or None      passive retraction by design: in swing the hip is a
                                    torsional spring of this stiffness [N m/rad] to the rest
                                    angle ``hip_spring_rest`` [rad] with ``hip_spring_damping``
                                    [N m s/rad], instead of tracking the trajectory (None)
    """

    retraction_speed: float = -0.5
    step_time: float = 0.85
    interleg_angle: float = 0.56
    knot_fraction: float = 0.8
    minimum_swing: float = 0.2
    extra_knot: tuple = (0.5, 0.65)
    extra_knot_share: float = 0.3
    hip_gains: tuple = (300.0, 15.0)
    ankle_gains: tuple = (0.5, 0.015)
    swing_ankle_angle: float = 0.3
    push_off_torque: float = 3.0
    push_off_range: float = 0.4
    push_off_gain: float = 0.0
    push_off_maximum: float | None = None
    nominal_kinetic_energy: float = 0.0
    hip_spring: float | None = None
    hip_spring_rest: float = 0.0
    hip_spring_damping: float = 0.0

    def __post_init__(self):
        if not 0.0 < self.knot_fraction < 1.0:
            raise ValueError(f"knot_fraction must lie in (0, 1), got {self.knot_fraction!r}")
        if not 0.0 < self.minimum_swing <= 1.0:
            raise ValueError(f"minimum_swing must lie in (0, 1] (a fraction of T*), got {self.minimum_swing!r}")
        if not (len(self.extra_knot) == 2 and all(0.0 < f < 1.0 for f in self.extra_knot)):
            raise ValueError(
                f"extra_knot must be two fractions in (0, 1) (of T* and of the way to phi*), got {self.extra_knot!r}"
            )
        if not 0.0 < self.extra_knot_share < 1.0:
            raise ValueError(f"extra_knot_share must lie in (0, 1), got {self.extra_knot_share!r}")
        if not self.extra_knot[0] < self.knot_fraction:
            raise ValueError(
                f"the extra knot's time {self.extra_knot[0]!r} T* must come before the join at "
                f"knot_fraction = {self.knot_fraction!r} T*"
            )
        if not (math.isfinite(self.step_time) and self.step_time > 0):
            raise ValueError(f"step_time must be positive [s], got {self.step_time!r}")
        for name in ("hip_gains", "ankle_gains"):
            gains = getattr(self, name)
            if not (
                len(gains) == 2 and all(isinstance(g, (int, float)) and math.isfinite(g) and g >= 0 for g in gains)
            ):
                raise ValueError(f"{name} must be two finite gains >= 0 (N m/rad, N m s/rad), got {gains!r}")

    @property
    def push_off(self) -> PushOffPolicy:
        return PushOffPolicy(self.push_off_gain, self.push_off_maximum)

    def push_off_torque_for(self, kinetic_energy: float) -> float:
        """The ankle torque [N m] of the policy after a heel strike that left ``kinetic_energy``
        [J]: the constant torque over the fixed range does the policy's work."""
        if not self.push_off_gain:
            return self.push_off_torque
        work = self.push_off.energy(
            self.push_off_torque * self.push_off_range, self.nominal_kinetic_energy, kinetic_energy
        )
        return work / self.push_off_range


#: layout of the realistic torque law's parameter vector (times [s] on the swing's clock, from its start;
#: ``swing_start`` itself after heel strike)
LAW_PARAMETERS = (
    "push_off_torque",
    "hip_kp",
    "hip_kd",
    "ankle_kp",
    "ankle_kd",
    "ankle_angle",
    "start_angle",
    "start_rate",
    "step_time",
    "interleg_angle",
    "rate",
    "knot_time",
    "extra_knot_time",
    "extra_knot_angle",
    "swing_start",
)


def torque_law() -> ca.Function:
    """The realistic walker's controllers as one CasADi Function ``(t, q, qd, p) -> u``.

    Push-off: ``u = (0, 0, -push_off_torque)`` with all gains zero.  Swing: the hip's
    PD controller tracks the desired interleg angle (a spline from the swing start,
    whose times are counted from it) and the swing ankle's PD controller holds its
    angle.  ``t`` is the time since heel strike; ``p`` is laid out as
    :data:`LAW_PARAMETERS`."""
    t, q, qd = ca.SX.sym("t"), ca.SX.sym("q", 9), ca.SX.sym("qd", 9)
    p = ca.SX.sym("p", len(LAW_PARAMETERS))
    torque, hip_kp, hip_kd, ankle_kp, ankle_kd, ankle_ref, a0, r0, T, phi, rate, tk, t1, p1, s = ca.vertsplit(p)
    tau = ca.SX.sym("tau")
    spline = spline_interleg_angle(tau, a0, r0, [t1], [p1], T, phi, rate, tk)
    trajectory = ca.Function("trajectory", [tau, p], [spline, ca.jacobian(spline, tau)])
    desired, desired_rate = trajectory(t - s, p)
    hip = hip_kp * (desired - (q[6] - q[3])) + hip_kd * (desired_rate - (qd[6] - qd[3]))
    ankle = ankle_kp * (ankle_ref - (q[8] - q[7])) - ankle_kd * (qd[8] - qd[7]) - torque
    return ca.Function("realistic_torque_law", [t, q, qd, p], [ca.vertcat(hip, 0, ankle)])


def swing_knots(control: RealisticControl, start_angle: float, start_time: float) -> tuple:
    """The swing trajectory's knots on its own clock (zero at the swing start ``start_time``
    after heel strike): ``(join time [s], extra knot time [s], extra knot angle [rad])``.

    The join is at ``max(knot_fraction T*, start_time + minimum_swing T*)`` after heel
    strike; the extra knot at ``max(extra_knot[0] T*, start_time + extra_knot_share (join -
    start_time))`` after heel strike, with the angle the fraction ``extra_knot[1]`` of the
    way from ``start_angle`` to phi*."""
    c = control
    if not (math.isfinite(start_time) and start_time >= 0):
        raise ValueError(f"the swing start must be a time >= 0 after heel strike [s], got {start_time!r}")
    if not math.isfinite(start_angle):
        raise ValueError(f"the swing's start angle must be finite [rad], got {start_angle!r}")
    join = max(c.knot_fraction * c.step_time, start_time + c.minimum_swing * c.step_time) - start_time
    knot_time, way = c.extra_knot
    knot = max(knot_time * c.step_time - start_time, c.extra_knot_share * join)
    return join, knot, start_angle + way * (c.interleg_angle - start_angle)


def swing_parameters(control: RealisticControl, start_angle, start_rate, start_time: float) -> np.ndarray:
    """Torque-law parameters of the swing phase that starts ``start_time`` after heel strike.

    The spline starts there from the actual interleg angle and rate, through the knots of
    :func:`swing_knots`, given to the spline on its own clock."""
    c, s = control, start_time
    if c.hip_spring is not None:
        # a spline through the rest angle alone is the rest angle: the PD is a spring and damper
        rest = c.hip_spring_rest
        join, knot_time, _ = swing_knots(c, rest, s)
        return np.array(
            [
                0.0,
                c.hip_spring,
                c.hip_spring_damping,
                *c.ankle_gains,
                c.swing_ankle_angle,
                rest,
                0.0,
                c.step_time - s,
                rest,
                0.0,
                join,
                knot_time,
                rest,
                s,
            ]
        )
    rate = interleg_rate(c.retraction_speed, c.step_time, c.interleg_angle)
    join, knot_time, knot_angle = swing_knots(c, float(start_angle), s)
    return np.array(
        [
            0.0,
            *c.hip_gains,
            *c.ankle_gains,
            c.swing_ankle_angle,
            start_angle,
            start_rate,
            c.step_time - s,
            c.interleg_angle,
            rate,
            join,
            knot_time,
            knot_angle,
            s,
        ]
    )


def push_off_parameters(control: RealisticControl) -> np.ndarray:
    """Torque-law parameters of the push-off: a constant ankle torque, the hip free."""
    p = np.zeros(len(LAW_PARAMETERS))
    p[0] = control.push_off_torque
    p[8], p[11], p[12] = 1.0, 1.0, 0.5  # any well-defined spline (its gains are zero)
    return p


def desired_interleg(control: RealisticControl, t, start_angle, start_rate, start_time: float = 0.0):
    """Desired interleg angle and rate at time ``t`` after heel strike [rad, rad/s]."""
    p = swing_parameters(control, start_angle, start_rate, start_time)
    zero = np.zeros(9)
    # at zero joint angles and rates the hip torque with unit gains is the desired angle or rate
    p[1:5] = (1.0, 0.0, 0.0, 0.0)
    angle = float(_law()(t, zero, zero, p)[0])
    p[1:3] = (0.0, 1.0)
    rate = float(_law()(t, zero, zero, p)[0])
    return angle, rate


@functools.lru_cache(maxsize=None)
def _law() -> ca.Function:
    return torque_law()


_log = logging.getLogger(__name__)

#: the ways :meth:`RealisticWalker.step` forms its Jacobian (:attr:`RealisticWalker.jacobian_method`)
JACOBIAN_METHODS = ("differences", "exact")

SWAP = np.array([0, 1, 2, 6, 7, 8, 3, 4, 5])
RENAME = {
    "heel_1": "heel_2",
    "heel_2": "heel_1",
    "toe_1": "toe_2",
    "toe_2": "toe_1",
    "knee_1": "knee_2",
    "knee_2": "knee_1",
    "flexion_1": "flexion_2",
    "flexion_2": "flexion_1",
    "hip": "hip",
}


def swap_legs(constraints) -> list:
    """The same constraints with legs 1 and 2 swapped."""
    lookup = {c.name: c for c in (HIP, *HEEL.values(), *TOE.values(), *KNEE_FLEXION.values())}
    out = []
    for c in constraints:
        name = RENAME[c.name]
        if name.startswith("knee"):
            side = name[-1]
            out.append(KNEE_LATCH[side] if c.normal_row is None else KNEE_STOP[side])
        else:  # a sliding contact slides on, on the other leg
            out.append(sliding(lookup[name], c.sliding) if c.sliding else lookup[name])
    return out


def relabel(q, qd, active, anchors):
    """Swap the legs so that the landing leg becomes leg 1 (stance)."""
    return q[SWAP], qd[SWAP], swap_legs(active), np.asarray(anchors)[[2, 3, 0, 1, 5, 4]]


#: the section's contacts, just before heel strike (relabelled): latched knees, the bisecting
#: hip and the trailing foot flat on its floor; the leading heel is about to land
SECTION_CONTACTS = ("hip", "knee_1", "knee_2", "heel_2", "toe_2")
SECTION_LANDING = ("heel_1",)

#: the hip's height above the stance floor [m] below which a step has fallen: 0.12 m under the
#: straight leg's 0.62 m.  Walking steps keep their hip above 0.58 m, and below 0.5 m the walker
#: only collapses: 7,500 random-floor steps at four speeds from -1.0 to 0.2, walked again under
#: the old 0.3 m, fell at the same steps with the same kinds, bar backward falls onto the swing
#: heel that 0.3 m counted as a step and a fall early in the next.  The collapse to 0.3 m, its
#: contacts chattering, took nine tenths of the falls' time (docs/walkers/realistic.md, "Falls").
FALL_HIP_HEIGHT = 0.5
#: the longest push-off, and the longest swing [s]: a step that takes longer has fallen
MAX_PHASE_TIME = 2.0

#: how a step ends (``walk_step.h``'s ``MR_WALK_*``): a step, the falls, a failed simulation
WALK_STEP, WALK_PUSH_OFF_LONG, WALK_HIP_LOW, WALK_NO_STRIKE, WALK_TRIP, WALK_NEVER_LEFT, WALK_FAILED = range(7)


def fall_reason(
    outcome: int,
    max_time: float,
    landing_floor: float = 0.0,
    foot_floor: float = 0.0,
    fall_height: float = FALL_HIP_HEIGHT,
) -> str:
    """Why a step fell, by its outcome (:data:`WALK_PUSH_OFF_LONG` ... :data:`WALK_NEVER_LEFT`),
    the longest phase [s], for a trip the floors under the swing foot at its landing and where
    it was [m], and the hip's height that ends a step as a fall [m]."""
    if outcome == WALK_PUSH_OFF_LONG:
        return f"push-off did not end within {max_time} s"
    if outcome == WALK_HIP_LOW:
        return f"the hip dropped below {fall_height} m"
    if outcome == WALK_NO_STRIKE:
        return f"no heel strike within {max_time} s"
    if outcome == WALK_TRIP:
        return f"the swing foot tripped on a {1000 * (landing_floor - foot_floor):.1f} mm step-up it never cleared"
    if outcome == WALK_NEVER_LEFT:
        return "the swing foot never left the floor before its heel strike (it did not reach the step-down)"
    raise ValueError(f"outcome {outcome!r} is not a fall (one of 1 to 5)")


@dataclass(frozen=True)
class WalkingStep:
    """One simulated step, from just before one heel strike to just before the next.

    The end state is relabelled (the landing leg is leg 1) with the contacts it is
    about to make in ``pending``.  ``heel_strike_loss`` is the energy that the impact
    at the start of this step dissipates [J]; ``step_length`` the distance between the
    heel contact points at the closing heel strike [m]; ``interleg_angle`` the angle
    between the upper legs there [rad]."""

    q: np.ndarray
    qd: np.ndarray
    active: tuple
    anchors: np.ndarray
    pending: tuple
    step_time: float
    step_length: float
    interleg_angle: float
    heel_strike_loss: float
    #: ``(time, kind, names, dissipated energy [J])`` per event: a tuple, or from the compiled
    #: step a :class:`~symbolic.seven_link.EventLog` (decoded when read, equal to that tuple)
    events: Sequence


class RealisticWalker(Walker):
    """The seven-link walker with its controllers, seen by the analysis chain as a step map.

    The Poincare section lies just before heel strike (legs relabelled, so the landing
    leg is leg 1): the trailing foot is flat on its floor, both knees are latched and
    the leading heel touches its floor.  The step-to-step state is
    ``v = (theta, phi, thetadot, phidot, foot_rate, floor_offset)``:

    * ``theta``: the landing (new stance) leg's angle (absolute, 0 = vertical,
      positive with the foot ahead of the hip; it decreases during the step) [rad];
    * ``phi``: interleg angle, trailing minus landing leg (negative here) [rad];
    * ``thetadot``, ``phidot``: their rates [rad/s];
    * ``foot_rate``: the landing foot's angular velocity [rad/s];
    * ``floor_offset``: the trailing foot's floor above the landing foot's [m], which
      is the last step's floor height: it carries a step-down into the next push-off.

    The rest of the state follows from the section's contacts.  The section sits
    before the impact because the contacts after it change with the retraction speed
    (the trailing foot stays on its heel, or the impact lifts it off the floor), while
    the contacts before it do not; each step begins with its own heel strike.  The
    nonzero Floquet multipliers do not depend on where the section lies.

    The step map's Jacobian is by default a central finite difference (the mode switches
    and exactly located events keep the map smooth on the section).  Its steps
    (:attr:`difference_steps`) sit between the map's rounding (about 1e-10) and its
    curvature; with ``verify_jacobian = True`` every Jacobian is computed again with
    steps four times larger and the step's ``jacobian_error`` says by how much the two
    differ.  With ``jacobian_method = "exact"`` it is the derivative of the numerical
    map itself, carried through every time step, located event and impact
    (:mod:`symbolic.step_sensitivity`); ``verify_jacobian`` then gives its largest
    distance from the differences.
    """

    name = "realistic"
    state_names = ("theta", "phi", "thetadot", "phidot", "foot_rate", "floor_offset")
    state_units = ("rad", "rad", "rad/s", "rad/s", "rad/s", "m")
    disturbance_names = ("floor_height", "hip_impulse")
    #: the section lies just before heel strike: a step's own impact is its first event
    section_before_impact = True
    length_unit = 1.0
    #: Newton's residual target; the step map is accurate to about 1e-11 (events located to 1e-12 s)
    fixed_point_tolerance = 1e-9
    fixed_point_polish = False
    #: central-difference steps of the Jacobian, per state coordinate and for the floor height
    difference_steps = (1e-6, 1e-6, 1e-5, 1e-5, 1e-5, 1e-6, 1e-6)
    #: states that only carry the last disturbance (their rows of A are zero; Floquet
    #: analysis leaves them out, the step-to-step system keeps them)
    disturbance_states = ("floor_offset",)
    verify_jacobian = False
    #: how :meth:`step` forms its Jacobian: ``"differences"`` (central differences with
    #: :attr:`difference_steps`, 13 more step maps) or ``"exact"`` (the forward sensitivities
    #: of the numerical step map, :mod:`symbolic.step_sensitivity`; slower, no step size)
    jacobian_method = "differences"

    def __init__(
        self,
        parameters: RealisticWalkerParameters | None = None,
        control: RealisticControl | None = None,
        dt: float = 4e-3,
        hold: bool = False,
        event_tolerance: float = 1e-12,
        **changes,
    ):
        self.parameters = parameters or RealisticWalkerParameters()
        control = control or RealisticControl()
        self.control = replace(control, **changes) if changes else control
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        # the event search halves its bracket down to this: zero would never end, and the
        # mechanics FMU asks the same of its own
        if not (math.isfinite(event_tolerance) and event_tolerance > 0):
            raise ValueError(f"event_tolerance must be a positive finite time [s], got {event_tolerance!r}")
        self.mechanics = shared_mechanics(self.parameters, _law)
        self.dt = dt
        #: torques continuous (False: the paper's ideal actuators) or held over each step of
        #: dt (True: a discrete controller, as Meta's 1 kHz one)
        self.hold = hold
        self.event_tolerance = event_tolerance
        self._nominal_state = None
        self._c_walks = threading.local()  # each thread's controller for walk_step.c

    def __getstate__(self):  # compiled code is rebuilt (from the cache) in the receiving process
        return {
            k: getattr(self, k)
            for k in ("parameters", "control", "dt", "hold", "event_tolerance", "_nominal_state", "setup")
            if hasattr(self, k)
        } | {"jacobian_method": self.jacobian_method}  # a sweep's workers form the same Jacobian

    def __setstate__(self, state):
        self.__init__(state["parameters"], state["control"], state["dt"], state["hold"], state["event_tolerance"])
        self._nominal_state = state["_nominal_state"]
        if "setup" in state:
            self.setup = state["setup"]
        if "jacobian_method" in state:
            self.jacobian_method = state["jacobian_method"]

    # -- one step of the full model ------------------------------------------------
    def walk_step(
        self,
        q,
        qd,
        active,
        anchors,
        pending=(),
        floor_height: float = 0.0,
        max_time: float = MAX_PHASE_TIME,
        record=None,
        trace=None,
        fall_height: float = FALL_HIP_HEIGHT,
    ):
        """Simulate one step; return a :class:`WalkingStep` or a :class:`~symbolic.walker.Fall`.

        The step starts with the heel strike that makes the ``pending`` contacts (none
        from a state already after it, such as :meth:`initial_state`).  Then two
        phases, each integrated from its exact start: push-off, ended where the
        trailing ankle has turned through its range, as on Meta; and the swing, ended
        just before the swing foot's heel strike.  The swing foot lands on a floor
        ``floor_height`` lower (step-down positive); it moves to that floor once it has
        left the old one and is above the new one.  The returned state is relabelled
        and shifted so that the new stance floor is at height 0.  ``record``: a list
        that receives ``(t, q, qd, active, anchors)`` after every time step; ``trace``: a list
        that receives the step's smooth pieces for its exact Jacobian (the runs' of
        :meth:`~symbolic.seven_link.SevenLinkMechanics.simulate_until`, and the heel strike,
        the phases, the swing start and the swing foot's change of floor between them).

        A fall (the hip below ``fall_height`` [m], :data:`FALL_HIP_HEIGHT` unless given; no
        heel strike in ``max_time``) is forward or backward by the hip's motion when it
        happens, at that time; a simulation that cannot go on (no admissible contact set, a
        singular one, a non-finite state) is a ``FallKind.NUMERICAL`` result with its reason
        and time.
        """
        if not 0 < fall_height < self.parameters.leg_length:
            raise ValueError(
                f"fall_height must lie between 0 and the leg length {self.parameters.leg_length} m, got {fall_height!r}"
            )
        if trace is None and record is None:
            walked = self._walk_step_in_c(q, qd, active, anchors, pending, floor_height, max_time, fall_height)
            if walked is not None:
                return walked
        return self._walk_step_phases(
            q, qd, active, anchors, pending, floor_height, max_time, record, trace, fall_height
        )

    def _walk_step_phases(self, q, qd, active, anchors, pending, floor_height, max_time, record, trace, fall_height):
        """:meth:`walk_step` phase by phase from Python, each run in C where it can be: with a
        record or a trace, a push-off policy, or a step that logs more events than the whole
        step's list in C holds."""
        m, c = self.mechanics, self.control
        active, anchors = list(active), np.array(anchors, dtype=float)
        options = dict(dt=self.dt, hold=self.hold, event_tolerance=self.event_tolerance, record=record, trace=trace)

        def traced(*entry):
            if trace is not None:
                trace.append(entry)

        def fall_of(reason, t, qd_):
            # a genuine fall, its direction that of the hip's motion when it happens; a falling
            # walker meets contact sets at states no gait reaches, so the views it decided
            # there are forgotten (SevenLinkMechanics.forget_views): the next step's numbers do
            # not depend on the falls before it
            m.forget_views()
            return Fall(FallKind.FORWARD if qd_[0] > 0 else FallKind.BACKWARD, reason, t)

        def failure(exc, t):
            m.forget_views()
            return Fall(FallKind.NUMERICAL, getattr(exc, "reason", str(exc)), getattr(exc, "time", t))

        events, loss = [], 0.0
        if pending:
            try:
                q0, qd0 = q, qd
                q, qd, active, event = m.strike(q, qd, active, list(pending), anchors)
                traced("strike", np.array(q0, dtype=float), np.array(qd0, dtype=float), q, qd, tuple(active), event)
            except (RuntimeError, np.linalg.LinAlgError) as exc:  # the heel strike has no admissible contact set
                return failure(exc, 0.0)
            events.append(event)
            loss = event[3]
        ankle_end = q[8] - q[7] - c.push_off_range
        push = push_off_parameters(c)
        # the constant push-off (no policy) needs no kinetic energy
        push[0] = c.push_off_torque_for(self.kinetic_energy(q, qd)) if c.push_off_gain else c.push_off_torque
        traced("phase", "push_off")
        try:
            q, qd, active, anchors, ev, t = m.simulate_until(
                q,
                qd,
                active,
                anchors,
                max_time,
                law_parameters=push,
                # the trailing ankle's angle (q[8] - q[7]) past the end of its range
                witness=Witness.affine(((END_Q + 8, 1.0), (END_Q + 7, -1.0)), (-ankle_end,)),
                **options,
            )
        except (RuntimeError, np.linalg.LinAlgError) as exc:
            return failure(exc, 0.0)
        events += ev
        if t >= max_time - 1e-12:
            return fall_of(fall_reason(WALK_PUSH_OFF_LONG, max_time), t, qd)
        swing_start = t
        events.append((t, "swing", (), 0.0))
        active = [KNEE_STOP["2"] if k.name == "knee_2" else k for k in active]
        law = swing_parameters(c, q[6] - q[3], qd[6] - qd[3], swing_start)
        traced("swing", swing_start, q[6] - q[3], qd[6] - qd[3])
        landing_floor = -float(floor_height)

        def on_floor(active_):
            return bool({"heel_2", "toe_2"} & {k.name for k in active_})

        # heel strike ends the step only with the swing ankle ahead of the stance ankle; the
        # swing ends early once its foot has left the floor: both rules as data, which the
        # compiled run applies itself
        p = self.parameters
        landing = Landing(2, p.upper_leg_length, p.lower_leg_length)
        left_floor = FootOffFloor(2)

        def hip_low(q_, qd_):
            return q_[1] - fall_height

        def above_landing(q_, qd_):
            # positive while part of the swing foot is still below the landing floor
            gaps = m.terms(q_, qd_, np.zeros(3), anchors)[4][[8, 10]]
            return landing_floor - (min(gaps) + anchors[5])

        # the same two as witnesses of the compiled step's end, which the compiled loop
        # evaluates itself; above the landing floor is the larger of the heel's and the
        # toe's height above it (the swing foot's floor, anchors[5], is fixed within a phase)
        hip_witness = Witness.affine(((END_Q + 1, 1.0),), (-fall_height,))
        landing_witness = hip_witness.smallest(
            Witness.largest(*(Affine(((END_GAPS + row, -1.0),), (-anchors[5], landing_floor)) for row in (8, 10)))
        )

        # the swing foot moves to its landing floor once it has left the old one and is
        # above the new one (it never meets the edge of a floor step)
        phases = []  # (witness, stop)
        if on_floor(active):
            phases.append((hip_witness, left_floor))
        if landing_floor != anchors[5]:
            phases.append((landing_witness, None))
        elif trace is not None:
            # the floors agree: the change of floor moves nothing but its derivative, whose
            # floor becomes the landing floor once the foot has left the old one
            phases.append((None, None))
        phases.append((hip_witness, None))
        ev = []
        try:
            for witness, stop in phases:
                if witness is None or (witness is not hip_witness and above_landing(q, qd) <= 0):
                    anchors[5] = landing_floor  # already above the landing floor
                    traced("floor")
                    continue
                traced("phase", "landing" if witness is landing_witness else "hip")
                q, qd, active, anchors, ev, t = m.simulate_until(
                    q,
                    qd,
                    active,
                    anchors,
                    swing_start + max_time - t,
                    law_parameters=law,
                    start_time=t,
                    witness=witness,
                    stop=stop,
                    before_contact=landing,
                    **options,
                )
                events += ev
                if not ev or ev[-1][1] == "pending" or hip_low(q, qd) <= 0:
                    break
                if witness is not hip_witness:
                    anchors[5] = landing_floor
                    traced("floor")
        except (RuntimeError, np.linalg.LinAlgError) as exc:
            return failure(exc, t)
        if hip_low(q, qd) <= 0:
            return fall_of(fall_reason(WALK_HIP_LOW, max_time, fall_height=fall_height), t, qd)
        if not (ev and ev[-1][1] == "pending"):
            return fall_of(fall_reason(WALK_NO_STRIKE, max_time), t, qd)
        if anchors[5] != landing_floor:
            # the floor steps at the swing foot's landing: a foot that lands before it has
            # cleared a raised floor has met the step's riser (a trip), and one that never left
            # the old floor has not stepped; landing on the old level instead would walk on a
            # floor the trial does not have
            outcome = WALK_TRIP if landing_floor > anchors[5] else WALK_NEVER_LEFT
            return fall_of(fall_reason(outcome, max_time, landing_floor, anchors[5]), t, qd)
        pending = [k for k in (HEEL["2"], TOE["2"]) if k.name in ev[-1][2]]
        rolled = m.terms(q, qd, np.zeros(3), anchors)[6]
        r = self.parameters.foot_radius
        # heel contact points lie below the heel circles' centres (x = rolled anchor - r theta_foot)
        length = float((rolled[2] - r * q[8]) - (rolled[0] - r * q[5]))
        interleg = float(q[6] - q[3])
        q, qd, active, anchors = relabel(q, qd, active, anchors)
        pending = swap_legs(pending)
        q = q.copy()
        q[1] -= anchors[4]  # the new stance floor becomes height 0
        anchors[4:] -= anchors[4]
        return WalkingStep(q, qd, tuple(active), anchors, tuple(pending), t, length, interleg, loss, tuple(events))

    def _walk_step_in_c(self, q, qd, active, anchors, pending, floor_height, max_time, fall_height=FALL_HIP_HEIGHT):
        """:meth:`walk_step` as one call of ``walk_step.c`` (the same numbers bit for bit), or
        None where it runs in Python: a push-off policy (its kinetic energy is numpy's), or
        what :meth:`~symbolic.seven_link.SevenLinkMechanics.walk_in_c` leaves to Python."""
        if self.control.push_off_gain:
            return None
        walk = self._c_walk()
        walk.floor_height, walk.max_time, walk.fall_height = float(floor_height), float(max_time), float(fall_height)
        walked = self.mechanics.walk_in_c(q, qd, active, anchors, walk, pending, self.event_tolerance)
        if walked is None:
            return None
        q, qd, active, anchors, events = walked
        if walk.outcome == WALK_STEP:
            pending = tuple(C_CONSTRAINTS[i] for i in walk.pending[: walk.n_pending])
            return WalkingStep(
                q,
                qd,
                tuple(active),
                anchors,
                pending,
                walk.time,
                walk.step_length,
                walk.interleg_angle_at_strike,
                walk.loss,
                events,
            )
        return self._c_fall(walk, max_time, fall_height)

    def _c_fall(self, walk: CWalk, max_time: float, fall_height: float) -> Fall:
        """The Fall of a C step that did not end in a step, by ``walk``'s outcome."""
        self.mechanics.forget_views()  # as the Python step's falls and failures do
        if walk.outcome == WALK_FAILED:
            reason = C_FAILURES.get(walk.failure, f"the compiled step failed (code {walk.failure})")
            return Fall(FallKind.NUMERICAL, reason, walk.time)
        reason = fall_reason(walk.outcome, max_time, walk.landing_floor, walk.foot_floor, fall_height)
        return Fall(FallKind.FORWARD if walk.fall_rate > 0 else FallKind.BACKWARD, reason, walk.time)

    def _walk_steps_in_c(self, q, qd, active, anchors, pending, floors):
        """:meth:`walk_step` over ``floors`` in one call of ``walk_step.c`` (the same numbers bit
        for bit), as :meth:`walk` walks them: ``(steps walked, (q, qd, active, anchors, pending)
        after them, the Fall of the next one or None, whether that one logged more events than
        the list holds)``; None where steps do not walk in C."""
        if self.control.push_off_gain:
            return None
        walk = self._c_walk()
        walk.max_time, walk.fall_height = MAX_PHASE_TIME, FALL_HIP_HEIGHT
        walked = self.mechanics.walk_steps_in_c(q, qd, active, anchors, walk, pending, self.event_tolerance, floors)
        if walked is None:
            return None
        done, q, qd, active, anchors, full = walked
        if done == len(floors) or full:
            pending = tuple(C_CONSTRAINTS[i] for i in walk.pending[: walk.n_pending])
            return done, (q, qd, active, anchors, pending), None, full
        return done, (q, qd, active, anchors, ()), self._c_fall(walk, MAX_PHASE_TIME, FALL_HIP_HEIGHT), False

    def _c_walk(self) -> CWalk:
        """This thread's :class:`~symbolic.seven_link.CWalk` of the walker's controller and
        settings, made again when they change."""
        key = (self.control, self.dt, self.hold)
        local = self._c_walks
        if getattr(local, "key", None) != key:
            c, p, walk = self.control, self.parameters, CWalk()
            push = push_off_parameters(c)
            push[0] = c.push_off_torque
            walk.push_law[:] = push.tolist()
            walk.swing_law[:] = swing_parameters(c, 0.0, 0.0, 0.0).tolist()  # the start's entries come in C
            walk.spring = c.hip_spring is not None
            walk.step_time, walk.knot_fraction, walk.minimum_swing = c.step_time, c.knot_fraction, c.minimum_swing
            walk.extra_knot_time, walk.extra_knot_way = c.extra_knot
            walk.extra_knot_share, walk.interleg_angle = c.extra_knot_share, c.interleg_angle
            walk.push_off_range, walk.foot_radius = c.push_off_range, p.foot_radius
            u = walk.until
            u.dt, u.hold = self.dt, int(bool(self.hold))
            u.upper_leg_length, u.lower_leg_length = p.upper_leg_length, p.lower_leg_length
            local.walk, local.key = walk, key
        return local.walk

    # -- the Poincare section ----------------------------------------------------------
    def _checked_state(self, v) -> np.ndarray:
        """``v`` as an array; ValueError for a wrong shape or a non-finite entry (bad input,
        not a fall)."""
        v = np.asarray(v, dtype=float)
        if v.shape != (len(self.state_names),):
            raise ValueError(
                f"a realistic-walker state has {len(self.state_names)} entries {self.state_names}, got shape {v.shape}"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError(f"a realistic-walker state must be finite, got {v.tolist()}")
        return v

    def section_state(self, v):
        """The full state ``(q, qd, active, anchors, pending)`` on the section at ``v``.

        Raises ValueError when no consistent configuration exists (legs too far apart
        for both feet to reach their floors)."""
        theta, phi, thetadot, phidot, foot_rate, offset = v = self._checked_state(v)
        m = self.mechanics
        active = [HIP, KNEE_LATCH["1"], KNEE_LATCH["2"], HEEL["2"], TOE["2"]]
        in_c = m.section_state_in_c(v, self.parameters.leg_length)
        if in_c is not None:  # the same iteration in C, bit for bit
            return in_c[0], in_c[1], active, in_c[2], (HEEL["1"],)
        q = np.zeros(9)
        q[3] = q[4] = theta
        q[6] = q[7] = theta + phi
        q[2] = theta + 0.5 * phi
        q[1] = self.parameters.leg_length + offset
        anchors = np.zeros(N_ANCHORS)
        anchors[5] = offset
        free = [1, 5]  # hip height (trailing foot flat on its floor) and leading foot angle (heel touching)
        for _ in range(30):
            _, _, J, _, rows = m.terms(q, np.zeros(9), np.zeros(3), anchors)[:5]
            gaps = rows[[4, 8]]
            if np.max(np.abs(gaps)) < 1e-14:
                break
            q[free] -= np.linalg.solve(J[np.ix_([4, 8], free)], gaps)
        else:
            raise ValueError(f"no configuration on the section for v = {v.tolist()}")
        anchors[:4] = m.terms(q, np.zeros(9), np.zeros(3), anchors)[6]
        J = m.terms(q, np.zeros(9), np.zeros(3), anchors)[2][[0, 1, 2, 7, 8, 10]]  # toe's x row is redundant
        known, unknown = [3, 5, 6], [0, 1, 2, 4, 7, 8]
        qd = np.zeros(9)
        qd[3], qd[5], qd[6] = thetadot, foot_rate, thetadot + phidot
        qd[unknown] = np.linalg.solve(J[:, unknown], -J[:, known] @ qd[known])
        return q, qd, active, anchors, (HEEL["1"],)

    def hip_impulse_direction(self, v) -> np.ndarray:
        """d v / d (the hip's horizontal velocity change [m/s]) on the section.

        A forward impulse at the hip of the walker's mass times the velocity change (an
        impulse per unit of body mass, as for the simple walker), taken by the section's
        contacts as a plastic impulse (``M dqd = e_x m dv + J^T lambda``, ``J dqd = 0``).
        The section sits just before heel strike, so the jump comes there."""
        q, qd, active, anchors, _ = self.section_state(v)
        p = self.parameters
        mass = p.body_mass + 2 * (p.upper_leg_mass + p.lower_leg_mass + p.foot_mass)
        M, _, J = self.mechanics.terms(q, qd, np.zeros(3), anchors)[:3]
        push = np.zeros(len(qd))
        push[0] = mass
        jump, _ = accelerations(M, push, J, np.zeros(J.shape[0]), active)
        return self.coordinates(q, qd + jump, anchors) - self.coordinates(q, qd, anchors)

    def coordinates(self, q, qd, anchors) -> np.ndarray:
        """The section coordinates ``v`` of a relabelled state just before heel strike."""
        return np.array([q[3], q[6] - q[3], qd[3], qd[6] - qd[3], qd[5], anchors[5] - anchors[4]])

    def on_section(self, step: WalkingStep) -> bool:
        """The step ended on the section: the trailing foot flat, the leading heel landing."""
        return {k.name for k in step.active} == set(SECTION_CONTACTS) and tuple(
            k.name for k in step.pending
        ) == SECTION_LANDING

    # -- the walker interface of the analysis chain -------------------------------------
    @property
    def weight(self) -> float:
        """``M g`` [N]."""
        p = self.parameters
        mass = p.body_mass + 2 * (p.upper_leg_mass + p.lower_leg_mass + p.foot_mass)
        return mass * p.gravity

    @property
    def nominal_step_time(self) -> float:
        return self.control.step_time

    @property
    def nominal_state(self) -> np.ndarray:
        """A state near the limit cycle: the walker's own gait after 25 steps from
        :meth:`initial_state`, or, where it does not settle, the default controller's."""
        if self._nominal_state is None:
            self._nominal_state = _settled_state(self)
            if self._nominal_state is None and self.control != RealisticControl():
                self._nominal_state = _settled_state(RealisticWalker(self.parameters, dt=self.dt))
            if self._nominal_state is None and self.parameters.friction is not None:
                # a walker with friction may not settle from the initial state: the rigid gait's
                # state is then where a design starts (and fails, typed, if it falls)
                rigid = RealisticWalker(replace(self.parameters, friction=None), self.control, dt=self.dt)
                self._nominal_state = rigid.nominal_state
            if self._nominal_state is None:
                raise RuntimeError("the default realistic walker does not settle into a gait")
        return self._nominal_state.copy()

    def step(self, v, floor_height: float = 0.0, jacobian: bool = False):
        """One step from section coordinates ``v`` over a floor ``floor_height`` lower [m].

        With ``jacobian`` the Jacobian of its values with respect to ``(v, floor_height)``
        comes by :attr:`jacobian_method`: central differences, or the exact forward
        sensitivities of :mod:`symbolic.step_sensitivity` (central differences where those
        do not cover the walker: friction, a push-off policy).

        Raises
        ------
        ValueError
            For a state of the wrong shape or with a non-finite entry, or a non-finite
            floor height (a state off the section is a typed ``OFF_SECTION`` result), or an
            unknown :attr:`jacobian_method`."""
        self._checked_state(v)
        if not math.isfinite(floor_height):
            raise ValueError(f"floor_height must be finite [m], got {floor_height!r}")
        if self.jacobian_method not in JACOBIAN_METHODS:
            raise ValueError(f"jacobian_method must be one of {JACOBIAN_METHODS}, got {self.jacobian_method!r}")
        exact = jacobian and self.jacobian_method == "exact"
        trace = [] if exact else None
        result = self._step_values(v, floor_height, trace)
        if isinstance(result, Fall) or not jacobian:
            return result
        matrix = error = None
        if exact:
            try:
                matrix = walker_jacobian(self, v, floor_height, trace, result)
            except SensitivityUnavailable as exc:  # what the replay does not cover: differences
                _log.info("the exact Jacobian falls back to central differences: %s", exc.reason)
        if matrix is None or self.verify_jacobian:
            differences = self._difference_jacobian(v, floor_height)
            if isinstance(differences, Fall):
                return differences
            if matrix is None:
                matrix, error = differences
            else:  # how far the exact Jacobian lies from the differences
                error = float(np.max(np.abs(matrix - differences[0])))
        return Step(
            result.next_state,
            result.step_time,
            result.impact_energy_loss,
            result.values,
            result.index,
            matrix,
            jacobian_error=error,
        )

    def _difference_jacobian(self, v, floor_height):
        """The central-difference Jacobian and, with :attr:`verify_jacobian`, its error
        estimate (None without), or the Fall of a neighbour."""
        base = np.append(np.asarray(v, float), float(floor_height))
        columns, errors = [], []
        for i, eps in enumerate(self.difference_steps):
            pair = []
            for scale in (1.0, 4.0) if self.verify_jacobian else (1.0,):
                sides = []
                for sign in (1.0, -1.0):
                    x = base.copy()
                    x[i] += sign * scale * eps
                    side = self._step_values(x[:-1], x[-1])
                    if isinstance(side, Fall):
                        return Fall(side.kind, f"a finite-difference neighbour falls: {side.reason}", side.time)
                    sides.append(side.values)
                pair.append((sides[0] - sides[1]) / (2 * scale * eps))
            columns.append(pair[0])
            if self.verify_jacobian:
                errors.append(np.max(np.abs(pair[0] - pair[1])))
        return np.column_stack(columns), (float(max(errors)) if errors else None)

    def with_control(self, control: RealisticControl) -> "RealisticWalker":
        """The same walker with other controller parameters."""
        return RealisticWalker(
            self.parameters, control, dt=self.dt, hold=self.hold, event_tolerance=self.event_tolerance
        )

    def swing_law(self, start_angle, start_rate, start_time) -> np.ndarray:
        """The torque law's parameters of a swing that starts ``start_time`` after heel strike
        from the interleg angle and rate ``(start_angle, start_rate)`` (:func:`swing_parameters`)."""
        return swing_parameters(self.control, start_angle, start_rate, start_time)

    def kinetic_energy(self, q, qd) -> float:
        """``qd^T M qd / 2`` [J]."""
        M = self.mechanics.terms(q, qd, np.zeros(3), np.zeros(N_ANCHORS))[0]
        return float(0.5 * qd @ M @ qd)

    def _step_values(self, v, floor_height, trace=None):
        try:
            start = self.section_state(v)
        except (ValueError, np.linalg.LinAlgError) as exc:
            return Fall(FallKind.OFF_SECTION, str(exc), 0.0)
        walked = self.walk_step(*start, floor_height=floor_height, trace=trace)
        if isinstance(walked, Fall):
            return walked
        if not self.on_section(walked):
            return Fall(
                FallKind.OFF_SECTION,
                f"the step ended with contacts {sorted(k.name for k in walked.active)}, landing with "
                f"{[k.name for k in walked.pending]}, off the section (trailing foot flat, leading heel "
                "landing)",
                walked.step_time,
            )
        nxt = self.coordinates(walked.q, walked.qd, walked.anchors)
        values = np.concatenate(
            [nxt, [walked.step_time, walked.heel_strike_loss, walked.step_length, walked.interleg_angle]]
        )
        n = len(nxt)
        index = {
            "next_state": slice(0, n),
            "step_time": slice(n, n + 1),
            "impact_energy_loss": slice(n + 1, n + 2),
            "step_length": slice(n + 2, n + 3),
            "interleg_angle": slice(n + 3, n + 4),
        }
        return Step(nxt, walked.step_time, walked.heel_strike_loss, values, index)

    def walk(self, v, heights):
        """Walk from section state ``v`` over the floor ``heights`` [m, step-down positive]:
        ``(steps completed, the Fall or None)``.

        The full state is carried from step to step, so a step that ends off the section
        (for example with the stance foot on its toe at heel strike) walks on as it
        would on the floor, instead of counting as a fall.  A state or a floor that is not
        finite raises ValueError."""
        self._checked_state(v)
        heights = np.asarray(heights, dtype=float)
        if heights.ndim != 1 or not np.all(np.isfinite(heights)):
            raise ValueError(f"heights must be a sequence of finite floor heights [m], got {heights!r}")
        try:
            q, qd, active, anchors, pending = self.section_state(v)
        except (ValueError, np.linalg.LinAlgError) as exc:
            return 0, Fall(FallKind.OFF_SECTION, str(exc), 0.0)
        k, n = 0, len(heights)
        while k < n:  # the steps in C, one call for as many as it walks
            walked = self._walk_steps_in_c(q, qd, active, anchors, pending, heights[k:])
            if walked is None:
                break
            done, (q, qd, active, anchors, pending), fall, full = walked
            k += done
            if fall is not None:
                return k, fall
            if not full:
                return n, None
            # its events outgrew the C list: this one step phase by phase, then C again
            step = self._walk_step_phases(
                q, qd, active, anchors, pending, float(heights[k]), MAX_PHASE_TIME, None, None, FALL_HIP_HEIGHT
            )
            if isinstance(step, Fall):
                return k, step
            q, qd, active, anchors, pending = step.q, step.qd, list(step.active), step.anchors, step.pending
            k += 1
        for k in range(k, n):
            step = self.walk_step(q, qd, active, anchors, pending, floor_height=float(heights[k]))
            if isinstance(step, Fall):
                return k, step
            q, qd, active, anchors, pending = step.q, step.qd, list(step.active), step.anchors, step.pending
        return n, None

    def energy(self, v) -> float:
        """Mechanical energy on the section [J], potential energy from the stance floor."""
        q, qd = self.section_state(v)[:2]
        return float(self.mechanics.energy(q, qd))

    def energy_gradient(self, v, eps: float = 1e-7) -> np.ndarray:
        """``dE/dv`` by central differences [J per state unit]."""
        v = np.asarray(v, dtype=float)
        out = np.zeros(len(v))
        for i in range(len(v)):
            d = np.zeros(len(v))
            d[i] = eps
            out[i] = (self.energy(v + d) - self.energy(v - d)) / (2 * eps)
        return out

    def initial_state(self, speed: float = 0.4):
        """A consistent state just after heel strike: leading heel and trailing toe on the floor."""
        p, c = self.parameters, self.control
        half = 0.5 * c.interleg_angle
        q = np.zeros(9)
        q[3] = q[4] = half  # leg 1 leads (foot ahead of the hip), knee straight
        q[6] = q[7] = -half  # leg 2 trails
        q[8] = -0.3  # trailing foot tilted forward onto its toe
        leg = p.upper_leg_length + p.lower_leg_length
        q[0] = -leg * math.sin(half) + p.heel_ankle
        q[1] = leg * math.cos(half) + p.foot_radius
        m = self.mechanics
        rolled = m.terms(q, np.zeros(9), np.zeros(3), np.zeros(N_ANCHORS))[6]
        anchors = np.concatenate([rolled, [0.0, 0.0]])
        active = [HIP, KNEE_LATCH["1"], KNEE_LATCH["2"], HEEL["1"], TOE["2"]]
        q, _ = m.project(q, np.zeros(9), active, anchors, iterations=30)
        # the admissible velocities span the null space of the active constraints; take the
        # smallest one whose hip moves forwards at `speed`
        J = m.terms(q, np.zeros(9), np.zeros(3), anchors)[2][[r for k in active for r in k.rows]]
        _, sv, vt = np.linalg.svd(J)
        null = vt[np.sum(sv > 1e-10) :].T
        coeff = np.linalg.lstsq(null[:1], [speed], rcond=None)[0]
        return q, null @ coeff, active, anchors


def _settled_state(walker, steps: int = 25):
    """Section coordinates after ``steps`` steps from the walker's initial state, or None."""
    q, qd, active, anchors = walker.initial_state(0.3)
    pending = ()
    for _ in range(steps):
        step = walker.walk_step(q, qd, active, anchors, pending)
        if isinstance(step, Fall):
            return None
        q, qd, active, anchors, pending = step.q, step.qd, list(step.active), step.anchors, step.pending
    if not walker.on_section(step):
        return None
    return walker.coordinates(step.q, step.qd, step.anchors)


@dataclass(frozen=True)
class GaitTarget:
    """The gait every retraction speed shares: step length and Froude number.

    Attributes
    ----------
    step_length : float   distance between heel contacts [leg lengths] (0.54)
    froude : float        ``v / sqrt(g l)`` with v = step length / step time, as the paper
                          defines it (section II) [-] (0.16)
    """

    step_length: float = 0.54
    froude: float = 0.16

    def __post_init__(self):
        if not 0 < self.step_length < 1.5:
            raise ValueError(f"step_length must lie in (0, 1.5) leg lengths, got {self.step_length!r}")
        if not self.froude > 0:
            raise ValueError(f"froude must be positive, got {self.froude!r}")

    def step_time(self, parameters: RealisticWalkerParameters) -> float:
        """T* = L / (Fr sqrt(g l)) [s]."""
        leg = parameters.leg_length
        return self.step_length * leg / (self.froude * math.sqrt(parameters.gravity * leg))


class GaitDesignFailed(RuntimeError):
    """No controller setting gives the nominal gait; ``reason`` says why, and ``fall`` is the
    kind of fall that ended it (a :class:`~symbolic.walker.FallKind`), if one did."""

    def __init__(self, reason: str, fall=None):
        super().__init__(reason)
        self.reason, self.fall = reason, fall


#: how a design whose first guess falls tries again: the push-off torque's guess is scaled by
#: these factors in turn, up after a backward fall (too little push-off) and down after a
#: forward one.  A floor that lets the feet slide takes more push-off: at MU = 0.6 the gait
#: needs 5.08 N m where the rigid one needs 3.09, and a design from 3.09 falls backward
#: (docs/walkers/realistic.md, Friction)
PUSH_OFF_RETRIES = (1.25, 1.5, 1.75, 2.0)


def design_gait(walker: RealisticWalker, gait: GaitTarget = GaitTarget(), tol: float = 1e-9, max_iterations: int = 12):
    """Solve the push-off torque and the nominal interleg angle phi* for the nominal gait.

    Newton iteration on ``z = (v, push_off_torque, phi*)`` for ``P(v) = v``, step
    time = T* and step length = L*, with a forward-difference Jacobian; the
    controller's T* is set to the target first.  A first guess that falls is started again
    from stronger or weaker push-offs (:data:`PUSH_OFF_RETRIES`).  Returns ``(walker, v)``: a walker with
    the solved controller and its fixed point.  With a hip spring the rest angle is
    solved instead of phi*, and phi* is then the interleg angle the gait lands with.

    Raises
    ------
    GaitDesignFailed
        With the reason: a fall, or no convergence.
    """
    if not (isinstance(max_iterations, int) and max_iterations >= 1):
        raise ValueError(f"max_iterations must be a whole number of at least 1, got {max_iterations!r}")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive finite number, got {tol!r}")
    p = walker.parameters
    T_star = gait.step_time(p)
    L_star = gait.step_length * p.leg_length

    spring = walker.control.hip_spring is not None
    free = "hip_spring_rest" if spring else "interleg_angle"

    def make(z):
        control = replace(walker.control, step_time=T_star, push_off_torque=float(z[-2]), **{free: float(z[-1])})
        return RealisticWalker(p, control, dt=walker.dt, hold=walker.hold, event_tolerance=walker.event_tolerance)

    def residual(z):
        w = make(z)
        step = w.step(z[:-2])
        if isinstance(step, Fall):
            raise GaitDesignFailed(f"the walker falls during the design ({step.kind.value}: {step.reason})", step.kind)
        return np.concatenate(
            [
                step.next_state - z[:-2],
                [(step.step_time - T_star) / T_star, (step.output("step_length") - L_star) / L_star],
            ]
        )

    z = np.concatenate([walker.nominal_state, [walker.control.push_off_torque, getattr(walker.control, free)]])
    try:
        r = residual(z)
    except GaitDesignFailed as first:
        z, r = _restart_push_off(z, residual, first)
    steps = np.array([*walker.difference_steps[:-1], 1e-6, 1e-6])
    # max_iterations Newton steps, each followed by the test (the last one's too)
    for iteration in range(max_iterations + 1):
        if np.max(np.abs(r)) < tol:
            w = make(z)
            if spring:
                landed = w.step(z[:-2]).output("interleg_angle")
                w = w.with_control(replace(w.control, interleg_angle=float(landed)))
            return w, z[:-2]
        if iteration == max_iterations:
            break
        J = np.empty((len(r), len(z)))
        for i, eps in enumerate(steps):
            dz = z.copy()
            dz[i] += eps
            J[:, i] = (residual(dz) - r) / eps
        delta = np.linalg.lstsq(J, -r, rcond=None)[0]
        alpha = 1.0
        while True:
            try:
                trial = residual(z + alpha * delta)
                if np.max(np.abs(trial)) < np.max(np.abs(r)) or alpha < 1e-3:
                    break
            except GaitDesignFailed:
                if alpha < 1e-3:
                    raise
            alpha *= 0.5
        z, r = z + alpha * delta, trial
    raise GaitDesignFailed(f"no convergence in {max_iterations} iterations (residual {np.max(np.abs(r)):.3g})")


def _restart_push_off(z, residual, first: GaitDesignFailed) -> tuple:
    """A design's first guess ``z`` fell (``first``): the first of :data:`PUSH_OFF_RETRIES`'s
    push-off torques that walks, ``(z, residual)``; ``first`` again if none does."""
    if first.fall not in (FallKind.BACKWARD, FallKind.FORWARD):
        raise first
    for factor in PUSH_OFF_RETRIES:
        trial = z.copy()
        trial[-2] = z[-2] * (factor if first.fall is FallKind.BACKWARD else 1.0 / factor)
        try:
            return trial, residual(trial)
        except GaitDesignFailed:
            continue
    raise first


@dataclass(frozen=True)
class RealisticSetup:
    """What a sweep varies on the realistic walker, as plain fields (JSON- and Dask-ready).

    The mechanics are Table I (:class:`RealisticWalkerParameters`) and the controller
    :class:`RealisticControl` with these changes; the push-off torque and phi* are then
    solved for the nominal gait (:func:`design_gait`).

    Attributes
    ----------
    retraction_speed : float   normalized, eq. (1) [-]
    step_length : float        nominal step length [leg lengths] (0.54)
    froude : float             nominal ``v / sqrt(g l)`` [-] (0.16)
    dt : float                 integration time step [s] (4e-3: every event is located to 1e-12 s,
                               so the time step sets only the RK4 error, 4e-7 s in a step time)
    push_off_gain : float      the push-off policy's gain [-] (0: the paper's constant push-off)
    push_off_maximum : float or None   its largest push-off energy [J]
    hip_stiffness : float or None      a hip spring in swing instead of the trajectory [N m/rad]
                               (passive retraction by design; its rest angle is solved)
    hip_damping : float        the hip spring's damping [N m s/rad]
    friction : float or None   the feet's Coulomb coefficient mu [-]; None, rigid no-slip contact
                               (:attr:`RealisticWalkerParameters.friction`)
    control : tuple            changes to :class:`RealisticControl`'s fields as sorted
                               ``(field, value)`` pairs, each in that field's units, e.g.
                               ``(("hip_gains", (211.0, 18.8)),)`` (a dict or JSON lists are
                               accepted and stored so); ``()``, the default controller
    """

    retraction_speed: float = -0.5
    step_length: float = 0.54
    froude: float = 0.16
    dt: float = 4e-3
    push_off_gain: float = 0.0
    push_off_maximum: float | None = None
    hip_stiffness: float | None = None
    hip_damping: float = 0.0
    friction: float | None = None
    control: tuple = ()

    def __post_init__(self):
        check_friction(self.friction)
        object.__setattr__(self, "control", control_changes(self.control))
        if self.hip_stiffness is not None and any(name.startswith("hip_spring") for name, _ in self.control):
            raise ValueError("give the hip spring by hip_stiffness and hip_damping, not by control changes")
        if self.hip_stiffness is not None and not (
            isinstance(self.hip_stiffness, (int, float)) and self.hip_stiffness > 0
        ):
            raise ValueError(f"hip_stiffness must be positive [N m/rad] or None, got {self.hip_stiffness!r}")
        if not (isinstance(self.hip_damping, (int, float)) and self.hip_damping >= 0):
            raise ValueError(f"hip_damping must be >= 0 [N m s/rad], got {self.hip_damping!r}")
        if not (isinstance(self.retraction_speed, (int, float)) and math.isfinite(self.retraction_speed)):
            raise ValueError(f"retraction_speed must be a finite number, got {self.retraction_speed!r}")
        if not 0 < self.dt <= 0.01:
            raise ValueError(f"dt must lie in (0, 0.01] s, got {self.dt!r}")
        GaitTarget(self.step_length, self.froude)
        PushOffPolicy(self.push_off_gain, self.push_off_maximum)  # checks the policy fields


def control_changes(changes) -> tuple:
    """``changes`` to :class:`RealisticControl` (a dict, or ``(field, value)`` pairs; list values
    become tuples) as sorted pairs, hashable and the same however they were written.  A name that
    is not a field, ``retraction_speed`` (every setup has its own) or a value the controller's
    checks refuse is a ``ValueError`` naming it."""
    pairs = changes.items() if isinstance(changes, dict) else changes
    try:
        pairs = [(name, tuple(v) if isinstance(v, (list, tuple)) else v) for name, v in pairs]
    except (TypeError, ValueError):
        raise ValueError(f"control changes must be (field, value) pairs or a dict, got {changes!r}") from None
    fields = RealisticControl.__dataclass_fields__
    for name, _ in pairs:
        if name not in fields or name == "retraction_speed":
            raise ValueError(
                f"{name!r} is not a RealisticControl field a setup can change "
                f"(choose from {', '.join(f for f in fields if f != 'retraction_speed')})"
            )
    if len({name for name, _ in pairs}) != len(pairs):
        raise ValueError(f"a control field is changed twice in {changes!r}")
    pairs = tuple(sorted(pairs))
    try:
        replace(RealisticControl(), **dict(pairs))
    except TypeError as exc:
        raise ValueError(f"control changes {dict(pairs)}: {exc}") from None
    return pairs


def designed_walker(setup: RealisticSetup = RealisticSetup()) -> RealisticWalker:
    """The realistic walker at ``setup.retraction_speed`` with its nominal gait solved.

    The gait is designed with the constant push-off; a push-off policy is then attached
    with ``K*`` from that gait's heel strike, so that it adds the nominal work there and
    the nominal gait stays the fixed point."""
    control = replace(RealisticControl(retraction_speed=float(setup.retraction_speed)), **dict(setup.control))
    if setup.hip_stiffness is not None:
        # start the rest angle's search where the trajectory's line would land
        control = replace(
            control,
            hip_spring=float(setup.hip_stiffness),
            hip_spring_damping=float(setup.hip_damping),
            hip_spring_rest=control.interleg_angle,
        )
    walker = RealisticWalker(RealisticWalkerParameters(friction=setup.friction), control=control, dt=setup.dt)
    designed, state = design_gait(walker, GaitTarget(setup.step_length, setup.froude))
    if setup.push_off_gain or setup.push_off_maximum is not None:
        c = designed.control
        if setup.push_off_maximum is not None and setup.push_off_maximum < c.push_off_torque * c.push_off_range:
            raise ValueError(
                f"push_off_maximum {setup.push_off_maximum} J is below the nominal gait's push-off "
                f"work {c.push_off_torque * c.push_off_range:.4g} J"
            )
        q, qd, active, anchors, pending = designed.section_state(state)
        qd, active, _ = designed.mechanics.make_contacts(q, qd, active, list(pending), anchors)
        q, qd = designed.mechanics.project(q, qd, active, anchors)  # as walk_step does
        kinetic = designed.kinetic_energy(q, qd)
        designed = designed.with_control(
            replace(
                c,
                push_off_gain=float(setup.push_off_gain),
                push_off_maximum=setup.push_off_maximum,
                nominal_kinetic_energy=kinetic,
            )
        )
    designed._nominal_state = state
    designed.setup = setup
    return designed
