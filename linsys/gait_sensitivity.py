"""The Gait Sensitivity Norm (section V, eq. 7).

The GSN is the H2 norm of the weighted step-to-step system (input: 1 m of floor
height, output: step-time deviation over 0.2 T*), computed by python-control.
Its reciprocal predicts the floor-height disturbance at which a fall becomes
likely; it is reported in millimetres.
"""

from __future__ import annotations

import math

import control
import numpy as np


class UnstableGait(Exception):
    """The H2 norm is infinite: a Floquet multiplier lies on or outside the unit circle."""


def gait_sensitivity_norm(system) -> float:
    """H2 norm of ``system.statespace`` [1/m].

    Raises
    ------
    UnstableGait
        When the step-to-step system is not asymptotically stable.
    """
    radius = float(np.max(np.abs(np.linalg.eigvals(system.A))))
    if radius >= 1.0:
        raise UnstableGait(f"spectral radius {radius:.4f} >= 1: the H2 norm is infinite")
    ss = system.statespace
    value = float(control.norm(ss, p=2, print_warning=False))
    if math.isfinite(value):
        return value
    # python-control (0.10) reports inf when the controllability Gramian is singular and
    # rounding leaves an eigenvalue a hair below zero (a state the floor cannot excite,
    # such as a multiplier of exactly zero): solve the same Lyapunov equation and accept
    # it when it is positive semidefinite to rounding
    A, B, C, D = (np.asarray(m) for m in (ss.A, ss.B, ss.C, ss.D))
    P = control.dlyap(A, B @ B.T)
    P = 0.5 * (P + P.T)
    eigenvalues = np.linalg.eigvalsh(P)
    if eigenvalues.min() < -1e-9 * max(1.0, eigenvalues.max()):
        raise UnstableGait(
            f"the controllability Gramian is indefinite (eigenvalue {eigenvalues.min():.3g}) "
            f"although the spectral radius is {radius:.4f}"
        )
    return float(np.sqrt(np.trace(C @ P @ C.T + D @ D.T)))


def inverse_gsn_mm(system) -> float:
    """``1 / GSN`` [mm]: the predicted floor disturbance for a likely fall."""
    return 1000.0 / gait_sensitivity_norm(system)


def gsn_by_sum(system, terms: int = 10_000) -> float:
    """Eq. (7) evaluated as its series, for checking the H2 norm."""
    ss = system.statespace
    A, B, C, D = (np.asarray(m) for m in (ss.A, ss.B, ss.C, ss.D))
    total = float(np.trace(D.T @ D))
    x = B.copy()
    for _ in range(terms):
        y = C @ x
        total += float(np.trace(y.T @ y))
        x = A @ x
    return math.sqrt(total)


def gsn_gradient(system, derivatives) -> tuple:
    """The GSN and its derivatives with respect to design parameters.

    ``derivatives``: per parameter, ``(dA, dB, dC, dD)``, the derivatives of the
    unweighted matrices (the weights held fixed).  With the weighted matrices, the
    Gramian ``P = A P A^T + B B^T`` and its adjoint ``Q = A^T Q A + C^T C``,

        d GSN^2 = tr(Q (dA P A^T + A P dA^T + dB B^T + B dB^T)) + 2 tr(dC P C^T) + 2 tr(dD D^T)

    (the derivative of a discrete Lyapunov equation; both Gramians by python-control).
    Returns ``(GSN [per unit input], array of dGSN / dparameter)``.

    Raises
    ------
    UnstableGait
        When a Floquet multiplier lies on or outside the unit circle.
    """
    radius = float(np.max(np.abs(np.linalg.eigvals(system.A))))
    if radius >= 1.0:
        raise UnstableGait(f"spectral radius {radius:.4f} >= 1: the H2 norm is infinite")
    A, B, C, D = system.weighted()
    w_in, w_out = system.input_scales, 1.0 / system.output_scales
    P = control.dlyap(A, B @ B.T)
    Q = control.dlyap(A.T, C.T @ C)
    P, Q = 0.5 * (P + P.T), 0.5 * (Q + Q.T)
    value = float(np.sqrt(max(np.trace(C @ P @ C.T + D @ D.T), 0.0)))
    grads = []
    for dA, dB, dC, dD in derivatives:
        dB, dC, dD = dB * w_in, dC * w_out[:, None], dD * w_out[:, None] * w_in
        forcing = dA @ P @ A.T + A @ P @ dA.T + dB @ B.T + B @ dB.T
        d_squared = np.trace(Q @ forcing) + 2 * np.trace(dC @ P @ C.T) + 2 * np.trace(dD @ D.T)
        grads.append(0.5 * d_squared / value)
    return value, np.array(grads)


def gsn_estimate(step_time_deviations, step_time: float, floor_step: float) -> float:
    """Eq. (8): the GSN [per unit of floor_step] from a measured response to one floor step.

    ``step_time_deviations`` [time units] of the steps from the disturbed one on, against a
    step time ``step_time`` (the nominal, or on a robot the step before the disturbance),
    weighted by 0.2 of it as the GSN's output is."""
    deviations = np.asarray(step_time_deviations, dtype=float)
    if not (step_time > 0 and floor_step > 0 and len(deviations)):
        raise ValueError(
            f"eq. (8) needs deviations, a positive step time and floor step, got {len(deviations)} "
            f"deviations, {step_time!r} and {floor_step!r}"
        )
    return float(np.sqrt(np.sum((deviations / (0.2 * step_time)) ** 2)) / floor_step)
