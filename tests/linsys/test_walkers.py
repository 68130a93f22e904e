"""Every walker a command accepts is a Walker and travels the same analysis functions, with
what to analyse passed beside it."""

import numpy as np
import pytest

from linsys.step_to_step import PAPER_SPEC, AnalysisSpec, Disturbance, Indicator
from linsys.sweep import analyse_gait, retraction_sweep
from symbolic.models import MODELS, WalkerAtSpeed, build_walker
from symbolic.simple_walker import SimpleWalkerParameters
from symbolic.walker import Fall, Step, Walker

#: a model's own parameters for this test: the realistic walker's gait designed at the optimum
PARAMETERS = {"realistic": {"retraction_speed": -0.5}}


@pytest.fixture(scope="module", params=sorted(MODELS))
def walker(request):
    return build_walker(request.param, PARAMETERS.get(request.param))


def test_the_registry_holds_every_walker_of_the_commands():
    assert set(MODELS) == {"simple", "passive", "spring", "realistic"}


def test_each_walker_is_a_walker_through_the_same_analysis(walker):
    assert isinstance(walker, Walker)
    assert walker.name in MODELS
    assert set(walker.disturbance_names) >= {"floor_height"}
    assert set(walker.indicator_names) == {"step_time", "step_length"}
    step = walker.step(walker.nominal_state, 0.0)
    assert isinstance(step, Step) and step.next_state.shape == (len(walker.state_names),)
    gait = analyse_gait(walker)
    assert gait.failure is None and gait.fixed_point.residual < 1e-8
    n = len(walker.state_names) - len(walker.disturbance_states)
    assert len(gait.floquet.multipliers) == n
    assert gait.system.A.shape == (len(walker.state_names),) * 2
    # the paper's norm, and a second indicator doubles the outputs beside the same walker
    both = analyse_gait(walker, spec=AnalysisSpec(indicators=(Indicator("step_time"), Indicator("step_length", 0.1))))
    assert both.system.C.shape[0] == 2 and both.system.C[0] == pytest.approx(gait.system.C[0])
    if gait.stable:
        assert both.inverse_gsn_mm < gait.inverse_gsn_mm
    assert not hasattr(walker, "gsn_disturbances") and not hasattr(walker, "gsn_indicators")


def test_a_fall_is_typed_for_every_walker(walker):
    v = walker.nominal_state.copy()
    v[len(v) // 2 if walker.name == "realistic" else 1] *= -1  # the stance leg turning backwards
    fall = walker.step(v, 0.0)
    assert isinstance(fall, Fall) and fall.fell


def test_the_spec_beside_the_walker_changes_the_norm_not_the_walker():
    make = WalkerAtSpeed(SimpleWalkerParameters())
    speeds = [-0.4, -0.3]
    paper = retraction_sweep(make, speeds, tol=0.05)
    impulse = retraction_sweep(make, speeds, tol=0.05, spec=AnalysisSpec(disturbances=(Disturbance("hip_impulse"),)))
    assert [g.system.disturbances for g in paper.gaits] == [PAPER_SPEC.disturbances] * 2
    assert [g.system.disturbances[0].name for g in impulse.gaits] == ["hip_impulse"] * 2
    # the same walkers and fixed points: only the input column differs
    for a, b in zip(paper.gaits, impulse.gaits):
        assert np.array_equal(a.fixed_point.state, b.fixed_point.state)
        assert np.array_equal(a.system.A, b.system.A)
        assert not np.allclose(a.system.B, b.system.B)


def test_a_spec_takes_only_disturbances_and_indicators():
    with pytest.raises(ValueError, match="Disturbances"):
        AnalysisSpec(disturbances=("floor_height",))
    with pytest.raises(ValueError, match="Indicators"):
        AnalysisSpec(indicators=())
