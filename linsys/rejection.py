"""Actual disturbance rejection on random floors (section V-E, Fig. 19 left).

A **trial** starts on the limit cycle and walks ``steps`` (80) steps over a floor
whose height difference at each step is ``sigma * z_k``, with ``z_k`` standard
normal (or, with ``floor="levels"``, whose level under each footstep is; see
:mod:`symbolic.floor`); it ends at the first fall.  The **disturbance size** is
``2 sigma`` [mm].

**Estimator.**  For ``N`` trials with fixed normal sequences (common random
numbers: trial ``i`` always uses the sequence seeded by ``(seed, i)``, at every
size and every retraction speed), let ``F(s)`` be the mean over trials of the
fraction of the ``steps`` steps completed before a fall at size ``s``.  The
actual disturbance rejection is the size where ``F`` falls through 0.975,
located to ``tolerance_mm`` by a bracketing root search on ``F(s) - 0.975``
(the ITP method, which keeps the crossing bracketed like bisection but
needs fewer sizes; ``symbolic.roots``).  Its value is the
linear interpolation of ``F`` at the crossing between the evaluated sizes that
bracket it.  The **confidence interval** is the bootstrap percentile interval:
the trials are resampled with replacement ``bootstrap`` times, and the same
estimator is applied to each resample's ``F`` at the evaluated sizes.  So that
a resample's crossing is interpolated between nearby sizes, sizes at 0.85, 0.93
and 1.07 times the estimate are evaluated too, unless one is already close.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from symbolic.fixed_point import FixedPointNotFound, fixed_point
from symbolic.floor import check_floor_kind, floor_heights, floor_normals  # noqa: F401  (floor_normals: API)
from symbolic.models import NO_GAIT, build_walker
from symbolic.roots import bracket_root
from symbolic.walker import FallKind

from .gait_sensitivity import UnstableGait, inverse_gsn_mm
from .step_to_step import step_to_step_system

#: mean fraction of completed steps that defines the actual rejection
TARGET_FRACTION = 0.975
#: sizes, relative to the estimate, evaluated (if no evaluated size is near) to carry the bootstrap
SUPPORT = (0.85, 0.93, 1.07)


def walk(walker, start, heights):
    """Walk over the floor ``heights`` [model length units]: (steps completed, the Fall or None).

    A walker with its own ``walk`` (one that carries more state from step to step than
    its step-to-step coordinates, such as the seven-link walker) walks itself."""
    if hasattr(walker, "walk"):
        return walker.walk(start, heights)
    v = start
    for k, h in enumerate(heights):
        step = walker.step(v, h)
        if step.fell:
            return k, step
        v = step.next_state
    return len(heights), None


def _heights(walker, size_mm, normals, floor):
    return floor_heights(normals, size_mm / 2 / 1000 / walker.length_unit, floor)


@dataclass(frozen=True)
class Level:
    """All trials at one disturbance size: completed fractions and fall counts by kind."""

    fractions: np.ndarray
    falls: dict


def evaluate_level(walker, start, size_mm: float, normals: np.ndarray, floor: str = "differences") -> Level:
    """Walk every trial at disturbance size ``size_mm`` (= 2 sigma)."""
    steps = normals.shape[1]
    fractions, falls = [], {kind.value: 0 for kind in FallKind}
    for heights in _heights(walker, size_mm, normals, floor):
        done, fall = walk(walker, start, heights)
        fractions.append(done / steps)
        if fall is not None:
            falls[fall.kind.value] += 1
    return Level(np.array(fractions), falls)


def _crossing(sizes: np.ndarray, fractions: np.ndarray, target: float = TARGET_FRACTION) -> float:
    """Size where the mean fraction first falls below ``target``, interpolated; sizes ascending."""
    mean = fractions.mean(axis=1) if fractions.ndim == 2 else fractions
    below = np.nonzero(mean < target)[0]
    if below.size == 0:
        return float(sizes[-1])
    k = int(below[0])
    if k == 0:
        return float(sizes[0])
    s0, s1, f0, f1 = sizes[k - 1], sizes[k], mean[k - 1], mean[k]
    return float(s0 + (s1 - s0) * (f0 - target) / (f0 - f1))


@dataclass(frozen=True)
class RejectionEstimate:
    """Actual disturbance rejection of one gait.

    Attributes
    ----------
    size_mm : float
        Disturbance size (2 sigma) [mm] at which the mean completed fraction is 0.975.
    ci_mm : tuple
        Bootstrap percentile confidence interval [mm].
    sizes_mm : ndarray
        Every size evaluated, ascending.
    mean_fraction : ndarray
        Mean completed fraction at each of those sizes.
    """

    size_mm: float
    ci_mm: tuple
    sizes_mm: np.ndarray
    mean_fraction: np.ndarray
    falls_at_estimate: dict   #: fall kinds at the largest evaluated size that met the target


def actual_rejection(walker, start, *, steps: int = 80, trials: int = 200, seed: int = 0,
                     tolerance_mm: float = 0.01, guess_mm: float = 4.0, bootstrap: int = 1000,
                     confidence: float = 0.95, floor: str = "differences") -> RejectionEstimate:
    """Bisection on the mean completed fraction with common random numbers (module docstring)."""
    for name, value in (("steps", steps), ("trials", trials), ("bootstrap", bootstrap)):
        if not (isinstance(value, (int, np.integer)) and value > 0):
            raise ValueError(f"{name} must be a positive whole number, got {value!r}")
    if not tolerance_mm > 0:
        raise ValueError(f"tolerance_mm must be positive, got {tolerance_mm!r}")
    check_floor_kind(floor)
    normals = floor_normals(seed, trials, steps)
    evaluated = {}

    floor_u = math.log(0.5 / (trials * steps))

    def excess(size):
        """log(1 - F) - log(1 - 0.975): negative while the walker copes, roughly linear near the root."""
        if size not in evaluated:
            evaluated[size] = evaluate_level(walker, start, size, normals, floor)
        missed = 1.0 - float(evaluated[size].fractions.mean())
        return max(math.log(missed) if missed > 0 else floor_u, floor_u) - math.log(1 - TARGET_FRACTION)

    # bracket the crossing around the guess (the GSN's prediction), then shrink the bracket
    lo, hi = 0.5 * guess_mm, guess_mm
    f_lo, f_hi = excess(lo), excess(hi)
    while f_lo >= 0:
        hi, f_hi, lo = lo, f_lo, 0.5 * lo
        if lo < tolerance_mm:
            lo, f_lo = 0.0, floor_u
            break
        f_lo = excess(lo)
    while f_hi < 0:
        lo, f_lo, hi = hi, f_hi, 2 * hi
        if hi > 1e4:
            raise RuntimeError("the walker survives floors of over 10 m: check the model")
        f_hi = excess(hi)
    # the walker copes below the crossing: search the sign change of -excess
    lo, hi = bracket_root(lambda s: -excess(s), lo, hi, -f_lo, -f_hi, tolerance_mm)
    sizes = np.array(sorted(evaluated))
    estimate = _crossing(sizes, np.array([evaluated[s].fractions for s in sizes]))
    # support for the bootstrap: a resample's crossing is interpolated between evaluated
    # sizes, so there must be sizes across the likely spread, not only at the bracket
    for factor in SUPPORT:
        size = estimate * factor
        if sizes.size == 0 or np.min(np.abs(sizes - size)) > 0.4 * abs(factor - 1) * estimate:
            excess(size)
    sizes = np.array(sorted(evaluated))
    table = np.array([evaluated[s].fractions for s in sizes])        # (n_sizes, trials)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2**31 - 1]))
    picks = rng.integers(0, trials, size=(bootstrap, trials))
    boot = [_crossing(sizes, table[:, pick]) for pick in picks]
    alpha = (1 - confidence) / 2
    ci = (float(np.quantile(boot, alpha)), float(np.quantile(boot, 1 - alpha)))
    return RejectionEstimate(estimate, ci, sizes, table.mean(axis=1), evaluated[lo].falls if lo in evaluated else {})


def rejection_task(arguments: dict) -> dict:
    """One retraction speed: its gait, 1/GSN and actual rejection, as a JSON-ready dict.

    ``arguments``: ``model``, ``parameters`` (walker fields, with ``retraction_speed``),
    ``steps``, ``trials``, ``seed``, ``tolerance_mm``, ``bootstrap`` and ``floor``.
    """
    floor = arguments.get("floor", "differences")
    row = {"retraction_speed": arguments["parameters"].get("retraction_speed"), "stable": False,
           "inverse_gsn_mm": None, "actual_rejection_mm": None, "ci_mm": None}
    try:
        walker = build_walker(arguments["model"], arguments["parameters"])
    except NO_GAIT as exc:        # no gait designed at this speed: a row that says why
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
    est = actual_rejection(walker, fp.state, steps=arguments["steps"], trials=arguments["trials"],
                           seed=arguments["seed"], tolerance_mm=arguments["tolerance_mm"],
                           guess_mm=inverse, bootstrap=arguments["bootstrap"], floor=floor)
    row.update(stable=True, inverse_gsn_mm=inverse, actual_rejection_mm=est.size_mm, ci_mm=list(est.ci_mm),
               falls_at_estimate=est.falls_at_estimate,
               sizes_mm=est.sizes_mm.tolist(), mean_fraction=est.mean_fraction.tolist())
    return row


def r_squared(rows) -> float | None:
    """Coefficient of determination of the linear relation between 1/GSN and actual rejection."""
    pairs = [(r["inverse_gsn_mm"], r["actual_rejection_mm"]) for r in rows if r["actual_rejection_mm"] is not None]
    if len(pairs) < 3:
        return None
    x, y = np.array(pairs).T
    r = np.corrcoef(x, y)[0, 1]
    return float(r * r) if math.isfinite(r) else None


def rejection_sweep(model: str, parameters: dict, speeds, *, steps: int = 80, trials: int = 200, seed: int = 0,
                    tolerance_mm: float = 0.01, bootstrap: int = 1000, floor: str = "differences",
                    scheduler: str | None = None, workers: int | None = None, runner=None, store=None) -> dict:
    """Fig. 19 (left): 1/GSN and actual rejection for every speed, and their R^2.

    Runs in this process unless ``scheduler`` (a Dask scheduler address) or
    ``workers`` (a local cluster) is given, or an open ``runner``
    (:class:`~linsys.execution.Runner`) is passed.  With ``store`` (a folder or a
    :class:`~linsys.execution.ResultStore`) finished speeds are kept and a rerun
    skips them.
    """
    from .execution import ResultStore, Runner, task_key

    tasks = [{"model": model, "parameters": {**parameters, "retraction_speed": float(s)}, "steps": steps,
              "trials": trials, "seed": seed, "tolerance_mm": tolerance_mm, "bootstrap": bootstrap, "floor": floor}
             for s in speeds]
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
    return {"model": model, "steps": steps, "trials": trials, "seed": seed, "floor": floor, "sweep": rows,
            "r2": r_squared(rows)}


def main(argv=None) -> int:
    from .commands import rejection_command

    return rejection_command(argv)


if __name__ == "__main__":
    raise SystemExit(main())
