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
    return float(control.norm(system.statespace, p=2))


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
