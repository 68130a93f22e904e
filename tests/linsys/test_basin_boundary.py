"""The saddle gaits beside the simple walker's gait, and the fold at the stable range's slow end."""

import numpy as np
import pytest

from linsys.basin_boundary import SaddleNotFound, analyse_speed, saddle_gait
from symbolic import SimpleWalker, fixed_point
from symbolic.walker import Fall


@pytest.fixture(scope="module")
def gaits():
    out = {}
    for speed in (0.1, 0.12):
        walker = SimpleWalker(retraction_speed=speed)
        out[speed] = walker, fixed_point(walker)
    return out


def test_the_step_up_side_ends_at_a_saddle_gait(gaits):
    walker, gait = gaits[0.1]
    saddle = saddle_gait(walker, gait, "up")
    # a periodic gait of the step map: one step returns to it
    step = walker.step(saddle.state, 0.0)
    assert not isinstance(step, Fall)
    assert np.max(np.abs(step.next_state - saddle.state)) < 1e-9
    assert saddle.critical_floor_step_m < 0 and saddle.fall_kind == "backward"
    # one multiplier outside the unit circle, the stable gait's all inside
    assert abs(saddle.unstable_multiplier) > 1.03
    assert np.all(np.abs(saddle.multipliers[1:]) < 1)
    assert abs(saddle.step_time - step.step_time) < 1e-12
    assert saddle.step_time > gait.step.step_time  # the slower gait of the two
    assert saddle.escape_steps > 10  # near a saddle with multiplier ~1.07 the fall takes long


def test_the_saddle_and_the_gait_merge_towards_the_slow_edge(gaits):
    far, near = (saddle_gait(*gaits[s], "up") for s in (0.1, 0.12))
    assert near.distance < far.distance / 4
    assert 1 < abs(near.unstable_multiplier) < abs(far.unstable_multiplier)
    stable = [np.max(np.abs(np.linalg.eigvals(gaits[s][1].jacobian))) for s in (0.1, 0.12)]
    assert stable[0] < stable[1] < 1


def test_a_side_without_a_lingering_trial_is_a_typed_result():
    out = analyse_speed("simple", 0.0, ("up", "down"))
    assert "falls at once" in out["saddles"]["up"]["failure"]
    assert out["saddles"]["down"]["multipliers"][0][0] > 1


@pytest.mark.parametrize("side, overshoot, message", [("sideways", 5e-4, "unknown side"), ("up", 0.0, "overshoot")])
def test_bad_input_is_named(gaits, side, overshoot, message):
    walker, gait = gaits[0.1]
    with pytest.raises(ValueError, match=message):
        saddle_gait(walker, gait, side, overshoot=overshoot)


def test_no_saddle_is_not_found_silently(gaits):
    walker, gait = gaits[0.1]
    with pytest.raises(SaddleNotFound, match="survives"):
        saddle_gait(walker, gait, "up", largest=1e-4)


def test_fall_intervals_count_the_per_step_readings_falls(gaits):
    from linsys.basin_boundary import fall_intervals
    from linsys.rejection import evaluate_level, floor_normals

    walker, gait = gaits[0.1]
    out = fall_intervals(walker, gait.state, 3.0, trials=5, steps=80)
    level = evaluate_level(walker, gait.state, 3.0, floor_normals(0, 5, 80), restart=True)
    assert len(out["intervals"]) == int(level.restart_falls.sum()) > 0
    assert out["falls_per_step"] == pytest.approx(level.restart_falls.sum() / 400)
    # a fall past the basin's edge takes steps: near this saddle (multiplier 1.07) none comes at once
    assert min(out["intervals"]) >= 3


@pytest.mark.parametrize(
    "size, trials, message",
    [(0.0, 5, "size_mm"), (float("nan"), 5, "size_mm"), (3.0, 0, "trials"), (3.0, 2.5, "trials")],
)
def test_fall_intervals_name_their_bad_input(gaits, size, trials, message):
    from linsys.basin_boundary import fall_intervals

    walker, gait = gaits[0.1]
    with pytest.raises(ValueError, match=message):
        fall_intervals(walker, gait.state, size, trials=trials)
