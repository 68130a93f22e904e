"""Passive swing-leg retraction against the prescribed trajectory, at the same effective speed.

    python -m linsys.passive_retraction [--stiffness=0.05:0.5:0.05] [--steps 300] [--roughness-mm 0.5]
                                        [--seed 0] [--out figures/] [--json]

For each hip-spring stiffness of the simple walker with a freely swinging, sprung
swing leg (:mod:`symbolic.spring_swing_walker`, the same nominal gait at every
stiffness) this gives its Floquet multipliers and 1/GSN, the swing leg's own
normalized speed at the nominal heel strike, and the effective retraction speed
measured as Fig. 6 measures it on Meta: the slope of the interleg angle at heel
strike against the step time over ``steps`` steps on a seeded rough floor,
normalized by eq. (1).  Beside it: the prescribed-trajectory walker at that
effective speed (its 1/GSN), and a figure of both against the prescribed sweep.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from symbolic.fixed_point import FixedPointNotFound, fixed_point
from symbolic.floor import floor_heights, floor_normals
from symbolic.simple_walker import SimpleWalker
from symbolic.spring_swing_walker import NoSpringDesign, SpringSwingParameters, SpringSwingWalker
from symbolic.swing_leg import fitted_retraction_speed

from .gait_sensitivity import UnstableGait, inverse_gsn_mm
from .step_to_step import step_to_step_system


@dataclass(frozen=True)
class PassiveRetraction:
    """One stiffness: the spring walker's gait and the prescribed walker at its effective speed.

    ``reason`` says why a row has no gait (no rest angle lands at T*, or the gait is
    unstable, then ``multipliers`` still holds its multipliers)."""

    hip_stiffness: float
    natural_frequency: float          #: sqrt(1 + kappa) [rad per sqrt(l/g)]
    rest_angle: float | None          #: [rad]
    multipliers: tuple                #: moduli
    inverse_gsn_mm: float | None
    swing_speed: float | None         #: the swing leg's own normalized speed at heel strike, eq. (1)
    effective_speed: float | None     #: Fig. 6's fit over rough-floor steps
    prescribed_inverse_gsn_mm: float | None    #: the prescribed trajectory at the effective speed
    steps_walked: int = 0
    reason: str | None = None


def _prescribed(speed: float) -> float | None:
    try:
        w = SimpleWalker(retraction_speed=speed)
        return inverse_gsn_mm(step_to_step_system(w, fixed_point(w)))
    except (UnstableGait, FixedPointNotFound):
        return None


def analyse_stiffness(stiffness: float, steps: int = 300, roughness_mm: float = 0.5, seed: int = 0,
                      leg_length: float = 1.0) -> PassiveRetraction:
    """Design, analyse and walk the spring walker of one stiffness (see the module docstring)."""
    frequency = math.sqrt(1.0 + stiffness)
    try:
        walker = SpringSwingWalker(SpringSwingParameters(hip_stiffness=stiffness, leg_length=leg_length))
        gait = fixed_point(walker)
    except (NoSpringDesign, FixedPointNotFound) as exc:
        return PassiveRetraction(stiffness, frequency, None, (), None, None, None, None, reason=str(exc))
    system = step_to_step_system(walker, gait)
    moduli = tuple(float(m) for m in sorted(np.abs(np.linalg.eigvals(system.A)), reverse=True))
    swing = walker.swing_retraction_speed
    try:
        inverse = inverse_gsn_mm(system)
    except UnstableGait as exc:
        return PassiveRetraction(stiffness, frequency, walker.rest_angle, moduli, None, swing, None, None,
                                 reason=str(exc))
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
    nominal = walker.nominal
    effective = fitted_retraction_speed(times, angles, nominal.step_time, nominal.interleg_angle)[0] \
        if len(times) >= 3 else None
    return PassiveRetraction(stiffness, frequency, walker.rest_angle, moduli, inverse, swing, effective,
                             _prescribed(effective) if effective is not None else None, len(times),
                             None if len(times) == steps else f"fell after {len(times)} steps")


def figure(rows, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    speeds = np.linspace(-0.84, 0.12, 25)
    prescribed = [_prescribed(float(s)) for s in speeds]
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    ax.plot(speeds, [np.nan if p is None else p for p in prescribed], "k-", label="prescribed trajectory (sweep)")
    ok = [r for r in rows if r.inverse_gsn_mm is not None and r.effective_speed is not None]
    ax.plot([r.effective_speed for r in ok], [r.inverse_gsn_mm for r in ok], "o", color="tab:red",
            label="hip spring (Fig. 6 effective speed)")
    for r in ok:
        ax.annotate(f"κ={r.hip_stiffness:g}", (r.effective_speed, r.inverse_gsn_mm), fontsize=7,
                    textcoords="offset points", xytext=(4, 4))
    ax.set_xlabel("effective normalized retraction speed [-]")
    ax.set_ylabel("1/GSN [mm] (l = 1 m)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "passive_retraction.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _grid(text: str) -> np.ndarray:
    parts = text.split(":")
    try:
        if len(parts) == 3:
            a, b, c = map(float, parts)
            if not c > 0 or b < a:
                raise ValueError
            return np.round(np.arange(a, b + 0.5 * c, c), 10)
        return np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"stiffnesses must be START:STOP:STEP (STEP > 0, STOP >= START) or a "
                                         f"comma list of numbers, got {text!r}") from None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m linsys.passive_retraction", description=__doc__.split("\n\n")[0])
    parser.add_argument("--stiffness", type=_grid, default=_grid("0.05:0.5:0.05"),
                        help="hip stiffnesses kappa = k/(m g l): START:STOP:STEP or a comma list (0.05:0.5:0.05)")
    parser.add_argument("--steps", type=int, default=300, help="rough-floor steps for the Fig. 6 fit (300)")
    parser.add_argument("--roughness-mm", type=float, default=0.5, help="2 sigma of the floor differences [mm] (0.5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the floor (0)")
    parser.add_argument("--out", type=Path, default=Path("figures"), help="folder for the figure (figures/)")
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = parser.parse_args(argv)
    if args.steps < 3 or not args.roughness_mm > 0:
        parser.error(f"--steps must be at least 3 and --roughness-mm positive, got {args.steps} and "
                     f"{args.roughness_mm}")
    rows = [analyse_stiffness(float(k), args.steps, args.roughness_mm, args.seed) for k in args.stiffness]
    path = None if args.no_figures else figure(rows, args.out)
    if args.json:
        json.dump({"rows": [r.__dict__ for r in rows], "figure": str(path) if path else None}, sys.stdout, indent=2)
        print()
        return 0
    print(f"{'kappa':>6} {'omega':>6} {'rest':>8} {'|multipliers|':>15} {'swing':>7} {'effective':>9} "
          f"{'1/GSN':>7} {'prescribed':>10}")
    for r in rows:
        def f(x, fmt):
            return format(x, fmt) if x is not None else "-"
        mult = " ".join(f"{m:.3f}" for m in r.multipliers[:2]) if r.multipliers else "-"
        print(f"{r.hip_stiffness:6.3f} {r.natural_frequency:6.3f} {f(r.rest_angle, '+8.4f')} {mult:>15} "
              f"{f(r.swing_speed, '+7.3f')} {f(r.effective_speed, '+9.3f')} {f(r.inverse_gsn_mm, '7.3f')} "
              f"{f(r.prescribed_inverse_gsn_mm, '10.3f')}" + (f"   ({r.reason[:60]})" if r.reason else ""))
    if path:
        print(f"figure: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
