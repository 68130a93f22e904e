"""The calibrated GSN: failure modes with thresholds from the nonlinear walker, a
norm that predicts the actual rejection once the push-off depends on the state, its exact
gradient and the validation command."""

import json
import math
import subprocess
import sys

import control
import numpy as np
import pytest
from scipy.stats import norm as gaussian

from linsys.calibrated_gsn import (
    DEFAULT_MODES,
    REALISTIC_MODES,
    NormUnreachable,
    NotCalibrated,
    calibrate,
    calibrated_norm,
    critical_floor_step,
    design_walker,
    failure_probability,
    mode_system,
    norm_from_channels,
    predict,
    single_disturbance_trial,
)
from linsys.optimize import calibrated_design_problem, optimize_design
from linsys.rejection import DEFAULT_CRITERION
from linsys.validate_gsn import parse_designs, validate
from symbolic.fixed_point import fixed_point


@pytest.fixture(scope="module")
def high_gain():
    """The design the paper's norm gets most wrong (1/GSN 74.8 mm, actual 14.8 mm)."""
    walker = design_walker(0.05, 2.37)
    return walker, fixed_point(walker)


def test_the_failure_probability_matches_the_rejections_completed_fraction():
    p = failure_probability(80, criterion="mean-fraction")
    assert p == pytest.approx(6.2753e-4, rel=1e-4)
    assert (1 - p) * (1 - (1 - p) ** 80) / (80 * p) == pytest.approx(0.975, abs=1e-12)


@pytest.mark.parametrize("passage", ["exceedance", "first"])
def test_one_mode_is_a_weighted_h2_norm_and_several_a_soft_maximum(passage):
    """Steps uncorrelated with the step before (rho 0): both passages are the exceedance."""
    p = failure_probability(80, criterion="mean-fraction")
    z = gaussian.isf(p)
    assert norm_from_channels([200.0], p, passage=passage).value == pytest.approx(z * 200.0 / 2, rel=1e-10)
    both = norm_from_channels([200.0, 150.0], p, passage=passage).value
    # above the largest mode alone, below twice the failure probability's worth (not an RSS)
    assert z * 200 / 2 < both < gaussian.isf(p / 2) * 200 / 2
    assert both < math.hypot(200.0, 150.0) * z / 2
    assert norm_from_channels([200.0, 1e-3], p, passage=passage).value == pytest.approx(z * 200 / 2, rel=1e-9)


@pytest.mark.parametrize("u, rho, before", [(2.0, 0.9, 2.0), (2.0, -0.5, 2.0), (3.2, 0.7, 3.2), (2.0, 0.6, 2.6)])
def test_a_first_passage_is_the_bivariate_normals(u, rho, before):
    from scipy.stats import multivariate_normal

    from linsys.calibrated_gsn import step_failure

    both = multivariate_normal([0.0, 0.0], [[1.0, rho], [rho, 1.0]]).cdf([-u, -before])
    expected = (gaussian.sf(u) - both) / gaussian.cdf(before)
    assert step_failure(u, rho, "first", before) == pytest.approx(expected, rel=1e-6)
    if before == u:
        assert step_failure(u, rho, "first") == pytest.approx(expected, rel=1e-6)
    assert step_failure(u, rho, "exceedance") == gaussian.sf(u)


def test_a_correlated_indicator_first_passes_less_often_than_it_exceeds():
    """An AR(1) indicator g_k = rho g_(k-1) + sqrt(1 - rho^2) w_k: the pair's first passage is
    the share of the steps short of the threshold that the next step passes, and a walker that
    restarts at 0 after each fall falls less often still (the pair conditions on one step of
    the history, not on all of it), but far less often than the exceedance says."""
    from linsys.calibrated_gsn import step_failure

    rho, u, n = 0.9, 2.0, 400_000
    w = np.random.default_rng(3).standard_normal(n)
    root = math.sqrt(1 - rho * rho)
    g = np.empty(n)
    g[0] = w[0]
    for k in range(1, n):
        g[k] = rho * g[k - 1] + root * w[k]
    short = g[:-1] <= u
    passed = float(np.sum(short & (g[1:] > u)) / np.sum(short))
    first = float(step_failure(u, rho, "first"))
    assert passed == pytest.approx(first, rel=0.05)  # 0.96 %: exact for the stationary pair
    x, falls = 0.0, 0
    for k in range(n):
        x = rho * x + root * w[k]
        if x > u:
            falls, x = falls + 1, 0.0
    assert 0.5 * first < falls / n < first < 0.5 * gaussian.sf(u)  # 0.64 %, 0.96 %, 2.28 %
    # the triple conditions on one more step: between the pair and the walk (0.83 %)
    two = float(step_failure(u, rho, "first-two", rho_two=rho * rho))
    triple = float(np.sum(short[1:] & short[:-1] & (g[2:] > u)) / np.sum(short[1:] & short[:-1]))
    assert two == pytest.approx(triple, rel=0.05)
    assert falls / n < two < 0.9 * first


def test_an_alternating_indicator_passes_every_other_step_and_the_triple_sees_it():
    """An AR(1) indicator with rho -0.9 alternates from step to step: an excursion passes the
    threshold every other step, each of which the pair counts as a new passage (it is as the
    exceedance), while the triple, conditioning on the two steps before, counts nearer one per
    excursion, as a walker that restarts after each fall does."""
    from linsys.calibrated_gsn import step_failure

    rho, u, n = -0.9, 2.0, 400_000
    w = np.random.default_rng(4).standard_normal(n)
    root = math.sqrt(1 - rho * rho)
    x, falls = 0.0, 0
    for k in range(n):
        x = rho * x + root * w[k]
        if x > u:
            falls, x = falls + 1, 0.0
    first = float(step_failure(u, rho, "first"))
    two = float(step_failure(u, rho, "first-two", rho_two=rho * rho))
    # the pair: two passes in a row all but never happen, so it is Phi(-u) / Phi(u), 2.33 %
    assert first == pytest.approx(gaussian.sf(u) / gaussian.cdf(u), rel=1e-6)
    assert falls / n < two < 0.6 * first  # 1.10 %, 1.32 %, 2.33 %


@pytest.mark.parametrize("u, rho, rho_two", [(0.5, -0.97, 0.9), (2.0, -0.9, 0.81), (3.0, 0.4, -0.5), (3.2, 0.99, 0.97)])
def test_the_two_step_passage_is_its_integral_and_its_derivatives_its_differences(u, rho, rho_two):
    """Against an adaptive quadrature of the same conditional integral (scipy's multivariate
    normal is too coarse this far out), and the partial derivatives against central differences."""
    from scipy.integrate import quad
    from scipy.special import owens_t

    from linsys.calibrated_gsn import two_step_passage

    s = math.sqrt(1 - rho * rho)
    c = (rho_two - rho * rho) / (s * s)
    slope = math.sqrt((1 - c) / (1 + c))
    joint = quad(
        lambda x: gaussian.pdf(x) * 2 * owens_t((u - rho * x) / s, slope), -np.inf, u, epsabs=1e-16, epsrel=1e-13
    )
    below = gaussian.cdf(u) - 2 * owens_t(u, math.sqrt((1 - rho) / (1 + rho)))
    q, *partials = two_step_passage(u, rho, rho_two)
    assert float(q) == pytest.approx(joint[0] / below, rel=1e-8)
    h = 1e-6
    for k, d in enumerate(np.eye(3)):
        plus = two_step_passage(*(np.array([u, rho, rho_two]) + h * d))[0]
        minus = two_step_passage(*(np.array([u, rho, rho_two]) - h * d))[0]
        assert float(partials[k]) == pytest.approx(float((plus - minus) / (2 * h)), rel=1e-5, abs=1e-9)
    with pytest.raises(ValueError, match="needs rho_two"):
        step_failure_without_lag_two(u, rho)


def step_failure_without_lag_two(u, rho):
    from linsys.calibrated_gsn import step_failure

    return step_failure(u, rho, "first-two")


def test_channel_norms_are_python_controls(high_gain):
    walker, fp = high_gain
    cal = calibrate(walker, fp)
    system = mode_system(walker, fp, cal.modes)
    ss = system.statespace(cal.thresholds)
    result = calibrated_norm(system, cal.thresholds)
    for i in range(len(cal.modes)):
        assert result.channel_norms[i] == pytest.approx(float(control.norm(ss[i, 0], p=2)), rel=1e-9)


def test_calibration_is_reproducible_and_brackets_the_fall(high_gain):
    walker, fp = high_gain
    first, second = calibrate(walker, fp), calibrate(walker, fp)
    assert np.array_equal(first.thresholds, second.thresholds)
    assert first.critical == second.critical
    down = first.critical["down"]["floor_step_m"]
    # the walker falls at the critical step-down and copes 2 um below it
    assert single_disturbance_trial(walker, fp.state, down)[1] is not None
    assert single_disturbance_trial(walker, fp.state, down - 2e-6)[1] is None
    # the threshold is the critical step times the indicator's peak linear response
    assert first.thresholds[0] == pytest.approx(abs(down) * first.peaks[0], rel=1e-12)
    # the forward (energy surplus) threshold: the push-off has long hit its lower bound
    # (E0 / gain = 0.42 E0 of kinetic-energy surplus) when the walker falls
    E0 = fp.step.output("push_off_energy")
    assert first.thresholds[0] > E0 / 2.37


def test_the_backward_threshold_is_the_margin_unless_step_ups_are_the_weaker_side(high_gain):
    walker, fp = high_gain
    cal = calibrate(walker, fp)
    margin = walker.energy(fp.state) - 1.0
    assert abs(cal.critical["up"]["floor_step_m"]) > cal.critical["down"]["floor_step_m"]
    assert cal.thresholds[1] >= margin - 1e-15  # the walker's own backward-fall test
    slow = design_walker(0.2, 2.0)  # falls from smaller step-ups than step-downs
    gait = fixed_point(slow)
    weak = calibrate(slow, gait)
    assert abs(weak.critical["up"]["floor_step_m"]) < weak.critical["down"]["floor_step_m"]
    assert weak.thresholds[1] == pytest.approx(abs(weak.critical["up"]["floor_step_m"]) * weak.peaks[1], rel=1e-12)
    assert weak.thresholds[1] < slow.energy(gait.state) - 1.0


def test_a_walker_that_never_falls_gets_an_infinite_threshold(high_gain):
    walker, fp = high_gain
    assert critical_floor_step(walker, fp.state, +1, largest=0.005)["floor_step_m"] is None


def test_a_mode_the_walker_cannot_show_is_refused_by_name():
    """The simple walker's energy indicators need its state and slope: on a walker with
    other steps the mode is refused, naming the mode and the walker's own modes."""

    class Other:
        name = "realistic"
        state_names = tuple("abcdef")

    class Gait:
        class step:
            index = {"next_state": slice(0, 6), "step_time": slice(6, 7), "impact_energy_loss": slice(7, 8)}

    with pytest.raises(NotCalibrated, match="'backward'.*simple walker's state.*short_step_after_step_down"):
        mode_system(Other(), Gait(), DEFAULT_MODES[1:])
    with pytest.raises(NotCalibrated, match="'forward'.*stance_rate"):
        mode_system(Other(), Gait(), DEFAULT_MODES[:1])


def test_the_realistic_walker_is_calibrated_on_its_forward_falls():
    """Without retraction the seven-link walker falls forward after a single floor step of
    about 5.6 mm down or 5.8 mm up, in the step after the disturbed one: its step-time
    thresholds are a third of T*, not the 20 % the paper assumes."""
    walker = design_walker(0.0, 0.0, model="realistic")
    fp = fixed_point(walker)
    cal = calibrate(walker, fp)
    assert [m.name for m in cal.modes] == [m.name for m in REALISTIC_MODES]
    for label, sign in (("down", 1), ("up", -1)):
        crit = cal.critical[label]
        h = crit["floor_step_m"]
        assert crit["fall_kind"] == "forward" and crit["fall_step"] == 1
        assert 0.004 < sign * h < 0.008
        # the located step is the edge: one resolution less and the walker copes
        assert single_disturbance_trial(walker, fp.state, h - 2e-6 * sign)[1] is None
        assert single_disturbance_trial(walker, fp.state, h)[1] is not None
    response = mode_system(walker, fp, cal.modes).impulse_response()
    for k, mode in enumerate(cal.modes):
        h = cal.critical["down" if mode.disturbance > 0 else "up"]["floor_step_m"]
        peak = np.max(mode.side * mode.disturbance * response[k])
        assert cal.thresholds[k] == pytest.approx(abs(h) * peak, rel=1e-12)
        assert 0.25 < cal.relative[k] < 0.4
    _, norm = predict(walker, fp, calibration=cal, criterion="per-step")
    assert 3.0 < norm.predicted_mm < 7.0


def test_the_calibrated_gradient_matches_central_differences(high_gain):
    walker, fp = high_gain
    cal = calibrate(walker, fp)
    problem = calibrated_design_problem(calibration=cal)
    h = 1e-5
    for x in (np.array([0.05, 2.0]), np.array([-0.2, 0.5])):
        e = problem.evaluate(x)
        fd = np.array(
            [
                (problem.evaluate(x + h * d).inverse_gsn_mm - problem.evaluate(x - h * d).inverse_gsn_mm) / (2 * h)
                for d in np.eye(2)
            ]
        )
        assert e.gradient == pytest.approx(fd, rel=1e-5, abs=1e-6)
    # and the value is the analysis chain's own
    assert problem.evaluate([0.05, 2.37]).inverse_gsn_mm == pytest.approx(
        predict(walker, fp, calibration=cal)[1].predicted_mm, rel=1e-5
    )


def test_the_optimizer_takes_the_calibrated_objective(high_gain):
    walker, fp = high_gain
    cal = calibrate(walker, fp)
    opt = optimize_design(
        None,
        ("retraction_speed", "push_off_gain"),
        start={"retraction_speed": 0.05, "push_off_gain": 2.37},
        objective="calibrated",
        calibration=cal,
        max_iterations=15,
    )
    assert opt.objective == "calibrated"
    assert opt.inverse_gsn_mm >= predict(walker, fp, calibration=cal)[1].predicted_mm - 1e-9


def test_the_calibrated_norm_predicts_where_the_papers_fails():
    """A small design set: retraction alone and state-dependent push-offs up to the GSN's optimum."""
    designs = ((-0.35, 0.0), (-0.2, -0.5), (0.05, 0.0), (0.0, 1.0), (0.05, 2.37), (0.1, 2.3))
    result = validate(designs, trials=60, bootstrap=50, tolerance_mm=0.05)
    assert result["designs_stable"] == len(designs)
    assert result["r2_calibrated"] >= 0.9
    assert result["r2_calibrated"] > result["r2_paper"]
    lo, hi = result["ratio_calibrated"]
    assert 0.7 <= lo and hi <= 1.4
    assert result["ratio_paper"][1] > 3  # 1/GSN at the high-gain designs
    assert {"model", "criterion", "designs", "r2_paper", "r2_calibrated"} <= set(result)
    assert set(result["designs"][0]) >= {
        "retraction_speed",
        "push_off_gain",
        "inverse_gsn_mm",
        "predicted_mm",
        "actual_rejection_mm",
        "ci_mm",
    }


def test_the_command(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "linsys.validate_gsn", "--model", "realistic", "--search", "3"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "--search explores the simple walker's design plane" in out.stderr
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "linsys.validate_gsn",
            "--designs=-0.35:0,-0.35:1",
            "--trials",
            "20",
            "--bootstrap",
            "20",
            "--tolerance",
            "0.1",
            "--passage",
            "first",
            "--json",
            "--figure",
            str(tmp_path / "v.png"),
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert [d["retraction_speed"] for d in result["designs"]] == [-0.35]  # -0.35:1 is unstable
    assert result["passage"] == "first"
    assert result["unstable"][0]["push_off_gain"] == 1.0
    assert (tmp_path / "v.png").exists()
    with pytest.raises(Exception):
        parse_designs("0.1")


def test_a_norm_no_floor_size_fails_often_enough_is_a_typed_error_not_an_infinite_prediction():
    p = failure_probability(80, criterion="per-step")
    # rho 0.9999: even the zero level is first passed in 0.45 % of the steps, less than p* = 2.5 %
    with pytest.raises(NormUnreachable, match=r"cannot fail as often as p\* = 0.025 at any size.*0\.9999"):
        norm_from_channels([150.0], p, [0.9999], "first")
    with pytest.raises(NormUnreachable, match="no mode's indicator responds"):
        norm_from_channels([0.0, 0.0], p)
    # the same channel, less persistent, has its finite norm
    assert math.isfinite(norm_from_channels([150.0], p, [0.99], "first").predicted_mm)


def test_default_modes_are_forward_and_backward():
    assert [m.name for m in DEFAULT_MODES] == ["forward", "backward"]


def test_the_optimize_command_maximizes_the_calibrated_prediction():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "linsys.optimize",
            "--objective",
            "calibrated",
            "--parameters",
            "retraction_speed,push_off_gain",
            "--start",
            "retraction_speed=0.05,push_off_gain=2.3",
            "--json",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    # on the ridge where the push-off cancels the first step, and an honest number there: the
    # project's per-step reading walks 23.5 mm at (0.0065, 2.355) (100 trials, seed 5)
    assert 2.2 < result["parameters"]["push_off_gain"] < 2.5
    assert 21.0 < result["predicted_mm"] < 27.0
    assert result["criterion"] == "per-step" and result["passage"] == "first-two"
    assert result["rounds"] and result["calibration"]["modes"][0]["name"] == "forward"


def test_the_failure_probability_of_each_criterion_meets_it_exactly():
    """p* per reading of the 97.5 %: a constant per-step fall probability p meets each criterion
    with equality (restarts: the share of steps; first falls: a trial's survival (1-p)^k)."""
    from linsys.calibrated_gsn import failure_probability

    n = 80
    assert failure_probability(n, criterion="per-step") == pytest.approx(0.025, rel=1e-15)
    p = failure_probability(n, criterion="median-trial")
    assert (1 - p) ** 78 == pytest.approx(0.5, rel=1e-12)
    p = failure_probability(n, criterion="all-trials")
    assert (1 - p) ** n == pytest.approx(0.975, rel=1e-12)
    p = failure_probability(n, criterion="mean-fraction")
    # the norm's default reading is the project's (linsys.rejection)
    assert failure_probability(n) == failure_probability(n, criterion=DEFAULT_CRITERION) == pytest.approx(0.025)
    # the mean completed fraction: sum over k of P(complete k steps) / N
    assert sum((1 - p) ** k for k in range(1, n + 1)) / n == pytest.approx(0.975, rel=1e-12)
    with pytest.raises(ValueError, match="criterion"):
        failure_probability(n, criterion="most-trials")


def _two_mode_system(a):
    from linsys.calibrated_gsn import REALISTIC_MODES, ModeSystem

    A = np.array([[a]])
    return ModeSystem(
        A, np.array([[1.0]]), np.array([[1.0], [-0.5]]), np.array([[0.3], [0.2]]), REALISTIC_MODES, np.ones(2)
    )


@pytest.mark.parametrize("criterion", ["per-step", "mean-fraction"])
def test_the_restart_transient_of_a_memoryless_walker_is_the_stationary_norm(criterion):
    from linsys.calibrated_gsn import calibrated_norm, restart_transient_prediction

    system = _two_mode_system(0.0)
    system = type(system)(system.A, system.B, 0 * system.C, system.D, system.modes, system.nominal)
    stationary = calibrated_norm(system, [1.0, 1.0], criterion=criterion).predicted_mm
    assert restart_transient_prediction(system, [1.0, 1.0], criterion=criterion) == pytest.approx(stationary, rel=1e-8)


def test_the_transient_builds_up_to_the_stationary_norms_and_raises_the_prediction():
    from linsys.calibrated_gsn import (
        calibrated_norm,
        channel_norms,
        restart_transient_prediction,
        transient_channel_norms,
    )

    system = _two_mode_system(0.9)
    norms = transient_channel_norms(*system.weighted([1.0, 1.0]), 400)
    assert np.allclose(norms[0], np.abs(system.D[:, 0]))  # the first step sees only the floor's own step
    assert np.all(np.diff(norms, axis=0) >= -1e-15)
    assert np.allclose(norms[-1], channel_norms(*system.weighted([1.0, 1.0])), rtol=1e-12)
    stationary = calibrated_norm(system, [1.0, 1.0], criterion="per-step", passage="first").predicted_mm
    assert restart_transient_prediction(system, [1.0, 1.0], passage="first") > 1.02 * stationary
    with pytest.raises(ValueError, match="not first-two"):
        restart_transient_prediction(system, [1.0, 1.0], passage="first-two")


def test_the_per_step_renewal_rate_matches_a_simulated_renewal():
    from linsys.calibrated_gsn import _reading

    hazards = np.linspace(0.0, 0.08, 80)
    rng = np.random.default_rng(3)
    runs, falls = 20000, 0
    for _ in range(runs):
        k = 0  # steps since the last (re)start
        for _step in range(80):
            if rng.random() < hazards[k]:
                falls += 1
                k = 0
            else:
                k += 1
    rate = falls / (runs * 80)
    assert abs(_reading(hazards, "per-step") - rate) < 4 * np.sqrt(rate / (runs * 80))


def test_indicator_tails_measure_the_walked_indicators_against_the_gaussian():
    from linsys.calibrated_gsn import calibrate, indicator_tails
    from linsys.rejection import evaluate_level, floor_normals
    from symbolic.models import build_walker

    walker = build_walker("simple", {"retraction_speed": -0.2, "push_off_gain": -0.5})
    gait = fixed_point(walker)
    calibration = calibrate(walker, gait)
    tails = {t["mode"]: t for t in indicator_tails(walker, gait, calibration, 3.8, trials=10, seed=5)}
    backward = tails["backward"]
    # the spread is the linear system's to within a fifth; its failing tail is far lighter
    assert backward["walked_std"] == pytest.approx(backward["linear_std"], rel=0.2)
    assert backward["walked_beyond"] < 0.5 * backward["gaussian_beyond"]
    # the step map's own trials fall as the per-step reading's walks do on this walker
    level = evaluate_level(walker, gait.state, 3.8, floor_normals(5, 10, 80), restart=True)
    assert backward["falls_per_step"] == pytest.approx(level.restart_falls.sum() / 800)


@pytest.mark.parametrize("passage", ["first-two", "first", "exceedance"])
def test_the_norms_gradient_under_every_passage_matches_central_differences(passage):
    """A two-state, two-mode system whose matrices move with one parameter: the gradient's
    correlation terms (first passages: one and two steps apart) and H2 terms against differences
    of the norm itself."""
    from linsys.calibrated_gsn import calibrated_norm_gradient, channel_norms, lag_correlations

    A0, A1 = np.array([[0.8, 0.1], [-0.2, 0.5]]), np.array([[0.05, -0.02], [0.03, 0.1]])
    B0, B1 = np.array([[1.0], [0.4]]), np.array([[0.1], [-0.2]])
    C0, C1 = np.array([[1.0, 0.5], [-0.3, 1.0]]), np.array([[0.2, 0.0], [0.1, -0.1]])
    D0, D1 = np.array([[0.3], [0.2]]), np.array([[0.05], [0.02]])
    p = failure_probability(80, criterion="per-step")

    def value(t):
        A, B, C, D = A0 + t * A1, B0 + t * B1, C0 + t * C1, D0 + t * D1
        rho, rho_two = lag_correlations(A, B, C, D), lag_correlations(A, B, C, D, lag=2)
        return norm_from_channels(channel_norms(A, B, C, D), p, rho, passage, rho_two).value

    result, grad = calibrated_norm_gradient(A0, B0, C0, D0, [(A1, B1, C1, D1)], p, passage)
    h = 1e-6
    assert result.value == pytest.approx(value(0.0), rel=1e-12)
    assert grad[0] == pytest.approx((value(h) - value(-h)) / (2 * h), rel=1e-6)
    assert result.correlations[0] > 0.5  # the correlation matters here: the passages differ
    for other in {"first-two", "first", "exceedance"} - {passage}:
        assert norm_from_channels(
            result.channel_norms, p, result.correlations, other, result.correlations_two
        ).value != pytest.approx(result.value, rel=1e-3)


def test_the_surrogate_separates_the_first_passage_from_the_maps_curvature():
    """(-0.2, gain -0.5) at 2.58 mm, the norm's (exceedance) prediction: the linear map with a
    fall at the first passage falls far less often than the exceedance's 2.5 %, and the map's
    curvature lowers it further (the walker itself: 0.49 %, docs/calibrated_gsn.md)."""
    from linsys.calibrated_gsn import design_walker, mode_system, step_map_expansion, surrogate_falls

    walker = design_walker(-0.2, -0.5)
    fp = fixed_point(walker)
    cal = calibrate(walker, fp)
    J, H = step_map_expansion(walker, fp, cal.modes)
    system, n = mode_system(walker, fp, cal.modes), len(fp.state)
    assert np.allclose(J[:n, :n], system.A, atol=1e-4) and np.allclose(J[n:, :n], system.C, atol=1e-4)
    assert np.allclose(J[:n, n:], system.B, rtol=1e-5) and np.allclose(J[n:, n:], system.D, rtol=1e-5)
    linear = surrogate_falls(walker, fp, cal, 2.58, order=1, steps=100_000)
    curved = surrogate_falls(walker, fp, cal, 2.58, order=2, steps=100_000)
    assert 0.004 < linear["falls_per_step"] < 0.015  # 0.83 %: the exceedance says 2.5 %
    assert 0.002 < curved["falls_per_step"] < 0.8 * linear["falls_per_step"]  # 0.51 %
    assert curved["falls_by_mode"]["backward"] > 10 * curved["falls_by_mode"]["forward"]
    with pytest.raises(ValueError, match="order must be 1 or 2"):
        surrogate_falls(walker, fp, cal, 2.58, order=3)
