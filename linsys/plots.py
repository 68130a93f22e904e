"""Figures of the paper from the analysis results.

Every function takes results computed elsewhere and only draws them; nothing here
imports an analysis.
"""

from __future__ import annotations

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
    if ax.get_legend_handles_labels()[0]:  # a sweep without one stable speed draws nothing to label
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def controller_map_figure(result, path) -> Path:
    """Each screened controller's calibrated best against its GSN optimum (left), and the
    late step's threshold shrinking with retraction (right), from
    :func:`linsys.controller_study.calibrated_map`."""
    rows = result["rows"]
    moderate, none = result["threshold_speeds"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.2))
    offsets = np.linspace(-0.04, 0.04, 7)
    for within, style in (
        (False, dict(c="0.55", s=14, label="explored")),
        (True, dict(c="tab:red", s=22, label="inside the report's tolerances")),
    ):
        sub = [r for r in rows if r["within_tolerances"] == within]
        if not sub:
            continue
        x = [r["optimum"] for r in sub]
        y = [r["calibrated_best"] + offsets[k % len(offsets)] for k, r in enumerate(sub)]  # spread the grid's ties
        left.scatter(x, y, zorder=3, **style)
        ratios = [(r["optimum"], r["threshold_ratios"]) for r in sub if r["threshold_ratios"]]
        if ratios:
            late = [t["long_step_after_step_up"] for _, t in ratios]  # the mode the panel's label names
            right.scatter([o for o, _ in ratios], late, marker="o", zorder=3, **style)
    lo = min([r["optimum"] for r in rows] + [-0.6]) - 0.05
    left.plot([lo, 0.1], [lo, 0.1], "k--", lw=0.8, label="best at the GSN optimum")
    left.plot([-0.5], [-0.5], marker="*", ms=12, color="k", ls="none", label="the paper's realistic walker")
    left.set_xlabel("GSN optimum [-]")
    left.set_ylabel("calibrated best of the screened speeds [-]")
    left.legend(fontsize=7, loc="upper left")
    right.axhline(1.0, color="k", lw=0.8, ls=":")
    right.set_xlabel("GSN optimum [-]")
    right.set_ylabel(f"long-step threshold at {moderate:+.1f} / at {none:+.1f}")
    fig.suptitle("The calibrated screen across the explored controllers")
    return save_figure(fig, path)
