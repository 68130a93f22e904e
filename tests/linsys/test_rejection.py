"""Actual disturbance rejection on random floors and the execution layer under it."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from linsys.execution import ResultStore, Runner, SchedulerUnreachable, task_key
from linsys.gait_sensitivity import inverse_gsn_mm
from linsys.rejection import (
    CRITERIA,
    DEFAULT_CRITERION,
    TARGET_FRACTION,
    Level,
    _crossing,
    _met,
    actual_rejection,
    criterion_summary,
    evaluate_level,
    floor_normals,
    r_squared,
    rejection_sweep,
    rejection_task,
    walk_on,
)
from linsys.step_to_step import step_to_step_system
from symbolic import SimpleWalker, fixed_point
from symbolic.walker import Fall, FallKind, Walker

SMALL = dict(steps=30, trials=16, tolerance_mm=0.05, bootstrap=200)


def test_common_random_numbers_do_not_depend_on_the_trial_count():
    assert np.array_equal(floor_normals(3, 5, 40)[4], floor_normals(3, 50, 40)[4])
    assert not np.array_equal(floor_normals(3, 5, 40)[4], floor_normals(4, 5, 40)[4])


def test_estimate_lies_where_the_mean_fraction_crosses_the_target():
    walker = SimpleWalker(retraction_speed=-0.35)
    est = actual_rejection(
        walker,
        fixed_point(walker).state,
        steps=40,
        trials=40,
        tolerance_mm=0.02,
        bootstrap=300,
        criterion="mean-fraction",
    )
    above = est.sizes_mm[est.mean_fraction >= TARGET_FRACTION]
    below = est.sizes_mm[est.mean_fraction < TARGET_FRACTION]
    assert above.max() <= est.size_mm <= below.min()
    assert below.min() - above.max() <= 0.02 + 1e-12
    assert est.ci_mm[0] <= est.size_mm <= est.ci_mm[1]
    assert 1.0 < est.size_mm < 10.0
    with pytest.raises(ValueError, match="trials"):
        actual_rejection(walker, fixed_point(walker).state, trials=0)
    with pytest.raises(ValueError, match="'modal'"):
        actual_rejection(walker, fixed_point(walker).state, criterion="modal")


@pytest.mark.parametrize("criterion", list(CRITERIA))
def test_estimate_lies_where_the_mean_miss_crosses_the_target(criterion):
    walker = SimpleWalker(retraction_speed=-0.35)
    est = actual_rejection(
        walker, fixed_point(walker).state, steps=40, trials=40, tolerance_mm=0.02, bootstrap=300, criterion=criterion
    )
    target = float(CRITERIA[criterion])
    met, missed = est.sizes_mm[est.mean_miss <= target], est.sizes_mm[est.mean_miss > target]
    below, above = met[met <= est.size_mm].max(), missed[missed >= est.size_mm].min()
    assert above - below <= 0.02 + 1e-12
    assert not np.any(missed < below)  # the crossing found is the first one among the sizes
    assert est.ci_mm[0] <= est.size_mm <= est.ci_mm[1]
    assert 1.0 < est.size_mm < 10.0


def test_a_guess_that_meets_the_criterion_starts_the_bracket_and_half_of_it_is_not_walked():
    walker = SimpleWalker(retraction_speed=-0.35)
    start = fixed_point(walker).state
    options = dict(steps=40, trials=40, tolerance_mm=0.02, bootstrap=300, criterion="per-step")
    cache = {}
    low = actual_rejection(walker, start, guess_mm=2.0, cache=cache, **options)
    assert 1.0 not in cache and 2.0 in cache and low.size_mm > 4.0  # 2 and 4 mm met: the bracket [4, 8]
    # from a guess of 4 mm the bracket is the same, and so is everything the search finds in it
    high = actual_rejection(walker, start, guess_mm=4.0, **options)
    assert low.size_mm == high.size_mm and low.ci_mm == high.ci_mm


def test_the_intervals_lower_end_lies_above_the_smallest_size_walked():
    # median-trial at -0.64 over 60 trials spreads its resamples widely; its guess, 1/GSN
    # (3.83 mm), meets the criterion and is the smallest size the search itself walks
    walker = SimpleWalker(retraction_speed=-0.64)
    fp = fixed_point(walker)
    guess = inverse_gsn_mm(step_to_step_system(walker, fp))
    est = actual_rejection(
        walker, fp.state, steps=80, trials=60, guess_mm=guess, bootstrap=200, criterion="median-trial"
    )
    assert est.size_mm > guess
    assert est.sizes_mm.min() < guess  # a smaller size walked for the resamples that miss at the guess
    assert est.ci_mm[0] > est.sizes_mm.min()


def _level(completed, steps, restart_falls=None):
    completed = np.array(completed)
    return Level(completed, steps, {}, None if restart_falls is None else np.array(restart_falls), None)


def test_each_criterion_reads_the_trials_as_documented():
    # four trials of 80 steps: one complete, one falling at its last step, one at 77 (of 78 needed), one at 40
    level = _level([80, 79, 77, 40], 80, restart_falls=[0, 1, 2, 9])
    expect = {
        "mean-fraction": ([0, 1, 3, 40], 80),
        "per-step": ([0, 1, 2, 9], 80),
        "median-trial": ([0, 0, 1, 1], 1),
        "all-trials": ([0, 1, 1, 1], 1),
    }
    for criterion, (numerators, denominator) in expect.items():
        got, den = level.misses(criterion)
        assert list(got) == numerators and den == denominator, criterion
    with pytest.raises(ValueError, match="restart"):
        _level([80], 80).misses("per-step")
    with pytest.raises(ValueError, match="'modal'"):
        level.misses("modal")


def test_exactly_at_the_target_the_criterion_holds():
    # 160 steps: 4 falls are 2.5 % (met, compared in whole numbers), 5 are not
    assert _met(4, 2, 80, CRITERIA["per-step"]) and not _met(5, 2, 80, CRITERIA["per-step"])
    sizes = np.array([1.0, 2.0, 3.0])
    numerators = np.array([[0, 0], [4, 0], [5, 0]])
    assert _crossing(sizes, numerators, 80, CRITERIA["per-step"]) == (2.0, False)
    numerators = np.array([[0, 0], [2, 0], [6, 0]])  # 1.25 % then 3.75 %: through 2.5 % half way
    assert _crossing(sizes, numerators, 80, CRITERIA["per-step"]) == (pytest.approx(2.5), False)
    # no size misses: the largest size, flagged as a lower bound
    assert _crossing(sizes, np.zeros((3, 2), dtype=int), 80, CRITERIA["per-step"]) == (3.0, True)
    # the (upper) median of two trials: one of the two may miss, so the crossing is where both do
    assert _crossing(sizes, np.array([[0, 0], [1, 0], [1, 1]]), 1, CRITERIA["median-trial"]) == (2.0, False)


class _Ledge(Walker):
    """A walker on a 1-D state that falls forward at every step-down above 1, else walks on."""

    length_unit = 1.0

    def step(self, v, h):
        if h > 1:
            return Fall(FallKind.FORWARD, "ledge", 0.0)
        return type("Done", (), {"fell": False, "next_state": v + 1})()


def test_a_walk_on_restarts_after_each_fall_at_the_next_step():
    heights = np.array([0, 2, 0, 0, 2, 2, 0, 2])
    first, kinds = walk_on(_Ledge(), 0, heights)
    assert first == 1 and kinds == ["forward"] * 4
    assert walk_on(_Ledge(), 0, np.zeros(5)) == (5, [])
    assert walk_on(_Ledge(), 0, np.array([0, 0, 0, 2])) == (3, ["forward"])


def test_the_criteria_are_ordered_at_every_size():
    """Per trial: falls with restarts <= steps missed after the first fall <= steps x (fell at all)."""
    walker = SimpleWalker(retraction_speed=-0.35)
    start = fixed_point(walker).state
    normals = floor_normals(0, 30, 40)
    for size in (3.0, 5.0, 8.0):
        level = evaluate_level(walker, start, size, normals, restart=True)
        plain = evaluate_level(walker, start, size, normals)
        assert np.array_equal(level.completed, plain.completed) and level.falls == plain.falls
        per_step, mean, every = (level.misses(c)[0] for c in ("per-step", "mean-fraction", "all-trials"))
        assert np.all(per_step <= mean) and np.all(mean <= 40 * every)
        assert np.all((per_step > 0) == (every > 0))
        assert sum(level.restart_kinds.values()) == per_step.sum()
    assert per_step.sum() > 0  # the largest size makes the walker fall


@pytest.mark.parametrize("trials, steps", [(2, 5), (3, 6), (1, 19)])
@pytest.mark.parametrize("criterion", list(CRITERIA))
def test_few_trial_steps_do_not_echo_the_guess(criterion, trials, steps):
    """When one miss already exceeds the target, "no miss at all" must meet it: the estimate is
    where the first miss appears, not the 1/GSN guess the search started from."""
    walker = SimpleWalker(retraction_speed=-0.3)
    start, guess = fixed_point(walker).state, 4.62385445771189
    est = actual_rejection(
        walker, start, trials=trials, steps=steps, tolerance_mm=0.01, guess_mm=guess, bootstrap=200, criterion=criterion
    )
    target = float(CRITERIA[criterion])
    met = est.sizes_mm[est.mean_miss <= target]
    missed = est.sizes_mm[est.mean_miss > target]
    below, above = met[met <= est.size_mm].max(), missed[missed >= est.size_mm].min()
    assert above - below <= 0.01 + 1e-12
    assert est.mean_miss[est.sizes_mm == above][0] > 0  # a fall was seen just past the estimate
    if criterion != "median-trial":  # one miss exceeds 2.5 % here: none allowed
        assert est.mean_miss[est.sizes_mm == below][0] == 0
    assert abs(est.size_mm - guess) > 0.5  # these trials survive 1/GSN
    assert est.ci_mm[0] <= est.size_mm <= est.ci_mm[1]


def test_compared_criteria_equal_their_own_runs():
    task = {"model": "simple", "parameters": {"retraction_speed": -0.35}, "seed": 0, **SMALL}
    compared = rejection_task({**task, "compare": True})
    assert set(compared["criteria"]) == set(CRITERIA)
    for criterion in CRITERIA:
        alone = rejection_task({**task, "criterion": criterion})
        assert alone["criterion"] == criterion
        assert compared["criteria"][criterion]["actual_rejection_mm"] == alone["actual_rejection_mm"]
        assert compared["criteria"][criterion]["ci_mm"] == alone["ci_mm"]
    got = {c: compared["criteria"][c]["actual_rejection_mm"] for c in CRITERIA}
    # per-step allows a fall in 40 steps, the median trial half the trials falling: both above the others
    assert min(got["per-step"], got["median-trial"]) > max(got["mean-fraction"], got["all-trials"])
    rows = [
        dict(
            compared,
            criterion="mean-fraction",
            inverse_gsn_mm=x,
            actual_rejection_mm=2 * x,
            criteria={c: {"actual_rejection_mm": 3 * x + (x == 2)} for c in CRITERIA},
        )
        for x in (1.0, 2.0, 3.0)
    ]
    summary = criterion_summary(rows, "per-step")
    assert summary["ratio_min"] == pytest.approx(3.0) and summary["ratio_max"] == pytest.approx(3.5)
    assert summary["best_mm"] == pytest.approx(9.0) and 0.9 < summary["r2"] < 1


def test_unstable_speed_is_marked_not_computed():
    row = rejection_task({"model": "simple", "parameters": {"retraction_speed": 0.3}, "seed": 0, **SMALL})
    assert row["stable"] is False and row["actual_rejection_mm"] is None and row["inverse_gsn_mm"] is None


def test_results_are_identical_in_process_and_on_a_cluster():
    speeds = [-0.5, -0.2, 0.25]
    serial = rejection_sweep("simple", {}, speeds, seed=5, **SMALL)
    with Runner(workers=2) as runner:
        parallel = rejection_sweep("simple", {}, speeds, seed=5, runner=runner, **SMALL)
    assert json.dumps(serial, sort_keys=True) == json.dumps(parallel, sort_keys=True)


def _fail(_):
    raise AssertionError("a finished task was computed again")


def test_a_rerun_reads_finished_results(tmp_path):
    store = ResultStore(tmp_path)
    keys = [task_key("square", x) for x in range(4)]
    first = Runner().map(lambda x: {"value": x * x}, range(4), store=store, keys=keys)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{k}.json" for k in keys)
    again = Runner().map(_fail, range(4), store=store, keys=keys)
    assert again == first


def _die_once(marker):
    if not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)  # the worker process dies mid-task
    return "survived"


def test_a_task_whose_worker_dies_is_retried(tmp_path):
    with Runner(workers=1) as runner:
        assert runner.map(_die_once, [str(tmp_path / "marker")]) == ["survived"]


def test_r_squared():
    rows = [{"inverse_gsn_mm": x, "actual_rejection_mm": 2 * x + 1} for x in (1.0, 2.0, 3.0, 4.0)]
    assert r_squared(rows) == pytest.approx(1.0)
    rows[1]["actual_rejection_mm"] = 4.0
    assert 0 < r_squared(rows) < 1


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "linsys.rejection", *args], capture_output=True, text=True)


def test_cli_json(tmp_path):
    done = run_cli(
        "--speeds",
        "-0.35,0.3",
        "--trials",
        "8",
        "--steps",
        "20",
        "--tolerance-mm",
        "0.1",
        "--bootstrap",
        "50",
        "--out",
        str(tmp_path),
        "--workers",
        "0",
        "--json",
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert set(report) == {"model", "parameters", "steps", "trials", "seed", "floor", "criterion", "sweep", "r2"}
    assert report["criterion"] == DEFAULT_CRITERION == "per-step"
    assert report["parameters"] == {"step_length": 0.54, "froude": 0.16, "leg_length": 1.0}  # the defaults
    rows = {r["retraction_speed"]: r for r in report["sweep"]}
    assert set(rows[-0.35]) >= {
        "retraction_speed",
        "actual_rejection_mm",
        "ci_mm",
        "inverse_gsn_mm",
        "falls_at_estimate",
        "falls_past_estimate",
    }
    # numerical failures are counted apart from the falls
    assert set(rows[-0.35]["falls_at_estimate"]) == {"backward", "forward", "off_section", "numerical"}
    assert rows[-0.35]["actual_rejection_mm"] > 0 and rows[0.3]["stable"] is False
    past = rows[-0.35]["falls_past_estimate"]
    assert set(past) == {"backward", "forward", "off_section", "numerical"} and sum(past.values()) >= 1
    assert (tmp_path / "fig19_rejection_simple.png").exists()


def test_cli_realistic_model(tmp_path):
    """The seven-link walker on random floors: a handful of short trials at one speed."""
    done = run_cli(
        "--model",
        "realistic",
        "--speeds=-0.5",
        "--trials",
        "3",
        "--steps",
        "6",
        "--tolerance-mm",
        "0.5",
        "--bootstrap",
        "20",
        "--out",
        str(tmp_path),
        "--workers",
        "0",
        "--json",
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    # the settings that say which walker was walked (a friction coefficient would be among them)
    assert report["parameters"] == {"step_length": 0.54, "froude": 0.16, "dt": 0.004}
    row = report["sweep"][0]
    assert row["stable"] and 3.0 < row["inverse_gsn_mm"] < 4.5
    assert 1.0 < row["actual_rejection_mm"] < 10.0
    # 18 trial-steps: one fall already misses 97.5 %, so the estimate sits between no fall and the first
    assert sum(row["falls_at_estimate"].values()) == 0 and sum(row["falls_past_estimate"].values()) >= 1
    assert (tmp_path / "fig19_rejection_realistic.png").exists()


def test_the_default_steps_are_the_papers_and_fewer_are_reported_as_fewer(tmp_path):
    from linsys.rejection import DEFAULT_STEPS

    assert DEFAULT_STEPS == {"simple": 80, "realistic": 80}
    done = run_cli(
        "--speeds=-0.35",
        "--trials",
        "4",
        "--steps",
        "20",
        "--tolerance-mm",
        "0.2",
        "--bootstrap",
        "20",
        "--out",
        str(tmp_path),
        "--workers",
        "0",
        "--no-figures",
    )
    assert done.returncode == 0, done.stderr
    assert "4 trials of 20 steps (fewer than the paper's 80)" in done.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--trials", "0"], "trials must be at least 1"),
        (["--steps", "-3"], "steps must be at least 1"),
        (["--scheduler", "tcp://127.0.0.1:9"], "no Dask scheduler answers"),
        (["--criterion", "modal"], "invalid choice: 'modal'"),
    ],
)
def test_cli_bad_input(args, message, tmp_path):
    done = run_cli(*args, "--speeds", "-0.3", "--out", str(tmp_path), "--no-figures")
    assert done.returncode != 0
    assert message in done.stderr


def test_unreachable_scheduler_in_the_api():
    with pytest.raises(SchedulerUnreachable, match="127.0.0.1:9"):
        Runner(scheduler="tcp://127.0.0.1:9").map(abs, [1])


def test_floor_readings():
    from symbolic.floor import floor_heights

    z = floor_normals(1, 400, 80)
    diffs = floor_heights(z, 0.002, "differences")
    levels = floor_heights(z, 0.002, "levels")
    assert np.array_equal(diffs, 0.002 * z)
    assert levels[:, 0] == pytest.approx(-0.002 * z[:, 0])  # first foot starts at level 0
    assert levels[:, 5] == pytest.approx(0.002 * (z[:, 4] - z[:, 5]))  # step-down when the floor drops
    assert np.std(levels[:, 1:]) == pytest.approx(0.002 * np.sqrt(2), rel=0.03)
    with pytest.raises(ValueError, match="floor kind"):
        floor_heights(z, 0.002, "bumps")


def test_numerical_failures_are_counted_apart_from_falls():
    """A walker whose simulation fails on some floors: those trials count as NUMERICAL, not falls."""
    import numpy as np

    from linsys.rejection import evaluate_level
    from symbolic.walker import Fall, FallKind, Step, Walker

    class Failing(Walker):
        length_unit = 1.0

        def step(self, v, h):
            if h > 0.004:
                return Fall(FallKind.NUMERICAL, "no admissible set of contacts for this impact", 0.4)
            if h < -0.004:
                return Fall(FallKind.FORWARD, "the hip dropped below 0.3 m", 0.7)
            return Step(np.zeros(1), 1.0, 0.0, np.zeros(1), {})

    normals = np.array([[0.0, 3.0], [-3.0, 0.0], [0.0, 0.0], [3.0, 3.0]])
    level = evaluate_level(Failing(), np.zeros(1), 4.0, normals)  # sigma 2 mm: heights of +-6 mm
    assert level.falls == {"backward": 0, "forward": 1, "off_section": 0, "numerical": 2}
