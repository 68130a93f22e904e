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

import sys
from pathlib import Path

import numpy as np

from linsys.gait_sensitivity import gsn_estimate
from symbolic.swing_leg import fitted_retraction_speed


def cycle_inverse_gsn_mm(cycle, fp) -> float:
    """1/GSN [mm] of a :class:`~fmu.cosimulation.Cycle` at its fixed point ``fp``: a floor step
    before the cycle's first step, every step's time an indicator weighted by 0.2 of its
    nominal (the paper's GSN for a cycle of one step, and for a one-step gait taken k steps at
    a time); NaN where the cycle is unstable."""
    from linsys.gait_sensitivity import UnstableGait, inverse_gsn_mm
    from linsys.step_to_step import Disturbance, Indicator, StepToStepSystem

    step, keep = fp.step, [i for i, n in enumerate(cycle.state_names) if n not in cycle.disturbance_states]
    rows = [step.derivative(f"step_time_{k}") for k in range(1, cycle.steps + 1)]
    nominal = tuple(step.output(f"step_time_{k}") for k in range(1, cycle.steps + 1))
    J = step.derivative("next_state")
    system = StepToStepSystem(
        A=J[np.ix_(keep, keep)],
        B=J[keep, -1:],
        C=np.vstack([r[:, keep] for r in rows]),
        D=np.vstack([r[:, -1:] for r in rows]),
        step_time=float(np.mean(nominal)),
        disturbances=(Disturbance("floor_height"),),
        indicators=(Indicator("step_time", 0.2),) * cycle.steps,
        nominal=nominal,
    )
    try:
        return inverse_gsn_mm(system)
    except UnstableGait:
        return float("nan")


def effective_retraction_task(arguments: dict) -> dict:
    """One desired retraction speed on the virtual prototype, as a JSON-ready dict."""
    from symbolic.fixed_point import fixed_point
    from symbolic.floor import floor_heights, floor_normals
    from symbolic.models import NO_GAIT
    from symbolic.realistic_walker import RealisticSetup, designed_walker

    from .cosimulation import VirtualMeta

    speed, steps = float(arguments["retraction_speed"]), int(arguments["steps"])
    try:
        walker = designed_walker(RealisticSetup(retraction_speed=speed, control=arguments.get("control", ())))
        gait = fixed_point(walker)
    except NO_GAIT as exc:  # no gait at this speed: a row that says why, the others go on
        return {
            "retraction_speed": speed,
            "stable": False,
            "failure": getattr(exc, "reason", None) or str(exc),
            "steps_walked": 0,
            "fall": None,
            "step_times": [],
            "interleg_angles": [],
            "nominal_step_time": None,
            "nominal_interleg_angle": None,
            "fit_slope": None,
            "fit_offset": None,
            "effective_retraction_speed": None,
        }
    sigma = arguments["roughness_mm"] / 2 / 1000
    heights = next(iter(floor_heights(floor_normals(arguments["seed"], 1, steps), sigma, "differences")))
    result = VirtualMeta(Path(arguments["fmu"]), walker).trial(gait.state, heights)
    times, angles = result.step_times, result.interleg_angles
    row = {
        "retraction_speed": speed,
        "stable": True,
        "steps_walked": int(len(times)),
        "fall": result.fall.reason if result.fall else None,
        "fall_kind": result.fall_kind.value if result.fall_kind else None,
        "step_times": times.tolist(),
        "interleg_angles": angles.tolist(),
        "nominal_step_time": walker.control.step_time,
        "nominal_interleg_angle": walker.control.interleg_angle,
    }
    # the first steps leave the ideal limit cycle for the prototype's own
    keep = slice(min(5, max(len(times) - 3, 0)), None)
    if len(times[keep]) >= 3 and np.ptp(times[keep]) > 0:
        effective, slope, offset = fitted_retraction_speed(
            times[keep], angles[keep], walker.control.step_time, walker.control.interleg_angle
        )
        row.update(fit_slope=slope, fit_offset=offset, effective_retraction_speed=effective)
    else:
        row.update(fit_slope=None, fit_offset=None, effective_retraction_speed=None)
    return row


def _run_on_prototype(kind, task, tasks, out, runner, label) -> list:
    """Build the FMU into ``out`` once, then map ``task`` over ``tasks`` on the runner, each
    finished one kept in ``out/tasks`` under a key of its arguments."""
    from linsys.execution import ResultStore, Runner, task_key

    from .writer import build_fmu

    out = Path(out)
    fmu = str(build_fmu(out).resolve())
    keys = [task_key(kind, t) for t in tasks]
    own = runner is None
    runner = runner or Runner()
    try:
        return runner.map(
            task, [{**t, "fmu": fmu} for t in tasks], store=ResultStore(out / "tasks"), keys=keys, label=label
        )
    finally:
        if own:
            runner.close()


def _with_control(tasks, control) -> list:
    """The tasks with the controller's changes (``RealisticSetup.control``), checked; none for the
    default controller, so that its tasks keep their keys."""
    from symbolic.realistic_walker import control_changes

    changes = [[name, value] for name, value in control_changes(control or ())]
    return [{**t, "control": changes} for t in tasks] if changes else tasks


def effective_retraction(
    speeds,
    steps: int = 300,
    roughness_mm: float = 0.5,
    seed: int = 0,
    out: Path = Path("prototype"),
    runner=None,
    control=(),
) -> dict:
    """Fig. 6 for each desired retraction speed; ``control``: changes to the controller (the
    realistic walker's, which the virtual prototype's controller takes its parameters from)."""
    tasks = [{"retraction_speed": float(s), "steps": steps, "roughness_mm": roughness_mm, "seed": seed} for s in speeds]
    tasks = _with_control(tasks, control)
    rows = _run_on_prototype("effective-retraction", effective_retraction_task, tasks, out, runner, "prototype")
    return {"steps": steps, "roughness_mm": roughness_mm, "seed": seed, "control": _control_of(tasks), "sweep": rows}


def _control_of(tasks) -> list:
    return tasks[0].get("control", []) if tasks else []


#: the paper's protocol (section IV-A): a single 4 mm step-down, the next six steps recorded,
#: a trial rejected when the step before the disturbance is more than 5 % off the nominal
#: (the prototype's own: :func:`prototype_step_time`)
STEP_DOWN_MM = 4.0
RECORDED_STEPS = 7
REJECT_FRACTION = 0.05
WARMUP_STEPS = 14


def response_task(arguments: dict) -> dict:
    """One trial: warm-up steps over a rough floor (seeded by the trial), a 4 mm step-down, six
    level steps.  Returns the warm-up (step time, interleg angle) pairs, the step-time
    deviations from the step before the disturbance, and eq. (8)'s GSN estimate [1/m]."""
    from symbolic.fixed_point import fixed_point
    from symbolic.floor import floor_heights, floor_normals
    from symbolic.models import NO_GAIT
    from symbolic.realistic_walker import RealisticSetup, designed_walker

    from .cosimulation import VirtualMeta

    speed, trial = float(arguments["retraction_speed"]), int(arguments["trial"])
    try:
        walker = designed_walker(RealisticSetup(retraction_speed=speed, control=arguments.get("control", ())))
        gait = fixed_point(walker)
    except NO_GAIT as exc:  # no gait at this speed: a trial that says why
        return {
            "retraction_speed": speed,
            "trial": trial,
            "stable": False,
            "failure": getattr(exc, "reason", None) or str(exc),
            "fall": None,
            "warmup_step_times": [],
            "warmup_interleg_angles": [],
            "nominal_step_time": None,
            "nominal_interleg_angle": None,
            "accepted": False,
            "deviations": None,
            "gsn": None,
        }
    warm = int(arguments["warmup"])
    sigma = arguments["roughness_mm"] / 2 / 1000
    rough = next(iter(floor_heights(floor_normals(arguments["seed"] * 100_003 + trial, 1, warm), sigma, "differences")))
    heights = np.concatenate([rough, [STEP_DOWN_MM / 1000], np.zeros(RECORDED_STEPS - 1)])
    result = VirtualMeta(Path(arguments["fmu"]), walker).trial(gait.state, heights)
    times, angles = result.step_times, result.interleg_angles
    row = {
        "retraction_speed": speed,
        "trial": trial,
        "fall": result.fall.reason if result.fall else None,
        "fall_kind": result.fall_kind.value if result.fall_kind else None,
        "warmup_step_times": times[:warm].tolist(),
        "warmup_interleg_angles": angles[:warm].tolist(),
        "nominal_step_time": walker.control.step_time,
        "nominal_interleg_angle": walker.control.interleg_angle,
    }
    if len(times) < warm + RECORDED_STEPS:
        row.update(accepted=False, deviations=None, gsn=None)
        return row
    before = float(times[warm - 1])
    deviations = times[warm : warm + RECORDED_STEPS] - before
    # accepted or not is decided against the prototype's nominal, over all trials of the speed
    row.update(
        step_time_before=before,
        deviations=deviations.tolist(),
        gsn=gsn_estimate(deviations, before, STEP_DOWN_MM / 1000),
    )
    return row


def prototype_step_time(rows) -> float:
    """The virtual prototype's nominal step time at one speed: the median warm-up step of all
    its trials (their first two steps left out, while it settles from the model's gait)."""
    times = np.concatenate([r["warmup_step_times"][2:] for r in rows]) if rows else np.array([])
    if not len(times):
        raise ValueError("no warm-up steps to take the prototype's nominal step time from")
    return float(np.median(times))


def disturbance_response(
    speeds,
    trials: int = 50,
    roughness_mm: float = 0.5,
    seed: int = 0,
    out: Path = Path("prototype"),
    runner=None,
    control=(),
) -> dict:
    """Figs. 15 and 18 on the virtual prototype: ``trials`` trials per desired speed;
    ``control`` as :func:`effective_retraction`'s."""
    tasks = [
        {"retraction_speed": float(s), "trial": k, "warmup": WARMUP_STEPS, "roughness_mm": roughness_mm, "seed": seed}
        for s in speeds
        for k in range(trials)
    ]
    tasks = _with_control(tasks, control)
    rows = _run_on_prototype("response", response_task, tasks, out, runner, "trials")
    summary = []
    for s in speeds:
        mine = [r for r in rows if r["retraction_speed"] == float(s)]
        gaitless = [r for r in mine if r.get("stable") is False]
        if gaitless:
            summary.append(
                {
                    "retraction_speed": float(s),
                    "stable": False,
                    "failure": gaitless[0]["failure"],
                    "trials": len(mine),
                    "accepted": 0,
                    "prototype_step_time": None,
                    "falls": 0,
                    "effective_retraction_speed": None,
                    "median_inverse_gsn_mm": None,
                }
            )
            continue
        nominal = prototype_step_time(mine)
        for r in mine:  # against the prototype's own nominal, as a robot knows only its own
            r["prototype_step_time"] = nominal
            r["accepted"] = bool(
                r.get("step_time_before") and abs(r["step_time_before"] / nominal - 1) <= REJECT_FRACTION
            )
        kept = [r for r in mine if r["accepted"]]
        T = np.concatenate([r["warmup_step_times"][2:] for r in mine]) if mine else np.array([])
        A = np.concatenate([r["warmup_interleg_angles"][2:] for r in mine]) if mine else np.array([])
        effective = None
        if len(T) >= 3 and np.ptp(T) > 0:
            effective = fitted_retraction_speed(T, A, mine[0]["nominal_step_time"], mine[0]["nominal_interleg_angle"])[
                0
            ]
        inverse = [1000.0 / r["gsn"] for r in kept if r["gsn"]]
        summary.append(
            {
                "retraction_speed": float(s),
                "stable": True,
                "trials": len(mine),
                "accepted": len(kept),
                "prototype_step_time": nominal,
                # a run the mechanics could not go on with is not a fall
                "falls": sum(r["fall"] is not None and r.get("fall_kind") != "numerical" for r in mine),
                "numerical_failures": sum(r.get("fall_kind") == "numerical" for r in mine),
                "effective_retraction_speed": effective,
                "median_inverse_gsn_mm": float(np.median(inverse)) if inverse else None,
            }
        )
    return {
        "trials": trials,
        "roughness_mm": roughness_mm,
        "seed": seed,
        "step_down_mm": STEP_DOWN_MM,
        "control": _control_of(tasks),
        "summary": summary,
        "rows": rows,
    }


def response_figures(report: dict, out: Path) -> list:
    """Fig. 15 (step-time deviations after the step-down, boxplots beside the realistic model's
    dots) and Fig. 18 (eq. 8's 1/GSN as boxplots at the effective speeds, beside the model's line)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from linsys.impulse_response import nonlinear_impulse_response
    from linsys.sweep import analyse_gait
    from symbolic.realistic_walker import RealisticSetup, designed_walker

    out = Path(out)
    summary = [row for row in report["summary"] if row.get("stable", True)]
    if not summary:
        return []
    fig, axes = plt.subplots(1, len(summary), figsize=(3.6 * len(summary), 3.4), sharey=True, squeeze=False)
    models = {}
    for ax, row in zip(axes[0], summary):
        s = row["retraction_speed"]
        kept = [r for r in report["rows"] if r["retraction_speed"] == s and r["accepted"]]
        data = np.array([r["deviations"] for r in kept]) if kept else np.zeros((0, RECORDED_STEPS))
        T_star = kept[0]["step_time_before"] if kept else 1.0
        if len(data):
            ax.boxplot(100 * data / T_star, positions=np.arange(RECORDED_STEPS), widths=0.5)
        gait = analyse_gait(designed_walker(RealisticSetup(retraction_speed=s)))
        response = nonlinear_impulse_response(gait.walker, gait.fixed_point, steps=RECORDED_STEPS)
        # the model measured as the prototype is: eq. (8) on its own 4 mm response
        models[s] = (
            gait.inverse_gsn_mm or 0.0,
            1000.0 / gsn_estimate(response.step_time_deviation, gait.fixed_point.step_time, response.floor_step),
        )
        ax.plot(np.arange(len(response.normalized)), 100 * response.normalized, "ko", ms=4, label="realistic model")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(f"desired {s:+.2f} ({row['accepted']}/{row['trials']} trials)", fontsize=9)
        ax.set_xlabel("step after the 4 mm step-down")
    axes[0][0].set_ylabel("$(T_k - T^*)/T^*$ [%]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Virtual Meta against the realistic model (Fig. 15)", fontsize=10)
    from linsys.plots import save_figure

    paths = [save_figure(fig, out / "fig15_prototype_response.png")]

    fig, ax = plt.subplots(figsize=(6, 4))
    positions = []
    for row in summary:
        s = row["retraction_speed"]
        kept = [1000.0 / r["gsn"] for r in report["rows"] if r["retraction_speed"] == s and r["accepted"] and r["gsn"]]
        x = row["effective_retraction_speed"] if row["effective_retraction_speed"] is not None else s
        if kept:
            ax.boxplot([kept], positions=[x], widths=0.08, manage_ticks=False)
            positions.append(x)
    ax.set_xticks(positions, [f"{x:+.2f}" for x in positions])
    speeds = sorted(models)
    ax.plot(speeds, [models[s][0] for s in speeds], "b.-", label="realistic model, 1/GSN")
    ax.plot(speeds, [models[s][1] for s in speeds], "g.--", label="realistic model, eq. (8) on a 4 mm step-down")
    ax.set_xlabel("(effective) normalized retraction speed [-]")
    ax.set_ylabel("1/GSN [mm]")
    ax.set_xlim(min(speeds) - 0.3, max(speeds) + 0.3)
    ax.legend(fontsize=8)
    ax.set_title("Virtual Meta: eq. (8)'s GSN estimate (Fig. 18)", fontsize=10)
    paths.append(save_figure(fig, out / "fig18_prototype_gsn.png"))
    return paths


def retraction_figure(report: dict, path: Path) -> Path:
    """Fig. 6: interleg angle at heel strike against step time, the desired line and the fit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in report["sweep"] if r.get("stable", True)]
    if not rows:
        return None
    fig, axes = plt.subplots(1, len(rows), figsize=(4 * len(rows), 3.6), squeeze=False)
    for ax, row in zip(axes[0], rows):
        T, phi = np.array(row["step_times"]), np.array(row["interleg_angles"])
        ax.plot(T, phi, ".", color="0.4", ms=3, label=f"{len(T)} steps")
        T_star, phi_star = row["nominal_step_time"], row["nominal_interleg_angle"]
        grid = np.linspace(min(T.min(), T_star) - 0.02, max(T.max(), T_star) + 0.02, 10) if len(T) else np.array([])
        rate = row["retraction_speed"] * phi_star / T_star
        ax.plot(grid, phi_star + rate * (grid - T_star), "-", color="tab:green", label="desired trajectory")
        if row["fit_slope"] is not None:
            ax.plot(
                grid,
                row["fit_offset"] + row["fit_slope"] * grid,
                "--",
                color="tab:red",
                label=f"fit: effective {row['effective_retraction_speed']:+.2f}",
            )
        fell = f" (fell: {row['fall'][:30]})" if row["fall"] else ""
        ax.set_title(f"desired {row['retraction_speed']:+.2f}{fell}", fontsize=9)
        ax.set_xlabel("step time [s]")
        ax.set_ylabel("interleg angle at heel strike [rad]")
        ax.legend(fontsize=7)
    fig.suptitle("Virtual Meta: effective swing-leg retraction (Fig. 6)", fontsize=10)
    from linsys.plots import save_figure

    return save_figure(fig, path)


def main(argv=None) -> int:
    from linsys.cli import run

    return run("python -m fmu.experiments", _main, argv)


def build_parser():
    """The command line's parser (no work done)."""
    from linsys.cli import (
        Parser,
        add_control_option,
        add_count_option,
        add_execution_options,
        add_speeds_option,
        positive,
        whole,
    )

    p = Parser(
        prog="python -m fmu.experiments",
        description="Experiments on the virtual prototype (Meta's drives co-simulated with the seven-link mechanics).",
    )
    sub = p.add_subparsers(dest="experiment", required=True)

    def experiment(name, help_text, speeds, count, roughness_help):
        e = sub.add_parser(name, help=help_text)
        add_speeds_option(e, speeds)
        add_count_option(e, count[0], count[1], f"{count[2]} ({count[1]}; at most {count[3]})", 1, count[3])
        e.add_argument(
            "--roughness-mm",
            type=positive("roughness"),
            default=0.5,
            help=f"floor roughness 2 sigma [mm]{roughness_help} (0.5)",
        )
        e.add_argument("--seed", type=whole("seed", 0), default=0, help="seed of the floors (0)")
        e.add_argument("--out", type=Path, default=Path("prototype"), help="folder for the FMU, results, figures")
        e.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
        add_control_option(e)
        add_execution_options(e, "default: in this process")

    experiment(
        "retraction",
        "Fig. 6: the effective retraction speed of desired trajectories",
        "-0.5",
        ("steps", 300, "steps per speed", 100_000),
        "",
    )
    experiment(
        "response",
        "Figs. 15 and 18: trials with a 4 mm step-down and eq. (8)'s GSN estimate",
        "-1.0,-0.5,0",
        ("trials", 50, "trials per speed", 10_000),
        " during the warm-up steps",
    )
    return p


def _main(argv=None) -> int:
    from linsys.cli import check_out_folder, dump_json, join_negative_values, make_runner, realistic_control

    p = build_parser()
    args = p.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    check_out_folder(args.out)
    control = realistic_control(args)
    if args.experiment == "response":
        with make_runner(args, progress=not args.json) as runner:
            report = disturbance_response(
                args.speeds, args.trials, args.roughness_mm, args.seed, args.out, runner, control=control
            )
        figures = response_figures(report, args.out)
        if args.json:
            dump_json({k: v for k, v in report.items() if k != "rows"})
        else:
            print(f"{'desired':>8} {'effective':>10} {'accepted':>9} {'falls':>6} {'1/GSN [mm]':>11}")
            for row in report["summary"]:
                if not row["stable"]:
                    print(f"{row['retraction_speed']:+8.3f} no gait: {row['failure']}")
                    continue
                eff, inv = row["effective_retraction_speed"], row["median_inverse_gsn_mm"]
                print(
                    f"{row['retraction_speed']:+8.3f} {eff if eff is None else f'{eff:+.3f}':>10} "
                    f"{row['accepted']:>4}/{row['trials']:<4} {row['falls']:>6} "
                    f"{inv if inv is None else f'{inv:.3f}':>11}"
                )
            if figures:
                print("figures written to " + ", ".join(str(f) for f in figures))
        return 0
    with make_runner(args, progress=not args.json) as runner:
        report = effective_retraction(
            args.speeds, args.steps, args.roughness_mm, args.seed, args.out, runner, control=control
        )
    figure = retraction_figure(report, args.out / "fig06_effective_retraction.png")
    if args.json:
        dump_json(report)
    else:
        print(f"{'desired':>8} {'effective':>10} {'steps':>6}  fall")
        for row in report["sweep"]:
            if not row.get("stable", True):
                print(f"{row['retraction_speed']:+8.3f} {'-':>10} {0:6d}  no gait: {row['failure']}")
                continue
            eff = row["effective_retraction_speed"]
            print(
                f"{row['retraction_speed']:+8.3f} {eff:+10.3f} {row['steps_walked']:6d}  {row['fall'] or ''}"
                if eff is not None
                else f"{row['retraction_speed']:+8.3f} {'-':>10} {row['steps_walked']:6d}"
            )
        if figure:
            print(f"figure written to {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
