"""Exact first and second derivatives of a compiled hybrid step map, for design gradients.

A :class:`~symbolic.hybrid.HybridStep` integrates its flow with ``steps`` Runge-Kutta
steps in scaled time, so the state at the event time ``T`` is a smooth function
``x(T; v, p)``.  Heel strike is the root ``g(x(T), T, v, h, p) = 0``.  With
``z = (v, h, p)`` every output ``y`` of the step has the total derivative

    dy/dz = y_z - y_T g_z / g_T                               (implicit function theorem)

and, since the event time moves with the design too, the derivative of that Jacobian
with respect to ``w = (v, p)`` is

    d(dy/dz)/dw = (dy/dz)_w + (dy/dz)_T dT/dw,   dT/dw = -g_w / g_T.

CasADi builds both from the phase's own expressions (the same integrator as the step
map, so the numbers are the step map's), once per model; they are evaluated at an
event found by the step map.  This is what the GSN's design gradient needs: A, B, C, D
are blocks of dy/dz, and their derivatives with respect to a parameter are blocks of
the second expression.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .hybrid import HybridStep


class StepSensitivity:
    """``(v, h, p, T) -> (y, dy/dz, d vec(dy/dz) / dw)`` for a :class:`HybridStep`.

    Shapes: ``y`` (n_y,), ``dy/dz`` (n_y, n_v + 1 + n_p) with columns ``(v, h, p)``,
    the second derivative (n_y, n_v + 1 + n_p, n_v + n_p) with last axis ``(v, p)``.
    Rows follow ``hybrid.output_index``.
    """

    def __init__(self, hybrid: HybridStep):
        ph = hybrid.phase
        x, t, v, h, p = ph.state, ph.time, ph.start, ph.floor, ph.params
        self.n_v, self.n_p = v.numel(), p.numel()
        self.index = hybrid.output_index
        T = ca.SX.sym("T")
        flow = ca.Function("flow", [x, t, v, p], [ph.flow])
        n = hybrid.steps
        dt = T / n
        xk = ph.lift
        for k in range(n):
            tk = k * dt
            k1 = flow(xk, tk, v, p)
            k2 = flow(xk + dt / 2 * k1, tk + dt / 2, v, p)
            k3 = flow(xk + dt / 2 * k2, tk + dt / 2, v, p)
            k4 = flow(xk + dt * k3, tk + dt, v, p)
            xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        y_expr = ca.vertcat(*[ca.vec(ph.outputs[k]) for k in hybrid.output_names])
        at_event = ca.Function("at_event", [x, t, v, h, p], [y_expr, ph.guard])
        y, g = at_event(xk, T, v, h, p)
        z = ca.vertcat(v, h, p)
        w = ca.vertcat(v, p)
        g_T = ca.jacobian(g, T)
        first = ca.jacobian(y, z) - ca.jacobian(y, T) @ ca.jacobian(g, z) / g_T
        flat = ca.vec(first)
        second = ca.jacobian(flat, w) - ca.jacobian(flat, T) @ ca.jacobian(g, w) / g_T
        self._function = ca.Function("step_sensitivity", [v, h, p, T], [y, first, second, g])
        self.n_y = int(y_expr.numel())

    def __call__(self, v, h, p, T):
        """Evaluate at an event time ``T`` the step map found (``g`` there is ~0)."""
        y, first, second, g = self._function(v, h, p, T)
        n_z = self.n_v + 1 + self.n_p
        second = np.array(second).reshape(n_z, self.n_y, self.n_v + self.n_p).transpose(1, 0, 2)
        # vec() is column-major: row index runs fastest, so the reshape above reads
        # (column z, row y) blocks; transposed to (y, z, w)
        return np.array(y).ravel(), np.array(first), second, float(g)


@lru_cache(maxsize=None)
def sensitivity_of(hybrid: HybridStep) -> StepSensitivity:
    """One :class:`StepSensitivity` per compiled step map (it takes seconds to build)."""
    return StepSensitivity(hybrid)


__all__ = ["StepSensitivity", "sensitivity_of"]
