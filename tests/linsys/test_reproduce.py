"""The one-command reproduction, in its quick form: every figure, and a report
whose numbers lie within their stated tolerances of the paper's or say why not."""
import json
import subprocess
import sys

import pytest

#: the rows whose agreement with the paper we claim (the others may differ, with a reason)
CLAIMED = ("simple_stable_low", "simple_stable_high", "simple_optimum", "energy_share_low", "energy_share_high",
           "fig17_optimum_inside", "fig17_faster_walks_reject_more", "realistic_stable_high", "realistic_optimum",
           "realistic_extra_multipliers", "fig6_-0.5")
FIGURES = ("fig06_effective_retraction", "fig07_floquet_multipliers", "fig08_eigenvectors",
           "fig09_step_time_sensitivity", "fig10_impact_sensitivity", "fig11_floquet_realistic",
           "fig14_impulse_response", "fig15_impulse_response_realistic", "fig15_prototype_response",
           "fig16_inverse_gsn", "fig17_parameter_study", "fig18_inverse_gsn_realistic", "fig18_prototype_gsn",
           "fig19_rejection_simple", "fig19_rejection_realistic")


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduction")
    done = subprocess.run([sys.executable, "-m", "linsys.reproduce", "--quick", "--out", str(out), "--workers", "2"],
                          capture_output=True, text=True, timeout=1500)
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
    for key in ("simple_r2", "realistic_stable_low", "realistic_rejection_at_optimum", "prototype_optimum",
                "prototype_tolerance", "energy_share_low", "fig17_stable_range"):
        assert key in rows, key
    for r in report["rows"]:
        if r["within"] is True and r["tolerance"] is not None:
            assert abs(r["ours"] - r["paper"]) <= r["tolerance"], r
        if r["within"] is not True:
            assert r["explanation"], r
    for key in CLAIMED:
        assert rows[key]["within"] is True, rows[key]
    assert report["quick"] and report["seconds"] > 0
