"""Response of the step time to a single floor-height step (eq. 6, Fig. 14).

The linear response is ``dT_0 = D dh`` and ``dT_k = C A^(k-1) B dh``; the
nonlinear one walks the full hybrid model from the fixed point over one step of
``dh`` and then level floor.  Both are step-time deviations from ``T*`` in model
time units, ``k = 0`` being the step that meets the disturbance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symbolic.walker import Fall

#: the single step-down of the paper's experiments and Fig. 14 [m]
STEP_DOWN = 0.004


@dataclass(frozen=True)
class ImpulseResponse:
    """Step-time deviations after one floor step.

    Attributes
    ----------
    step_time_deviation : ndarray, shape (steps,)
        ``T_k - T*`` [model time units].
    step_time : float
        ``T*``.
    floor_step : float
        Size of the disturbance [m], positive = step-down.
    fall : Fall or None
        Set when the nonlinear walker fell; the deviations then stop early.
    """

    step_time_deviation: np.ndarray
    step_time: float
    floor_step: float
    fall: Fall | None = None

    @property
    def normalized(self) -> np.ndarray:
        """``(T_k - T*) / T*`` [-]."""
        return self.step_time_deviation / self.step_time


def linear_impulse_response(
    system, steps: int = 7, floor_step: float = STEP_DOWN, disturbance: int = 0, indicator: int = 0
) -> ImpulseResponse:
    """Eq. (6) from a :class:`~linsys.step_to_step.StepToStepSystem`: the response of
    indicator ``indicator`` (the step time by default) to one disturbance ``disturbance``
    of size ``floor_step`` in its unit (the first, the floor height, by default)."""
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps!r}")
    if not (0 <= disturbance < system.B.shape[1] and 0 <= indicator < system.C.shape[0]):
        raise ValueError(
            f"disturbance {disturbance} and indicator {indicator} must index the system's "
            f"{system.B.shape[1]} disturbances and {system.C.shape[0]} indicators"
        )
    out = [float(system.D[indicator, disturbance])]
    x = system.B[:, disturbance].copy()
    for _ in range(steps - 1):
        out.append(float(system.C[indicator] @ x))
        x = system.A @ x
    return ImpulseResponse(np.array(out) * floor_step, system.step_time, floor_step)


def nonlinear_impulse_response(walker, fixed_point, steps: int = 7, floor_step: float = STEP_DOWN) -> ImpulseResponse:
    """Walk the full model from ``fixed_point`` over one floor step of ``floor_step`` metres."""
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps!r}")
    v = fixed_point.state
    T_star = fixed_point.step_time
    out = []
    for k in range(steps):
        h = floor_step / walker.length_unit if k == 0 else 0.0
        step = walker.step(v, h)
        if isinstance(step, Fall):
            return ImpulseResponse(np.array(out), T_star, floor_step, step)
        out.append(step.step_time - T_star)
        v = step.next_state
    return ImpulseResponse(np.array(out), T_star, floor_step)


def first_step_energy_share(walker, fixed_point) -> float:
    """Share of a step-down's potential energy still in the walker after that step (section IV-C).

    A step-down of ``dh`` adds ``M g dh`` (``walker.weight`` times ``dh``); the heel strike of the disturbed step
    removes part of it.  The share left is the change of the next start state's
    energy (measured from the new stance foot) per unit of added energy; the paper
    finds 85 % to 91 % over the stable range.
    """
    dv = fixed_point.step.derivative("next_state")[:, -1]
    left = float(walker.energy_gradient(fixed_point.step.next_state) @ dv)
    if walker.section_before_impact:
        # the state is taken just before the closing heel strike: that impact's extra loss
        # (the loss of the next step's first event, the same map at the fixed point) comes off
        left -= float(fixed_point.step.derivative("impact_energy_loss")[0, :-1] @ dv)
    return left / walker.weight
