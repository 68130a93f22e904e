"""Passive swing-leg retraction against the prescribed trajectory, at the same effective speed.

    python -m linsys.passive_retraction [--model simple|realistic] [--stiffness=0.05:0.5:0.05]
                                        [--damping D] [--steps 300] [--roughness-mm 0.5] [--seed 0]
                                        [--out figures/] [--json]

For each hip-spring stiffness of a walker whose swing leg swings freely on a hip spring
(simple: :mod:`symbolic.spring_swing_walker`, kappa = k/(m g l); realistic: the hip
a spring and damper in swing instead of the trajectory, k in N m/rad; both with the
rest angle solved for the same nominal gait at every stiffness) this gives its
Floquet multipliers and 1/GSN, the swing leg's own
normalized speed at the nominal heel strike, and the effective retraction speed
measured as Fig. 6 measures it on Meta: the slope of the interleg angle at heel
strike against the step time over ``steps`` steps on a seeded rough floor,
normalized by eq. (1).  Beside it: the prescribed-trajectory walker at that
effective speed (its 1/GSN), and a figure of both against the prescribed sweep.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from symbolic.fixed_point import FixedPointNotFound, fixed_point
from symbolic.floor import floor_heights, floor_normals
from symbolic.realistic_walker import GaitDesignFailed, RealisticSetup, designed_walker
from symbolic.simple_walker import SimpleWalker
from symbolic.spring_swing_walker import NoSpringDesign, SpringSwingParameters, SpringSwingWalker
from symbolic.swing_leg import fitted_retraction_speed, normalized_retraction_speed

from .gait_sensitivity import UnstableGait, inverse_gsn_mm
from .step_to_step import step_to_step_system


@dataclass(frozen=True)
class PassiveRetraction:
    """One stiffness: the spring walker's gait and the prescribed walker at its effective speed.

    ``reason`` says why a row has no gait (no rest angle lands at T*, or the gait is
    unstable, then ``multipliers`` still holds its multipliers)."""

    hip_stiffness: float
    natural_frequency: float | None  #: sqrt(1 + kappa) [rad per sqrt(l/g)]; None for the realistic walker
    rest_angle: float | None  #: [rad]
    multipliers: tuple  #: moduli
    inverse_gsn_mm: float | None
    swing_speed: float | None  #: the swing leg's own normalized speed at heel strike, eq. (1)
    effective_speed: float | None  #: Fig. 6's fit over rough-floor steps
    prescribed_inverse_gsn_mm: float | None  #: the prescribed trajectory at the effective speed
    steps_walked: int = 0
    reason: str | None = None


def _prescribed(speed: float, model: str = "simple") -> float | None:
    try:
        w = (
            SimpleWalker(retraction_speed=speed)
            if model == "simple"
            else designed_walker(RealisticSetup(retraction_speed=speed))
        )
        return inverse_gsn_mm(step_to_step_system(w, fixed_point(w)))
    except (UnstableGait, FixedPointNotFound, GaitDesignFailed):
        return None


def _spring_walker(model, stiffness, damping, leg_length):
    """The walker, its nominal (T*, phi*) and its swing leg's own speed at heel strike."""
    if model == "simple":
        walker = SpringSwingWalker(SpringSwingParameters(hip_stiffness=stiffness, leg_length=leg_length))
        gait = fixed_point(walker)
        return (
            walker,
            gait,
            walker.nominal.step_time,
            walker.nominal.interleg_angle,
            walker.rest_angle,
            walker.swing_retraction_speed,
        )
    walker = designed_walker(RealisticSetup(hip_stiffness=stiffness, hip_damping=damping))
    gait = fixed_point(walker)
    c = walker.control
    # the section sits just before heel strike: its interleg rate is the landing one
    swing = normalized_retraction_speed(
        float(gait.state[walker.state_names.index("phidot")]), c.step_time, c.interleg_angle
    )
    return walker, gait, c.step_time, c.interleg_angle, c.hip_spring_rest, swing


def analyse_stiffness(
    stiffness: float,
    steps: int = 300,
    roughness_mm: float = 0.5,
    seed: int = 0,
    leg_length: float = 1.0,
    model: str = "simple",
    damping: float = 0.0,
) -> PassiveRetraction:
    """Design, analyse and walk the spring walker of one stiffness (see the module docstring)."""
    # the realistic leg's frequency depends on its pose: none is given rather than a NaN
    frequency = math.sqrt(1.0 + stiffness) if model == "simple" else None
    try:
        walker, gait, T_star, phi_star, rest, swing = _spring_walker(model, stiffness, damping, leg_length)
    except (NoSpringDesign, FixedPointNotFound, GaitDesignFailed) as exc:
        return PassiveRetraction(
            stiffness, frequency, None, (), None, None, None, None, reason=getattr(exc, "reason", str(exc))
        )
    system = step_to_step_system(walker, gait)
    moduli = tuple(float(m) for m in sorted(np.abs(np.linalg.eigvals(system.A)), reverse=True))
    try:
        inverse = inverse_gsn_mm(system)
    except UnstableGait as exc:
        return PassiveRetraction(stiffness, frequency, rest, moduli, None, swing, None, None, reason=str(exc))
    sigma = roughness_mm / 2 / 1000 / walker.length_unit
    heights = next(iter(floor_heights(floor_normals(seed, 1, steps), sigma, "differences")))
    v, times, angles = gait.state, [], []
    for h in heights:
        step = walker.step(v, floor_height=float(h))
        if step.fell:
            break
        times.append(step.step_time)
        angles.append(step.output("interleg_angle"))
        v = step.next_state
    effective = fitted_retraction_speed(times, angles, T_star, phi_star)[0] if len(times) >= 3 else None
    return PassiveRetraction(
        stiffness,
        frequency,
        rest,
        moduli,
        inverse,
        swing,
        effective,
        _prescribed(effective, model) if effective is not None else None,
        len(times),
        None if len(times) == steps else f"fell after {len(times)} steps",
    )


def figure(rows, out: Path, model: str = "simple") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    speeds = np.linspace(-0.84, 0.12, 25) if model == "simple" else np.linspace(-1.3, 0.3, 17)
    prescribed = [_prescribed(float(s), model) for s in speeds]
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    ax.plot(speeds, [np.nan if p is None else p for p in prescribed], "k-", label="prescribed trajectory (sweep)")
    ok = [r for r in rows if r.inverse_gsn_mm is not None and r.effective_speed is not None]
    ax.plot(
        [r.effective_speed for r in ok],
        [r.inverse_gsn_mm for r in ok],
        "o",
        color="tab:red",
        label="hip spring (Fig. 6 effective speed)",
    )
    for r in ok:
        ax.annotate(
            f"κ={r.hip_stiffness:g}",
            (r.effective_speed, r.inverse_gsn_mm),
            fontsize=7,
            textcoords="offset points",
            xytext=(4, 4),
        )
    ax.set_xlabel("effective normalized retraction speed [-]")
    ax.set_ylabel("1/GSN [mm]" + (" (l = 1 m)" if model == "simple" else ""))
    ax.set_title(f"{model} walker: a hip spring against the prescribed trajectory", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    from .plots import save_figure

    return save_figure(fig, Path(out) / f"passive_retraction_{model}.png", dpi=130)


#: most stiffnesses one run takes (each designs and walks a gait)
MAX_STIFFNESSES = 1000


def _grid(text: str) -> np.ndarray:
    parts = text.split(":")
    try:
        if len(parts) == 3:
            a, b, c = map(float, parts)
            if not (c > 0 and b >= a and math.isfinite(a) and math.isfinite(b)):
                raise ValueError
            if (b - a) / c + 1 > MAX_STIFFNESSES:
                raise argparse.ArgumentTypeError(f"stiffnesses {text!r} give more than {MAX_STIFFNESSES} values")
            values = np.round(np.arange(a, b + 0.5 * c, c), 10)
        else:
            values = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"stiffnesses must be START:STOP:STEP (STEP > 0, STOP >= START) or a comma list of numbers, got {text!r}"
        ) from None
    if not 0 < values.size <= MAX_STIFFNESSES:
        raise argparse.ArgumentTypeError(f"stiffnesses {text!r}: give 1 to {MAX_STIFFNESSES} values")
    if not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"stiffnesses must be finite numbers, got {text!r}")
    return values


def _check_stiffnesses(model, stiffnesses, damping):
    """Each stiffness (and the damping) as its walker's parameters accept it, before any work."""
    from .cli import bad_input

    for k in stiffnesses:
        try:
            if model == "simple":
                SpringSwingParameters(hip_stiffness=float(k))
            else:
                RealisticSetup(hip_stiffness=float(k), hip_damping=damping)
        except ValueError as exc:
            raise bad_input(exc) from None


def main(argv=None) -> int:
    from .cli import run

    return run("python -m linsys.passive_retraction", _main, argv)


def build_parser():
    """The command line's parser (no work done)."""
    from .cli import Parser, finite, positive, whole

    parser = Parser(prog="python -m linsys.passive_retraction", description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", choices=("simple", "realistic"), default="simple", help="walker (simple)")
    parser.add_argument(
        "--stiffness",
        type=_grid,
        default=None,
        help="hip stiffnesses: START:STOP:STEP or a comma list; simple: kappa = k/(m g l) "
        "(0.05:0.5:0.05), realistic: N m/rad (8:16:1)",
    )
    parser.add_argument(
        "--damping", type=finite("damping"), default=1.0, help="realistic: the hip spring's damping [N m s/rad] (1.0)"
    )
    parser.add_argument(
        "--steps",
        type=whole("steps", 3, 100_000),
        default=None,
        help="rough-floor steps for the Fig. 6 fit (simple 300, realistic 100)",
    )
    parser.add_argument(
        "--roughness-mm", type=positive("roughness"), default=0.5, help="2 sigma of the floor differences [mm] (0.5)"
    )
    parser.add_argument("--seed", type=whole("seed", 0), default=0, help="seed of the floor (0)")
    parser.add_argument("--out", type=Path, default=Path("figures"), help="folder for the figure (figures/)")
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    return parser


def _main(argv=None) -> int:
    from .cli import check_out_folder, dump_json, join_negative_values

    parser = build_parser()
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    if args.stiffness is None:
        args.stiffness = _grid("0.05:0.5:0.05" if args.model == "simple" else "8:16:1")
    if args.steps is None:
        args.steps = 300 if args.model == "simple" else 100
    _check_stiffnesses(args.model, args.stiffness, args.damping)
    if not args.no_figures:
        check_out_folder(args.out)
    rows = [
        analyse_stiffness(float(k), args.steps, args.roughness_mm, args.seed, model=args.model, damping=args.damping)
        for k in args.stiffness
    ]
    path = None if args.no_figures else figure(rows, args.out, args.model)
    if args.json:
        dump_json({"rows": [r.__dict__ for r in rows], "figure": str(path) if path else None}, indent=2)
        return 0
    print(
        f"{'kappa':>6} {'omega':>6} {'rest':>8} {'|multipliers|':>15} {'swing':>7} {'effective':>9} "
        f"{'1/GSN':>7} {'prescribed':>10}"
    )
    for r in rows:

        def f(x, fmt):
            return format(x, fmt) if x is not None else "-"

        mult = " ".join(f"{m:.3f}" for m in r.multipliers[:2]) if r.multipliers else "-"
        print(
            f"{r.hip_stiffness:6.3f} {f(r.natural_frequency, '6.3f'):>6} {f(r.rest_angle, '+8.4f')} {mult:>15} "
            f"{f(r.swing_speed, '+7.3f')} {f(r.effective_speed, '+9.3f')} {f(r.inverse_gsn_mm, '7.3f')} "
            f"{f(r.prescribed_inverse_gsn_mm, '10.3f')}" + (f"   ({r.reason[:60]})" if r.reason else "")
        )
    if path:
        print(f"figure: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
