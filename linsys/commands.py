"""The GSN sweep's command line (``python -m linsys.gsn``): argument parsing and printing.

It builds no walker and runs no analysis of its own: the walkers come from
:mod:`symbolic.models`, the sweep from :mod:`linsys.sweep`, the figures from :mod:`linsys.plots`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from symbolic.models import RealisticAtSpeed, WalkerAtSpeed
from symbolic.realistic_walker import RealisticSetup
from symbolic.simple_walker import PassiveWalkerParameters, SimpleWalkerParameters, passive_gaits

from .cli import (  # noqa: F401  (MAX_SPEEDS, MAX_ABS_SPEED, parse_speeds: the command's limits, as before)
    MAX_ABS_SPEED,
    MAX_SPEEDS,
    BadInput,
    Parser,
    add_control_option,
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
    finite,
    make_runner,
    parse_speeds,
    positive,
    realistic_control,
    run,
    slope,
    step_length,
)
from .cli import join_negative_values as _join_negative_values
from .step_to_step import PAPER_DISTURBANCES, PAPER_INDICATORS, AnalysisSpec, parse_disturbances, parse_indicators
from .sweep import analyse_gait, retraction_sweep

#: the walkers a retraction sweep takes (of :data:`symbolic.models.MODELS`)
MODELS = ("simple", "passive", "realistic")
#: default retraction speeds per model: a grid that reaches past both stable edges
DEFAULT_SPEEDS = {"simple": "-1.0:0.3:0.02", "realistic": "-1.5:0.6:0.07"}
#: default resolution of the stable edges and the optimum per model
DEFAULT_TOLERANCE = {"simple": 1e-4, "realistic": 2e-3}
#: the paper's numbers, printed beside ours
PAPER = {
    "simple": {"stable_range": "-0.80 to 0.12", "optimum": "-0.35"},
    "realistic": {"stable_range": "-1.1 to 0.4", "optimum": "-0.50"},
}


def gsn_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m linsys.gsn",
        description="Sweep a walker over swing-leg retraction speeds: fixed points, Floquet multipliers, "
        "the step-to-step system and the Gait Sensitivity Norm (Hobbelen & Wisse 2008).",
    )
    add_model_option(p, MODELS)
    add_speeds_option(p, DEFAULT_SPEEDS)
    p.add_argument(
        "--tolerance",
        type=positive("tolerance"),
        default=None,
        help="resolution of the stable edges and the optimum (default "
        + ", ".join(f"{m} {t:g}" for m, t in DEFAULT_TOLERANCE.items())
        + ")",
    )
    add_gait_options(p)
    p.add_argument(
        "--slope",
        type=slope,
        default=None,
        help="floor slope [rad], downhill positive (0 for simple, 0.009 for passive)",
    )
    add_time_step_option(p)
    add_push_off_options(p)
    add_friction_option(p)
    add_control_option(p)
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
    add_output_options(p, Path("figures"), "folder for the figures (figures/)", figures="figures")
    add_execution_options(p, "default: in this process, the sweep takes seconds")
    return p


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
    return WalkerAtSpeed(base)


def _analysis_spec(args) -> AnalysisSpec:
    return AnalysisSpec(args.disturbances, args.indicators)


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
                friction=getattr(args, "friction", None),
                control=realistic_control(args),
            )
        )
    except ValueError as exc:
        raise bad_input(exc) from None


def run_gsn(args) -> dict:
    """The whole ``linsys.gsn`` job as a JSON-ready dict (figures written if asked)."""
    check_realistic_options(args)
    if not args.no_figures:
        check_out_folder(args.out)
    if args.model == "passive":
        try:
            params = PassiveWalkerParameters(
                slope=0.009 if args.slope is None else args.slope, leg_length=args.leg_length
            )
        except ValueError as exc:
            raise bad_input(exc) from None
        gaits = [analyse_gait(w, fp.state, spec=_analysis_spec(args)) for w, fp in passive_gaits(params)]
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
        nominal = make.nominal()
        figures = {"floquet": "fig11_floquet_realistic.png", "gsn": "fig18_inverse_gsn_realistic.png"}
    else:
        try:
            make = _simple_walker_factory(args)
            nominal = make.nominal()
        except ValueError as exc:
            raise bad_input(exc) from None
        figures = {"floquet": "fig07_floquet_multipliers.png", "gsn": "fig16_inverse_gsn.png"}
    with make_runner(args, progress=not args.json) as runner:
        result = retraction_sweep(make, speeds, tol=tol, mapper=runner.map, spec=_analysis_spec(args))
    if nominal["fixed_point"] is None:  # the realistic gait is designed per speed: show the one nearest 0
        near = min(
            (g for g in result.gaits if g.fixed_point is not None),
            key=lambda g: abs(g.walker.control.retraction_speed),
            default=None,
        )
        nominal["fixed_point"] = near.fixed_point.state.tolist() if near else None
    if not args.no_figures:
        from .plots import floquet_figure, gsn_figure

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
