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
        raise UnstableGait(f"the controllability Gramian is indefinite (eigenvalue {eigenvalues.min():.3g}) "
                           f"although the spectral radius is {radius:.4f}")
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
