"""Actual disturbance rejection on random floors and the execution layer under it."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from linsys.execution import ResultStore, Runner, SchedulerUnreachable, task_key
from linsys.rejection import (TARGET_FRACTION, actual_rejection, floor_normals, r_squared, rejection_sweep,
                              rejection_task)
from symbolic import SimpleWalker, fixed_point

SMALL = dict(steps=30, trials=16, tolerance_mm=0.05, bootstrap=200)


def test_common_random_numbers_do_not_depend_on_the_trial_count():
    assert np.array_equal(floor_normals(3, 5, 40)[4], floor_normals(3, 50, 40)[4])
    assert not np.array_equal(floor_normals(3, 5, 40)[4], floor_normals(4, 5, 40)[4])


def test_estimate_lies_where_the_mean_fraction_crosses_the_target():
    walker = SimpleWalker(retraction_speed=-0.35)
    est = actual_rejection(walker, fixed_point(walker).state, steps=40, trials=40, tolerance_mm=0.02,
                           bootstrap=300)
    above = est.sizes_mm[est.mean_fraction >= TARGET_FRACTION]
    below = est.sizes_mm[est.mean_fraction < TARGET_FRACTION]
    assert above.max() <= est.size_mm <= below.min()
    assert below.min() - above.max() <= 0.02 + 1e-12
    assert est.ci_mm[0] <= est.size_mm <= est.ci_mm[1]
    assert 1.0 < est.size_mm < 10.0
    with pytest.raises(ValueError, match="trials"):
        actual_rejection(walker, fixed_point(walker).state, trials=0)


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
    done = run_cli("--speeds", "-0.35,0.3", "--trials", "8", "--steps", "20", "--tolerance-mm", "0.1",
                   "--bootstrap", "50", "--out", str(tmp_path), "--workers", "0", "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert set(report) == {"model", "steps", "trials", "seed", "floor", "sweep", "r2"}
    rows = {r["retraction_speed"]: r for r in report["sweep"]}
    assert set(rows[-0.35]) >= {"retraction_speed", "actual_rejection_mm", "ci_mm", "inverse_gsn_mm",
                                "falls_at_estimate"}
    # numerical failures are counted apart from the falls
    assert set(rows[-0.35]["falls_at_estimate"]) == {"backward", "forward", "off_section", "numerical"}
    assert rows[-0.35]["actual_rejection_mm"] > 0 and rows[0.3]["stable"] is False
    assert (tmp_path / "fig19_rejection_simple.png").exists()


def test_cli_realistic_model(tmp_path):
    """The seven-link walker on random floors: a handful of short trials at one speed."""
    done = run_cli("--model", "realistic", "--speeds=-0.5", "--trials", "3", "--steps", "6", "--tolerance-mm",
                   "0.5", "--bootstrap", "20", "--out", str(tmp_path), "--workers", "0", "--json")
    assert done.returncode == 0, done.stderr
    row = json.loads(done.stdout)["sweep"][0]
    assert row["stable"] and 3.0 < row["inverse_gsn_mm"] < 4.5
    assert 1.0 < row["actual_rejection_mm"] < 10.0
    assert (tmp_path / "fig19_rejection_realistic.png").exists()


def test_the_default_steps_are_the_papers_and_fewer_are_reported_as_fewer(tmp_path):
    from linsys.commands import DEFAULT_STEPS

    assert DEFAULT_STEPS == {"simple": 80, "realistic": 80}
    done = run_cli("--speeds=-0.35", "--trials", "4", "--steps", "20", "--tolerance-mm", "0.2", "--bootstrap", "20",
                   "--out", str(tmp_path), "--workers", "0", "--no-figures")
    assert done.returncode == 0, done.stderr
    assert "4 trials of 20 steps (fewer than the paper's 80)" in done.stdout


@pytest.mark.parametrize("args, message", [
    (["--trials", "0"], "trials must be at least 1"),
    (["--steps", "-3"], "steps must be at least 1"),
    (["--scheduler", "tcp://127.0.0.1:9"], "no Dask scheduler answers"),
])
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
    assert levels[:, 0] == pytest.approx(-0.002 * z[:, 0])                # first foot starts at level 0
    assert levels[:, 5] == pytest.approx(0.002 * (z[:, 4] - z[:, 5]))     # step-down when the floor drops
    assert np.std(levels[:, 1:]) == pytest.approx(0.002 * np.sqrt(2), rel=0.03)
    with pytest.raises(ValueError, match="floor kind"):
        floor_heights(z, 0.002, "bumps")


def test_numerical_failures_are_counted_apart_from_falls():
    """A walker whose simulation fails on some floors: those trials count as NUMERICAL, not falls."""
    import numpy as np

    from linsys.rejection import evaluate_level
    from symbolic.walker import Fall, FallKind, Step

    class Failing:
        length_unit = 1.0

        def step(self, v, h):
            if h > 0.004:
                return Fall(FallKind.NUMERICAL, "no admissible set of contacts for this impact", 0.4)
            if h < -0.004:
                return Fall(FallKind.FORWARD, "the hip dropped below 0.3 m", 0.7)
            return Step(np.zeros(1), 1.0, 0.0, np.zeros(1), {})

    normals = np.array([[0.0, 3.0], [-3.0, 0.0], [0.0, 0.0], [3.0, 3.0]])
    level = evaluate_level(Failing(), np.zeros(1), 4.0, normals)     # sigma 2 mm: heights of +-6 mm
    assert level.falls == {"backward": 0, "forward": 1, "off_section": 0, "numerical": 2}
