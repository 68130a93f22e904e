"""Swing-leg retraction by mechanical design: the simple walker with a hip spring.

The paper's section VI proposes retraction without a controller: a swing leg whose
natural frequency is slightly faster than the gait's reaches its most forward angle
before heel strike and swings back.  Here the simple point-mass walker's swing leg is
not prescribed: its foot has a small mass (the limit ``mu -> 0``, in which the stance
dynamics are Garcia's and the swing leg's own equation keeps its inertia) and a
torsional hip spring ``kappa (phi - phi_rest)`` per unit foot mass acts between the
legs (:func:`~symbolic.simple_walker.equations_of_motion`).  The push-off is the simple
walker's, with the same policies (:mod:`symbolic.push_off`).

Design.  The stance motion does not feel the swing leg, so the nominal gait's stance
half (step length, step time, push-off energy) is the simple walker's
(:class:`~symbolic.simple_walker.SimpleWalker`).  For a stiffness ``kappa`` the rest
angle ``phi_rest`` is solved so that the swing leg, started as the heel-strike map
leaves it, lands at exactly ``T*``: every stiffness walks the same nominal gait, as
every retraction speed does for the prescribed swing leg.  The swing pendulum's
natural frequency is ``sqrt(1 + kappa)`` (gravity plus spring, in ``sqrt(g/l)``).

State ``v = (theta, thetadot, phi, phidot)`` just after push-off; units as the simple
walker's (``g = l = 1``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import brentq

from .multibody import GRAVITY
from .push_off import PushOffPolicy
from .simple_walker import (
    SimpleWalker,
    SimpleWalkerParameters,
    _check_range,
    _PointMassWalker,
    heel_strike_and_push_off,
    spring_swing_step_map,
)


class NoSpringDesign(ValueError):
    """No rest angle lets the swing leg land at the nominal step time for this stiffness."""


@dataclass(frozen=True)
class SpringSwingParameters:
    """The simple walker with a sprung, freely swinging swing leg.

    Attributes
    ----------
    hip_stiffness : float
        ``kappa = k / (m g l)``: the hip spring per unit foot mass [-]; the swing
        leg's natural frequency is ``sqrt(1 + kappa)`` [sqrt(g/l)].
    step_length, froude, slope, leg_length : float
        As :class:`~symbolic.simple_walker.SimpleWalkerParameters` (the nominal gait).
    push_off_gain, push_off_maximum : float, float or None
        The push-off policy (:class:`~symbolic.push_off.PushOffPolicy`).
    """

    hip_stiffness: float = 0.3
    step_length: float = 0.54
    froude: float = 0.16
    slope: float = 0.0
    leg_length: float = 1.0
    push_off_gain: float = 0.0
    push_off_maximum: float | None = None

    def __post_init__(self):
        _check_range("hip_stiffness", self.hip_stiffness, -1.0, 1e3)
        PushOffPolicy(self.push_off_gain, self.push_off_maximum)  # checks the policy fields
        self.stance()  # checks the gait fields

    def stance(self) -> SimpleWalkerParameters:
        """The prescribed-swing walker with the same nominal gait (its stance half is ours)."""
        return SimpleWalkerParameters(
            step_length=self.step_length,
            froude=self.froude,
            slope=self.slope,
            leg_length=self.leg_length,
            push_off_gain=self.push_off_gain,
            push_off_maximum=self.push_off_maximum,
        )

    @property
    def natural_frequency(self) -> float:
        """The swing pendulum's small-swing frequency [rad per sqrt(l/g)]."""
        return math.sqrt(1.0 + self.hip_stiffness)


class SpringSwingWalker(_PointMassWalker):
    """Passive swing-leg retraction: the swing leg on a hip spring (see the module docstring)."""

    name = "spring"
    map_parameter_names = (
        "slope",
        "push_off_energy",
        "hip_stiffness",
        "rest_angle",
        "push_off_gain",
        "push_off_limit",
        "nominal_kinetic_energy",
    )
    state_names = ("theta", "thetadot", "phi", "phidot")
    state_units = ("rad", "rad per sqrt(l/g)", "rad", "rad per sqrt(l/g)")

    def __init__(self, parameters: SpringSwingParameters | None = None, **changes):
        parameters = parameters or SpringSwingParameters()
        self.parameters = replace(parameters, **changes) if changes else parameters
        self.prescribed = SimpleWalker(self.parameters.stance())
        nominal = self.nominal = self.prescribed.nominal
        self.push_off = self.prescribed.push_off
        self._map = spring_swing_step_map()
        theta, rate = nominal.fixed_point
        # the swing leg as the heel-strike map leaves it on the nominal gait
        at_strike = float(self.prescribed.step(nominal.fixed_point).output("stance_rate"))
        after = heel_strike_and_push_off()(-theta, at_strike, nominal.interleg_angle, nominal.push_off_energy)
        self.nominal_state = np.array([theta, rate, float(after[2]), float(after[3])])
        self.nominal_step_time = nominal.step_time
        self._time_guess = nominal.step_time
        self.rest_angle = self._design_rest_angle()
        self._p = self._parameter_vector(self.rest_angle)

    def _parameter_vector(self, rest_angle: float) -> np.ndarray:
        par, nominal = self.parameters, self.nominal
        return np.array(
            [
                par.slope,
                nominal.push_off_energy,
                par.hip_stiffness,
                rest_angle,
                self.push_off.gain,
                self.push_off.limit,
                nominal.kinetic_energy,
            ]
        )

    def _design_rest_angle(self) -> float:
        """``phi_rest`` that puts the swing foot on the floor at ``T*`` (the nominal heel strike)."""
        T, target = self.nominal.step_time, self.nominal.interleg_angle
        self.design_evaluations = 0  #: step maps the design took
        where = self._map.output_slice("interleg_angle").start

        def miss(rest):
            self.design_evaluations += 1
            y = self._map._eval_nj(self.nominal_state, 0.0, self._parameter_vector(rest), T)[0]
            return float(y[where]) - target

        # a stiffer spring needs its rest angle nearer the landing angle; the swing leg's
        # angle at T* rises with the rest angle, so the root is bracketed on a wide interval
        grid = np.linspace(-2.0, 2.0, 41)
        values = [miss(r) for r in grid]
        for a, b, fa, fb in zip(grid, grid[1:], values, values[1:]):
            if fa == 0:
                return float(a)
            if fa * fb < 0:
                rest = brentq(miss, a, b, xtol=1e-14, rtol=1e-14)
                break
        else:
            raise NoSpringDesign(
                f"hip_stiffness {self.parameters.hip_stiffness}: no rest angle in [-2, 2] rad "
                f"lands the swing leg at T* = {T:.4g}"
            )
        self._p = self._parameter_vector(rest)
        step = self.step(self.nominal_state)
        if step.fell or abs(step.step_time - T) > 1e-8 * T:
            raise NoSpringDesign(
                f"hip_stiffness {self.parameters.hip_stiffness}: the swing foot touches the floor "
                f"before T* (at {getattr(step, 'step_time', float('nan')):.4g}); no gait lands "
                "there first"
            )
        return float(rest)

    @property
    def swing_retraction_speed(self) -> float:
        """The swing leg's own normalized speed at the nominal heel strike, eq. (1) [-]."""
        step = self.step(self.nominal_state)
        return float(step.output("interleg_rate")) * self.nominal.step_time / self.nominal.interleg_angle

    def energy_gradient(self, v) -> np.ndarray:
        return np.array([-math.sin(v[0] - self.parameters.slope), v[1], 0.0, 0.0])

    def hip_impulse_direction(self, v) -> np.ndarray:
        """d v / d (the hip's horizontal velocity change [m/s]) at the start of a step: the
        stance leg keeps the part across it; the swing foot keeps its velocity, so the
        interleg rate changes by ``(1 - cos phi)`` times the stance leg's."""
        d_theta = -math.cos(v[0]) / math.sqrt(GRAVITY * self.parameters.leg_length)
        return np.array([0.0, d_theta, 0.0, d_theta * (1.0 - math.cos(v[2]))])


__all__ = ["NoSpringDesign", "SpringSwingParameters", "SpringSwingWalker"]
