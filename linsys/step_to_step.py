"""The step-to-step system of eq. (5) as a python-control state-space object.

    dv_{n+1} = A dv_n + B de_n
    g_n      = C dv_n + D de_n

The paper's choice (section IV-A) is the default: the disturbance ``e`` is the floor
height of the step [m, positive = step-down] and the gait indicator ``g`` is the step
time.  For the Gait Sensitivity Norm the input is one metre of floor height and the
output is the step-time deviation divided by the deviation at which a fall is
expected, ``0.2 T*`` (the nominal duration of swing-leg retraction).

Any other set is the user's choice (:class:`Disturbance`, :class:`Indicator`):

* disturbances ``floor_height`` [m] and ``hip_impulse`` (a horizontal velocity change
  of the hip at the start of the step [m/s], forwards positive: an impulse per unit
  of body mass), each with a ``scale``, the size that counts as one unit of input;
* indicators ``step_time`` and ``step_length``, each weighted by the deviation at
  which a fall is expected, a fraction ``failure`` of its nominal value.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

#: step-time deviation, as a fraction of T*, at which a forward fall is expected
FAILURE_STEP_TIME_FRACTION = 0.2

DISTURBANCES = {"floor_height": "m", "hip_impulse": "m/s"}
INDICATORS = {"step_time": "the model's time unit", "step_length": "m"}


@dataclass(frozen=True)
class Disturbance:
    """A disturbance input of the step-to-step system.

    Attributes
    ----------
    name : str
        ``"floor_height"`` [m, step-down positive] or ``"hip_impulse"`` [m/s, the hip's
        horizontal velocity change at the start of the step, forwards positive].
    scale : float
        The size of one unit of input, in the disturbance's unit (1 m: the GSN is then
        per metre of floor height, as in the paper).
    """

    name: str = "floor_height"
    scale: float = 1.0

    def __post_init__(self):
        if self.name not in DISTURBANCES:
            raise ValueError(f"unknown disturbance {self.name!r}; choose from {', '.join(DISTURBANCES)}")
        if not (isinstance(self.scale, (int, float)) and self.scale > 0):
            raise ValueError(f"the scale of disturbance {self.name!r} must be positive, got {self.scale!r}")


@dataclass(frozen=True)
class Indicator:
    """A gait indicator, weighted by the deviation at which a fall is expected.

    Attributes
    ----------
    name : str
        ``"step_time"`` or ``"step_length"``.
    failure : float
        That deviation as a fraction of the indicator's nominal value (0.2 for the
        step time, as in the paper).
    """

    name: str = "step_time"
    failure: float = FAILURE_STEP_TIME_FRACTION

    def __post_init__(self):
        if self.name not in INDICATORS:
            raise ValueError(f"unknown gait indicator {self.name!r}; choose from {', '.join(INDICATORS)}")
        if not (isinstance(self.failure, (int, float)) and self.failure > 0):
            raise ValueError(f"the failure fraction of indicator {self.name!r} must be positive, got {self.failure!r}")


PAPER_DISTURBANCES = (Disturbance(),)
PAPER_INDICATORS = (Indicator(),)


@dataclass(frozen=True)
class AnalysisSpec:
    """What to analyse on a walker, passed beside it (never attached to it): the GSN's
    disturbances and gait indicators; their ``scale`` and ``failure`` fractions are the
    norm's input and output weights.  The default is the paper's choice."""

    disturbances: tuple = PAPER_DISTURBANCES
    indicators: tuple = PAPER_INDICATORS

    def __post_init__(self):
        object.__setattr__(self, "disturbances", tuple(self.disturbances))
        object.__setattr__(self, "indicators", tuple(self.indicators))
        if not self.disturbances or not all(isinstance(d, Disturbance) for d in self.disturbances):
            raise ValueError(f"an analysis needs Disturbances, got {self.disturbances!r}")
        if not self.indicators or not all(isinstance(i, Indicator) for i in self.indicators):
            raise ValueError(f"an analysis needs Indicators, got {self.indicators!r}")


PAPER_SPEC = AnalysisSpec()


def _parse_named(text: str, kind, what: str) -> tuple:
    """``"a,b:0.1"`` -> ``(kind("a"), kind("b", 0.1))``."""
    out = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, _, number = item.partition(":")
        try:
            value = float(number) if number else None
        except ValueError:
            raise ValueError(f"{what} {name!r}: the number after ':' must be a number, got {number!r}") from None
        out.append(kind(name) if value is None else kind(name, value))
    if not out:
        raise ValueError(f"no {what} in {text!r}")
    return tuple(out)


def parse_disturbances(text: str) -> tuple:
    """``"floor_height,hip_impulse:0.05"`` -> Disturbances (``name[:scale]``)."""
    return _parse_named(text, Disturbance, "disturbance")


def parse_indicators(text: str) -> tuple:
    """``"step_time,step_length:0.1"`` -> Indicators (``name[:failure fraction]``)."""
    return _parse_named(text, Indicator, "gait indicator")


@dataclass(frozen=True)
class StepToStepSystem:
    """Sensitivity matrices of a fixed point, unweighted.

    Attributes
    ----------
    A : ndarray (n_v, n_v)      d v_{n+1} / d v_n
    B : ndarray (n_v, n_e)      d v_{n+1} / d e_n      [state units per disturbance unit]
    C : ndarray (n_g, n_v)      d g_n / d v_n          [indicator units per state unit]
    D : ndarray (n_g, n_e)      d g_n / d e_n
    step_time : float           T* [model time units]
    failure_fraction : float    step-time weighting, a fraction of T* (the paper's indicator)
    disturbances : tuple of Disturbance
    indicators : tuple of Indicator
    nominal : tuple of float    each indicator's nominal value (T*, L*, ...)
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    step_time: float
    failure_fraction: float = FAILURE_STEP_TIME_FRACTION
    disturbances: tuple = PAPER_DISTURBANCES
    indicators: tuple = PAPER_INDICATORS
    nominal: tuple | None = None

    @property
    def output_scale(self) -> float:
        """Step-time deviation that counts as one unit of gait indicator (the paper's)."""
        return self.failure_fraction * self.step_time

    @property
    def output_scales(self) -> np.ndarray:
        """Per indicator, the deviation that counts as one unit (failure x nominal)."""
        nominal = self.nominal or (self.step_time,) * len(self.indicators)
        return np.array([ind.failure * value for ind, value in zip(self.indicators, nominal)])

    @property
    def input_scales(self) -> np.ndarray:
        return np.array([d.scale for d in self.disturbances])

    def weighted(self) -> tuple:
        """``(A, B W_e, W_g C, W_g D W_e)``: the matrices the GSN is the H2 norm of."""
        w_in, w_out = self.input_scales, 1.0 / self.output_scales
        return self.A, self.B * w_in, self.C * w_out[:, None], self.D * w_out[:, None] * w_in

    @property
    def statespace(self) -> control.StateSpace:
        """Weighted discrete system (inputs: one scale of each disturbance; outputs: each
        indicator's deviation over its failure deviation)."""
        return control.ss(*self.weighted(), dt=True)


def hip_impulse_columns(walker, fixed_point) -> np.ndarray:
    """d v / d (hip velocity change [m/s]) at the start of the step, shape (n_v, 1)."""
    if "hip_impulse" not in walker.disturbance_names:
        raise ValueError(
            f"the {walker.name} walker does not model a hip impulse; its disturbances: "
            + ", ".join(walker.disturbance_names)
        )
    return np.asarray(walker.hip_impulse_direction(fixed_point.state), dtype=float).reshape(-1, 1)


def length_scales(indicators, length_unit: float) -> np.ndarray:
    """Per indicator, metres per model unit (a step length is in leg lengths in a step map)."""
    return np.array([length_unit if ind.name == "step_length" else 1.0 for ind in indicators])


def system_matrices(
    next_state, indicator_rows, disturbances, indicators, length_unit: float, hip_direction=None
) -> tuple:
    """(A, B, C, D) from Jacobian rows: ``next_state`` (n_v, n_v + 1) and each indicator's
    (1, n_v + 1), columns (state, floor height in model units).  A floor height becomes
    a column per metre; a hip impulse is a jump ``hip_direction`` (n_v,) of the start
    state, then the step (B = A G, D = C G).  Rows and columns may be derivatives too."""
    A = next_state[:, :-1]
    C = np.vstack([r[:, :-1] for r in indicator_rows]) * length_scales(indicators, length_unit)[:, None]
    D_floor = np.vstack([r[:, -1:] for r in indicator_rows]) * length_scales(indicators, length_unit)[:, None]
    B_cols, D_cols = [], []
    for d in disturbances:
        if d.name == "floor_height":
            B_cols.append(next_state[:, -1:] / length_unit)
            D_cols.append(D_floor / length_unit)
        else:
            G = np.asarray(hip_direction, dtype=float).reshape(-1, 1)
            B_cols.append(A @ G)
            D_cols.append(C @ G)
    return A.copy(), np.hstack(B_cols), C, np.hstack(D_cols)


def step_to_step_system(
    walker,
    fixed_point,
    failure_fraction: float = FAILURE_STEP_TIME_FRACTION,
    disturbances=PAPER_DISTURBANCES,
    indicators=PAPER_INDICATORS,
    spec: AnalysisSpec | None = None,
):
    """(A, B, C, D) of ``walker`` at ``fixed_point`` for the given disturbances and indicators
    (the paper's by default: floor height in metres, step time), or those of ``spec``."""
    if spec is not None:
        disturbances, indicators = spec.disturbances, spec.indicators
    if not failure_fraction > 0:
        raise ValueError(f"failure_fraction must be positive, got {failure_fraction!r}")
    if tuple(indicators) == PAPER_INDICATORS and failure_fraction != FAILURE_STEP_TIME_FRACTION:
        indicators = (Indicator("step_time", failure_fraction),)
    hip = hip_impulse_columns(walker, fixed_point) if any(d.name == "hip_impulse" for d in disturbances) else None
    A, B, C, D = system_matrices(
        fixed_point.step.derivative("next_state"),
        [fixed_point.step.derivative(ind.name) for ind in indicators],
        disturbances,
        indicators,
        walker.length_unit,
        hip,
    )
    nominal = tuple(
        fixed_point.step.output(ind.name) * k
        for ind, k in zip(indicators, length_scales(indicators, walker.length_unit))
    )
    return StepToStepSystem(
        A=A,
        B=B,
        C=C,
        D=D,
        step_time=fixed_point.step_time,
        failure_fraction=failure_fraction,
        disturbances=tuple(disturbances),
        indicators=tuple(indicators),
        nominal=nominal,
    )
