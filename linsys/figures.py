"""``python -m linsys.figures``: compute the paper's studies of the simulation models
(:mod:`linsys.studies`) and draw them (:mod:`linsys.plots`).

The drawing functions are :mod:`linsys.plots`'s, named here too.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from .cli import Parser, add_execution_options, check_out_folder, make_runner, run
from .execution import ResultStore
from .plots import (  # noqa: F401  (the drawing functions, by their old names here)
    MODE_STYLE,
    TITLES,
    eigenvector_figure,
    floquet_figure,
    gsn_figure,
    impact_sensitivity_figure,
    impulse_figure,
    parameter_study_figure,
    rejection_figure,
    save_figure,
    step_time_sensitivity_figure,
)
from .studies import REALISTIC_RESPONSE_SPEEDS, realistic_studies, simple_studies  # noqa: F401


def make_all(
    out: Path,
    quick: bool = False,
    runner=None,
    models=("simple", "realistic"),
    realistic_rejection=False,
    results: dict | None = None,
) -> list:
    """Compute (:mod:`linsys.studies`) and draw the paper's figures of the simulation models.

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
    store = ResultStore(out / "rejection-tasks")
    if "simple" in models:
        r = simple_studies(quick, runner, store)
        results.update({k: r[k] for k in ("simple_sweep", "parameter_study", "simple_rejection")})
        sweep = r["simple_sweep"]
        written += [
            floquet_figure(sweep, out / "fig07_floquet_multipliers.png"),
            eigenvector_figure(sweep, out / "fig08_eigenvectors.png", every=2 if quick else 5),
            step_time_sensitivity_figure(sweep, out / "fig09_step_time_sensitivity.png"),
            impact_sensitivity_figure(sweep, out / "fig10_impact_sensitivity.png"),
            gsn_figure(sweep, out / "fig16_inverse_gsn.png"),
            impulse_figure(r["simple_responses"], out / "fig14_impulse_response.png"),
            parameter_study_figure(r["parameter_study"], out / "fig17_parameter_study.png"),
            rejection_figure(r["simple_rejection"], out / "fig19_rejection_simple.png"),
        ]
    if "realistic" in models:
        r = realistic_studies(quick, runner, realistic_rejection, store)
        results.update({k: r[k] for k in ("realistic_sweep", "realistic_rejection") if k in r})
        sweep = r["realistic_sweep"]
        written += [
            floquet_figure(sweep, out / "fig11_floquet_realistic.png", model="realistic"),
            gsn_figure(sweep, out / "fig18_inverse_gsn_realistic.png", model="realistic"),
            impulse_figure(r["realistic_responses"], out / "fig15_impulse_response_realistic.png", model="realistic"),
        ]
        if "realistic_rejection" in r:
            written.append(rejection_figure(r["realistic_rejection"], out / "fig19_rejection_realistic.png"))
    return written


def main(argv=None) -> int:
    return run("python -m linsys.figures", _main, argv)


def build_parser():
    """The command line's parser (no work done)."""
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
    add_execution_options(p, "default: a local cluster with one worker per CPU")
    return p


def _main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    check_out_folder(args.out)
    with make_runner(args, progress=True, auto_workers=os.cpu_count()) as runner:
        models = ("simple", "realistic") if args.model == "all" else (args.model,)
        for path in make_all(args.out, args.quick, runner, models, args.realistic_rejection):
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
