"""The realistic controller study: which choices the paper leaves open move the
stable range, the GSN optimum and the Floquet structure toward the paper's realistic numbers?

    python -m linsys.controller_study [--candidates N] [--seed S] [--range NAME=LOW,HIGH ...]
                                      [--speeds=-1.5:0.3:0.9] [--tol 0.02]
                                      [--rejection-speeds=-0.9,-0.5,-0.1] [--trials N]
                                      [--workers N | --scheduler ADDRESS] [--out DIR] [--json]

Section II-B of the paper fixes the controller's structure (three knot points of the hip
reference, the last at 0.8 T*; a high-gain PD hip; a constant-torque push-off over a fixed
ankle range, after which the swing starts; a PD swing ankle at a fixed angle; the knee latched
at full extension) but none of its numbers.  :class:`StudyRanges` states the range explored for
each open number, with its unit and why it is plausible for Meta (Table I); a seeded
space-filling design (:func:`design`, a scrambled Sobol sequence or a Latin hypercube from
:mod:`scipy.stats.qmc`) picks the candidates.  For each candidate :func:`candidate_task`

1. designs the nominal gait (step length 0.54 l, Froude 0.16: :class:`~symbolic.realistic_probe.
   ControlVariant`) on a coarse grid of retraction speeds, with the fixed point, its Floquet
   multipliers and, where stable, 1/GSN (the paper's floor-height disturbance and step-time
   indicator);
2. bisects the stable range's two edges around the best grid speed to ``tol`` and finds the GSN
   optimum by a bounded scalar search between the best speed's neighbours (as
   :func:`linsys.sweep.retraction_sweep` does; here the evaluations are memoized and lighter,
   without the impulse response);
3. classifies the Floquet structure at every grid speed with :mod:`linsys.mode_structure`
   (speed / totter / near-zero multipliers) and records what ends the stable range at each edge
   (a multiplier through +1 or -1, or no gait);
4. optionally (``rejection_speeds``) estimates the actual rejection at a few speeds with
   :func:`linsys.rejection.actual_rejection` (``rejection_options`` are passed through, e.g.
   ``trials`` or an estimator option) and its R^2 against 1/GSN;
5. optionally (``calibrated_speeds``) the calibrated norm's prediction at a few speeds
   (:func:`linsys.calibrated_gsn.predict` on the realistic modes, under ``criterion``), a screen
   that costs a calibration per speed (seconds) where a random-floor estimate costs minutes: the
   speed it predicts best and how far that lies from the GSN optimum.

It returns a JSON-ready row; a candidate without a gait is a row with the reason.  The design
gradient optimizer (:mod:`linsys.optimize`) does not apply here: the GSN's gradient needs the
step map's second derivatives (A, B, C, D differentiated by the design), which CasADi gives for
the simple and spring walkers' compiled step maps; the realistic step has an exact first-order
Jacobian through its events and no second order, so the controller space is sampled and the
retraction speed searched per candidate.

:func:`controller_study` maps :func:`candidate_task` over the design on a
:class:`~linsys.execution.Runner` (in-process, a local Dask cluster or a scheduler) with an
optional :class:`~linsys.execution.ResultStore`, so an interrupted study resumes.  Rows are
ranked by :func:`target_distance` to the paper's realistic numbers (stable range -1.1 to 0.4,
GSN optimum -0.5; :data:`PAPER_TARGETS`).  Results: docs/controller_study.md.
"""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from .mode_structure import NEAR_ZERO, mode_structure
from .rejection import DEFAULT_CRITERION

#: the paper's realistic walker (section V-D/E, Fig. 18): stable range and GSN optimum
PAPER_TARGETS = {"stable_range": (-1.1, 0.4), "optimum": -0.5}
#: how far from each target the reproduction report (:mod:`linsys.reproduce`) still calls a
#: number the paper's: the fast edge, the slow edge, the optimum [normalized retraction speed]
PAPER_TOLERANCES = {"stable_range": (0.15, 0.1), "optimum": 0.1}
#: the coarse retraction-speed grid (contains -0.6, -0.3 and 0, where the modes are compared)
DEFAULT_SPEEDS = tuple(round(-1.5 + 0.3 * k, 10) for k in range(9))
#: swing-ankle damping per unit of its stiffness [s] (the default controller's 0.015 / 0.5)
ANKLE_DAMPING_RATIO = 0.03


@dataclass(frozen=True)
class StudyRanges:
    """The explored range ``(low, high)`` of each open controller number.

    Attributes (unit; why the range is plausible for Meta, Table I)
    ----------
    hip_stiffness : (100, 800) N m/rad, sampled on a log scale.  The hip PD's Kp.  The swing leg
        (upper and lower leg and foot, about 0.2 kg m^2 about the hip) then has a natural
        frequency sqrt(Kp / I) of 22 to 63 rad/s (3.6 to 10 Hz), five to fifteen times the step
        frequency: the "high-gain" tracking of section II-B.  Below about 100 the leg lags its
        reference by a large part of the swing (hip (100, 5) gives a totter multiplier below -1
        at -0.6, docs/realistic_modes.md); 800 N m/rad needs 80 N m for a 0.1 rad error, about
        the most a geared hip motor of Meta's size gives.
    hip_damping : (5, 30) N m s/rad.  The hip PD's Kd: a damping ratio Kd / (2 sqrt(Kp I)) of
        0.2 to 2.4 over the stiffness range, from an underdamped to an overdamped servo.
    knot_time : (0.40, 0.60) of T* after heel strike.  The extra knot's time: after the swing
        start (0.25 T* on the nominal gait) by at least a sixth of the swing, and before the
        join of the final line at 0.8 T* (the paper's) by at least 0.2 T*.
    knot_share : (0.55, 0.90) of the way from the swing-start angle phi_0 to phi*
        (``RealisticControl.extra_knot[1]``; 0.65 is the old 0.3 phi* on the nominal gait,
        phi_0 = -1.0 phi*).  In old terms 0.1 to 0.8 phi*: the swing leg passes the stance leg
        near the middle of the swing; a knot closer to phi_0 would pull the swing foot along
        the floor, one beyond phi* would overshoot before retracting.
    push_off_range : (0.25, 0.55) rad.  The trailing ankle's rotation during push-off, which
        also sets the swing start (the knee latch is released when the push-off ends): 14 to 32
        degrees of plantar flexion, within a human's and Meta's ankle travel and short of the
        toe leaving the floor before the swing starts.
    swing_ankle_angle : (0.0, 0.35) rad.  The swing foot's angle to the lower leg: from neutral
        to 20 degrees of dorsiflexion, for toe clearance.
    ankle_stiffness : (0.25, 1.0) N m/rad, log scale, with damping ``ANKLE_DAMPING_RATIO``
        times it.  The swing ankle PD; the foot (0.1 kg, about 1e-4 kg m^2 about the ankle)
        then settles at 50 to 100 rad/s, well inside the swing.

    Not explored: the push-off torque (the gait design solves it for the nominal step length
    and speed), the join at 0.8 T* (the paper's), the latch timing (the model releases the
    trailing knee at the swing start and latches the swing knee at full extension, so it is
    the push-off range's), and ``minimum_swing`` / ``extra_knot_share`` (they act only when
    the swing starts far later than nominal).
    """

    hip_stiffness: tuple = (100.0, 800.0)
    hip_damping: tuple = (5.0, 30.0)
    knot_time: tuple = (0.40, 0.60)
    knot_share: tuple = (0.55, 0.90)
    push_off_range: tuple = (0.25, 0.55)
    swing_ankle_angle: tuple = (0.0, 0.35)
    ankle_stiffness: tuple = (0.25, 1.0)

    #: dimensions sampled on a log scale
    LOG = ("hip_stiffness", "ankle_stiffness")
    #: units, for tables
    UNITS = {
        "hip_stiffness": "N m/rad",
        "hip_damping": "N m s/rad",
        "knot_time": "T*",
        "knot_share": "-",
        "push_off_range": "rad",
        "swing_ankle_angle": "rad",
        "ankle_stiffness": "N m/rad",
    }

    def __post_init__(self):
        for f in fields(self):
            lo, hi = getattr(self, f.name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"range {f.name} must be (low, high) with low <= high, got {(lo, hi)!r}")
            if f.name in self.LOG and lo <= 0:
                raise ValueError(f"range {f.name} is sampled on a log scale: its low end must be > 0")

    @property
    def names(self) -> tuple:
        return tuple(f.name for f in fields(self))

    def values(self, unit_point) -> dict:
        """The parameter values at a point of the unit cube (one coordinate per dimension)."""
        u = np.asarray(unit_point, dtype=float)
        if u.shape != (len(self.names),) or np.any(u < 0) or np.any(u > 1):
            raise ValueError(f"a unit point needs {len(self.names)} coordinates in [0, 1], got {unit_point!r}")
        out = {}
        for x, name in zip(u, self.names):
            lo, hi = getattr(self, name)
            out[name] = float(lo * (hi / lo) ** x if name in self.LOG else lo + (hi - lo) * x)
        return out

    def contains(self, values: dict) -> bool:
        return all(getattr(self, n)[0] - 1e-12 <= values[n] <= getattr(self, n)[1] + 1e-12 for n in self.names)

    def as_dict(self) -> dict:
        return {n: list(getattr(self, n)) for n in self.names}


def control_changes(values: dict) -> dict:
    """The :class:`~symbolic.realistic_walker.RealisticControl` fields for study values (any
    subset of :class:`StudyRanges`' names; the others keep the default controller's)."""
    from symbolic.realistic_walker import RealisticControl

    default = RealisticControl()
    known = set(StudyRanges().names)
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"unknown study parameters {sorted(unknown)}; choose from {sorted(known)}")
    changes = {}
    if "hip_stiffness" in values or "hip_damping" in values:
        changes["hip_gains"] = (
            float(values.get("hip_stiffness", default.hip_gains[0])),
            float(values.get("hip_damping", default.hip_gains[1])),
        )
    if "knot_time" in values or "knot_share" in values:
        changes["extra_knot"] = (
            float(values.get("knot_time", default.extra_knot[0])),
            float(values.get("knot_share", default.extra_knot[1])),
        )
    for name in ("push_off_range", "swing_ankle_angle"):
        if name in values:
            changes[name] = float(values[name])
    if "ankle_stiffness" in values:
        k = float(values["ankle_stiffness"])
        changes["ankle_gains"] = (k, ANKLE_DAMPING_RATIO * k)
    return changes


def design(ranges: StudyRanges, n: int, seed: int = 0, method: str = "sobol") -> list:
    """``n`` candidates (dicts of study values) from a seeded space-filling design of the unit
    cube: ``sobol`` (scrambled Sobol; balanced for n a power of two) or ``lhs`` (Latin hypercube)."""
    from scipy.stats import qmc

    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"the design needs a positive whole number of candidates, got {n!r}")
    d = len(ranges.names)
    if method == "sobol":
        sampler = qmc.Sobol(d, scramble=True, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # balance warning for n not a power of two
            points = sampler.random(n)
    elif method == "lhs":
        points = qmc.LatinHypercube(d, seed=seed).random(n)
    else:
        raise ValueError(f"unknown design method {method!r}; choose sobol or lhs")
    return [ranges.values(p) for p in points]


def target_distance(stable_range, optimum, targets=PAPER_TARGETS) -> float | None:
    """Euclidean distance (in normalized retraction speed) of (low edge, high edge, optimum)
    from the paper's (-1.1, 0.4, -0.5); None without a stable range."""
    if stable_range is None or optimum is None:
        return None
    (lo, hi), (tlo, thi) = stable_range, targets["stable_range"]
    return float(math.sqrt((lo - tlo) ** 2 + (hi - thi) ** 2 + (optimum - targets["optimum"]) ** 2))


def within_tolerances(stable_range, optimum, targets=PAPER_TARGETS, tolerances=PAPER_TOLERANCES) -> bool:
    """Whether both edges and the optimum each lie within the report's tolerance of the paper's."""
    if stable_range is None or optimum is None:
        return False
    pairs = zip((*stable_range, optimum), (*targets["stable_range"], targets["optimum"]))
    limits = (*tolerances["stable_range"], tolerances["optimum"])
    return all(abs(x - t) <= tol for (x, t), tol in zip(pairs, limits))


def control_option(values: dict) -> str:
    """The ``--control`` changes of study ``values``, for ``python -m linsys.gsn --model
    realistic`` and the other realistic commands (the candidate's controller there)."""
    parts = []
    for name, value in sorted(control_changes(values).items()):
        # repr: the shortest text that reads back as the same float, so the rerun is the candidate
        text = ",".join(repr(float(v)) for v in value) if isinstance(value, tuple) else repr(float(value))
        parts.append(f"{name}={text}")
    return "--control " + " ".join(parts) if parts else ""


# -- one candidate ---------------------------------------------------------------------------
def _reason(exc: BaseException) -> str:
    return getattr(exc, "reason", None) or f"{type(exc).__name__}: {exc}"


class _Gaits:
    """Memoized per-speed evaluation of one controller: gait, Floquet structure, 1/GSN."""

    def __init__(self, variant, near_zero: float):
        self.variant, self.near_zero = variant, near_zero
        self.rows, self.walkers = {}, {}

    def __call__(self, speed: float) -> dict:
        speed = float(speed)
        if speed in self.rows:
            return self.rows[speed]
        from symbolic.fixed_point import fixed_point

        from .gait_sensitivity import UnstableGait, inverse_gsn_mm
        from .step_to_step import step_to_step_system

        row = {
            "speed": speed,
            "stable": False,
            "radius": None,
            "multipliers": None,
            "kinds": None,
            "c2": None,
            "inverse_gsn_mm": None,
        }
        try:
            walker = self.variant(speed)
            fp = fixed_point(walker)
            s = mode_structure(walker, fp, self.near_zero)
        except Exception as exc:  # no gait (design or fixed point), or a numerical failure
            row["failure"] = _reason(exc)
            self.rows[speed] = row
            return row
        lam = s.multipliers
        radius = float(np.max(np.abs(lam)))
        row.update(
            radius=radius,
            stable=radius < 1.0,
            multipliers=[[float(z.real), float(z.imag)] for z in lam[:3]],
            kinds=list(s.kinds()[:3]),
            c2=float(s.invariants[1]),
        )
        if row["stable"]:
            try:
                row["inverse_gsn_mm"] = float(inverse_gsn_mm(step_to_step_system(walker, fp)))
            except UnstableGait:
                pass
        self.walkers[speed] = (walker, fp)
        self.rows[speed] = row
        return row


def _edge_cause(row: dict) -> str:
    """What the first unstable speed beyond an edge shows: no gait, or the multiplier past 1."""
    if row.get("failure"):
        return f"no gait ({row['failure']})"
    re, im = row["multipliers"][0]
    if abs(im) > 1e-9:
        return f"complex pair |{math.hypot(re, im):.3f}|"
    return f"{'speed' if re > 0 else 'totter'} {re:+.3f}"


def _bisect(gaits, stable: float, unstable: float, tol: float) -> tuple:
    while abs(unstable - stable) > tol:
        mid = 0.5 * (stable + unstable)
        if gaits(mid)["stable"]:
            stable = mid
        else:
            unstable = mid
    return 0.5 * (stable + unstable), _edge_cause(gaits(unstable))


def modes_summary(rows) -> dict:
    """Over the stable grid speeds: where both a speed and a totter multiplier are beyond
    near-zero (the paper's Fig. 11 picture), and the largest near-zero multiplier."""
    stable = [r for r in rows if r["stable"]]
    two = [r["speed"] for r in stable if "speed" in r["kinds"] and "totter" in r["kinds"]]
    return {
        "two_mode_speeds": two,
        "stable_grid_speeds": [r["speed"] for r in stable],
        "two_modes": bool(stable) and len(two) >= max(1, len(stable) - 1),
    }


def candidate_task(arguments: dict) -> dict:
    """One candidate controller (module docstring): a JSON-ready row.

    ``arguments``: ``index``, ``values`` (study values, see :class:`StudyRanges`; empty for the
    default controller), ``speeds`` (the grid), ``tol``, and optionally ``friction`` (the feet's
    Coulomb coefficient; rigid contact without it), ``near_zero``,
    ``rejection_speeds`` and ``rejection_options`` (passed to
    :func:`linsys.rejection.actual_rejection`).  Never raises for a candidate without a gait:
    its row has ``failure``."""
    from symbolic.contacts import check_friction
    from symbolic.realistic_probe import ControlVariant

    start = time.perf_counter()
    values = dict(arguments.get("values") or {})
    row = {
        "index": arguments.get("index"),
        "values": values,
        "changes": None,
        "stable_range": None,
        "edge_causes": None,
        "optimum": None,
        "max_inverse_gsn_mm": None,
        "distance": None,
        "failure": None,
    }
    try:
        changes = control_changes(values)
        # control_changes runs RealisticControl's own checks
        variant = replace(ControlVariant.of(**changes), friction=check_friction(arguments.get("friction")))
    except (ValueError, TypeError) as exc:
        row.update(failure=f"invalid controller: {exc}", seconds=time.perf_counter() - start)
        return row
    row["changes"] = {k: list(v) if isinstance(v, tuple) else v for k, v in changes.items()}
    tol = float(arguments.get("tol", 0.02))
    gaits = _Gaits(variant, float(arguments.get("near_zero", NEAR_ZERO)))
    speeds = sorted(float(s) for s in arguments.get("speeds", DEFAULT_SPEEDS))
    grid = [gaits(s) for s in speeds]
    row["grid"] = grid
    stable = [g["stable"] for g in grid]
    values_gsn = [g["inverse_gsn_mm"] if g["inverse_gsn_mm"] is not None else -math.inf for g in grid]
    if not any(stable) or max(values_gsn) == -math.inf:
        reasons = sorted({g.get("failure") or f"unstable (radius {g['radius']:.3f})" for g in grid})
        row.update(
            failure="no stable gait on the grid: " + "; ".join(reasons),
            modes=modes_summary(grid),
            seconds=time.perf_counter() - start,
        )
        return row
    best = int(np.argmax(values_gsn))
    i = j = best
    while i > 0 and stable[i - 1]:
        i -= 1
    while j < len(speeds) - 1 and stable[j + 1]:
        j += 1
    lo, lo_cause = _bisect(gaits, speeds[i], speeds[i - 1], tol) if i > 0 else (speeds[i], "grid end")
    hi, hi_cause = _bisect(gaits, speeds[j], speeds[j + 1], tol) if j < len(speeds) - 1 else (speeds[j], "grid end")
    # between the best speed's neighbours, or the refined edge where a neighbour is unstable
    a = speeds[best - 1] if best > i else lo
    b = speeds[best + 1] if best < j else hi
    optimum, peak = speeds[best], values_gsn[best]
    if b > a:
        res = minimize_scalar(
            lambda s: -(gaits(s)["inverse_gsn_mm"] or 0.0), bounds=(a, b), method="bounded", options={"xatol": tol}
        )
        if -res.fun > peak:
            optimum, peak = float(res.x), float(-res.fun)
    at_optimum = gaits(optimum)
    row.update(
        stable_range=[float(lo), float(hi)],
        edge_causes=[lo_cause, hi_cause],
        optimum=float(optimum),
        max_inverse_gsn_mm=float(peak),
        optimum_multipliers=at_optimum["multipliers"],
        optimum_kinds=at_optimum["kinds"],
        modes=modes_summary(grid),
        distance=target_distance((lo, hi), optimum),
    )
    calibrated_speeds = list(arguments.get("calibrated_speeds") or ())
    if calibrated_speeds:
        row["calibrated"] = _calibrated(gaits, calibrated_speeds, arguments.get("criterion", DEFAULT_CRITERION))
        ok = [c for c in row["calibrated"] if c.get("predicted_mm") is not None]
        row["calibrated_best"] = max(ok, key=lambda c: c["predicted_mm"])["retraction_speed"] if ok else None
    rejection_speeds = list(arguments.get("rejection_speeds") or ())
    if rejection_speeds:
        row["rejection"] = _rejection(gaits, rejection_speeds, dict(arguments.get("rejection_options") or {}))
        from .rejection import r_squared

        row["rejection_r2"] = r_squared(row["rejection"])
    row["evaluations"] = len(gaits.rows)
    row["seconds"] = time.perf_counter() - start
    return row


def _at_speeds(gaits, speeds, key: str, measure) -> list:
    """Per speed, ``measure(walker, fixed_point, gait row)`` (a dict) where the gait is stable,
    with the speed's 1/GSN and ``key`` (None until measured); a row with the reason where the
    gait is not stable or the measure raises."""
    out = []
    for s in speeds:
        g = gaits(float(s))
        r = {"retraction_speed": float(s), "inverse_gsn_mm": g["inverse_gsn_mm"], key: None}
        if g["stable"] and g["inverse_gsn_mm"] is not None:
            walker, fp = gaits.walkers[float(s)]
            try:
                r.update(measure(walker, fp, g))
            except Exception as exc:
                r["failure"] = _reason(exc)
        else:
            r["failure"] = g.get("failure") or "unstable"
        out.append(r)
    return out


def _calibrated(gaits, speeds, criterion: str) -> list:
    from .calibrated_gsn import model_modes, predict

    def measure(walker, fp, g):
        calibration, norm = predict(walker, fp, model_modes("realistic"), criterion=criterion)
        return {
            "predicted_mm": float(norm.predicted_mm),
            "limiting_mode": calibration.modes[norm.limiting].name,
            "relative_thresholds": [float(x) for x in calibration.relative],
        }

    return _at_speeds(gaits, speeds, "predicted_mm", measure)


def _rejection(gaits, speeds, options) -> list:
    from .rejection import actual_rejection

    def measure(walker, fp, g):
        est = actual_rejection(walker, fp.state, **{"guess_mm": g["inverse_gsn_mm"], **options})
        return {"actual_rejection_mm": float(est.size_mm), "ci_mm": [float(x) for x in est.ci_mm]}

    return _at_speeds(gaits, speeds, "actual_rejection_mm", measure)


# -- the study -------------------------------------------------------------------------------
def controller_study(
    ranges: StudyRanges | None = None,
    n: int = 16,
    seed: int = 0,
    *,
    method: str = "sobol",
    speeds=DEFAULT_SPEEDS,
    tol: float = 0.02,
    include_default: bool = True,
    rejection_speeds=(),
    rejection_options: dict | None = None,
    calibrated_speeds=(),
    criterion: str = DEFAULT_CRITERION,
    friction: float | None = None,
    only=None,
    runner=None,
    scheduler: str | None = None,
    workers: int | None = None,
    store=None,
) -> dict:
    """Every candidate of :func:`design` (and the default controller, index 0, if
    ``include_default``) through :func:`candidate_task` on a
    :class:`~linsys.execution.Runner`; rows ranked by distance to :data:`PAPER_TARGETS`.

    ``store`` (a folder or :class:`~linsys.execution.ResultStore`) keeps finished candidates, so
    a rerun with the same arguments reads them back."""
    from .execution import ResultStore, Runner, task_key

    ranges = ranges or StudyRanges()
    candidates = ([{}] if include_default else []) + design(ranges, n, seed, method)
    base = {
        "speeds": [float(s) for s in speeds],
        "tol": float(tol),
        "rejection_speeds": [float(s) for s in rejection_speeds],
        "rejection_options": dict(rejection_options or {}),
    }
    calibrated_speeds = [float(s) for s in calibrated_speeds]
    if calibrated_speeds:  # only then, so that the studies without it keep their task keys
        base.update(calibrated_speeds=calibrated_speeds, criterion=str(criterion))
    if friction is not None:  # likewise
        base["friction"] = float(friction)
    tasks = [{"index": k, "values": values, **base} for k, values in enumerate(candidates)]
    if only is not None:
        chosen = check_only(only, len(tasks))
        tasks = [t for t in tasks if t["index"] in chosen]
    if store is not None and not isinstance(store, ResultStore):
        store = ResultStore(store)
    keys = [task_key("controller-candidate", {k: v for k, v in t.items() if k != "index"}) for t in tasks]
    own = runner is None
    runner = runner or Runner(scheduler=scheduler, workers=workers)
    start = time.perf_counter()
    try:
        rows = runner.map(candidate_task, tasks, store=store, keys=keys if store else None, label="candidates")
    finally:
        if own:
            runner.close()
    for t, r in zip(tasks, rows):  # a stored row keeps the index of the run that made it
        r["index"] = t["index"]
    ranked = sorted(rows, key=lambda r: (r["distance"] is None, r["distance"] or 0.0))
    return {
        "ranges": ranges.as_dict(),
        "n": n,
        "seed": seed,
        "method": method,
        "targets": PAPER_TARGETS,
        "include_default": include_default,
        **base,
        "rows": rows,
        "ranking": [r["index"] for r in ranked],
        "within_tolerances": [r["index"] for r in ranked if within_tolerances(r["stable_range"], r["optimum"])],
        "seconds": time.perf_counter() - start,
        "runner": runner.kind,
    }


#: the outcomes :func:`parameter_effects` fits
OUTCOMES = ("low_edge", "high_edge", "optimum", "max_inverse_gsn_mm")


def _outcomes(row) -> list:
    lo, hi = row["stable_range"]
    return [lo, hi, row["optimum"], row["max_inverse_gsn_mm"]]


def parameter_effects(study: dict) -> dict:
    """Which parameters move the edges, the optimum and the best 1/GSN: a least-squares fit of
    each outcome (:data:`OUTCOMES`) over the candidates with a stable range, linear in the unit
    coordinates of the design (log scale where the design samples one).  Returns per outcome the
    change over each parameter's full range (``effects``), the fit's R^2 and the number of rows;
    None with fewer rows than parameters plus two."""
    ranges = StudyRanges(**{k: tuple(v) for k, v in study["ranges"].items()})
    names = ranges.names
    rows = [r for r in study["rows"] if r["stable_range"] is not None and set(r["values"]) == set(names)]
    if len(rows) < len(names) + 2:
        return None
    X = []
    for r in rows:
        u = []
        for n in names:
            lo, hi = getattr(ranges, n)
            x = r["values"][n]
            u.append((math.log(x / lo) / math.log(hi / lo)) if n in StudyRanges.LOG else (x - lo) / (hi - lo))
        X.append([1.0] + u)
    X, Y = np.array(X), np.array([_outcomes(r) for r in rows])
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    fit = X @ coef
    out = {"rows": len(rows), "parameters": list(names)}
    for k, name in enumerate(OUTCOMES):
        ss = float(np.sum((Y[:, k] - Y[:, k].mean()) ** 2))
        r2 = 1 - float(np.sum((Y[:, k] - fit[:, k]) ** 2)) / ss if ss > 0 else None
        out[name] = {"effects": dict(zip(names, coef[1:, k].tolist())), "r2": r2, "mean": float(Y[:, k].mean())}
    return out


#: the speeds whose thresholds :func:`calibrated_map` compares: moderate retraction against none
THRESHOLD_SPEEDS = (-0.6, 0.0)


def _spread(values) -> dict | None:
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return None
    return {"min": float(values.min()), "median": float(np.median(values)), "max": float(values.max())}


def calibrated_map(studies, labels=None, threshold_speeds=THRESHOLD_SPEEDS) -> dict:
    """Where the calibrated screen puts each candidate's best against its GSN optimum, across
    one or more studies (:func:`controller_study` results run with ``calibrated_speeds``).

    Per candidate with a GSN optimum and a screen: the study's label, the index, the stable
    range, the optimum, ``calibrated_best`` (the screened speed predicted best), whether it is
    inside the report's tolerances, the prediction at the best, at the screened speed
    nearest the GSN optimum and without retraction, and each realistic mode's relative threshold at the second of
    ``threshold_speeds`` over that at the first (None where either is not screened).  Over them:
    how often each speed is the best, the shift ``calibrated_best - optimum``, the gain of the
    best over the speed nearest the optimum and over no retraction, the threshold ratios, and the same for the
    candidates inside the tolerances."""
    from .calibrated_gsn import model_modes

    names = [m.name for m in model_modes("realistic")]
    labels = list(labels) if labels is not None else [str(k) for k in range(len(studies))]
    if len(labels) != len(studies):
        raise ValueError(f"{len(labels)} labels for {len(studies)} studies")
    moderate, none = threshold_speeds
    rows = []
    for label, study in zip(labels, studies):
        if not study.get("calibrated_speeds"):
            raise ValueError(f"study {label!r} has no calibrated screen (run it with --calibrated-speeds)")
        within = set(study.get("within_tolerances") or [])
        for r in study["rows"]:
            if r.get("optimum") is None or r.get("calibrated_best") is None:
                continue
            at = {c["retraction_speed"]: c for c in r["calibrated"] if c.get("predicted_mm") is not None}
            near = min(at, key=lambda v: abs(v - r["optimum"]))
            ratios = None
            if moderate in at and none in at:
                ratios = {
                    n: at[moderate]["relative_thresholds"][k] / at[none]["relative_thresholds"][k]
                    for k, n in enumerate(names)
                }
            rows.append(
                {
                    "study": label,
                    "index": r["index"],
                    "stable_range": r["stable_range"],
                    "optimum": r["optimum"],
                    "calibrated_best": r["calibrated_best"],
                    "within_tolerances": r["index"] in within,
                    "predicted_best_mm": at[r["calibrated_best"]]["predicted_mm"],
                    "speed_nearest_optimum": near,
                    "predicted_nearest_optimum_mm": at[near]["predicted_mm"],
                    "predicted_without_retraction_mm": at[none]["predicted_mm"] if none in at else None,
                    "threshold_ratios": ratios,
                }
            )

    def summary(sub) -> dict:
        counts = {}
        for r in sub:
            counts[r["calibrated_best"]] = counts.get(r["calibrated_best"], 0) + 1
        return {
            "candidates": len(sub),
            "best_counts": {f"{k:+.2f}": v for k, v in sorted(counts.items())},
            "shift": _spread([r["calibrated_best"] - r["optimum"] for r in sub]),
            "optimum": _spread([r["optimum"] for r in sub]),
            "gain_over_optimum": _spread([r["predicted_best_mm"] / r["predicted_nearest_optimum_mm"] - 1 for r in sub]),
            "gain_over_none": _spread(
                [
                    r["predicted_best_mm"] / r["predicted_without_retraction_mm"] - 1
                    for r in sub
                    if r["predicted_without_retraction_mm"]
                ]
            ),
            "threshold_ratios": {
                n: _spread([r["threshold_ratios"][n] for r in sub if r["threshold_ratios"]]) for n in names
            },
        }

    return {
        "threshold_speeds": [moderate, none],
        "rows": rows,
        "all": summary(rows),
        "within_tolerances": summary([r for r in rows if r["within_tolerances"]]),
    }


def format_map(result: dict) -> str:
    """:func:`calibrated_map` as text."""
    moderate, none = result["threshold_speeds"]
    lines = []
    for key, title in (("all", "every candidate screened"), ("within_tolerances", "inside the report's tolerances")):
        m = result[key]
        if not m["candidates"]:
            lines.append(f"{title}: none")
            continue
        lines.append(
            f"{title}: {m['candidates']}; calibrated best at "
            + ", ".join(f"{k} ({v})" for k, v in m["best_counts"].items())
            + f"; GSN optimum {m['optimum']['min']:+.3f} to {m['optimum']['max']:+.3f}"
        )
        lines.append(
            f"  best - GSN optimum {m['shift']['min']:+.2f} to {m['shift']['max']:+.2f} "
            f"(median {m['shift']['median']:+.2f}); best over the screened speed nearest the optimum "
            f"+{100 * m['gain_over_optimum']['min']:.1f} to +{100 * m['gain_over_optimum']['max']:.1f} % "
            f"(median +{100 * m['gain_over_optimum']['median']:.1f} %)"
        )
        if m["gain_over_none"]:
            g = m["gain_over_none"]
            lines.append(
                f"  best over no retraction ({none:+.1f}) +{100 * g['min']:.1f} to +{100 * g['max']:.1f} % "
                f"(median +{100 * g['median']:.1f} %)"
            )
        for name, spread in m["threshold_ratios"].items():
            if spread:
                lines.append(
                    f"  {name} threshold at {moderate:+.1f} over at {none:+.1f}: "
                    f"{spread['min']:.2f} to {spread['max']:.2f} (median {spread['median']:.2f})"
                )
    return "\n".join(lines)


# -- command line ----------------------------------------------------------------------------
_SHORT = {
    "hip_stiffness": "Kp",
    "hip_damping": "Kd",
    "knot_time": "t_k",
    "knot_share": "a_k",
    "push_off_range": "range",
    "swing_ankle_angle": "ankle",
    "ankle_stiffness": "Ka",
}


def _kinds_text(row) -> str:
    m = row.get("modes") or {}
    two = m.get("two_mode_speeds") or []
    return f"two at {len(two)}/{len(m.get('stable_grid_speeds') or [])}" if m else "-"


def format_table(study: dict) -> str:
    """The study as a text table, ranked by distance to the paper's targets."""
    names = list(study["ranges"])
    head = ["#"] + [_SHORT[n] for n in names] + ["stable range", "edge causes", "optimum", "1/GSN", "modes", "dist"]
    if study.get("rejection_speeds"):
        head += ["R^2"]
    if study.get("calibrated_speeds"):
        head += ["calibrated best"]
    lines = [" | ".join(head)]
    by_index = {r["index"]: r for r in study["rows"]}
    for k in study["ranking"]:
        r = by_index[k]
        vals = [f"{r['values'][n]:.3g}" if n in r["values"] else "(def)" for n in names]
        if r["stable_range"] is None:
            tail = [f"no gait: {r['failure']}"]
        else:
            lo, hi = r["stable_range"]
            tail = [
                f"{lo:+.3f} .. {hi:+.3f}",
                " / ".join(r["edge_causes"]),
                f"{r['optimum']:+.3f}",
                f"{r['max_inverse_gsn_mm']:.3f}",
                _kinds_text(r),
                f"{r['distance']:.3f}",
            ]
            if study.get("rejection_speeds"):
                tail.append("-" if r.get("rejection_r2") is None else f"{r['rejection_r2']:.3f}")
            if study.get("calibrated_speeds"):
                tail.append("-" if r.get("calibrated_best") is None else f"{r['calibrated_best']:+.2f}")
        lines.append(" | ".join([str(k)] + vals + tail))
    within = study.get("within_tolerances") or []
    tol = PAPER_TOLERANCES
    lines.append(
        f"within the report's tolerances of the paper's edges and optimum (+-{tol['stable_range'][0]:g}, "
        f"+-{tol['stable_range'][1]:g}, +-{tol['optimum']:g}): "
        + (", ".join(f"#{k}" for k in within) if within else "none")
    )
    for k in within[:3]:
        values = by_index[k]["values"]
        lines.append(f"  #{k}: python -m linsys.gsn --model realistic {control_option(values)}".rstrip())
    return "\n".join(lines)


def _parse_ranges(items) -> dict:
    out = {}
    for item in items:
        name, _, text = item.partition("=")
        values = tuple(float(x) for x in text.split(",") if x.strip())
        if len(values) != 2:
            raise ValueError(f"--range {item!r}: expected NAME=LOW,HIGH")
        out[name] = values
    return out


def check_only(only, size: int) -> set:
    """The candidate indices ``only`` as a set, each one of a design of ``size`` candidates, else
    a ValueError naming them."""
    unknown = sorted(set(only) - set(range(size)))
    if unknown:
        raise ValueError(f"--only {unknown}: the design has candidates 0 to {size - 1}")
    return set(only)


def _indices(text: str) -> list:
    import argparse

    try:
        out = [int(k) for k in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--only takes candidate indices K,K,..., got {text!r}") from None
    if any(k < 0 for k in out):
        raise argparse.ArgumentTypeError(f"--only takes indices >= 0, got {text!r}")
    return out


def main(argv=None) -> int:
    from .cli import run

    return run("python -m linsys.controller_study", _main, argv)


def _main(argv=None) -> int:
    from .cli import (
        Parser,
        add_friction_option,
        check_out_folder,
        dump_json,
        join_negative_values,
        parse_speeds,
        positive,
        strict,
        whole,
    )
    from .rejection import add_criterion_option

    p = Parser(prog="python -m linsys.controller_study", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--candidates",
        type=whole("candidates", 0, 100_000),
        default=16,
        help="candidates of the space-filling design (16)",
    )
    p.add_argument("--seed", type=whole("seed", 0), default=0, help="seed of the design (0)")
    p.add_argument(
        "--range",
        nargs="*",
        metavar="NAME=LOW,HIGH",
        default=(),
        help="change explored ranges, e.g. knot_share=0.6,0.8 (names: StudyRanges' fields)",
    )
    p.add_argument("--method", choices=("sobol", "lhs"), default="sobol")
    p.add_argument(
        "--speeds",
        type=parse_speeds,
        default=np.array(DEFAULT_SPEEDS),
        help="the coarse retraction-speed grid (default -1.5:0.3:0.9)",
    )
    p.add_argument("--tol", type=positive("tol"), default=0.02, help="resolution of the edges and the optimum (0.02)")
    p.add_argument("--no-default", action="store_true", help="leave out the default controller's row")
    p.add_argument(
        "--rejection-speeds",
        type=parse_speeds,
        default=None,
        help="also estimate the actual rejection at these speeds (about 1 s per 80-step trial)",
    )
    p.add_argument(
        "--trials",
        type=whole("trials", 1, 100_000),
        default=None,
        help="actual-rejection trials (the estimator's default)",
    )
    p.add_argument(
        "--calibrated-speeds",
        type=parse_speeds,
        default=None,
        help="also the calibrated norm's prediction at these speeds (a calibration, seconds, each)",
    )
    add_criterion_option(p, "the reading the calibrated prediction is made for")
    add_friction_option(p)
    p.add_argument(
        "--only",
        type=_indices,
        default=None,
        metavar="K,...",
        help="run only these candidates of the design (their indices in the study's table)",
    )
    p.add_argument(
        "--map",
        nargs="+",
        type=Path,
        default=None,
        metavar="STUDY_JSON",
        help="instead of a study: where the calibrated screen of these saved studies (study.json of runs made "
        "with --calibrated-speeds) puts each candidate's best against its GSN optimum",
    )
    p.add_argument("--figure", type=Path, default=None, help="with --map: draw it (PNG)")
    p.add_argument("--workers", type=whole("workers", 0, 1024), default=None, help="local Dask workers")
    p.add_argument("--scheduler", default=None, help="a Dask scheduler address")
    p.add_argument("--out", type=Path, default=None, help="a ResultStore folder; study.json is written there too")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    args = p.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    if args.map is not None:
        return _map_main(p, args)
    if args.figure is not None:
        p.error("--figure draws a --map")
    if args.out is not None:
        check_out_folder(args.out)
    options = {} if args.trials is None else {"trials": args.trials}
    try:
        ranges = StudyRanges(**_parse_ranges(args.range))
    except (TypeError, ValueError) as exc:
        p.error(str(exc))
    if args.only is not None:
        try:  # before any work, as the study would refuse them
            check_only(args.only, args.candidates + (0 if args.no_default else 1))
        except ValueError as exc:
            p.error(str(exc))
    study = controller_study(
        ranges,
        n=args.candidates,
        seed=args.seed,
        method=args.method,
        speeds=args.speeds,
        tol=args.tol,
        include_default=not args.no_default,
        rejection_speeds=() if args.rejection_speeds is None else args.rejection_speeds,
        rejection_options=options,
        calibrated_speeds=() if args.calibrated_speeds is None else args.calibrated_speeds,
        criterion=args.criterion,
        friction=args.friction,
        only=args.only,
        scheduler=args.scheduler,
        workers=args.workers,
        store=args.out,
    )
    if args.out is not None:
        (args.out / "study.json").write_text(json.dumps(strict(study), indent=1, allow_nan=False))
    if args.json:
        dump_json(study, indent=1)
    else:
        print(format_table(study))
        effects = parameter_effects(study)
        if effects is not None:
            print(f"linear effects over each full range ({effects['rows']} candidates with a stable range):")
            print("   " + " ".join(f"{_SHORT[n]:>7s}" for n in effects["parameters"]) + "     R^2  outcome")
            for name in OUTCOMES:
                e = effects[name]
                r2 = "-" if e["r2"] is None else f"{e['r2']:.2f}"
                cells = " ".join(f"{e['effects'][n]:+7.3f}" for n in effects["parameters"])
                print(f"   {cells}  {r2:>6s}  {name}")
        print(f"{len(study['rows'])} candidates in {study['seconds']:.0f} s ({study['runner']})")
    return 0


def _map_main(parser, args) -> int:
    from .cli import dump_json

    studies = []
    for path in args.map:
        try:
            studies.append(json.loads(path.read_text()))
        except (OSError, ValueError) as exc:
            parser.error(f"--map {path}: not a readable study JSON ({exc})")
    try:
        result = calibrated_map(studies, labels=[str(p.parent.name or p.stem) for p in args.map])
    except (KeyError, ValueError) as exc:
        parser.error(f"--map: {exc}")
    if args.figure is not None:
        from .plots import controller_map_figure

        result["figure"] = str(controller_map_figure(result, args.figure))
    if args.json:
        dump_json(result, indent=1)
    else:
        print(format_map(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
