"""The drives' FMU co-simulated with the seven-link mechanics through fmpy."""

import platform
import re
import shutil
import subprocess

import numpy as np
import pytest

from fmu.cosimulation import DriveFMU, VirtualMeta, co_simulate
from fmu.export import build_fmu
from hardware.controller import ControllerParameters, DriveGains, SensorParameters
from hardware.parameters import MetaHardware
from symbolic.fixed_point import fixed_point
from symbolic.realistic_walker import FALL_HIP_HEIGHT, RealisticSetup, designed_walker


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    walker = designed_walker(RealisticSetup(retraction_speed=-0.45))
    return build_fmu(tmp_path_factory.mktemp("fmu")), walker, fixed_point(walker)


def idealized(scale):
    """Frictionless drives with ``scale`` times less inertia, loops ``sqrt(scale)`` times
    stiffer, unquantized sensors and no supply limits: ideal actuators as scale grows."""
    hw = MetaHardware()
    changes = {
        "hip.motor.coulomb_friction": 0.0,
        "ankle.motor.coulomb_friction": 0.0,
        "hip.motor.rotor_inertia": hw.hip.motor.rotor_inertia / scale,
        "ankle.motor.rotor_inertia": hw.ankle.motor.rotor_inertia / scale,
        "hip.gear_inertia": hw.hip.gear_inertia / scale,
        "ankle.gear_inertia": hw.ankle.gear_inertia / scale,
        "supply.voltage": 400.0,
        "supply.current_limit": 100.0,
    }
    gains = DriveGains(hip=700.0 * scale**0.5, ankle=250.0 * scale**0.5)
    return MetaHardware.from_flat(changes), gains


def test_near_ideal_drives_approach_the_ideal_actuators_gait(setup):
    path, walker, gait = setup
    errors = []
    for scale, step in ((1.0, 1e-3), (16.0, 2.5e-4)):
        hardware, gains = idealized(scale)
        controller = ControllerParameters(sample_time=step, sensors=SensorParameters(quantize=False), gains=gains)
        result = co_simulate(path, walker, gait.state, steps=4, hardware=hardware, controller=controller, step=step)
        assert result.fall is None and len(result.step_times) == 4
        errors.append(abs(np.mean(result.step_times[1:]) / gait.step_time - 1))
    assert errors[1] < errors[0] and errors[1] < 0.03


def test_the_default_hardware_walks_with_its_sensors_and_limits(setup):
    """Meta's drives with friction, quantized encoders and SEA torque, the supply's limits."""
    path, walker, gait = setup
    result = co_simulate(path, walker, gait.state, steps=8)
    assert result.fall is None and len(result.step_times) == 8
    settled = result.step_times[3:]
    # no 24 V limp (steps alternating between 0.77 and 1.0 s): every step within 12 % of the
    # ideal gait's, their mean within 8 % (the virtual Meta walks about 5 % faster)
    assert np.all(np.abs(settled / gait.step_time - 1) < 0.12)
    assert abs(np.mean(settled) / gait.step_time - 1) < 0.08


def test_the_effective_retraction_experiment_recovers_the_desired_slope(tmp_path):
    """Fig. 6 in small: the interleg angle at heel strike against step time follows the
    desired line, so the fitted slope gives back the desired retraction speed."""
    import json
    import subprocess
    import sys

    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "fmu.experiments",
            "retraction",
            "--speeds=-0.5",
            "--steps",
            "20",
            "--out",
            str(tmp_path),
            "--workers",
            "0",
            "--json",
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    row = json.loads(done.stdout)["sweep"][0]
    assert row["fall"] is None and row["steps_walked"] == 20
    assert row["effective_retraction_speed"] == pytest.approx(-0.5, abs=0.1)
    assert (tmp_path / "fig06_effective_retraction.png").exists()


def test_the_disturbance_response_experiment_measures_eq8(tmp_path):
    """Figs. 15 and 18 in small: two trials with a 4 mm step-down; the GSN estimate of eq. (8)
    from the step-time deviations, in the range of the realistic model's 1/GSN."""
    import json
    import subprocess
    import sys

    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "fmu.experiments",
            "response",
            "--speeds=-0.5",
            "--trials",
            "2",
            "--out",
            str(tmp_path),
            "--workers",
            "0",
            "--json",
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    row = json.loads(done.stdout)["summary"][0]
    assert row["trials"] == 2 and row["falls"] == 0 and row["accepted"] >= 1
    assert 2.0 < row["median_inverse_gsn_mm"] < 6.0
    assert row["effective_retraction_speed"] == pytest.approx(-0.5, abs=0.15)
    assert {p.name for p in tmp_path.glob("fig*.png")} == {"fig15_prototype_response.png", "fig18_prototype_gsn.png"}


def test_release_decisions_from_the_compiled_step_match_the_kkt_solves(setup, monkeypatch):
    """The release test served from the compiled step's forces and rates decides as the
    numpy KKT solves of :func:`symbolic.contacts.release` do, at every state where the
    quick test asked for it (co-simulated steps: the heel-only phase asks every millisecond)."""
    from symbolic import seven_link

    path, walker, gait = setup
    served = seven_link.SevenLinkMechanics._release_at
    compared = []

    def checked(self, out, active, anchors, view):
        kept = served(self, out, active, anchors, view)
        reference = self.release(out[seven_link._Q], out[seven_link._QD], out[seven_link._U], active, anchors)
        compared.append(([c.name for c in kept], [c.name for c in reference]))
        return kept

    monkeypatch.setattr(seven_link.SevenLinkMechanics, "_release_at", checked)
    monkeypatch.setattr(seven_link, "PYTHON_EVENTS", True)  # the Python events, which call it
    co_simulate(path, walker, gait.state, steps=3)
    assert len(compared) > 50
    assert all(a == b for a, b in compared)


def test_the_co_simulated_mechanics_stop_a_knee_at_its_flexion_limit():
    """The co-simulation's mechanics (the coupling law) are the realistic walker's, with the
    knees' flexion stops: a free knee flexing at 8 rad/s meets its stop with an impact."""
    import math

    from fmu.cosimulation import coupling_law
    from symbolic.seven_link import (
        HEEL,
        HIP,
        KNEE_FLEXION,
        KNEE_FLEXION_LIMIT,
        KNEE_LATCH,
        TOE,
        RealisticWalkerParameters,
        shared_mechanics,
    )

    p = RealisticWalkerParameters()
    mech = shared_mechanics(p, coupling_law)
    q = np.zeros(9)
    q[0], q[1] = -0.6 * math.sin(0.05), p.foot_radius + 0.6 * math.cos(0.05)
    q[3] = q[4] = 0.05
    q[6] = -0.25
    q[7] = q[8] = q[6] - 1.2
    q[2] = 0.5 * (q[3] + q[6])
    qd = np.zeros(9)
    qd[7] = -8.0
    anchors = np.array([-p.heel_ankle, p.foot_length - p.heel_ankle, 0.0, 0.0, 0.0, 0.0])
    active = [HIP, KNEE_LATCH["1"], HEEL["1"], TOE["1"]]
    record = []
    *_, events, _ = mech.simulate_until(
        q, qd, active, anchors, 0.15, law_parameters=np.zeros(13), hold=False, record=record
    )
    assert events[0][1] == "impact" and events[0][2][0] == KNEE_FLEXION["2"].name and events[0][3] > 0
    assert max(r[1][6] - r[1][7] for r in record) == pytest.approx(KNEE_FLEXION_LIMIT, abs=1e-8)


def test_a_co_simulated_fall_has_its_kind(setup):
    """A 3 cm step-down throws the virtual Meta forwards: a fall, not a numerical failure."""
    from linsys.rejection import walk_on
    from symbolic.walker import Fall, FallKind, Walker

    path, walker, gait = setup
    result = co_simulate(path, walker, gait.state, steps=4, floor_heights=[0.0, 0.03, 0.0, 0.0])
    assert isinstance(result.fall, Fall) and result.fall.kind is FallKind.FORWARD is result.fall_kind
    assert result.fall.reason == f"the hip dropped below {FALL_HIP_HEIGHT} m"
    assert 0 < result.fall.time < 2 * walker.control.step_time
    assert len(result.step_times) < 4
    # the prototype as a walker: the same walk, and the random-floor trials' own counting
    meta = VirtualMeta(path, walker)
    assert isinstance(meta, Walker)
    done, fall = meta.walk(gait.state, [0.0, 0.03, 0.0, 0.0])
    assert done == len(result.step_times) and fall == result.fall
    assert walk_on(meta, gait.state, np.array([0.0, 0.03, 0.0, 0.0]))[0] == done


#: heel strikes and interleg angles (float.hex) of ten-step walks as the master loop gave them
#: before its controller was compiled and its quiet milliseconds took the mechanics' quiet
#: step: ``co_simulate`` at commit 5387838 on the cases of :func:`_same_numbers_case`, each
#: ``result.heel_strikes`` and ``result.interleg_angles`` written out with ``float.hex``. Those
#: were OpenBLAS's SkylakeX kernels' numbers, which the compiled loop gave bit for bit on them
#: (run again on an AMD EPYC with OPENBLAS_CORETYPE=SkylakeX at 61a5e3c); these are the loop's
#: on the Haswell kernels that tests/conftest.py asks for, with each event located on the part
#: that turned negative (step_loop.c) by symbolic.roots.event_root, as the previous loop
#: (tests/benchmarks/baseline_cosimulation.py) gives them bit for bit. Locating the events
#: otherwise moved the strikes by up to 30 ms and the angles by 5.5 mrad within the ten steps:
#: the walk is that sensitive, a 1e-12 rad change of the start moving the strikes of the
#: search before it by up to 17 ms and its angles by 4.3 mrad. Made again with the bias in
#: d'Alembert's form and the mass matrix factorized leaves first (symbolic.multibody: one step
#: call moves q and qd by 1.7e-14), which moved the last four strikes by up to 24 ms, and with
#: the constraint algebra in Delassus form (symbolic.seven_link.Delassus): the designed gait's
#: push-off torque moved by 3.1e-10 N m, the first interleg angle by 5e-11 rad, and the angles'
#: difference grew about sevenfold a step, to 9e-5 to 4e-4 rad by the sixth and 39 ms in the strikes
PREVIOUS_LOOP = {
    "default": (
        # heel strikes [s]
        (
            "0x0.0p+0",
            "0x1.8ac083126e97ep-1",
            "0x1.94fdf3b6458ffp+0",
            "0x1.2ed916872aed0p+1",
            "0x1.96a7ef9db20b7p+1",
            "0x1.fba5e353f7a10p+1",
            "0x1.3147ae147adc3p+2",
            "0x1.63c6a7ef9dbfap+2",
            "0x1.98a3d70a3d918p+2",
            "0x1.cc083126e9ac9p+2",
            "0x1.ffdf3b645a637p+2",
        ),
        # interleg angles at the heel strikes after the first [rad]
        (
            "0x1.2b82485cccd2cp-1",
            "0x1.246551f7ee791p-1",
            "0x1.2905051f4789bp-1",
            "0x1.246f3d279e870p-1",
            "0x1.281e23a743ba0p-1",
            "0x1.259619c5a165ap-1",
            "0x1.287a91ffdd615p-1",
            "0x1.22415c6e09e74p-1",
            "0x1.25ef4eb1ee2e1p-1",
            "0x1.247d1350f39a0p-1",
        ),
    ),
    "floors": (
        # heel strikes [s]
        (
            "0x0.0p+0",
            "0x1.8ac083126e97ep-1",
            "0x1.96c8b43957fe5p+0",
            "0x1.2851eb851ea41p+1",
            "0x1.af3b645a1c877p+1",
            "0x1.07ffffffffebcp+2",
            "0x1.3d70a3d70a3cdp+2",
            "0x1.6b020c49ba6e5p+2",
            "0x1.a71a9fbe76eeep+2",
            "0x1.dba5e353f8085p+2",
            "0x1.06f1a9fbe78bbp+3",
        ),
        # interleg angles at the heel strikes after the first [rad]
        (
            "0x1.2b82485cccd2cp-1",
            "0x1.233cf4ff03f93p-1",
            "0x1.379f0f0881b6dp-1",
            "0x1.fefdcf275a097p-2",
            "0x1.30a02f8f39d59p-1",
            "0x1.20b0b2bc36c9fp-1",
            "0x1.3e1cfec5d4828p-1",
            "0x1.10d79dea41781p-1",
            "0x1.22c3a60c2616dp-1",
            "0x1.28e67d15ebdbcp-1",
        ),
    ),
    "unquantized": (
        # heel strikes [s]
        (
            "0x0.0p+0",
            "0x1.95810624dd2f7p-1",
            "0x1.9ae147ae14685p+0",
            "0x1.347ae147adfecp+1",
            "0x1.9d70a3d70a1b0p+1",
            "0x1.02c083126e816p+2",
            "0x1.3645a1cac07fdp+2",
            "0x1.6989374bc6b78p+2",
            "0x1.9d3f7ced918b0p+2",
            "0x1.d147ae147b16fp+2",
            "0x1.02d0e56041aaep+3",
        ),
        # interleg angles at the heel strikes after the first [rad]
        (
            "0x1.278a5413cd464p-1",
            "0x1.23fe7e1b96b6fp-1",
            "0x1.25a9d38794c05p-1",
            "0x1.234575e22ce38p-1",
            "0x1.2419aa3a684a2p-1",
            "0x1.25509756bf1f9p-1",
            "0x1.2609f30f740b8p-1",
            "0x1.251a1fffbda8fp-1",
            "0x1.245617fcb070ap-1",
            "0x1.235ec635dc5dcp-1",
        ),
    ),
}


def _same_numbers_case(name):
    if name == "floors":
        return {"floor_heights": [0.0, 0.002, -0.003, 0.001, 0.0, 0.004, 0.0, -0.001, 0.0, 0.0]}
    if name == "unquantized":
        return {"controller": ControllerParameters(sensors=SensorParameters(quantize=False))}
    return {}


@pytest.mark.parametrize("name", sorted(PREVIOUS_LOOP))
def test_the_compiled_loop_walks_bit_for_bit_as_the_previous_one(setup, name):
    """Ten steps (Meta's default hardware; a rough floor; unquantized sensors): the same heel
    strikes and interleg angles to the last bit as the loop with the Python controller and
    every millisecond through simulate_until."""
    path, walker, gait = setup
    result = co_simulate(path, walker, gait.state, steps=10, **_same_numbers_case(name))
    strikes, angles = PREVIOUS_LOOP[name]
    assert result.fall is None
    assert [float(v).hex() for v in result.heel_strikes] == list(strikes)
    assert [float(v).hex() for v in result.interleg_angles] == list(angles)


@pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64") or shutil.which("gcc") is None, reason="x86-64 assembly from gcc"
)
def test_the_compiled_steps_fuse_no_multiply_add(setup, tmp_path):
    """The C of the co-simulation's own step for the double-support set, assembled with the
    library's flags, holds no fused multiply-add: its numbers are the CasADi graph's, as the
    generic step's are. GCC 12's SLP vectorizer fused four a*b+-c pairs of it into
    vfmaddsub/vfmsubadd despite -ffp-contract=off (1.4e-14 off, which parted the walk above
    from the previous loop's after seven steps); symbolic.compiled.DEFAULT_CFLAGS turns it off."""
    from fmu.cosimulation import coupling_law
    from symbolic.compiled import _cflags, dense, generate_source
    from symbolic.seven_link import C_CONSTRAINTS, shared_mechanics

    _, walker, gait = setup
    m = shared_mechanics(walker.parameters, coupling_law)
    q, _, _, anchors, _ = walker.section_state(gait.state)
    # just after heel strike: the leading heel down, the trailing foot on its toe
    double_support = [c for c in C_CONSTRAINTS if c.name in ("hip", "knee_1", "knee_2", "heel_1", "toe_2")]
    view = m.masks(q, double_support, anchors)
    source = generate_source([dense(f) for f in m._specialized_functions(view, "probe")], "probe", tmp_path)
    assembly = tmp_path / "probe.s"
    subprocess.run(["gcc", *_cflags(), "-S", str(source), "-o", str(assembly)], check=True)
    fused = re.findall(r"\bvfn?m(?:add|sub)\w*|\bvfm(?:addsub|subadd)\w*", assembly.read_text())
    assert fused == []


def test_a_run_leaves_no_unpacked_fmu_behind(setup, tmp_path, monkeypatch):
    import tempfile

    path, walker, gait = setup
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    result = co_simulate(path, walker, gait.state, steps=1)
    assert result.fall is None and len(result.step_times) == 1
    assert list(tmp_path.iterdir()) == []
    # the folder lives as long as its master, also when the master's user fails
    drives = DriveFMU(path, MetaHardware())
    unpacked = list(tmp_path.iterdir())
    assert len(unpacked) == 1 and (unpacked[0] / "modelDescription.xml").exists()
    with pytest.raises(RuntimeError, match="a failing user"):
        with drives:
            drives.start(np.zeros(9), np.zeros(9))
            raise RuntimeError("a failing user")
    assert list(tmp_path.iterdir()) == []
    drives.close()  # a second close does nothing


def test_the_step_map_continues_the_walk(setup):
    """Two steps of the virtual Meta's step map from its section after 20 steps walk as the
    co-simulation walks steps 21 and 22: step times from impact to impact within the
    millisecond by which the controller's heel switch follows the impact, each next state
    on the section (a clock phase inside its millisecond)."""
    from symbolic.walker import Fall, FallKind

    path, walker, gait = setup
    meta = VirtualMeta(path, walker)
    v = meta.nominal_state
    assert v.shape == (len(meta.state_names),) == (31,)
    walked = meta.trial(gait.state, np.zeros(meta.settling_steps + 2)).step_times[meta.settling_steps :]
    for expected in walked:
        step = meta.step(v)
        assert not step.fell and abs(step.step_time - expected) < 1e-3
        assert 0 < step.next_state[-1] <= 1e-3 and step.output("interleg_angle") == pytest.approx(abs(v[1]), abs=0.03)
        v = step.next_state
    # a phase outside its millisecond is no state on the section: a typed result, not a NaN
    off = v.copy()
    off[-1] = 2e-3
    assert isinstance(meta.step(off), Fall) and meta.step(off).kind is FallKind.OFF_SECTION
    with pytest.raises(ValueError, match="31 finite numbers"):
        meta.step(v[:6])


def test_a_cycle_of_two_steps_is_the_step_map_twice():
    """:class:`~fmu.cosimulation.Cycle` on the simple walker: the fixed point of its two-step
    map is the walker's, its multipliers are theirs squared, its chained Jacobian matches a
    finite difference, and its outputs are each step's."""
    from fmu.cosimulation import Cycle
    from linsys.floquet import floquet_analysis
    from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters

    walker = SimpleWalker(SimpleWalkerParameters(retraction_speed=-0.35))
    one = fixed_point(walker)
    cycle = Cycle(walker, 2)
    two = fixed_point(cycle, guess=one.state)
    assert np.max(np.abs(two.state - one.state)) < 1e-9
    assert two.step_time == pytest.approx(2 * one.step_time, rel=1e-10)
    assert two.step.output("step_time_2") == pytest.approx(one.step_time, rel=1e-10)
    squared = sorted(abs(m.multiplier) ** 2 for m in floquet_analysis(walker, one).modes)
    assert sorted(abs(m.multiplier) for m in floquet_analysis(cycle, two).modes) == pytest.approx(squared, abs=1e-9)
    v, h, eps = one.state + 1e-3, 1e-3, 1e-6
    J = cycle.step(v, h, jacobian=True).jacobian
    for i in range(len(v) + 1):
        x = np.append(v, h)
        x[i] += eps
        up = cycle.step(x[:-1], x[-1]).values
        x[i] -= 2 * eps
        down = cycle.step(x[:-1], x[-1]).values
        # the step map's events are located to about 1e-11: a difference of 1e-6 is good to about 1e-5
        assert np.max(np.abs((up - down) / (2 * eps) - J[:, i])) < 1e-5 * max(1.0, np.max(np.abs(J[:, i])))


def _jumping_meta(jump_at):
    """A VirtualMeta whose step is the linear map ``v -> A v`` plus a jump of 1e-3 in every
    output once ``v[0]`` passes ``jump_at`` (a sample crossed), for its differences alone."""
    from symbolic.walker import Step

    class Jumping(VirtualMeta):
        sample_time = 1e-3  # the controller's, without an FMU behind it

    meta = object.__new__(Jumping)
    A = np.random.default_rng(4).normal(size=(35, 32)) * 0.3

    def values(v, h):
        x = np.append(v, h)
        out = A @ x + (1e-3 if v[0] > jump_at else 0.0)
        return Step(out[:31], float(out[31]), 0.0, out, {"next_state": slice(0, 31)})

    meta._step_values = values
    return meta, A


@pytest.mark.parametrize("offset, straddles", [(None, False), (0.6, False), (1e-5, True)])
def test_a_difference_that_straddles_a_samples_jump_is_taken_again_on_a_smaller_step(offset, straddles):
    """VirtualMeta.differences on a map with a jump: a central difference across it would be
    off by jump / (2 eps) (1e-3 / 2e-8 here).  A jump inside the first step on one side
    (0.6 of it) is left out by the smaller steps, and the Jacobian is the map's; one closer
    than the smallest step tried (1e-5 of it) stays, and the error says so."""
    v = np.full(31, 0.5)
    eps = VirtualMeta.difference_step * 0.5  # theta's step: its scale is |theta|
    meta, A = _jumping_meta(np.inf if offset is None else v[0] + offset * eps)
    J, error, column = meta.differences(v, 0.0, meta._step_values(v, 0.0))
    assert (error > VirtualMeta.fold_tolerance) == straddles
    if straddles:
        assert column == 0
    if not straddles:
        assert np.max(np.abs(J - A)) < 1e-6 and error < 1e-6
    else:
        assert np.max(np.abs(J[:, 0] - A[:, 0])) > 1.0  # the error flags a column that is not a derivative
        assert np.max(np.abs(J[:, 1:] - A[:, 1:])) < 1e-6


#: the one-step cycle of the phase held at 0.5 ms (exact sensors, desired -0.45), to 4 decimals
ONE_STEP_CYCLE = [
    0.3305, -0.5719, -1.0664, 0.3076, -0.8409, 0.0, 0.6295, -58.8584, 32.2785, -0.3574,
    29.2266, 20.4488, 0.1873, 22.1767, 69.8846, 1.3618, 0.4084, 2.2241, -0.5722, 0.317,
    0.2408, 0.3085, 0.2466, 0.7567, -0.5718, 0.3174, 0.2403, 0.3147, 0.2484, 0.7571,
]  # fmt: skip


def test_with_its_clock_phase_held_the_virtual_meta_locks_onto_a_cycle(setup):
    """The virtual Meta's step map expands along its clock phase; held, the rest of its state
    (exact sensors, desired -0.45) settles onto a cycle whose length depends on the phase: four
    steps at 0.25 ms (repeating to 1e-6 after 40 steps, not after one or two), and at 0.5 ms one
    step or three, two attractors of the same map. The settled start the code before the
    d'Alembert bias gave (symbolic.multibody) went to the one-step cycle, today's goes to the
    three-step one, and today's map takes the earlier start to the one-step cycle too: which of
    them a start meets depends on its last bits, so both are asserted by their own starts.
    tests/benchmarks/virtual_meta_gait.py takes the cycles' fixed points and multipliers."""
    from fmu.cosimulation import AtClockPhase

    path, walker, gait = setup
    meta = VirtualMeta(path, walker, controller=ControllerParameters(sensors=SensorParameters(quantize=False)))
    settled = meta.settle(gait.state)[:-1]
    repeats = {}
    for phase, start in ((5e-4, settled), (5e-4, np.array(ONE_STEP_CYCLE)), (2.5e-4, settled)):
        held = AtClockPhase(meta, phase)
        states = [start]
        for _ in range(40):
            states.append(held.step(states[-1]).next_state)
        repeats[phase, start is settled] = [np.max(np.abs(states[-1] - states[-1 - p])) for p in (1, 2, 3, 4)]
    assert min(repeats[5e-4, True][0], repeats[5e-4, True][2]) < 1e-6  # one step or three
    assert repeats[5e-4, False][0] < 1e-6
    assert min(repeats[2.5e-4, True][:2]) > 1e-3 and repeats[2.5e-4, True][3] < 1e-6
    with pytest.raises(ValueError, match="phase must lie"):
        AtClockPhase(meta, 0.0)
