"""The controller study (docs/controller_study.md): the design, one candidate's row
against direct evaluations, and candidates without a gait as rows with a reason."""

import json
import subprocess
import sys

import numpy as np
import pytest

from linsys.controller_study import (
    PAPER_TARGETS,
    StudyRanges,
    candidate_task,
    control_changes,
    control_option,
    controller_study,
    design,
    format_table,
    target_distance,
    within_tolerances,
)
from linsys.sweep import analyse_gait
from symbolic.fixed_point import fixed_point
from symbolic.realistic_probe import ControlVariant

#: every candidate's extra knot after the join at 0.8 T*: rejected by RealisticControl at once
LATE_KNOT = StudyRanges(knot_time=(0.85, 0.9))


@pytest.mark.parametrize("method", ["sobol", "lhs"])
def test_the_design_is_reproducible_and_inside_the_ranges(method):
    ranges = StudyRanges()
    a, b = design(ranges, 12, seed=3, method=method), design(ranges, 12, seed=3, method=method)
    assert a == b
    assert a != design(ranges, 12, seed=4, method=method)
    assert all(ranges.contains(v) and set(v) == set(ranges.names) for v in a)
    # space filling: every dimension's twelve values spread over its range (one per twelfth for lhs)
    for name in ranges.names:
        lo, hi = getattr(ranges, name)
        x = np.array([v[name] for v in a])
        if name in StudyRanges.LOG:
            x, lo, hi = np.log(x), np.log(lo), np.log(hi)
        u = (x - lo) / (hi - lo)
        assert u.min() < 0.25 and u.max() > 0.75
        if method == "lhs":
            assert sorted(np.floor(u * 12).astype(int)) == list(range(12))


def test_values_become_controller_fields():
    assert control_changes({}) == {}
    changes = control_changes(
        {"hip_stiffness": 200.0, "knot_share": 0.8, "ankle_stiffness": 0.5, "push_off_range": 0.45}
    )
    assert changes == {
        "hip_gains": (200.0, 15.0),
        "extra_knot": (0.5, 0.8),
        "ankle_gains": (0.5, 0.015),
        "push_off_range": 0.45,
    }
    with pytest.raises(ValueError, match="unknown study parameters"):
        control_changes({"knee_gain": 1.0})
    with pytest.raises(ValueError, match="low <= high"):
        StudyRanges(knot_time=(0.6, 0.4))


def test_the_distance_to_the_papers_numbers():
    assert target_distance(PAPER_TARGETS["stable_range"], PAPER_TARGETS["optimum"]) == 0.0
    assert target_distance((-1.4, 0.4), -0.5) == pytest.approx(0.3)
    assert target_distance(None, None) is None


def test_a_candidate_without_a_valid_controller_is_a_row_with_the_reason():
    row = candidate_task({"index": 5, "values": design(LATE_KNOT, 1)[0], "speeds": [-0.3], "tol": 0.1})
    assert row["index"] == 5 and row["stable_range"] is None and row["distance"] is None
    assert row["failure"].startswith("invalid controller") and "knot" in row["failure"]
    json.dumps(row)


def test_a_candidate_without_a_stable_gait_is_a_row_with_the_reason():
    # the default controller at a fast forward swing (phibar = +1.2): a gait, but unstable
    row = candidate_task({"index": 0, "values": {}, "speeds": [1.2], "tol": 0.1})
    assert row["stable_range"] is None
    assert row["failure"].startswith("no stable gait on the grid")
    assert row["grid"][0]["radius"] > 1 and row["grid"][0]["kinds"][0] == "speed"
    json.dumps(row)


def test_a_candidate_walks_on_the_floor_its_friction_gives():
    """``friction`` reaches the candidate's walkers (a bad one is the row's reason), and at a
    coefficient the rigid gait slides on the row's gait is the friction gait's."""
    bad = candidate_task({"index": 0, "values": {}, "speeds": [0.0], "tol": 0.5, "friction": -1.0})
    assert bad["failure"].startswith("invalid controller") and "-1.0" in bad["failure"]
    variant = ControlVariant(friction=2.0)
    assert variant.setup(0.0).friction == 2.0 and variant.label == "default controller, friction 2"
    row = candidate_task({"index": 0, "values": {}, "speeds": [0.0], "tol": 0.5, "friction": 2.0})
    walker = variant(0.0)
    assert walker.parameters.friction == 2.0
    direct = analyse_gait(walker, fixed_point(walker).state).inverse_gsn_mm
    assert row["grid"][0]["inverse_gsn_mm"] == pytest.approx(direct, rel=1e-9)


@pytest.fixture(scope="module")
def default_row():
    return candidate_task({"index": 0, "values": {}, "speeds": [-1.5, -0.3, 0.6], "tol": 0.05})


def test_the_default_controllers_row_matches_direct_evaluations(default_row):
    row, tol = default_row, 0.05
    lo, hi = row["stable_range"]
    # the sweep's values (docs/controller_study.md, tol 0.005: -1.359 .. +0.328, optimum -0.42)
    assert lo == pytest.approx(-1.359, abs=tol) and hi == pytest.approx(0.328, abs=tol)
    assert row["edge_causes"][0].startswith("totter") and row["edge_causes"][1].startswith("speed")
    assert row["optimum"] == pytest.approx(-0.42, abs=0.06)
    assert row["max_inverse_gsn_mm"] == pytest.approx(3.80, abs=0.02)
    assert row["distance"] == pytest.approx(target_distance((lo, hi), row["optimum"]))
    # direct: the spectral radius is below 1 just inside each edge and above 1 just outside
    variant = ControlVariant()
    for inside, outside in ((lo + tol, lo - tol), (hi - tol, hi + tol)):
        radius = [max(abs(np.linalg.eigvals(fixed_point(w).jacobian))) for w in (variant(inside), variant(outside))]
        assert radius[0] < 1 < radius[1]
    # one mode: the default controller never shows a speed and a totter multiplier together
    assert row["modes"]["two_modes"] is False and row["modes"]["two_mode_speeds"] == []
    assert row["optimum_kinds"][0] == "totter"
    json.dumps(row)


def test_the_study_runs_rows_through_a_store_and_ranks_them(tmp_path):
    study = controller_study(LATE_KNOT, n=3, seed=1, include_default=False, speeds=[-0.3], store=tmp_path)
    assert [r["index"] for r in study["rows"]] == [0, 1, 2]
    assert all(r["failure"].startswith("invalid controller") for r in study["rows"])
    assert sorted(study["ranking"]) == [0, 1, 2]
    assert len(list(tmp_path.glob("controller-candidate-*.json"))) == 3
    again = controller_study(LATE_KNOT, n=3, seed=1, include_default=False, speeds=[-0.3], store=tmp_path)
    assert again["rows"] == study["rows"]
    assert "invalid controller" in format_table(study)


def test_the_command_prints_json():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "linsys.controller_study",
            "--candidates",
            "2",
            "--no-default",
            "--range",
            "knot_time=0.85,0.9",
            "--speeds=-0.3",
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    study = json.loads(out)
    assert study["ranges"]["knot_time"] == [0.85, 0.9] and len(study["rows"]) == 2


def test_rejection_options_reach_the_estimator(monkeypatch):
    import linsys.rejection as rejection

    seen = []

    class Estimate:
        size_mm, ci_mm = 3.5, (3.2, 3.9)

    def fake(walker, start, **options):
        seen.append(options)
        return Estimate()

    monkeypatch.setattr(rejection, "actual_rejection", fake)
    row = candidate_task(
        {
            "index": 0,
            "values": {},
            "speeds": [-0.3],
            "tol": 0.1,
            "rejection_speeds": [-0.3, 1.2],
            "rejection_options": {"trials": 7, "criterion": "any"},
        }
    )
    assert row["stable_range"] == [-0.3, -0.3] and row["edge_causes"] == ["grid end", "grid end"]
    # the GSN's prediction is the first guess; the options pass through unchanged
    assert seen == [{"guess_mm": pytest.approx(row["grid"][0]["inverse_gsn_mm"]), "trials": 7, "criterion": "any"}]
    ok, unstable = row["rejection"]
    assert ok["actual_rejection_mm"] == 3.5 and ok["ci_mm"] == [3.2, 3.9]
    assert unstable["actual_rejection_mm"] is None and unstable["failure"] == "unstable"
    assert row["rejection_r2"] is None  # fewer than three speeds
    json.dumps(row)


def test_parameter_effects_recover_a_linear_map():
    from linsys.controller_study import parameter_effects

    ranges = StudyRanges()
    values = design(ranges, 16, seed=2, method="lhs")
    rows = []
    for k, v in enumerate(values):
        u_knot = (v["knot_time"] - 0.4) / 0.2
        u_hip = np.log(v["hip_stiffness"] / 100) / np.log(8)
        lo, hi = -1.3 + 0.3 * u_knot, 0.3 + 0.1 * u_hip
        rows.append(
            {"index": k, "values": v, "stable_range": [lo, hi], "optimum": 0.5 * (lo + hi), "max_inverse_gsn_mm": 3.7}
        )
    rows.append(
        {"index": 16, "values": {}, "stable_range": [-1.36, 0.33], "optimum": -0.42, "max_inverse_gsn_mm": 3.8}
    )  # the default's row is left out of the fit
    effects = parameter_effects({"ranges": ranges.as_dict(), "rows": rows})
    assert effects["rows"] == 16
    assert effects["low_edge"]["effects"]["knot_time"] == pytest.approx(0.3, abs=1e-9)
    assert effects["high_edge"]["effects"]["hip_stiffness"] == pytest.approx(0.1, abs=1e-9)
    assert effects["optimum"]["effects"]["knot_time"] == pytest.approx(0.15, abs=1e-9)
    assert effects["optimum"]["r2"] == pytest.approx(1.0)
    assert effects["max_inverse_gsn_mm"]["r2"] is None  # constant: nothing to explain
    assert parameter_effects({"ranges": ranges.as_dict(), "rows": rows[:5]}) is None


def test_within_tolerances_holds_each_number_to_the_reports_tolerance():
    assert within_tolerances((-1.209, 0.309), -0.447)
    assert within_tolerances((-1.249, 0.301), -0.401)  # just inside all three
    assert not within_tolerances((-1.26, 0.31), -0.45)  # the fast edge 0.16 off
    assert not within_tolerances((-1.2, 0.29), -0.45)  # the slow edge 0.11 off
    assert not within_tolerances((-1.1, 0.4), -0.39)  # the optimum 0.11 off
    assert not within_tolerances(None, None)


def test_a_candidates_control_option_gives_its_controller_on_the_command_line():
    from linsys import commands

    values = {"hip_stiffness": 488.0, "hip_damping": 26.5, "knot_time": 0.42, "ankle_stiffness": 0.559}
    text = control_option(values)
    args = commands.gsn_parser().parse_args(["--model", "realistic", *text.split()])
    from linsys.cli import realistic_control

    assert dict(realistic_control(args)) == control_changes(values)
    assert control_option({}) == ""


def test_the_calibrated_screen_is_the_calibrated_norms_prediction():
    """A candidate's calibrated speeds carry the prediction linsys.calibrated_gsn makes for that
    walker; a speed without a stable gait is a row with the reason."""
    from linsys.calibrated_gsn import model_modes, predict
    from linsys.controller_study import NEAR_ZERO, _calibrated, _Gaits

    gaits = _Gaits(ControlVariant(), NEAR_ZERO)
    rows = _calibrated(gaits, [0.0, 1.2], "per-step")
    walker, fp = gaits.walkers[0.0]
    _, norm = predict(walker, fp, model_modes("realistic"), criterion="per-step")
    assert rows[0]["predicted_mm"] == pytest.approx(norm.predicted_mm, rel=1e-12)
    assert rows[0]["limiting_mode"] in {m.name for m in model_modes("realistic")}
    assert rows[1]["predicted_mm"] is None and rows[1]["failure"]


def test_only_names_candidates_of_the_design():
    from linsys.controller_study import main

    with pytest.raises(SystemExit) as refused:
        main(["--candidates", "2", "--no-default", "--only", "5"])
    assert refused.value.code == 2
    with pytest.raises(SystemExit):
        main(["--only", "a,b"])


def _screened_study(rows, within=()):
    return {"calibrated_speeds": [-0.6, -0.4, -0.2, 0.0], "within_tolerances": list(within), "rows": rows}


def _screened_row(index, optimum, predicted, thresholds, best):
    speeds = (-0.6, -0.4, -0.2, 0.0)
    return {
        "index": index,
        "stable_range": [-1.1, 0.35],
        "optimum": optimum,
        "calibrated_best": best,
        "calibrated": [
            {"retraction_speed": s, "predicted_mm": p, "relative_thresholds": t}
            for s, p, t in zip(speeds, predicted, thresholds)
        ],
    }


def test_the_calibrated_map_puts_each_best_against_its_gsn_optimum(tmp_path):
    from linsys.controller_study import calibrated_map

    t = [[0.30, 0.24], [0.31, 0.27], [0.32, 0.30], [0.32, 0.33]]
    a = _screened_study(
        [
            _screened_row(0, -0.45, [4.0, 4.8, 5.0, 4.7], t, -0.2),
            {"index": 1, "stable_range": None, "optimum": None, "calibrated_best": None, "calibrated": []},
        ],
        within=[0],
    )
    b = _screened_study([_screened_row(3, -0.58, [4.6, 5.0, 4.9, 4.4], t, -0.4)])
    m = calibrated_map([a, b], labels=["a", "b"])
    assert [(r["study"], r["index"]) for r in m["rows"]] == [("a", 0), ("b", 3)]  # the row without a gait left out
    assert m["all"]["best_counts"] == {"-0.40": 1, "-0.20": 1}
    assert m["all"]["shift"]["min"] == pytest.approx(0.18) and m["all"]["shift"]["max"] == pytest.approx(0.25)
    # the best over the screened speed nearest the optimum: -0.4 for -0.45 (5.0 / 4.8), -0.6 for -0.58
    assert m["all"]["gain_over_optimum"]["max"] == pytest.approx(5.0 / 4.6 - 1)
    assert m["all"]["gain_over_none"]["min"] == pytest.approx(5.0 / 4.7 - 1)  # mild retraction helps
    assert m["within_tolerances"]["candidates"] == 1
    assert m["within_tolerances"]["gain_over_optimum"]["min"] == pytest.approx(5.0 / 4.8 - 1)
    ratio = m["all"]["threshold_ratios"]["long_step_after_step_up"]
    assert ratio["min"] == ratio["max"] == pytest.approx(0.24 / 0.33)
    with pytest.raises(ValueError, match="'c' has no calibrated screen"):
        calibrated_map([a, {"rows": []}], labels=["a", "c"])
    # the command reads saved studies and draws them
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "study.json").write_text(json.dumps(a))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "linsys.controller_study",
            "--map",
            str(tmp_path / "a" / "study.json"),
            "--figure",
            str(tmp_path / "map.png"),
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    assert "calibrated best at -0.20 (1)" in out.stdout and (tmp_path / "map.png").stat().st_size > 1000
    (tmp_path / "bad.json").write_text("{")
    out = subprocess.run(
        [sys.executable, "-m", "linsys.controller_study", "--map", str(tmp_path / "bad.json")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "not a readable study JSON" in out.stderr
    out = subprocess.run(
        [sys.executable, "-m", "linsys.controller_study", "--figure", str(tmp_path / "x.png")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "--figure draws a --map" in out.stderr
