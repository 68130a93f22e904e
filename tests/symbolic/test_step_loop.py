"""The compiled time-stepping loop (symbolic/c/step_loop.c) and the compiled events around it
(symbolic/c/mechanics_run.c) against the Python loop they replace.

The stored values are the Python loop's (the designed walker at its default retraction speed
and time step), so that both loops are held to the same numbers, not only to each other. They
were first computed before the compiled loop existed, with OpenBLAS's SkylakeX kernels; these
are the Haswell kernels' that tests/conftest.py asks for (which differ from those by up to
4.2e-10 in the next state or the step time, test_another_blas_kernel_changes_a_step_only_by_rounding),
with each event located on the part of it that turned negative (which moved them by up to
2.6e-10: a release's margin located on the smallest of its parts chased a kink to 1e-12 s), and
each event located by symbolic.roots.event_root (which moved them by up to 1.8e-10, as far as
the 1e-12 s of the event tolerance reach: locating to 1e-14 s instead moves either search's
steps by up to 2.0e-10), and with the bias in d'Alembert's form and the mass matrix factorized
leaves first (symbolic.multibody: the same equations, which moved them by up to 1.3e-10 in the
state and 8e-11 s in the step time, where one call of the compiled step moves q and qd by
1.7e-14), and with the constraint algebra in Delassus form (symbolic.seven_link.Delassus: one
call moves q and qd by 3e-14; the designed push-off torque, solved to a residual of 1e-9, moved
by 3.1e-10 N m, and with it these values by up to 1.0e-10 in the state and 6e-11 s in the step
time)."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from symbolic import fixed_point, seven_link
from symbolic.realistic_walker import RealisticWalker, designed_walker
from symbolic.seven_link import END_GAPS, END_Q, Affine, Witness
from symbolic.walker import Fall, FallKind

NOMINAL = [
    0.3217090498262509,
    -0.5585447974556546,
    -1.0494050343883583,
    0.32564197315093524,
    -1.08282558923066,
    1.2160503374516463e-20,
]
#: (coordinate, sign of a 1e-3 change, or None for the floor height [m]) -> (next state, step time)
STORED = {
    (None, 0.0): (
        [0.3217090498193545, -0.55854479744028, -1.0494050345563728, 0.32564197338109646, -1.0828255893014735, 0.0],
        0.8484673176364954,
    ),
    (0, 1.0): (
        [0.32174800721803853, -0.5586279976654998, -1.0510195478100601, 0.3261619955277737, -1.0847020392225528, 0.0],
        0.8482374816347049,
    ),
    (1, -1.0): (
        [0.32107314601498343, -0.5571600859808838, -1.0437643756445198, 0.32346709368702453, -1.075821024263491, 0.0],
        0.852582293323811,
    ),
    (3, 1.0): (
        [0.32152080668108585, -0.5581344003390459, -1.0479395442807933, 0.32508228854126364, -1.081038019425559, 0.0],
        0.8496895874896528,
    ),
    (5, -1.0): (
        [0.3170494815401918, -0.5483605809933276, -1.0157867997843464, 0.317270404443034, -1.039396726848062, 0.0],
        0.8791991655315384,
    ),
    (None, 0.005): (
        [0.30276554490176916, -0.5528374154857916, -1.0875517007201585, 0.3186834180777318, -1.1155611611422769, 0.005],
        0.8662073746571255,
    ),
    (None, -0.005): (
        [0.3404493146398292, -0.5645657569128342, -1.0201406198736453, 0.3403056208703201, -1.0568614395073723, -0.005],
        0.8303395419306221,
    ),
}
#: floor heights of a first and a second step [m, step-down positive] -> the fall's kind and time:
#: the hip at FALL_HIP_HEIGHT (0.5 m; at 0.3 m, the rule before, the same kinds came 0.15 s later,
#: at 0.7243702148361981, 1.1226123697716948 and 1.4335800556805658 s)
FALLS = {
    (0.03, 0.0): (FallKind.FORWARD, 0.5729251774731272),  # a 30 mm step-down
    (-0.02, 0.0): (FallKind.BACKWARD, 0.9751921360971296),  # a 20 mm step-up
    (-0.05, None): (FallKind.FORWARD, 1.2781162249177378),  # a 50 mm step-up, within the step
}


@pytest.fixture(scope="module")
def walker():
    # the generic step, and no set asked for: the specialized steps have a test of their own
    # (test_the_nominal_gaits_own_steps_give_the_generic_steps_numbers_bit_for_bit)
    saved = seven_link.GENERIC_STEP, seven_link.SPECIALIZE_AFTER
    seven_link.GENERIC_STEP, seven_link.SPECIALIZE_AFTER = True, 0
    try:
        yield designed_walker()
    finally:
        seven_link.GENERIC_STEP, seven_link.SPECIALIZE_AFTER = saved


def _step(walker, python_loop, v, floor_height=0.0):
    seven_link.PYTHON_LOOP = python_loop
    try:
        return walker.step(v, floor_height=floor_height)
    finally:
        seven_link.PYTHON_LOOP = False


def _perturbed(key):
    v = np.array(NOMINAL)
    coordinate, change = key
    if coordinate is None:
        return v, change
    v[coordinate] += change * 1e-3
    return v, 0.0


def test_the_mechanics_runs_the_compiled_loop(walker):
    # without it every comparison below would compare the Python loop with itself
    assert walker.mechanics._run is not None and walker.mechanics._until is not None


def _walk(walker, python_events, v, floor_height=0.0):
    seven_link.PYTHON_EVENTS = python_events
    try:
        return walker.walk_step(*walker.section_state(v), floor_height=floor_height)
    finally:
        seven_link.PYTHON_EVENTS = False


def test_the_compiled_steps_events_decode_when_read(walker):
    """The whole step in C hands its events over undecoded (an EventLog): its length without
    decoding, then the same tuple as the Python phases' events, by index, in a loop and
    pickled (a Dask worker's result)."""
    import pickle

    in_c = walker.walk_step(*walker.section_state(np.array(NOMINAL)))
    seven_link.PYTHON_PHASES = True
    try:
        in_python = walker.walk_step(*walker.section_state(np.array(NOMINAL)))
    finally:
        seven_link.PYTHON_PHASES = False
    events = in_c.events
    assert isinstance(events, seven_link.EventLog) and isinstance(in_python.events, tuple)
    assert len(events) == len(in_python.events) >= 15 and events._events is None  # not decoded yet
    assert events[0] == in_python.events[0] and events[-1] == in_python.events[-1]
    assert events == in_python.events and in_python.events == events and list(events) == list(in_python.events)
    assert pickle.loads(pickle.dumps(events)) == in_python.events
    assert repr(events) == repr(in_python.events) and hash(events) == hash(in_python.events)


@pytest.mark.parametrize("key", list(STORED) + [(2, 1.0), (4, -1.0)], ids=str)
def test_events_in_c_are_the_python_events_bit_for_bit(walker, key):
    """Each phase in one C call (mechanics_run.c: releases, contacts, impacts on numpy's own
    BLAS and LAPACK, the stop and landing rules) against the same compiled time steps with
    every event handled in Python: the same events at the same times, the same state."""
    if seven_link._numpy_lapack() is None:
        pytest.skip("numpy is not built on scipy-openblas: the compiled impacts agree to rounding only")
    in_c, in_python = (_walk(walker, flag, *_perturbed(key)) for flag in (False, True))
    assert len(in_c.events) >= 15 and in_c.events == in_python.events
    assert np.array_equal(in_c.q, in_python.q) and np.array_equal(in_c.qd, in_python.qd)
    assert in_c.step_time == in_python.step_time and in_c.active == in_python.active


def test_the_whole_step_in_c_is_the_python_step_bit_for_bit(walker, monkeypatch):
    """walk_step.c (the heel strike, the push-off, the swing's plan, its phases with the swing
    foot's change of floor, the fall tests and the relabelling in one C call) against
    RealisticWalker.walk_step's Python phases on the same C runs: random states and floors about
    the nominal gait, steps and falls of every kind, the same numbers, events, contacts, fall
    reasons and times."""
    if seven_link._numpy_lapack() is None:
        pytest.skip("numpy is not built on scipy-openblas: the steps run in Python")
    m = walker.mechanics
    calls = []
    walk = m._walk
    monkeypatch.setattr(m, "_walk", lambda *a: calls.append(1) or walk(*a))
    rng = np.random.default_rng(11)
    scale = np.array([0.02, 0.02, 0.1, 0.1, 0.1, 0.0])
    seen = set()
    for k in range(48):
        v, h = np.array(NOMINAL) + rng.normal(size=6) * scale * (k % 4), rng.normal() * 0.01 * (k % 3)
        try:
            start = walker.section_state(v)
        except ValueError:  # legs too far apart for both feet to reach their floors
            continue
        m.forget_views()  # a view is decided at the first state a set is met in: both from none
        in_c = walker.walk_step(*start, floor_height=h)
        with monkeypatch.context() as python:
            python.setattr(seven_link, "PYTHON_PHASES", True)
            m.forget_views()
            in_python = walker.walk_step(*start, floor_height=h)
        if isinstance(in_python, Fall):
            seen.add(in_python.kind)
            assert in_c == in_python
            continue
        seen.add("step")
        assert in_c.events == in_python.events and len(in_c.events) >= 15
        assert np.array_equal(in_c.q, in_python.q) and np.array_equal(in_c.qd, in_python.qd)
        assert np.array_equal(in_c.anchors, in_python.anchors)
        assert (in_c.active, in_c.pending) == (in_python.active, in_python.pending)
        for name in ("step_time", "step_length", "interleg_angle", "heel_strike_loss"):
            assert getattr(in_c, name) == getattr(in_python, name)
    assert len(calls) >= 40
    assert {"step", FallKind.FORWARD, FallKind.BACKWARD} <= seen


@pytest.mark.parametrize("room", [None, 16], ids=["its list", "a short list"])
def test_a_walk_in_one_c_call_falls_where_a_call_a_step_falls(walker, monkeypatch, room):
    """RealisticWalker.walk walks a floor's steps in one call of walk_step.c's loop: the same
    falls, at the same steps, of the same kinds and times to the bit, as a C call a step. On a
    short event list most steps outgrow it: each is put back as it started, walked phase by
    phase, and the loop goes on after it."""
    if seven_link._numpy_lapack() is None:
        pytest.skip("numpy is not built on scipy-openblas: the steps run in Python")
    from linsys.rejection import falls_on, floor_normals, trial_heights

    start = fixed_point(walker).state
    floors = trial_heights(walker, 6.0, floor_normals(0, 6, 30))

    def falls():
        walker.mechanics.forget_views()
        return [[(n, f.kind, f.time, f.reason) for n, f in falls_on(walker, start, h)] for h in floors]

    loops = []
    loop = walker.mechanics.walk_steps_in_c
    monkeypatch.setattr(walker.mechanics, "walk_steps_in_c", lambda *a: loops.append(1) or loop(*a))
    if room is not None:
        monkeypatch.setattr(walker.mechanics, "_c_state", __import__("threading").local())
        monkeypatch.setattr(seven_link, "MAX_RUN_EVENTS", room)
    phases = []
    by_phases = RealisticWalker._walk_step_phases
    monkeypatch.setattr(RealisticWalker, "_walk_step_phases", lambda *a: phases.append(1) or by_phases(*a))
    in_one_call = falls()
    assert loops and (len(phases) > 20 if room else not phases)
    with monkeypatch.context() as each:
        each.setattr(RealisticWalker, "_walk_steps_in_c", lambda self, *a: None)
        assert falls() == in_one_call
    assert sum(map(len, in_one_call)) >= 6


def test_a_push_off_policy_walks_its_steps_in_python(walker):
    """The policy's torque comes from numpy's kinetic energy after the heel strike: its steps are
    Python's phases (on the C runs), not walk_step.c."""
    from dataclasses import replace

    policy = walker.with_control(replace(walker.control, push_off_gain=0.5, nominal_kinetic_energy=10.0))
    assert policy._walk_step_in_c(*walker.section_state(np.array(NOMINAL)), 0.0, 2.0) is None
    assert walker._walk_step_in_c(*walker.section_state(np.array(NOMINAL)), 0.0, 2.0) is not None


def test_another_blas_kernel_changes_a_step_only_by_rounding():
    """The stored steps are OpenBLAS's Haswell kernels' (tests/conftest.py). Other kernels round
    numpy's products and solves (and the C core's, which calls them) differently: the nominal
    step and a 5 mm step-down, walked in a process on the Sandybridge kernels (AVX, which every
    CPU that runs Haswell's has), differ from the stored ones by rounding that the located events
    carry (at most 2.3e-10 over the seven stored steps; the SkylakeX kernels 4.2e-10, Zen's none: it is
    Haswell's), not by anything of the model."""
    if os.environ.get("OPENBLAS_CORETYPE") != "Haswell":
        pytest.skip("the suite runs on the CPU's own kernels (tests/conftest.py says why)")
    other = "Sandybridge"
    script = textwrap.dedent(
        f"""
        import json
        import numpy as np
        from symbolic import seven_link
        from symbolic.realistic_walker import designed_walker
        seven_link.GENERIC_STEP, seven_link.SPECIALIZE_AFTER = True, 0
        walker = designed_walker()
        steps = [walker.step(np.array({NOMINAL!r}), floor_height=h) for h in (0.0, 0.005)]
        print(json.dumps([[*s.next_state.tolist(), s.step_time] for s in steps]))
        """
    )
    env = dict(os.environ, OPENBLAS_CORETYPE=other)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    walked = np.array(__import__("json").loads(done.stdout.splitlines()[-1]))
    stored = np.array([[*STORED[key][0], STORED[key][1]] for key in ((None, 0.0), (None, 0.005))])
    assert np.max(np.abs(walked - stored)) < 1e-9


def test_the_section_state_in_c_is_pythons_bit_for_bit(walker):
    """Random states about the nominal one, some far enough off for no configuration to exist:
    the same state, or the same error."""
    if seven_link._numpy_lapack() is None:
        pytest.skip("numpy is not built on scipy-openblas")
    rng = np.random.default_rng(7)
    scale = np.array([0.05, 0.05, 0.3, 0.3, 0.3, 0.01])
    outcomes = {"state": 0, "error": 0}
    for k in range(60):
        v = np.array(NOMINAL) + (rng.normal(size=6) * scale * (1 + 4 * (k % 4 == 3)))
        seen = []
        for flag in (False, True):
            seven_link.PYTHON_EVENTS = flag
            try:
                seen.append(walker.section_state(v))
            except (ValueError, np.linalg.LinAlgError) as exc:
                seen.append(f"{type(exc).__name__}: {exc}")
            finally:
                seven_link.PYTHON_EVENTS = False
        in_c, in_python = seen
        if isinstance(in_python, str):
            outcomes["error"] += 1
            assert in_c == in_python
            continue
        outcomes["state"] += 1
        for a, b in zip(in_c, in_python):
            assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
    assert outcomes["state"] >= 30 and outcomes["error"] >= 10


def test_without_numpys_lapack_the_events_stay_pythons(walker, monkeypatch):
    """The C core's own solves agree with numpy's to rounding only: without numpy's BLAS and
    LAPACK for it, the events run in Python on the compiled loop, and the step is the stored one."""
    m = walker.mechanics

    def refused(*args):
        raise AssertionError("the C run was called")

    monkeypatch.setattr(m, "_numpy_arithmetic", False)
    monkeypatch.setattr(m, "_until", refused)
    monkeypatch.setattr(m, "_strike", refused)
    state, step_time = STORED[(None, 0.0)]
    step = walker.step(np.array(NOMINAL))
    assert np.max(np.abs(step.next_state - state)) < 1e-10 and abs(step.step_time - step_time) < 1e-10


def test_the_c_structures_are_laid_out_as_python_mirrors_them(walker):
    import ctypes

    sizes = (ctypes.c_long * 4)()
    walker.mechanics._step.library.mr_sizes(sizes)
    mirrors = (seven_link.CMechanics, seven_link._CUntil, seven_link._CEvent, seven_link.CView)
    assert list(sizes) == [ctypes.sizeof(m) for m in mirrors]


def test_the_c_event_list_is_read_as_it_is_laid_out():
    import ctypes

    assert ctypes.sizeof(seven_link._CEvent) == seven_link._EVENT_DTYPE.itemsize
    events = (seven_link._CEvent * 2)()
    events[0].kind = 4  # a witness, naming nothing
    events[1].time, events[1].loss, events[1].kind, events[1].n_names = 0.25, 0.5, 2, 2
    events[1].names[0], events[1].names[1] = 7, -1 - 6  # heel_2 made, toe_1 released
    assert seven_link._events_of(events, 2) == [(0.0, "witness", (), 0.0), (0.25, "impact", ("heel_2", "-toe_1"), 0.5)]


@pytest.mark.parametrize("largest", [48, 3], ids=["longer C list", "python events"])
def test_a_c_run_with_more_events_than_its_list_holds_runs_again(walker, monkeypatch, largest):
    """A falling walker's chattering contacts can outgrow the C run's event list: the run is
    then run again on a longer list, and past the longest in Python, with every event and the
    same numbers, not a numerical failure."""
    m = walker.mechanics
    q, qd, active, anchors, pending = walker.section_state(np.array(NOMINAL))
    qd, active, _ = m.make_contacts(q, qd, active, list(pending), anchors)
    run = dict(dt=4e-3, hold=False, event_tolerance=1e-12)
    monkeypatch.setattr(seven_link, "PYTHON_EVENTS", True)
    python = m.simulate_until(q, qd, active, anchors, 0.3, **run)
    monkeypatch.setattr(seven_link, "PYTHON_EVENTS", False)
    monkeypatch.setattr(m, "_c_state", __import__("threading").local())
    monkeypatch.setattr(seven_link, "MAX_RUN_EVENTS", 3)
    monkeypatch.setattr(seven_link, "EVENT_LIST_GROWTH", 16)
    monkeypatch.setattr(seven_link, "LARGEST_RUN_EVENTS", largest)
    calls = []
    in_c = m._simulate_in_c
    monkeypatch.setattr(m, "_simulate_in_c", lambda *a, **k: calls.append(k["events"]) or in_c(*a, **k))
    again = m.simulate_until(q, qd, active, anchors, 0.3, **run)
    assert 3 < len(python[4]) <= 48  # more events than the first list holds, fewer than the second
    assert calls == ([3, 48] if largest == 48 else [3])
    assert np.array_equal(again[0], python[0]) and np.array_equal(again[1], python[1])
    assert again[4] == python[4]


def test_a_run_of_python_events_without_end_is_a_numerical_failure(walker, monkeypatch):
    """Past MAX_PYTHON_EVENTS events in one run on Python's events (where a run goes once it has
    outgrown the C list), the run is a SimulationFailure that names the chattering contacts, not a
    run that goes on for hours and fills the memory."""
    m = walker.mechanics
    q, qd, active, anchors, pending = walker.section_state(np.array(NOMINAL))
    qd, active, _ = m.make_contacts(q, qd, active, list(pending), anchors)
    monkeypatch.setattr(seven_link, "PYTHON_EVENTS", True)
    monkeypatch.setattr(seven_link, "MAX_PYTHON_EVENTS", 3)
    with pytest.raises(seven_link.SimulationFailure, match="more than 3 contact events in one run"):
        m.simulate_until(q, qd, active, anchors, 0.3, dt=4e-3, hold=False, event_tolerance=1e-12)


@pytest.mark.parametrize("python_loop", [False, True], ids=["compiled", "python"])
@pytest.mark.parametrize("key", list(STORED), ids=str)
def test_both_loops_give_the_stored_steps(walker, key, python_loop):
    state, step_time = STORED[key]
    step = _step(walker, python_loop, *_perturbed(key))
    assert np.max(np.abs(step.next_state - state)) < 1e-10
    assert abs(step.step_time - step_time) < 1e-10


def test_the_loops_agree_at_every_perturbed_state(walker):
    cases = [(i, s) for i in range(6) for s in (1.0, -1.0)] + [(None, 0.005), (None, -0.005), (None, 0.0)]
    for key in cases:
        compiled, python = (_step(walker, flag, *_perturbed(key)) for flag in (False, True))
        assert np.max(np.abs(compiled.next_state - python.next_state)) < 1e-10, key
        assert abs(compiled.step_time - python.step_time) < 1e-10, key
        assert compiled.impact_energy_loss == pytest.approx(python.impact_energy_loss, abs=1e-10)


@pytest.mark.parametrize("python_loop", [False, True], ids=["compiled", "python"])
@pytest.mark.parametrize("heights", list(FALLS), ids=str)
def test_falls_keep_their_kind_and_time(walker, heights, python_loop):
    kind, time = FALLS[heights]
    first, second = heights
    result = _step(walker, python_loop, np.array(NOMINAL), first)
    if second is not None:
        assert not isinstance(result, Fall)
        result = _step(walker, python_loop, result.next_state, second)
    assert isinstance(result, Fall) and result.kind is kind and "hip dropped" in result.reason
    assert abs(result.time - time) < 1e-9


def test_a_numerical_failure_is_dated_at_its_located_event_on_both_loops(walker):
    """A 10 mm step-down, then a 20 mm step-up whose impact has no admissible contact set: both
    loops date it at the impact's located time, which lies off the 4 ms grid."""
    before = _step(walker, False, np.array(NOMINAL), 0.01)
    failures = [_step(walker, flag, before.next_state, -0.02) for flag in (False, True)]
    for failed in failures:
        assert failed.kind is FallKind.NUMERICAL and "no admissible set" in failed.reason
    assert failures[0].time == failures[1].time
    assert abs(failures[0].time / walker.dt - round(failures[0].time / walker.dt)) > 1e-3


def test_a_recorded_step_takes_the_python_loop_and_walks_alike(walker):
    start = walker.section_state(np.array(NOMINAL))
    record = []
    recorded = walker.walk_step(*start, record=record)
    plain = walker.walk_step(*start)
    assert len(record) > 200  # every 4 ms time step of a 0.85 s step, and its events
    assert np.max(np.abs(recorded.q - plain.q)) < 1e-12 and abs(recorded.step_time - plain.step_time) < 1e-12


def test_a_witness_as_data_and_as_a_callable_end_the_run_alike(walker):
    """The hip's height as a Witness runs in the compiled loop, as a lambda in Python's."""
    m = walker.mechanics
    q, qd, active, anchors, pending = walker.section_state(np.array(NOMINAL))
    qd, active, _ = m.make_contacts(q, qd, active, list(pending), anchors)
    # the hip rising through 0.606 m, about 0.2 s into the step, between contact events
    target = 0.606
    data = Witness.affine(((END_Q + 1, -1.0),), (target,))
    runs = [
        m.simulate_until(q, qd, active, anchors, 1.0, dt=4e-3, witness=w, event_tolerance=1e-12, hold=False)
        for w in (data, lambda q_, qd_: target - q_[1])
    ]
    (q_a, _, _, _, ev_a, t_a), (q_b, _, _, _, ev_b, t_b) = runs
    assert ev_a[-1][1] == ev_b[-1][1] == "witness"
    assert abs(t_a - t_b) < 1e-12 and 0.0 < t_a < 1.0
    assert abs(q_a[1] - target) < 1e-9 and np.max(np.abs(q_a - q_b)) < 1e-12


def test_a_witness_is_the_smallest_of_its_groups_largest_affine_values():
    end = np.zeros(60)
    end[END_Q + 1], end[END_GAPS + 8], end[END_GAPS + 10] = 0.9, 0.02, -0.01
    hip = Witness.affine(((END_Q + 1, 1.0),), (-0.3,))
    above = Witness.largest(*(Affine(((END_GAPS + r, -1.0),), (-0.0, 0.005)) for r in (8, 10)))
    assert hip.value(end) == 0.9 - 0.3
    assert above.value(end) == 0.005 - (-0.01)  # the lower of the two circles decides
    assert hip.smallest(above).value(end) == pytest.approx(0.015)
    assert hip.smallest(above).packed.tolist() == [
        *(2, 1, 1, 1, 1.0, 1, -0.3),  # two groups; the hip: one row, one term, one constant
        *(2, 1, 35, -1.0, 2, -0.0, 0.005, 1, 37, -1.0, 2, -0.0, 0.005),  # heel and toe: two rows
    ]


def test_without_a_compiler_the_python_loop_gives_the_compiled_loops_numbers(walker, monkeypatch):
    """SWINGLEG_NO_COMPILE: CasADi's virtual machine and the Python loop, 0.1 s of push-off
    with seven contact events, against the compiled library and loop."""
    from symbolic.realistic_walker import _law, push_off_parameters
    from symbolic.seven_link import SevenLinkMechanics

    m = walker.mechanics
    q, qd, active, anchors, pending = walker.section_state(np.array(NOMINAL))
    qd, active, _ = m.make_contacts(q, qd, active, list(pending), anchors)
    monkeypatch.setenv("SWINGLEG_NO_COMPILE", "1")
    fallback = SevenLinkMechanics(walker.parameters, _law())
    monkeypatch.delenv("SWINGLEG_NO_COMPILE")
    assert fallback._run is None
    push = push_off_parameters(walker.control)
    runs = [
        mech.simulate_until(
            q, qd, active, anchors, 0.1, dt=4e-3, law_parameters=push, hold=False, event_tolerance=1e-12
        )
        for mech in (m, fallback)
    ]
    (q_a, qd_a, active_a, _, ev_a, _), (q_b, qd_b, active_b, _, ev_b, _) = runs
    assert len(ev_a) == len(ev_b) >= 7 and [e[1:3] for e in ev_a] == [e[1:3] for e in ev_b]
    assert max(abs(a[0] - b[0]) for a, b in zip(ev_a, ev_b)) < 1e-12
    assert np.max(np.abs(q_a - q_b)) < 1e-12 and np.max(np.abs(qd_a - qd_b)) < 1e-10
    assert [c.name for c in active_a] == [c.name for c in active_b]


def test_a_hand_written_source_joins_the_library_and_its_text_keys_the_cache(tmp_path, monkeypatch):
    import ctypes

    import casadi as ca

    from symbolic.compiled import compile_library

    if os.environ.get("SWINGLEG_NO_COMPILE"):
        pytest.skip("no compiler")
    monkeypatch.setenv("SWINGLEG_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    square = ca.Function("square_for_loop", [x], [x * x])
    source = tmp_path / "twice.c"
    libraries = []
    for factor in (2.0, 3.0):
        # calls the generated function by name, as step_loop.c calls seven_link_step
        source.write_text(
            "typedef long long int casadi_int;\n"
            "int square_for_loop(const double **arg, double **res, casadi_int *iw, double *w, int mem);\n"
            f"double scaled_square(double x) {{ double y; const double *a[1] = {{&x}}; double *r[1] = {{&y}};\n"
            f"  casadi_int iw[1]; double w[4]; square_for_loop(a, r, iw, w, 0); return {factor} * y; }}\n"
        )
        lib = compile_library([square], "loop_source_check", sources=[source])["square_for_loop"].library
        lib.scaled_square.restype, lib.scaled_square.argtypes = ctypes.c_double, [ctypes.c_double]
        assert lib.scaled_square(1.5) == factor * 2.25
        libraries.append(lib._name)
    assert libraries[0] != libraries[1]  # a changed source is a new library, never the cached one


def _nominal_views(walker):
    """The views of the sets the nominal step meets, from its Python events: ``(names, view)``
    of each set entered (a set may come in more orders, each its own view)."""
    m, views = walker.mechanics, []
    masks = m.masks

    def seen(q, active, anchors):
        view = masks(q, active, anchors)
        views.append((frozenset(c.name for c in active), view))
        return view

    m.masks = seen
    try:
        _walk(walker, True, np.array(NOMINAL))
    finally:
        del m.masks
    return views


def test_the_nominal_gaits_own_steps_give_the_generic_steps_numbers_bit_for_bit(walker, monkeypatch):
    """The nominal step's two longest phases (the swing, 0.44 s, and the stance foot flat after
    the knee latched, 0.18 s) on steps of their own, in the C runs, against the generic step:
    the same events at the same times and the same state, to the last bit."""
    if not walker.mechanics._in_c:
        pytest.skip("no C runs")
    m = walker.mechanics
    views = dict(_nominal_views(walker))
    own = [
        views[frozenset(names)]
        for names in (("hip", "knee_1", "toe_1", "heel_1"), ("hip", "knee_1", "knee_2", "heel_1", "toe_1"))
    ]
    assert all(m.specialize(view, wait=True) for view in own)
    for key in [(None, 0.0), (0, 1.0), (5, -1.0), (None, 0.005)]:
        runs = []
        for generic in (True, False):
            monkeypatch.setattr(seven_link, "GENERIC_STEP", generic)
            before = m._specialized_runs.value
            runs.append(_walk(walker, False, *_perturbed(key)))
            assert (m._specialized_runs.value > before) is not generic  # the own steps ran
        a, b = runs
        assert len(a.events) >= 15 and a.events == b.events, key
        assert np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd) and a.step_time == b.step_time
    # the swing's own step does a third of the generic step's work
    suffix = m._variant_names(own[0].packed.tobytes())[0]
    swing = m._specialized_functions(seven_link._unpack(own[0].packed), suffix)[0]
    assert swing.n_instructions() < 0.4 * m.step_functions[1].n_instructions()


def test_a_set_entered_often_is_asked_for_once():
    """The C runs ask for a set's own step once they have entered it SPECIALIZE_AFTER times,
    by its packed view, and only once.  In a process of its own: the table of own steps is the
    library's, and the sets that earlier tests' walks had compiled would already be in it."""
    script = textwrap.dedent(
        """
        import numpy as np
        from symbolic import seven_link
        from symbolic.realistic_walker import designed_walker
        from tests.symbolic.test_step_loop import NOMINAL, _nominal_views, _walk

        seven_link.GENERIC_STEP, seven_link.SPECIALIZE_AFTER = True, 0  # the design asks for none
        walker = designed_walker()
        m = walker.mechanics
        if not m._in_c:
            print("no C runs")
            raise SystemExit
        asked = []
        m.specialize = lambda packed, wait=False: asked.append(packed.copy())
        seven_link.SPECIALIZE_AFTER = 1_000_000
        _walk(walker, False, np.array(NOMINAL))  # entries so far stay below any threshold met here
        seven_link.SPECIALIZE_AFTER = 1
        _walk(walker, False, np.array(NOMINAL))
        first = len(asked)
        _walk(walker, False, np.array(NOMINAL))  # asked once: nothing more
        met = {v.packed.tobytes() for _, v in _nominal_views(walker)}
        own = {key for key, compiled in m._specialized.items() if compiled is not None}
        # every set the step meets that has no step of its own yet, once (C keeps a set in each
        # order it comes in, and may ask for one view twice: Python compiles it once)
        print(len(met - own), {p.tobytes() for p in asked} == met - own, len(asked) == first)
        """
    )
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", script], cwd=root, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    if done.stdout.strip() == "no C runs":
        pytest.skip("no C runs")
    unowned, asked_those, once = done.stdout.split()
    assert int(unowned) >= 5 and asked_those == "True" and once == "True", done.stdout


def test_a_library_compiled_in_the_background_loads_and_is_then_cached(tmp_path, monkeypatch):
    import casadi as ca

    from symbolic.compiled import compile_library_later

    if os.environ.get("SWINGLEG_NO_COMPILE"):
        pytest.skip("no compiler")
    monkeypatch.setenv("SWINGLEG_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    cube = ca.Function("cube_later", [x], [x * x * x])
    built = []

    def functions():
        built.append(1)
        return [cube]

    placeholder = ca.Function("cube_later", [x], [0 * x])
    later = compile_library_later(functions, "cube_later", b"the cube", [placeholder])
    compiled = later.result()["cube_later"]  # waits for the compiler
    assert compiled.compiled and compiled(2.0)[0] == 8.0
    assert later.done() and len(built) == 1
    # cached under its key: it loads without the Functions being built
    again = compile_library_later(functions, "cube_later", b"the cube", [placeholder])
    assert again.done() and len(built) == 1
    assert again.result()["cube_later"].library._name == compiled.library._name
    assert again.result()["cube_later"](3.0)[0] == 27.0
    # the compiler's folder is gone: only the library (and the queue's lock) stay in the cache
    assert [p.name for p in tmp_path.iterdir() if p.is_dir()] == []
    # a generator: the background process builds the Functions (here a square), not this one
    import sys

    square = ca.Function("square_later", [x], [x * x])
    code = (
        "import sys, casadi as ca; from symbolic.compiled import generate_source; x = ca.SX.sym('x'); "
        "generate_source([ca.Function('square_later', [x], [x * x])], 'square_later', sys.argv[1])"
    )
    later = compile_library_later(
        functions,
        "square_later",
        b"the square",
        [square],
        generator=lambda folder: [sys.executable, "-c", code, folder],
    )
    assert later.result()["square_later"](3.0)[0] == 9.0 and len(built) == 1


def test_a_failed_background_compile_raises_its_message_and_leaves_the_set_generic(
    walker, tmp_path, monkeypatch, caplog
):
    import casadi as ca

    from symbolic.compiled import compile_library_later

    if os.environ.get("SWINGLEG_NO_COMPILE"):
        pytest.skip("no compiler")
    monkeypatch.setenv("SWINGLEG_CACHE", str(tmp_path))
    monkeypatch.setenv("SWINGLEG_CFLAGS", "-O2 --no-such-flag")
    x = ca.SX.sym("x")
    later = compile_library_later(lambda: [ca.Function("bad_flags", [x], [x])], "bad_flags", b"k", [])
    with pytest.raises(RuntimeError, match="no-such-flag"):
        later.result()
    assert [p.name for p in tmp_path.iterdir() if p.is_dir()] == []  # the failed compile's folder too
    # a set whose own step fails to compile keeps the generic one, with one warning for all
    m = walker.mechanics
    if not m._in_c:
        return
    monkeypatch.setattr(seven_link, "_FAILURE_LOGGED", False)
    monkeypatch.setattr(m, "_specialized", {})
    monkeypatch.setattr(m, "_pending", {})
    monkeypatch.setattr(m, "_specialized_functions", lambda view, suffix: (ca.Function(f"f_{suffix}", [x], [x]),))
    views = [v for _, v in _nominal_views(walker)][:2]
    with caplog.at_level("WARNING", logger="symbolic.seven_link"):
        assert not any([m.specialize(view, wait=True) for view in views])
    assert len(caplog.records) == 1 and "keeps the generic step" in caplog.text
    state, step_time = STORED[(None, 0.0)]
    monkeypatch.setattr(seven_link, "GENERIC_STEP", False)
    assert walker.step(np.array(NOMINAL)).step_time == step_time


def test_a_fall_or_a_failed_run_leaves_no_contact_view_for_the_runs_after_it(walker):
    """A set's view (which rows of its constraints are independent) is cached at the first state
    it is met in.  A falling or diverging walker meets sets at states no gait reaches, so its
    thread forgets every view at a fall and at a failed run: before it did, a walker whose hip
    servo had blown up left views behind on the shared mechanics, and the next walker's runs
    diverged at 0.028 s."""
    from dataclasses import replace

    m = walker.mechanics
    q, qd, active, anchors, pending = walker.section_state(np.array(NOMINAL))
    qd, active, _ = m.make_contacts(q, qd, active, list(pending), anchors)
    run = dict(dt=4e-3, hold=False, event_tolerance=1e-12)
    before = m.simulate_until(q, qd, active, anchors, 0.3, **run)
    wild = walker.with_control(replace(walker.control, hip_gains=(1e12, 15.0)))
    assert wild.mechanics is m and isinstance(wild.step(walker.nominal_state), Fall)
    assert m.cached_views() == 0  # forgotten at the fall
    m.simulate_until(q, qd, active, anchors, 0.3, **run)
    assert m.cached_views() > 0
    with pytest.raises(seven_link.SimulationFailure):  # a failed run: every view forgotten
        m.simulate_until(np.full_like(q, np.nan), qd, active, anchors, 0.3, **run)
    assert m.cached_views() == 0
    after = m.simulate_until(q, qd, active, anchors, 0.3, **run)
    assert np.array_equal(after[0], before[0]) and np.array_equal(after[1], before[1]) and after[4] == before[4]
