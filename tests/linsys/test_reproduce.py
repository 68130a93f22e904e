"""The one-command reproduction, in its quick form: every figure, and a report
whose numbers lie within their stated tolerances of the paper's or say why not."""

import json
import subprocess
import sys

import pytest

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
        if r["within"] is True and r["tolerance"] is not None:
            assert abs(r["ours"] - r["paper"]) <= r["tolerance"], r
        if r["within"] is not True:
            assert r["explanation"], r
    for key in CLAIMED:
        assert rows[key]["within"] is True, rows[key]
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
