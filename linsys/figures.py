"""Figures of the paper from the analysis results, and ``python -m linsys.figures``.

Every function takes results computed elsewhere and only draws them.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

MODE_STYLE = {"speed": ("tab:blue", "o"), "totter": ("tab:red", "s"), "oscillatory": ("tab:gray", "^")}


def _shade(ax, sweep):
    if sweep.stable_range:
        ax.axvspan(*sweep.stable_range, color="0.92", zorder=0, label="stable")
    ax.set_xlabel("normalized retraction speed $\\bar{\\dot\\phi}^-$ [-]")


def save_figure(fig, path, dpi: int = 120) -> Path:
    """Lay out, write (making the folder) and close a figure; returns its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


TITLES = {"simple": "Simple point-mass walker", "realistic": "Realistic seven-link walker"}


def floquet_figure(sweep, path, model: str = "simple"):
    """Figs. 7 and 11: Floquet multipliers (real part) against retraction speed, by mode."""
    fig, ax = plt.subplots(figsize=(6, 4))
    _shade(ax, sweep)
    for name, (color, marker) in MODE_STYLE.items():
        pts = [
            (s, m.multiplier.real)
            for s, g in zip(sweep.speeds, sweep.gaits)
            if g.floquet
            for m in g.floquet.modes
            if m.name == name
        ]
        if pts:
            x, y = zip(*pts)
            ax.plot(x, y, marker, color=color, ms=3, label=f"'{name}' mode")
    ax.axhline(1, color="k", lw=0.6)
    ax.axhline(-1, color="k", lw=0.6)
    ax.set_ylim(-1.5, 1.5)
    ax.set_ylabel("Floquet multiplier $\\lambda$ [-]")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"{TITLES[model]}: Floquet multipliers")
    return save_figure(fig, path)


def eigenvector_figure(sweep, path, every: int = 5):
    """Fig. 8: eigenvectors (dtheta, dthetadot) of both modes; dotted outside the stable range."""
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.6), sharey=True)
    for ax, name in zip(axes, ("speed", "totter")):
        for k, (s, g) in enumerate(zip(sweep.speeds, sweep.gaits)):
            if k % every or not g.floquet or not g.floquet.mode(name):
                continue
            w = g.floquet.mode(name).eigenvector
            style = "-" if g.stable else ":"
            ax.annotate(
                "",
                xy=(s + 0.08 * w[0], 0.08 * w[1]),
                xytext=(s, 0),
                arrowprops=dict(arrowstyle="->", linestyle=style, color=MODE_STYLE[name][0]),
            )
        ax.set_xlim(sweep.speeds[0] - 0.1, sweep.speeds[-1] + 0.1)
        ax.set_ylim(-0.1, 0.1)
        ax.set_title(f"'{name}' mode: arrow = ($\\Delta\\theta^+$, $\\Delta\\dot\\theta^+$)")
        _shade(ax, sweep)
    axes[0].set_ylabel("$\\Delta\\dot\\theta^+$ component")
    return save_figure(fig, path)


def _sensitivity_figure(sweep, path, attribute, ylabel, title):
    fig, ax = plt.subplots(figsize=(6, 4))
    _shade(ax, sweep)
    for name in ("speed", "totter"):
        pts = [
            (s, getattr(g.floquet.mode(name), attribute))
            for s, g in zip(sweep.speeds, sweep.gaits)
            if g.floquet and g.floquet.mode(name) and getattr(g.floquet.mode(name), attribute) is not None
        ]
        if pts:
            x, y = zip(*pts)
            color, marker = MODE_STYLE[name]
            ax.plot(x, y, marker + "-", color=color, ms=3, lw=0.8, label=f"'{name}' mode")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def step_time_sensitivity_figure(sweep, path):
    """Fig. 9: dT_norm/dE_eig of both modes."""
    ax_range = _sensitivity_figure(
        sweep, path, "step_time_sensitivity", "$dT_{norm}/dE_{eig}$ [1/(Mgl)]", "Step-time sensitivity to mode energy"
    )
    return ax_range


def impact_sensitivity_figure(sweep, path):
    """Fig. 10: dE_impact/dE_eig of both modes."""
    return _sensitivity_figure(
        sweep, path, "impact_sensitivity", "$dE_{impact}/dE_{eig}$ [-]", "Impact energy change per unit mode energy"
    )


def impulse_figure(responses, path, model: str = "simple"):
    """Figs. 14 and 15: step-time response to a 4 mm step-down, linear (bars) and nonlinear (dots).

    ``responses``: ``[(speed, linear ImpulseResponse, nonlinear ImpulseResponse), ...]``.
    """
    fig, axes = plt.subplots(1, len(responses), figsize=(3.2 * len(responses), 3.4), sharey=True)
    for ax, (speed, lin, non) in zip(np.atleast_1d(axes), responses):
        k = np.arange(len(lin.step_time_deviation))
        ax.bar(k, 100 * lin.normalized, color="0.7", label="linear, eq. (6)")
        kn = np.arange(len(non.step_time_deviation))
        ax.plot(kn, 100 * non.normalized, "ko", ms=4, label="nonlinear model")
        if non.fall is not None:
            ax.annotate(
                f"falls ({non.fall.kind.value}) in step {len(kn)}",
                (0.97, 0.04),
                xycoords="axes fraction",
                ha="right",
                fontsize=7,
                color="tab:red",
            )
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(f"$\\bar{{\\dot\\phi}}^-$ = {speed:+.1f}")
        ax.set_xlabel("step after the 4 mm step-down")
    np.atleast_1d(axes)[0].set_ylabel("$(T_k - T^*)/T^*$ [%]")
    np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.suptitle(f"{TITLES[model]}: response to a 4 mm step-down", fontsize=10)
    return save_figure(fig, path)


def gsn_figure(sweep, path, model: str = "simple"):
    """Figs. 16 and 18: 1/GSN [mm] against retraction speed."""
    fig, ax = plt.subplots(figsize=(6, 4))
    _shade(ax, sweep)
    x = [s for s, g in zip(sweep.speeds, sweep.gaits)]
    y = [g.inverse_gsn_mm if g.inverse_gsn_mm is not None else 0.0 for g in sweep.gaits]
    ax.plot(x, y, "k.-", lw=1)
    if sweep.optimal_speed is not None:
        ax.axvline(
            sweep.optimal_speed,
            color="tab:green",
            ls="--",
            label=f"optimum {sweep.optimal_speed:+.3f}: {sweep.max_inverse_gsn_mm:.2f} mm",
        )
        ax.legend(fontsize=8)
    ax.set_ylabel("1/GSN [mm]")
    ax.set_title(f"{TITLES[model]}: Gait Sensitivity Norm")
    return save_figure(fig, path)


def parameter_study_figure(study, path):
    """Fig. 17: 1/GSN against retraction speed for each (step length, step time)."""
    n_l, n_t = len(study.step_lengths), len(study.step_times)
    fig, axes = plt.subplots(n_l, n_t, figsize=(3 * n_t, 2.4 * n_l), sharex=True, sharey=True, squeeze=False)
    for i, L in enumerate(study.step_lengths):
        for j, T in enumerate(study.step_times):
            ax = axes[i, j]
            ax.plot(study.speeds, study.inverse_gsn_mm[i, j], "k-")
            ax.axvline(study.optimal_speed[i, j], color="tab:green", ls="--", lw=0.8)
            ax.set_title(f"step length {L:g}, T* {T:g}", fontsize=8)
            if j == 0:
                ax.set_ylabel("1/GSN [mm]")
            if i == n_l - 1:
                ax.set_xlabel("$\\bar{\\dot\\phi}^-$")
    return save_figure(fig, path)


def rejection_figure(report, path):
    """Fig. 19 (left: simple, right: realistic): actual disturbance rejection (with its CI) and
    1/GSN against retraction speed."""
    rows = [r for r in report["sweep"] if r["stable"]]
    fig, ax = plt.subplots(figsize=(6, 4))
    if rows:
        speeds = np.array([r["retraction_speed"] for r in rows])
        actual = np.array([r["actual_rejection_mm"] for r in rows])
        ci = np.array([r["ci_mm"] for r in rows]).T
        # a percentile interval of few trials need not contain the estimate: clip the bars at it
        yerr = [np.clip(actual - ci[0], 0, None), np.clip(ci[1] - actual, 0, None)]
        criterion = report.get("criterion", "mean-fraction")  # reports made before the criteria had one
        ax.errorbar(
            speeds,
            actual,
            yerr=yerr,
            fmt="ko",
            ms=4,
            capsize=2,
            label=f"actual rejection, {criterion} ({report['trials']} trials x {report['steps']} steps, 95 % CI)",
        )
        # the other readings of the 97.5 %, from the same trials, when the sweep compared them
        others = [name for name in rows[0].get("criteria", {}) if name != criterion]
        for name, marker in zip(others, ("s", "^", "v")):
            ax.plot(
                speeds,
                [r["criteria"][name]["actual_rejection_mm"] for r in rows],
                marker,
                color="0.5",
                ms=3,
                ls=":",
                lw=0.8,
                label=name,
            )
        ax.plot(speeds, [r["inverse_gsn_mm"] for r in rows], "b-", label="1/GSN")
    r2 = report.get("r2")
    ax.set_title(f"{TITLES[report['model']]}: random floors" + (f" ($R^2$ = {r2:.2f})" if r2 else ""), fontsize=10)
    ax.set_xlabel("normalized retraction speed $\\bar{\\dot\\phi}^-$ [-]")
    ax.set_ylabel("disturbance size $2\\sigma$ [mm]")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def walker_of_gait(step_length, step_time, speed):
    """The simple walker with a given nominal step length [l], step time [sqrt(l/g)] and speed."""
    from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters

    return SimpleWalker(
        SimpleWalkerParameters(step_length=step_length, froude=step_length / step_time), retraction_speed=float(speed)
    )


def make_all(
    out: Path,
    quick: bool = False,
    runner=None,
    models=("simple", "realistic"),
    realistic_rejection=False,
    results: dict | None = None,
) -> list:
    """Compute and draw the paper's figures of the simulation models.

    Simple walker: Figs. 7, 8, 9, 10, 14, 16, 17 and 19 (left).  Realistic walker:
    Figs. 11, 15 and 18, and with ``realistic_rejection`` Fig. 19 (right), whose trials
    take about two hours on two cores (True: the command line's defaults; or a dict of
    ``speeds``, ``trials``, ``steps`` and ``compare_criteria``).  The simple walker's
    Fig. 19 also holds the estimate under every criterion of
    :data:`linsys.rejection.CRITERIA`; the realistic walker's only with
    ``compare_criteria`` (each criterion searches its own sizes: several times the
    walking).  Trials are kept in ``out/rejection-tasks`` so that a rerun reuses them.
    ``results``, if given, receives what the figures show (the sweeps, the parameter
    study, the rejection reports), for the reproduction report.
    """
    out.mkdir(parents=True, exist_ok=True)
    written = []
    results = {} if results is None else results
    if "simple" in models:
        written += _simple_figures(out, quick, runner, results)
    if "realistic" in models:
        written += _realistic_figures(out, quick, runner, realistic_rejection, results)
    return written


def _responses(walkers):
    """``(speed, linear, nonlinear)`` impulse responses of each ``(speed, walker)``."""
    from .impulse_response import nonlinear_impulse_response
    from .sweep import analyse_gait

    out = []
    for speed, walker in walkers:
        gait = analyse_gait(walker)
        out.append((speed, gait.impulse_response, nonlinear_impulse_response(gait.walker, gait.fixed_point)))
    return out


def _simple_figures(out, quick, runner, results):
    from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters

    from .commands import WalkerAtSpeed
    from .sweep import parameter_study, retraction_sweep

    mapper = runner.map if runner else map
    step = 0.05 if quick else 0.02
    speeds = np.round(np.arange(-1.0, 0.3 + 1e-9, step), 10)
    sweep = retraction_sweep(WalkerAtSpeed(SimpleWalkerParameters()), speeds, mapper=mapper)
    results["simple_sweep"] = sweep
    written = [
        floquet_figure(sweep, out / "fig07_floquet_multipliers.png"),
        eigenvector_figure(sweep, out / "fig08_eigenvectors.png", every=2 if quick else 5),
        step_time_sensitivity_figure(sweep, out / "fig09_step_time_sensitivity.png"),
        impact_sensitivity_figure(sweep, out / "fig10_impact_sensitivity.png"),
        gsn_figure(sweep, out / "fig16_inverse_gsn.png"),
    ]
    responses = _responses([(s, SimpleWalker(retraction_speed=s)) for s in (-0.6, -0.3, 0.0)])
    written.append(impulse_figure(responses, out / "fig14_impulse_response.png"))
    study_speeds = np.round(np.arange(-1.0, 0.3 + 1e-9, 0.1 if quick else 0.05), 10)
    lengths, times = (0.44, 0.54, 0.64), (3.0, 3.375, 3.75)

    study = parameter_study(walker_of_gait, study_speeds, lengths, times, mapper=mapper)
    results["parameter_study"] = study
    written.append(parameter_study_figure(study, out / "fig17_parameter_study.png"))
    from .execution import ResultStore
    from .rejection import rejection_sweep

    if quick:
        r_speeds, trials = np.round(np.arange(-0.8, 0.12 + 1e-9, 0.115), 10), 50
    else:
        r_speeds, trials = np.round(np.arange(-0.8, 0.12 + 1e-9, 0.04), 10), 200
    # every reading of the paper's 97.5 %, from the same trials: the report compares them
    report = rejection_sweep(
        "simple",
        {},
        r_speeds,
        trials=trials,
        compare_criteria=True,
        runner=runner,
        store=ResultStore(out / "rejection-tasks"),
    )
    results["simple_rejection"] = report
    written.append(rejection_figure(report, out / "fig19_rejection_simple.png"))
    return written


#: Fig. 15's retraction speeds: fast retraction, the GSN optimum's neighbourhood, none
REALISTIC_RESPONSE_SPEEDS = (-1.0, -0.5, 0.0)


def _realistic_figures(out, quick, runner, with_rejection, results):
    from symbolic.realistic_walker import RealisticSetup

    from .commands import DEFAULT_REJECTION_SPEEDS, DEFAULT_STEPS, DEFAULT_TRIALS, RealisticAtSpeed, parse_speeds
    from .sweep import retraction_sweep

    mapper = runner.map if runner else map
    make = RealisticAtSpeed(RealisticSetup())
    speeds = np.round(np.arange(-1.5, 0.6 + 1e-9, 0.15 if quick else 0.07), 10)
    sweep = retraction_sweep(make, speeds, tol=1e-2 if quick else 2e-3, mapper=mapper)
    results["realistic_sweep"] = sweep
    written = [
        floquet_figure(sweep, out / "fig11_floquet_realistic.png", model="realistic"),
        gsn_figure(sweep, out / "fig18_inverse_gsn_realistic.png", model="realistic"),
    ]
    responses = _responses([(s, make(s)) for s in REALISTIC_RESPONSE_SPEEDS])
    written.append(impulse_figure(responses, out / "fig15_impulse_response_realistic.png", model="realistic"))
    if with_rejection:
        from .execution import ResultStore
        from .rejection import rejection_sweep

        parameters = {"step_length": 0.54, "froude": 0.16, "dt": RealisticSetup.dt}  # as the command line's
        plan = with_rejection if isinstance(with_rejection, dict) else {}
        report = rejection_sweep(
            "realistic",
            parameters,
            plan.get("speeds", parse_speeds(DEFAULT_REJECTION_SPEEDS["realistic"])),
            trials=plan.get("trials", DEFAULT_TRIALS["realistic"]),
            steps=plan.get("steps", DEFAULT_STEPS["realistic"]),
            tolerance_mm=0.02,
            compare_criteria=plan.get("compare_criteria", False),
            runner=runner,
            store=ResultStore(out / "rejection-tasks"),
        )
        results["realistic_rejection"] = report
        written.append(rejection_figure(report, out / "fig19_rejection_realistic.png"))
    return written


def main(argv=None) -> int:
    from .cli import run

    return run("python -m linsys.figures", _main, argv)


def build_parser():
    """The command line's parser (no work done)."""
    from .cli import Parser

    p = Parser(
        prog="python -m linsys.figures",
        description="Reproduce the paper's figures of the simulation models: Figs. 7 to 11 and 14 to 19.",
    )
    p.add_argument("--out", type=Path, default=Path("figures"), help="output folder (figures/)")
    p.add_argument("--quick", action="store_true", help="coarser speed grids, 50 trials for Fig. 19 (left)")
    p.add_argument(
        "--model", choices=("simple", "realistic", "all"), default="all", help="which walker's figures (default all)"
    )
    p.add_argument(
        "--realistic-rejection",
        action="store_true",
        help="also Fig. 19 (right): the realistic walker on random floors (about two hours on 2 cores)",
    )
    from .commands import add_execution_options

    add_execution_options(p, "default: a local cluster with one worker per CPU")
    return p


def _main(argv=None) -> int:
    from .cli import check_out_folder
    from .commands import make_runner

    p = build_parser()
    args = p.parse_args(argv)
    check_out_folder(args.out)
    import os

    with make_runner(args, progress=True, auto_workers=os.cpu_count()) as runner:
        models = ("simple", "realistic") if args.model == "all" else (args.model,)
        for path in make_all(args.out, args.quick, runner, models, args.realistic_rejection):
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
