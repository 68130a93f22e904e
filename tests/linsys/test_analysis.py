"""Step-to-step system, GSN, impulse responses and the paper's numbers for the simple walker."""

import json
import subprocess
import sys

import control
import numpy as np
import pytest

from linsys import (
    analyse_gait,
    gait_sensitivity_norm,
    linear_impulse_response,
    nonlinear_impulse_response,
    retraction_sweep,
    step_to_step_system,
)
from linsys.gait_sensitivity import UnstableGait, gsn_by_sum
from symbolic import SimpleWalker, fixed_point


@pytest.fixture(scope="module")
def sweep():
    speeds = np.round(np.arange(-1.0, 0.3 + 1e-9, 0.05), 10)
    return retraction_sweep(lambda s: SimpleWalker(retraction_speed=float(s)), speeds)


@pytest.mark.parametrize("speed", [-0.7, -0.35, 0.0, 0.1])
def test_h2_norm_equals_eq7_series(speed):
    walker = SimpleWalker(retraction_speed=speed)
    system = step_to_step_system(walker, fixed_point(walker))
    assert isinstance(system.statespace, control.StateSpace) and system.statespace.isdtime()
    assert gait_sensitivity_norm(system) == pytest.approx(gsn_by_sum(system), rel=1e-10)


def test_gsn_is_the_rms_of_the_weighted_impulse_response():
    walker = SimpleWalker(retraction_speed=-0.5)
    system = step_to_step_system(walker, fixed_point(walker))
    response = linear_impulse_response(system, steps=400, floor_step=1.0)
    weighted = response.step_time_deviation / (0.2 * system.step_time)
    assert np.sqrt(np.sum(weighted**2)) == pytest.approx(gait_sensitivity_norm(system), rel=1e-10)


def test_unstable_gait_has_no_finite_gsn():
    walker = SimpleWalker(retraction_speed=0.3)
    system = step_to_step_system(walker, fixed_point(walker))
    with pytest.raises(UnstableGait, match="spectral radius"):
        gait_sensitivity_norm(system)


def test_linear_response_predicts_a_small_nonlinear_step():
    """Eq. (6) is the derivative of the nonlinear response: they agree for a 0.01 mm step."""
    walker = SimpleWalker(retraction_speed=-0.3)
    fp = fixed_point(walker)
    system = step_to_step_system(walker, fp)
    lin = linear_impulse_response(system, steps=6, floor_step=1e-5)
    non = nonlinear_impulse_response(walker, fp, steps=6, floor_step=1e-5)
    assert non.fall is None
    scale = np.max(np.abs(lin.step_time_deviation))
    # the gap is second order: 8e-4 of the response at 0.01 mm, 8e-3 at 0.1 mm
    assert np.max(np.abs(non.step_time_deviation - lin.step_time_deviation)) < 2e-3 * scale


def test_fig14_shapes():
    """Totter-like oscillation at -0.6, near critical damping at -0.3, monotonic at 0."""

    def response(speed):
        return analyse_gait(SimpleWalker(retraction_speed=speed)).impulse_response.step_time_deviation

    fast, mild, none = response(-0.6), response(-0.3), response(0.0)
    assert np.all(np.sign(fast[1:5]) == [-1, 1, -1, 1])
    assert np.all(np.diff(none[1:]) > 0) and np.all(none[1:] < 0)
    assert np.sum(mild[2:] ** 2) < 0.1 * np.sum(none[2:] ** 2)


def test_paper_numbers(sweep):
    """Stable range -0.80 to 0.12 and optimum -0.35 (section III-B, V-B).

    Our lower edge is -0.844: see the README, "Differences from the paper"."""
    lo, hi = sweep.stable_range
    assert lo == pytest.approx(-0.80, abs=0.05)
    assert hi == pytest.approx(0.12, abs=0.01)
    assert sweep.optimal_speed == pytest.approx(-0.35, abs=0.03)
    assert 4.0 < sweep.max_inverse_gsn_mm < 5.5
    shares = [g.first_step_energy_share for g in sweep.gaits if g.stable]
    assert min(shares) == pytest.approx(0.85, abs=0.01) and max(shares) == pytest.approx(0.91, abs=0.01)


def test_floquet_modes(sweep):
    by_speed = dict(zip(np.round(sweep.speeds, 6), sweep.gaits))
    fast = by_speed[-0.6].floquet
    assert fast.dominant.name == "totter" and fast.dominant.multiplier.real < 0
    zero = by_speed[0.0].floquet
    assert zero.dominant.name == "speed" and zero.dominant.multiplier.real > 0
    totter_at_zero = min(zero.modes, key=lambda m: abs(m.multiplier))
    assert totter_at_zero.step_time_sensitivity is None  # a mode with no energy content
    mild = by_speed[-0.35].floquet
    for mode in mild.modes:
        assert -2 < mode.impact_sensitivity < 0  # "stable for -2 < dE_impact/dE_eig < 0"
        assert mode.step_time_sensitivity < 0  # more energy, shorter step
        assert mode.eigenvector[1] < 0  # drawn faster than nominal


def test_impact_sensitivity_tracks_the_multiplier(sweep):
    """Fig. 10: a multiplier of 0 goes with dE_impact/dE_eig = -1 (section III-C): for a speed
    mode, whose energy is all the impact changes, lambda = 1 + dE_impact/dE_eig."""
    checked = set()
    for speed, gait in zip(sweep.speeds, sweep.gaits):
        for mode in gait.floquet.modes if gait.stable else ():
            if mode.name == "speed":
                assert mode.impact_sensitivity is not None
                assert mode.multiplier.real == pytest.approx(1 + mode.impact_sensitivity, abs=1e-5)
                checked.add(float(speed))
    # every stable gait has its speed mode checked: 19 speeds from -0.80 to 0.10
    stable = {float(s) for s, g in zip(sweep.speeds, sweep.gaits) if g.stable}
    assert checked == stable and len(stable) == 19


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "linsys.gsn", *args], capture_output=True, text=True)


def test_cli_json_marks_unstable_speeds():
    done = run_cli("--json", "--no-figures", "--speeds", "-0.6,-0.3,0,0.5")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert set(report) >= {
        "model",
        "nominal",
        "sweep",
        "stable_range",
        "optimal_retraction_speed",
        "max_inverse_gsn_mm",
    }
    rows = {r["retraction_speed"]: r for r in report["sweep"]}
    assert rows[0.5]["stable"] is False and rows[0.5]["inverse_gsn_mm"] is None
    assert rows[-0.3]["stable"] is True and rows[-0.3]["inverse_gsn_mm"] > 4
    assert len(rows[-0.3]["floquet_multipliers"]) == 2 and len(rows[-0.3]["impulse_response"]) == 7
    assert report["nominal"]["step_time"] == pytest.approx(3.375)


def test_cli_passive_reports_both_gaits():
    report = json.loads(run_cli("--model", "passive", "--json").stdout)
    gaits = {g["gait"]: g for g in report["sweep"]}
    assert gaits["long-period"]["stable"] and not gaits["short-period"]["stable"]
    assert gaits["long-period"]["fixed_point"] == pytest.approx([0.20031090049483, -0.19983247291764], abs=1e-8)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--speeds", "abc"], "cannot read speeds"),
        (["--speeds", "0:-1:0.1"], "START <= STOP"),
        # the ranges are the walker's parameters' (SimpleWalkerParameters), shown as they say them
        (["--step-length", "2.5"], "step_length must lie in (0.0, 2.0), got 2.5"),
        (["--froude", "0"], "froude must lie in (0.0, inf), got 0.0"),
        (["--leg-length", "-1"], "leg_length must lie in [0.001, 1000.0], got -1.0"),
        (["--model", "seven-link"], "invalid choice"),
    ],
)
def test_cli_bad_input(args, message):
    done = run_cli(*args, "--no-figures")
    assert done.returncode == 2
    assert message in done.stderr


def test_sweep_on_a_local_cluster_equals_in_process():
    serial = json.loads(run_cli("--json", "--no-figures", "--speeds", "-0.9:0.2:0.1").stdout)
    parallel = json.loads(run_cli("--json", "--no-figures", "--speeds", "-0.9:0.2:0.1", "--workers", "2").stdout)
    assert serial == parallel


def test_cli_realistic_model(tmp_path):
    """The same table and JSON for the seven-link walker: five multipliers per speed (the four
    of the paper's count and one exact zero of the section before heel strike), the nominal
    gait of the paper, and Figs. 11 and 18."""
    done = run_cli("--model", "realistic", "--json", "--speeds", "-0.5,0", "--tolerance", "0.1", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["nominal"]["step_length"] == pytest.approx(0.54 * 0.62)
    assert report["nominal"]["step_time"] == pytest.approx(0.3348 / (0.16 * (9.81 * 0.62) ** 0.5), rel=1e-4)
    rows = {r["retraction_speed"]: r for r in report["sweep"]}
    assert all(r["stable"] and len(r["floquet_multipliers"]) == 5 for r in rows.values())
    assert rows[-0.5]["dominant_mode"] == "totter" and rows[0.0]["dominant_mode"] == "speed"
    assert 3.0 < report["max_inverse_gsn_mm"] < 4.5
    assert {p.name for p in tmp_path.glob("*.png")} == {
        "fig11_floquet_realistic.png",
        "fig18_inverse_gsn_realistic.png",
    }
    bad = run_cli("--model", "realistic", "--slope", "0.01", "--no-figures")
    assert bad.returncode != 0 and "--slope applies to the simple and passive models" in bad.stderr


def test_figures_command_writes_every_figure(tmp_path):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "linsys.figures",
            "--quick",
            "--model",
            "simple",
            "--out",
            str(tmp_path),
            "--workers",
            "0",
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    names = {p.name for p in tmp_path.glob("*.png")}
    assert {f"fig{n:02d}" for n in (7, 8, 9, 10, 14, 16, 17, 19)} <= {n[:5] for n in names}
