"""The one-command reproduction, in its quick form: every figure, and a report
whose numbers lie within their stated tolerances of the paper's or say why not."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from linsys.floquet import floquet_analysis
from linsys.gait_sensitivity import inverse_gsn_mm
from linsys.impulse_response import first_step_energy_share
from linsys.step_to_step import step_to_step_system
from symbolic.fixed_point import FixedPointNotFound, fixed_point
from symbolic.simple_walker import SimpleWalker

#: the rows whose agreement with the paper we claim (the others may differ, with a reason)
CLAIMED = (
    "simple_stable_low",
    "simple_stable_high",
    "simple_optimum",
    "energy_share_low",
    "energy_share_high",
    "fig17_optimum_inside",
    "fig17_faster_walks_reject_more",
    "realistic_stable_high",
    "realistic_optimum",
    "realistic_extra_multipliers",
    "fig6_-0.5",
)
FIGURES = (
    "fig06_effective_retraction",
    "fig07_floquet_multipliers",
    "fig08_eigenvectors",
    "fig09_step_time_sensitivity",
    "fig10_impact_sensitivity",
    "fig11_floquet_realistic",
    "fig14_impulse_response",
    "fig15_impulse_response_realistic",
    "fig15_prototype_response",
    "fig16_inverse_gsn",
    "fig17_parameter_study",
    "fig18_inverse_gsn_realistic",
    "fig18_prototype_gsn",
    "fig19_rejection_simple",
    "fig19_rejection_realistic",
)


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduction")
    done = subprocess.run(
        [sys.executable, "-m", "linsys.reproduce", "--quick", "--out", str(out), "--workers", "2"],
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return out, json.loads((out / "report.json").read_text())


def test_every_figure_of_figs_6_to_11_and_14_to_19_is_written(quick_report):
    out, report = quick_report
    for name in FIGURES:
        assert (out / f"{name}.png").stat().st_size > 10_000, name
    assert (out / "report.md").read_text().startswith("# Reproduction report")


#: the paper's numbers (section IV, Figs. 16 and 18) that the report must quote as the paper's
PAPER = {
    "simple_stable_low": -0.80,
    "simple_stable_high": 0.12,
    "simple_optimum": -0.35,
    "energy_share_low": 85.0,
    "energy_share_high": 91.0,
    "realistic_stable_low": -1.1,
    "realistic_stable_high": 0.4,
    "realistic_optimum": -0.5,
}
#: the quick simple sweep's grid (linsys.studies.simple_studies)
QUICK_SPEEDS = np.round(np.arange(-1.0, 0.3 + 1e-9, 0.05), 10)


def _gait(speed):
    walker = SimpleWalker(retraction_speed=float(speed))
    return walker, fixed_point(walker)


def _radius_minus_one(speed):
    walker, gait = _gait(speed)
    return floquet_analysis(walker, gait).spectral_radius - 1.0


def test_the_report_quotes_the_paper_and_our_differences(quick_report):
    _, report = quick_report
    rows = {r["key"]: r for r in report["rows"]}
    for key, paper in PAPER.items():
        assert rows[key]["paper"] == paper, key
    for r in report["rows"]:
        if isinstance(r["ours"], float) and isinstance(r["paper"], float):
            assert r["difference"] == pytest.approx(r["ours"] - r["paper"], abs=1e-12), r


def test_the_simple_walkers_numbers_agree_with_an_independent_computation(quick_report):
    """Edges by Brent's method on the spectral radius, the optimum by a bounded search on 1/GSN,
    the energy shares gait by gait: none through the sweep that made the report."""
    _, report = quick_report
    rows = {r["key"]: r for r in report["rows"]}
    low, high = brentq(_radius_minus_one, -1.0, -0.6, xtol=1e-8), brentq(_radius_minus_one, 0.0, 0.2, xtol=1e-8)
    assert low == pytest.approx(-0.8443, abs=1e-3) and high == pytest.approx(0.1230, abs=1e-3)
    # the sweep bisects its edges to 1e-4
    assert rows["simple_stable_low"]["ours"] == pytest.approx(low, abs=1e-4)
    assert rows["simple_stable_high"]["ours"] == pytest.approx(high, abs=1e-4)
    best = minimize_scalar(
        lambda s: -inverse_gsn_mm(step_to_step_system(*_gait(s))),
        bounds=(-0.6, -0.1),
        method="bounded",
        options={"xatol": 1e-6},
    )
    assert rows["simple_optimum"]["ours"] == pytest.approx(best.x, abs=2e-4)
    shares = []
    for speed in QUICK_SPEEDS:
        try:
            walker, gait = _gait(speed)
        except FixedPointNotFound:
            continue
        if floquet_analysis(walker, gait).stable:
            shares.append(100 * first_step_energy_share(walker, gait))
    assert len(shares) == sum(low < s < high for s in QUICK_SPEEDS)
    assert rows["energy_share_low"]["ours"] == pytest.approx(min(shares), rel=1e-9)
    assert rows["energy_share_high"]["ours"] == pytest.approx(max(shares), rel=1e-9)


def test_each_number_is_within_its_tolerance_or_says_why(quick_report):
    _, report = quick_report
    rows = {r["key"]: r for r in report["rows"]}
    for key in (
        "simple_r2",
        "realistic_stable_low",
        "realistic_rejection_at_optimum",
        "prototype_optimum",
        "prototype_tolerance",
        "energy_share_low",
        "fig17_stable_range",
    ):
        assert key in rows, key
    for r in report["rows"]:
        if r["within"] is not True:
            assert r["explanation"], r
    for key in CLAIMED:
        assert rows[key]["within"] is True, rows[key]
    # what we claim, against the paper's own numbers and the tolerances stated here, not the report's
    for key, tolerance in {
        "simple_stable_low": 0.05,
        "simple_stable_high": 0.02,
        "simple_optimum": 0.03,
        "energy_share_low": 1.5,
        "energy_share_high": 1.5,
        "realistic_stable_high": 0.1,
        "realistic_optimum": 0.1,
    }.items():
        assert abs(rows[key]["ours"] - PAPER[key]) <= tolerance, rows[key]
        assert rows[key]["tolerance"] == tolerance, rows[key]
    assert report["quick"] and report["seconds"] > 0


def test_the_report_tables_every_criterion(tmp_path):
    from linsys.reproduce import Row, write_report

    summary = {
        "r2": 0.9,
        "ratio_min": 0.8,
        "ratio_max": 1.2,
        "best_speed": -0.36,
        "best_mm": 3.8,
        "gsn_best_speed": -0.36,
    }
    simple = {
        "criterion": "per-step",
        "trials": 200,
        "steps": 80,
        "criteria": {
            "mean-fraction": summary,
            "per-step": {**summary, "ratio_min": 1.3, "best_mm": 6.5},
            "median-trial": summary,
            "all-trials": {**summary, "r2": None},
        },
    }
    md, js = write_report(
        [Row("simple_r2", "R2", 0.92, 0.9, 0.06, "cmd")],
        tmp_path,
        60.0,
        False,
        [],
        {"simple": simple, "realistic": None},
    )
    text = md.read_text()
    lines = [line for line in text.splitlines() if line.startswith("| simple (200 trials x 80 steps)")]
    assert len(lines) == 4
    assert "| per-step (default) | 0.900 | 1.30 to 1.20 | 6.50 mm at -0.36 |" in text
    assert "| all-trials | - |" in text and "realistic (" not in text
    assert json.loads(js.read_text())["criteria"]["simple"]["per-step"]["best_mm"] == 6.5


def test_a_stored_realistic_run_is_checked_and_named_in_the_report(tmp_path):
    from linsys.cli import BadInput
    from linsys.reproduce import Row, load_rejection, write_report

    rows = [
        {"retraction_speed": s, "stable": True, "actual_rejection_mm": mm, "ci_mm": [mm - 0.1, mm + 0.1]}
        for s, mm in ((-0.4, 4.19), (-0.2, 4.83), (0.0, 4.70))
    ]
    good = {"model": "realistic", "steps": 80, "trials": 50, "criterion": "per-step", "r2": 0.08, "sweep": rows}
    path = tmp_path / "realistic.json"
    path.write_text(json.dumps(good))
    assert load_rejection(path)["sweep"][1]["actual_rejection_mm"] == 4.83
    for bad, message in (
        ({**good, "model": "simple"}, "model must be 'realistic'"),
        ({k: v for k, v in good.items() if k != "steps"}, "lacks steps"),
    ):
        path.write_text(json.dumps(bad))
        with pytest.raises(BadInput, match=message):
            load_rejection(path)
    path.write_text("{not json")
    with pytest.raises(BadInput, match="not a readable JSON file"):
        load_rejection(path)
    md, _ = write_report(
        [Row("r", "R2", 0.93, 0.08, 0.1, "cmd")], tmp_path, 1.0, False, [], {"realistic": good}, "F.json"
    )
    assert "read from `F.json`" in md.read_text()
    assert "(50 trials x 80 steps, criterion per-step, 3 speeds from -0.40 to +0.00)" in md.read_text()


def test_a_rerun_says_how_many_finished_tasks_it_reused(tmp_path):
    from linsys.reproduce import Row, write_report

    rows = [Row("simple_r2", "R2", 0.92, 0.9, 0.06, "cmd")]
    md, js = write_report(rows, tmp_path, 18.0, False, [], reused=24)
    assert "in 0.3 minutes, reusing 24 finished tasks of an earlier run under its --out." in md.read_text()
    assert json.loads(js.read_text())["reused_tasks"] == 24
    md, _ = write_report(rows, tmp_path, 18.0, False, [])
    assert "in 0.3 minutes.\n" in md.read_text()
