"""Actual disturbance rejection on random floors (section V-E, Fig. 19 left).

A **trial** starts on the limit cycle and walks ``steps`` (80) steps over a floor
whose height difference at each step is ``sigma * z_k``, with ``z_k`` standard
normal (or, with ``floor="levels"``, whose level under each footstep is; see
:mod:`symbolic.floor`).  The **disturbance size** is ``2 sigma`` [mm].

**Criteria.**  The paper searches "the size of this disturbance for which the
model manages to successfully finish 97.5 % of the 80 steps without falling".
Four readings are offered (:data:`CRITERIA`); each is a per-trial *miss* ``m_i``
whose mean over the ``N`` trials must not exceed a *target*:

``"mean-fraction"``
    a trial ends at its first fall; ``m_i`` is the fraction of its steps not
    completed; target 0.025 (the mean completed fraction is at least 97.5 %);
``"per-step"``
    after a fall the walker restarts on its limit cycle and walks on over the
    rest of the same floor; ``m_i`` is the trial's number of falls over
    ``steps``; target 0.025 (at most 2.5 % of all steps end in a fall);
``"median-trial"``
    ``m_i`` is 1 if the trial falls before completing ``ceil(0.975 steps)``
    steps (78 of 80), else 0; target 0.5 (the median trial completes them; for
    an even ``N`` the upper of the two middle trials);
``"all-trials"``
    ``m_i`` is 1 if the trial falls at all, else 0; target 0.025 (97.5 % of the
    trials complete every step).

Where a single miss already exceeds the target (fewer than 40 trial-steps
``N steps`` for the first two, fewer than 40 trials for all-trials, a single
trial for median-trial), the criterion reads "no trial misses at all", and the
estimate is where the first miss appears.

**Which is the default.**  :data:`DEFAULT_CRITERION` is the reading that
reproduces Fig. 19 (left), whose actual rejection explains 92 % of the variance
of 1/GSN (R^2 = 0.92) and is "higher than the Gait Sensitivity Norm predicts".
On the simple walker (24 speeds -0.8:0.12:0.04, all stable; 200 trials of 80
steps, seed 0; ``python -m linsys.rejection --compare-criteria``):

==============  =====  ================  ======================  ==============
criterion       R^2    actual / (1/GSN)  above 1/GSN at          best actual
==============  =====  ================  ======================  ==============
mean-fraction   0.967  0.35 to 0.89      0 of 24 speeds          3.82 mm, -0.36
per-step        0.929  1.35 to 4.19      24 of 24 speeds         6.66 mm, -0.24
median-trial    0.951  0.90 to 1.28      21 of 24 speeds         5.22 mm, -0.32
all-trials      0.965  0.23 to 0.84      0 of 24 speeds          3.71 mm, -0.36
==============  =====  ================  ======================  ==============

(1/GSN peaks at -0.36, 4.67 mm.)  Only the per-step reading lies above 1/GSN at
every speed, and its R^2 is the nearest to 0.92; it is the default.  Its curve
is flat at the top: 6.52 mm (95 % CI 6.34 to 6.65) at the GSN optimum against
6.66 mm (6.52 to 6.78) at -0.24.

**Estimator.**  Trials use fixed normal sequences (common random numbers: trial
``i`` always uses the sequence seeded by ``(seed, i)``, at every size and every
retraction speed).  Let ``M(s)`` be the mean miss at size ``s``.  The actual
disturbance rejection is the size where ``M`` rises through the target, located
to ``tolerance_mm`` by a bracketing root search on ``log M(s) - log target``
(the ITP method, which keeps the crossing bracketed like bisection but needs
fewer sizes; ``symbolic.roots``; a size with no miss counts as a miss below
both ``0.5 / (N steps)`` and half the target).  Its value is the linear
interpolation of ``M`` at the crossing between the evaluated sizes that bracket
it.  The **confidence interval** is the bootstrap percentile interval: the
trials are resampled with replacement ``bootstrap`` times, and the same
estimator is applied to each resample's ``M`` at the evaluated sizes; a
resample that misses at no evaluated size counts at the largest one (a lower
bound of its crossing; :attr:`RejectionEstimate.censored` gives their share).
So that a resample's crossing is interpolated between nearby sizes, sizes at
0.85, 0.93 and 1.07 times the estimate are evaluated too, unless one is already
close, and where as many resamples as the interval's lower tail miss at the
smallest evaluated size, 0.85 times that size as well (the search walks the
guess first and half of it only where the guess misses).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from symbolic.fixed_point import FixedPointNotFound, fixed_point
from symbolic.floor import check_floor_kind, floor_heights, floor_normals  # noqa: F401  (floor_normals: API)
from symbolic.models import NO_GAIT, build_walker
from symbolic.realistic_walker import RealisticSetup
from symbolic.roots import bracket_root
from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters
from symbolic.walker import FallKind

from .cli import (
    BadInput,
    Parser,
    add_control_option,
    add_count_option,
    add_execution_options,
    add_friction_option,
    add_gait_options,
    add_model_option,
    add_output_options,
    add_push_off_options,
    add_speeds_option,
    add_time_step_option,
    bad_input,
    check_out_folder,
    check_realistic_options,
    dump_json,
    join_negative_values,
    make_runner,
    parse_speeds,
    positive,
    realistic_control,
    run,
    whole,
)
from .gait_sensitivity import UnstableGait, inverse_gsn_mm
from .step_to_step import step_to_step_system

#: the readings of "finish 97.5 % of the 80 steps", with the largest mean miss each allows
CRITERIA = {
    "mean-fraction": Fraction(1, 40),
    "per-step": Fraction(1, 40),
    "median-trial": Fraction(1, 2),
    "all-trials": Fraction(1, 40),
}
#: the reading that reproduces Fig. 19 (left); see the module docstring for the numbers
DEFAULT_CRITERION = "per-step"
#: share of the steps the paper asks a trial to finish
TARGET_FRACTION = 0.975
#: sizes, relative to the estimate, evaluated (if no evaluated size is near) to carry the bootstrap
SUPPORT = (0.85, 0.93, 1.07)


def add_criterion_option(parser, purpose: str) -> None:
    """``--criterion NAME``: one of :data:`CRITERIA`, default :data:`DEFAULT_CRITERION`; ``purpose``
    says what it decides in this command (argparse's ``%%`` for a percent sign)."""
    parser.add_argument(
        "--criterion",
        choices=tuple(CRITERIA),
        default=DEFAULT_CRITERION,
        help=f"{purpose}: mean-fraction (the mean over trials of the fraction of steps completed "
        "before the first fall is at least 0.975), per-step (at most 2.5 %% of all steps end in a "
        "fall, the walker restarting on its limit cycle after each), median-trial (the median trial "
        "completes ceil(0.975 steps) steps), all-trials (97.5 %% of the trials complete every step); "
        f"default {DEFAULT_CRITERION}",
    )


def check_counts(**counts) -> None:
    """A ValueError naming the first of ``counts`` (name -> value) that is not a positive whole number."""
    for name, value in counts.items():
        if not (isinstance(value, (int, np.integer)) and value > 0):
            raise ValueError(f"{name} must be a positive whole number, got {value!r}")


def check_size(size_mm) -> float:
    """``size_mm`` if it is a positive finite floor size [mm], else a ValueError naming it."""
    if not (isinstance(size_mm, (int, float, np.floating)) and math.isfinite(size_mm) and size_mm > 0):
        raise ValueError(f"size_mm must be a positive floor size [mm], got {size_mm!r}")
    return float(size_mm)


def check_criterion(criterion: str) -> str:
    """``criterion`` if it is one of :data:`CRITERIA`, else a ValueError that names it."""
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; choose from {', '.join(CRITERIA)}")
    return criterion


def walk(walker, start, heights):
    """Walk over the floor ``heights`` [model length units]: (steps completed, the Fall or None).

    Every walker walks itself (:meth:`symbolic.walker.Walker.walk`): the seven-link walker
    carries more state from step to step than its step-to-step coordinates."""
    return walker.walk(start, heights)


def falls_on(walker, start, heights) -> list:
    """Walk over ``heights``, restarting from ``start`` after every fall: each fall as
    ``(steps from its start or restart, the falling step included; the Fall)``.

    The step that ends in a fall counts as walked; the walker starts again on its limit
    cycle at the next step of the same floor."""
    k, falls = 0, []
    while k < len(heights):
        done, fall = walk(walker, start, heights[k:])
        if fall is None:
            break
        falls.append((done + 1, fall))
        k += done + 1
    return falls


def walk_on(walker, start, heights):
    """Walk over ``heights`` as :func:`falls_on` does: ``(steps completed before the first
    fall, the kinds of every fall)``."""
    falls = falls_on(walker, start, heights)
    return (falls[0][0] - 1 if falls else len(heights)), [fall.kind.value for _, fall in falls]


def trial_heights(walker, size_mm: float, normals: np.ndarray, floor: str = "differences") -> np.ndarray:
    """The floors of the trials at disturbance size ``size_mm`` [mm] (= 2 sigma), in the
    walker's length unit: ``normals`` ``(trials, steps)`` scaled, as ``floor`` says."""
    return floor_heights(normals, size_mm / 2 / 1000 / walker.length_unit, floor)


def _count(kinds) -> dict:
    out = {kind.value: 0 for kind in FallKind}
    for kind in kinds:
        out[kind] += 1
    return out


@dataclass(frozen=True)
class Level:
    """All trials at one disturbance size.

    Attributes
    ----------
    completed : ndarray of int
        Steps each trial completed before its first fall.
    steps : int
        Steps per trial.
    falls : dict
        First falls by kind (how many trials fell, and how).
    restart_falls : ndarray of int or None
        Falls of each trial when it restarts after every fall (None: not walked on).
    restart_kinds : dict or None
        Those falls by kind, summed over the trials.
    """

    completed: np.ndarray
    steps: int
    falls: dict
    restart_falls: np.ndarray | None = None
    restart_kinds: dict | None = None

    @property
    def fractions(self) -> np.ndarray:
        """Fraction of its steps each trial completed before its first fall."""
        return self.completed / self.steps

    def misses(self, criterion: str) -> tuple:
        """Each trial's miss under ``criterion`` as ``(whole numerators, denominator)``.

        Whole numbers keep the comparison with the target exact."""
        check_criterion(criterion)
        if criterion == "mean-fraction":
            return self.steps - self.completed, self.steps
        if criterion == "per-step":
            if self.restart_falls is None:
                raise ValueError("the per-step criterion needs trials walked on after each fall (restart=True)")
            return self.restart_falls, self.steps
        if criterion == "median-trial":
            return (self.completed < math.ceil(TARGET_FRACTION * self.steps)).astype(int), 1
        return (self.completed < self.steps).astype(int), 1

    def fall_kinds(self, criterion: str) -> dict:
        """The falls the criterion counts, by kind: every fall for per-step, else first falls."""
        return dict(self.restart_kinds) if criterion == "per-step" else dict(self.falls)


def evaluate_level(
    walker, start, size_mm: float, normals: np.ndarray, floor: str = "differences", restart: bool = False
) -> Level:
    """Walk every trial at disturbance size ``size_mm`` [mm] (= 2 sigma).

    With ``restart`` each trial walks on after a fall (from ``start``, over the rest of
    its floor), as the per-step criterion needs; otherwise it ends at its first fall."""
    steps = normals.shape[1]
    completed, first, counts, every = [], [], [], []
    for heights in trial_heights(walker, size_mm, normals, floor):
        if restart:
            done, kinds = walk_on(walker, start, heights)
            counts.append(len(kinds))
            every += kinds
            first += kinds[:1]
        else:
            done, fall = walk(walker, start, heights)
            if fall is not None:
                first.append(fall.kind.value)
        completed.append(done)
    return Level(
        np.array(completed, dtype=int),
        steps,
        _count(first),
        np.array(counts, dtype=int) if restart else None,
        _count(every) if restart else None,
    )


def _met(total, trials: int, denominator: int, target: Fraction):
    """Whether the mean miss ``total / (trials denominator)`` is at most ``target``, exactly."""
    return total * target.denominator <= target.numerator * trials * denominator


def _crossing(sizes: np.ndarray, numerators: np.ndarray, denominator: int, target: Fraction) -> tuple:
    """Size where the mean miss first rises above ``target``, interpolated: ``(size, censored)``.

    ``numerators``: (sizes, trials) whole misses over ``denominator``; sizes ascending.
    ``censored`` is True when no size misses: the size returned, the largest, is then a
    lower bound of the crossing."""
    trials = numerators.shape[1]
    total = numerators.sum(axis=1)
    missed = np.nonzero(~_met(total, trials, denominator, target))[0]
    if missed.size == 0:
        return float(sizes[-1]), True
    k = int(missed[0])
    if k == 0:
        return float(sizes[0]), False
    mean = total / (trials * denominator)
    s0, s1, m0, m1 = sizes[k - 1], sizes[k], mean[k - 1], mean[k]
    return float(s0 + (s1 - s0) * (float(target) - m0) / (m1 - m0)), False


@dataclass(frozen=True)
class RejectionEstimate:
    """Actual disturbance rejection of one gait under one criterion.

    Attributes
    ----------
    criterion : str
        One of :data:`CRITERIA`.
    size_mm : float
        Disturbance size (2 sigma) [mm] at which the mean miss rises through the target.
    ci_mm : tuple
        Bootstrap percentile confidence interval [mm].
    sizes_mm : ndarray
        Every size the estimate evaluated [mm], ascending.
    mean_miss : ndarray
        Mean miss at each of those sizes (the criterion's statistic; met where at most
        the target).
    mean_fraction : ndarray
        Mean fraction of steps completed before the first fall at each of those sizes.
    falls_at_estimate : dict
        Falls by kind at the largest evaluated size that met the target.
    falls_past_estimate : dict
        Falls by kind at the smallest evaluated size that missed it.
    censored : float
        Share of the bootstrap resamples that missed at no evaluated size.
    """

    criterion: str
    size_mm: float
    ci_mm: tuple
    sizes_mm: np.ndarray
    mean_miss: np.ndarray
    mean_fraction: np.ndarray
    falls_at_estimate: dict
    falls_past_estimate: dict
    censored: float


def actual_rejection(
    walker,
    start,
    *,
    steps: int = 80,
    trials: int = 200,
    seed: int = 0,
    tolerance_mm: float = 0.01,
    guess_mm: float = 4.0,
    bootstrap: int = 1000,
    confidence: float = 0.95,
    floor: str = "differences",
    criterion: str = DEFAULT_CRITERION,
    cache: dict | None = None,
) -> RejectionEstimate:
    """Bracketing search on the criterion's mean miss with common random numbers (module docstring).

    Parameters
    ----------
    walker, start
        The walker and its fixed point's state (the start of every trial and restart).
    steps, trials : int
        Steps per trial and trials per size.
    seed : int
        Seed of the floor sequences.
    tolerance_mm : float
        Width [mm] of the final bracket around the crossing.
    guess_mm : float
        Where the search starts [mm] (the 1/GSN prediction).
    bootstrap : int
        Resamples for the confidence interval.
    confidence : float
        Confidence level of the interval, in (0, 1).
    floor : str
        ``"differences"`` or ``"levels"`` (:mod:`symbolic.floor`).
    criterion : str
        One of :data:`CRITERIA`.
    cache : dict, optional
        Levels by size [mm], shared by estimates of the same walker, trials and floor
        under several criteria, so that no size is walked twice (a per-step estimate walks
        again, on after each fall, where a cached level ended at first falls).  Each
        estimate uses only the sizes its own search asked for.
    """
    check_counts(steps=steps, trials=trials, bootstrap=bootstrap)
    if not tolerance_mm > 0:
        raise ValueError(f"tolerance_mm must be positive, got {tolerance_mm!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie between 0 and 1, got {confidence!r}")
    if not (math.isfinite(guess_mm) and guess_mm > 0):
        raise ValueError(f"guess_mm must be a positive size in mm, got {guess_mm!r}")
    check_floor_kind(floor)
    check_criterion(criterion)
    target = CRITERIA[criterion]
    restart = criterion == "per-step"  # only this reading walks on after a fall
    normals = floor_normals(seed, trials, steps)
    cache = {} if cache is None else cache
    asked = set()
    # a size with no miss: below every miss a trial can have and below the target, so that
    # "no fall at all" always meets the criterion, whatever trials x steps
    log_none = min(math.log(0.5 / (trials * steps)), math.log(0.5 * float(target)))

    def level(size):
        if size not in cache or (restart and cache[size].restart_falls is None):
            cache[size] = evaluate_level(walker, start, size, normals, floor, restart=restart)
        asked.add(size)
        return cache[size]

    def margin(size):
        """log(target) - log(mean miss): positive where the criterion holds, <= 0 where it fails."""
        numerators, denominator = level(size).misses(criterion)
        total = int(numerators.sum())
        mean = total / (trials * denominator)
        value = math.log(float(target)) - (math.log(mean) if total > 0 else log_none)
        # exactly at the target the criterion holds: keep the sign of the exact comparison
        return max(value, 1e-12) if _met(total, trials, denominator, target) else min(value, 0.0)

    # bracket the crossing around the guess (the GSN's prediction), then shrink the bracket.
    # The guess is walked first: where it meets the criterion the bracket grows upwards from
    # it and half the guess is never walked (the same bracket, one size fewer)
    lo, hi = 0.5 * guess_mm, guess_mm
    m_hi = margin(hi)
    m_lo = m_hi if m_hi > 0 else margin(lo)
    while m_lo <= 0:
        hi, m_hi, lo = lo, m_lo, 0.5 * lo
        if lo < tolerance_mm:
            lo, m_lo = 0.0, margin(0.0)
            if m_lo <= 0:
                raise RuntimeError(
                    f"the walker misses the {criterion} criterion on a flat floor: its gait is not a stable limit cycle"
                )
            break
        m_lo = margin(lo)
    while m_hi > 0:
        lo, m_lo, hi = hi, m_hi, 2 * hi
        if hi > 1e4:
            raise RuntimeError("the walker survives floors of over 10 m: check the model")
        m_hi = margin(hi)
    lo, hi = bracket_root(margin, lo, hi, m_lo, m_hi, tolerance_mm)

    def table():
        sizes = np.array(sorted(asked))
        rows = [cache[s].misses(criterion) for s in sizes]
        return sizes, np.array([r[0] for r in rows]), rows[0][1]  # (n_sizes, trials) numerators

    sizes, numerators, denominator = table()
    estimate, _ = _crossing(sizes, numerators, denominator, target)
    # support for the bootstrap: a resample's crossing is interpolated between evaluated
    # sizes, so there must be sizes across the likely spread, not only at the bracket
    for factor in SUPPORT:
        size = estimate * factor
        if size > 0 and np.min(np.abs(sizes - size)) > 0.4 * abs(factor - 1) * estimate:
            level(size)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2**31 - 1]))
    picks = rng.integers(0, trials, size=(bootstrap, trials))
    alpha = (1 - confidence) / 2
    while True:
        sizes, numerators, denominator = table()
        # a resample that misses at the smallest size walked would count there, whatever
        # its crossing below: where as many as the interval's tail do, walk a smaller size
        below = sum(not _met(int(numerators[0, pick].sum()), trials, denominator, target) for pick in picks)
        if below < alpha * bootstrap or sizes[0] <= tolerance_mm:
            break
        level(SUPPORT[0] * sizes[0])
    boot = [_crossing(sizes, numerators[:, pick], denominator, target) for pick in picks]
    values = [b[0] for b in boot]
    ci = (float(np.quantile(values, alpha)), float(np.quantile(values, 1 - alpha)))
    return RejectionEstimate(
        criterion,
        estimate,
        ci,
        sizes,
        numerators.sum(axis=1) / (trials * denominator),
        np.array([cache[s].fractions.mean() for s in sizes]),
        cache[lo].fall_kinds(criterion) if lo in cache else _count(()),
        cache[hi].fall_kinds(criterion),
        float(np.mean([b[1] for b in boot])),
    )


def _estimate_row(est: RejectionEstimate) -> dict:
    return {
        "actual_rejection_mm": est.size_mm,
        "ci_mm": list(est.ci_mm),
        "falls_at_estimate": est.falls_at_estimate,
        "falls_past_estimate": est.falls_past_estimate,
        "censored": est.censored,
    }


def estimator_options(arguments: dict, guess_mm: float) -> dict:
    """The keyword arguments of :func:`actual_rejection` that a task's ``arguments`` carry
    (``steps``, ``trials``, ``seed``, ``tolerance_mm``, ``bootstrap``, optionally ``floor``),
    with the search starting from ``guess_mm``."""
    keys = ("steps", "trials", "seed", "tolerance_mm", "bootstrap")
    return {**{k: arguments[k] for k in keys}, "floor": arguments.get("floor", "differences"), "guess_mm": guess_mm}


def rejection_task(arguments: dict) -> dict:
    """One retraction speed: its gait, 1/GSN and actual rejection, as a JSON-ready dict.

    ``arguments``: ``model``, ``parameters`` (walker fields, with ``retraction_speed``),
    ``steps``, ``trials``, ``seed``, ``tolerance_mm``, ``bootstrap``, ``floor``,
    ``criterion`` (the headline estimate) and ``compare`` (True: the estimate under
    every criterion too, in ``"criteria"``, from the same trials).
    """
    criterion = check_criterion(arguments.get("criterion", DEFAULT_CRITERION))
    compare = bool(arguments.get("compare", False))
    row = {
        "retraction_speed": arguments["parameters"].get("retraction_speed"),
        "stable": False,
        "criterion": criterion,
        "inverse_gsn_mm": None,
        "actual_rejection_mm": None,
        "ci_mm": None,
    }
    try:
        walker = build_walker(arguments["model"], arguments["parameters"])
    except NO_GAIT as exc:  # no gait designed at this speed: a row that says why
        row["failure"] = getattr(exc, "reason", None) or str(exc)
        return row
    try:
        fp = fixed_point(walker)
    except FixedPointNotFound as exc:
        row["failure"] = exc.reason
        return row
    try:
        inverse = inverse_gsn_mm(step_to_step_system(walker, fp))
    except UnstableGait as exc:
        row["failure"] = str(exc)
        return row
    # the criteria share the walks at sizes more than one asks for; only per-step walks on
    # after a fall, at the sizes it asks for (the others read the same first falls)
    cache = {}
    options = dict(estimator_options(arguments, inverse), cache=cache)
    est = actual_rejection(walker, fp.state, criterion=criterion, **options)
    row.update(
        stable=True,
        inverse_gsn_mm=inverse,
        **_estimate_row(est),
        sizes_mm=est.sizes_mm.tolist(),
        mean_miss=est.mean_miss.tolist(),
        mean_fraction=est.mean_fraction.tolist(),
    )
    if compare:
        row["criteria"] = {
            name: _estimate_row(
                est if name == criterion else actual_rejection(walker, fp.state, criterion=name, **options)
            )
            for name in CRITERIA
        }
    return row


def _actual(row: dict, criterion: str | None):
    """A row's actual rejection [mm]: its headline estimate, or the one under ``criterion``."""
    if criterion is None or row.get("criterion") == criterion:
        return row["actual_rejection_mm"]
    if criterion not in row.get("criteria", {}):
        raise ValueError(
            f"the sweep holds no estimate under the criterion {criterion!r}: run it with compare_criteria=True"
        )
    return row["criteria"][criterion]["actual_rejection_mm"]


def r_squared(rows, criterion: str | None = None) -> float | None:
    """Coefficient of determination of the linear relation between 1/GSN and actual rejection.

    ``criterion``: the rows' estimate under that criterion instead of their headline one."""
    pairs = [(r["inverse_gsn_mm"], _actual(r, criterion)) for r in rows if r["actual_rejection_mm"] is not None]
    if len(pairs) < 3:
        return None
    x, y = np.array(pairs).T
    r = np.corrcoef(x, y)[0, 1]
    return float(r * r) if math.isfinite(r) else None


def criterion_summary(rows, criterion: str) -> dict:
    """How one criterion's actual rejection compares with 1/GSN over a sweep's stable rows.

    Returns ``r2``, the range of actual / (1/GSN) (``ratio_min``, ``ratio_max``), the
    speed with the highest actual rejection (``best_speed``, ``best_mm`` [mm]) and the
    speed with the highest 1/GSN (``gsn_best_speed``)."""
    check_criterion(criterion)
    stable = [r for r in rows if r["actual_rejection_mm"] is not None]
    if not stable:
        return {
            "r2": None,
            "ratio_min": None,
            "ratio_max": None,
            "best_speed": None,
            "best_mm": None,
            "gsn_best_speed": None,
        }
    actual = [_actual(r, criterion) for r in stable]
    ratios = [a / r["inverse_gsn_mm"] for a, r in zip(actual, stable)]
    best = int(np.argmax(actual))
    return {
        "r2": r_squared(stable, criterion),
        "ratio_min": float(min(ratios)),
        "ratio_max": float(max(ratios)),
        "best_speed": stable[best]["retraction_speed"],
        "best_mm": float(actual[best]),
        "gsn_best_speed": max(stable, key=lambda r: r["inverse_gsn_mm"])["retraction_speed"],
    }


def rejection_sweep(
    model: str,
    parameters: dict,
    speeds,
    *,
    steps: int = 80,
    trials: int = 200,
    seed: int = 0,
    tolerance_mm: float = 0.01,
    bootstrap: int = 1000,
    floor: str = "differences",
    criterion: str = DEFAULT_CRITERION,
    compare_criteria: bool = False,
    scheduler: str | None = None,
    workers: int | None = None,
    runner=None,
    store=None,
) -> dict:
    """Fig. 19 (left): 1/GSN and actual rejection for every speed, and their R^2.

    ``criterion`` is the reading of the paper's 97.5 % (:data:`CRITERIA`); with
    ``compare_criteria`` every row also holds the estimate under every criterion
    (``"criteria"``) and the report their summaries (:func:`criterion_summary`).
    Runs in this process unless ``scheduler`` (a Dask scheduler address) or
    ``workers`` (a local cluster) is given, or an open ``runner``
    (:class:`~linsys.execution.Runner`) is passed.  With ``store`` (a folder or a
    :class:`~linsys.execution.ResultStore`) finished speeds are kept and a rerun
    skips them.
    """
    from .execution import ResultStore, Runner, task_key

    check_criterion(criterion)
    tasks = [
        {
            "model": model,
            "parameters": {**parameters, "retraction_speed": float(s)},
            "steps": steps,
            "trials": trials,
            "seed": seed,
            "tolerance_mm": tolerance_mm,
            "bootstrap": bootstrap,
            "floor": floor,
            "criterion": criterion,
            "compare": bool(compare_criteria),
        }
        for s in speeds
    ]
    keys = [task_key("rejection", t) for t in tasks]
    if store is not None and not isinstance(store, ResultStore):
        store = ResultStore(store)
    own = runner is None
    runner = runner or Runner(scheduler=scheduler, workers=workers)
    try:
        rows = runner.map(rejection_task, tasks, store=store, keys=keys if store else None, label="rejection")
    finally:
        if own:
            runner.close()
    report = {
        "model": model,
        # the walker's settings (its gait, a friction coefficient, a controller), so that a
        # saved report says which walker it measured
        "parameters": {k: v for k, v in (parameters or {}).items() if v is not None},
        "steps": steps,
        "trials": trials,
        "seed": seed,
        "floor": floor,
        "criterion": criterion,
        "sweep": rows,
        "r2": r_squared(rows),
    }
    if compare_criteria:
        report["criteria"] = {name: criterion_summary(rows, name) for name in CRITERIA}
    return report


# --------------------------------------------------------------------------- the command line
DEFAULT_REJECTION_SPEEDS = {"simple": "-0.8:0.12:0.04", "realistic": "-1.3:0.3:0.1"}
#: trials per size by default: a realistic step costs about 1000 times a simple one
DEFAULT_TRIALS = {"simple": 200, "realistic": 50}
#: steps per trial, the paper's 80 for every model (fewer on request, and reported as fewer)
PAPER_STEPS = 80
DEFAULT_STEPS = {"simple": PAPER_STEPS, "realistic": PAPER_STEPS}


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser (no work done)."""
    p = Parser(
        prog="python -m linsys.rejection",
        description="Actual disturbance rejection on random floors against 1/GSN (Fig. 19 left): the largest "
        "floor disturbance (2 sigma) at which the walker completes 97.5 % of its steps, in one of "
        "four readings (--criterion).",
    )
    add_model_option(p, ("simple", "realistic"))
    add_speeds_option(p, DEFAULT_REJECTION_SPEEDS)
    add_count_option(
        p, "trials", None, "trials per size (" + ", ".join(f"{m} {n}" for m, n in DEFAULT_TRIALS.items()) + ")"
    )
    add_count_option(p, "steps", None, f"steps per trial (the paper's {PAPER_STEPS} for every model)")
    p.add_argument("--seed", type=whole("seed", 0), default=0, help="seed of the floor sequences (0)")
    p.add_argument(
        "--tolerance-mm",
        type=positive("tolerance"),
        default=0.01,
        help="bisection resolution of the disturbance size [mm] (0.01)",
    )
    p.add_argument(
        "--bootstrap",
        type=whole("bootstrap"),
        default=1000,
        help="bootstrap resamples for the confidence interval (1000)",
    )
    p.add_argument(
        "--floor",
        choices=("differences", "levels"),
        default="differences",
        help="Gaussian per-step height differences (default) or Gaussian floor levels",
    )
    add_criterion_option(p, "the reading of 'finish 97.5 %% of the steps' the actual rejection is estimated under")
    p.add_argument(
        "--compare-criteria",
        action="store_true",
        help="also estimate every other criterion from the same trials, with R^2 and actual/(1/GSN) per criterion",
    )
    add_gait_options(p)
    add_time_step_option(p)
    add_push_off_options(p)
    add_friction_option(p)
    add_control_option(p)
    add_output_options(
        p,
        Path("rejection"),
        "folder for finished results (reused by reruns) and the figure (rejection/)",
        figures="the figure",
    )
    add_execution_options(p, "default: a local cluster with one worker per CPU")
    return p


#: the largest working set one speed's estimate may take: its floors (trials x steps normals)
#: and its bootstrap picks (bootstrap x trials indices), 8 bytes each
MEMORY_LIMIT_BYTES = 2**30


def _check_rejection_size(trials, steps, bootstrap):
    need = 8 * (trials * steps + bootstrap * trials)
    if need > MEMORY_LIMIT_BYTES:
        raise BadInput(
            f"--trials {trials} with --steps {steps} and --bootstrap {bootstrap} need about "
            f"{need / 2**30:.3g} GiB per speed; the limit is {MEMORY_LIMIT_BYTES / 2**30:g} GiB "
            "(8 bytes x (trials x steps + bootstrap x trials))"
        )


def run_rejection(args) -> dict:
    from .execution import ResultStore

    speeds = args.speeds if args.speeds is not None else parse_speeds(DEFAULT_REJECTION_SPEEDS[args.model])
    trials = args.trials if args.trials is not None else DEFAULT_TRIALS[args.model]
    steps = args.steps if args.steps is not None else DEFAULT_STEPS[args.model]
    _check_rejection_size(trials, steps, args.bootstrap)
    check_realistic_options(args)
    check_out_folder(args.out)
    try:
        if args.model == "realistic":
            parameters = {"step_length": args.step_length, "froude": args.froude, "dt": args.dt}
        else:
            parameters = {"step_length": args.step_length, "froude": args.froude, "leg_length": args.leg_length}
        # only when asked, so that finished results of the constant push-off keep their keys
        if args.push_off_gain:
            parameters["push_off_gain"] = args.push_off_gain
        if args.push_off_maximum is not None:
            parameters["push_off_maximum"] = args.push_off_maximum
        if args.friction is not None:
            parameters["friction"] = args.friction
        if args.control:
            parameters["control"] = realistic_control(args)
        if args.model == "realistic":
            RealisticSetup(**parameters)
        else:
            SimpleWalker(SimpleWalkerParameters(**parameters))
    except ValueError as exc:
        raise bad_input(exc) from None
    store = ResultStore(args.out / "tasks")
    auto = min(os.cpu_count() or 1, len(speeds)) if len(speeds) > 1 else None
    with make_runner(args, progress=not args.json, auto_workers=auto) as runner:
        report = rejection_sweep(
            args.model,
            parameters,
            speeds,
            steps=steps,
            trials=trials,
            seed=args.seed,
            tolerance_mm=args.tolerance_mm,
            bootstrap=args.bootstrap,
            floor=args.floor,
            criterion=args.criterion,
            compare_criteria=args.compare_criteria,
            runner=runner,
            store=store,
        )
    if not args.no_figures:
        from .plots import rejection_figure

        rejection_figure(report, args.out / f"fig19_rejection_{args.model}.png")
    return report


def _falls(falls):
    return (
        f"{falls.get('backward', 0)}/{falls.get('forward', 0)}/{falls.get('off_section', 0)}/"
        f"{falls.get('numerical', 0)}"
    )


def _print_rejection(report, out=None):
    out = sys.stdout if out is None else out
    fewer = f" (fewer than the paper's {PAPER_STEPS})" if report["steps"] < PAPER_STEPS else ""
    print(
        f"model: {report['model']}, {report['trials']} trials of {report['steps']} steps{fewer}, "
        f"seed {report['seed']}, Gaussian floor {report['floor']}, criterion {report['criterion']}",
        file=out,
    )
    print(
        f"{'speed':>8} {'1/GSN [mm]':>11} {'actual [mm]':>12} {'95 % CI [mm]':>18}  "
        "falls at / past the estimate (backward/forward/off-section/numerical failures)",
        file=out,
    )
    for row in report["sweep"]:
        if not row["stable"]:
            print(f"{row['retraction_speed']:+8.3f} {'unstable':>11}  {row.get('failure') or ''}", file=out)
            continue
        lo, hi = row["ci_mm"]
        print(
            f"{row['retraction_speed']:+8.3f} {row['inverse_gsn_mm']:11.3f} {row['actual_rejection_mm']:12.3f} "
            f"{f'[{lo:.3f}, {hi:.3f}]':>18}  {_falls(row.get('falls_at_estimate', {}))} / "
            f"{_falls(row.get('falls_past_estimate', {}))}",
            file=out,
        )
    r2 = report["r2"]
    print(
        f"R^2 of actual rejection against 1/GSN: {r2:.3f} (paper: 0.92)"
        if r2 is not None
        else "R^2: fewer than three stable speeds",
        file=out,
    )
    if report.get("criteria"):
        print(f"\n{'criterion':>14} {'R^2':>6} {'actual/(1/GSN)':>16} {'best at':>8} {'best [mm]':>10}", file=out)
        for name, c in report["criteria"].items():
            if c["r2"] is None and c["best_mm"] is None:
                print(f"{name:>14}      -", file=out)
                continue
            r2_text = f"{c['r2']:.3f}" if c["r2"] is not None else "-"
            print(
                f"{name:>14} {r2_text:>6} {c['ratio_min']:7.2f} to {c['ratio_max']:4.2f} "
                f"{c['best_speed']:+8.2f} {c['best_mm']:10.3f}",
                file=out,
            )
        print("paper: R^2 = 0.92, actual above 1/GSN", file=out)


def main(argv=None) -> int:
    """``python -m linsys.rejection``."""
    return run("python -m linsys.rejection", _rejection_command, argv)


def _rejection_command(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(join_negative_values(argv))
    report = run_rejection(args)
    if args.json:
        keys = (
            "retraction_speed",
            "stable",
            "criterion",
            "actual_rejection_mm",
            "ci_mm",
            "inverse_gsn_mm",
            "falls_at_estimate",
            "falls_past_estimate",
            "failure",
        ) + (("criteria",) if report.get("criteria") else ())
        slim = dict(report, sweep=[{k: r.get(k) for k in keys if k in r} for r in report["sweep"]])
        dump_json(slim)
    else:
        _print_rejection(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
