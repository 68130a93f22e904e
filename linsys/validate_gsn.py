"""Validation of the paper's GSN and the calibrated norm against the actual rejection.

    python -m linsys.validate_gsn [--model simple|realistic] [--designs SPEED:GAIN,...] [--json]
                                  [--trials 100] [--seed 5] [--workers N | --scheduler ADDRESS]
                                  [--criterion NAME] [--passage NAME] [--out DIR] [--figure PNG]
    python -m linsys.validate_gsn --search N [--json]     (the Monte Carlo search of the design space)

For every design (normalized retraction speed, push-off gain) of the simple walker, or of
the realistic walker (``--model realistic``: by default the retraction speeds of Fig. 19
right with the constant push-off): its fixed point, the paper's 1/GSN, the calibrated prediction 1000/Gamma
(:mod:`linsys.calibrated_gsn`, thresholds calibrated on that design) and the actual
rejection on random floors (:func:`linsys.rejection.actual_rejection`: 80 steps, the
bootstrap confidence interval), both under the project's reading of the paper's 97.5 %
(``--criterion``, per-step by default) and the norm's reading of a fall (``--passage``).
Prints the table, the R^2 of each norm against the actual
rejection and their prediction/actual ratios, and draws predicted against actual for both.
Unstable designs are reported and left out.  Work runs on the Dask execution layer
(:mod:`linsys.execution`); with ``--out`` every finished design is kept and a rerun reuses it.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from .calibrated_gsn import DEFAULT_PASSAGE, add_passage_option
from .rejection import DEFAULT_CRITERION

#: the validation set: retraction speeds times push-off gains, all stable within the optimizer's
#: margin (every multiplier inside 0.95), reaching into the high-gain region where 1/GSN stops
#: predicting (the issue's 0.05:2.8, |multiplier| 0.977, is shown apart: docs/calibrated_gsn.md)
DEFAULT_DESIGNS = (
    (-0.6, -0.5),
    (-0.6, 0.0),
    (-0.6, 0.2),
    (-0.5, -0.5),
    (-0.5, 0.25),
    (-0.4, -0.25),
    (-0.4, 0.25),
    (-0.4, 0.5),
    (-0.35, 0.0),
    (-0.3, 0.5),
    (-0.3, 0.75),
    (-0.2, -0.5),
    (-0.2, 0.0),
    (-0.2, 0.5),
    (-0.2, 1.0),
    (-0.1, 0.0),
    (-0.1, 0.75),
    (-0.1, 1.25),
    (-0.1, 1.5),
    (0.0, 0.0),
    (0.0, 1.0),
    (0.0, 1.5),
    (0.0, 2.0),
    (0.0, 2.25),
    (0.05, 0.0),
    (0.05, 1.5),
    (0.05, 2.0),
    (0.05, 2.37),
    (0.05, 2.6),
    (0.1, 1.0),
    (0.1, 2.0),
    (0.1, 2.3),
    (0.1, 2.6),
    (0.1, 3.0),
    (0.2, 2.0),
    (0.2, 2.6),
)
#: the realistic walker's validation set: the retraction speeds of Fig. 19 (right), the paper's
#: constant push-off
REALISTIC_DESIGNS = tuple((s, 0.0) for s in (-1.2, -1.05, -0.9, -0.75, -0.6, -0.45, -0.3, -0.15, 0.0, 0.15, 0.3))
#: random-floor trials per design, per model (as :mod:`linsys.rejection`)
DEFAULT_TRIALS = {"simple": 100, "realistic": 50}
#: the design space of the search and the optimizer
SPACE = {"retraction_speed": (-0.8, 0.3), "push_off_gain": (-1.0, 3.0)}


def parse_designs(text: str) -> tuple:
    """``"-0.35:0,0.05:2.37"`` -> ((-0.35, 0.0), (0.05, 2.37))."""
    out = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        speed, sep, gain = item.partition(":")
        try:
            pair = (float(speed), float(gain))
        except ValueError:
            raise argparse.ArgumentTypeError(f"design {item!r}: give SPEED:GAIN, two numbers") from None
        if not sep or not all(map(math.isfinite, pair)):
            raise argparse.ArgumentTypeError(f"design {item!r}: give SPEED:GAIN, two finite numbers")
        out.append(pair)
    if not out:
        raise argparse.ArgumentTypeError(f"no design in {text!r}")
    return tuple(out)


def _rejection(walker, start, arguments, guess_mm):
    """:func:`linsys.rejection.actual_rejection` under the task's criterion."""
    from .rejection import actual_rejection, estimator_options

    return actual_rejection(
        walker, start, criterion=arguments.get("criterion", DEFAULT_CRITERION), **estimator_options(arguments, guess_mm)
    )


def actual_task(arguments: dict) -> dict:
    """One design's fixed point, 1/GSN and actual rejection (JSON-ready); the prediction does not
    enter, so the calibrated modes can change without walking the floors again.

    ``arguments``: ``model`` (:data:`~linsys.calibrated_gsn.DESIGN_MODELS`, default simple),
    ``retraction_speed``, ``push_off_gain``, ``parameters`` (other walker fields), ``steps``,
    ``trials``, ``seed``, ``tolerance_mm``, ``bootstrap`` and optionally ``criterion``.  The
    rejection search starts from 1/GSN clipped to 1 to 15 mm.
    """
    from symbolic.fixed_point import FixedPointNotFound, fixed_point

    from .calibrated_gsn import design_walker
    from .gait_sensitivity import UnstableGait, inverse_gsn_mm
    from .step_to_step import step_to_step_system

    speed, gain = arguments["retraction_speed"], arguments["push_off_gain"]
    row = {
        "retraction_speed": speed,
        "push_off_gain": gain,
        "stable": False,
        "inverse_gsn_mm": None,
        "actual_rejection_mm": None,
        "ci_mm": None,
    }
    walker = design_walker(speed, gain, arguments.get("parameters"), arguments.get("model", "simple"))
    try:
        fp = fixed_point(walker)
        inverse = inverse_gsn_mm(step_to_step_system(walker, fp))
    except (FixedPointNotFound, UnstableGait) as exc:
        row["failure"] = getattr(exc, "reason", str(exc))
        return row
    est = _rejection(walker, fp.state, arguments, min(max(inverse, 1.0), 15.0))
    row.update(
        stable=True,
        radius=float(np.max(np.abs(np.linalg.eigvals(fp.jacobian)))),
        inverse_gsn_mm=inverse,
        actual_rejection_mm=est.size_mm,
        ci_mm=list(est.ci_mm),
        falls_at_estimate=est.falls_at_estimate,
        sizes_mm=est.sizes_mm.tolist(),
        mean_fraction=est.mean_fraction.tolist(),
    )
    return row


def prediction(
    speed: float,
    gain: float,
    modes,
    steps: int = 80,
    parameters: dict | None = None,
    criterion: str = DEFAULT_CRITERION,
    model: str = "simple",
    passage: str = DEFAULT_PASSAGE,
) -> dict:
    """The calibrated prediction of one design and its calibration (JSON-ready); where the
    linear system predicts no finite rejection (:class:`~linsys.calibrated_gsn.NormUnreachable`)
    ``predicted_mm`` is None and ``unpredicted`` says why."""
    from symbolic.fixed_point import fixed_point

    from .calibrated_gsn import NormUnreachable, calibrate, design_walker, parse_modes, predict

    walker = design_walker(speed, gain, parameters, model)
    fp = fixed_point(walker)
    calibration = calibrate(walker, fp, parse_modes(",".join(modes)))
    try:
        _, norm = predict(walker, fp, calibration=calibration, steps=steps, criterion=criterion, passage=passage)
    except NormUnreachable as exc:
        return {
            "predicted_mm": None,
            "limiting_mode": None,
            "unpredicted": str(exc),
            "shares": None,
            "channel_norms": None,
            "calibration": calibration.as_dict(),
        }
    return {
        "predicted_mm": norm.predicted_mm,
        "limiting_mode": calibration.modes[norm.limiting].name,
        "shares": norm.shares.tolist(),
        "channel_norms": norm.channel_norms.tolist(),
        "calibration": calibration.as_dict(),
    }


def r_squared(x, y) -> float | None:
    """Squared correlation of the linear relation between ``x`` and ``y`` (as Fig. 19's)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 3:
        return None
    r = np.corrcoef(x, y)[0, 1]
    return float(r * r) if math.isfinite(r) else None


def summary(rows) -> dict:
    """R^2 and prediction/actual ratios of both norms over the stable rows."""
    ok = [r for r in rows if r.get("stable") and r.get("actual_rejection_mm") and r.get("predicted_mm") is not None]
    actual = np.array([r["actual_rejection_mm"] for r in ok])
    out = {
        "designs_stable": len(ok),
        "designs_unpredicted": sum(1 for r in rows if r.get("stable") and r.get("predicted_mm") is None),
    }
    for key, column in (("paper", "inverse_gsn_mm"), ("calibrated", "predicted_mm")):
        pred = np.array([r[column] for r in ok])
        ratio = pred / actual if len(ok) else np.array([])
        out[f"r2_{key}"] = r_squared(pred, actual)
        # against the identity line: the fraction of variance the prediction itself explains
        out[f"r2_identity_{key}"] = (
            float(1 - np.sum((actual - pred) ** 2) / np.sum((actual - actual.mean()) ** 2)) if len(ok) >= 3 else None
        )
        out[f"ratio_{key}"] = [float(ratio.min()), float(ratio.max())] if len(ok) else None
    return out


def validate(
    designs=None,
    *,
    model: str = "simple",
    modes=None,
    steps: int = 80,
    trials: int | None = None,
    seed: int = 5,
    tolerance_mm: float = 0.02,
    bootstrap: int = 400,
    criterion: str = DEFAULT_CRITERION,
    parameters: dict | None = None,
    runner=None,
    store=None,
    workers: int | None = None,
    passage: str = DEFAULT_PASSAGE,
) -> dict:
    """Every design's row and the summary, as the command's JSON.

    ``designs`` default: :data:`DEFAULT_DESIGNS` (simple) or :data:`REALISTIC_DESIGNS`;
    ``modes`` (names) default: the model's (:func:`linsys.calibrated_gsn.default_modes`);
    ``trials`` default: :data:`DEFAULT_TRIALS`."""
    from .calibrated_gsn import DESIGN_MODELS, check_passage, model_modes
    from .execution import ResultStore, Runner, task_key

    if model not in DESIGN_MODELS:
        raise ValueError(f"unknown model {model!r}; choose from {', '.join(DESIGN_MODELS)}")
    check_passage(passage)
    if designs is None:
        designs = REALISTIC_DESIGNS if model == "realistic" else DEFAULT_DESIGNS
    if modes is None:
        modes = tuple(m.name for m in model_modes(model))
    if trials is None:
        trials = DEFAULT_TRIALS[model]
    tasks = [
        {
            "model": model,
            "retraction_speed": float(s),
            "push_off_gain": float(g),
            "parameters": parameters or {},
            "steps": steps,
            "trials": trials,
            "seed": seed,
            "tolerance_mm": tolerance_mm,
            "bootstrap": bootstrap,
            "criterion": criterion,
        }
        for s, g in designs
    ]
    if store is not None and not isinstance(store, ResultStore):
        store = ResultStore(store)
    own = runner is None
    runner = runner or Runner(workers=workers)
    try:
        rows = runner.map(
            actual_task,
            tasks,
            store=store,
            keys=[task_key("actual", t) for t in tasks] if store else None,
            label="designs",
        )
    finally:
        if own:
            runner.close()
    stable = [
        r | prediction(r["retraction_speed"], r["push_off_gain"], modes, steps, parameters, criterion, model, passage)
        for r in rows
        if r["stable"]
    ]
    keys = ("retraction_speed", "push_off_gain", "inverse_gsn_mm", "predicted_mm", "actual_rejection_mm", "ci_mm")
    return {
        "model": model,
        "criterion": criterion,
        "passage": passage,
        "modes": list(modes),
        "steps": steps,
        "trials": trials,
        "seed": seed,
        "designs": [
            {k: r[k] for k in keys}
            | {
                "radius": r["radius"],
                "limiting_mode": r["limiting_mode"],
                "falls_at_estimate": r["falls_at_estimate"],
                "shares": r["shares"],
                "thresholds": r["calibration"]["thresholds"],
                "relative_thresholds": r["calibration"]["relative"],
                "critical_floor_steps_m": {k: v["floor_step_m"] for k, v in r["calibration"]["critical"].items()},
            }
            | ({"unpredicted": r["unpredicted"]} if "unpredicted" in r else {})
            for r in stable
        ],
        "unstable": [
            {
                "retraction_speed": r["retraction_speed"],
                "push_off_gain": r["push_off_gain"],
                "failure": r.get("failure"),
            }
            for r in rows
            if not r["stable"]
        ],
        **summary(stable),
    }


#: mode sets the validation compares (``--compare-modes``): the paper's indicator made
#: two-sided, the issue's first guess (step time forward, margin backward, the push-off's bound)
#: and the default
MODE_SETS = {
    "default": ("forward", "backward"),
    "surplus_and_long_step": ("forward", "backward_step_time"),
    "surplus_and_margin_floor_step": ("forward", "backward_margin_floor_step"),
    "step_time_both_sides": ("forward_step_time", "backward_step_time"),
    "step_time_and_margin": ("forward_step_time", "backward"),
    "step_time_margin_push_off": ("forward_step_time", "backward", "push_off_bound"),
}


def compare_modes(result: dict, mode_sets=None, parameters: dict | None = None) -> dict:
    """R^2 and ratio range of the prediction of each mode set against the actual rejections of
    ``result`` (the calibration is cheap: only the predictions are recomputed)."""
    from symbolic.fixed_point import fixed_point

    from .calibrated_gsn import design_walker, parse_modes, predict

    actual = np.array([r["actual_rejection_mm"] for r in result["designs"]])
    walkers = []
    for r in result["designs"]:
        w = design_walker(r["retraction_speed"], r["push_off_gain"], parameters)
        walkers.append((w, fixed_point(w)))
    out = {}
    for label, names in (mode_sets or MODE_SETS).items():
        modes = parse_modes(",".join(names))
        pred = np.array(
            [
                predict(w, fp, modes, steps=result["steps"], criterion=result["criterion"], passage=result["passage"])[
                    1
                ].predicted_mm
                for w, fp in walkers
            ]
        )
        ratio = pred / actual
        out[label] = {
            "modes": list(names),
            "r2": r_squared(pred, actual),
            "ratio": [float(ratio.min()), float(ratio.max())],
            "predicted_mm": pred.tolist(),
        }
    return out


def search_designs(count: int, seed: int = 17, margin: float = 0.05) -> list:
    """``count`` designs drawn uniformly from :data:`SPACE` among those whose multipliers lie
    inside ``1 - margin`` (the optimizer's constraint): the Monte Carlo search's candidates."""
    from .optimize import DesignProblem

    problem = DesignProblem(None, tuple(SPACE))
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        x = np.array([rng.uniform(*SPACE[n]) for n in SPACE])
        if problem.evaluate(x).radius < 1 - margin:
            out.append(tuple(float(round(a, 4)) for a in x))
    return out


def figure(result: dict, path: Path) -> Path:
    """Predicted against actual rejection for both norms, with the actual's confidence intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots import save_figure

    rows = result["designs"]
    actual = np.array([r["actual_rejection_mm"] for r in rows])
    ci = np.array([r["ci_mm"] for r in rows]).T
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 4.2), sharey=False)
    for ax, key, label, r2 in (
        (axes[0], "inverse_gsn_mm", "paper: 1/GSN", result["r2_paper"]),
        (axes[1], "predicted_mm", "calibrated: 1000/Gamma", result["r2_calibrated"]),
    ):
        pred = np.array([r[key] for r in rows])
        gains = np.array([r["push_off_gain"] for r in rows])
        ax.errorbar(pred, actual, yerr=[actual - ci[0], ci[1] - actual], fmt="none", ecolor="0.6", lw=0.8)
        sc = ax.scatter(pred, actual, c=gains, cmap="viridis", s=22, zorder=3)
        top = max(pred.max(), actual.max()) * 1.05
        ax.plot([0, top], [0, top], "k--", lw=0.8, label="prediction = actual")
        ax.fill_between([0, top], [0, 0.7 * top], [0, 1.4 * top], color="0.9", zorder=0, label="ratio 0.7 to 1.4")
        ax.set_xlim(0, top)
        ax.set_ylim(0, max(actual.max(), ci[1].max()) * 1.1)
        ax.set_xlabel(f"{label} [mm]")
        ax.set_ylabel("actual rejection (2 sigma) [mm]")
        ax.set_title(f"{label}: R$^2$ = {r2:.3f}" if r2 is not None else label, fontsize=10)
        ax.legend(fontsize=7, loc="upper left")
    fig.colorbar(sc, ax=axes[1], label="push-off gain")
    return save_figure(fig, path, dpi=130)


def design_plane(points: int = 21, margin: float = 0.05, modes=("forward", "backward")) -> dict:
    """1/GSN and the calibrated prediction (each design calibrated) over :data:`SPACE`, on a
    ``points`` x ``points`` grid; None where a multiplier lies outside ``1 - margin``."""
    from .optimize import DesignProblem

    problem = DesignProblem(None, tuple(SPACE))
    speeds = np.linspace(*SPACE["retraction_speed"], points)
    gains = np.linspace(*SPACE["push_off_gain"], points)
    paper = np.full((points, points), np.nan)
    calibrated = np.full((points, points), np.nan)
    for i, g in enumerate(gains):
        for j, v in enumerate(speeds):
            e = problem.evaluate([v, g])
            if e.radius < 1 - margin:
                paper[i, j] = e.inverse_gsn_mm
                calibrated[i, j] = prediction(float(v), float(g), modes)["predicted_mm"]
    return {
        "speeds": speeds.tolist(),
        "gains": gains.tolist(),
        "inverse_gsn_mm": paper.tolist(),
        "predicted_mm": calibrated.tolist(),
        "margin": margin,
    }


def plane_figure(plane: dict, path: Path, marks: dict | None = None) -> Path:
    """Both norms over the design plane side by side; ``marks``: {label: (speed, gain)}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots import save_figure

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, key, label in (
        (axes[0], "inverse_gsn_mm", "paper: 1/GSN [mm]"),
        (axes[1], "predicted_mm", "calibrated: 1000/Gamma [mm]"),
    ):
        Z = np.array(plane[key], dtype=float)
        mesh = ax.contourf(plane["speeds"], plane["gains"], np.minimum(Z, 40), levels=24, cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=label + " (clipped at 40)")
        for name, (v, g) in (marks or {}).items():
            ax.plot([v], [g], "*" if "optimum" in name else "o", ms=9, mec="w", label=name)
        ax.set_xlabel("normalized retraction speed")
        ax.set_ylabel("push-off gain")
        ax.set_title(label.split(":")[0] + f" (multipliers inside {1 - plane['margin']:g})", fontsize=9)
        if marks:
            ax.legend(fontsize=7, loc="lower right")
    return save_figure(fig, path, dpi=130)


def print_table(result: dict) -> None:
    print(
        f"{result['model']} walker, {result['trials']} trials of {result['steps']} steps, seed {result['seed']}, "
        f"criterion {result['criterion']}, modes {', '.join(result['modes'])}"
    )
    print(
        f"{'speed':>7} {'gain':>6} {'1/GSN':>8} {'pred.':>8} {'actual':>8} {'95% CI':>17} {'paper/act':>9} "
        f"{'cal/act':>8}  limiting  falls b/f"
    )
    for r in result["designs"]:
        a = r["actual_rejection_mm"]
        falls = r["falls_at_estimate"]
        if r["predicted_mm"] is None:
            print(
                f"{r['retraction_speed']:+7.3f} {r['push_off_gain']:6.3f} {r['inverse_gsn_mm']:8.2f}  "
                f"actual {a:.2f} mm, no calibrated prediction: {r['unpredicted']}"
            )
            continue
        print(
            f"{r['retraction_speed']:+7.3f} {r['push_off_gain']:6.3f} {r['inverse_gsn_mm']:8.2f} "
            f"{r['predicted_mm']:8.2f} {a:8.2f} {r['ci_mm'][0]:8.2f}-{r['ci_mm'][1]:<8.2f} "
            f"{r['inverse_gsn_mm'] / a:9.2f} {r['predicted_mm'] / a:8.2f}  {r['limiting_mode']:<9} "
            f"{falls.get('backward', 0)}/{falls.get('forward', 0)}"
        )
    for u in result["unstable"]:
        print(f"{u['retraction_speed']:+7.3f} {u['push_off_gain']:6.3f}  unstable: {u['failure']}")

    def number(x):
        return "n/a" if x is None else f"{x:.3f}"

    for key, name in (("paper", "paper's 1/GSN"), ("calibrated", "calibrated")):
        ratio = result[f"ratio_{key}"]
        span = f"{ratio[0]:.2f} to {ratio[1]:.2f}" if ratio else "n/a"
        print(
            f"{name:>14}: R^2 {number(result[f'r2_{key}'])} (about the identity line "
            f"{number(result[f'r2_identity_{key}'])}), prediction/actual {span}"
        )


def main(argv=None) -> int:
    from .cli import run

    return run("python -m linsys.validate_gsn", _main, argv)


def _main(argv=None) -> int:
    from .calibrated_gsn import MODES_BY_NAME, parse_modes
    from .cli import (
        BadInput,
        Parser,
        add_control_option,
        add_count_option,
        add_execution_options,
        check_out_file,
        check_out_folder,
        check_realistic_options,
        dump_json,
        join_negative_values,
        make_runner,
        positive,
        realistic_control,
        whole,
    )
    from .rejection import add_criterion_option

    parser = Parser(prog="python -m linsys.validate_gsn", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--model",
        choices=("simple", "realistic"),
        default="simple",
        help="simple (default) or realistic (its designs are retraction speeds with the constant "
        "push-off, its modes the two forward falls)",
    )
    parser.add_argument(
        "--designs",
        type=parse_designs,
        default=None,
        metavar="SPEED:GAIN,...",
        help=f"designs to validate (default: the {len(DEFAULT_DESIGNS)}-design validation set of the simple "
        f"walker, the realistic walker's {len(REALISTIC_DESIGNS)} speeds); write "
        "--designs=-0.35:0,... when the first speed is negative",
    )
    parser.add_argument(
        "--search",
        type=whole("search", 0, 100_000),
        default=0,
        metavar="N",
        help="instead: N random stable designs of the design space (the Monte Carlo search)",
    )
    parser.add_argument(
        "--modes",
        default=None,
        help=f"failure modes, comma-separated, from {', '.join(MODES_BY_NAME)} (the model's: simple "
        "forward,backward; realistic short_step_after_step_down,long_step_after_step_up)",
    )
    add_control_option(parser)
    add_count_option(parser, "trials", None, "random-floor trials per design (simple 100, realistic 50)", 1, 100_000)
    add_count_option(parser, "steps", 80, "steps per trial (80)", 1, 100_000)
    parser.add_argument("--seed", type=whole("seed", 0), default=5, help="seed of the floors (5)")
    parser.add_argument(
        "--bootstrap", type=whole("bootstrap", 1, 100_000), default=400, help="bootstrap resamples of the CI (400)"
    )
    parser.add_argument(
        "--tolerance", type=positive("tolerance"), default=0.02, help="rejection search tolerance [mm] (0.02)"
    )
    add_criterion_option(
        parser, "the reading of the paper's 97.5 %% the actual rejection is measured under and the prediction is for"
    )
    add_passage_option(parser)
    add_execution_options(parser, "default: in this process")
    parser.add_argument("--out", type=Path, default=None, help="result store folder (finished designs are kept)")
    parser.add_argument("--figure", type=Path, default=None, help="figure of predicted against actual (PNG)")
    parser.add_argument(
        "--plane",
        type=Path,
        default=None,
        metavar="PNG",
        help="instead: draw both norms over the design plane (each design calibrated)",
    )
    parser.add_argument(
        "--compare-modes",
        action="store_true",
        help="also compare the prediction of other failure-mode sets on the same actual rejections",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    check_realistic_options(args)
    parameters = {"control": realistic_control(args)} if args.control else None
    if args.model == "realistic":
        for given, option in (
            (args.search, "--search"),
            (args.plane, "--plane"),
            (args.compare_modes, "--compare-modes"),
        ):
            if given:
                raise BadInput(
                    f"{option} explores the simple walker's design plane; leave it out with --model realistic"
                )
    # every place a result goes is checked before the work
    for path, what in ((args.figure, "--figure"), (args.plane, "--plane")):
        if path is not None:
            check_out_file(path, what)
    if args.out is not None:
        check_out_folder(args.out)
    if args.plane is not None:
        from .optimize import optimize_calibrated, optimize_design

        plane = design_plane(modes=tuple(m.name for m in parse_modes(args.modes or "forward,backward")))
        gsn = optimize_design(None, tuple(SPACE), start={"retraction_speed": 0.0, "push_off_gain": 1.5}, bounds=SPACE)
        cal = optimize_calibrated(bounds=SPACE, modes=parse_modes(args.modes or "forward,backward"))
        plane["optima"] = {
            "1/GSN optimum": [gsn.parameters[n] for n in SPACE],
            "calibrated optimum": [cal.parameters[n] for n in SPACE],
        }
        plane["figure"] = str(plane_figure(plane, args.plane, plane["optima"]))
        if args.json:
            dump_json(plane)
        else:
            print(f"figure: {plane['figure']}")
        return 0
    try:
        modes = None if args.modes is None else tuple(m.name for m in parse_modes(args.modes))
        designs = args.designs or (search_designs(args.search) if args.search else None)
        with make_runner(args, progress=False) as runner:
            result = validate(
                designs,
                model=args.model,
                modes=modes,
                steps=args.steps,
                trials=args.trials,
                seed=args.seed,
                tolerance_mm=args.tolerance,
                bootstrap=args.bootstrap,
                criterion=args.criterion,
                passage=args.passage,
                parameters=parameters,
                store=args.out,
                runner=runner,
            )
    except ValueError as exc:
        parser.error(str(exc))
    if args.figure is not None and len(result["designs"]) >= 1:
        result["figure"] = str(figure(result, args.figure))
    if args.compare_modes and result["designs"]:
        result["mode_sets"] = compare_modes(result)
    if args.search and result["designs"]:
        best = max(result["designs"], key=lambda r: r["actual_rejection_mm"])
        result["search_best"] = best
    if args.json:
        dump_json(result, indent=2)
        return 0
    print_table(result)
    if args.search and result["designs"]:
        b = result["search_best"]
        print(
            f"Monte Carlo best of {len(result['designs'])}: speed {b['retraction_speed']:+.4f}, gain "
            f"{b['push_off_gain']:.4f}: actual {b['actual_rejection_mm']:.2f} mm "
            f"(95 % CI {b['ci_mm'][0]:.2f} to {b['ci_mm'][1]:.2f})"
        )
    for label, c in result.get("mode_sets", {}).items():
        print(
            f"  modes {label:<27} ({', '.join(c['modes'])}): R^2 {c['r2']:.3f}, prediction/actual "
            f"{c['ratio'][0]:.2f} to {c['ratio'][1]:.2f}"
        )
    if "figure" in result:
        print(f"figure: {result['figure']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
