"""The seven-link mechanics in C (fmu/mechanics_fmu.py, symbolic/c/mechanics_*.c) against its
Python twins, on the calls a real co-simulation makes."""

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmu.cosimulation import co_simulate, coupling_law
from fmu.mechanics_fmu import CoreFailure, CoreLibrary, constraints, ids
from symbolic import seven_link as sl
from symbolic.fixed_point import fixed_point


def _record(mech, run):
    """Run ``run()`` with ``mech``'s masks, make_contacts and _release_at recorded: per kind
    the list of ``(arguments, Python's answer)``."""
    calls = {"masks": [], "contacts": [], "release": [], "impact_times": []}
    masks, make_contacts, release_at = mech.masks, mech.make_contacts, mech._release_at

    def masks_recorded(q, active, anchors):
        view = masks(q, active, anchors)
        calls["masks"].append(((np.array(q, float), ids(active), np.array(anchors, float)), view))
        return view

    def contacts_recorded(q, qd, active, new, anchors, time=0.0):
        out = make_contacts(q, qd, active, new, anchors, time)
        args = (np.array(q, float), np.array(qd, float), ids(active), ids(new), np.array(anchors, float))
        calls["contacts"].append((args, (np.array(out[0]), ids(out[1]), out[2][1], out[2][3])))
        if out[2][1] == "impact":
            calls["impact_times"].append(time)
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
def system_archive(tmp_path_factory):
    """The whole virtual Meta as one SSP archive: controller, drives and mechanics (built once;
    the mechanics' FMU of the tests is the archive's)."""
    from fmu.ssp import write_system

    return write_system(tmp_path_factory.mktemp("system"), mechanics=True)


@pytest.fixture(scope="module")
def mechanics_fmu(system_archive, tmp_path_factory):
    from fmu.mechanics_fmu import MODEL_IDENTIFIER

    out = tmp_path_factory.mktemp("mechanics")
    with zipfile.ZipFile(system_archive) as zf:
        zf.extract(f"resources/{MODEL_IDENTIFIER}.fmu", out)
    return out / "resources" / f"{MODEL_IDENTIFIER}.fmu"


@pytest.fixture(scope="module")
def core(mech, mechanics_fmu, tmp_path_factory):
    """The C pieces through ctypes, from the FMU's own binary (the same sources as
    :func:`fmu.mechanics_fmu.library` compiles, and one compilation less)."""
    from fmu.mechanics_fmu import MODEL_IDENTIFIER

    out = tmp_path_factory.mktemp("binary")
    binary = f"binaries/linux64/{MODEL_IDENTIFIER}.so"
    with zipfile.ZipFile(mechanics_fmu) as zf:
        zf.extract(binary, out)
    return CoreLibrary(mech, out / binary)


@pytest.fixture(scope="module")
def recorded(walker, drives_fmu, mech):
    """Three steps of the virtual Meta with the mechanics' Python decisions recorded (the mask
    cache emptied first, so that every set's view is computed in the run)."""
    mech._mask_cache.clear()
    trace = []
    sl.PYTHON_EVENTS = True  # the events in Python, where they can be recorded (not in mechanics_run.c)
    try:
        calls, result = _record(
            mech, lambda: co_simulate(drives_fmu, walker, fixed_point(walker).state, steps=3, trace=trace)
        )
    finally:
        sl.PYTHON_EVENTS = False
    assert result.fall is None
    calls["trace"], calls["result"] = trace, result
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


def test_run_follows_the_cosimulation(core, mech, walker, recorded):
    from fmu.mechanics_fmu import CoreRun
    from hardware.controller import SAMPLE_DRIVES, SAMPLE_STATE
    from hardware.parameters import MetaHardware

    trace = recorded["trace"]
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


# --------------------------------------------------------------------------- the FMU


def test_fmu_validates_and_fills_the_slot(mechanics_fmu):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from fmu.ssp import MECHANICS_SLOT

    assert validate_fmu(str(mechanics_fmu)) == []
    md = read_model_description(str(mechanics_fmu))
    causality = {v.name: v.causality for v in md.modelVariables}
    for element, connector, kind, _ in MECHANICS_SLOT:
        if connector.endswith(".torque"):  # the drives' motion is taken, not their torque
            continue
        # a connector into the controller or the drives is the mechanics' output, and back
        assert causality[connector] == ("output" if kind == "input" else "input"), (element, connector)
    units = {u.name: u for u in md.unitDefinitions}
    assert units["N.m.s/rad"].baseUnit.kg == 1 and units["N.m.s/rad"].baseUnit.s == -1
    assert md.guid == md.guid.strip() and len(md.guid) == 38


class _Slave:
    """The FMU through fmpy's FMI 2.0 slave with fmpy's own callbacks, in this process (a logger
    of fmu_driver.Driver would be left behind in fmpy's logger proxy for the next FMU to call:
    its scenarios run in processes of their own); each call returns its status or values."""

    def __init__(self, path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(str(path)),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName="mechanics",
        )
        self.fmu.instantiate()

    def _status(self, function, *args):
        from fmpy.fmi1 import FMICallException

        try:
            function(*args)
        except FMICallException as exc:
            return exc.status
        return 0

    def initialize(self, **values):
        self.fmu.setupExperiment(startTime=0.0)
        if values:
            self.set(values)
        self.fmu.enterInitializationMode()
        return self._status(self.fmu.exitInitializationMode)

    def set(self, values: dict):
        return self._status(self.fmu.setReal, [self.vr[n] for n in values], list(values.values()))

    def do_step(self, t, h):
        return self._status(self.fmu.doStep, t, h)

    def get(self, names):
        return list(self.fmu.getReal([self.vr[n] for n in names]))


def _driver(path):
    return _Slave(path)


def _heel_strikes(times, heels, latches, early):
    """The controller's heel strikes from the switches: in a swing (its knee released), the swing
    leg's heel closed with its knee latched, later than ``early`` after the last one; leg 1
    lands at the start, so leg 2 swings first, as in co_simulate."""
    strikes, swing, released = [0.0], 1, False
    for t, heel, latch in zip(times, heels, latches):
        released = released or not latch[swing]
        if released and heel[swing] and latch[swing] and t - strikes[-1] > early:
            strikes.append(t)
            swing, released = 1 - swing, False
    return np.array(strikes)


def _fmu_replay(path, trace, start_values=None):
    """The FMU through fmpy, driven by a trace's drive outputs and knee releases: per
    millisecond after its step the largest difference of the links' angles and rates from the
    trace's next state, the switches (heels, latches) and the time; and the last outputs."""
    from fmu.mechanics_fmu import INPUTS, OUTPUTS
    from hardware.controller import SAMPLE_DRIVES, SAMPLE_STATE

    d = _driver(path)
    assert d.initialize(**(start_values or {})) == 0
    inputs, outputs = [n for n, _, _ in INPUTS], [n for n, _, _ in OUTPUTS]
    y = np.array(d.get(outputs))
    assert np.array_equal(y[:6], trace[0][1][SAMPLE_STATE][3:9])
    errors, switches, times, impacts = [], [], [], []
    for k in range(len(trace) - 1):
        t, x, _, _, latches = trace[k]
        values = [*x[SAMPLE_DRIVES][6:12], float(not latches[0]), float(not latches[1])]
        assert d.set(dict(zip(inputs, values))) == 0
        assert d.do_step(t, 1e-3) == 0
        y = np.array(d.get(outputs))
        state = trace[k + 1][1][SAMPLE_STATE]
        errors.append(max(np.max(np.abs(y[:6] - state[3:9])), np.max(np.abs(y[6:12] - state[12:18]))))
        switches.append(((y[12:14] > 0.5).tolist(), (y[14:16] > 0.5).tolist()))
        times.append(trace[k + 1][0])
        impacts.append(y[OUTPUTS.index(next(o for o in OUTPUTS if o[0] == "mechanics.last_impact_time"))])
    floors = d.get(["state.anchor.floor_1", "state.anchor.floor_2"])
    d.fmu.terminate()
    d.fmu.freeInstance()
    last = {**dict(zip(outputs, y)), "floors": floors, "impacts": np.array(impacts)}
    return np.array(errors), switches, times, last


def _check_replay(path, trace, result, early, start_values=None, rounding=1e-9):
    errors, switches, times, last = _fmu_replay(path, trace, start_values)
    recorded_switches = [(list(h), list(la)) for _, _, _, h, la in trace[1:]]
    # the trace holds the latches after the controller's release, the FMU releases in doStep:
    # the milliseconds that differ are the three swings' first
    differ = [k for k, (a, b) in enumerate(zip(switches, recorded_switches)) if a != b]
    assert len(differ) == 3
    assert all(switches[k][0] == recorded_switches[k][0] for k in differ)  # the heels agree there too
    assert max(errors) < rounding  # the C run's rounding (test_run_follows_the_cosimulation)
    strikes = _heel_strikes(times, [h for h, _ in switches], [la for _, la in switches], early)
    assert np.array_equal(strikes, result.heel_strikes)
    return last


def test_fmu_follows_the_cosimulation(mechanics_fmu, walker, recorded):
    """Driven by a real co-simulation's drive outputs and knee releases, the FMU's outputs are
    the in-house mechanics' to rounding, its switches theirs every millisecond, and so the
    heel strikes the controller sees."""
    early = 0.3 * walker.control.step_time
    last = _check_replay(mechanics_fmu, recorded["trace"], recorded["result"], early)
    assert last["mechanics.events"] >= 30
    assert last["hip.y"] > 0.55
    # the impacts inside the milliseconds, located to 1e-9 s: the heel strikes, the knees'
    # latching, the toes' landings at the in-house times (the FMU tells a millisecond's last)
    python = np.array(recorded["impact_times"][1:])  # the first is co_simulate's start
    fmu = np.unique(last["impacts"][last["impacts"] >= 0])
    last_in_each_ms = np.array([g[-1] for g in np.split(python, np.nonzero(np.diff(np.floor(python / 1e-3)))[0] + 1)])
    assert len(fmu) == len(last_in_each_ms) >= 20
    assert np.max(np.abs(fmu - last_in_each_ms)) < 1e-9


def test_fmu_steps_down_as_the_cosimulation(mechanics_fmu, walker, drives_fmu, recorded):
    """A 5 mm step down at the second step (a centimetre throws the designed gait forwards),
    given as the FMU's floor profile: the swing foot moves to the lower floor where co_simulate
    moves it, and the FMU follows the in-house run."""
    heights = [0.0, 0.005, 0.0]
    trace = []
    result = co_simulate(drives_fmu, walker, fixed_point(walker).state, steps=3, floor_heights=heights, trace=trace)
    assert result.fall is None
    assert not np.array_equal(result.heel_strikes, recorded["result"].heel_strikes)  # the step down shows
    floors = {f"floor.height[{k + 1}]": h for k, h in enumerate(heights)}
    # the FMU's own Cholesky and Jacobi solves round otherwise than numpy's LAPACK under the C
    # run, and the step-down's extra contacts carry that on, by as much as the contacts happen
    # to amplify it: at the end of the 2.3 s on OpenBLAS's Haswell kernels (tests/conftest.py),
    # 6.6e-9 here, 3.2e-9 after a 4.5 mm step-down and 3e-11 to 5e-11 after 4, 4.9, 5.1, 5.5 or
    # 6 mm; with the event search before symbolic.roots.event_root 2.7e-9 here and 5.0e-9 after
    # 4.5 mm (1e-11 to 3e-11 after the others)
    last = _check_replay(mechanics_fmu, trace, result, 0.3 * walker.control.step_time, floors, rounding=1e-8)
    # both feet on the lower floor at the end: 5 mm below the first stance floor
    assert last["floors"] == [-0.005, -0.005]


def test_fmu_failure_is_typed(mechanics_fmu):
    """A contact set the mechanics cannot take: doStep returns fmi2Error with the reason logged,
    the outputs stay the last finite state (fmu_driver.Driver, which keeps the log, in a
    process of its own)."""
    from fmu.mechanics_fmu import CONSTRAINTS

    too_many = [sl.HIP, sl.HEEL["1"], sl.TOE["1"], sl.HEEL["2"], sl.TOE["2"], sl.KNEE_FLEXION["1"]]
    slots = {f"state.active[{k + 1}]": float(CONSTRAINTS.index(c) + 1) for k, c in enumerate(too_many)}
    script = f"""
import json, sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from fmu_driver import Driver
d = Driver({str(mechanics_fmu)!r})
out = {{"init": d.initialize(**{slots!r}), "step": d.do_step(0.0, 1e-3)}}
out.update(values=d.get(["hip.y", "upper_leg_1.angle"]), again=d.do_step(1e-3, 1e-3), log=d.log)
print(json.dumps(out))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert (out["init"], out["step"], out["again"]) == (0, 3, 3)  # fmi2Error, and failed stays failed
    assert any("more unilateral contacts than the compiled step's four (at t = 0 s)" in m for m in out["log"])
    assert out["values"] is not None and all(np.isfinite(out["values"]))


# --------------------------------------------------------------------------- the SSP system


def _strikes(stance, times):
    """Heel strikes [s] where the controller's stance output changes (the start counts as one)."""
    changes = np.nonzero(np.diff(stance))[0] + 1
    return np.r_[0.0, np.asarray(times)[changes]]


def test_system_is_the_cosimulation_in_its_order(system_archive, recorded):
    """The archive's three FMUs run in the in-house master's order (fmu.ssp.simulate_system,
    gauss-seidel: the mechanics and drives give their outputs, the controller samples on them,
    then every FMU steps) walk co_simulate's three steps: the same heel strikes to the
    millisecond, the mechanics' state to rounding."""
    from fmu.ssp import MECHANICS_CONNECTIONS, read_system
    from hardware.controller import SAMPLE_STATE

    assert read_system(system_archive).slot == ()
    assert len(MECHANICS_CONNECTIONS) == 30  # the 33 open connectors but the drives' torques
    trace, result = recorded["trace"], recorded["result"]
    times = [t for t, *_ in trace]
    names = ["mechanics.hip.y", "mechanics.upper_leg_1.angle", "mechanics.foot_2.rate"]
    out = simulate_system(system_archive, {}, len(trace), ["controller.stance", *names], times=times)
    assert np.array_equal(_strikes(out["controller.stance"], times), result.heel_strikes)
    states = np.array([x[SAMPLE_STATE] for _, x, *_ in trace])
    for name, column in zip(names, (1, 3, 17)):
        assert np.max(np.abs(out[name] - states[:, column])) < 1e-9, name


def simulate_system(*args, order="gauss-seidel", **kwargs):
    from fmu.ssp import simulate_system as simulate

    return simulate(*args, order=order, **kwargs)


def test_libcosim_walks_the_system(system_archive, recorded):
    """libcosim runs the archive as written (from_ssp_file; the drives' start state set as
    initial values): the virtual Meta walks its three steps.  libcosim transfers every value
    after the step, so the controller's voltages and releases reach the drives and the
    mechanics a millisecond later than in co_simulate: the heel strikes come within a few
    milliseconds of co_simulate's, not at them."""
    from fmu.mechanics_fmu import designed_start, drive_start

    walker, state = designed_start()
    starts = [f"drives.{k}={v!r}" for k, v in drive_start(walker, state).items()]
    steps = round(recorded["result"].heel_strikes[-1] / 1e-3) + 100
    outputs = ["controller.stance", "mechanics.hip.y"]
    command = [sys.executable, str(Path(__file__).with_name("libcosim_system.py")), str(system_archive), "1e-3"]
    done = subprocess.run([*command, str(steps), *starts, "--", *outputs], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["stopped"] is None
    times = (np.arange(steps) + 1) * 1e-3  # the values after each step
    strikes = _strikes(out["controller.stance"], times)
    expected = recorded["result"].heel_strikes
    assert len(strikes) == len(expected)
    # measured: 0.774, 1.607 and 2.415 s against 0.772, 1.606 and 2.393 s
    assert np.max(np.abs(strikes - expected)) < 0.03
    assert min(out["mechanics.hip.y"]) > 0.55  # walking: the hip never drops towards a fall
    # and libcosim is the in-house master on fmpy in its order (the drives' start state from
    # the archive's parameter set), to the bit
    jacobi = simulate_system(system_archive, {}, steps, outputs, order="jacobi")
    for name in outputs:
        assert np.array_equal(jacobi[name], out[name]), name


def test_generated_step_is_the_in_house_one(core, mech, walker):
    """The FMU's binary's compiled step (portable flags) gives the in-house library's numbers
    to the bit (its flags add -march=native, which changes no operation without contraction):
    the FMU's numbers part from Python's only at the events."""
    import ctypes

    from fmu.mechanics_fmu import start_state

    q, qd, active, anchors = start_state(mech, walker, fixed_point(walker).state)
    view = mech.masks(q, active, anchors)
    mode = np.zeros(mech.step_functions[0].size1_in(1))
    rng = np.random.default_rng(1)
    law = np.r_[np.zeros(6), 2000.0, 20.0, 20.0, 1.0, 0.01, 0.01, 0.0]
    iw, work = (ctypes.c_longlong * 64)(), (ctypes.c_double * 8192)()
    for _ in range(50):
        law[0:6] = rng.normal(0.0, 0.3, 6)
        mech.fill_mode(mode, view, anchors, law, hold=False)
        start = np.r_[q + rng.normal(0.0, 1e-3, 9), qd + rng.normal(0.0, 0.1, 9), rng.normal(0.0, 1.0, 9), 1e-3, 0.0]
        expected = mech._step.call_flat(start, mode)
        out = np.zeros(len(expected))
        arg, res = (ctypes.c_void_p * 8)(start.ctypes.data, mode.ctypes.data), (ctypes.c_void_p * 8)(out.ctypes.data)
        assert core.lib.seven_link_step(arg, res, iw, work, 0) == 0
        assert np.array_equal(out, expected)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--mechanics", "m.fmu", "--fmi-version", "3.0"], "the mechanics' FMU is FMI 2.0 only"),
        (["--with-mechanics", "--controller", "m.fmu"], "--with-mechanics goes with --system DIR"),
    ],
)
def test_export_refuses_what_the_mechanics_cannot_be(args, message, tmp_path, capsys):
    from fmu.export import main

    with pytest.raises(SystemExit) as code:
        main([a if a != "m.fmu" else str(tmp_path / a) for a in args])
    assert code.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "m.fmu").exists()
