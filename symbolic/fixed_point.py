"""Fixed points of a step map by Newton iteration.

Solves ``P(v) - v = 0`` for the step-to-step state ``v`` with the Jacobian
``dP/dv`` that the walker computes by CasADi (integrator sensitivities plus the
event-time correction).  A backtracking line search on ``|P(v) - v|`` keeps the
iteration from jumping out of the basin; a fall, a singular Jacobian or a
diverging iteration raises :class:`FixedPointNotFound` with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .walker import Fall, Step


class FixedPointNotFound(Exception):
    """Newton iteration found no fixed point; ``reason`` says why."""

    def __init__(self, reason: str, last_state=None):
        super().__init__(reason)
        self.reason = reason
        self.last_state = last_state


@dataclass(frozen=True)
class FixedPoint:
    """A limit cycle seen on the Poincare section.

    Attributes
    ----------
    state : ndarray, shape (n_v,)
        The fixed point ``v*``.
    step : Step
        The step from ``v*`` with its Jacobian.
    residual : float
        ``max |P(v*) - v*|``.
    iterations : int
        Newton iterations used.
    """

    state: np.ndarray
    step: Step
    residual: float
    iterations: int

    @property
    def jacobian(self) -> np.ndarray:
        """``A = dP/dv`` at the fixed point, shape (n_v, n_v)."""
        return self.step.derivative("next_state")[:, :-1]

    @property
    def step_time(self) -> float:
        return self.step.step_time


def fixed_point(walker, guess=None, tol: float | None = None, max_iterations: int = 40) -> FixedPoint:
    """Newton iteration on the step map of ``walker``.

    Parameters
    ----------
    walker : Walker
    guess : array_like, optional
        Start of the iteration; the walker's ``nominal_state`` by default.
    tol : float, optional
        Required ``max |P(v) - v|``: the walker's ``fixed_point_tolerance`` if it has
        one (a step map that is only accurate to some level), else 1e-10.
    max_iterations : int

    Raises
    ------
    FixedPointNotFound
        With the reason: a fall from the current iterate, a singular ``A - I``,
        or no convergence within ``max_iterations``.
    """
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 0:
        raise ValueError(f"max_iterations must be a whole number >= 0, got {max_iterations!r}")
    v = np.array(walker.nominal_state if guess is None else guess, dtype=float)
    if v.shape != (len(walker.state_names),) or not np.all(np.isfinite(v)):
        raise ValueError(f"guess must be {len(walker.state_names)} finite numbers, got {guess!r}")
    if tol is None:
        tol = walker.fixed_point_tolerance
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive finite number, got {tol!r}")

    def evaluate(state, jacobian=True):
        step = walker.step(state, 0.0, jacobian=jacobian)
        if isinstance(step, Fall):
            return step, None
        return step, step.next_state - state

    step, r = evaluate(v)
    if r is None:
        raise FixedPointNotFound(f"the walker falls ({step.kind.value}: {step.reason}) from the initial guess", v)
    # one more Newton step below tol takes an exact step map's state to rounding level; a
    # walker whose map is accurate only to about tol says so with fixed_point_polish = False
    polish = walker.fixed_point_polish
    polished = False
    for iteration in range(max_iterations + 1):
        norm = float(np.max(np.abs(r)))
        if norm < tol and (polished or not polish):
            return FixedPoint(v, step, norm, iteration)
        polished = norm < tol
        if iteration == max_iterations:
            break
        jac = step.derivative("next_state")[:, :-1] - np.eye(len(v))
        try:
            delta = np.linalg.solve(jac, -r)
        except np.linalg.LinAlgError:
            raise FixedPointNotFound("A - I is singular: a multiplier equals one", v) from None
        alpha = 1.0
        for _ in range(30):
            # trial points without the Jacobian: a finite-difference one costs many steps
            trial_step, trial_r = evaluate(v + alpha * delta, jacobian=False)
            if trial_r is not None and (polished or np.max(np.abs(trial_r)) < (1 - 1e-4 * alpha) * norm):
                break
            alpha *= 0.5
        else:
            raise FixedPointNotFound(f"Newton's line search found no decrease of the residual (residual {norm:.3g})", v)
        v = v + alpha * delta
        step, r = evaluate(v)
        if r is None:
            raise FixedPointNotFound(f"the walker falls ({step.kind.value}: {step.reason}) at an accepted iterate", v)
    raise FixedPointNotFound(f"no convergence in {max_iterations} iterations (residual {norm:.3g})", v)
