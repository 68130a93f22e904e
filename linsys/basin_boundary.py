"""The saddle gaits beside a stable gait: where its basin ends, and how a stable range ends in a fold.

A walker that survives every floor step up to a critical one and falls just beyond it has
crossed the edge of its gait's basin of attraction.  For a limit cycle walker that edge is
the stable manifold of a second, unstable periodic gait, a *saddle*: a trial started just
past the critical floor step first runs to the saddle, lingers there (its state hardly moves
from step to step), and only then leaves along the saddle's unstable direction and falls.

:func:`saddle_gait` finds it.  It locates the critical single floor step of one sign
(:func:`linsys.calibrated_gsn.critical_floor_step`, bisected to 1 um), walks the trial a
relative ``overshoot`` past it, takes the step at which that trial moves least, and runs
Newton (:func:`symbolic.fixed_point`) from there.  The result has the saddle's section state,
its Floquet multipliers (one outside the unit circle), its step time and its distance from the
stable gait, and the trial's *escape*: how many steps the fall took after the lingering.

What the saddles show (docs/basin_boundary.md): at the slow end of the stable range the
stable gait and the saddle of the step-up side approach each other and merge, the stable
multiplier rising to 1 and the saddle's falling to 1.  The stable range ends there in a
saddle-node (fold) bifurcation, on the simple walker as on the seven-link one.  Near it a
small step-up is enough to cross the basin's edge, and the fall then takes tens of steps:
the per-step reading of the actual rejection, which restarts the walker after every fall, is
then set by that escape time as much as by how often the floor pushes the walker out.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from .calibrated_gsn import CALIBRATION_STEPS, LARGEST_STEP, RESOLUTION, critical_floor_step
from .floquet import floquet_analysis

#: how far past the critical floor step the lingering trial starts, relative: close enough
#: that it passes within Newton's reach of the saddle, far enough that it does fall
OVERSHOOT = 5e-4
#: steps the lingering trial may walk before it falls
ESCAPE_STEPS = 200
SIDES = {"up": -1, "down": +1}


class SaddleNotFound(RuntimeError):
    """No saddle gait on this side of the gait, with the reason (and the critical floor step
    [m] and its fall's kind, where the walker has one on that side)."""

    def __init__(self, reason: str, critical: dict | None = None):
        super().__init__(reason)
        self.reason = reason
        self.critical = critical


@dataclass(frozen=True)
class SaddleGait:
    """An unstable periodic gait on the edge of a stable gait's basin.

    Attributes
    ----------
    side : str
        ``"up"`` or ``"down"``: the sign of the single floor step that reaches it.
    critical_floor_step_m : float
        The smallest floor step of that sign [m, step-down positive] at which the walker falls.
    fall_kind : str
        How the walker falls past the critical step.
    state : ndarray, shape (n,)
        The saddle's section state (the walker's ``state_names``).
    residual : float
        Its fixed point residual ``max |P(v) - v|``.
    multipliers : ndarray of complex
        Its Floquet multipliers over the dynamic states, largest first.
    step_time : float
        Its step time [the walker's time unit].
    distance : float
        ``|v_saddle - v_gait|`` over the section state [the state's units, as one vector].
    lingering_step : int
        The step of the trial past the critical floor step that moves least (from which
        Newton starts).
    escape_steps : int
        Steps from the lingering to the fall.
    """

    side: str
    critical_floor_step_m: float
    fall_kind: str
    state: np.ndarray
    residual: float
    multipliers: np.ndarray
    step_time: float
    distance: float
    lingering_step: int
    escape_steps: int

    @property
    def unstable_multiplier(self) -> complex:
        return complex(self.multipliers[0])

    def as_dict(self) -> dict:
        return {
            "side": self.side,
            "critical_floor_step_m": self.critical_floor_step_m,
            "fall_kind": self.fall_kind,
            "state": self.state.tolist(),
            "residual": self.residual,
            "multipliers": [[m.real, m.imag] for m in self.multipliers],
            "step_time": self.step_time,
            "distance": self.distance,
            "lingering_step": self.lingering_step,
            "escape_steps": self.escape_steps,
        }


def check_side(side: str) -> int:
    """The floor step's sign for ``side`` (``"up"`` or ``"down"``), else a ValueError naming it."""
    if side not in SIDES:
        raise ValueError(f"unknown side {side!r}; choose from {', '.join(SIDES)}")
    return SIDES[side]


def saddle_gait(
    walker,
    fixed_point,
    side: str = "up",
    overshoot: float = OVERSHOOT,
    steps: int = CALIBRATION_STEPS,
    largest: float = LARGEST_STEP,
    resolution: float = RESOLUTION,
) -> SaddleGait:
    """The saddle gait that the single floor steps of ``side`` reach (module docstring).

    Parameters
    ----------
    walker, fixed_point
        The walker and its stable gait.
    side : str
        ``"up"`` (step-ups) or ``"down"`` (step-downs).
    overshoot : float
        The lingering trial's floor step over the critical one, minus one [-], in (0, 0.1].
    steps, largest, resolution
        Of the critical floor step's search (:func:`linsys.calibrated_gsn.critical_floor_step`).

    Raises
    ------
    SaddleNotFound
        Where the walker survives every floor step of that side up to ``largest``, where
        the trial past the critical step falls without lingering, or where Newton does not
        converge from the lingering state.
    """
    from symbolic import Fall, FixedPointNotFound
    from symbolic import fixed_point as newton

    sign = check_side(side)
    if not (isinstance(overshoot, (int, float)) and 0 < overshoot <= 0.1):
        raise ValueError(f"overshoot must lie in (0, 0.1], got {overshoot!r}")
    critical = critical_floor_step(walker, fixed_point.state, sign, steps, largest, resolution)
    h = critical["floor_step_m"]
    if h is None:
        raise SaddleNotFound(f"the walker survives every single step-{side} up to {largest * 1000:g} mm")
    x, states = np.asarray(fixed_point.state, dtype=float), []
    for k in range(ESCAPE_STEPS):
        states.append(x)
        result = walker.step(x, h * (1 + overshoot) / walker.length_unit if k == 0 else 0.0)
        if isinstance(result, Fall):
            break
        x = result.next_state
    else:
        raise SaddleNotFound(
            f"the trial {overshoot:g} past the critical step-{side} walks {ESCAPE_STEPS} steps", critical
        )
    moves = [np.linalg.norm(states[k + 1] - states[k]) for k in range(1, len(states) - 1)]
    if not moves:
        raise SaddleNotFound(
            f"the trial past the critical step-{side} ({abs(h) * 1000:.3f} mm) falls at once ({result.kind.value}): "
            "it reaches no saddle",
            {**critical, "fall_kind": result.kind.value},
        )
    lingering = 1 + int(np.argmin(moves))
    try:
        saddle = newton(walker, guess=states[lingering])
    except FixedPointNotFound as exc:
        raise SaddleNotFound(
            f"Newton from the lingering step {lingering} of the trial past the critical step-{side} "
            f"does not converge: {exc.reason}",
            critical,
        ) from None
    distance = float(np.linalg.norm(saddle.state - fixed_point.state))
    if distance < 1e-6:
        raise SaddleNotFound(f"Newton from the lingering step {lingering} returns to the stable gait", critical)
    return SaddleGait(
        side=side,
        critical_floor_step_m=float(h),
        fall_kind=result.kind.value,
        state=saddle.state,
        residual=float(saddle.residual),
        multipliers=floquet_analysis(walker, saddle).multipliers,
        step_time=float(saddle.step.step_time),
        distance=distance,
        lingering_step=lingering,
        escape_steps=len(states) - lingering,
    )


def fall_intervals(walker, start, size_mm: float, trials: int = 50, steps: int = 80, seed: int = 0) -> dict:
    """Random floors of ``size_mm`` [mm] (= 2 sigma), each trial restarting from ``start``
    after every fall, as the per-step reading of the actual rejection walks them
    (:func:`linsys.rejection.falls_on`, the same floors): ``{"size_mm", "falls_per_step",
    "intervals"}``, the second the share of all steps that end in a fall, the third the steps
    from each start or restart to its fall (the walk's remainder after the last fall is not
    one)."""
    from .rejection import check_counts, check_size, falls_on, floor_normals, trial_heights

    size_mm = check_size(size_mm)
    check_counts(trials=trials, steps=steps)
    intervals = [
        n
        for heights in trial_heights(walker, size_mm, floor_normals(seed, trials, steps))
        for n, _ in falls_on(walker, start, heights)
    ]
    return {"size_mm": size_mm, "falls_per_step": len(intervals) / (trials * steps), "intervals": intervals}


def analyse_speed(model: str, speed: float, sides=("up",), floors=(), trials: int = 50) -> dict:
    """The stable gait of ``model`` at one retraction speed and its saddles, JSON-ready, with
    :func:`fall_intervals` on random floors of each size in ``floors`` [mm] (``trials`` each)."""
    from symbolic import fixed_point
    from symbolic.models import NO_GAIT, build_walker

    try:
        walker = build_walker(model, {"retraction_speed": float(speed)})
        gait = fixed_point(walker)
    except NO_GAIT as exc:
        return {"speed": speed, "failure": getattr(exc, "reason", str(exc))}
    out = {
        "speed": speed,
        "step_time": float(gait.step.step_time),
        "multipliers": [[m.real, m.imag] for m in floquet_analysis(walker, gait).multipliers],
        "saddles": {},
    }
    for side in sides:
        try:
            out["saddles"][side] = saddle_gait(walker, gait, side).as_dict()
        except SaddleNotFound as exc:
            out["saddles"][side] = {"failure": exc.reason, "critical": exc.critical}
    out["floors"] = [fall_intervals(walker, gait.state, float(size), trials) for size in floors]
    return out


def _print_text(result: dict, out=sys.stdout):
    s = result["speed"]
    if "failure" in result:
        print(f"speed {s:+.3f}: no gait ({result['failure']})", file=out)
        return
    stable = result["multipliers"][0]
    print(f"speed {s:+.3f}: gait T {result['step_time']:.4f}, largest multiplier {stable[0]:+.4f}", file=out)
    for side, saddle in result["saddles"].items():
        if "failure" in saddle:
            critical = saddle["critical"]
            found = (
                f"critical {abs(critical['floor_step_m']) * 1000:.3f} mm, falls {critical['fall_kind']}; "
                if critical and critical["floor_step_m"] is not None
                else ""
            )
            print(f"   step-{side}: {found}no saddle ({saddle['failure']})", file=out)
            continue
        lam = saddle["multipliers"][0]
        print(
            f"   step-{side}: critical {abs(saddle['critical_floor_step_m']) * 1000:.3f} mm, falls "
            f"{saddle['fall_kind']}; saddle T {saddle['step_time']:.4f}, multiplier {lam[0]:+.4f}, "
            f"distance {saddle['distance']:.4f}, the fall {saddle['escape_steps']} steps after lingering",
            file=out,
        )
    for floor in result.get("floors", ()):
        gaps = floor["intervals"]
        spread = f"median {np.median(gaps):.1f}, fewest {min(gaps)}" if gaps else "no fall"
        print(
            f"   random floors {floor['size_mm']:g} mm: {100 * floor['falls_per_step']:.2f} % of the steps end in a "
            f"fall; steps from a (re)start to its fall: {spread}",
            file=out,
        )


def main(argv=None) -> int:
    from .cli import run

    return run("python -m linsys.basin_boundary", _main, argv)


def _main(argv=None) -> int:
    from .cli import Parser, dump_json, join_negative_values, parse_speeds, positive, whole

    def parse_sizes(text):
        return tuple(positive("floor size [mm]")(t) for t in text.split(","))

    p = Parser(prog="python -m linsys.basin_boundary", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", choices=("simple", "realistic"), default="realistic")
    p.add_argument(
        "--speeds",
        type=parse_speeds,
        default=parse_speeds("0.1,0.2,0.25,0.3,0.32"),
        help="normalized retraction speeds: a comma list or START:STOP:STEP (0.1,0.2,0.25,0.3,0.32)",
    )
    p.add_argument("--sides", default="up", help="up, down or up,down: the floor steps' signs (up)")
    p.add_argument(
        "--floors",
        type=parse_sizes,
        default=(),
        help="random-floor sizes [mm], e.g. 0.5,1.17: how often the walker falls there, restarting after each fall",
    )
    p.add_argument("--trials", type=whole("trials"), default=50, help="trials of 80 steps per floor size (50)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    args = p.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    sides = tuple(s.strip() for s in args.sides.split(","))
    for side in sides:
        if side not in SIDES:
            p.error(f"--sides: unknown side {side!r}; choose from {', '.join(SIDES)}")
    results = []
    for s in args.speeds:
        results.append(analyse_speed(args.model, float(s), sides, args.floors, args.trials))
        if not args.json:
            _print_text(results[-1])
    if args.json:
        dump_json({"model": args.model, "speeds": results}, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
