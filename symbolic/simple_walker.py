"""The simple point-mass walker (section II-A) and Garcia's simplest walking model.

Geometry (slope frame: x along the slope in the walking direction, y along the
slope normal; stance foot at the origin; Garcia's sign convention):

* ``theta``: stance-leg angle from the slope normal, positive when the stance foot
  is ahead of the hip, so ``theta`` decreases during a step (``thetadot < 0``);
* ``phi``: interleg angle, from the stance leg to the swing leg in the same sense;
  the swing leg's angle from the normal is ``theta - phi`` and heel strike on level
  floor is ``phi = 2 theta``;
* hip ``p_h = l (-sin theta, cos theta)``, swing foot ``p_f = p_h + l (sin(theta-phi), -cos(theta-phi))``;
* gravity ``g (sin gamma, -cos gamma)``: a positive slope ``gamma`` runs downhill;
* floor height ``h`` of the landing foot, measured along the slope normal,
  positive for a step-down.

The model is dimensionless: hip mass ``M = 1``, leg length ``l = 1``, ``g = 1``;
time in ``sqrt(l/g)``, energy in ``M g l``.  ``leg_length`` [m] converts floor
heights to metres.  The feet are point masses ``m = mu M`` with ``mu -> 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from .hybrid import HybridPhase, HybridStep, NoHeelStrike
from .multibody import GRAVITY
from .push_off import PushOffPolicy, policy_energy
from .swing_leg import SwingLegTrajectory, desired_interleg_angle
from .walker import Fall, FallKind, Step, Walker

INTEGRATION_STEPS = 120
#: Heel strike counts only once the swing leg is this far ahead of the stance leg [rad].
#: A straight-legged point-foot walker brushes the floor as its legs pass each other at
#: mid-stance; like Garcia et al. we ignore that scuffing, here within this band.
SCUFFING_BAND = 0.1
#: leg lengths [m] a point-mass walker may have: from an insect's to a giraffe's; the
#: dimensionless model is the same, but floor heights in metres scale with it, and far
#: beyond these the GSN's weights leave the range of double precision
LEG_LENGTHS = (1e-3, 1e3)


# --------------------------------------------------------------------------- derivation
def hip_position(theta):
    return ca.vertcat(-ca.sin(theta), ca.cos(theta))


def swing_foot_position(theta, phi):
    beta = theta - phi
    return hip_position(theta) + ca.vertcat(ca.sin(beta), -ca.cos(beta))


def swing_foot_height(theta, phi):
    """Height of the swing foot above the stance foot, along the slope normal [l]."""
    return swing_foot_position(theta, phi)[1]


def equations_of_motion(foot_mass_ratio=0.0, hip_spring=False):
    """Lagrange's equations of the two-leg point-mass model, derived by CasADi.

    The hip mass contributes ``L_M`` and each unit foot mass ``L_m``.  In the limit
    ``mu = m/M -> 0`` the stance row keeps only ``L_M`` while the swing row, which
    ``L_M`` does not depend on, is divided by ``m``; this keeps the mass matrix
    regular, so the same expressions serve ``mu = 0`` (Garcia's model).

    ``hip_spring=True`` adds a torsional spring between the legs, ``kappa (phi - phi_rest)``
    per unit foot mass (``kappa = k / (m g l)``): it acts on the swing row, and its
    reaction on the stance row vanishes with ``mu``.

    Returns
    -------
    casadi.Function
        ``(q=[theta, phi], qd, gamma) -> qdd``, or ``(q, qd, gamma, kappa, phi_rest) -> qdd``
        with the spring.
    """
    q = ca.SX.sym("q", 2)
    qd = ca.SX.sym("qd", 2)
    qdd = ca.SX.sym("qdd", 2)
    gamma = ca.SX.sym("gamma")
    gravity = ca.vertcat(ca.sin(gamma), -ca.cos(gamma))

    def lagrange_residual(position):
        p = position(q)
        v = ca.jtimes(p, q, qd)
        lag = 0.5 * ca.dot(v, v) + ca.dot(gravity, p)
        dl_dqd = ca.gradient(lag, qd)
        ddt = ca.jtimes(dl_dqd, q, qd) + ca.jtimes(dl_dqd, qd, qdd)
        return ddt - ca.gradient(lag, q)

    hip = lagrange_residual(lambda q_: hip_position(q_[0]))
    foot = lagrange_residual(lambda q_: swing_foot_position(q_[0], q_[1]))
    if not ca.is_equal(ca.simplify(hip[1]), ca.SX(0)):
        raise AssertionError("the hip's Lagrangian must not depend on the interleg angle")
    spring = []
    swing_row = foot[1]
    if hip_spring:
        spring = [ca.SX.sym("kappa"), ca.SX.sym("phi_rest")]
        swing_row = swing_row + spring[0] * (q[1] - spring[1])
    residual = ca.vertcat(hip[0] + foot_mass_ratio * foot[0], swing_row)
    mass = ca.jacobian(residual, qdd)
    bias = ca.substitute(residual, qdd, ca.DM.zeros(2))
    names = ["q", "qd", "gamma"] + (["kappa", "phi_rest"] if hip_spring else [])
    return ca.Function("eom", [q, qd, gamma, *spring], [-ca.solve(mass, bias)], names, ["qdd"])


def heel_strike_and_push_off():
    """Heel strike followed by an impulsive push-off, from impulse-momentum balance.

    Heel strike: the swing foot becomes a pin; the hip mass receives an impulse
    along the new stance leg that removes its velocity component along that leg.
    Push-off: just after, an impulse ``P`` along the trailing leg adds the energy
    ``E`` (in ``M g l``) while the leading leg stays on the floor (its constraint
    impulse takes the component along it).  The new swing foot is infinitesimal
    and its leg massless with a free hinge, so the leg passes only axial impulse:
    the foot keeps its velocity across the leg, zero as it left the floor.

    Returns
    -------
    casadi.Function
        ``(theta-, thetadot-, phi-, E) -> (theta+, thetadot+, phi+, phidot+,
        impact_energy_loss, push_off_impulse)``.
    """
    th, thd, ph, energy = (ca.SX.sym(n) for n in ("theta", "thetadot", "phi", "E"))
    mass = 1.0
    hip = hip_position(th)
    v_minus = ca.jtimes(hip, th, thd)
    beta = th - ph  # swing-leg angle: the new stance leg
    e_lead = ca.vertcat(-ca.sin(beta), ca.cos(beta))  # new stance foot -> hip
    e_trail = ca.vertcat(-ca.sin(th), ca.cos(th))  # trailing foot -> hip
    kkt = ca.blockcat([[mass * ca.SX.eye(2), -e_lead], [e_lead.T, ca.SX(0)]])
    v_plus = ca.solve(kkt, ca.vertcat(mass * v_minus, 0))[:2]
    loss = 0.5 * mass * (ca.dot(v_minus, v_minus) - ca.dot(v_plus, v_plus))
    # hip velocity after push-off is affine in P: v_plus + P w
    w = ca.solve(kkt, ca.vertcat(e_trail, 0))[:2]
    a, b, c = ca.dot(w, w), 2 * ca.dot(v_plus, w), 2 * energy / mass
    impulse = (-b + ca.sqrt(b**2 + 4 * a * c)) / (2 * a)
    v_after = v_plus + impulse * w
    th_new = beta
    thd_new = -ca.dot(v_after, ca.vertcat(ca.cos(th_new), ca.sin(th_new)))
    swing_angle = th  # old stance leg is the new swing leg
    swing_rate = -ca.dot(v_after, ca.vertcat(ca.cos(swing_angle), ca.sin(swing_angle)))
    return ca.Function(
        "transition",
        [th, thd, ph, energy],
        [th_new, thd_new, th_new - swing_angle, thd_new - swing_rate, loss, impulse],
        ["theta", "thetadot", "phi", "E"],
        ["theta_plus", "thetadot_plus", "phi_plus", "phidot_plus", "impact_energy_loss", "push_off_impulse"],
    )


def swing_start(theta, thetadot):
    """Interleg angle and rate just after heel strike with both feet on one level (eq. 3)."""
    phi = 2 * theta
    return phi, (1 - ca.cos(phi)) * thetadot


def start_energy(theta, thetadot, gamma):
    """Mechanical energy of a start-of-step state [M g l] (feet massless)."""
    return 0.5 * thetadot**2 + np.cos(theta - gamma)


# --------------------------------------------------------------------------- hybrid phases
def _common_outputs(x, t, v, h, phi_minus, energy, phidot_minus, policy=None, swing_state=False):
    """Outputs at heel strike; ``policy = (gain, maximum, K*)`` makes the push-off energy
    depend on the kinetic energy after heel strike (:mod:`symbolic.push_off`), with
    ``energy`` its nominal value.  ``swing_state``: the next state carries the swing
    leg's interleg angle and rate too (a swing leg with dynamics of its own)."""
    transition = heel_strike_and_push_off()
    if policy is not None:
        # the heel-strike loss does not depend on the push-off: K = |v-|^2 / 2 - loss (M = l = 1)
        loss = transition(x[0], x[1], phi_minus, 0.0)[4]
        kinetic = 0.5 * x[1] ** 2 - loss
        energy = policy_energy(energy, policy[0], policy[1], policy[2], kinetic, ca.fmin, ca.fmax)
    th_p, thd_p, ph_p, phd_p, loss, impulse = transition(x[0], x[1], phi_minus, energy)
    foot = swing_foot_position(x[0], phi_minus)
    return {
        "next_state": ca.vertcat(th_p, thd_p, ph_p, phd_p) if swing_state else ca.vertcat(th_p, thd_p),
        "step_time": t,
        "impact_energy_loss": loss,
        "push_off_impulse": impulse,
        "push_off_energy": energy,
        "interleg_angle": phi_minus,
        "interleg_rate": phidot_minus,
        "stance_angle": x[0],
        "stance_rate": x[1],
        "step_length": foot[0],
    }


def _fallen(theta, gamma):
    # the hip touches the slope when the stance leg lies flat, forwards or backwards
    return ca.fabs(theta - gamma) - math.pi / 2


@lru_cache(maxsize=None)
def actuated_step_map(steps: int = INTEGRATION_STEPS) -> HybridStep:
    """Compiled step map of the walker with the prescribed swing leg.

    Parameters ``p = [gamma, E_push, T*, phi*, rate, t_knot, gain, E_max, K*]``: the
    slope, the nominal push-off energy, the swing-leg trajectory and the push-off
    policy (:class:`~symbolic.push_off.PushOffPolicy`; ``gain = 0`` is constant).
    """
    x, t, v, h = ca.SX.sym("x", 2), ca.SX.sym("t"), ca.SX.sym("v", 2), ca.SX.sym("h")
    p = ca.SX.sym("p", 9)
    gamma, energy = p[0], p[1]
    eom = equations_of_motion(0.0)
    qdd = eom(ca.vertcat(x[0], 0), ca.vertcat(x[1], 0), gamma)
    phi0, phid0 = swing_start(v[0], v[1])
    phi_d = desired_interleg_angle(t, phi0, phid0, p[2], p[3], p[4], p[5])
    phid_d = ca.jacobian(phi_d, t)
    phase = HybridPhase(
        state=x,
        time=t,
        start=v,
        floor=h,
        params=p,
        lift=v,
        flow=ca.vertcat(x[1], qdd[0]),
        guard=swing_foot_height(x[0], phi_d) + h,
        armed=-phi_d - SCUFFING_BAND,
        fallen=_fallen(x[0], gamma),
        outputs=_common_outputs(x, t, v, h, phi_d, energy, phid_d, policy=p[6:9]),
    )
    return HybridStep(phase, f"simple_actuated_{steps}", steps=steps)


@lru_cache(maxsize=None)
def passive_step_map(steps: int = INTEGRATION_STEPS) -> HybridStep:
    """Compiled step map of Garcia's simplest walking model.  Parameters ``p = [gamma]``."""
    x, t, v, h = ca.SX.sym("x", 4), ca.SX.sym("t"), ca.SX.sym("v", 2), ca.SX.sym("h")
    p = ca.SX.sym("p", 1)
    eom = equations_of_motion(0.0)
    qdd = eom(x[[0, 2]], x[[1, 3]], p[0])
    phi0, phid0 = swing_start(v[0], v[1])
    phase = HybridPhase(
        state=x,
        time=t,
        start=v,
        floor=h,
        params=p,
        lift=ca.vertcat(v[0], v[1], phi0, phid0),
        flow=ca.vertcat(x[1], qdd[0], x[3], qdd[1]),
        guard=swing_foot_height(x[0], x[2]) + h,
        armed=-x[2] - SCUFFING_BAND,
        fallen=_fallen(x[0], p[0]),
        outputs=_common_outputs(x, t, v, h, x[2], ca.SX(0.0), x[3]),
    )
    return HybridStep(phase, f"simple_passive_{steps}", steps=steps)


@lru_cache(maxsize=None)
def spring_swing_step_map(steps: int = INTEGRATION_STEPS) -> HybridStep:
    """Compiled step map of the walker whose swing leg swings freely on a hip spring.

    State ``v = (theta, thetadot, phi, phidot)`` just after push-off; parameters
    ``p = [gamma, E_push, kappa, phi_rest, gain, E_max, K*]``.
    """
    x, t, v, h = ca.SX.sym("x", 4), ca.SX.sym("t"), ca.SX.sym("v", 4), ca.SX.sym("h")
    p = ca.SX.sym("p", 7)
    eom = equations_of_motion(0.0, hip_spring=True)
    qdd = eom(x[[0, 2]], x[[1, 3]], p[0], p[2], p[3])
    phase = HybridPhase(
        state=x,
        time=t,
        start=v,
        floor=h,
        params=p,
        lift=v,
        flow=ca.vertcat(x[1], qdd[0], x[3], qdd[1]),
        guard=swing_foot_height(x[0], x[2]) + h,
        armed=-x[2] - SCUFFING_BAND,
        fallen=_fallen(x[0], p[0]),
        outputs=_common_outputs(x, t, v, h, x[2], p[1], x[3], policy=p[4:7], swing_state=True),
    )
    return HybridStep(phase, f"simple_spring_{steps}", steps=steps)


# --------------------------------------------------------------------------- walkers
def _check_range(name, value, low, high, low_open=True, high_open=True):
    ok_low = value > low if low_open else value >= low
    ok_high = value < high if high_open else value <= high
    if not (isinstance(value, (int, float)) and math.isfinite(value) and ok_low and ok_high):
        lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
        raise ValueError(f"{name} must lie in {lo}{low}, {high}{hi}, got {value!r}")


@dataclass(frozen=True)
class SimpleWalkerParameters:
    """Parameters of the simple point-mass walker with a prescribed swing leg.

    Attributes
    ----------
    retraction_speed : float
        Normalized retraction speed ``phibar`` of eq. (1) [-]; negative retracts.
    step_length : float
        Nominal step length [leg lengths] (0.54 in the paper).
    froude : float
        Nominal Froude number ``v / sqrt(g l)`` [-] (0.16); with the step length it
        sets the nominal step time ``T* = step_length / froude`` [sqrt(l/g)].
    slope : float
        Floor slope ``gamma`` [rad], positive downhill; 0 is level floor.
    leg_length : float
        Leg length [m] used only to express floor heights in metres.
    knot_fraction : float
        Start of the final straight line of the swing trajectory [fraction of T*].
    push_off_gain : float
        The push-off policy's gain [-]: energy added per unit of kinetic-energy
        deficit after heel strike (0: the paper's constant push-off).
    push_off_maximum : float or None
        The push-off policy's largest energy [M g l]; None for no limit.
    """

    retraction_speed: float = -0.35
    step_length: float = 0.54
    froude: float = 0.16
    slope: float = 0.0
    leg_length: float = 1.0
    knot_fraction: float = 0.8
    push_off_gain: float = 0.0
    push_off_maximum: float | None = None

    def __post_init__(self):
        _check_range("step_length", self.step_length, 0.0, 2.0)
        _check_range("froude", self.froude, 0.0, math.inf)
        _check_range("leg_length", self.leg_length, *LEG_LENGTHS, low_open=False, high_open=False)
        _check_range("slope", self.slope, -0.5, 0.5)
        _check_range("knot_fraction", self.knot_fraction, 0.0, 1.0)
        _check_range("retraction_speed", self.retraction_speed, -math.inf, math.inf)
        PushOffPolicy(self.push_off_gain, self.push_off_maximum)  # checks the policy fields

    @property
    def push_off(self) -> PushOffPolicy:
        """The push-off policy of these parameters."""
        return PushOffPolicy(self.push_off_gain, self.push_off_maximum)

    @property
    def step_time(self) -> float:
        """Nominal step time ``T*`` [sqrt(l/g)]."""
        return self.step_length / self.froude


@dataclass(frozen=True)
class NominalGait:
    """The designed limit cycle: the same for every retraction speed."""

    step_time: float  #: [sqrt(l/g)]
    step_length: float  #: [l]
    fixed_point: np.ndarray  #: (theta+, thetadot+) [rad, rad/sqrt(l/g)]
    interleg_angle: float  #: phi* at heel strike [rad]
    push_off_energy: float  #: E_push [M g l]
    kinetic_energy: float = 0.0  #: K* just after heel strike, before push-off [M g l]


class _PointMassWalker(Walker):
    """Shared step evaluation and energy of the point-mass walkers."""

    state_names = ("theta", "thetadot")
    disturbance_names = ("floor_height", "hip_impulse")
    state_units = ("rad", "rad per sqrt(l/g)")
    #: weight M g in model units (M = g = 1): energy added per unit of floor step-down
    weight = 1.0
    #: the step map's parameters, in the order of :attr:`map_parameters`
    map_parameter_names: tuple = ()

    def __getstate__(self):  # compiled code is rebuilt in the receiving process
        return {"parameters": self.parameters}

    def __setstate__(self, state):
        self.__init__(state["parameters"])

    @property
    def length_unit(self) -> float:
        """Metres per model length unit (the leg length)."""
        return self.parameters.leg_length

    def energy(self, v) -> float:
        return float(start_energy(v[0], v[1], self.parameters.slope))

    @property
    def step_map(self) -> HybridStep:
        """The compiled step map ``(v, h, p, T guess) -> outputs`` (for its derivatives,
        :func:`symbolic.sensitivity.sensitivity_of`); ``p`` is :attr:`map_parameters`."""
        return self._map

    @property
    def map_parameters(self) -> np.ndarray:
        """The step map's parameters of this walker (a copy), named by :attr:`map_parameter_names`."""
        return self._p.copy()

    def map_parameter_index(self, name: str) -> int:
        """Where the step map's parameter ``name`` sits in :attr:`map_parameters`."""
        try:
            return self.map_parameter_names.index(name)
        except ValueError:
            raise KeyError(
                f"the {self.name} walker's step map has no parameter {name!r}; its parameters: "
                + ", ".join(self.map_parameter_names)
            ) from None

    def hip_impulse_direction(self, v) -> np.ndarray:
        """d v / d (the hip's horizontal velocity change [m/s]) at the start of a step.

        The stance leg is rigid and its foot pinned, so it takes the part of the jump
        along the leg; the hip keeps the part across it, ``-cos(theta)`` per unit of
        forward velocity in model units (sqrt(g l), with g = 9.81 m/s^2)."""
        return np.array([0.0, -math.cos(v[0]) / math.sqrt(GRAVITY * self.parameters.leg_length)])

    def energy_gradient(self, v) -> np.ndarray:
        return np.array([-math.sin(v[0] - self.parameters.slope), v[1]])

    def _evaluate(self, v, h, jacobian):
        v = np.asarray(v, dtype=float)
        n = len(self.state_names)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise ValueError(f"state must be {n} finite numbers ({', '.join(self.state_names)}), got {v!r}")
        if not math.isfinite(h):
            raise ValueError(f"floor_height must be finite, got {h!r}")
        gamma = self.parameters.slope
        if v[1] >= 0:
            return Fall(FallKind.BACKWARD, "the stance leg starts the step rotating backwards", 0.0)
        # 0.5 v1^2 + cos(v0 - gamma) <= 1, written so that a huge rate cannot overflow
        if v[0] > gamma and abs(v[1]) <= math.sqrt(2.0 * (1.0 - math.cos(v[0] - gamma))):
            return Fall(FallKind.BACKWARD, "the stance leg does not have the energy to pass vertical", 0.0)
        try:
            raw = self._map.evaluate(v, h, self._p, self._time_guess, jacobian)
        except NoHeelStrike as exc:
            return Fall(FallKind.FORWARD, exc.reason, exc.time)
        index, y = self._map.output_index, raw.outputs
        return Step(
            next_state=y[index["next_state"]],
            step_time=raw.step_time,
            impact_energy_loss=float(y[index["impact_energy_loss"]][0]),
            values=y,
            index=index,
            jacobian=raw.jacobian,
        )

    def step(self, state, floor_height: float = 0.0, jacobian: bool = False):
        """One step from ``state`` over a floor ``floor_height`` lower [l] -> Step or Fall."""
        return self._evaluate(state, float(floor_height), jacobian)


class SimpleWalker(_PointMassWalker):
    """Garcia's point-mass walker with a prescribed swing leg and impulsive push-off.

    The nominal gait (step length, step time) is designed first; the push-off
    energy follows from it, and the swing-leg line passes through the nominal
    heel-strike point, so the nominal gait is shared by all retraction speeds.
    """

    name = "simple"
    map_parameter_names = (
        "slope",
        "push_off_energy",  # E0 [M g l]
        "nominal_step_time",  # T*
        "nominal_interleg_angle",  # phi*
        "retraction_rate",  # the swing line's slope [rad per sqrt(l/g)]
        "knot_time",  # the spline's knot
        "push_off_gain",
        "push_off_limit",
        "nominal_kinetic_energy",  # K* [M g l]
    )

    def __init__(self, parameters: SimpleWalkerParameters | None = None, **changes):
        parameters = parameters or SimpleWalkerParameters()
        self.parameters = replace(parameters, **changes) if changes else parameters
        self._map = actuated_step_map()
        self.nominal = self._design_nominal_gait()
        self.trajectory = SwingLegTrajectory(
            self.nominal.step_time,
            self.nominal.interleg_angle,
            self.parameters.retraction_speed,
            self.parameters.knot_fraction,
        )
        self.push_off = self.parameters.push_off
        if self.push_off.limit < self.nominal.push_off_energy:
            raise ValueError(
                f"push_off_maximum {self.push_off.maximum} is below the nominal gait's push-off energy "
                f"{self.nominal.push_off_energy:.6g} M g l"
            )
        self._p = np.array(
            [
                self.parameters.slope,
                self.nominal.push_off_energy,
                *self.trajectory.parameters(),
                self.push_off.gain,
                self.push_off.limit,
                self.nominal.kinetic_energy,
            ]
        )
        self._time_guess = self.nominal.step_time

    @property
    def nominal_state(self):
        return self.nominal.fixed_point.copy()

    @property
    def nominal_step_time(self):
        return self.nominal.step_time

    def _design_nominal_gait(self) -> NominalGait:
        par = self.parameters
        theta = math.asin(par.step_length / 2)
        T, gamma = par.step_time, par.slope
        phi_star = -2 * theta
        # the guard at T* does not depend on the retraction speed or push-off
        p0 = np.array([gamma, 0.0, T, phi_star, 0.0, par.knot_fraction * T, 0.0, 1.0, 0.0])
        where = self._map.output_slice("stance_angle").start

        self.nominal_design_evaluations = 0  #: step maps the design took

        def miss(rate):
            # stance angle at T* beyond the mirror of the start: monotonic in the initial rate
            self.nominal_design_evaluations += 1
            return self._map._eval_nj(np.array([theta, rate]), 0.0, p0, T)[0][where] + theta

        slowest = -math.sqrt(max(2 * (1 - math.cos(theta - gamma)), 0.0)) - 1e-9
        try:
            rate = brentq(miss, -20.0, slowest, xtol=1e-15, rtol=1e-15, maxiter=200)
        except ValueError:
            raise ValueError(
                f"no stance motion covers step length {par.step_length} in step time {T:.4g}; "
                "choose a larger Froude number"
            ) from None
        _check_compressive_stance(par, theta, rate)
        try:
            raw = self._map.evaluate(np.array([theta, rate]), 0.0, p0, T, jacobian=False)
        except NoHeelStrike as exc:
            raise ValueError(
                f"no nominal gait of step length {par.step_length} in step time {T:.4g}: {exc.reason}"
            ) from None
        at_strike = raw.outputs[self._map.output_slice("stance_rate")][0]
        after = heel_strike_and_push_off()(-theta, at_strike, phi_star, 0.0)
        energy = 0.5 * (rate**2 - float(after[1]) ** 2)
        if energy < 0:
            raise ValueError(f"slope {gamma} gives more energy than this gait loses; push-off would be negative")
        return NominalGait(T, par.step_length, np.array([theta, rate]), phi_star, energy, 0.5 * float(after[1]) ** 2)


def _check_compressive_stance(par, theta, rate):
    """Refuse a nominal stance in which the rigid stance leg would have to pull the hip down.

    The leg's force along itself is ``M (g cos(theta - gamma) - l thetadot^2)``: a point
    foot on the floor can only push, so ``thetadot^2 <= cos(theta - gamma)`` (model units)
    must hold over the whole step.  The stance conserves ``thetadot^2 / 2 + cos(theta - gamma)``,
    so the margin is smallest where ``cos`` is: at the step's start or its end, ``+-theta``."""
    energy = 0.5 * rate**2 + math.cos(theta - par.slope)
    lowest = min(math.cos(theta - par.slope), math.cos(-theta - par.slope))
    if 2 * (energy - lowest) > lowest:
        raise ValueError(
            f"froude {par.froude:g} with step length {par.step_length:g} has no walking gait: the "
            f"stance leg would have to pull on the floor (thetadot^2 = {2 * (energy - lowest):.3g} "
            f"> cos theta = {lowest:.3g}); choose a smaller Froude number"
        )


@dataclass(frozen=True)
class PassiveWalkerParameters:
    """Garcia et al.'s simplest walking model: passive swing leg, no push-off.

    Attributes
    ----------
    slope : float
        Slope ``gamma`` [rad] (0.009 for the published gait).
    leg_length : float
        Leg length [m], for floor heights in metres.
    """

    slope: float = 0.009
    leg_length: float = 1.0

    def __post_init__(self):
        _check_range("slope", self.slope, 0.0, 0.5)
        _check_range("leg_length", self.leg_length, *LEG_LENGTHS, low_open=False, high_open=False)


class PassiveWalker(_PointMassWalker):
    """Garcia's simplest walking model; it has several gaits, found by :func:`passive_gaits`."""

    name = "passive"
    map_parameter_names = ("slope",)

    def __init__(self, parameters: PassiveWalkerParameters | None = None, **changes):
        parameters = parameters or PassiveWalkerParameters()
        self.parameters = replace(parameters, **changes) if changes else parameters
        self._map = passive_step_map()
        self._p = np.array([self.parameters.slope])
        # Garcia's long-period gait scales as gamma**(1/3) with a step time near 3.8
        self._time_guess = 3.8
        self.nominal_step_time = 3.8
        c = self.parameters.slope ** (1 / 3)
        self.nominal_state = np.array([0.943 * c, -0.943 * c])

    def with_time_guess(self, step_time: float) -> "PassiveWalker":
        """A copy whose event search starts from ``step_time`` (the gait of interest)."""
        other = PassiveWalker(self.parameters)
        other._time_guess = step_time
        other.nominal_step_time = step_time
        return other


def passive_gaits(parameters: PassiveWalkerParameters | None = None):
    """All period-one gaits of Garcia's model found from a grid of Newton starts.

    Returns ``[(walker, FixedPoint), ...]`` sorted by step time, longest first (so the
    long-period gait comes before the short-period one).  Each walker's event search
    starts from its own gait's step time.
    """
    from .fixed_point import FixedPointNotFound, fixed_point

    base = PassiveWalker(parameters)
    c = base.parameters.slope ** (1 / 3)
    found = []
    for time_guess in (math.pi, 3.8):
        walker = base.with_time_guess(time_guess)
        for theta in c * np.linspace(0.5, 1.6, 6):
            for ratio in (0.8, 1.0, 1.2):
                try:
                    fp = fixed_point(walker, [theta, -ratio * theta])
                except FixedPointNotFound:
                    continue
                if fp.state[0] <= base.parameters.slope:
                    continue
                if all(np.max(np.abs(fp.state - other.state)) > 1e-7 for _, other in found):
                    gait_walker = base.with_time_guess(fp.step_time)
                    found.append((gait_walker, fixed_point(gait_walker, fp.state)))
    return sorted(found, key=lambda pair: -pair[1].step_time)
