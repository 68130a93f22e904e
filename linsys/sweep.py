"""Analyses over many gaits: the retraction-speed sweep and the parameter study.

``analyse_gait`` runs the whole chain on one walker (fixed point, Floquet,
step-to-step system, GSN, impulse response); a sweep maps it over retraction
speeds, locates the stable range's edges by bisection on the spectral radius
and the GSN optimum by a bounded scalar search.  Nothing here knows which
walker it analyses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar

from symbolic.fixed_point import FixedPoint, FixedPointNotFound, fixed_point
from symbolic.models import NO_GAIT

from .floquet import FloquetAnalysis, floquet_analysis
from .gait_sensitivity import UnstableGait, inverse_gsn_mm
from .impulse_response import ImpulseResponse, first_step_energy_share, linear_impulse_response
from .step_to_step import PAPER_SPEC, AnalysisSpec, StepToStepSystem, step_to_step_system


@dataclass(frozen=True)
class GaitAnalysis:
    """The analysis chain's results for one gait (``None`` where it does not exist).

    ``impulse_response`` is the linear response to a 4 mm step-down (eq. 6);
    ``first_step_energy_share`` the share of that disturbance's energy left after
    the disturbed step (section IV-C).
    """

    walker: object
    fixed_point: FixedPoint | None
    floquet: FloquetAnalysis | None
    system: StepToStepSystem | None
    inverse_gsn_mm: float | None
    impulse_response: ImpulseResponse | None
    failure: str | None = None
    first_step_energy_share: float | None = None

    @property
    def stable(self) -> bool:
        return self.floquet is not None and self.floquet.stable


def analyse_gait(walker, guess=None, spec: AnalysisSpec = PAPER_SPEC) -> GaitAnalysis:
    """Fixed point, Floquet modes, (A, B, C, D), 1/GSN and the linear impulse response.

    The GSN's disturbances and indicators are ``spec``'s (the paper's by default)."""
    try:
        fp = fixed_point(walker, guess)
    except FixedPointNotFound as exc:
        return GaitAnalysis(walker, None, None, None, None, None, exc.reason)
    floquet = floquet_analysis(walker, fp)
    system = step_to_step_system(walker, fp, spec=spec)
    try:
        inverse = inverse_gsn_mm(system)
    except UnstableGait:
        inverse = None
    return GaitAnalysis(
        walker,
        fp,
        floquet,
        system,
        inverse,
        linear_impulse_response(system),
        first_step_energy_share=first_step_energy_share(walker, fp),
    )


@dataclass(frozen=True)
class RetractionSweep:
    """1/GSN and Floquet multipliers over normalized retraction speeds."""

    speeds: np.ndarray
    gaits: tuple
    stable_range: tuple | None  #: (lo, hi) refined to ``tol``; None if no speed is stable
    optimal_speed: float | None
    max_inverse_gsn_mm: float | None


def _analyse_made(make_walker, spec, arguments):
    """Module-level (so picklable for Dask): analyse ``make_walker(*arguments)``; a walker
    whose gait cannot be designed there gives an analysis without a gait and the reason."""
    try:
        walker = make_walker(*np.atleast_1d(arguments))
    except NO_GAIT as exc:
        return GaitAnalysis(None, None, None, None, None, None, getattr(exc, "reason", None) or str(exc))
    return analyse_gait(walker, spec=spec)


def _inverse_gsn_or_zero(make_walker, spec, arguments):
    return _analyse_made(make_walker, spec, arguments).inverse_gsn_mm or 0.0


def _radius(make_walker, spec, speed):
    a = _analyse_made(make_walker, spec, speed)
    return a.floquet.spectral_radius if a.floquet is not None else math.inf


def _edges(make_walker, spec, brackets, tol, mapper):
    """Bisect every ``(stable speed, unstable speed)`` bracket to ``tol``, all brackets
    in step (one ``mapper`` call per round, so they run side by side)."""
    brackets = [list(b) for b in brackets]
    while any(abs(hi - lo) > tol for lo, hi in brackets):
        open_ = [k for k, (lo, hi) in enumerate(brackets) if abs(hi - lo) > tol]
        mids = [0.5 * sum(brackets[k]) for k in open_]
        for k, mid, radius in zip(open_, mids, mapper(partial(_radius, make_walker, spec), mids)):
            brackets[k][0 if radius < 1.0 else 1] = mid
    return [0.5 * (lo + hi) for lo, hi in brackets]


def retraction_sweep(
    make_walker: Callable[[float], object], speeds, tol: float = 1e-4, mapper=map, spec: AnalysisSpec = PAPER_SPEC
) -> RetractionSweep:
    """Analyse ``make_walker(speed)`` for every speed and refine range and optimum.

    Parameters
    ----------
    make_walker : callable
        Normalized retraction speed -> walker.
    speeds : sequence of float
    tol : float
        Resolution of the stable range's edges and of the optimum [-].
    mapper : callable
        ``map``-like function running the per-speed analyses: ``map`` (in this
        process, the default) or :meth:`linsys.execution.Runner.map`; then
        ``make_walker`` must be picklable (a module-level function or a frozen
        dataclass with ``__call__``, not a lambda).
    spec : AnalysisSpec
        The GSN's disturbances and indicators (the paper's by default).
    """
    speeds = np.asarray(sorted(set(float(s) for s in speeds)))
    gaits = tuple(mapper(partial(_analyse_made, make_walker, spec), speeds))
    stable = np.array([g.stable for g in gaits])
    if not stable.any():
        return RetractionSweep(speeds, gaits, None, None, None)
    values = np.array([g.inverse_gsn_mm if g.inverse_gsn_mm is not None else -np.inf for g in gaits])
    best = int(np.argmax(values))
    # the stable interval around the best speed, its edges refined by bisection
    i, j = best, best
    while i > 0 and stable[i - 1]:
        i -= 1
    while j < len(speeds) - 1 and stable[j + 1]:
        j += 1
    brackets = ([(speeds[i], speeds[i - 1])] if i > 0 else []) + (
        [(speeds[j], speeds[j + 1])] if j < len(speeds) - 1 else []
    )
    refined = iter(_edges(make_walker, spec, brackets, tol, mapper))
    lo = next(refined) if i > 0 else speeds[i]
    hi = next(refined) if j < len(speeds) - 1 else speeds[j]
    a, b = speeds[max(best - 1, i)], speeds[min(best + 1, j)]
    if b > a:
        res = minimize_scalar(
            lambda s: -(_analyse_made(make_walker, spec, s).inverse_gsn_mm or 0.0),
            bounds=(a, b),
            method="bounded",
            options={"xatol": tol},
        )
        optimum, peak = float(res.x), float(-res.fun)
        if peak < values[best]:
            optimum, peak = float(speeds[best]), float(values[best])
    else:
        optimum, peak = float(speeds[best]), float(values[best])
    return RetractionSweep(speeds, gaits, (float(lo), float(hi)), optimum, peak)


@dataclass(frozen=True)
class ParameterStudy:
    """Fig. 17: 1/GSN against retraction speed for a grid of step lengths and times."""

    speeds: np.ndarray
    step_lengths: tuple
    step_times: tuple
    inverse_gsn_mm: np.ndarray  #: (n_lengths, n_times, n_speeds), NaN-free: 0 where unstable
    optimal_speed: np.ndarray  #: (n_lengths, n_times)


def parameter_study(
    make_walker: Callable[[float, float, float], object],
    speeds,
    step_lengths,
    step_times,
    mapper=map,
    spec: AnalysisSpec = PAPER_SPEC,
) -> ParameterStudy:
    """1/GSN over ``speeds`` for every (step length, step time); unstable gaits give 0."""
    speeds = np.asarray(speeds, dtype=float)
    grid = [(L, T, s) for L in step_lengths for T in step_times for s in speeds]
    results = list(mapper(partial(_inverse_gsn_or_zero, make_walker, spec), grid))
    values = np.array(results).reshape(len(step_lengths), len(step_times), len(speeds))
    optimum = speeds[np.argmax(values, axis=2)]
    return ParameterStudy(speeds, tuple(step_lengths), tuple(step_times), values, optimum)
