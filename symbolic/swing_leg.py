"""The prescribed swing-leg trajectory and the retraction parameter (shared by every walker).

Section II of the paper: the swing leg is swung forward along a cubic that starts
from the actual interleg angle and rate just after heel strike and ends at a knot
at ``knot_fraction`` (80 %) of the nominal step time, with velocity continuity into a
straight line whose slope is the retraction speed.  The line passes through the
nominal heel-strike point ``(T*, phi*)``, so every retraction speed has the same
nominal gait.

Normalized retraction speed, eq. (1)::

    phibar = (T* / phi*) * dphi/dt   at heel strike

``phi*`` is the signed nominal interleg angle at heel strike, so ``phibar < 0``
means the interleg angle is shrinking at heel strike: the swing leg moves
backwards (retracts) before it lands, whatever the sign convention of angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


def interleg_rate(normalized_speed: float, step_time: float, interleg_angle: float) -> float:
    """Interleg angular rate [rad per time unit] of eq. (1) for ``phibar``."""
    return normalized_speed * interleg_angle / step_time


def normalized_retraction_speed(rate: float, step_time: float, interleg_angle: float) -> float:
    """Eq. (1): ``phibar = T* / phi* * rate`` (dimensionless)."""
    return step_time / interleg_angle * rate


@dataclass(frozen=True)
class SwingLegTrajectory:
    """Desired interleg angle of the swing leg over one step.

    Attributes
    ----------
    step_time : float
        Nominal step time ``T*`` [s, or sqrt(l/g) for the simple walker].
    interleg_angle : float
        Nominal (signed) interleg angle at heel strike ``phi*`` [rad].
    retraction_speed : float
        Normalized retraction speed ``phibar`` of eq. (1) [-].
    knot_fraction : float
        Time of the knot where the final straight line starts, as a fraction of
        ``T*`` [-] (0.8 in the paper).
    """

    step_time: float
    interleg_angle: float
    retraction_speed: float
    knot_fraction: float = 0.8

    def __post_init__(self):
        if not 0.0 < self.knot_fraction < 1.0:
            raise ValueError(f"knot_fraction must lie in (0, 1), got {self.knot_fraction!r}")
        if not self.step_time > 0:
            raise ValueError(f"step_time must be positive, got {self.step_time!r}")

    @property
    def rate(self) -> float:
        """Slope of the final straight line [rad per time unit]."""
        return interleg_rate(self.retraction_speed, self.step_time, self.interleg_angle)

    def parameters(self) -> list[float]:
        """Numbers for :func:`desired_interleg_angle`: ``[T*, phi*, rate, t_knot]``."""
        return [self.step_time, self.interleg_angle, self.rate, self.knot_fraction * self.step_time]


def desired_interleg_angle(t, angle0, rate0, step_time, interleg_angle, rate, t_knot):
    """CasADi expression of the desired interleg angle at time ``t``.

    The cubic on ``[0, t_knot]`` is the Hermite interpolant from ``(angle0, rate0)``
    to the line's value and slope at the knot; after the knot the line
    ``interleg_angle + rate * (t - step_time)``.
    """
    line = interleg_angle + rate * (t - step_time)
    knot_angle = interleg_angle + rate * (t_knot - step_time)
    s = t / t_knot
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    cubic = h00 * angle0 + h10 * t_knot * rate0 + h01 * knot_angle + h11 * t_knot * rate
    return ca.if_else(t < t_knot, cubic, line)


def spline_interleg_angle(t, angle0, rate0, knot_times, knot_angles, step_time, interleg_angle, rate, t_knot):
    """Desired interleg angle through extra knot points (the realistic walker's trajectory).

    A clamped cubic spline runs from ``(0, angle0)`` with slope ``rate0`` through
    the knots ``(knot_times[i], knot_angles[i])`` (C2 at each) to the start of the
    final line at ``t_knot`` with the line's slope ``rate``; after ``t_knot`` the
    line through ``(step_time, interleg_angle)``.  With no extra knots this is
    :func:`desired_interleg_angle`.
    """
    times = [0.0, *knot_times, t_knot]
    values = [angle0, *knot_angles, interleg_angle + rate * (t_knot - step_time)]
    n = len(times) - 1
    if n == 1:
        return desired_interleg_angle(t, angle0, rate0, step_time, interleg_angle, rate, t_knot)
    # interior slopes from second-derivative continuity (a small tridiagonal system)
    h = [times[i + 1] - times[i] for i in range(n)]
    d = [(values[i + 1] - values[i]) / h[i] for i in range(n)]
    slopes = ca.SX.sym("m", n - 1)
    full = [rate0, *[slopes[i] for i in range(n - 1)], rate]
    # for Hermite segments, y''(t_i-) = y''(t_i+) reads:
    # (m_{i-1} + 2 m_i - 3 d_{i-1}) / h_{i-1} = (3 d_i - 2 m_i - m_{i+1}) / h_i
    eqs = ca.vertcat(
        *[
            (full[i - 1] + 2 * full[i] - 3 * d[i - 1]) / h[i - 1] - (3 * d[i] - 2 * full[i] - full[i + 1]) / h[i]
            for i in range(1, n)
        ]
    )
    A = ca.jacobian(eqs, slopes)
    b = -ca.substitute(eqs, slopes, ca.DM.zeros(n - 1))
    solved = ca.solve(A, b)
    full = [rate0, *[solved[i] for i in range(n - 1)], rate]
    out = interleg_angle + rate * (t - step_time)
    for i in reversed(range(n)):
        s = (t - times[i]) / h[i]
        seg = (
            (2 * s**3 - 3 * s**2 + 1) * values[i]
            + (s**3 - 2 * s**2 + s) * h[i] * full[i]
            + (-2 * s**3 + 3 * s**2) * values[i + 1]
            + (s**3 - s**2) * h[i] * full[i + 1]
        )
        out = ca.if_else(t < times[i + 1], seg, out)
    return out


def fitted_retraction_speed(step_times, interleg_angles, step_time: float, interleg_angle: float) -> tuple:
    """The effective retraction speed of Fig. 6 from perturbed steps.

    The least-squares line of the interleg angle at heel strike [rad] against the step
    time over a set of steps; eq. (1) normalizes its slope with the nominal ``T*`` and
    ``phi*`` (both signed alike as the angles, so the sign convention cancels).
    Returns ``(effective speed, slope, offset)``; needs three or more steps of
    different durations.
    """
    times, angles = np.asarray(step_times, float), np.asarray(interleg_angles, float)
    if times.shape != angles.shape or len(times) < 3 or np.ptp(times) == 0:
        raise ValueError(
            f"a fit needs three or more steps of different durations, got {len(times)} step times "
            f"and {len(angles)} angles"
        )
    slope, offset = np.polyfit(times, angles, 1)
    return float(normalized_retraction_speed(slope, step_time, interleg_angle)), float(slope), float(offset)
