"""Command lines of the analysis chain: argument parsing and printing, no physics."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from symbolic.models import MODELS as WALKER_MODELS
from symbolic.realistic_walker import NominalGait, RealisticSetup, RealisticWalkerParameters, designed_walker
from symbolic.simple_walker import PassiveWalkerParameters, SimpleWalker, SimpleWalkerParameters, passive_gaits

from .cli import BadInput, Parser, bad_input, check_out_folder, dump_json, run
from .cli import join_negative_values as _join_negative_values
from .step_to_step import PAPER_DISTURBANCES, PAPER_INDICATORS, parse_disturbances, parse_indicators
from .sweep import analyse_gait, retraction_sweep

MODELS = tuple(WALKER_MODELS)
#: default retraction speeds per model: a grid that reaches past both stable edges
DEFAULT_SPEEDS = {"simple": "-1.0:0.3:0.02", "realistic": "-1.5:0.6:0.07"}
#: default resolution of the stable edges and the optimum per model
DEFAULT_TOLERANCE = {"simple": 1e-4, "realistic": 2e-3}
#: the paper's numbers, printed beside ours
PAPER = {
    "simple": {"stable_range": "-0.80 to 0.12", "optimum": "-0.35"},
    "realistic": {"stable_range": "-1.1 to 0.4", "optimum": "-0.50"},
}
#: most speeds one sweep takes: more would take days (a realistic speed costs about a second)
MAX_SPEEDS = 10_000
#: the largest normalized retraction speed a sweep takes: eq. (1)'s speeds of real gaits lie within
#: +-1.5; far beyond, the swing-leg line leaves any reach of the leg
MAX_ABS_SPEED = 1e3


def parse_speeds(text: str) -> np.ndarray:
    """``START:STOP:STEP`` (STOP included) or a comma list of normalized retraction speeds."""
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if step <= 0 or stop < start:
                raise argparse.ArgumentTypeError(f"speeds {text!r}: need START <= STOP and STEP > 0 in START:STOP:STEP")
            count = math.floor((stop - start) / step + 1e-9) + 1 if math.isfinite((stop - start) / step) else math.inf
            if not count <= MAX_SPEEDS:
                raise argparse.ArgumentTypeError(
                    f"speeds {text!r} give {count:.3g} speeds; at most {MAX_SPEEDS} are allowed"
                )
            values = start + step * np.arange(int(count))
        else:
            values = np.array([float(p) for p in text.split(",") if p.strip()])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"cannot read speeds {text!r}: give START:STOP:STEP (e.g. -1:0.3:0.02) or a comma list"
        ) from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"speeds {text!r} must be finite numbers")
    if np.max(np.abs(values)) > MAX_ABS_SPEED:
        raise argparse.ArgumentTypeError(
            f"speeds {text!r}: a normalized retraction speed must lie within "
            f"+-{MAX_ABS_SPEED:g} (the paper's lie within +-1.5)"
        )
    if values.size > MAX_SPEEDS:
        raise argparse.ArgumentTypeError(f"speeds {text!r} give {values.size} speeds; at most {MAX_SPEEDS} are allowed")
    # rounding strips the grid's float noise; it would overflow a speed near the float limit
    rounded = np.round(values, 12)
    return np.where(np.isfinite(rounded), rounded, values)


def _finite(name, positive=False):
    """An argparse type: a finite number (and positive, if asked), named in its error."""

    def check(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        if positive and not value > 0:
            raise argparse.ArgumentTypeError(f"{name} must be positive, got {text}")
        return value

    return check


def _positive(name):
    return _finite(name, positive=True)


def _step_length(text):
    value = _positive("step length")(text)
    if not value < 2:
        raise argparse.ArgumentTypeError(f"step length must lie in (0, 2) leg lengths, got {text}")
    return value


def _slope(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"slope must be a number in radians, got {text!r}") from None
    if not abs(value) < 0.5:
        raise argparse.ArgumentTypeError(f"slope must lie in (-0.5, 0.5) rad, got {text}")
    return value


def _whole(name, minimum=1, maximum=None):
    def check(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be at least {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"{name} must be at most {maximum}, got {value}")
        return value

    return check


def add_time_step_option(p: argparse.ArgumentParser):
    p.add_argument(
        "--dt",
        type=_positive("dt"),
        default=RealisticSetup.dt,
        help=f"realistic model: integration time step [s] ({RealisticSetup.dt:g}; events are located "
        "to 1e-12 s whatever it is)",
    )


def add_execution_options(p: argparse.ArgumentParser, default_workers: str):
    g = p.add_argument_group("where the work runs (results are identical everywhere)")
    g.add_argument(
        "--workers",
        type=_whole("workers", 0, 1024),
        default=None,
        help=f"local Dask cluster of N worker processes; 0 runs in this process ({default_workers})",
    )
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of an existing Dask scheduler, e.g. tcp://10.0.0.5:8786",
    )


def make_runner(args, progress: bool, auto_workers: int | None = None):
    """The Runner the options ask for; ``auto_workers`` when neither option is given."""
    from .execution import Runner

    workers = args.workers if args.workers is not None else auto_workers
    runner = Runner(scheduler=args.scheduler, workers=workers or None, progress=progress)
    # an address that does not answer is told at once, not after the work before the first map
    return runner.connect() if args.scheduler else runner


def gsn_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m linsys.gsn",
        description="Sweep a walker over swing-leg retraction speeds: fixed points, Floquet multipliers, "
        "the step-to-step system and the Gait Sensitivity Norm (Hobbelen & Wisse 2008).",
    )
    p.add_argument("--model", choices=MODELS, default="simple", help="walker model (default: simple)")
    p.add_argument(
        "--speeds",
        type=parse_speeds,
        default=None,
        help="normalized retraction speeds, START:STOP:STEP or a comma list (default "
        + ", ".join(f"{m} {s}" for m, s in DEFAULT_SPEEDS.items())
        + ")",
    )
    p.add_argument(
        "--tolerance",
        type=_positive("tolerance"),
        default=None,
        help="resolution of the stable edges and the optimum (default "
        + ", ".join(f"{m} {t:g}" for m, t in DEFAULT_TOLERANCE.items())
        + ")",
    )
    p.add_argument("--step-length", type=_step_length, default=0.54, help="nominal step length [leg lengths] (0.54)")
    p.add_argument("--froude", type=_positive("Froude number"), default=0.16, help="nominal Froude number (0.16)")
    p.add_argument(
        "--slope",
        type=_slope,
        default=None,
        help="floor slope [rad], downhill positive (0 for simple, 0.009 for passive)",
    )
    p.add_argument(
        "--leg-length",
        type=_positive("leg length"),
        default=1.0,
        help="simple and passive models: leg length [m], converts floor heights to metres (1.0); "
        "the realistic model's is Table I's 0.62 m",
    )
    add_time_step_option(p)
    add_push_off_options(p)
    p.add_argument(
        "--disturbances",
        type=_disturbances,
        default=PAPER_DISTURBANCES,
        help="the GSN's disturbances NAME[:SCALE],...: floor_height [m], hip_impulse [m/s] (floor_height: the paper's)",
    )
    p.add_argument(
        "--indicators",
        type=_indicators,
        default=PAPER_INDICATORS,
        help="the GSN's gait indicators NAME[:FAILURE],...: step_time, step_length, each weighted by "
        "FAILURE times its nominal value (step_time:0.2, the paper's)",
    )
    p.add_argument("--out", type=Path, default=Path("figures"), help="folder for the figures (figures/)")
    p.add_argument("--no-figures", action="store_true", help="do not write figures")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    add_execution_options(p, "default: in this process, the sweep takes seconds")
    return p


def add_push_off_options(p):
    p.add_argument(
        "--push-off-gain",
        type=_finite("push-off gain"),
        default=0.0,
        help="state-dependent push-off: energy per unit of kinetic-energy deficit after heel strike "
        "(0: the paper's constant push-off)",
    )
    p.add_argument(
        "--push-off-maximum",
        type=_positive("push-off maximum"),
        default=None,
        help="largest push-off energy (M g l for simple, J for realistic; default: no limit)",
    )


def _disturbances(text):
    try:
        return parse_disturbances(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _indicators(text):
    try:
        return parse_indicators(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _pairs(values):
    return [[float(np.real(z)), float(np.imag(z))] for z in values]


def _gait_record(analysis, **extra):
    gait = analysis
    fl = gait.floquet
    record = dict(extra)
    record.update(
        {
            "floquet_multipliers": _pairs(fl.multipliers) if fl else None,
            "stable": bool(gait.stable),
            "dominant_mode": fl.dominant.name if fl else None,
            "inverse_gsn_mm": gait.inverse_gsn_mm,
            "impulse_response": (gait.impulse_response.normalized.tolist() if gait.impulse_response else None),
            "first_step_energy_share": gait.first_step_energy_share,
        }
    )
    if gait.failure:
        record["failure"] = gait.failure
    return record


def _simple_walker_factory(args):
    base = SimpleWalkerParameters(
        step_length=args.step_length,
        froude=args.froude,
        slope=0.0 if args.slope is None else args.slope,
        leg_length=args.leg_length,
        push_off_gain=getattr(args, "push_off_gain", 0.0),
        push_off_maximum=getattr(args, "push_off_maximum", None),
    )
    return WalkerAtSpeed(base, *_gsn_choice(args))


def _gsn_choice(args):
    return (
        tuple(getattr(args, "disturbances", PAPER_DISTURBANCES)),
        tuple(getattr(args, "indicators", PAPER_INDICATORS)),
    )


def _with_choice(walker, disturbances, indicators):
    walker.gsn_disturbances, walker.gsn_indicators = disturbances, indicators
    return walker


@dataclasses.dataclass(frozen=True)
class WalkerAtSpeed:
    """Picklable ``speed -> SimpleWalker`` for sweeps that run on other processes."""

    base: SimpleWalkerParameters
    disturbances: tuple = PAPER_DISTURBANCES
    indicators: tuple = PAPER_INDICATORS

    def __call__(self, speed):
        return _with_choice(SimpleWalker(self.base, retraction_speed=float(speed)), self.disturbances, self.indicators)


@dataclasses.dataclass(frozen=True)
class RealisticAtSpeed:
    """Picklable ``speed -> realistic walker`` with the nominal gait solved at that speed."""

    base: RealisticSetup
    disturbances: tuple = PAPER_DISTURBANCES
    indicators: tuple = PAPER_INDICATORS

    def __call__(self, speed):
        return _with_choice(
            designed_walker(dataclasses.replace(self.base, retraction_speed=float(speed))),
            self.disturbances,
            self.indicators,
        )


def _realistic_factory(args):
    if args.slope is not None:
        raise BadInput("--slope applies to the simple and passive models only")
    try:
        return RealisticAtSpeed(
            RealisticSetup(
                step_length=args.step_length,
                froude=args.froude,
                dt=args.dt,
                push_off_gain=getattr(args, "push_off_gain", 0.0),
                push_off_maximum=getattr(args, "push_off_maximum", None),
            ),
            *_gsn_choice(args),
        )
    except ValueError as exc:
        raise bad_input(exc) from None


def run_gsn(args) -> dict:
    """The whole ``linsys.gsn`` job as a JSON-ready dict (figures written if asked)."""
    if not args.no_figures:
        check_out_folder(args.out)
    if args.model == "passive":
        try:
            params = PassiveWalkerParameters(
                slope=0.009 if args.slope is None else args.slope, leg_length=args.leg_length
            )
        except ValueError as exc:
            raise bad_input(exc) from None
        gaits = [analyse_gait(w, fp.state) for w, fp in passive_gaits(params)]
        names = ["long-period", "short-period"] + [f"gait {k}" for k in range(3, len(gaits) + 1)]
        sweep = [
            _gait_record(g, gait=n, step_time=g.fixed_point.step_time, fixed_point=g.fixed_point.state.tolist())
            for n, g in zip(names, gaits)
        ]
        stable = [g for g in gaits if g.inverse_gsn_mm is not None]
        best = max(stable, key=lambda g: g.inverse_gsn_mm) if stable else None
        first = gaits[0].fixed_point if gaits else None
        return {
            "model": "passive",
            "nominal": {
                "step_time": first.step_time if first else None,
                "step_length": first.step.output("step_length") if first else None,
                "fixed_point": first.state.tolist() if first else None,
            },
            "sweep": sweep,
            "stable_range": None,
            "optimal_retraction_speed": None,
            "max_inverse_gsn_mm": best.inverse_gsn_mm if best else None,
        }
    speeds = args.speeds if args.speeds is not None else parse_speeds(DEFAULT_SPEEDS[args.model])
    tol = args.tolerance if args.tolerance is not None else DEFAULT_TOLERANCE[args.model]
    if args.model == "realistic":
        make = _realistic_factory(args)
        gait = NominalGait(args.step_length, args.froude)
        table = RealisticWalkerParameters()
        nominal = {
            "step_time": gait.step_time(table),
            "step_length": gait.step_length * table.leg_length,
            "fixed_point": None,
        }
        figures = {"floquet": "fig11_floquet_realistic.png", "gsn": "fig18_inverse_gsn_realistic.png"}
    else:
        try:
            make = _simple_walker_factory(args)
            gait = make(0.0).nominal
        except ValueError as exc:
            raise bad_input(exc) from None
        nominal = {
            "step_time": gait.step_time,
            "step_length": gait.step_length,
            "fixed_point": gait.fixed_point.tolist(),
        }
        figures = {"floquet": "fig07_floquet_multipliers.png", "gsn": "fig16_inverse_gsn.png"}
    with make_runner(args, progress=not args.json) as runner:
        result = retraction_sweep(make, speeds, tol=tol, mapper=runner.map)
    if nominal["fixed_point"] is None:  # the realistic gait is designed per speed: show the one nearest 0
        near = min(
            (g for g in result.gaits if g.fixed_point is not None),
            key=lambda g: abs(g.walker.control.retraction_speed),
            default=None,
        )
        nominal["fixed_point"] = near.fixed_point.state.tolist() if near else None
    if not args.no_figures:
        from .figures import floquet_figure, gsn_figure

        floquet_figure(result, args.out / figures["floquet"], model=args.model)
        gsn_figure(result, args.out / figures["gsn"], model=args.model)
    return {
        "model": args.model,
        "nominal": nominal,
        "sweep": [_gait_record(g, retraction_speed=float(s)) for s, g in zip(result.speeds, result.gaits)],
        "stable_range": list(result.stable_range) if result.stable_range else None,
        "optimal_retraction_speed": result.optimal_speed,
        "max_inverse_gsn_mm": result.max_inverse_gsn_mm,
        "first_step_energy_share_range": _share_range(result),
    }


def _share_range(result):
    shares = [g.first_step_energy_share for g in result.gaits if g.stable]
    return [min(shares), max(shares)] if shares else None


def _print_table(report, out=None):
    out = sys.stdout if out is None else out
    nom = report["nominal"]
    point = np.round(nom["fixed_point"], 6).tolist() if nom["fixed_point"] is not None else None
    if nom["step_time"] is None:
        print(f"model: {report['model']}   no gait found", file=out)
    else:
        print(
            f"model: {report['model']}   nominal step time {nom['step_time']:.4f}, step length "
            f"{nom['step_length']:.4f}, fixed point {point}",
            file=out,
        )
    key = "retraction_speed" if report["model"] != "passive" else "gait"
    print(f"{key:>16}  {'Floquet multipliers':<42} {'dominant':<12} {'1/GSN [mm]':>10}", file=out)
    for row in report["sweep"]:
        lam = row["floquet_multipliers"] or []
        text = (
            ", ".join(f"{re:+.4f}" + (f"{im:+.4f}j" if abs(im) > 0 else "") for re, im in lam)
            or f"no gait: {row.get('failure') or 'no fixed point'}"[:42]
        )
        inv = f"{row['inverse_gsn_mm']:.3f}" if row["inverse_gsn_mm"] is not None else "unstable"
        label = f"{row[key]:+.3f}" if key == "retraction_speed" else row[key]
        print(f"{label:>16}  {text:<42} {str(row['dominant_mode']):<12} {inv:>10}", file=out)
    if report["stable_range"]:
        lo, hi = report["stable_range"]
        paper = PAPER[report["model"]]
        print(f"stable range: {lo:+.4f} to {hi:+.4f} (paper: {paper['stable_range']})", file=out)
        print(
            f"GSN-optimal retraction speed: {report['optimal_retraction_speed']:+.4f}, 1/GSN = "
            f"{report['max_inverse_gsn_mm']:.3f} mm (paper: {paper['optimum']})",
            file=out,
        )
        lo, hi = report["first_step_energy_share_range"]
        paper = (
            " (paper: 85 % to 91 %)" if report["model"] == "simple" else " (the paper gives it for the simple model)"
        )
        print(
            f"energy of a step-down left after the disturbed step: {100 * lo:.1f} % to {100 * hi:.1f} % "
            f"over the stable speeds{paper}",
            file=out,
        )
    elif report["model"] != "passive":
        print("no retraction speed in the sweep gives a stable gait", file=out)


def join_negative_values(argv):
    """``--speeds -1:0.3:0.1`` -> ``--speeds=-1:0.3:0.1`` for every option (see :mod:`linsys.cli`)."""
    return _join_negative_values(argv)


def gsn_command(argv=None) -> int:
    return run("python -m linsys.gsn", _gsn_command, argv)


def _gsn_command(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = gsn_parser().parse_args(join_negative_values(argv))
    report = run_gsn(args)
    if args.json:
        dump_json(report)
    else:
        _print_table(report)
        if not args.no_figures and args.model != "passive":
            print(f"figures written to {args.out}/", file=sys.stdout)
    return 0


DEFAULT_REJECTION_SPEEDS = {"simple": "-0.8:0.12:0.04", "realistic": "-1.3:0.3:0.1"}
#: trials per size by default: a realistic step costs about 1000 times a simple one
DEFAULT_TRIALS = {"simple": 200, "realistic": 50}
#: steps per trial, the paper's 80 for every model (fewer on request, and reported as fewer)
PAPER_STEPS = 80
DEFAULT_STEPS = {"simple": PAPER_STEPS, "realistic": PAPER_STEPS}


def rejection_parser() -> argparse.ArgumentParser:
    from .rejection import CRITERIA, DEFAULT_CRITERION

    p = Parser(
        prog="python -m linsys.rejection",
        description="Actual disturbance rejection on random floors against 1/GSN (Fig. 19 left): the largest "
        "floor disturbance (2 sigma) at which the walker completes 97.5 % of its steps, in one of "
        "four readings (--criterion).",
    )
    p.add_argument("--model", choices=("simple", "realistic"), default="simple", help="walker model (default: simple)")
    p.add_argument(
        "--speeds",
        type=parse_speeds,
        default=None,
        help="normalized retraction speeds (default "
        + ", ".join(f"{m} {s}" for m, s in DEFAULT_REJECTION_SPEEDS.items())
        + ")",
    )
    p.add_argument(
        "--trials",
        type=_whole("trials"),
        default=None,
        help="trials per size (" + ", ".join(f"{m} {n}" for m, n in DEFAULT_TRIALS.items()) + ")",
    )
    p.add_argument(
        "--steps",
        type=_whole("steps"),
        default=None,
        help=f"steps per trial (the paper's {PAPER_STEPS} for every model)",
    )
    p.add_argument("--seed", type=_whole("seed", 0), default=0, help="seed of the floor sequences (0)")
    p.add_argument(
        "--tolerance-mm",
        type=_positive("tolerance"),
        default=0.01,
        help="bisection resolution of the disturbance size [mm] (0.01)",
    )
    p.add_argument(
        "--bootstrap",
        type=_whole("bootstrap"),
        default=1000,
        help="bootstrap resamples for the confidence interval (1000)",
    )
    p.add_argument(
        "--floor",
        choices=("differences", "levels"),
        default="differences",
        help="Gaussian per-step height differences (default) or Gaussian floor levels",
    )
    p.add_argument(
        "--criterion",
        choices=tuple(CRITERIA),
        default=DEFAULT_CRITERION,
        help="reading of 'finish 97.5 %% of the steps': mean-fraction (the mean over trials of the "
        "fraction of steps completed before the first fall is at least 0.975), per-step (at most "
        "2.5 %% of all steps end in a fall, the walker restarting on its limit cycle after each), "
        "median-trial (the median trial completes ceil(0.975 steps) steps), all-trials (97.5 %% "
        f"of the trials complete every step); default {DEFAULT_CRITERION}",
    )
    p.add_argument(
        "--compare-criteria",
        action="store_true",
        help="also estimate every other criterion from the same trials, with R^2 and actual/(1/GSN) per criterion",
    )
    p.add_argument("--step-length", type=_step_length, default=0.54, help="nominal step length [leg lengths]")
    p.add_argument("--froude", type=_positive("Froude number"), default=0.16, help="nominal Froude number")
    p.add_argument("--leg-length", type=_positive("leg length"), default=1.0, help="leg length [m] (1.0)")
    add_time_step_option(p)
    add_push_off_options(p)
    p.add_argument(
        "--out",
        type=Path,
        default=Path("rejection"),
        help="folder for finished results (reused by reruns) and the figure (rejection/)",
    )
    p.add_argument("--no-figures", action="store_true", help="do not write the figure")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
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
    import os

    from .execution import ResultStore
    from .rejection import rejection_sweep

    speeds = args.speeds if args.speeds is not None else parse_speeds(DEFAULT_REJECTION_SPEEDS[args.model])
    trials = args.trials if args.trials is not None else DEFAULT_TRIALS[args.model]
    steps = args.steps if args.steps is not None else DEFAULT_STEPS[args.model]
    _check_rejection_size(trials, steps, args.bootstrap)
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
        from .figures import rejection_figure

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


def rejection_command(argv=None) -> int:
    return run("python -m linsys.rejection", _rejection_command, argv)


def _rejection_command(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = rejection_parser().parse_args(join_negative_values(argv))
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
