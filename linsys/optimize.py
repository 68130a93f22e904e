"""Design optimization: the largest 1/GSN over design parameters, with exact gradients.

    python -m linsys.optimize [--parameters retraction_speed,push_off_gain] [--start NAME=VALUE,...]
                              [--margin 0.05] [--disturbances floor_height] [--indicators step_time]
                              [--compare-sweep N] [--json]

For the simple walker the design parameters enter its compiled step map, and CasADi
differentiates the step map twice (:mod:`symbolic.sensitivity`): A, B, C, D and their
derivatives with respect to the design come from one evaluation, and the GSN's
gradient from the derivative of its Lyapunov equation
(:func:`linsys.gait_sensitivity.gsn_gradient`).  SciPy's SLSQP maximizes 1/GSN under
the stability margin (every Floquet multiplier inside ``1 - margin``; its gradient
from the multipliers' eigenvectors) and the bounds.

Design parameters (:data:`DESIGN_PARAMETERS`), per model (:data:`MODEL_PARAMETERS`):

* simple: the normalized retraction speed of eq. (1), the push-off policy's gain
  (:mod:`symbolic.push_off`), the nominal step length [l] and step time [sqrt(l/g)];
* spring (:mod:`symbolic.spring_swing_walker`): the hip stiffness and the push-off gain.

Retraction speed and gain leave the nominal gait where it is.  Step length, step time
and stiffness re-design the walker, and the derivatives of what the design solves
(push-off energy and K*; the spring's rest angle) come from the design conditions
differentiated exactly (the fixed point keeps T*).  The fixed point is followed by
Newton iteration with its derivative ``(I - A)^-1 dF/dp dp/dtheta``, and the GSN's
weights move with the nominal indicators (0.2 T*).  Every derivative is CasADi's; the
tests check them against central differences of the whole chain.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from symbolic.fixed_point import fixed_point
from symbolic.sensitivity import sensitivity_of
from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters
from symbolic.spring_swing_walker import SpringSwingParameters, SpringSwingWalker

from .calibrated_gsn import (
    DEFAULT_MODES,
    DEFAULT_PASSAGE,
    TRIAL_STEPS,
    add_passage_option,
    calibrate,
    calibrated_norm_gradient,
    check_passage,
    design_walker,
    failure_probability,
    indicator_rows,
    predict,
)
from .calibrated_gsn import INDICATORS as CALIBRATED_INDICATORS
from .gait_sensitivity import UnstableGait, gsn_gradient
from .rejection import DEFAULT_CRITERION, add_criterion_option
from .step_to_step import (
    PAPER_DISTURBANCES,
    PAPER_INDICATORS,
    StepToStepSystem,
    length_scales,
    parse_disturbances,
    parse_indicators,
    system_matrices,
)

#: name -> (default bounds, what it is)
DESIGN_PARAMETERS = {
    "retraction_speed": ((-1.5, 1.0), "normalized retraction speed of eq. (1) [-] (simple)"),
    "push_off_gain": ((-1.0, 3.0), "push-off energy per unit of kinetic-energy deficit after heel strike [-]"),
    "hip_stiffness": ((0.05, 0.5), "hip spring per unit foot mass, k/(m g l) [-] (spring)"),
    "step_length": ((0.3, 0.9), "nominal step length [leg lengths] (simple)"),
    "step_time": ((2.0, 5.0), "nominal step time [sqrt(l/g)] (simple)"),
}
#: the design parameters of each model
MODEL_PARAMETERS = {
    "simple": ("retraction_speed", "push_off_gain", "step_length", "step_time"),
    "spring": ("hip_stiffness", "push_off_gain"),
}


class DesignError(ValueError):
    """A design parameter or bound the optimizer cannot use."""


class SimpleDesign:
    """The prescribed-swing simple walker.

    Retraction speed and push-off gain enter its step map's parameters linearly and
    keep the nominal gait.  The nominal step length and step time move the gait: the
    walker is designed anew (its push-off energy E0 and post-strike kinetic energy K*
    follow), and their derivatives come from the design conditions, differentiated
    exactly: the fixed point keeps the step time ``T*`` and ``K* = K(v*, p)``.
    """

    model = "simple"

    def __init__(self, parameters=None):
        self.base = SimpleWalker(parameters or SimpleWalkerParameters())
        # where the design's quantities sit in the step map's parameters
        at = self.base.map_parameter_index
        self.E0, self.T_STAR, self.PHI_STAR = (
            at("push_off_energy"),
            at("nominal_step_time"),
            at("nominal_interleg_angle"),
        )
        self.RATE, self.T_KNOT, self.GAIN = at("retraction_rate"), at("knot_time"), at("push_off_gain")
        self.K_STAR = at("nominal_kinetic_energy")

    def walker(self, values: dict):
        values = dict(values)
        L = values.pop("step_length", self.base.parameters.step_length)
        T = values.pop("step_time", self.base.nominal_step_time)
        return SimpleWalker(replace(self.base.parameters, step_length=float(L), froude=float(L / T), **values))

    def p_vector(self, values: dict):
        """The design's walker, its step map's parameters, a function of the step's
        Jacobian that gives their derivatives (n_p x n_design), and the step maps the
        design took."""
        moving = {"step_length", "step_time"} & set(values)
        walker = self.walker(values) if moving else self.base
        p = walker.map_parameters
        nominal = walker.nominal
        speed = walker.parameters.retraction_speed
        for name, value in values.items():  # the gait-keeping parameters, without a new design
            if name == "retraction_speed":
                p[self.RATE] = nominal.interleg_angle / nominal.step_time * value
                speed = value
            elif name == "push_off_gain":
                p[self.GAIN] = value
        names = list(values)

        def jacobian(J, index, y):
            dp = np.zeros((len(p), len(names)))
            T, phi = nominal.step_time, nominal.interleg_angle
            for j, name in enumerate(names):
                if name == "retraction_speed":
                    dp[self.RATE, j] = phi / T
                elif name == "push_off_gain":
                    dp[self.GAIN, j] = 1.0
                elif name == "step_length":
                    d_phi = -1.0 / math.cos(nominal.fixed_point[0])  # phi* = -2 asin(L/2)
                    dp[self.PHI_STAR, j] = d_phi
                    dp[self.RATE, j] = speed / T * d_phi
                else:  # step_time
                    dp[self.T_STAR, j] = 1.0
                    dp[self.T_KNOT, j] = walker.parameters.knot_fraction
                    dp[self.RATE, j] = -speed * phi / T**2
                if name in moving:
                    dp[:, j] = self._design_response(J, index, y, dp[:, j], 1.0 if name == "step_time" else 0.0)
            return dp

        return walker, p, jacobian, (walker.nominal_design_evaluations if moving else 0)

    def _design_response(self, J, index, y, explicit, step_time_change):
        """``explicit`` plus the changes of E0 and K* that keep the design conditions."""
        n_v = 2
        nxt = index["next_state"]
        A, F_p = J[nxt, :n_v], J[nxt, n_v + 1 :]
        T_v, T_p = J[index["step_time"]][0, :n_v], J[index["step_time"]][0, n_v + 1 :]
        rate = J[index["stance_rate"]][0]
        loss = J[index["impact_energy_loss"]][0]
        stance_rate = float(y[index["stance_rate"]][0])
        K_v = stance_rate * rate[:n_v] - loss[:n_v]
        K_p = stance_rate * rate[n_v + 1 :] - loss[n_v + 1 :]
        resolvent = np.linalg.inv(np.eye(n_v) - A)

        def conditions(dp):
            dv = resolvent @ F_p @ dp
            return np.array([T_v @ dv + T_p @ dp, (K_v @ dv + K_p @ dp) - dp[self.K_STAR]])

        unit = np.zeros((len(explicit), 2))
        unit[self.E0, 0] = unit[self.K_STAR, 1] = 1.0
        base = conditions(explicit)
        M = np.column_stack([conditions(explicit + unit[:, k]) - base for k in range(2)])  # linear: exact
        ab = np.linalg.solve(M, np.array([step_time_change, 0.0]) - base)
        return explicit + unit @ ab


class SpringDesign:
    """The sprung-swing walker: its rest angle is re-designed with the stiffness (the same
    nominal gait), so d rest / d kappa comes from the design condition T(v*, p) = T*."""

    model = "spring"

    def __init__(self, parameters=None):
        self.base = SpringSwingWalker(parameters or SpringSwingParameters())

    def walker(self, values: dict):
        return SpringSwingWalker(replace(self.base.parameters, **values))

    def p_vector(self, values: dict):
        walker = self.walker(values)
        p = walker.map_parameters
        names = list(values)
        at = walker.map_parameter_index
        stiffness, rest, gain = at("hip_stiffness"), at("rest_angle"), at("push_off_gain")

        def jacobian(J, index, y):
            dp = np.zeros((len(p), len(names)))
            T = J[index["step_time"]][0]
            n_v = len(walker.state_names)
            dT_dkappa, dT_drest = T[n_v + 1 + stiffness], T[n_v + 1 + rest]
            for j, name in enumerate(names):
                if name == "hip_stiffness":
                    dp[stiffness, j], dp[rest, j] = 1.0, -dT_dkappa / dT_drest
                else:  # the gain enters as it is; the nominal gait does not move with it
                    dp[gain, j] = 1.0
            return dp

        return walker, p, jacobian, walker.design_evaluations


DESIGNS = {"simple": SimpleDesign, "spring": SpringDesign}


@dataclass
class Evaluation:
    """One design point: 1/GSN [mm], its gradient, the multipliers and their moduli' gradient."""

    values: np.ndarray
    inverse_gsn_mm: float
    gradient: np.ndarray  #: d(1/GSN [mm]) / d parameters
    multipliers: np.ndarray
    radius: float
    radius_gradient: np.ndarray
    residual: float  #: the fixed point's residual


@dataclass
class DesignOptimum:
    """What :func:`optimize_design` found.

    Attributes
    ----------
    parameters : dict        the optimal design {name: value}
    inverse_gsn_mm : float   1/GSN there [mm]
    gradient_norm : float    |d(1/GSN)/d design| there [mm per unit]; small at an interior optimum
    multipliers : list       Floquet multipliers there (complex as [re, im])
    jacobian_evaluations : int   step-map Jacobian (and second-derivative) evaluations
    step_map_evaluations : int   step maps in all (the fixed points' Newton steps included)
    success : bool
    message : str
    seconds : float
    history : list           (parameters, 1/GSN) of every evaluated design
    """

    parameters: dict
    inverse_gsn_mm: float
    gradient_norm: float
    multipliers: list
    jacobian_evaluations: int
    step_map_evaluations: int
    success: bool
    message: str
    seconds: float
    bounds: dict = field(default_factory=dict)
    margin: float = 0.05
    history: list = field(default_factory=list)
    #: what ``inverse_gsn_mm`` holds: ``"gsn"`` (1/GSN) or ``"calibrated"`` (the calibrated
    #: prediction 1000/Gamma of :mod:`linsys.calibrated_gsn`)
    objective: str = "gsn"


class DesignProblem:
    """1/GSN of a walker model as a function of chosen design parameters."""

    def __init__(
        self,
        parameters=None,
        names=("retraction_speed",),
        disturbances=PAPER_DISTURBANCES,
        indicators=PAPER_INDICATORS,
        model: str = "simple",
    ):
        if model not in DESIGNS:
            raise DesignError(f"unknown model {model!r} for the optimizer; choose from {', '.join(DESIGNS)}")
        if not names:
            raise DesignError("choose at least one design parameter")
        for n in names:
            if n not in MODEL_PARAMETERS[model]:
                raise DesignError(
                    f"unknown design parameter {n!r} for the {model} model; choose from "
                    f"{', '.join(MODEL_PARAMETERS[model])}"
                )
        self.names = tuple(names)
        self.design = DESIGNS[model](parameters)
        self.base = self.design.base
        self.disturbances, self.indicators = tuple(disturbances), tuple(indicators)
        self._scale = length_scales(self.indicators, self.base.length_unit)
        self.sensitivity = sensitivity_of(self.base.step_map)
        self.jacobian_evaluations = 0
        self.step_map_evaluations = 0
        self._cache = {}

    def start(self) -> np.ndarray:
        return np.array([getattr(self.base.parameters, n) for n in self.names], dtype=float)

    def walker(self, values):
        """The walker of a design (the same nominal gait, the design's own swing leg and policy)."""
        return self.design.walker(dict(zip(self.names, map(float, values))))

    def linearization(self, values):
        """The design's fixed point and step derivatives: ``(v*, T*, y, J, H, dp, residual)``, with
        ``y, J, H`` the outputs, their Jacobian and its derivative (:mod:`symbolic.sensitivity`)
        at ``v*`` and ``dp`` the step map's parameters' derivatives (n_p x n_design)."""
        walker, p, p_jacobian, designing = self.design.p_vector(dict(zip(self.names, map(float, values))))
        self.step_map_evaluations += designing
        v, T = walker.nominal_state, walker.nominal_step_time
        S = self.sensitivity
        n_v, nxt = S.n_v, S.index["next_state"]
        residual = math.inf
        for _ in range(8):  # Newton on the fixed point with the exact Jacobian
            raw = self.base.step_map.evaluate(v, 0.0, p, T, jacobian=False)
            self.step_map_evaluations += 1
            T = raw.step_time
            r = raw.outputs[nxt] - v
            residual = float(np.max(np.abs(r)))
            y, J, H, _ = S(v, 0.0, p, T)
            self.jacobian_evaluations += 1
            if residual < 1e-12:
                break
            v = v - np.linalg.solve(J[nxt, :n_v] - np.eye(n_v), r)
        return v, T, y, J, H, p_jacobian(J, S.index, y), residual

    def evaluate(self, values) -> Evaluation:
        key = tuple(np.round(np.asarray(values, float), 15))
        if key in self._cache:
            return self._cache[key]
        v, T, y, J, H, dp, residual = self.linearization(values)
        S = self.sensitivity
        n_v, nxt = S.n_v, S.index["next_state"]
        A = J[nxt, :n_v]
        system = self._system(v, y, J, T)
        nominal = np.array(system.nominal)
        derivatives = []
        for k in range(len(self.names)):
            # d v* / d design: (I - A)^-1 dF/dp dp/dtheta (zero where the nominal gait stays)
            dvk = np.linalg.solve(np.eye(n_v) - A, J[nxt, n_v + 1 :] @ dp[:, k])
            dJ = H[:, :, :n_v] @ dvk + H[:, :, n_v:] @ dp[:, k]
            dA, dB, dC, dD = self._matrices(v, J, dJ, dvk)
            # the weights move with the nominal indicators (0.2 T*, ...): d(C/s) = (dC - C ds/s)/s
            d_nominal = (
                np.array(
                    [
                        (J[S.index[ind.name]][0, :n_v] @ dvk + J[S.index[ind.name]][0, n_v + 1 :] @ dp[:, k])
                        for ind in self.indicators
                    ]
                )
                * self._scale
            )
            relative = (d_nominal / nominal)[:, None]
            derivatives.append((dA, dB, dC - system.C * relative, dD - system.D * relative))
        multipliers = np.linalg.eigvals(A)
        radius = float(np.max(np.abs(multipliers)))
        radius_gradient = self._radius_gradient(A, [d[0] for d in derivatives])
        try:
            gsn, gsn_grad = gsn_gradient(system, derivatives)
            inverse = 1000.0 / gsn
            gradient = -1000.0 * gsn_grad / gsn**2
        except UnstableGait:
            inverse, gradient = 0.0, np.zeros(len(self.names))
        out = Evaluation(
            np.asarray(values, float).copy(), inverse, gradient, multipliers, radius, radius_gradient, residual
        )
        self._cache[key] = out
        return out

    def _matrices(self, v, J, dJ, dv):
        """(A, B, C, D) from the step's Jacobian ``J`` at ``v``; with ``dJ`` and ``dv`` (the
        derivatives of J and of v* along a design parameter) their derivatives."""
        S = self.sensitivity
        n_v, nxt = S.n_v, S.index["next_state"]
        rows = [S.index[ind.name] for ind in self.indicators]
        hip = any(d.name == "hip_impulse" for d in self.disturbances)
        G = self.base.hip_impulse_direction(v) if hip else None

        def assemble(jac, direction):
            # the (state, floor height) columns of the next state and of each indicator
            return system_matrices(
                jac[nxt, : n_v + 1],
                [jac[r, : n_v + 1] for r in rows],
                self.disturbances,
                self.indicators,
                self.base.length_unit,
                direction,
            )

        matrices = assemble(dJ, G)
        if dv is None or not hip:
            return matrices
        # d(A G) = dA G + A dG: G moves with v*, its derivative by central differences of
        # the analytic direction
        eps = 1e-7
        dG = (
            np.column_stack(
                [
                    (self.base.hip_impulse_direction(v + eps * e) - self.base.hip_impulse_direction(v - eps * e))
                    / (2 * eps)
                    for e in np.eye(n_v)
                ]
            )
            @ dv
        )
        _, B_extra, _, D_extra = assemble(J, dG)
        hip_columns = np.array([d.name == "hip_impulse" for d in self.disturbances])
        A, B, C, D = matrices
        return A, B + B_extra * hip_columns, C, D + D_extra * hip_columns

    def _system(self, v, y, J, step_time) -> StepToStepSystem:
        A, B, C, D = self._matrices(v, J, J, None)
        S = self.sensitivity
        nominal = tuple(float(y[S.index[ind.name]][0]) * k for ind, k in zip(self.indicators, self._scale))
        return StepToStepSystem(
            A, B, C, D, step_time=step_time, disturbances=self.disturbances, indicators=self.indicators, nominal=nominal
        )

    @staticmethod
    def _radius_gradient(A, dAs) -> np.ndarray:
        """d max|lambda| / d design, from the dominant multiplier's left and right eigenvectors."""
        lam, right = np.linalg.eig(A)
        k = int(np.argmax(np.abs(lam)))
        left = np.linalg.inv(right)[k]  # row: left eigenvector with left @ right[:, k] = 1
        if abs(lam[k]) == 0:
            return np.zeros(len(dAs))
        return np.array([float(np.real(np.conj(lam[k]) * (left @ dA @ right[:, k])) / abs(lam[k])) for dA in dAs])


def optimize_design(
    parameters=None,
    names=("retraction_speed",),
    start=None,
    bounds=None,
    margin: float = 0.05,
    disturbances=PAPER_DISTURBANCES,
    indicators=PAPER_INDICATORS,
    max_iterations: int = 40,
    model: str = "simple",
    objective: str = "gsn",
    calibration=None,
    criterion: str = DEFAULT_CRITERION,
    passage: str = DEFAULT_PASSAGE,
) -> DesignOptimum:
    """Maximize 1/GSN of a walker over the design parameters ``names``.

    Parameters
    ----------
    parameters : SimpleWalkerParameters or SpringSwingParameters, optional
        The walker; its values of ``names`` are the start unless ``start`` is given.
    names : sequence of str
        Design parameters, from :data:`DESIGN_PARAMETERS`.
    start : dict, optional
        Start values {name: value}.
    bounds : dict, optional
        {name: (low, high)}; defaults from :data:`DESIGN_PARAMETERS`.
    margin : float
        Every Floquet multiplier must lie inside ``1 - margin`` (0 <= margin < 1).
    disturbances, indicators : sequences of Disturbance and Indicator
        The GSN's inputs and outputs (the paper's by default).
    model : str
        ``"simple"`` (prescribed swing leg) or ``"spring"`` (the sprung swing leg of
        :mod:`symbolic.spring_swing_walker`).
    objective : str
        ``"gsn"``: maximize 1/GSN; ``"calibrated"``: maximize the calibrated prediction
        1000/Gamma [mm] of :mod:`linsys.calibrated_gsn` at the thresholds of ``calibration``
        (its :class:`~linsys.calibrated_gsn.Calibration`, held fixed; the disturbances and
        indicators are then the calibration's).
    criterion, passage : str
        The calibrated objective's reading of the trials (:data:`linsys.rejection.CRITERIA`)
        and of a step's failure (:data:`linsys.calibrated_gsn.PASSAGES`).
    """
    if not 0.0 <= margin < 1.0:
        raise DesignError(f"margin must lie in [0, 1), got {margin!r}")
    if not (isinstance(max_iterations, int) and max_iterations >= 1):
        raise DesignError(f"max_iterations must be a whole number of at least 1, got {max_iterations!r}")
    kind = objective  # (the name is taken below by SLSQP's objective function)
    if objective == "gsn":
        problem = DesignProblem(parameters, names, disturbances, indicators, model)
    elif objective == "calibrated":
        problem = calibrated_design_problem(parameters, names, calibration, model, criterion=criterion, passage=passage)
    else:
        raise DesignError(f"unknown objective {objective!r}; choose gsn or calibrated")
    x0 = problem.start()
    for k, v in (start or {}).items():
        if k not in problem.names:
            raise DesignError(f"start value for {k!r}, which is not among the design parameters {problem.names}")
        if not math.isfinite(float(v)):
            raise DesignError(f"the start value of {k!r} must be a finite number, got {v!r}")
        x0[problem.names.index(k)] = float(v)
    box = {n: DESIGN_PARAMETERS[n][0] for n in problem.names}
    for k, b in (bounds or {}).items():
        if k not in box:
            raise DesignError(f"bounds for {k!r}, which is not among the design parameters {problem.names}")
        if not (len(b) == 2 and math.isfinite(b[0]) and math.isfinite(b[1]) and b[0] < b[1]):
            raise DesignError(f"bounds for {k!r} must be finite (low, high) with low < high, got {b!r}")
        box[k] = tuple(map(float, b))
    for n, x in zip(problem.names, x0):
        low, high = box[n]
        if not low <= x <= high:
            raise DesignError(f"the start value of {n!r}, {x:g}, lies outside its bounds [{low:g}, {high:g}]")
    history = []
    t0 = time.perf_counter()

    def objective(x):
        e = problem.evaluate(x)
        history.append(({n: float(a) for n, a in zip(problem.names, x)}, e.inverse_gsn_mm))
        return -e.inverse_gsn_mm, -e.gradient

    def stability(x):
        return (1.0 - margin) - problem.evaluate(x).radius

    def stability_gradient(x):
        return -problem.evaluate(x).radius_gradient

    result = minimize(
        objective,
        x0,
        jac=True,
        method="SLSQP",
        bounds=[box[n] for n in problem.names],
        constraints=[{"type": "ineq", "fun": stability, "jac": stability_gradient}],
        options={"maxiter": max_iterations, "ftol": 1e-12},
    )
    best = problem.evaluate(result.x)
    # first-order optimality: the gradient less its part along the active constraints'
    # normals (bounds at their limits, the margin when the multipliers sit on it)
    lo = np.array([box[n][0] for n in problem.names])
    hi = np.array([box[n][1] for n in problem.names])
    normals = [np.eye(len(x0))[k] for k in range(len(x0)) if result.x[k] <= lo[k] + 1e-9 or result.x[k] >= hi[k] - 1e-9]
    if abs(best.radius - (1 - margin)) < 1e-6:
        normals.append(best.radius_gradient)
    grad = best.gradient
    if normals:
        N = np.column_stack(normals)
        grad = grad - N @ np.linalg.lstsq(N, grad, rcond=None)[0]
    return DesignOptimum(
        parameters={n: float(a) for n, a in zip(problem.names, result.x)},
        inverse_gsn_mm=best.inverse_gsn_mm,
        gradient_norm=float(np.linalg.norm(grad)),
        multipliers=[[float(z.real), float(z.imag)] for z in best.multipliers],
        jacobian_evaluations=problem.jacobian_evaluations,
        step_map_evaluations=problem.step_map_evaluations,
        success=bool(result.success),
        message=str(result.message),
        seconds=time.perf_counter() - t0,
        bounds=box,
        margin=margin,
        history=history,
        objective=kind,
    )


def _parse_values(text: str) -> dict:
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep:
            raise DesignError(f"expected NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise DesignError(f"the value of {name.strip()!r} must be a number, got {value!r}") from None
    return out


# --------------------------------------------------------------------------- the calibrated objective
# (here, not in linsys.calibrated_gsn: the norm knows nothing of the optimizer that uses it)
def calibrated_design_problem(
    parameters=None,
    names=("retraction_speed", "push_off_gain"),
    calibration=None,
    model: str = "simple",
    steps: int = TRIAL_STEPS,
    criterion: str = DEFAULT_CRITERION,
    passage: str = DEFAULT_PASSAGE,
):
    """A :class:`linsys.optimize.DesignProblem` whose objective is the calibrated prediction
    ``1000 / Gamma`` [mm] (in its ``inverse_gsn_mm`` slot) with the exact gradient, at the
    thresholds of ``calibration`` (held fixed), for ``steps``-step trials judged by
    ``criterion``, a step's failure read by ``passage``."""
    if model != "simple":
        raise DesignError(f"the calibrated norm is calibrated for the simple walker only, not {model!r}")
    if calibration is None:
        raise DesignError("the calibrated objective needs a calibration (linsys.calibrated_gsn.calibrate)")

    class CalibratedDesignProblem(DesignProblem):
        objective = "calibrated"

        def __init__(self):
            super().__init__(parameters, names, model=model)
            self.calibration = calibration
            self.p_star = failure_probability(steps, criterion=criterion)
            self.passage = check_passage(passage)
            self.weights = 1.0 / np.asarray(calibration.thresholds, dtype=float)

        def evaluate(self, values) -> Evaluation:
            key = ("calibrated",) + tuple(np.round(np.asarray(values, float), 15))
            if key in self._cache:
                return self._cache[key]
            v, T, y, J, H, dp, residual = self.linearization(values)
            S = self.sensitivity
            n_v, nxt = S.n_v, S.index["next_state"]
            index, gamma = S.index, self.base.parameters.slope
            L = self.base.length_unit
            names_ = [m.indicator for m in calibration.modes]
            w = self.weights[:, None]
            A = J[nxt, :n_v]
            B = J[nxt, n_v : n_v + 1] / L
            rows = indicator_rows(y, J[:, : n_v + 1], index, gamma, names_)
            C, D = rows[:, :n_v] * w, rows[:, n_v:] / L * w
            derivatives = []
            for k in range(len(self.names)):
                dv = np.linalg.solve(np.eye(n_v) - A, J[nxt, n_v + 1 :] @ dp[:, k])
                dJ = H[:, :, :n_v] @ dv + H[:, :, n_v:] @ dp[:, k]  # (n_y, n_z)
                dy = J[:, :n_v] @ dv + J[:, n_v + 1 :] @ dp[:, k]
                d_rows = []
                for name in names_:
                    _, grad, hess = CALIBRATED_INDICATORS[name][0](y, index, gamma)
                    d_rows.append(grad @ dJ[:, : n_v + 1] + (hess @ dy) @ J[:, : n_v + 1])
                d_rows = np.vstack(d_rows)
                derivatives.append(
                    (dJ[nxt, :n_v], dJ[nxt, n_v : n_v + 1] / L, d_rows[:, :n_v] * w, d_rows[:, n_v:] / L * w)
                )
            multipliers = np.linalg.eigvals(A)
            radius = float(np.max(np.abs(multipliers)))
            radius_gradient = self._radius_gradient(A, [d[0] for d in derivatives])
            try:
                result, d_gamma = calibrated_norm_gradient(A, B, C, D, derivatives, self.p_star, self.passage)
                value, gradient = result.predicted_mm, -1000.0 * d_gamma / result.value**2
            except UnstableGait:
                value, gradient = 0.0, np.zeros(len(self.names))
            out = Evaluation(
                np.asarray(values, float).copy(), value, gradient, multipliers, radius, radius_gradient, residual
            )
            self._cache[key] = out
            return out

    return CalibratedDesignProblem()


@dataclass
class CalibratedOptimum:
    """What :func:`optimize_calibrated` found."""

    parameters: dict
    predicted_mm: float
    calibration: dict
    rounds: list = field(default_factory=list)  #: per round: start, optimum, prediction, thresholds
    seconds: float = 0.0
    criterion: str = DEFAULT_CRITERION  #: the trials' reading the prediction is made for
    passage: str = DEFAULT_PASSAGE  #: how the norm reads a step's failure


def optimize_calibrated(
    start: dict | None = None,
    bounds: dict | None = None,
    margin: float = 0.05,
    modes=DEFAULT_MODES,
    rounds: int = 4,
    tolerance: float = 0.02,
    parameters=None,
    max_iterations: int = 40,
    criterion: str = DEFAULT_CRITERION,
    passage: str = DEFAULT_PASSAGE,
) -> CalibratedOptimum:
    """Maximize the calibrated prediction over (retraction speed, push-off gain), for the
    paper's 80-step trials judged by ``criterion``, a step's failure read by ``passage``.

    Each round calibrates the thresholds at the current design, maximizes ``1000/Gamma``
    with them held (SLSQP with the exact gradient, :func:`linsys.optimize.optimize_design`),
    and moves to that optimum; it stops when the thresholds change by less than
    ``tolerance`` (relative) or after ``rounds``."""
    t0 = time.perf_counter()
    walker_parameters = SimpleWalkerParameters(**(parameters or {}))
    names = ("retraction_speed", "push_off_gain")
    x = {"retraction_speed": 0.0, "push_off_gain": 1.5, **(start or {})}
    history, previous, optimum = [], None, None
    for _ in range(rounds):
        walker = design_walker(x["retraction_speed"], x["push_off_gain"], parameters)
        calibration = calibrate(walker, fixed_point(walker), modes)
        if previous is not None:
            change = float(np.max(np.abs(calibration.thresholds / previous - 1)))
            history[-1]["threshold_change"] = change
            if change < tolerance:
                break
        optimum = optimize_design(
            walker_parameters,
            names,
            start=x,
            bounds=bounds,
            margin=margin,
            objective="calibrated",
            calibration=calibration,
            max_iterations=max_iterations,
            criterion=criterion,
            passage=passage,
        )
        history.append(
            {
                "start": dict(x),
                "calibration": calibration.as_dict(),
                "optimum": optimum.parameters,
                "predicted_mm": optimum.inverse_gsn_mm,
                "success": optimum.success,
            }
        )
        previous = calibration.thresholds
        x = dict(optimum.parameters)
    walker = design_walker(x["retraction_speed"], x["push_off_gain"], parameters)
    fp = fixed_point(walker)
    calibration, result = predict(walker, fp, modes, criterion=criterion, passage=passage)
    return CalibratedOptimum(
        parameters=x,
        predicted_mm=result.predicted_mm,
        calibration=calibration.as_dict(),
        rounds=history,
        seconds=time.perf_counter() - t0,
        criterion=criterion,
        passage=passage,
    )


def main(argv=None) -> int:
    from .cli import run

    return run("python -m linsys.optimize", _main, argv)


def build_parser():
    """The command line's parser (no work done)."""
    from .cli import Parser, finite, whole

    parser = Parser(prog="python -m linsys.optimize", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--model",
        choices=tuple(DESIGNS),
        default="simple",
        help="simple (prescribed swing leg) or spring (a sprung swing leg) (simple)",
    )
    parser.add_argument(
        "--parameters",
        default=None,
        help="design parameters, comma-separated: retraction_speed, push_off_gain (simple); "
        "hip_stiffness, push_off_gain (spring) (default: the first)",
    )
    parser.add_argument("--start", default="", help="start values NAME=VALUE,... (default: the walker's)")
    parser.add_argument("--bounds", default="", help="bounds NAME=LOW:HIGH,... (defaults per parameter)")
    parser.add_argument(
        "--margin", type=finite("margin"), default=0.05, help="stability margin on the multipliers (0.05)"
    )
    parser.add_argument("--disturbances", default="floor_height", help="NAME[:SCALE],... (floor_height, hip_impulse)")
    parser.add_argument("--indicators", default="step_time", help="NAME[:FAILURE],... (step_time, step_length)")
    parser.add_argument(
        "--set", default="", help="walker parameters NAME=VALUE,... (for example push_off_maximum=0.02)"
    )
    parser.add_argument(
        "--compare-sweep",
        type=whole("compare-sweep", 0, 100_000),
        default=0,
        metavar="N",
        help="also sweep the first parameter over N values between its bounds (the others at "
        "the optimum) and report the sweep's best",
    )
    parser.add_argument(
        "--figure",
        type=Path,
        default=None,
        metavar="PNG",
        help="two design parameters: draw 1/GSN over their bounds with the optimizer's path",
    )
    parser.add_argument(
        "--objective",
        choices=("gsn", "calibrated"),
        default="gsn",
        help="gsn: maximize 1/GSN; calibrated: the calibrated prediction of linsys.calibrated_gsn, "
        "its thresholds calibrated at the start design and recalibrated at each optimum (gsn)",
    )
    add_criterion_option(parser, "--objective calibrated: the reading of the trials the prediction is made for")
    add_passage_option(parser, "--objective calibrated: how the norm reads a step's failure")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser


def _main(argv=None) -> int:
    from .cli import check_out_file, dump_json, join_negative_values

    parser = build_parser()
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    if args.figure is not None:
        check_out_file(args.figure, "--figure")
    if args.objective == "calibrated":
        return _calibrated_main(parser, args)
    try:
        names = tuple(n.strip() for n in (args.parameters or MODEL_PARAMETERS[args.model][0]).split(",") if n.strip())
        if args.figure is not None and len(names) != 2:
            raise DesignError(f"--figure draws two design parameters, got {len(names)}: {', '.join(names)}")
        bounds = {}
        for item in filter(None, (s.strip() for s in args.bounds.split(","))):
            name, _, rng = item.partition("=")
            low, _, high = rng.partition(":")
            try:
                bounds[name.strip()] = (float(low), float(high))
            except ValueError:
                raise DesignError(f"expected NAME=LOW:HIGH with numbers, got {item!r}") from None
        walker_parameters = (SimpleWalkerParameters if args.model == "simple" else SpringSwingParameters)(
            **_parse_values(args.set)
        )
        optimum = optimize_design(
            walker_parameters,
            names,
            _parse_values(args.start),
            bounds,
            args.margin,
            parse_disturbances(args.disturbances),
            parse_indicators(args.indicators),
            model=args.model,
        )
    except (ValueError, TypeError) as exc:
        parser.error(str(exc))
    report = asdict(optimum)
    if args.figure is not None:
        report["figure"] = str(
            design_figure(
                walker_parameters,
                optimum,
                names,
                args.figure,
                parse_disturbances(args.disturbances),
                parse_indicators(args.indicators),
                args.model,
            )
        )
    if args.compare_sweep:
        report["sweep"] = compare_sweep(
            walker_parameters,
            optimum,
            names,
            args.compare_sweep,
            parse_disturbances(args.disturbances),
            parse_indicators(args.indicators),
            args.model,
        )
    if args.json:
        dump_json(report, indent=2)
        return 0
    print(f"optimum of 1/GSN over {', '.join(names)} (SLSQP with exact gradients, margin {args.margin}):")
    for n, v in optimum.parameters.items():
        print(f"  {n:<18} {v:+.5f}")
    print(f"  1/GSN              {optimum.inverse_gsn_mm:.4f} mm")
    print(f"  gradient norm      {optimum.gradient_norm:.2e} mm per unit")
    print("  multipliers        " + ", ".join(f"{complex(*m):.4f}" for m in optimum.multipliers))
    print(
        f"  evaluations        {optimum.jacobian_evaluations} step-map Jacobians, "
        f"{optimum.step_map_evaluations} step maps, {optimum.seconds:.2f} s"
    )
    print(f"  converged          {optimum.success} ({optimum.message})")
    if args.compare_sweep:
        s = report["sweep"]
        print(
            f"the sweep it replaces: {s['points']} values of {names[0]}, best {s['best_value']:+.5f} with "
            f"1/GSN {s['best_inverse_gsn_mm']:.4f} mm, {s['jacobian_evaluations']} Jacobians"
        )
    return 0


def _calibrated_main(parser, args) -> int:
    """``--objective calibrated``: rounds of calibration and SLSQP (linsys.calibrated_gsn)."""
    from .cli import dump_json

    if args.model != "simple" or (
        args.parameters and set(n.strip() for n in args.parameters.split(",")) != {"retraction_speed", "push_off_gain"}
    ):
        parser.error("--objective calibrated optimizes the simple walker over retraction_speed,push_off_gain")
    try:
        bounds = {}
        for item in filter(None, (s.strip() for s in args.bounds.split(","))):
            name, _, rng = item.partition("=")
            low, _, high = rng.partition(":")
            bounds[name.strip()] = (float(low), float(high))
        result = optimize_calibrated(
            start=_parse_values(args.start) or None,
            bounds=bounds or None,
            margin=args.margin,
            parameters=_parse_values(args.set) or None,
            criterion=args.criterion,
            passage=args.passage,
        )
    except (ValueError, TypeError) as exc:
        parser.error(str(exc))
    if args.json:
        dump_json(asdict(result), indent=2)
        return 0
    print(
        f"optimum of the calibrated prediction over retraction_speed, push_off_gain, criterion {result.criterion}, "
        f"{result.passage} passage ({len(result.rounds)} calibration rounds, {result.seconds:.1f} s):"
    )
    for n, v in result.parameters.items():
        print(f"  {n:<18} {v:+.5f}")
    print(f"  predicted          {result.predicted_mm:.4f} mm")
    for mode, t, r in zip(
        result.calibration["modes"], result.calibration["thresholds"], result.calibration["relative"]
    ):
        print(f"  threshold {mode['name']:<9}{mode['indicator']:>18} {t:.5g} ({r:.3f} of nominal)")
    return 0


def design_figure(
    parameters,
    optimum: DesignOptimum,
    names,
    path: Path,
    disturbances=PAPER_DISTURBANCES,
    indicators=PAPER_INDICATORS,
    model: str = "simple",
    points: int = 41,
) -> Path:
    """1/GSN over the bounds of two design parameters (0 where unstable), the stability
    margin's contour and the optimizer's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    problem = DesignProblem(parameters, names, disturbances, indicators, model)
    (a0, a1), (b0, b1) = optimum.bounds[names[0]], optimum.bounds[names[1]]
    xs, ys = np.linspace(a0, a1, points), np.linspace(b0, b1, points)
    Z, R = np.full((points, points), np.nan), np.full((points, points), np.nan)
    for i, yv in enumerate(ys):
        for j, xv in enumerate(xs):
            try:
                e = problem.evaluate([xv, yv])
            except ValueError:
                continue
            Z[i, j], R[i, j] = e.inverse_gsn_mm, e.radius
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    mesh = ax.contourf(xs, ys, Z, levels=30, cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="1/GSN [mm]")
    ax.contour(xs, ys, R, levels=[1.0 - optimum.margin], colors="w", linestyles="--", linewidths=1)
    path_x = [h[0][names[0]] for h in optimum.history]
    path_y = [h[0][names[1]] for h in optimum.history]
    ax.plot(path_x, path_y, "r.-", lw=0.8, ms=3, label="SLSQP iterates")
    ax.plot(
        [optimum.parameters[names[0]]],
        [optimum.parameters[names[1]]],
        "r*",
        ms=12,
        label=f"optimum, 1/GSN {optimum.inverse_gsn_mm:.1f} mm",
    )
    ax.set_xlabel(names[0].replace("_", " "))
    ax.set_ylabel(names[1].replace("_", " "))
    ax.set_title(f"{model} walker: 1/GSN (white dashes: multipliers at {1 - optimum.margin:g})", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    from .plots import save_figure

    return save_figure(fig, path, dpi=130)


def compare_sweep(
    parameters,
    optimum: DesignOptimum,
    names,
    points: int,
    disturbances=PAPER_DISTURBANCES,
    indicators=PAPER_INDICATORS,
    model: str = "simple",
) -> dict:
    """Sweep the first design parameter over ``points`` values within its bounds (the others
    at the optimum): the grid search the optimizer replaces."""
    problem = DesignProblem(parameters, names, disturbances, indicators, model)
    low, high = optimum.bounds[names[0]]
    grid = np.linspace(low, high, points)
    best = (-math.inf, math.nan)
    for g in grid:
        x = np.array([optimum.parameters[n] for n in names])
        x[0] = g
        try:
            e = problem.evaluate(x)
        except ValueError:  # no design there (a spring with no rest angle that lands at T*)
            continue
        if e.radius < 1.0 and e.inverse_gsn_mm > best[0]:
            best = (e.inverse_gsn_mm, float(g))
    return {
        "points": points,
        "best_value": best[1],
        "best_inverse_gsn_mm": best[0],
        "spacing": float(grid[1] - grid[0]) if points > 1 else 0.0,
        "jacobian_evaluations": problem.jacobian_evaluations,
    }


if __name__ == "__main__":
    sys.exit(main())
