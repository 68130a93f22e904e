"""The controlled seven-link walker: hip trajectory tracking, ankle push-off, one walking step.

Status (issue 4, in progress): with the default parameters the walker walks from
:meth:`RealisticWalker.initial_state` into a limit cycle of 0.8731 s per step (foot
flat, push-off, swing, knee impact, heel strike each step); the step times agree to
1e-5 s at time steps of 1 and 0.5 ms.  The nominal gait of the paper (step length
0.54 l, Froude number 0.16) is not yet solved for, and there is no step map for
the analysis chain yet.

Each step starts at heel strike of the leading leg, which is relabelled leg 1
(stance); leg 2 trails.  Section II-B's control, as implemented:

* push-off: from heel strike the trailing ankle applies a constant plantar-flexing
  torque until it has turned through a fixed range; the hip is free meanwhile;
* then the swing phase starts (as on Meta, section II-C): the trailing knee's latch
  is released, its ankle is held at a fixed angle by a PD controller, and the hip
  follows the desired interleg angle ``phi = theta_upper_2 - theta_upper_1`` (a
  spline from the actual angle and rate at swing start, through the extra knot, to
  the final line whose slope is set by the retraction speed) with a high-gain PD
  controller;
* the swing knee latches at full extension (knee impact); the step ends when the
  swing foot touches the floor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .seven_link import HEEL, HIP, KNEE_LATCH, KNEE_STOP, TOE, RealisticWalkerParameters, SevenLinkMechanics
from .swing_leg import interleg_rate, spline_interleg_angle
from .walker import Fall, FallKind


@dataclass(frozen=True)
class RealisticControl:
    """Controller and gait parameters of the realistic walker (SI units).

    The defaults come from a grid search for a sustained gait: a limit cycle of
    0.8731 s per step and about 0.35 m steps, not yet the nominal gait the paper
    prescribes.

    Attributes
    ----------
    retraction_speed : float        normalized, eq. (1) [-]
    step_time : float               nominal T* [s]
    interleg_angle : float          nominal phi* at heel strike [rad]
    knot_fraction : float           start of the final line [fraction of T*]
    extra_knot : tuple              (time [fraction of T*], angle [fraction of phi*])
    hip_gains : tuple               (Kp [N m/rad], Kd [N m s/rad])
    ankle_gains : tuple             swing ankle (Kp, Kd)
    swing_ankle_angle : float       foot angle relative to the lower leg in swing [rad]
    push_off_torque : float         [N m]
    push_off_range : float          ankle rotation during push-off [rad]
    """

    retraction_speed: float = -0.5
    step_time: float = 0.85
    interleg_angle: float = 0.56
    knot_fraction: float = 0.8
    extra_knot: tuple = (0.5, 0.3)
    hip_gains: tuple = (300.0, 15.0)
    ankle_gains: tuple = (0.5, 0.015)
    swing_ankle_angle: float = 0.3
    push_off_torque: float = 3.0
    push_off_range: float = 0.4


def _trajectory_function():
    t, a0, r0, T, phi, rate, tk, t1, p1 = (ca.SX.sym(n) for n in ("t", "a0", "r0", "T", "phi", "rate", "tk",
                                                                    "t1", "p1"))
    expr = spline_interleg_angle(t, a0, r0, [t1], [p1], T, phi, rate, tk)
    return ca.Function("realistic_trajectory", [t, a0, r0, T, phi, rate, tk, t1, p1],
                       [expr, ca.jacobian(expr, t)])


_TRAJECTORY = None


def desired_interleg(control: RealisticControl, t, start_angle, start_rate, start_time: float = 0.0):
    """Desired interleg angle and rate at time ``t`` after heel strike [rad, rad/s].

    The spline starts at ``start_time`` (the start of the swing phase, when hip
    tracking begins) from the actual interleg angle and rate there; knot times are
    fractions of T* after heel strike, as on Meta.
    """
    global _TRAJECTORY
    if _TRAJECTORY is None:
        _TRAJECTORY = _trajectory_function()
    c = control
    rate = interleg_rate(c.retraction_speed, c.step_time, c.interleg_angle)
    s = start_time
    out = _TRAJECTORY(t - s, start_angle, start_rate, c.step_time - s, c.interleg_angle, rate,
                      c.knot_fraction * c.step_time - s, c.extra_knot[0] * c.step_time - s,
                      c.extra_knot[1] * c.interleg_angle)
    return float(out[0]), float(out[1])


SWAP = np.array([0, 1, 2, 6, 7, 8, 3, 4, 5])
RENAME = {"heel_1": "heel_2", "heel_2": "heel_1", "toe_1": "toe_2", "toe_2": "toe_1", "knee_1": "knee_2",
          "knee_2": "knee_1", "hip": "hip"}


def relabel(q, qd, active, anchors):
    """Swap the legs so that the leg that just struck becomes leg 1 (stance)."""
    lookup = {c.name: c for c in (HIP, *HEEL.values(), *TOE.values())}
    new = []
    for c in active:
        name = RENAME[c.name]
        if name.startswith("knee"):
            side = name[-1]
            new.append(KNEE_LATCH[side] if c.normal_row is None else KNEE_STOP[side])
        else:
            new.append(lookup[name])
    return q[SWAP], qd[SWAP], new, np.asarray(anchors)[[2, 3, 0, 1]]


@dataclass(frozen=True)
class WalkingStep:
    """One simulated step from heel strike to heel strike (after relabelling)."""

    q: np.ndarray
    qd: np.ndarray
    active: tuple
    anchors: np.ndarray
    step_time: float
    step_length: float
    events: tuple


class RealisticWalker:
    """The seven-link walker with its controllers (issue 4, in progress)."""

    def __init__(self, parameters: RealisticWalkerParameters | None = None, control: RealisticControl | None = None,
                 dt: float = 1e-3, hold: bool = False):
        self.parameters = parameters or RealisticWalkerParameters()
        self.control = control or RealisticControl()
        self.mechanics = SevenLinkMechanics(self.parameters)
        self.dt = dt
        #: torques continuous (False: the paper's ideal actuators) or held over each step of
        #: dt (True: a discrete controller, as Meta's 1 kHz one)
        self.hold = hold

    def walk_step(self, q, qd, active, anchors, max_time: float = 2.0):
        """Simulate one step; return a :class:`WalkingStep` or a :class:`~symbolic.walker.Fall`.

        Two phases, each integrated from its exact start: push-off, ended where the
        trailing ankle has turned through its range (located by bisection), as on
        Meta; then the swing, ended at the heel strike itself (the state is the one
        just after that impact).
        """
        m, c = self.mechanics, self.control
        active, anchors = list(active), np.array(anchors, dtype=float)
        ankle_end = q[8] - q[7] - c.push_off_range
        x_stance = float(q[0])

        def fall_of(exc_or_reason, t, qd_):
            kind = FallKind.FORWARD if qd_[0] > 0 else FallKind.BACKWARD
            return Fall(kind, str(exc_or_reason), t)

        def push_off(time, q_, qd_):  # the hip is free; tracking starts with the swing
            return np.array([0.0, 0.0, -c.push_off_torque])

        try:
            q, qd, active, anchors, events, t = m.simulate_until(
                q, qd, active, anchors, max_time, dt=self.dt, controller=push_off, hold=self.hold,
                witness=lambda q_, qd_: (q_[8] - q_[7]) - ankle_end)
        except RuntimeError as exc:  # no admissible contact set: the walker is tumbling
            return fall_of(exc, 0.0, qd)
        if t >= max_time - 1e-12:
            return fall_of(f"push-off did not end within {max_time} s", t, qd)
        swing_start = t
        events.append((t, "swing", ()))
        active = [KNEE_STOP["2"] if k.name == "knee_2" else k for k in active]
        start_angle, start_rate = q[6] - q[3], qd[6] - qd[3]

        def swing(time, q_, qd_):
            phi_d, rate_d = desired_interleg(c, swing_start + time, start_angle, start_rate, swing_start)
            hip = c.hip_gains[0] * (phi_d - (q_[6] - q_[3])) + c.hip_gains[1] * (rate_d - (qd_[6] - qd_[3]))
            ankle = (c.ankle_gains[0] * (c.swing_ankle_angle - (q_[8] - q_[7]))
                     - c.ankle_gains[1] * (qd_[8] - qd_[7]))
            return np.array([hip, 0.0, ankle])

        def landed(q_, qd_, active_, event):
            return (event[1] in ("impact", "contact") and bool({"heel_2", "toe_2"} & set(event[2]))
                    and KNEE_LATCH["2"] in active_ and self._swing_ahead(q_))

        try:
            q, qd, active, anchors, ev, t_swing = m.simulate_until(
                q, qd, active, anchors, max_time - swing_start, dt=self.dt, controller=swing, hold=self.hold,
                witness=lambda q_, qd_: q_[1] - 0.3, stop=landed)
        except RuntimeError as exc:
            return fall_of(exc, swing_start, qd)
        events += [(swing_start + e[0], e[1], e[2]) for e in ev]
        t = swing_start + t_swing
        if ev and ev[-1][1] == "witness":
            return fall_of("the hip dropped below 0.3 m", t, qd)
        if not (ev and landed(q, qd, active, ev[-1])):
            return fall_of(f"no heel strike within {max_time} s", t, qd)
        length = float(q[0] - x_stance) * 2
        q, qd, active, anchors = relabel(q, qd, active, anchors)
        return WalkingStep(q, qd, tuple(active), anchors, t, length, tuple(events))

    def _swing_ahead(self, q) -> bool:
        """Heel strike ends the step only with the swing ankle ahead of the stance ankle (a foot
        that meets the floor earlier, with its knee still bent, is a scuff, not a step)."""
        p = self.parameters

        def ankle_ahead_of_hip(upper, lower):
            return p.upper_leg_length * math.sin(q[upper]) + p.lower_leg_length * math.sin(q[lower])

        return ankle_ahead_of_hip(6, 7) > ankle_ahead_of_hip(3, 4)

    def initial_state(self, speed: float = 0.4):
        """A consistent state just after heel strike: leading heel and trailing toe on the floor."""
        p, c = self.parameters, self.control
        half = 0.5 * c.interleg_angle
        q = np.zeros(9)
        q[3] = q[4] = half           # leg 1 leads (foot ahead of the hip), knee straight
        q[6] = q[7] = -half          # leg 2 trails
        q[8] = -0.3                  # trailing foot tilted forward onto its toe
        leg = p.upper_leg_length + p.lower_leg_length
        q[0] = -leg * math.sin(half) + p.heel_ankle
        q[1] = leg * math.cos(half) + p.foot_radius
        m = self.mechanics
        rolled = m.terms(q, np.zeros(9), np.zeros(3), np.zeros(4))[6]
        anchors = np.array(rolled)
        active = [HIP, KNEE_LATCH["1"], KNEE_LATCH["2"], HEEL["1"], TOE["2"]]
        q, _ = m.project(q, np.zeros(9), active, anchors, iterations=30)
        # the admissible velocities span the null space of the active constraints; take the
        # smallest one whose hip moves forwards at `speed`
        J = m.terms(q, np.zeros(9), np.zeros(3), anchors)[2][[r for k in active for r in k.rows]]
        _, sv, vt = np.linalg.svd(J)
        null = vt[np.sum(sv > 1e-10):].T
        coeff = np.linalg.lstsq(null[:1], [speed], rcond=None)[0]
        return q, null @ coeff, active, anchors
