"""A calibrated Gait Sensitivity Norm: every failure mode, thresholds from the nonlinear walker.

The paper's GSN (section V) weights one indicator, the step time, by an assumed failure
deviation (0.2 T*), and combines indicators as a root sum of squares.  Once the push-off
depends on the state (:mod:`symbolic.push_off`) that stops predicting the actual
rejection: the falls that limit such designs are energy-deficit falls after step-ups and
energy-surplus falls after the push-off has hit its lower bound (it cannot take energy
out), and the linear step time hardly moves for either (docs/calibrated_gsn.md).

**Failure modes.**  A :class:`FailureMode` is a gait indicator ``g`` (a scalar output
of the step, linear in the step-to-step system), the side on which it fails (``side =
+1``: a fall when ``g`` rises above ``+tau``; ``-1``: below ``-tau``) and the single
floor step that drives it there (``disturbance = +1`` a step-down, ``-1`` a step-up).
The indicators (:data:`INDICATORS`) are functions of the named outputs of the step map:

* ``step_time`` [sqrt(l/g)]: the step's duration;
* ``kinetic_energy`` [M g l]: the kinetic energy just after heel strike, before the
  push-off, ``K = thetadot-^2/2 - impact loss``; the push-off policy's input, so a
  surplus ``dK > E0 / gain`` is a push-off at its lower bound;
* ``push_off_energy`` [M g l]: the push-off itself;
* ``mid_stance_margin`` [M g l]: the next step's energy above what the stance leg needs
  to pass vertical, ``thetadot+^2/2 + cos(theta+ - gamma) - 1`` (0: a backward fall).

The default modes (:data:`DEFAULT_MODES`) are those the validation kept: **forward**,
an energy surplus after heel strike (``kinetic_energy``, above), calibrated on
step-downs; and **backward**, the mid-stance margin (below), calibrated on step-ups with
the ``weaker_side`` rule (next paragraph).

The realistic walker's modes (:data:`REALISTIC_MODES`) are the step time on both sides: it
falls forward after single floor steps of either sign, in the step after the disturbed one,
which a step-down shortens and a step-up lengthens (:func:`default_modes` picks a walker's).

**Calibration** (:func:`calibrate`).  From the fixed point the nonlinear walker takes one
floor step ``h`` and then walks ``steps`` (40) steps on flat floor.  Bisection finds the
smallest ``|h|`` of each sign at which it falls (to ``resolution`` = 1 um).  A mode's
threshold is the largest deviation, on its failing side, that the linear step-to-step
system predicts for its indicator in that critical trial:

    tau = |h_crit| * max_k ( side * disturbance * r_k ),   r_0 = D, r_k = C A^(k-1) B

(``r`` is the indicator's impulse response per metre of floor).  So tau is the smallest
deviation of the indicator, as the linear system sees it, at which a single-disturbance
trial falls: the nonlinear walker's own failure threshold, in the units the norm uses.
A mode whose indicator never moves to its failing side, or whose walker survives
``largest`` (0.1 m), gets ``tau = inf`` (it cannot fail).  The ``weaker_side`` rule
(the backward mode) takes that threshold only where the walker's critical step-up is no
larger than its critical step-down.  Elsewhere the critical step-up is far beyond what a
floor of that rejection produces, and its fall takes a route the linear margin does not
see (the push-off's rebound).  There the threshold is the margin's own zero, ``m*``,
the step map's backward-fall test, or the floor-step value if the walker shows it
survives more.

**The norm** (:func:`calibrated_norm`).  With the thresholds as output weights, channel
``i`` of the weighted system ``(A, B, C_i / tau_i, D_i / tau_i)`` has the H2 norm
``n_i`` [1/m] (python-control: the stationary standard deviation of ``g_i / tau_i`` per
metre of white floor noise, from the Lyapunov solution ``P = A P A^T + B B^T``) and the
lag-one correlation ``rho_i = (c_i A P c_i^T + c_i B d_i^T) / n_i^2`` (:func:`lag_correlations`).
On a floor of standard deviation ``sigma`` each mode fails in a step with probability
``q(u_i, rho_i)``, ``u_i = 1 / (sigma n_i)`` (:func:`step_failure`).  The walker falls the first
time an indicator passes its threshold, so a step fails when its indicator passes the
threshold given that the steps before had not.  Given the two steps before
(``passage="first-two"``, the default, :data:`DEFAULT_PASSAGE`),
``q = P(g_k > tau | g_{k-1} <= tau, g_{k-2} <= tau)``, a one-dimensional integral over the
middle step with the correlation two steps apart ``rho2_i`` (:func:`two_step_passage`); given
the step before only (``passage="first"``), ``q = P(g_k > tau | g_{k-1} <= tau) = 2 T(u, a) /
Phi(u)`` with Owen's T and ``a = sqrt((1 - rho) / (1 + rho))``.  For an indicator that is
uncorrelated from step to step both are ``Phi(-u)``, the one-sided Gaussian exceedance
(``passage="exceedance"``, the norm's first definition).  An indicator carried by a slow mode
stays past its threshold for several steps of an excursion, and one that alternates (a flip
mode, ``rho`` near -1) passes it every other step; the exceedance counts every such step as a
fall, the pair the alternating ones still, the triple neither.  Modes are
disjoint events at the small probabilities that matter, so a step fails with probability
``p(sigma) = sum_i q(u_i, rho_i, rho2_i)``.  The trials' criterion (:mod:`linsys.rejection`) fixes the
per-step failure probability ``p*`` the actual rejection allows (:func:`failure_probability`):
under the project's per-step reading, the default, the walker restarts after each fall and
``p*`` is the share of falling steps itself, 0.025; under mean-fraction a constant ``p`` leaves
a mean completed fraction ``F(p) = (1 - p)(1 - (1 - p)^N) / (N p)`` of ``N`` steps, and
``F = 0.975`` gives ``p* = 6.28e-4`` for N = 80.  The predicted rejection is
the size ``2 sigma`` at which ``p(sigma) = p*``, and the **calibrated norm** is its reciprocal
``Gamma = 1 / (2 sigma)`` [1/m]: ``1000 / Gamma`` is the prediction in mm, as ``1/GSN`` is
the paper's.  With one uncorrelated mode, ``Gamma = z* n / 2`` (``z* = Phi^-1(1 - p*)``): a
weighted H2 norm, exact; with several it is a soft maximum over the modes (not their root sum
of squares, which would count one fall several times), dominated by the mode closest to
failing.

**Gradient** (:func:`calibrated_norm_gradient`).  ``p(sigma; n, rho) = p*`` defines sigma;
with ``du_i = -u_i (dsigma / sigma + dn_i / n_i)``,
``dsigma = sigma (sum_i q_u u_i dn_i / n_i - sum_i q_rho drho_i) / (-sum_i q_u u_i)``, where
``q_u`` and ``q_rho`` are the partial derivatives of ``q`` (closed forms in Owen's T; for the
first-two passage those of its quadrature, with a term in ``drho2_i`` too), and
``dn_i`` and ``drho_i`` come from ``dP``, the derivative of the Lyapunov equation
(``dP = A dP A^T + dA P A^T + A P dA^T + dB B^T + B dB^T``, one solve per parameter).  The
thresholds are held at their calibration; :func:`linsys.optimize.optimize_calibrated` recalibrates at
each optimum and optimizes again until the thresholds settle.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import control
import numpy as np
from scipy.optimize import brentq
from scipy.special import owens_t
from scipy.stats import norm as gaussian

from .gait_sensitivity import UnstableGait
from .rejection import DEFAULT_CRITERION, TARGET_FRACTION, walk

#: how a step's failure is read from its indicator (:func:`step_failure`): the walker falls the
#: first time the indicator passes its threshold, ``first-two``: the step passes it and the two
#: steps before did not, ``first``: the step before did not; ``exceedance``: every step past the
#: threshold is a fall, independent of the steps before (the norm's first definition)
PASSAGES = ("first-two", "first", "exceedance")
#: the norm's reading: the first passage given the two steps before, which alone keeps every
#: design of the validation set and of the 48 held-out ones inside 0.7 to 1.4 of its walked
#: rejection under the project's criterion (docs/calibrated_gsn.md, "A fall is a first passage")
DEFAULT_PASSAGE = "first-two"
#: steps of a random-floor trial, as in the paper's actual rejection
TRIAL_STEPS = 80
#: steps a single-disturbance calibration trial walks after its floor step
CALIBRATION_STEPS = 40
#: the largest single floor step tried [m]; no fall up to it: the mode cannot fail
LARGEST_STEP = 0.1
#: the critical floor step is located to this [m]
RESOLUTION = 1e-6


class NormUnreachable(ValueError):
    """The modes cannot fail as often as the criterion's ``p*`` at any floor size: the linear
    system predicts no finite rejection (no active mode, or a first passage so correlated from
    step to step that even the zero level is passed less often than ``p*``)."""


class NotCalibrated(ValueError):
    """A failure mode whose indicator this walker's steps do not give."""


# --------------------------------------------------------------------------- indicators
def _scalar(name):
    """An indicator that is one named output of the step."""

    def f(y, index, gamma):
        i = index[name].start
        grad = np.zeros(len(y))
        grad[i] = 1.0
        return float(y[i]), grad, np.zeros((len(y), len(y)))

    return f


def _kinetic_energy(y, index, gamma):
    """``K = thetadot-^2 / 2 - impact loss`` (M = l = 1)."""
    r, loss = index["stance_rate"].start, index["impact_energy_loss"].start
    grad = np.zeros(len(y))
    hess = np.zeros((len(y), len(y)))
    grad[r], grad[loss], hess[r, r] = y[r], -1.0, 1.0
    return float(0.5 * y[r] ** 2 - y[loss]), grad, hess


def _mid_stance_margin(y, index, gamma):
    """The next state's energy above the stance leg's at vertical, at rest (M g l)."""
    th, thd = index["next_state"].start, index["next_state"].start + 1
    grad = np.zeros(len(y))
    hess = np.zeros((len(y), len(y)))
    grad[th], grad[thd] = -math.sin(y[th] - gamma), y[thd]
    hess[th, th], hess[thd, thd] = -math.cos(y[th] - gamma), 1.0
    return float(0.5 * y[thd] ** 2 + math.cos(y[th] - gamma) - 1.0), grad, hess


#: name -> (function of the step's outputs: value, gradient and Hessian over them; unit)
INDICATORS = {
    "step_time": (_scalar("step_time"), "model time"),
    "kinetic_energy": (_kinetic_energy, "M g l"),
    "push_off_energy": (_scalar("push_off_energy"), "M g l"),
    "mid_stance_margin": (_mid_stance_margin, "M g l"),
    "step_length": (_scalar("step_length"), "m"),
    "interleg_angle": (_scalar("interleg_angle"), "rad"),
}
#: the step outputs each indicator reads
INDICATOR_OUTPUTS = {
    "step_time": ("step_time",),
    "kinetic_energy": ("stance_rate", "impact_energy_loss"),
    "push_off_energy": ("push_off_energy",),
    "mid_stance_margin": ("next_state",),
    "step_length": ("step_length",),
    "interleg_angle": ("interleg_angle",),
}
#: indicators whose formula is the simple walker's (unit mass and leg, the state (theta,
#: thetadot) on a slope): they need its state and its slope
SIMPLE_WALKER_INDICATORS = ("kinetic_energy", "mid_stance_margin")
SIMPLE_WALKER_STATE = ("theta", "thetadot")


@dataclass(frozen=True)
class FailureMode:
    """A way to fall: an indicator, its failing side and the floor step that provokes it.

    Attributes
    ----------
    name : str
        ``"forward"``, ``"backward"``, ...
    indicator : str
        One of :data:`INDICATORS`.
    side : int
        +1: a fall when the indicator rises above ``+threshold``; -1: below ``-threshold``.
    disturbance : int
        +1: calibrated on step-downs; -1: on step-ups.
    rule : str
        ``"floor_step"``: the threshold from the critical single floor step (the module
        docstring); ``"zero"``: the indicator's own zero, ``tau = |nominal|`` (the
        mid-stance margin: the step map's backward-fall test is the margin reaching 0);
        ``"weaker_side"``: the floor-step threshold if this mode's side is the walker's
        weaker one (its critical floor step is no larger than the other sign's), else the
        larger of the floor-step threshold and the indicator's zero (module docstring).
    """

    name: str
    indicator: str
    side: int
    disturbance: int
    rule: str = "floor_step"

    def __post_init__(self):
        if self.indicator not in INDICATORS:
            raise ValueError(f"unknown indicator {self.indicator!r}; choose from {', '.join(INDICATORS)}")
        if self.side not in (-1, 1) or self.disturbance not in (-1, 1):
            raise ValueError(f"side and disturbance of mode {self.name!r} must be +1 or -1")
        if self.rule not in RULES:
            raise ValueError(
                f"threshold rule of mode {self.name!r} must be one of {', '.join(RULES)}, got {self.rule!r}"
            )


RULES = ("floor_step", "zero", "weaker_side")
DEFAULT_MODES = (
    FailureMode("forward", "kinetic_energy", +1, +1),  # a surplus the push-off cannot remove
    FailureMode("backward", "mid_stance_margin", -1, -1, "weaker_side"),  # too little energy to pass vertical
)
#: the other candidates the validation compared (docs/calibrated_gsn.md)
CANDIDATE_MODES = DEFAULT_MODES + (
    FailureMode("forward_step_time", "step_time", -1, +1),
    FailureMode("push_off_bound", "push_off_energy", -1, +1),
    FailureMode("backward_margin_floor_step", "mid_stance_margin", -1, -1),
    FailureMode("backward_margin_zero", "mid_stance_margin", -1, -1, "zero"),
    FailureMode("backward_step_time", "step_time", +1, -1),
)
#: the realistic walker's failure modes: it falls forward after single floor steps of either
#: sign (about 5 mm at every retraction speed), through the step after the disturbed one, which
#: a step-down shortens and a step-up lengthens by some 45 ms per mm (docs/calibrated_gsn.md)
REALISTIC_MODES = (
    FailureMode("short_step_after_step_down", "step_time", -1, +1),
    FailureMode("long_step_after_step_up", "step_time", +1, -1),
)
MODES_BY_NAME = {m.name: m for m in CANDIDATE_MODES + REALISTIC_MODES}


def model_modes(model: str) -> tuple:
    """The failure modes the validation chose for the walker model called ``model``."""
    return REALISTIC_MODES if model == "realistic" else DEFAULT_MODES


def default_modes(walker) -> tuple:
    """The failure modes the validation chose for this walker's model."""
    return model_modes(walker.name)


def parse_modes(text: str) -> tuple:
    """``"forward,backward_margin_zero"`` -> FailureModes by name (:data:`CANDIDATE_MODES`)."""
    out = []
    for name in filter(None, (s.strip() for s in text.split(","))):
        if name not in MODES_BY_NAME:
            raise ValueError(f"unknown failure mode {name!r}; choose from {', '.join(MODES_BY_NAME)}")
        out.append(MODES_BY_NAME[name])
    if not out:
        raise ValueError(f"no failure mode in {text!r}")
    return tuple(out)


def _check_walker(walker, fixed_point, modes) -> tuple:
    """``(index of the step's outputs, slope)`` when every mode's indicator can be read from
    this walker's steps, else :class:`NotCalibrated` naming what is missing."""
    index = fixed_point.step.index
    name = walker.name
    for mode in modes:
        missing = [o for o in INDICATOR_OUTPUTS[mode.indicator] if o not in index]
        simple_only = mode.indicator in SIMPLE_WALKER_INDICATORS
        if missing or (simple_only and tuple(walker.state_names) != SIMPLE_WALKER_STATE):
            raise NotCalibrated(
                f"failure mode {mode.name!r} cannot be read from the {name} walker's steps: its "
                f"indicator {mode.indicator!r} needs "
                + (f"the step outputs {', '.join(missing)}" if missing else "the simple walker's state and slope")
                + f"; this walker's modes are {', '.join(m.name for m in default_modes(walker))}"
            )
    needs_slope = any(m.indicator in SIMPLE_WALKER_INDICATORS for m in modes)
    return index, (walker.parameters.slope if needs_slope else 0.0)


def indicator_rows(y, J, index, gamma, names) -> np.ndarray:
    """Each indicator's Jacobian row ``grad f(y) . J`` (rows of ``J``: the step's outputs)."""
    return np.vstack([INDICATORS[n][0](y, index, gamma)[1] @ J for n in names])


def indicator_values(y, index, gamma, names) -> np.ndarray:
    return np.array([INDICATORS[n][0](y, index, gamma)[0] for n in names])


@dataclass(frozen=True)
class ModeSystem:
    """The step-to-step system with one output per mode (unweighted): floor height in metres.

    ``A (2, 2)``, ``B (2, 1)`` per metre, ``C (m, 2)``, ``D (m, 1)`` per metre, each row
    the mode's indicator in its own unit; ``nominal``: the indicators' nominal values."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    modes: tuple
    nominal: np.ndarray

    def impulse_response(self, steps: int = CALIBRATION_STEPS) -> np.ndarray:
        """``(m, steps + 1)``: each indicator's response to 1 m of floor step (eq. 6)."""
        out = [self.D[:, 0]]
        x = self.B[:, 0].copy()
        for _ in range(steps):
            out.append(self.C @ x)
            x = self.A @ x
        return np.array(out).T

    def weighted(self, thresholds) -> tuple:
        w = 1.0 / np.asarray(thresholds, dtype=float)
        return self.A, self.B, self.C * w[:, None], self.D * w[:, None]

    def statespace(self, thresholds) -> control.StateSpace:
        """python-control system whose outputs are each indicator over its threshold."""
        return control.ss(*self.weighted(thresholds), dt=True)


def mode_system(walker, fixed_point, modes=None) -> ModeSystem:
    """:class:`ModeSystem` of ``walker`` at ``fixed_point`` (``modes``: default
    :func:`default_modes`)."""
    modes = default_modes(walker) if modes is None else tuple(modes)
    index, gamma = _check_walker(walker, fixed_point, modes)
    step = fixed_point.step
    names = [m.indicator for m in modes]
    rows = indicator_rows(step.values, step.jacobian, index, gamma, names)
    nxt = step.jacobian[index["next_state"]]
    L = walker.length_unit
    return ModeSystem(
        A=nxt[:, :-1].copy(),
        B=nxt[:, -1:] / L,
        C=rows[:, :-1],
        D=rows[:, -1:] / L,
        modes=tuple(modes),
        nominal=indicator_values(step.values, index, gamma, names),
    )


# --------------------------------------------------------------------------- calibration
def single_disturbance_trial(walker, start, floor_step: float, steps: int = CALIBRATION_STEPS):
    """One floor step ``floor_step`` [model length] from ``start``, then flat floor:
    ``(steps completed, the Fall or None)``, walked as the random-floor trials walk
    (:func:`linsys.rejection.walk`: the seven-link walker carries its full state)."""
    heights = np.zeros(steps)
    heights[0] = floor_step
    return walk(walker, start, heights)


def critical_floor_step(
    walker,
    start,
    sign: int,
    steps: int = CALIBRATION_STEPS,
    largest: float = LARGEST_STEP,
    resolution: float = RESOLUTION,
) -> dict:
    """The smallest single floor step of ``sign`` [m] (+1 down, -1 up) that makes the walker fall.

    Returns ``{"floor_step_m", "fall_kind", "fall_step"}`` (``floor_step_m`` None when it
    survives ``largest``)."""
    L = walker.length_unit
    hi = sign * largest
    done, fall = single_disturbance_trial(walker, start, hi / L, steps)
    if fall is None:
        return {"floor_step_m": None, "fall_kind": None, "fall_step": None}
    lo = 0.0
    while abs(hi - lo) > resolution:  # the walker copes at lo and falls at hi
        mid = 0.5 * (lo + hi)
        if single_disturbance_trial(walker, start, mid / L, steps)[1] is None:
            lo = mid
        else:
            hi = mid
    done, fall = single_disturbance_trial(walker, start, hi / L, steps)
    return {"floor_step_m": float(hi), "fall_kind": fall.kind.value, "fall_step": int(done)}


@dataclass(frozen=True)
class Calibration:
    """Thresholds of the failure modes of one design, and how each was found.

    Attributes
    ----------
    modes : tuple of FailureMode
    thresholds : ndarray
        Per mode, the indicator deviation at which the walker falls [the indicator's unit].
    relative : ndarray
        The thresholds over the indicators' nominal values.
    critical : dict
        Per disturbance sign (``"down"``, ``"up"``): the critical floor step [m], the fall's
        kind and the step it happened in.
    peaks : ndarray
        Per mode, the largest failing-side impulse response per metre of floor step.
    steps : int
        Steps of a calibration trial.
    """

    modes: tuple
    thresholds: np.ndarray
    relative: np.ndarray
    critical: dict
    peaks: np.ndarray
    steps: int = CALIBRATION_STEPS

    def as_dict(self) -> dict:
        return {
            "modes": [asdict(m) for m in self.modes],
            "thresholds": [float(t) for t in self.thresholds],
            "relative": [float(t) for t in self.relative],
            "critical": self.critical,
            "peaks": [float(p) for p in self.peaks],
            "steps": self.steps,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Calibration":
        return cls(
            modes=tuple(FailureMode(**m) for m in d["modes"]),
            thresholds=np.array(d["thresholds"], float),
            relative=np.array(d["relative"], float),
            critical=d["critical"],
            peaks=np.array(d["peaks"], float),
            steps=d.get("steps", CALIBRATION_STEPS),
        )


def calibrate(
    walker,
    fixed_point,
    modes=None,
    steps: int = CALIBRATION_STEPS,
    largest: float = LARGEST_STEP,
    resolution: float = RESOLUTION,
) -> Calibration:
    """Each mode's threshold from single-disturbance trials of the nonlinear walker (module
    docstring); ``modes`` default :func:`default_modes`."""
    modes = default_modes(walker) if modes is None else tuple(modes)
    system = mode_system(walker, fixed_point, modes)
    response = system.impulse_response(steps)
    critical = {}
    both = any(m.rule == "weaker_side" for m in modes)
    for sign, label in ((1, "down"), (-1, "up")):
        if both or any(m.disturbance == sign for m in modes):
            critical[label] = critical_floor_step(walker, fixed_point.state, sign, steps, largest, resolution)
    thresholds, peaks = [], []
    for k, mode in enumerate(modes):
        crit = critical["down" if mode.disturbance > 0 else "up"]
        peak = float(np.max(mode.side * mode.disturbance * response[k]))
        peaks.append(peak)
        h = crit["floor_step_m"]
        floor_step = abs(h) * peak if (h is not None and peak > 0) else math.inf
        zero = abs(float(system.nominal[k]))
        if mode.rule == "zero":
            thresholds.append(zero)
        elif mode.rule == "floor_step":
            thresholds.append(floor_step)
        else:
            other = critical["up" if mode.disturbance > 0 else "down"]["floor_step_m"]
            weaker = h is not None and (other is None or abs(h) <= abs(other))
            thresholds.append(
                zero if not math.isfinite(floor_step) else floor_step if weaker else max(zero, floor_step)
            )
    thresholds = np.array(thresholds)
    return Calibration(tuple(modes), thresholds, thresholds / np.abs(system.nominal), critical, np.array(peaks), steps)


# --------------------------------------------------------------------------- the norm
def failure_probability(
    steps: int = TRIAL_STEPS, target: float = TARGET_FRACTION, criterion: str = DEFAULT_CRITERION
) -> float:
    """``p*``: the constant per-step failure probability at which ``steps``-step trials meet
    ``criterion`` (:mod:`linsys.rejection`'s readings of the paper's 97.5 %) exactly.

    * ``mean-fraction``: a trial ends at its first fall and the mean completed fraction is
      ``target``: ``F(p) = (1-p)(1-(1-p)^N)/(N p) = target``;
    * ``per-step``: the walker restarts after each fall, so ``p`` itself is the share of steps
      that end in a fall: ``p = 1 - target``;
    * ``median-trial``: half of the trials fall before completing ``ceil(target N)`` steps:
      ``1 - (1-p)^ceil(target N) = 1/2``;
    * ``all-trials``: a share ``target`` of the trials completes all ``N`` steps:
      ``(1-p)^N = target``.
    """
    from .rejection import check_criterion

    criterion = check_criterion(criterion)
    if criterion == "per-step":
        return 1.0 - target
    if criterion == "median-trial":
        return 1.0 - 0.5 ** (1.0 / math.ceil(target * steps))
    if criterion == "all-trials":
        return 1.0 - target ** (1.0 / steps)

    def fraction(p):
        return (1 - p) * (1 - (1 - p) ** steps) / (steps * p) - target

    return float(brentq(fraction, 1e-12, 1 - 1e-12, xtol=1e-16, rtol=1e-14))


def _lyapunov(A, B):
    if float(np.max(np.abs(np.linalg.eigvals(A)))) >= 1.0:
        raise UnstableGait("spectral radius >= 1: the H2 norms are infinite")
    P = control.dlyap(A, B @ B.T)
    return 0.5 * (P + P.T)


def _output_spread(C, D, P) -> np.ndarray:
    """Each output's standard deviation per unit white input with state covariance ``P``."""
    return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", C, P, C) + np.sum(D * D, axis=1), 0.0))


def channel_norms(A, B, C, D) -> np.ndarray:
    """The H2 norm of every output channel of ``(A, B, C, D)`` (the stationary standard
    deviation of each output per unit white input)."""
    return _output_spread(C, D, _lyapunov(A, B))


@dataclass(frozen=True)
class CalibratedNorm:
    """The calibrated norm of one design.

    Attributes
    ----------
    value : float            Gamma [1/m]
    predicted_mm : float     1000 / Gamma: the predicted rejection (2 sigma) [mm]
    channel_norms : ndarray  per mode, the H2 norm of indicator / threshold [1/m]
    shares : ndarray         per mode, its part of the failure probability at the prediction
    p_star : float           the per-step failure probability the trials' criterion allows
    correlations : ndarray   per mode, the indicator's correlation with itself one step earlier
    passage : str            how a step's failure is read (:data:`PASSAGES`)
    correlations_two : ndarray  per mode, its correlation with itself two steps earlier (first-two)
    """

    value: float
    predicted_mm: float
    channel_norms: np.ndarray
    shares: np.ndarray
    p_star: float
    correlations: np.ndarray | None = None
    passage: str = DEFAULT_PASSAGE
    correlations_two: np.ndarray | None = None

    @property
    def limiting(self) -> int:
        """Index of the mode that fails most often at the predicted size."""
        return int(np.argmax(self.shares))


def check_passage(passage: str) -> str:
    if passage not in PASSAGES:
        raise ValueError(f"unknown passage {passage!r}; choose from {', '.join(PASSAGES)}")
    return passage


def add_passage_option(parser, purpose: str = "how the calibrated norm reads a step's failure") -> None:
    """``--passage NAME``: one of :data:`PASSAGES`, default :data:`DEFAULT_PASSAGE`."""
    parser.add_argument(
        "--passage",
        choices=PASSAGES,
        default=DEFAULT_PASSAGE,
        help=f"{purpose}: first-two (the indicator passes its threshold given the two steps before had not), "
        "first (given the step before had not) or exceedance (every step past it counts) "
        f"(linsys.calibrated_gsn.step_failure); default {DEFAULT_PASSAGE}",
    )


def _correlation_slope(rho):
    """``a = sqrt((1 - rho) / (1 + rho))``, the slope of Owen's T for two equal thresholds."""
    rho = np.clip(np.asarray(rho, dtype=float), -1.0 + 1e-15, 1.0)
    return np.sqrt((1.0 - rho) / (1.0 + rho))


def _slope_rate(a, rho):
    """``da / drho`` of :func:`_correlation_slope`'s ``a`` at the correlation ``rho``."""
    return -1.0 / (np.maximum(a, 1e-300) * (1.0 + rho) ** 2)


def step_failure(u, rho, passage: str = DEFAULT_PASSAGE, u_before=None, rho_two=None):
    """The probability that a step fails, for a Gaussian indicator whose threshold lies ``u``
    standard deviations out (``u > 0``; an array is taken element by element).

    ``exceedance``: ``Phi(-u)``.  ``first``: the indicator passes the threshold in this step,
    given that it was short of it in the step before (or the walker would have fallen then):
    ``P(g_k > tau | g_{k-1} <= tau)`` for the pair's correlation ``rho``, the threshold
    ``u_before`` standard deviations out the step before (default ``u``, the stationary case).
    With Owen's T function, for equal thresholds ``2 T(u, a) / Phi(u)``, ``a = sqrt((1 - rho) /
    (1 + rho))``: ``rho = 0`` gives the exceedance, and ``rho -> 1`` nothing (an indicator that
    never moves never passes).  ``first-two``: given that it was short of it in both steps
    before, ``P(g_k > tau | g_{k-1} <= tau, g_{k-2} <= tau)``, with ``rho_two`` the correlation
    two steps apart (stationary thresholds only; :func:`two_step_passage`).  An indicator that
    alternates from step to step (``rho`` near -1) passes its threshold every other step of an
    excursion: the pair sees each of those as a new passage, the triple does not.
    """
    u = np.asarray(u, dtype=float)
    passage = check_passage(passage)
    if passage == "exceedance":
        return gaussian.sf(u)
    if passage == "first-two":
        if u_before is not None:
            raise ValueError("the first-two passage is computed for stationary thresholds only (no u_before)")
        if rho_two is None:
            raise ValueError("the first-two passage needs rho_two, the correlation two steps apart")
        return two_step_passage(u, rho, rho_two)[0]
    if u_before is None:
        return 2.0 * owens_t(u, _correlation_slope(rho)) / gaussian.cdf(u)
    h, k = u, np.asarray(u_before, dtype=float)
    root = np.sqrt(np.maximum(1.0 - np.asarray(rho, dtype=float) ** 2, 1e-300))
    both = (
        0.5 * (gaussian.sf(h) + gaussian.sf(k))
        - owens_t(h, (k - rho * h) / (h * root))
        - owens_t(k, (h - rho * k) / (k * root))
    )  # P(g_k > tau, g_{k-1} > tau) for h, k > 0
    return np.maximum(gaussian.sf(h) - both, 0.0) / gaussian.cdf(k)


#: Gauss-Legendre nodes per segment of the first-two passage's integral
_NODES = np.polynomial.legendre.leggauss(96)
#: its lower end: the standard normal density below it is under 1e-31
_LOWEST = -12.0


def _owens_t_partials(h, a):
    """``dT/dh`` and ``dT/da`` of Owen's T function."""
    d_h = -gaussian.pdf(h) * (gaussian.cdf(a * h) - 0.5)
    d_a = np.exp(-0.5 * h * h * (1.0 + a * a)) / (2.0 * math.pi * (1.0 + a * a))
    return d_h, d_a


def two_step_passage(u, rho, rho_two):
    """The first-two passage ``q = P(g_0 > u | g_1 <= u, g_2 <= u)`` of a stationary standard
    Gaussian sequence with correlations ``rho`` one step apart and ``rho_two`` two steps apart
    (the steps taken in either order, the sequence being stationary), and its partial derivatives.

    Returns ``(q, dq/du, dq/drho, dq/drho_two)``, arrays the shape of ``u``.  The numerator
    conditions on the middle step ``g_1 = x``: then ``g_0`` and ``g_2`` are jointly Gaussian with
    means ``rho x``, variances ``s^2 = 1 - rho^2`` and correlation ``c = (rho_two - rho^2) / s^2``,
    and ``P(g_0 > u, g_2 <= u | x) = 2 T(h, a_c)`` with ``h = (u - rho x) / s`` and
    ``a_c = sqrt((1 - c) / (1 + c))``; so ``P(g_0 > u, g_1 <= u, g_2 <= u) = int_-inf^u phi(x) 2 T(h, a_c) dx``,
    a smooth one-dimensional integral, taken by Gauss-Legendre on two segments split where
    ``h = 0``.  The denominator is the pair's ``Phi(u) - 2 T(u, a)``.  The derivatives are
    those of the same quadrature, so they agree with its central differences to the quadrature's accuracy (tested)."""
    u, rho, rho_two = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (u, rho, rho_two)))
    out = [np.empty(u.shape) for _ in range(4)]
    t, w = _NODES
    for index in np.ndindex(u.shape):
        uu, r1 = float(u[index]), float(np.clip(rho[index], -1 + 1e-9, 1 - 1e-9))
        s2 = 1.0 - r1 * r1
        s = math.sqrt(s2)
        c = float(np.clip((float(rho_two[index]) - r1 * r1) / s2, -1 + 1e-12, 1 - 1e-12))
        a_c = math.sqrt((1.0 - c) / (1.0 + c))
        middle = uu / r1 if r1 != 0.0 else -math.inf
        ends = [_LOWEST, middle, uu] if _LOWEST < middle < uu else [min(_LOWEST, uu - 1.0), uu]
        n_int = n_u = n_r1 = n_r2 = 0.0
        for lo, hi in zip(ends[:-1], ends[1:]):
            half = 0.5 * (hi - lo)
            x = lo + half * (t + 1.0)
            weight = half * w * gaussian.pdf(x)
            h = (uu - r1 * x) / s
            f = 2.0 * owens_t(h, a_c)
            f_h, f_a = (2.0 * d for d in _owens_t_partials(h, a_c))
            n_int += weight @ f
            n_u += weight @ (f_h / s)
            # dh/drho = (-x s^2 + (u - rho x) rho) / s^3; da_c/dc dc/drho, da_c/dc dc/drho_two
            n_r1 += weight @ (f_h * (-x * s2 + (uu - r1 * x) * r1) / (s * s2))
            da_dc = float(_slope_rate(a_c, c))
            n_r1 += (weight @ f_a) * da_dc * 2.0 * r1 * (float(rho_two[index]) - 1.0) / (s2 * s2)
            n_r2 += (weight @ f_a) * da_dc / s2
        # the upper end moves with u: its integrand there
        n_u += gaussian.pdf(uu) * 2.0 * owens_t((uu - r1 * uu) / s, a_c)
        a = float(_correlation_slope(r1))
        t_h, t_a = _owens_t_partials(uu, a)
        below = gaussian.cdf(uu) - 2.0 * owens_t(uu, a)  # P(g_1 <= u, g_2 <= u)
        d_below_u = gaussian.pdf(uu) - 2.0 * t_h
        d_below_r1 = -2.0 * t_a * float(_slope_rate(a, r1))
        q = n_int / below
        out[0][index] = q
        out[1][index] = (n_u - q * d_below_u) / below
        out[2][index] = (n_r1 - q * d_below_r1) / below
        out[3][index] = n_r2 / below
    return tuple(out)


def _lagged_covariance(A, B, C, D, P, lag: int = 1) -> np.ndarray:
    """Each output's covariance with itself ``lag`` steps earlier, the earlier step's state
    covariance ``P``, per unit white input: ``c A^lag P c^T + c A^(lag-1) B d^T``."""
    earlier = np.linalg.matrix_power(A, lag - 1)
    return np.einsum("ij,jk,ik->i", C @ earlier @ A, P, C) + np.einsum("ij,ij->i", C @ earlier @ B, D)


def lag_correlations(A, B, C, D, P=None, lag: int = 1) -> np.ndarray:
    """Each output's correlation with itself ``lag`` (1 or 2) steps earlier, in the stationary
    state of ``(A, B, C, D)`` under unit white input: ``(c A^lag P c^T + c A^(lag-1) B d^T) / n^2``."""
    if lag not in (1, 2):
        raise ValueError(f"lag must be 1 or 2, got {lag!r}")
    P = _lyapunov(A, B) if P is None else P
    variance = _output_spread(C, D, P) ** 2
    return np.clip(_lagged_covariance(A, B, C, D, P, lag) / np.where(variance > 0, variance, 1.0), -1.0, 1.0)


def _solve_sigma(n, p_star, rho, passage, rho_two):
    """The sigma [m] with ``sum_i step_failure(1 / (sigma n_i), rho_i, rho_two_i) = p*`` (arrays,
    as :func:`norm_from_channels` gives them); :class:`NormUnreachable` where the modes cannot
    fail that often at any size."""
    keep = n > 0
    active, rho, rho_two = n[keep], rho[keep], rho_two[keep]
    if active.size == 0:
        raise NormUnreachable("no mode's indicator responds to the floor (every channel's H2 norm is 0)")

    def failing(log_sigma):
        return float(np.sum(step_failure(1.0 / (math.exp(log_sigma) * active), rho, passage, rho_two=rho_two)))

    def alone(p):  # each mode's sigma at which it alone fails with probability p
        if passage == "exceedance":
            return 1.0 / (gaussian.isf(p) * active)
        ceiling = step_failure(np.full(active.shape, 1e-12), rho, passage, rho_two=rho_two)  # the zero level's
        out = np.full(active.shape, math.inf)
        for i in np.flatnonzero(ceiling > p):
            u = brentq(
                lambda u: float(step_failure(u, rho[i], passage, rho_two=rho_two[i])) - p,
                1e-12,
                50.0,
                xtol=1e-15,
                rtol=1e-15,
            )
            out[i] = 1.0 / (u * active[i])
        return out

    hi = float(np.min(alone(p_star)))  # the mode nearest to failing alone reaches p*
    if not math.isfinite(hi):
        if failing(math.log(1e6)) < p_star:
            raise NormUnreachable(
                f"the modes' {passage} passage cannot fail as often as p* = {p_star:.3g} at any size: "
                f"lag-one correlations {', '.join(f'{r:.4f}' for r in rho)} (an indicator this persistent "
                "passes even its zero level less often)"
            )
        hi = 1e6
    lo = float(np.min(alone(p_star / active.size)))
    if active.size == 1 or failing(math.log(hi)) <= p_star:
        return hi  # one mode: exactly its own
    if failing(math.log(lo)) >= p_star:
        return lo
    return math.exp(brentq(lambda ls: failing(ls) - p_star, math.log(lo), math.log(hi), xtol=1e-14, rtol=1e-14))


def norm_from_channels(n, p_star, rho=None, passage: str = DEFAULT_PASSAGE, rho_two=None) -> CalibratedNorm:
    """The norm from each mode's H2 norm ``n`` [1/m] and (first passages) correlations one
    step apart ``rho`` (default 0: steps independent) and two steps apart ``rho_two`` (default
    ``rho^2``, as a first-order autoregression's).  :class:`NormUnreachable` where no size fails
    as often as ``p_star``."""
    n = np.asarray(n, dtype=float)
    rho = np.zeros_like(n) if rho is None else np.asarray(rho, dtype=float)
    rho_two = rho * rho if rho_two is None else np.asarray(rho_two, dtype=float)
    sigma = _solve_sigma(n, p_star, rho, passage, rho_two)
    with np.errstate(divide="ignore"):
        u = 1.0 / (sigma * np.where(n > 0, n, 1.0))
    terms = np.where(n > 0, step_failure(u, rho, passage, rho_two=rho_two), 0.0)
    value = 1.0 / (2.0 * sigma)
    shares = terms / max(terms.sum(), 1e-300)
    return CalibratedNorm(value, 1000.0 / value, n, shares, p_star, rho, passage, rho_two)


def calibrated_norm(
    system: ModeSystem,
    thresholds,
    steps: int = TRIAL_STEPS,
    criterion: str = DEFAULT_CRITERION,
    passage: str = DEFAULT_PASSAGE,
) -> CalibratedNorm:
    """Gamma of ``system`` with the given thresholds (module docstring), for trials of
    ``steps`` steps judged by ``criterion``, a step's failure read by ``passage``; python-control
    gives each weighted channel's H2 norm."""
    ss = system.statespace(thresholds)
    A, B, C, D = (np.asarray(m) for m in (ss.A, ss.B, ss.C, ss.D))
    P = _lyapunov(A, B)
    return norm_from_channels(
        _output_spread(C, D, P),
        failure_probability(steps, criterion=criterion),
        lag_correlations(A, B, C, D, P),
        passage,
        lag_correlations(A, B, C, D, P, lag=2),
    )


def _lagged_covariance_derivative(A, B, C, D, P, dA, dB, dC, dD, dP, lag: int) -> np.ndarray:
    """The derivative of :func:`_lagged_covariance` for the derivatives ``dA ... dP``."""
    powers = [np.linalg.matrix_power(A, k) for k in range(lag + 1)]

    def d_product(k):  # d(C A^k)
        return dC @ powers[k] + sum((C @ powers[j] @ dA @ powers[k - 1 - j] for j in range(k)), np.zeros_like(C))

    def rows(X, Y, Z=None):
        return np.einsum("ij,jk,ik->i", X, Y, Z) if Z is not None else np.einsum("ij,ij->i", X, Y)

    state = C @ powers[lag]
    earlier = C @ powers[lag - 1]
    return (
        rows(d_product(lag), P, C)
        + rows(state, dP, C)
        + rows(state, P, dC)
        + rows(d_product(lag - 1) @ B + earlier @ dB, D)
        + rows(earlier @ B, dD)
    )


def calibrated_norm_gradient(A, B, C, D, derivatives, p_star, passage: str = DEFAULT_PASSAGE) -> tuple:
    """Gamma of the weighted system ``(A, B, C, D)`` (rows already over their thresholds) and its
    derivatives; ``derivatives``: per parameter ``(dA, dB, dC, dD)`` of the same weighted matrices.

    Returns ``(CalibratedNorm, dGamma / dparameter [1/m per unit])``."""
    P = _lyapunov(A, B)
    n = _output_spread(C, D, P)
    rho = lag_correlations(A, B, C, D, P)
    rho_two = lag_correlations(A, B, C, D, P, lag=2)
    result = norm_from_channels(n, p_star, rho, passage, rho_two)
    sigma = 1.0 / (2.0 * result.value)
    active = n > 0
    safe_n = np.where(active, n, 1.0)
    u = np.where(active, 1.0 / (sigma * safe_n), 0.0)
    # the failure probability's partial derivatives in u and in the correlations
    q_rho_two = np.zeros_like(u)
    if passage == "exceedance":
        q_u, q_rho = -gaussian.pdf(u), np.zeros_like(u)
    elif passage == "first-two":
        _, q_u, q_rho, q_rho_two = two_step_passage(np.where(active, u, 1.0), rho, rho_two)
    else:
        a, below = _correlation_slope(rho), gaussian.cdf(u)
        joint = 2.0 * owens_t(u, a)  # q = joint / below
        t_u, t_a = _owens_t_partials(u, a)
        q_u = 2.0 * t_u / below - joint * gaussian.pdf(u) / below**2
        q_rho = 2.0 * t_a / below * _slope_rate(a, rho)
    q_u, q_rho, q_rho_two = (np.where(active, q, 0.0) for q in (q_u, q_rho, q_rho_two))
    grads = []
    for dA, dB, dC, dD in derivatives:
        forcing = dA @ P @ A.T + dB @ B.T
        dP = control.dlyap(A, forcing + forcing.T)  # symmetric as written, so that slycot takes it
        dP = 0.5 * (dP + dP.T)
        d_var = np.einsum("ij,jk,ik->i", C, dP, C) + 2 * np.einsum("ij,jk,ik->i", dC, P, C) + 2 * np.sum(dD * D, axis=1)
        dn = 0.5 * d_var / safe_n
        d_rho = (_lagged_covariance_derivative(A, B, C, D, P, dA, dB, dC, dD, dP, 1) - rho * d_var) / (safe_n * safe_n)
        d_rho_two = (_lagged_covariance_derivative(A, B, C, D, P, dA, dB, dC, dD, dP, 2) - rho_two * d_var) / (
            safe_n * safe_n
        )
        # sum_i q(u_i, rho_i, rho_two_i) = p*, u_i = 1 / (sigma n_i): du_i = -u_i (dsigma / sigma + dn_i / n_i)
        moved = np.sum(q_u * u * dn / safe_n) - np.sum(q_rho * d_rho) - np.sum(q_rho_two * d_rho_two)
        d_sigma = sigma * float(moved) / float(-np.sum(q_u * u))
        grads.append(-d_sigma / (2 * sigma**2))
    return result, np.array(grads)


# --------------------------------------------------------------------------- one design
#: the walkers a design (retraction speed, push-off gain) of the validation can be made of
DESIGN_MODELS = ("simple", "realistic")


def design_walker(retraction_speed: float, push_off_gain: float, parameters: dict | None = None, model="simple"):
    """The ``model`` walker (:data:`DESIGN_MODELS`) at this retraction speed and push-off gain,
    other fields from ``parameters`` (the realistic walker's gait designed at each speed)."""
    from symbolic.models import build_walker

    if model not in DESIGN_MODELS:
        raise ValueError(f"unknown design model {model!r}; choose from {', '.join(DESIGN_MODELS)}")
    fields = {**(parameters or {}), "retraction_speed": float(retraction_speed), "push_off_gain": float(push_off_gain)}
    return build_walker(model, fields)


def transient_channel_norms(A, B, C, D, steps: int, correlations: bool = False):
    """``(steps, m)``: each output's standard deviation per unit white input in the ``k``-th
    step after a start on the gait (``x_0 = 0``, ``P_k = sum_{j<k} A^j B B^T A^jT``), the
    transient that :func:`channel_norms` leaves out by taking the stationary ``P``.  With
    ``correlations`` also ``(steps, m)`` of each output's correlation with the step before
    (0 in the first step, which has none)."""
    P, out, lag = np.zeros((A.shape[0], A.shape[0])), [], []
    before, previous = None, P
    for _ in range(steps):
        spread = _output_spread(C, D, P)
        if before is None:
            lag.append(np.zeros(len(spread)))
        else:
            scale = spread * before
            lag.append(np.clip(_lagged_covariance(A, B, C, D, previous) / np.where(scale > 0, scale, 1.0), -1.0, 1.0))
        out.append(spread)
        before, previous = spread, P
        P = A @ P @ A.T + B @ B.T
    return (np.array(out), np.array(lag)) if correlations else np.array(out)


def _reading(hazards, criterion: str) -> float:
    """What ``criterion`` measures of trials whose k-th step after every (re)start fails with
    probability ``hazards[k]``: the share of falling steps (per-step: a renewal process, the
    walker restarting on its gait after each fall), or the mean completed fraction (the
    other readings' prediction is the mean-fraction one's)."""
    steps = len(hazards)
    survive = np.cumprod(1.0 - hazards)
    if criterion != "per-step":
        return float(survive.sum() / steps)
    first = hazards * np.concatenate([[1.0], survive[:-1]])  # the first fall's step, 1..N
    renewals = np.zeros(steps + 1)
    renewals[0] = 1.0
    for n in range(1, steps + 1):
        renewals[n] = float(first[:n] @ renewals[n - 1 :: -1][:n])
    return float(renewals[1:].sum() / steps)


def restart_transient_prediction(
    system: ModeSystem,
    thresholds,
    steps: int = TRIAL_STEPS,
    criterion: str = DEFAULT_CRITERION,
    passage: str = "first",
) -> float:
    """The predicted rejection [mm] of :func:`calibrated_norm` with the variance built up from
    each start and restart on the gait (:func:`transient_channel_norms`) instead of the
    stationary one: per-step as a renewal process over those hazards, mean-fraction as the
    mean completed fraction; under the ``first`` passage (its thresholds a step apart differ)
    or the exceedance.  It measures what the norm's stationary assumption costs
    (docs/calibrated_gsn.md); the norm itself, and its gradient, stay stationary."""
    from .rejection import check_criterion

    check_criterion(criterion)
    if criterion not in ("per-step", "mean-fraction"):
        raise ValueError(f"the restart transient is computed for per-step and mean-fraction, not {criterion!r}")
    if check_passage(passage) == "first-two":
        raise ValueError("the restart transient is computed for the first and exceedance passages, not first-two")
    A, B, C, D = (np.asarray(m, dtype=float) for m in system.weighted(thresholds))
    norms, lag = transient_channel_norms(A, B, C, D, steps, correlations=True)
    target = (1.0 - TARGET_FRACTION) if criterion == "per-step" else TARGET_FRACTION

    def excess(log_sigma):
        with np.errstate(divide="ignore"):
            z = np.where(norms > 0, 1.0 / (math.exp(log_sigma) * np.where(norms > 0, norms, 1.0)), np.inf)
        if passage == "first":  # the first step after a (re)start has no step before: its exceedance
            before = np.vstack([np.full((1, z.shape[1]), np.inf), z[:-1]])
            finite = np.isfinite(z) & np.isfinite(before)
            q = np.where(np.isfinite(z), gaussian.sf(z), 0.0)
            q[finite] = step_failure(z[finite], lag[finite], "first", before[finite])
        else:
            q = gaussian.sf(z)
        value = _reading(np.clip(q.sum(axis=1), 0.0, 1.0), criterion)
        return value - target if criterion == "per-step" else target - value

    sigma = math.exp(brentq(excess, math.log(1e-9), math.log(10.0), xtol=1e-13))
    return 2000.0 * sigma


def indicator_tails(
    walker, fixed_point, calibration: Calibration, size_mm: float, trials: int = 100, steps: int = 80, seed: int = 0
) -> list:
    """How the walked indicators compare with the norm's Gaussian on random floors of
    ``size_mm`` [mm] (= 2 sigma).

    Walks ``trials`` floors of ``steps`` steps with the step map, restarting from the fixed
    point after every fall (the per-step reading), and records every completed step's
    indicators.  Per mode of ``calibration``: ``walked_std`` and ``linear_std``, the walked
    and the stationary linear standard deviation of the indicator [its unit]; ``walked_beyond``,
    the share of completed steps past the threshold on the failing side; ``gaussian_beyond``,
    the share the norm assumes (one-sided Gaussian of the linear spread); and ``falls_per_step``
    over all steps.  For the seven-link walker the trials are of its step map on section
    states, not of its full-state walk."""
    from symbolic.walker import Fall

    from .rejection import check_counts, check_size, floor_normals, trial_heights

    size_mm = check_size(size_mm)
    check_counts(trials=trials, steps=steps)
    modes = calibration.modes
    system = mode_system(walker, fixed_point, modes)
    index, gamma = _check_walker(walker, fixed_point, modes)
    names = [m.indicator for m in modes]
    sigma = size_mm / 2 / 1000  # [m], the system's floor unit
    linear = channel_norms(system.A, system.B, system.C, system.D) * sigma
    deviations, falls = [], 0
    for heights in trial_heights(walker, size_mm, floor_normals(seed, trials, steps)):
        x = fixed_point.state
        for h in heights:
            result = walker.step(x, h)
            if isinstance(result, Fall):
                falls, x = falls + 1, fixed_point.state
                continue
            deviations.append(indicator_values(result.values, index, gamma, names) - system.nominal)
            x = result.next_state
    deviations = np.array(deviations).reshape(-1, len(modes))
    out = []
    for k, mode in enumerate(modes):
        tau = float(calibration.thresholds[k])
        out.append(
            {
                "mode": mode.name,
                "threshold": tau,
                "walked_std": float(deviations[:, k].std()) if len(deviations) else math.nan,
                "linear_std": float(linear[k]),
                "walked_beyond": float(np.mean(mode.side * deviations[:, k] > tau)) if len(deviations) else math.nan,
                "gaussian_beyond": float(gaussian.sf(tau / linear[k])) if linear[k] > 0 else 0.0,
                "falls_per_step": falls / (trials * steps),
            }
        )
    return out


def step_map_expansion(walker, fixed_point, modes, epsilon: float = 1e-4) -> tuple:
    """The step map and the modes' indicators about the fixed point to second order in
    ``z = (state deviation, floor height [m])``: ``(J, H)`` with ``J`` ``(n + m, n + 1)`` and
    ``H`` ``(n + m, n + 1, n + 1)``, rows the next state's deviation then each indicator's, by
    central differences of the walker's step (``epsilon`` in the state's units and in metres)."""
    from symbolic.walker import Fall

    index, gamma = _check_walker(walker, fixed_point, modes)
    names = [m.indicator for m in modes]
    x0, L = np.asarray(fixed_point.state, dtype=float), walker.length_unit
    nominal = indicator_values(fixed_point.step.values, index, gamma, names)
    n = len(x0)

    def f(z):
        step = walker.step(x0 + z[:n], z[n] / L)
        if isinstance(step, Fall):
            raise ValueError(f"the walker falls {epsilon:g} off its fixed point ({step.kind.value}): no expansion")
        return np.concatenate([step.next_state - x0, indicator_values(step.values, index, gamma, names) - nominal])

    size = n + 1
    f0 = f(np.zeros(size))
    unit = np.eye(size) * epsilon
    plus, minus = [f(e) for e in unit], [f(-e) for e in unit]
    J = np.array([(p - m) / (2 * epsilon) for p, m in zip(plus, minus)]).T
    H = np.zeros((len(f0), size, size))
    for i in range(size):
        H[:, i, i] = (plus[i] - 2 * f0 + minus[i]) / epsilon**2
        for j in range(i):
            mixed = f(unit[i] + unit[j]) - f(unit[i] - unit[j]) - f(unit[j] - unit[i]) + f(-unit[i] - unit[j])
            H[:, i, j] = H[:, j, i] = mixed / (4 * epsilon**2)
    return J, H


def surrogate_falls(
    walker, fixed_point, calibration: Calibration, size_mm: float, order: int = 2, steps: int = 400_000, seed: int = 0
) -> dict:
    """The share of steps that fall on random floors of ``size_mm`` [mm] (= 2 sigma) when the
    walker is replaced by its step map's expansion of ``order`` 1 or 2 (:func:`step_map_expansion`),
    a step falling the first time an indicator passes its calibrated threshold and the walker
    restarting on its gait (the per-step reading): ``falls_per_step``, and per mode how many of
    the falls it takes (``falls_by_mode``).  It separates what the first passage explains (order 1: the linear system,
    whose exceedance the norm takes) from what the map's curvature does (order 2)."""
    from .rejection import check_counts, check_size

    size_mm = check_size(size_mm)
    check_counts(steps=steps)
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order!r}")
    modes = calibration.modes
    J, H = step_map_expansion(walker, fixed_point, modes)
    n = len(fixed_point.state)
    sides, thresholds = np.array([m.side for m in modes], dtype=float), np.asarray(calibration.thresholds)
    floors = np.random.default_rng(seed).standard_normal(steps) * size_mm / 2000.0
    x, falls = np.zeros(n), np.zeros(len(modes), dtype=int)
    for h in floors:
        z = np.append(x, h)
        out = J @ z + (0.5 * np.einsum("kij,i,j->k", H, z, z) if order == 2 else 0.0)
        failing = sides * out[n:] > thresholds
        if failing.any():
            falls[int(np.argmax(sides * out[n:] / thresholds))] += 1
            x = np.zeros(n)
        else:
            x = out[:n]
    total = int(falls.sum())
    return {
        "size_mm": size_mm,
        "order": order,
        "steps": steps,
        "falls_per_step": total / steps,
        "falls_by_mode": {m.name: int(k) for m, k in zip(modes, falls)},
    }


def predict(
    walker,
    fixed_point,
    modes=None,
    calibration: Calibration | None = None,
    steps: int = TRIAL_STEPS,
    criterion: str = DEFAULT_CRITERION,
    passage: str = DEFAULT_PASSAGE,
) -> tuple:
    """``(Calibration, CalibratedNorm)`` of a walker at its fixed point (calibrating if not given)."""
    calibration = calibration or calibrate(walker, fixed_point, modes)
    return calibration, calibrated_norm(
        mode_system(walker, fixed_point, calibration.modes), calibration.thresholds, steps, criterion, passage
    )


__all__ = [
    "FailureMode",
    "DEFAULT_MODES",
    "CANDIDATE_MODES",
    "REALISTIC_MODES",
    "DESIGN_MODELS",
    "default_modes",
    "model_modes",
    "INDICATORS",
    "Calibration",
    "CalibratedNorm",
    "ModeSystem",
    "NotCalibrated",
    "NormUnreachable",
    "calibrate",
    "calibrated_norm",
    "calibrated_norm_gradient",
    "channel_norms",
    "lag_correlations",
    "two_step_passage",
    "step_failure",
    "PASSAGES",
    "DEFAULT_PASSAGE",
    "critical_floor_step",
    "failure_probability",
    "mode_system",
    "parse_modes",
    "predict",
    "indicator_tails",
    "step_map_expansion",
    "surrogate_falls",
    "restart_transient_prediction",
    "transient_channel_norms",
]
