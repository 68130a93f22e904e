"""One command that reproduces the paper: every figure the project makes, and a report.

    python -m linsys.reproduce [--out reproduction/] [--quick] [--workers N | --scheduler ADDRESS]

It regenerates Figs. 6 to 11 and 14 to 19 into ``--out`` (the simulation models' figures
by :func:`linsys.figures.make_all`, the virtual prototype's by :mod:`fmu.experiments`)
and writes ``report.md`` and ``report.json``: a table of every headline number with
the paper's value, ours, the difference, the tolerance we hold ourselves to, and the
command that gives ours alone.  A number outside its tolerance carries the reason (the
README's account of the difference).  The full run takes about an hour and a half on two
cores (the realistic walker on random floors is most of it) and runs on Dask like every
other sweep; finished tasks are kept under ``--out`` and reused by a rerun.  ``--quick``
(about three minutes) uses coarse grids and few trials: its Monte Carlo numbers are
rough, and the rows it leaves out say so.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .cli import BadInput, strict
from .controller_study import PAPER_TARGETS, PAPER_TOLERANCES

#: why a number differs from the paper's (the README's account, in one sentence each)
EXPLANATIONS = {
    "realistic_stable_low": "The paper gives no controller gains, knot points or push-off details, and the "
    "totter multiplier moves about 0.9 per unit retraction speed, so a small difference "
    "in the controller moves the fast-retraction edge (README, realistic walker). The controller study finds "
    "controllers with the paper's edges and optimum together (T22: -1.097 to +0.347, optimum -0.413), but none of "
    "the 127 it explored has its best rejection at the GSN optimum, the rule for adopting one, so the default is "
    "kept (docs: controller_study.md; figure controller_family_map.png).",
    "realistic_r2": "1/GSN assumes the paper's symmetric failure threshold, 20 % of T*; measured on this walker, "
    "the late step after a step-up fails at 0.33 T* without retraction but 0.22 T* at -0.7 and 0.09 T* at -1.2 "
    "(it lands with the leg already retracted), so 1/GSN credits fast retraction with rejection that step-ups "
    "take away; the same norm with the measured thresholds ranks the speeds as the walker does "
    "(docs: calibrated_gsn.md, the realistic walker). Across the 127 controllers the study explored it puts the "
    "best rejection 0.11 to 0.76 milder than every GSN optimum at -0.45 or faster, and no controller reaches the "
    "paper's shape (docs: controller_study.md, the whole family; figure controller_family_map.png).",
    "realistic_rejection_at_optimum": "The best actual rejection lies at milder retraction than the GSN optimum, "
    "for the reason of the R2 row (docs: walkers/realistic.md, what limits it).",
    "prototype_optimum": "The virtual Meta's eq. (8) estimate rises all the way to no retraction, and so does the "
    "realistic model's own eq. (8) on a 4 mm step-down (its linear 1/GSN peaks at -0.43): the "
    "step-down is not small for this walker, and the difference lies in the realistic model, "
    "not in the emulation of Meta (README, Meta; figures fig15_prototype_response.png and fig18_prototype_gsn.png).",
    "prototype_tolerance": "The virtual Meta's best eq. (8) estimate is at no retraction (see the optimum row), "
    "where it lies above the model's 1/GSN (figure fig18_prototype_gsn.png).",
    "simple_r2_quick": "The quick run has 50 trials per size at 9 speeds; the full run gives 0.929 under the "
    "per-step criterion (0.967 under mean-fraction).",
    "simple_above_gsn": "Under this reading of the 97.5 % the walker falls backward before 1/GSN predicts at some "
    "speeds (README, Fig. 19 left); the table of criteria below gives every reading.",
}
#: the paper's Fig. 19, beside each criterion's numbers
PAPER_FIG19 = {
    "simple": "R2 0.92, actual higher than 1/GSN, the same shape",
    "realistic": "R2 0.93, actual in line with 1/GSN, best 4.1 mm at the GSN optimum (-0.5)",
}


def criteria_table(rejections: dict) -> list:
    """Markdown lines: Fig. 19 under every reading of the 97.5 % criterion, per walker.

    ``rejections``: walker model -> a :func:`~linsys.rejection.rejection_sweep` report
    (those without ``"criteria"`` are left out)."""
    lines = []
    for model, report in rejections.items():
        if not report or not report.get("criteria"):
            continue
        if not lines:
            lines += [
                "",
                "## Fig. 19 under each reading of the 97.5 % criterion",
                "",
                (
                    "| walker | criterion | R2 against 1/GSN | actual / (1/GSN) | best actual rejection | "
                    "1/GSN best at | paper |"
                ),
                "|---|---|---|---|---|---|---|",
            ]
        for name, c in report["criteria"].items():
            if c["best_mm"] is None:
                continue
            r2 = "-" if c["r2"] is None else f"{c['r2']:.3f}"
            mark = " (default)" if name == report["criterion"] else ""
            lines.append(
                f"| {model} ({report['trials']} trials x {report['steps']} steps) | {name}{mark} | {r2} | "
                f"{c['ratio_min']:.2f} to {c['ratio_max']:.2f} | {c['best_mm']:.2f} mm at "
                f"{c['best_speed']:+.2f} | {c['gsn_best_speed']:+.2f} | {PAPER_FIG19[model]} |"
            )
    return lines


@dataclass
class Row:
    """One headline number."""

    key: str
    quantity: str
    paper: float | str
    ours: float | str | None
    tolerance: float | None
    command: str
    unit: str = ""
    within: bool | None = None
    explanation: str | None = None

    @property
    def difference(self):
        if isinstance(self.paper, (int, float)) and isinstance(self.ours, (int, float)):
            return float(self.ours) - float(self.paper)
        return None


def _judge(row: Row, reason_key: str | None = None) -> Row:
    d = row.difference
    if row.ours is None:
        row.within = None
    elif d is not None and row.tolerance is not None:
        row.within = abs(d) <= row.tolerance
    if row.within is False or row.ours is None:
        row.explanation = row.explanation or EXPLANATIONS.get(reason_key or row.key)
    return row


def headline_rows(results: dict, effective: dict | None, response: dict | None, quick: bool) -> list:
    """The report's table from what the figures computed."""
    rows = []
    simple = results["simple_sweep"]
    lo, hi = simple.stable_range
    gsn = "python -m linsys.gsn --json"
    rows += [
        _judge(Row("simple_stable_low", "simple walker: stable range, fast-retraction edge", -0.80, lo, 0.05, gsn)),
        _judge(Row("simple_stable_high", "simple walker: stable range, forward-swing edge", 0.12, hi, 0.02, gsn)),
        _judge(
            Row("simple_optimum", "simple walker: GSN-optimal retraction speed", -0.35, simple.optimal_speed, 0.03, gsn)
        ),
    ]
    shares = [g.first_step_energy_share for g in simple.gaits if g.stable]
    rows += [
        _judge(
            Row(
                "energy_share_low",
                "share of a step-down's energy left after the disturbed step, lowest",
                85.0,
                100 * min(shares),
                1.5,
                gsn,
                "%",
            )
        ),
        _judge(
            Row(
                "energy_share_high",
                "share of a step-down's energy left after the disturbed step, highest",
                91.0,
                100 * max(shares),
                1.5,
                gsn,
                "%",
            )
        ),
    ]
    study = results["parameter_study"]
    inside = []
    for i in range(len(study.step_lengths)):
        for j in range(len(study.step_times)):
            stable = study.speeds[study.inverse_gsn_mm[i, j] > 0]
            inside.append(bool(len(stable)) and stable.min() < study.optimal_speed[i, j] < min(stable.max(), 0.0))
    study_cmd = "python -m linsys.figures --model simple (Fig. 17)"
    rows.append(
        _judge(
            Row(
                "fig17_optimum_inside",
                "Fig. 17: the optimum is negative and inside the stable range, for every step length and time",
                "all 9 gaits",
                f"{sum(inside)} of {len(inside)} gaits",
                None,
                study_cmd,
            )
        )
    )
    rows[-1].within = all(inside)
    best = study.inverse_gsn_mm.max(axis=2)
    faster = best[-1, 0] > best[0, -1]
    rows.append(
        Row(
            "fig17_faster_walks_reject_more",
            "Fig. 17: longer, quicker steps reject more (1/GSN at L = 0.64, T = 3.0 against L = 0.44, T = 3.75)",
            "larger",
            f"{best[-1, 0]:.2f} mm against {best[0, -1]:.2f} mm",
            None,
            study_cmd,
            within=bool(faster),
        )
    )
    edges = study.speeds[(study.inverse_gsn_mm > 0).any(axis=(0, 1))]
    rows.append(
        Row(
            "fig17_stable_range",
            "Fig. 17: speeds with a stable gait for some step length and time",
            "not given (the curves span about -1 to 0.3)",
            f"{edges.min():+.2f} to {edges.max():+.2f}",
            None,
            study_cmd,
            within=None,
            explanation="The paper draws the curves without stating their edges; ours are on the figure's "
            "grid of speeds.",
        )
    )
    rej = results["simple_rejection"]
    r_simple = "python -m linsys.rejection --json"
    rows.append(
        _judge(
            Row(
                "simple_r2",
                f"Fig. 19 (left): R2 of the actual rejection ({rej['criterion']}) against 1/GSN",
                0.92,
                rej["r2"],
                0.06,
                r_simple,
            ),
            "simple_r2_quick" if quick else None,
        )
    )
    headline = rej.get("criteria", {}).get(rej["criterion"])
    if headline and headline["ratio_min"] is not None:
        rows.append(
            Row(
                "simple_above_gsn",
                f"Fig. 19 (left): actual rejection ({rej['criterion']}) against 1/GSN, "
                "smallest ratio over the stable speeds",
                "higher than 1/GSN",
                headline["ratio_min"],
                None,
                r_simple,
                within=headline["ratio_min"] > 1,
                explanation=None if headline["ratio_min"] > 1 else EXPLANATIONS["simple_above_gsn"],
            )
        )
    realistic = results["realistic_sweep"]
    rlo, rhi = realistic.stable_range
    rgsn = "python -m linsys.gsn --model realistic --workers 2 --json"
    (target_lo, target_hi), (tol_lo, tol_hi) = PAPER_TARGETS["stable_range"], PAPER_TOLERANCES["stable_range"]
    rows += [
        _judge(
            Row(
                "realistic_stable_low",
                "realistic walker: stable range, fast-retraction edge",
                target_lo,
                rlo,
                tol_lo,
                rgsn,
            )
        ),
        _judge(
            Row(
                "realistic_stable_high",
                "realistic walker: stable range, forward-swing edge",
                target_hi,
                rhi,
                tol_hi,
                rgsn,
            )
        ),
        _judge(
            Row(
                "realistic_optimum",
                "realistic walker: GSN-optimal retraction speed",
                PAPER_TARGETS["optimum"],
                realistic.optimal_speed,
                PAPER_TOLERANCES["optimum"],
                rgsn,
            )
        ),
    ]
    nearest = min(
        (g for g in realistic.gaits if g.stable),
        key=lambda g: abs(g.walker.control.retraction_speed - realistic.optimal_speed),
    )
    extra = sorted(np.abs(nearest.floquet.multipliers))[-3] if len(nearest.floquet.multipliers) >= 3 else 0.0
    rows.append(
        _judge(
            Row(
                "realistic_extra_multipliers",
                "realistic walker: the two extra Floquet multipliers (largest modulus) near the optimum",
                0.0,
                float(extra),
                0.1,
                rgsn,
            )
        )
    )
    rr = results.get("realistic_rejection")
    r_cmd = "python -m linsys.rejection --model realistic --json"
    if rr is not None:
        stable_rows = [r for r in rr["sweep"] if r["stable"] and r["actual_rejection_mm"] is not None]
        at_optimum = min(stable_rows, key=lambda r: abs(r["retraction_speed"] - realistic.optimal_speed))
        rows.append(
            _judge(
                Row(
                    "realistic_r2",
                    "Fig. 19 (right): R2 of the actual rejection against 1/GSN",
                    0.93,
                    rr["r2"],
                    0.1,
                    r_cmd,
                )
            )
        )
        rows.append(
            _judge(
                Row(
                    "realistic_rejection_at_optimum",
                    f"realistic walker: actual rejection at the GSN optimum (at {at_optimum['retraction_speed']:+.2f})",
                    4.1,
                    at_optimum["actual_rejection_mm"],
                    1.0,
                    r_cmd,
                    "mm",
                )
            )
        )
    if response is not None:
        summary = [s for s in response["summary"] if s["median_inverse_gsn_mm"] is not None]
        best_row = max(summary, key=lambda s: s["median_inverse_gsn_mm"])
        p_cmd = "python -m fmu.experiments response --json"
        rows.append(
            _judge(
                Row(
                    "prototype_optimum",
                    "virtual Meta: effective retraction speed of the best eq. (8) estimate",
                    -0.54,
                    best_row["effective_retraction_speed"],
                    0.15,
                    p_cmd,
                )
            )
        )
        rows.append(
            _judge(
                Row(
                    "prototype_tolerance",
                    "virtual Meta: predicted rough-floor tolerance (2 sigma), the best median 1/GSN of eq. (8)",
                    3.7,
                    best_row["median_inverse_gsn_mm"],
                    1.0,
                    p_cmd,
                    "mm",
                )
            )
        )
    if effective is not None:
        for row in effective["sweep"]:
            if row.get("effective_retraction_speed") is None:
                continue
            rows.append(
                _judge(
                    Row(
                        f"fig6_{row['retraction_speed']:+.1f}",
                        "Fig. 6: effective retraction of the "
                        f"virtual Meta at a desired {row['retraction_speed']:+.1f} (Meta: effective near "
                        "desired)",
                        row["retraction_speed"],
                        row["effective_retraction_speed"],
                        0.1,
                        "python -m fmu.experiments retraction --json",
                    )
                )
            )
    if quick:
        for key, what in (("realistic_r2", "Fig. 19 (right)"), ("prototype_optimum", "Figs. 15 and 18")):
            if not any(r.key == key for r in rows):
                rows.append(
                    Row(
                        key,
                        f"{what}: left out of --quick",
                        "-",
                        None,
                        None,
                        "python -m linsys.reproduce",
                        explanation="--quick leaves out the realistic walker's random-floor curve; the "
                        "full run has it.",
                    )
                )
    return rows


def _format(value, unit=""):
    if isinstance(value, float):
        return f"{value:+.4g}{(' ' + unit) if unit else ''}" if not math.isnan(value) else "-"
    return "-" if value is None else str(value)


def write_report(
    rows,
    out: Path,
    seconds: float,
    quick: bool,
    figures,
    rejections: dict | None = None,
    realistic_source=None,
    reused: int = 0,
) -> tuple:
    """``report.md`` and ``report.json`` in ``out``; ``rejections`` (walker model -> its
    random-floor report) adds the table of every criterion (:func:`criteria_table`);
    ``realistic_source`` names the file the realistic random-floor report was read from;
    ``reused``: how many finished tasks the run read back from ``out`` (its time is then not a
    run's from scratch, and the report says so)."""
    lines = [
        "# Reproduction report",
        "",
        f"`python -m linsys.reproduce{' --quick' if quick else ''}` in {seconds / 60:.1f} minutes"
        f"{' (quick: coarse grids and few trials)' if quick else ''}"
        f"{f', reusing {reused} finished tasks of an earlier run under its --out' if reused else ''}.",
        "",
    ]
    realistic = (rejections or {}).get("realistic")
    if realistic_source is not None and realistic is not None:
        speeds = [r["retraction_speed"] for r in realistic["sweep"]]
        lines += [
            f"Fig. 19 (right) is read from `{realistic_source}`, a run of `python -m linsys.rejection "
            f"--model realistic --json` ({realistic['trials']} trials x {realistic['steps']} steps, "
            f"criterion {realistic['criterion']}, {len(speeds)} speeds from {min(speeds):+.2f} to "
            f"{max(speeds):+.2f}), not computed by this run.",
            "",
        ]
    lines += [
        "| quantity | paper | ours | difference | tolerance | status | command |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        status = {True: "within", False: "differs (see below)", None: "see below" if r.explanation else "-"}[r.within]
        lines.append(
            f"| {r.quantity} | {_format(r.paper, r.unit)} | {_format(r.ours, r.unit)} | "
            f"{_format(r.difference)} | {_format(r.tolerance)} | {status} | `{r.command}` |"
        )
    explained = [r for r in rows if r.explanation]
    if explained:
        lines += ["", "## Why these differ", ""]
        lines += [f"* **{r.quantity}**: {r.explanation}" for r in explained]
    lines += criteria_table(rejections or {})
    lines += ["", "## Figures", ""] + [f"* `{Path(f).name}`" for f in figures]
    md = out / "report.md"
    md.write_text("\n".join(lines) + "\n")
    js = out / "report.json"
    criteria = {
        model: report["criteria"] for model, report in (rejections or {}).items() if report and report.get("criteria")
    }
    js.write_text(
        json.dumps(
            strict(
                {
                    "quick": quick,
                    "seconds": seconds,
                    "reused_tasks": reused,
                    "figures": [str(f) for f in figures],
                    "rows": [{**asdict(r), "difference": r.difference} for r in rows],
                    "criteria": criteria,
                }
            ),
            indent=2,
            allow_nan=False,
        )
    )
    return md, js


def load_rejection(path) -> dict:
    """A realistic random-floor report as ``python -m linsys.rejection --model realistic --json``
    writes it, checked to be one before the report relies on it."""
    path = Path(path)
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BadInput(f"--realistic-rejection {str(path)!r} is not a readable JSON file: {exc}") from None
    if not isinstance(report, dict) or report.get("model") != "realistic" or not isinstance(report.get("sweep"), list):
        raise BadInput(
            f"--realistic-rejection {str(path)!r} is not the JSON of "
            "'python -m linsys.rejection --model realistic --json' (its model must be 'realistic', with a sweep)"
        )
    missing = {"steps", "trials", "criterion", "r2"} - set(report)
    if missing:
        raise BadInput(f"--realistic-rejection {str(path)!r} lacks {', '.join(sorted(missing))}")
    return report


def reproduce(out: Path, quick: bool = False, runner=None, realistic_rejection: dict | None = None) -> dict:
    """Every figure and the report (see the module docstring); returns the report's dict.

    ``realistic_rejection``, a report of :func:`load_rejection`, stands in for the realistic
    walker's random-floor trials (hours at the paper's 80 steps): the report then says so."""
    from fmu.experiments import disturbance_response, effective_retraction, response_figures, retraction_figure

    from .figures import make_all
    from .plots import rejection_figure

    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    plan = {"speeds": np.array([-0.45, 0.0]), "trials": 8, "steps": 20} if quick else True
    if realistic_rejection is not None:
        plan = False
    figures = make_all(out, quick, runner, ("simple", "realistic"), realistic_rejection=plan, results=results)
    if realistic_rejection is not None:
        results["realistic_rejection"] = realistic_rejection
        figures.append(rejection_figure(realistic_rejection, out / "fig19_rejection_realistic.png"))
    proto = out / "prototype"
    effective = effective_retraction(
        [-0.5] if quick else [-1.0, -0.5, 0.0], steps=40 if quick else 300, out=proto, runner=runner
    )
    fig06 = retraction_figure(effective, out / "fig06_effective_retraction.png")
    figures += [fig06] if fig06 else []  # none when no desired speed has a gait
    response = disturbance_response(
        [-0.5, 0.0] if quick else [-1.0, -0.8, -0.6, -0.5, -0.4, -0.2, 0.0],
        trials=3 if quick else 50,
        out=proto,
        runner=runner,
    )
    figures += response_figures(response, out)
    rows = headline_rows(results, effective, response, quick)
    seconds = time.perf_counter() - t0
    write_report(
        rows,
        out,
        seconds,
        quick,
        figures,
        {"simple": results["simple_rejection"], "realistic": results.get("realistic_rejection")},
        realistic_source=realistic_rejection.get("source") if realistic_rejection is not None else None,
        reused=getattr(runner, "reused", 0),
    )
    return json.loads((out / "report.json").read_text())


def main(argv=None) -> int:
    from .cli import run

    return run("python -m linsys.reproduce", _main, argv)


def build_parser():
    """The command line's parser (no work done)."""
    from .cli import Parser

    parser = Parser(prog="python -m linsys.reproduce", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("reproduction"), help="folder for everything (reproduction/)")
    parser.add_argument("--quick", action="store_true", help="coarse grids and few trials (about three minutes)")
    parser.add_argument(
        "--realistic-rejection",
        type=Path,
        metavar="FILE",
        help="read Fig. 19 (right) from the JSON of 'python -m linsys.rejection --model realistic --json' "
        "instead of walking it here (hours at the paper's 80 steps); the report names the file",
    )
    from .cli import add_execution_options

    add_execution_options(parser, "default: a local cluster with one worker per CPU")
    return parser


def _main(argv=None) -> int:
    from .cli import check_out_folder, make_runner

    parser = build_parser()
    args = parser.parse_args(argv)
    check_out_folder(args.out)
    realistic = None
    if args.realistic_rejection is not None:
        realistic = dict(load_rejection(args.realistic_rejection), source=str(args.realistic_rejection))
    with make_runner(args, progress=True, auto_workers=os.cpu_count()) as runner:
        report = reproduce(args.out, args.quick, runner, realistic_rejection=realistic)
    print((args.out / "report.md").read_text())
    print(f"report: {args.out / 'report.md'}, {len(report['figures'])} figures in {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
