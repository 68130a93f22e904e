"""The step-to-step system of eq. (5) as a python-control state-space object.

    dv_{n+1} = A dv_n + B de_n
    g_n      = C dv_n + D de_n

with the paper's choice (section IV-A): the disturbance ``e`` is the floor height
of the step [m, positive = step-down] and the gait indicator ``g`` is the step
time.  For the Gait Sensitivity Norm the input is one metre of floor height and
the output is the step-time deviation divided by the deviation at which a fall
is expected, ``0.2 T*`` (the nominal duration of swing-leg retraction).
"""
from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

#: step-time deviation, as a fraction of T*, at which a forward fall is expected
FAILURE_STEP_TIME_FRACTION = 0.2


@dataclass(frozen=True)
class StepToStepSystem:
    """Sensitivity matrices of a fixed point, unweighted.

    Attributes
    ----------
    A : ndarray (n_v, n_v)      d v_{n+1} / d v_n
    B : ndarray (n_v, 1)        d v_{n+1} / d h_n      [state units per m]
    C : ndarray (1, n_v)        d T_n / d v_n          [time units per state unit]
    D : ndarray (1, 1)          d T_n / d h_n          [time units per m]
    step_time : float           T* [model time units]
    failure_fraction : float    step-time weighting, a fraction of T*
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    step_time: float
    failure_fraction: float = FAILURE_STEP_TIME_FRACTION

    @property
    def output_scale(self) -> float:
        """Step-time deviation that counts as one unit of gait indicator."""
        return self.failure_fraction * self.step_time

    @property
    def statespace(self) -> control.StateSpace:
        """Weighted discrete system (input: 1 m of floor height; output: dT / (0.2 T*))."""
        return control.ss(self.A, self.B, self.C / self.output_scale, self.D / self.output_scale, dt=True)


def step_to_step_system(walker, fixed_point, failure_fraction: float = FAILURE_STEP_TIME_FRACTION):
    """(A, B, C, D) of ``walker`` at ``fixed_point``, floor height in metres."""
    if not failure_fraction > 0:
        raise ValueError(f"failure_fraction must be positive, got {failure_fraction!r}")
    J = fixed_point.step.derivative("next_state")
    Jt = fixed_point.step.derivative("step_time")
    per_metre = 1.0 / walker.length_unit
    return StepToStepSystem(A=J[:, :-1].copy(), B=J[:, -1:] * per_metre, C=Jt[:, :-1].copy(),
                            D=Jt[:, -1:] * per_metre, step_time=fixed_point.step_time,
                            failure_fraction=failure_fraction)
