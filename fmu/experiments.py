"""Experiments on the virtual prototype: ``python -m fmu.experiments retraction``.

**Effective retraction speed (Fig. 6, section II-C).** The virtual Meta walks ``steps``
steps (300) with one desired hip trajectory over a floor with small random roughness; the
least-squares line through the interleg angle at heel strike against the step time has a
slope, and eq. (1) normalizes it with the nominal T* and phi*: that is the effective
retraction speed.  The step-to-step spread comes from the roughness, the quantized
sensors, friction and the drives' limits.  One task per desired speed runs on Dask like
every other sweep (:class:`linsys.execution.Runner`); each finished task is kept.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def effective_retraction_task(arguments: dict) -> dict:
    """One desired retraction speed on the virtual prototype, as a JSON-ready dict."""
    from symbolic.fixed_point import fixed_point
    from symbolic.floor import floor_heights, floor_normals
    from symbolic.realistic_walker import RealisticSetup, designed_walker

    from .cosimulation import co_simulate

    speed, steps = float(arguments["retraction_speed"]), int(arguments["steps"])
    walker = designed_walker(RealisticSetup(retraction_speed=speed))
    gait = fixed_point(walker)
    sigma = arguments["roughness_mm"] / 2 / 1000
    heights = next(iter(floor_heights(floor_normals(arguments["seed"], 1, steps), sigma, "differences")))
    result = co_simulate(Path(arguments["fmu"]), walker, gait.state, steps, floor_heights=heights)
    times, angles = result.step_times, result.interleg_angles
    row = {"retraction_speed": speed, "steps_walked": int(len(times)), "fall": result.fall,
           "step_times": times.tolist(), "interleg_angles": angles.tolist(),
           "nominal_step_time": walker.control.step_time, "nominal_interleg_angle": walker.control.interleg_angle}
    # the first steps leave the ideal limit cycle for the prototype's own
    keep = slice(min(5, max(len(times) - 3, 0)), None)
    if len(times[keep]) >= 3:
        slope, offset = np.polyfit(times[keep], angles[keep], 1)
        row.update(fit_slope=float(slope), fit_offset=float(offset),
                   effective_retraction_speed=float(slope * walker.control.step_time / walker.control.interleg_angle))
    else:
        row.update(fit_slope=None, fit_offset=None, effective_retraction_speed=None)
    return row


def effective_retraction(speeds, steps: int = 300, roughness_mm: float = 0.5, seed: int = 0,
                         out: Path = Path("prototype"), runner=None) -> dict:
    """Fig. 6 for each desired retraction speed; the FMU is built once into ``out``."""
    from linsys.execution import ResultStore, Runner, task_key

    from .export import build_fmu

    out = Path(out)
    fmu = build_fmu(out)
    tasks = [{"retraction_speed": float(s), "steps": steps, "roughness_mm": roughness_mm, "seed": seed,
              "fmu": str(fmu.resolve())} for s in speeds]
    keys = [task_key("effective-retraction", {k: v for k, v in t.items() if k != "fmu"}) for t in tasks]
    own = runner is None
    runner = runner or Runner()
    try:
        rows = runner.map(effective_retraction_task, tasks, store=ResultStore(out / "tasks"), keys=keys,
                          label="prototype")
    finally:
        if own:
            runner.close()
    return {"steps": steps, "roughness_mm": roughness_mm, "seed": seed, "sweep": rows}


def retraction_figure(report: dict, path: Path) -> Path:
    """Fig. 6: interleg angle at heel strike against step time, the desired line and the fit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["sweep"]
    fig, axes = plt.subplots(1, len(rows), figsize=(4 * len(rows), 3.6), squeeze=False)
    for ax, row in zip(axes[0], rows):
        T, phi = np.array(row["step_times"]), np.array(row["interleg_angles"])
        ax.plot(T, phi, ".", color="0.4", ms=3, label=f"{len(T)} steps")
        T_star, phi_star = row["nominal_step_time"], row["nominal_interleg_angle"]
        grid = np.linspace(min(T.min(), T_star) - 0.02, max(T.max(), T_star) + 0.02, 10) if len(T) else np.array([])
        rate = row["retraction_speed"] * phi_star / T_star
        ax.plot(grid, phi_star + rate * (grid - T_star), "-", color="tab:green", label="desired trajectory")
        if row["fit_slope"] is not None:
            ax.plot(grid, row["fit_offset"] + row["fit_slope"] * grid, "--", color="tab:red",
                    label=f"fit: effective {row['effective_retraction_speed']:+.2f}")
        fell = f" (fell: {row['fall'][:30]})" if row["fall"] else ""
        ax.set_title(f"desired {row['retraction_speed']:+.2f}{fell}", fontsize=9)
        ax.set_xlabel("step time [s]")
        ax.set_ylabel("interleg angle at heel strike [rad]")
        ax.legend(fontsize=7)
    fig.suptitle("Virtual Meta: effective swing-leg retraction (Fig. 6)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    from linsys.commands import _positive, _whole, add_execution_options, join_negative_values, make_runner, \
        parse_speeds

    p = argparse.ArgumentParser(prog="python -m fmu.experiments",
                                description="Experiments on the virtual prototype (Meta's drives co-simulated with "
                                            "the seven-link mechanics).")
    sub = p.add_subparsers(dest="experiment", required=True)
    r = sub.add_parser("retraction", help="Fig. 6: the effective retraction speed of desired trajectories")
    r.add_argument("--speeds", type=parse_speeds, default=parse_speeds("-0.5"),
                   help="desired normalized retraction speeds (default -0.5)")
    r.add_argument("--steps", type=_whole("steps"), default=300, help="steps per speed (300)")
    r.add_argument("--roughness-mm", type=_positive("roughness"), default=0.5,
                   help="floor roughness 2 sigma [mm] (0.5)")
    r.add_argument("--seed", type=_whole("seed", 0), default=0, help="seed of the floor (0)")
    r.add_argument("--out", type=Path, default=Path("prototype"), help="folder for the FMU, results, figure")
    r.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    add_execution_options(r, "default: in this process")
    args = p.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    with make_runner(args, progress=not args.json) as runner:
        report = effective_retraction(args.speeds, args.steps, args.roughness_mm, args.seed, args.out, runner)
    figure = retraction_figure(report, args.out / "fig06_effective_retraction.png")
    if args.json:
        json.dump(report, sys.stdout)
        print()
    else:
        print(f"{'desired':>8} {'effective':>10} {'steps':>6}  fall")
        for row in report["sweep"]:
            eff = row["effective_retraction_speed"]
            print(f"{row['retraction_speed']:+8.3f} {eff:+10.3f} {row['steps_walked']:6d}  {row['fall'] or ''}"
                  if eff is not None else f"{row['retraction_speed']:+8.3f} {'-':>10} {row['steps_walked']:6d}")
        print(f"figure written to {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
