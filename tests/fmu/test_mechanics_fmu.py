"""The seven-link mechanics in C (fmu/mechanics_fmu.py, fmu/c/mechanics_*.c) against its
Python twins, on the calls a real co-simulation makes."""

import numpy as np
import pytest

from fmu.cosimulation import co_simulate, coupling_law
from fmu.mechanics_fmu import CoreFailure, CoreLibrary, constraints, ids
from symbolic import seven_link as sl
from symbolic.fixed_point import fixed_point


def _record(mech, run):
    """Run ``run()`` with ``mech``'s masks, make_contacts and _release_at recorded: per kind
    the list of ``(arguments, Python's answer)``."""
    calls = {"masks": [], "contacts": [], "release": []}
    masks, make_contacts, release_at = mech.masks, mech.make_contacts, mech._release_at

    def masks_recorded(q, active, anchors):
        view = masks(q, active, anchors)
        calls["masks"].append(((np.array(q, float), ids(active), np.array(anchors, float)), view))
        return view

    def contacts_recorded(q, qd, active, new, anchors, time=0.0):
        out = make_contacts(q, qd, active, new, anchors, time)
        args = (np.array(q, float), np.array(qd, float), ids(active), ids(new), np.array(anchors, float))
        calls["contacts"].append((args, (np.array(out[0]), ids(out[1]), out[2][1], out[2][3])))
        return out

    def release_recorded(out, active, anchors, view):
        kept = release_at(out, active, anchors, view)
        calls["release"].append(((np.array(out, float), ids(active), np.array(anchors, float), view), ids(kept)))
        return kept

    mech.masks, mech.make_contacts, mech._release_at = masks_recorded, contacts_recorded, release_recorded
    try:
        return calls, run()
    finally:
        del mech.masks, mech.make_contacts, mech._release_at


@pytest.fixture(scope="module")
def mech(walker):
    return sl.shared_mechanics(walker.parameters, coupling_law)


@pytest.fixture(scope="module")
def core(mech):
    return CoreLibrary(mech)


@pytest.fixture(scope="module")
def recorded(walker, drives_fmu, mech):
    """Three steps of the virtual Meta with the mechanics' Python decisions recorded (the mask
    cache emptied first, so that every set's view is computed in the run)."""
    mech._mask_cache.clear()
    calls, result = _record(mech, lambda: co_simulate(drives_fmu, walker, fixed_point(walker).state, steps=3))
    assert result.fall is None
    return calls


def test_masks_are_pythons(core, recorded):
    calls = recorded["masks"]
    assert len({tuple(a[1]) for a, _ in calls}) >= 8  # many distinct contact sets
    for (q, active, anchors), view in calls:
        c = core.masks(q, constraints(active), anchors)
        assert np.array_equal(np.array(c.packed[:]), view.packed), active
        assert tuple(bool(e) for e in c.exact[: 1 + c.n_floor]) == view.exact


def test_release_decisions_are_pythons(core, recorded):
    calls = recorded["release"]
    # the recorded walk releases toes, heels and a knee's stop, and keeps sets it reorders
    released = {n for (_, active, _, _), kept in calls for n in set(active) - set(kept)}
    assert {1, 2, 5, 6, 7, 8} <= released
    assert any(sorted(a) == sorted(k) and a != k for (_, a, _, _), k in calls)
    for (end, active, anchors, view), kept in calls:
        a = constraints(active)
        assert ids(core.release_at(end, a, anchors, core.view_of(view, a))) == kept


def test_impacts_are_pythons(core, recorded):
    calls = recorded["contacts"]
    assert len(calls) >= 20
    for (q, qd, active, new, anchors), (qd_py, active_py, kind_py, loss_py) in calls:
        qd_c, active_c, kind, loss = core.make_contacts(q, qd, constraints(active), constraints(new), anchors)
        assert (ids(active_c), kind) == (active_py, kind_py)
        # Cholesky and Jacobi rotations for numpy's LU and eigensolver: rounding apart
        assert np.max(np.abs(qd_c - qd_py)) < 1e-11
        assert loss == pytest.approx(loss_py, abs=1e-11)


def test_slow_contact_joins_without_impact(core, mech, recorded):
    # an impact's state with the new contact's velocity scaled below CONTACT_SPEED: it joins
    (q, qd, active, new, anchors), _ = recorded["contacts"][0]
    J = mech.terms(q, qd, np.zeros(3), anchors)[2]
    row = constraints(new)[0].rows[-1]
    slow = qd - J[row] * (J[row] @ qd - 0.5 * sl.CONTACT_SPEED) / (J[row] @ J[row])
    qd_c, active_c, kind, loss = core.make_contacts(q, slow, constraints(active), constraints(new), anchors)
    qd_py, active_py, event = mech.make_contacts(q, slow, constraints(active), constraints(new), anchors)
    assert kind == event[1] == "contact" and loss == 0.0
    assert ids(active_c) == ids(active_py) == active + new
    assert np.array_equal(qd_c, qd_py)


def test_too_many_contacts_is_a_typed_failure(core, mech, recorded):
    # five unilateral contacts: more than the compiled step's four, refused in both
    (q, _, _, _, anchors), _ = recorded["contacts"][0]
    too_many = [sl.HIP, sl.HEEL["1"], sl.TOE["1"], sl.HEEL["2"], sl.TOE["2"], sl.KNEE_FLEXION["1"]]
    with pytest.raises(CoreFailure) as failure:
        core.masks(q, too_many, anchors)
    assert failure.value.code == 3
    with pytest.raises(RuntimeError, match="more than the compiled"):
        mech.masks(q, too_many, anchors)


def _replay(run, trace, sample_drives, sample_state):
    """Drive the C run with a co-simulation's recorded drive outputs and knee releases, as
    co_simulate's mechanics take them; per millisecond the largest state difference from the
    trace's next state, and whether the switches (heels, latches) were the trace's."""
    errors, switches = [], []
    for k in range(len(trace) - 1):
        t, x, _, heels, latches = trace[k]
        for side in (1, 2):
            if not latches[side - 1] and sl.KNEE_LATCH[str(side)] in run.active:
                run.release_knee(side)
        run.landing_floor()
        names = {c.name for c in run.active}
        mine = ([f"heel_{s}" in names for s in "12"], [sl.KNEE_LATCH[s] in run.active for s in "12"])
        switches.append(mine == (list(heels), list(latches)))
        run.simulate(t, 1e-3, x[sample_drives][6:9], x[sample_drives][9:12])
        errors.append(np.max(np.abs(np.r_[run.q, run.qd] - trace[k + 1][1][sample_state])))
    return np.array(errors), np.array(switches)


def test_run_follows_the_cosimulation(core, mech, walker, recorded_trace):
    from fmu.mechanics_fmu import CoreRun
    from hardware.controller import SAMPLE_DRIVES, SAMPLE_STATE
    from hardware.parameters import MetaHardware

    trace, result = recorded_trace
    q, qd, active, anchors, pending = walker.section_state(fixed_point(walker).state)
    qd, active, _ = mech.make_contacts(q, qd, active, list(pending), anchors)
    q, qd = mech.project(q, qd, active, anchors)
    assert np.array_equal(trace[0][1][SAMPLE_STATE], np.r_[q, qd])
    hw = MetaHardware()
    drives = (hw.hip, hw.ankle, hw.ankle)
    run = CoreRun(core, q, qd, active, anchors, [d.stiffness for d in drives], [d.damping for d in drives])
    errors, switches = _replay(run, trace, SAMPLE_DRIVES, SAMPLE_STATE)
    assert switches.all()  # heel switches and latches the in-house run's, every millisecond
    assert run.m.n_events >= 30  # releases, impacts and contacts of three steps
    # impacts solved by Cholesky and Jacobi rotations (numpy's LU and eigensolver in Python)
    # leave rounding from the first millisecond's events on (5e-15), which three steps grow
    # to 5e-11
    assert errors.max() < 1e-9
