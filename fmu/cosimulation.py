"""The master algorithm: Meta's drives (the FMU, through fmpy) co-simulated with the seven-link mechanics.

Every communication step of 1 ms (a Jacobi scheme, both sides from the state at the
step's start):

1. the controller (:class:`hardware.controller.MetaController`) reads its sensors and
   sets the three motor voltages;
2. the FMU gets the voltages and the joints' angles and rates, held over the step, and
   advances its drives;
3. the mechanics advance with each joint driven by its coupling spring and damper to the
   drive's position at the step's start, extrapolated with the drive's rate, and handle
   every contact event inside the step (the realistic walker's mechanics, with its knee
   stops: hyperextension, latch and flexion).

The couplings' springs sit in the mechanics, on the light side: the drives are heavy (the
motor's inertia times the ratio squared), so holding their motion over a millisecond is
accurate, while a foot on its 20 N m/rad series elastic element swings at about 60 Hz and
would not survive a torque held for a millisecond.
"""

from __future__ import annotations

import ctypes
import functools
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca
import numpy as np

from hardware.controller import (
    SAMPLE_DRIVES,
    SAMPLE_INPUTS,
    SAMPLE_LAW,
    SAMPLE_READ_Q,
    SAMPLE_READ_QD,
    SAMPLE_STATE,
    SAMPLE_TIME,
    SAMPLE_TRAILING_ANKLE,
    ControllerParameters,
    MetaController,
    joint_angles,
    sample_function,
)
from hardware.dynamics import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES
from hardware.parameters import MetaHardware
from symbolic.compiled import compile_library
from symbolic.realistic_walker import FALL_HIP_HEIGHT, SECTION_CONTACTS, WALK_HIP_LOW, fall_reason, relabel
from symbolic.seven_link import HEEL, KNEE_LATCH, KNEE_STOP, TOE, quiet_end, shared_mechanics
from symbolic.walker import Fall, FallKind, Step, Walker


def coupling_law() -> ca.Function:
    """Torque law of the co-simulated mechanics: ``(t, q, qd, p) -> u``, with
    ``p = (drive angles (3), drive rates (3), stiffnesses (3), dampings (3), t0)``."""
    t, q, qd = ca.SX.sym("t"), ca.SX.sym("q", 9), ca.SX.sym("qd", 9)
    p = ca.SX.sym("p", 13)
    angles = ca.vertcat(q[6] - q[3], q[5] - q[4], q[8] - q[7])
    rates = ca.vertcat(qd[6] - qd[3], qd[5] - qd[4], qd[8] - qd[7])
    drive, drive_rate, k, d, t0 = p[0:3], p[3:6], p[6:9], p[9:12], p[12]
    torque = k * (drive + drive_rate * (t - t0) - angles) + d * (drive_rate - rates)
    return ca.Function("coupling_law", [t, q, qd, p], [torque])


@dataclass(frozen=True)
class CoSimulationResult:
    """Heel strikes [s] and the step times between them, the interleg angle at each heel strike
    after the first [rad, magnitude]; ``fall`` the walkers' own typed :class:`~symbolic.walker.Fall`
    or None: forward or backward by the hip's motion when the hip dropped below
    :data:`~symbolic.realistic_walker.FALL_HIP_HEIGHT`,
    NUMERICAL when the mechanics or the drives could not go on (no admissible contact set, a
    non-finite state, an FMU error), its ``time`` into the step [s]; ``time`` when the run
    ended [s]."""

    heel_strikes: np.ndarray
    interleg_angles: np.ndarray
    fall: Fall | None
    time: float

    @property
    def fall_kind(self) -> FallKind | None:
        return self.fall.kind if self.fall is not None else None

    @property
    def step_times(self) -> np.ndarray:
        return np.diff(self.heel_strikes)


@functools.lru_cache(maxsize=None)
def _millisecond_library(mechanics) -> dict:
    """:func:`millisecond_function` for each stance and sensor setting, in one library per
    mechanics (compiled once; the library cache keeps it)."""
    functions = [
        millisecond_function(mechanics, sample_function(stance, quantize))
        for stance in ("A", "B")
        for quantize in (True, False)
    ]
    return compile_library(functions, "meta_millisecond")


def millisecond_function(mechanics, sample: ca.Function) -> ca.Function:
    """A quiet millisecond of the co-simulation as one Function ``(x, mode, clock) ->
    (sample out, start end, step end, quiet)``: the controller's compiled sample ``sample`` on its
    input ``x`` (:func:`hardware.controller.sample_function`), and the mechanics' start and
    step (:attr:`~symbolic.seven_link.SevenLinkMechanics.step_functions`) with the coupling
    law's parameters taken from the drives' outputs in ``x`` and ``clock = (t, h)``, and
    whether the two ends show no event (:func:`~symbolic.seven_link.quiet_end`).

    The three are called, not inlined, so that the numbers are those of the separate calls:
    the same generated code on the same inputs."""
    start, step = mechanics.step_functions
    x = ca.MX.sym("x", sample.size1_in(0))
    mode = ca.MX.sym("mode", start.size1_in(1))
    clock = ca.MX.sym("clock", 2)
    t, h = clock[0], clock[1]
    _, law, hold_at = mechanics.mode_layout()
    drives = x[SAMPLE_DRIVES]
    # the coupling law's parameters: the drives' angles and rates at the step's start, the
    # springs and dampers (kept in the mode vector), the start time
    mode_now = ca.vertcat(mode[:law], drives[6:12], mode[law + 6 : hold_at - 1], t, mode[hold_at:])
    q, qd = x[SAMPLE_STATE][:9], x[SAMPLE_STATE][9:]
    begun = start(ca.vertcat(q, qd, ca.MX.zeros(10), t), mode_now)
    ended = step(ca.vertcat(begun[:27], h, t), mode_now)
    name = sample.name().replace("meta_sample", "meta_millisecond")
    return ca.Function(name, [x, mode, clock], [sample(x), begun, ended, quiet_end(begun, ended)])


@functools.lru_cache(maxsize=None)
def _model_description(path: str, modified: int, size: int):
    """The model description of the FMU at ``path``, read once per process (keyed by the
    file's modification time and size, so that a rebuilt FMU is read again)."""
    from fmpy import read_model_description

    return read_model_description(path)


class DriveFMU:
    """The FMU's drives through fmpy's public FMI 2.0 interface (:class:`fmpy.fmi2.FMU2Slave`).

    The per-millisecond calls are fmpy's own wrappers of the C functions (``fmi2SetReal``,
    ``fmi2DoStep``, ``fmi2GetReal``, which check the status), given value-reference and
    value arrays allocated once: fmpy's ``setReal``/``getReal`` build both on every call,
    which took 14 us a millisecond against 8 us (7.6 us calling the C functions directly).

    Each instance unpacks the FMU into its own temporary folder and :meth:`close` removes it
    (also when a use ``with DriveFMU(...) as fmu`` ends in an error)."""

    def __init__(self, path: Path, hardware: MetaHardware):
        import shutil

        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference

        path = Path(path).resolve()
        stat = path.stat()
        md = _model_description(str(path), stat.st_mtime_ns, stat.st_size)
        self._dir, self._instantiated = extract(path), False
        try:
            self.fmu = FMU2Slave(
                guid=md.guid,
                unzipDirectory=self._dir,
                modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="meta",
            )
            self.fmu.instantiate()
        except BaseException:
            shutil.rmtree(self._dir, ignore_errors=True)
            raise
        self._instantiated = True
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.parameters = [(vr[n], v) for n, v in hardware.flat().items()]
        self.inputs = [vr[n] for n in INPUT_NAMES]
        self.outputs = [vr[n] for n in OUTPUT_NAMES]
        self.states = [vr[n] for n in STATE_NAMES]
        self._set, self._get, self._do = self.fmu.fmi2SetReal, self.fmu.fmi2GetReal, self.fmu.fmi2DoStep
        self._component = self.fmu.component
        self._in_vr = (fmi2ValueReference * len(self.inputs))(*self.inputs)
        self._in_values = (fmi2Real * len(self.inputs))()
        self._out_vr = (fmi2ValueReference * len(self.outputs))(*self.outputs)
        self._out_values = (fmi2Real * len(self.outputs))()
        self._in_view = np.frombuffer(self._in_values, dtype=np.float64)
        self._out_view = np.frombuffer(self._out_values, dtype=np.float64)
        self._n_in, self._n_out = len(self.inputs), len(self.outputs)

    def start(self, states, inputs):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.setReal([r for r, _ in self.parameters], [v for _, v in self.parameters])
        self.fmu.setReal(self.states, list(states))
        self.fmu.setReal(self.inputs, list(inputs))
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    @staticmethod
    def _failed(exc) -> RuntimeError:
        """fmpy's exception for a status worse than fmi2Warning, as the mechanics' failures are
        (co_simulate reports it as a NUMERICAL fall)."""
        return RuntimeError(f"the drives' FMU: {exc}")

    def states_now(self) -> np.ndarray:
        """The nine drive states (:data:`~hardware.dynamics.STATE_NAMES`), a copy."""
        from fmpy.fmi1 import FMICallException

        try:
            return np.array(self.fmu.getReal(self.states))
        except FMICallException as exc:
            raise self._failed(exc) from None

    def outputs_now(self) -> np.ndarray:
        """The twelve outputs (:data:`~hardware.dynamics.OUTPUT_NAMES`) in a buffer that the
        next call overwrites."""
        from fmpy.fmi1 import FMICallException

        try:
            self._get(self._component, self._out_vr, self._n_out, self._out_values)
        except FMICallException as exc:
            raise self._failed(exc) from None
        return self._out_view

    def step(self, t, h, inputs):
        from fmpy.fmi1 import FMICallException

        self._in_view[:] = inputs
        try:
            self._set(self._component, self._in_vr, self._n_in, self._in_values)
            self._do(self._component, t, h, 1)
        except FMICallException as exc:
            raise self._failed(exc) from None

    def bind(self, outputs: np.ndarray, inputs: np.ndarray):
        """``(get, advance)`` on pointers taken once: ``get()`` writes the twelve outputs into
        ``outputs``, ``advance(t, h)`` sets the nine inputs from ``inputs`` and steps the drives
        from ``t`` by ``h`` (views of a caller's buffers, which must outlive the calls)."""
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import fmi2Real

        for a, n in ((outputs, self._n_out), (inputs, self._n_in)):
            if a.dtype != np.float64 or not a.flags.c_contiguous or a.size != n:
                raise ValueError(f"the drives' FMU: a buffer of {n} contiguous doubles expected")
        out_ptr = ctypes.cast(outputs.ctypes.data, ctypes.POINTER(fmi2Real))
        in_ptr = ctypes.cast(inputs.ctypes.data, ctypes.POINTER(fmi2Real))
        get_real, set_real, do_step, component = self._get, self._set, self._do, self._component
        out_vr, in_vr, n_out, n_in, failed = self._out_vr, self._in_vr, self._n_out, self._n_in, self._failed

        def get():
            try:
                get_real(component, out_vr, n_out, out_ptr)
            except FMICallException as exc:
                raise failed(exc) from None

        def advance(t, h):
            try:
                set_real(component, in_vr, n_in, in_ptr)
                do_step(component, t, h, 1)
            except FMICallException as exc:
                raise failed(exc) from None

        get.buffers = advance.buffers = (outputs, inputs)
        return get, advance

    def close(self):
        """End the simulation, free the instance and its library, and remove the unpacked FMU."""
        import shutil

        if self._instantiated:
            self._instantiated = False
            try:
                self.fmu.terminate()
                self.fmu.freeInstance()
            finally:
                shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


#: the nine drive states, the nine inputs the FMU holds and the six drive angles and rates of
#: the coupling law in the order of :class:`MetaSection`'s vector: leg-indexed entries, the
#: hip's (leg 2's thigh against leg 1's) changing sign and the ankles trading places when the
#: legs are relabelled
_DRIVE_STATES_SWAP = np.array([0, 1, 2, 6, 7, 8, 3, 4, 5]), np.array([-1.0] * 3 + [1.0] * 6)
_PER_DRIVE_SWAP = np.array([0, 2, 1, 3, 5, 4, 6, 8, 7]), np.array([-1.0, 1.0, 1.0] * 3)


def _swap_drives(values, layout) -> np.ndarray:
    order, sign = layout
    values = np.asarray(values, dtype=float)
    return sign[: len(values)] * values[order[: len(values)]]


@dataclass(frozen=True)
class MetaSection:
    """The virtual Meta's state on the section: just before a heel impact, legs relabelled
    so that the landing leg is leg 1 (the realistic walker's section, extended by what the
    hardware and the 1 kHz controller carry across it).

    ``mechanics``: the realistic walker's section coordinates (theta, phi, thetadot,
    phidot, foot_rate, floor_offset); ``drives``: the FMU's nine states at the end of the
    millisecond of the impact (the drives step a whole millisecond at its start);
    ``inputs``: the nine inputs the FMU holds over that millisecond (its outputs at the next
    sample depend on them); ``coupling``: the drives' angles and rates at that
    millisecond's start, which the coupling springs follow; ``phase``: the impact's time
    into its millisecond [s], in (0, sample time].  The controller carries nothing else
    over a heel strike: the heel switch closes at the next sample, which resets its law
    (the push-off's) and its clock."""

    mechanics: np.ndarray
    drives: np.ndarray
    inputs: np.ndarray
    coupling: np.ndarray
    phase: float

    @property
    def vector(self) -> np.ndarray:
        return np.concatenate([self.mechanics, self.drives, self.inputs, self.coupling, [self.phase]])

    @classmethod
    def from_vector(cls, v) -> "MetaSection":
        v = np.asarray(v, dtype=float)
        return cls(v[:6].copy(), v[6:15].copy(), v[15:24].copy(), v[24:30].copy(), float(v[30]))


#: the virtual Meta's step map's own rounding, in each output's scale: last-bit changes of every
#: coordinate move its outputs by up to 1.1e-10 (events located to 1e-12 s, at the held-phase
#: cycle of desired -0.45); a difference of 1e-6 of a scale carries 1e-4 of it
MAP_NOISE = 1e-10

#: the names of :attr:`MetaSection.vector`'s entries
SECTION_NAMES = (
    ("theta", "phi", "thetadot", "phidot", "foot_rate", "floor_offset")
    + tuple(f"drive.{n}" for n in STATE_NAMES)
    + tuple(f"held.{n}" for n in INPUT_NAMES)
    + tuple(f"coupling.{d}.{n}" for n in ("drive_angle", "drive_rate") for d in ("hip", "ankle_1", "ankle_2"))
    + ("clock_phase",)
)


def _stacked(**outputs) -> tuple:
    """``(values, index)`` of a :class:`~symbolic.walker.Step`: the named outputs (numbers or
    arrays) stacked in the order given, and each name's slice of them."""
    index, parts, start = {}, [], 0
    for name, value in outputs.items():
        part = np.atleast_1d(np.asarray(value, dtype=float))
        index[name], start = slice(start, start + len(part)), start + len(part)
        parts.append(part)
    return np.concatenate(parts), index


def _landing(swing_side: str):
    """The master's stop just before the swing heel's impact with the swing knee latched."""
    heel, latch = HEEL[swing_side].name, KNEE_LATCH[swing_side]

    def landing(q, qd, active, new) -> bool:
        return any(c.name == heel for c in new) and latch in active

    return landing


def _section_at_impact(walker, mech, q, qd, active, anchors, stance, phase, drives, coupling, inputs):
    """``(MetaSection, step length [m], interleg angle [rad])`` just before the swing heel's
    impact, or the reason why the state is not on the section."""
    swing = "1" if stance == "B" else "2"
    rolled = mech.terms(q, qd, np.zeros(3), anchors)[6]
    r = walker.parameters.foot_radius

    def heel_x(leg):  # contact points lie below the heel circles' centres
        return rolled[0] - r * q[5] if leg == "1" else rolled[2] - r * q[8]

    length, interleg = float(heel_x(swing) - heel_x("2" if swing == "1" else "1")), float(abs(q[6] - q[3]))
    drives, inputs, coupling = np.array(drives, float), np.array(inputs, float), np.array(coupling, float)
    if stance == "A":  # leg 2 lands: relabel
        q, qd, active, anchors = relabel(q, qd, active, anchors)
        drives = _swap_drives(drives, _DRIVE_STATES_SWAP)
        inputs, coupling = _swap_drives(inputs, _PER_DRIVE_SWAP), _swap_drives(coupling, _PER_DRIVE_SWAP)
    names = {c.name for c in active}
    if names != set(SECTION_CONTACTS) or KNEE_LATCH["2"] not in active:
        return (
            f"the heel landed with contacts {sorted(names)}, off the section (both knees latched, the "
            "trailing foot flat)"
        )
    section = MetaSection(walker.coordinates(q, qd, anchors), drives, inputs, coupling, float(phase))
    return section, length, interleg


def co_simulate(
    fmu_path,
    walker,
    state,
    steps: int,
    hardware: MetaHardware | None = None,
    controller: ControllerParameters | None = None,
    step: float = 1e-3,
    max_time: float | None = None,
    floor_heights=None,
    timings: dict | None = None,
    trace: list | None = None,
) -> CoSimulationResult:
    """Walk ``steps`` steps from the realistic walker's section state ``state``.

    ``walker`` (a :class:`~symbolic.realistic_walker.RealisticWalker`) gives the Table I
    mechanics, the controller's gait parameters and the start; the drives start in
    equilibrium with the torques the controller asks for.  ``step`` is the communication
    step and the controller's sample time [s].  ``floor_heights`` [m, step-down positive]:
    the floor under each step's landing foot, below the stance foot's; the swing foot moves
    to it once it is clear of both floors.  The result holds the heel strikes as the
    controller detected them, and the reason of a fall (None if it walked ``steps``
    steps).  ``timings``: a dict that receives the wall time [s] spent in the FMU (its three
    calls), in the compiled millisecond, in the rest of the mechanics (the test of the
    compiled ends, the milliseconds with an event) and in the rest of the controller (its
    phase logic), for the benchmark.  ``trace``: a list that receives per millisecond what the
    controller read and commanded, ``(t, sample input, FMU inputs, heel switches (legs 1, 2),
    knee latches (legs 1, 2))`` (copies; :func:`fmu.controller_fmu.replay` feeds it back).

    Every millisecond is first one compiled call (:func:`millisecond_function`): the
    controller's sample (sensors, torque law, voltages) and the mechanics' start and step
    over the millisecond.  The controller's phase decisions are a few comparisons on its
    readings; one that changes the law, the stance, the contacts or the floor calls it
    again.  When the mechanics' ends show no event (:func:`~symbolic.seven_link.quiet_end`)
    the step's end is the next state, as
    :meth:`~symbolic.seven_link.SevenLinkMechanics.simulate_until` would give it; otherwise
    that general integration runs the millisecond from the same start."""
    heights = np.zeros(steps) if floor_heights is None else np.asarray(floor_heights, dtype=float)
    if heights.shape != (steps,) or not np.all(np.isfinite(heights)):
        raise ValueError(f"floor_heights must hold {steps} finite heights, got shape {heights.shape}")
    return _master(fmu_path, walker, state, heights, hardware, controller, step, max_time, timings, trace)[0]


def _master(
    fmu_path,
    walker,
    state,
    heights,
    hardware=None,
    controller=None,
    step=1e-3,
    max_time=None,
    timings=None,
    trace=None,
    resume: "MetaSection | None" = None,
    stop_at_impact: bool = False,
):
    """The master loop of :func:`co_simulate`: ``(result, section, the start's impact loss [J])``.

    It starts from the realistic walker's section state ``state`` as :func:`co_simulate`
    does, or, with ``resume``, from the virtual Meta's own section (:class:`MetaSection`;
    ``state`` unused).  With ``stop_at_impact`` it ends just before the heel impact that
    would end the last step and returns the section there (None when it fell or ended
    elsewhere)."""
    in_fmu = in_mechanics = in_controller = in_compiled = 0.0
    steps = len(heights)
    hardware = hardware or MetaHardware()
    controller = controller or ControllerParameters(sample_time=step)
    mech = shared_mechanics(walker.parameters, coupling_law)
    ctrl = MetaController(walker.control, hardware, controller)
    drives = [hardware.hip, hardware.ankle, hardware.ankle]
    # the coupling law's parameters: the springs and dampers stay, the drives' angles and rates
    # and the step's start the compiled millisecond takes from x and the clock
    coupling = np.zeros(13)
    coupling[6:9] = [d.stiffness for d in drives]
    coupling[9:12] = [d.damping for d in drives]
    q, qd, active, anchors, pending = walker.section_state(state if resume is None else resume.mechanics)
    qd, active, landed = mech.make_contacts(q, qd, active, list(pending), anchors)
    q, qd = mech.project(q, qd, active, anchors)
    if resume is None:
        ctrl.stance = "B"
        ctrl.heel_strike(0.0, q)
        angles, rates = joint_angles(q, qd)
        torques = ctrl.desired_torques(0.0, q, qd)
        x0 = []
        for d, a, r, tau in zip(drives, angles, rates, torques):
            x0 += [
                tau / (d.efficiency * d.ratio * d.motor.torque_constant),
                d.ratio * (a + tau / d.stiffness),
                d.ratio * r,
            ]
        inputs0, strikes = [0.0, 0.0, 0.0, *angles, *rates], [0.0]
    else:
        # the heel landed at ``impact`` into the millisecond that ends at t = 0; the drives are
        # already at t = 0 and the mechanics follow them to it, coupled to the drives' state
        # at the millisecond's start, as the master's millisecond with that event does
        impact = resume.phase - step
        if impact < 0:
            law = coupling.copy()
            law[0:6], law[12] = resume.coupling, -step
            q, qd, active, anchors = mech.simulate_until(
                q,
                qd,
                active,
                anchors,
                -impact,
                dt=step,
                law_parameters=law,
                hold=False,
                start_time=impact,
                consistent=True,
            )[:4]
        # the controller between its last sample in the swing and the heel switch's closing:
        # nothing of the swing's law survives the heel strike it is about to see
        ctrl.stance, ctrl.phase = "B", "swing"
        ctrl.heel_strike_time = impact - walker.control.step_time
        x0, inputs0, strikes = list(resume.drives), list(resume.inputs), []
    # the buffers of the compiled millisecond: the sample's input x (with the state (q, qd),
    # the drives' outputs and the law's parameters in it), the mechanics' mode and clock
    # (t, h); its outputs, the sample's (with the FMU's inputs in it) and the mechanics' ends
    variant = "quantized" if controller.sensors.quantize else "exact"
    functions = _millisecond_library(mech)
    x, clock = ctrl.sample_input(), np.zeros(2)
    mode = np.zeros(functions[f"meta_millisecond_A_{variant}"].function.size1_in(1))
    sampled = np.zeros(SAMPLE_TRAILING_ANKLE + 1)
    n_end = mech.step_functions[1].size1_out(0)
    begun, ended, quiet = np.zeros(n_end), np.zeros(n_end), np.zeros(1)
    calls = {
        stance: functions[f"meta_millisecond_{stance}_{variant}"].bind([x, mode, clock], [sampled, begun, ended, quiet])
        for stance in ("A", "B")
    }
    state = x[SAMPLE_STATE]  # (q, qd), in place
    state[:9], state[9:] = q, qd
    q, qd = state[:9], state[9:]
    interleg, t, fall, kind, section = [], 0.0, None, None, None
    level_set = False  # has this step's swing foot moved to its landing floor?
    horizon = max_time if max_time is not None else 2.0 * steps * walker.control.step_time
    early = 0.3 * walker.control.step_time  # no heel strike this soon after the last one
    names_of, names = None, set()
    mode_of, view = (None, None), None  # the active set and anchors the mode holds
    law_of = None  # the law's parameters x holds
    perf_counter = time.perf_counter

    def refresh():
        nonlocal mode_of, view, law_of, in_compiled
        if mode_of[0] is not active or mode_of[1] is not anchors:
            try:
                view = mech.masks(q, active, anchors)
            except (RuntimeError, np.linalg.LinAlgError):  # simulate_until tells the failure
                view = None
            else:
                mech.fill_mode(mode, view, anchors, coupling, hold=False)
            mode_of = (active, anchors)
        if law_of is not ctrl.law:
            x[SAMPLE_LAW], law_of = ctrl.law, ctrl.law
        begin = perf_counter()
        calls[ctrl.stance]()
        in_compiled += perf_counter() - begin

    fmu = DriveFMU(Path(fmu_path), hardware)
    try:
        fmu.start(x0, inputs0)
        get_drives, advance_drives = fmu.bind(x[SAMPLE_DRIVES], sampled[SAMPLE_INPUTS])
    except BaseException:
        fmu.close()
        raise
    try:
        while len(strikes) <= steps and t < horizon:
            start_of_sample = perf_counter()
            get_drives()
            got = perf_counter()
            x[SAMPLE_TIME] = t - ctrl.heel_strike_time
            end_time = t + step
            h = min(step, end_time - t)
            clock[0], clock[1] = t, h
            refresh()
            if active is not names_of:
                names_of, names = active, {c.name for c in active}
            swing_side = "1" if ctrl.stance == "B" else "2"
            if ctrl.push_off_over(sampled[SAMPLE_TRAILING_ANKLE]):
                ctrl.start_swing(t, sampled[SAMPLE_READ_Q], sampled[SAMPLE_READ_QD])
                active = [KNEE_STOP[swing_side] if c.name == f"knee_{swing_side}" else c for c in active]
                level_set = False
                refresh()  # the swing's law, the unlatched knee
            elif ctrl.phase == "swing":
                if (
                    f"heel_{swing_side}" in names
                    and KNEE_LATCH[swing_side] in active
                    and t - ctrl.heel_strike_time > early
                ):
                    ctrl.heel_strike(t, sampled[SAMPLE_READ_Q])
                    strikes.append(t)
                    interleg.append(abs(q[6] - q[3]))
                    x[SAMPLE_TIME] = t - ctrl.heel_strike_time
                    refresh()  # the new stance's push-off
                elif not strikes:
                    fall = "the heel switch did not close in the first sample after the heel's impact"
                    kind = FallKind.OFF_SECTION
                    break
                elif not level_set and f"heel_{swing_side}" not in names and f"toe_{swing_side}" not in names:
                    # the floor levels are anchors 4 (foot 1) and 5 (foot 2)
                    own, other = (4, 5) if swing_side == "1" else (5, 4)
                    landing = anchors[other] - heights[len(strikes) - 1]
                    gaps = mech.terms(q, qd, np.zeros(3), anchors)[4]
                    lowest = min(gaps[HEEL[swing_side].normal_row], gaps[TOE[swing_side].normal_row]) + anchors[own]
                    if lowest > max(landing, anchors[own]):
                        anchors = anchors.copy()
                        anchors[own] = landing
                        level_set = True
                        refresh()  # the landing floor
            if trace is not None:
                heels, latches = [f"heel_{k}" in names for k in "12"], [KNEE_LATCH[k] in active for k in "12"]
                trace.append((t, x.copy(), sampled[SAMPLE_INPUTS].copy(), heels, latches))
            tick = perf_counter()
            advance_drives(t, step)
            tock = perf_counter()
            if quiet[0] and view is not None and t + h >= end_time - 1e-12:
                state[:] = ended[:18]
            else:  # an event in this millisecond: the general integration, from the same start
                law = coupling.copy()
                law[0:6], law[12] = x[SAMPLE_DRIVES][6:12], t
                landing = None
                if (
                    stop_at_impact
                    and len(strikes) == steps
                    and ctrl.phase == "swing"
                    and t - ctrl.heel_strike_time > early
                ):
                    landing = _landing(swing_side)
                q_end, qd_end, active, anchors, events, ended_at = mech.simulate_until(
                    q.copy(),
                    qd.copy(),
                    active,
                    anchors,
                    step,
                    dt=step,
                    law_parameters=law,
                    hold=False,
                    start_time=t,
                    consistent=True,
                    before_contact=landing,
                )
                q[:], qd[:] = q_end, qd_end
                if events and events[-1][1] == "pending":
                    t, section = (
                        ended_at,
                        _section_at_impact(
                            walker,
                            mech,
                            q,
                            qd,
                            active,
                            anchors,
                            ctrl.stance,
                            ended_at - t,
                            fmu.states_now(),
                            law[0:6],
                            sampled[SAMPLE_INPUTS],
                        ),
                    )
                    if isinstance(section, str):  # an impact off the section: why
                        fall, kind, section = section, FallKind.OFF_SECTION, None
                    break
            in_fmu += tock - tick + got - start_of_sample
            in_mechanics += perf_counter() - tock
            in_controller += tick - got
            t += step
            if q[1] < FALL_HIP_HEIGHT:
                fall, kind = fall_reason(WALK_HIP_LOW, 0.0), FallKind.FORWARD if qd[0] > 0 else FallKind.BACKWARD
                break
    except (RuntimeError, np.linalg.LinAlgError) as exc:  # no admissible contacts, a singular set, a NaN
        fall, kind = str(exc), FallKind.NUMERICAL
    finally:
        fmu.close()
    if timings is not None:
        # the compiled millisecond ran inside the controller's part of the clock
        timings.update(fmu=in_fmu, compiled=in_compiled, mechanics=in_mechanics, controller=in_controller - in_compiled)
    since = t - strikes[-1] if strikes else t - resume.phase + step
    if fall is not None:  # as a walker's fall does: the next trial decides its own contact views
        walker.mechanics.forget_views()
    ended_in = Fall(kind, fall, since) if fall is not None else None
    return CoSimulationResult(np.array(strikes), np.array(interleg), ended_in, t), section, landed[3]


class VirtualMeta(Walker):
    """The co-simulated prototype as a walker: the realistic ``walker``'s mechanics, section
    and controller gains, Meta's drives in the FMU at ``fmu_path``, its 1 kHz controller.

    Its state is a :class:`MetaSection` vector (:data:`SECTION_NAMES`: the realistic
    walker's six section coordinates, then the drives, the FMU's held inputs, the coupling's
    drive angles and rates and the impact's clock phase); :meth:`step` goes from one heel
    impact to the next, so fixed points, Floquet modes and the GSN run on it as on every
    walker.  The map is piecewise smooth: the controller samples every millisecond and
    quantizes its sensors, so a state that moves an event (the heel switch, the end of the
    push-off) across a sample, or a reading across an encoder count, makes it jump.  With
    exact sensors (``SensorParameters(quantize=False)``) it is smooth between the samples'
    jumps, and its Jacobian is a central difference with steps of :attr:`difference_step`
    of each coordinate's scale: 1e-6 of theta moves the next impact by about 0.01 ms, so a
    difference seldom takes an event across a sample.  Where one does, its forward and
    backward differences disagree, and :meth:`differences` takes that column again on a
    smaller step (a held-phase cycle's theta, phi and floor columns did: the central
    differences gave it a multiplier of 15.5, the smaller steps 0.026, docs/cosimulation.md).
    With quantized sensors a reading crosses a count at far smaller changes (1e-7 of theta
    moves the next step by 0.35 ms): no difference step gives a derivative there.

    :meth:`walk` and :meth:`trial` also start from the realistic walker's six section
    coordinates (a start on the ideal gait, as the random-floor trials and the experiments
    use)."""

    name = "virtual_meta"
    section_before_impact = True
    length_unit = 1.0
    disturbance_states = ("floor_offset",)
    state_names = SECTION_NAMES
    #: the Newton residual a fixed point needs (max over mixed units: motor speeds are tens of rad/s)
    fixed_point_tolerance = 1e-6
    fixed_point_polish = False
    #: central-difference steps of the Jacobian: relative to each coordinate's scale at the
    #: fixed point (a floor of the absolute values below), and for the floor height [m]
    difference_step = 1e-6
    difference_floor = (1e-2,) * 6 + (1.0, 10.0, 10.0) * 3 + (1.0,) * 9 + (1e-1,) * 6 + (1e-3,)
    floor_difference_step = 1e-5
    #: a column of the Jacobian whose forward and backward differences disagree by more than
    #: this share straddles a sample's jump on one side; it is differenced again, with a step
    #: four times smaller each time, up to :attr:`fold_retries` times
    fold_tolerance = 0.1
    fold_retries = 3
    #: even, so that a period-two gait is met in the same phase of its alternation
    settling_steps = 20

    def __init__(self, fmu_path, walker, hardware: MetaHardware | None = None, controller=None):
        self.fmu_path, self.walker, self.hardware = Path(fmu_path), walker, hardware or MetaHardware()
        self.controller = controller
        self.weight = walker.weight
        self.nominal_step_time = walker.nominal_step_time
        self._nominal_state = None

    @property
    def sample_time(self) -> float:
        return self.controller.sample_time if self.controller is not None else 1e-3

    def _run(self, start, heights, **options):
        return _master(
            self.fmu_path,
            self.walker,
            start,
            np.asarray(heights, dtype=float),
            self.hardware,
            self.controller,
            self.sample_time,
            **options,
        )

    @property
    def nominal_state(self) -> np.ndarray:
        """The section after :attr:`settling_steps` steps from the realistic walker's
        fixed point (its own gait, as the virtual Meta walks it)."""
        if self._nominal_state is None:
            from symbolic.fixed_point import fixed_point

            self._nominal_state = self.settle(fixed_point(self.walker).state)
        return self._nominal_state.copy()

    def settle(self, start) -> np.ndarray:
        """The section after :attr:`settling_steps` steps from the realistic walker's section
        coordinates ``start``; RuntimeError if it falls on the way."""
        result, section, _ = self._run(start, np.zeros(self.settling_steps), stop_at_impact=True)
        if section is None:
            raise RuntimeError(f"the virtual Meta does not settle into a gait: {result.fall}")
        return section[0].vector

    def _checked_state(self, v) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        if v.shape != (len(SECTION_NAMES),) or not np.all(np.isfinite(v)):
            raise ValueError(f"a virtual-Meta state is {len(SECTION_NAMES)} finite numbers {SECTION_NAMES}, got {v!r}")
        return v

    def _step_values(self, v, floor_height) -> Step | Fall:
        start = MetaSection.from_vector(v)
        if not 0.0 < start.phase <= self.sample_time:
            return Fall(FallKind.OFF_SECTION, f"clock_phase {start.phase!r} outside (0, {self.sample_time}] s", 0.0)
        try:
            result, section, loss = self._run(None, [floor_height], resume=start, stop_at_impact=True)
        except (ValueError, np.linalg.LinAlgError) as exc:  # no configuration on the section
            return Fall(FallKind.OFF_SECTION, str(exc), 0.0)
        if result.fall is not None:
            return result.fall
        if section is None:
            return Fall(FallKind.OFF_SECTION, "no heel impact ended the step", result.time)
        nxt, length, interleg = section
        step_time = result.time - (start.phase - self.sample_time)
        values, index = _stacked(
            next_state=nxt.vector,
            step_time=step_time,
            impact_energy_loss=loss,
            step_length=length,
            interleg_angle=interleg,
        )
        return Step(nxt.vector, step_time, loss, values, index)

    def difference_steps(self, v) -> np.ndarray:
        """The Jacobian's central-difference steps at ``v``, per coordinate and for the floor."""
        return np.append(
            self.difference_step * np.maximum(np.abs(v), self.difference_floor), self.floor_difference_step
        )

    def step(self, v, floor_height: float = 0.0, jacobian: bool = False) -> Step | Fall:
        """From just before one heel impact to just before the next, over a floor
        ``floor_height`` lower [m].  ValueError for a state of the wrong shape or not
        finite, or a floor height that is not finite."""
        v = self._checked_state(v)
        if not math.isfinite(floor_height):
            raise ValueError(f"floor_height must be finite [m], got {floor_height!r}")
        result = self._step_values(v, floor_height)
        if isinstance(result, Fall) or not jacobian:
            return result
        found = self.differences(v, floor_height, result)
        if isinstance(found, Fall):
            return found
        return replace(result, jacobian=found[0], jacobian_error=found[1])

    def differences(self, v, floor_height: float, result: Step, columns=None):
        """``(Jacobian, error, column)`` of the step ``result`` from ``v`` over ``floor_height``, by
        central differences, on the ``columns`` of ``(v, h)`` (all of them by default), or the
        Fall of a neighbour.  A column whose forward and backward differences disagree by more
        than :attr:`fold_tolerance` (in each output's and the input's scale) has a sample's
        jump within its step on one side; it is differenced again with a step four times
        smaller, up to :attr:`fold_retries` times.  ``error`` is the largest disagreement left,
        in the column of ``(v, h)`` numbered ``column``: above :attr:`fold_tolerance`, that
        column straddles a jump at every step tried (or the map has a kink there), and the
        Jacobian is not the map's derivative in it."""
        v = np.asarray(v, dtype=float)
        base = np.append(v, float(floor_height))
        steps = self.difference_steps(v)
        # the phase's step stays inside (0, sample time]
        steps[30] = min(steps[30], 0.5 * min(v[30], self.sample_time - v[30]) or steps[30])
        # outputs and inputs in their scales, so that a column's sides compare in one unit
        floors = np.append(self.difference_floor, np.full(len(result.values) - len(v), 1e-3))
        rows = np.maximum(np.abs(result.values), floors)
        inputs = np.append(np.maximum(np.abs(v), self.difference_floor), 1e-3)  # a floor step's scale: 1 mm
        found, error, worst = [], 0.0, None
        for i in range(len(steps)) if columns is None else columns:
            eps = steps[i]
            for _ in range(self.fold_retries + 1):
                sides = []
                for sign in (1.0, -1.0):
                    x = base.copy()
                    x[i] += sign * eps
                    side = self._step_values(x[:-1], x[-1])
                    if isinstance(side, Fall):
                        return Fall(side.kind, f"a finite-difference neighbour falls: {side.reason}", side.time)
                    sides.append(side.values)
                forward, backward = (sides[0] - result.values) / eps, (result.values - sides[1]) / eps
                central = (sides[0] - sides[1]) / (2 * eps)
                # a sample's jump within eps on one side makes that side's difference jump/eps;
                # the map's own rounding makes the sides differ by up to 4 MAP_NOISE/eps
                gap = np.max(np.abs(forward - backward) / rows) * inputs[i]
                noise = MAP_NOISE * inputs[i] / eps
                disagreement = max(gap - 4 * noise, 0.0) / max(np.max(np.abs(central) / rows) * inputs[i], noise)
                if disagreement <= self.fold_tolerance:
                    break
                eps *= 0.25
            if disagreement > error:
                error, worst = disagreement, i
            found.append(central)
        return np.column_stack(found), error, worst

    def energy(self, v) -> float:
        """The mechanics' energy on the section [J] (the drives' is not counted)."""
        return self.walker.energy(self._checked_state(v)[:6])

    def energy_gradient(self, v) -> np.ndarray:
        return np.concatenate([self.walker.energy_gradient(self._checked_state(v)[:6]), np.zeros(25)])

    def hip_impulse_direction(self, v) -> np.ndarray:
        """The realistic walker's jump of the mechanics; the drives do not move in an impulse."""
        return np.concatenate([self.walker.hip_impulse_direction(self._checked_state(v)[:6]), np.zeros(25)])

    def trial(self, start, heights) -> CoSimulationResult:
        """The co-simulation's record (heel strikes, interleg angles, the fall) of a walk over
        the floor ``heights`` [m] from the realistic walker's section coordinates ``start``."""
        return self._run(start, heights)[0]

    def walk(self, start, heights) -> tuple:
        """``(steps completed, the Fall or None)`` over the floor ``heights`` [m] from the
        realistic walker's section coordinates ``start`` (a start on the ideal gait) or
        from a virtual-Meta state."""
        heights = np.asarray(heights, dtype=float)
        if np.shape(start) == (len(SECTION_NAMES),):
            return Walker.walk(self, start, heights)
        result = self.trial(start, heights)
        return len(result.step_times), result.fall


class AtClockPhase(Walker):
    """The virtual Meta's step map with every heel impact at ``phase`` [s] into its
    millisecond: the gait of :class:`VirtualMeta` for one phase of the controller's clock.

    The clock's phase is the one direction in which the virtual Meta's map expands (about
    twenty times a step): on its circle of one sample time that makes the phase chaotic, and
    a fixed point of the full map a saddle.  Held, the phase is a parameter: the other 30
    coordinates (:attr:`state_names`) have a fixed point whose multipliers and GSN are those
    of the mechanics and the drives.  The phase each step would end on is the output
    ``clock_phase``."""

    name = "virtual_meta_at_phase"
    section_before_impact = True
    length_unit = 1.0
    disturbance_states = ("floor_offset",)
    state_names = SECTION_NAMES[:-1]
    fixed_point_polish = False

    def __init__(self, meta: VirtualMeta, phase: float):
        if not 0.0 < phase <= meta.sample_time:
            raise ValueError(f"phase must lie in (0, {meta.sample_time}] s, got {phase!r}")
        self.meta, self.phase = meta, float(phase)
        self.weight, self.nominal_step_time = meta.weight, meta.nominal_step_time
        self.fixed_point_tolerance = meta.fixed_point_tolerance

    @property
    def nominal_state(self) -> np.ndarray:
        return self.meta.nominal_state[:-1]

    def step(self, v, floor_height: float = 0.0, jacobian: bool = False) -> Step | Fall:
        v = np.asarray(v, dtype=float)
        if v.shape != (len(self.state_names),):
            raise ValueError(f"a state at one clock phase is {len(self.state_names)} numbers, got shape {v.shape}")
        x = np.append(v, self.phase)
        full = self.meta.step(x, floor_height)
        if isinstance(full, Fall):
            return full
        n = len(self.state_names)
        J = error = None
        if jacobian:  # the phase is held: its column is not differenced
            found = self.meta.differences(x, floor_height, full, columns=[*range(n), n + 1])
            if isinstance(found, Fall):
                return found
            J, error, _ = found
        # the next phase becomes an output
        rows = np.r_[0:n, n + 1 : len(full.values), n]
        index = {name: slice(s.start - 1, s.stop - 1) for name, s in full.index.items() if name != "next_state"}
        index["next_state"], index["clock_phase"] = slice(0, n), slice(len(full.values) - 1, len(full.values))
        values, J = full.values[rows], None if J is None else J[rows]
        return Step(values[:n].copy(), full.step_time, full.impact_energy_loss, values, index, J, error)

    def energy(self, v) -> float:
        return self.meta.energy(np.append(v, self.phase))

    def energy_gradient(self, v) -> np.ndarray:
        return self.meta.energy_gradient(np.append(v, self.phase))[:-1]

    def hip_impulse_direction(self, v) -> np.ndarray:
        return self.meta.hip_impulse_direction(np.append(v, self.phase))[:-1]


class Cycle(Walker):
    """``steps`` steps of ``walker`` as one map: the analysis of a gait of period ``steps``
    (a fixed point of the cycle, its multipliers, the GSN over the cycle's steps).

    Its outputs are the cycle's: ``step_time`` its duration, ``impact_energy_loss`` the sum
    of its impacts' losses, ``step_length`` its length, and each step's ``step_time_K`` and
    ``step_length_K`` (K = 1 .. steps), the indicators of a GSN over every step of the cycle
    (:meth:`spec`).  A floor height lowers the floor under the cycle's first landing only."""

    def __init__(self, walker, steps: int):
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be a whole number >= 1, got {steps!r}")
        self.walker, self.steps = walker, steps
        self.name = f"{walker.name}_cycle_{steps}"
        for attribute in ("state_names", "length_unit", "weight", "disturbance_states", "section_before_impact"):
            setattr(self, attribute, getattr(walker, attribute))
        self.fixed_point_tolerance, self.fixed_point_polish = walker.fixed_point_tolerance, walker.fixed_point_polish
        self.nominal_step_time = steps * walker.nominal_step_time

    @property
    def nominal_state(self) -> np.ndarray:
        return self.walker.nominal_state

    def step(self, v, floor_height: float = 0.0, jacobian: bool = False) -> Step | Fall:
        v = np.asarray(v, dtype=float)
        n = len(v)
        chain, x, time = [], v, 0.0
        total = np.eye(n + 1)  # d (state, h) / d (start, h)
        rows = {"step_time": [], "impact_energy_loss": [], "step_length": []}
        for k in range(self.steps):
            s = self.walker.step(x, floor_height if k == 0 else 0.0, jacobian)
            if isinstance(s, Fall):
                return Fall(s.kind, f"step {k + 1} of the cycle: {s.reason}", time + s.time)
            chain.append(s)
            time += s.step_time
            if jacobian:
                for name in rows:
                    rows[name].append(s.derivative(name) @ total)
                # the later steps' floors are level: h reaches them only through the state
                total = np.vstack([s.derivative("next_state") @ total, np.zeros((1, n + 1))])
            x = s.next_state
        per_step = {
            f"{name}_{k + 1}": s.output(name) for k, s in enumerate(chain) for name in ("step_time", "step_length")
        }
        loss = sum(s.impact_energy_loss for s in chain)
        values, index = _stacked(
            next_state=x,
            step_time=time,
            impact_energy_loss=loss,
            step_length=sum(s.output("step_length") for s in chain),
            **per_step,
        )
        J = None
        if jacobian:
            blocks = [total[:-1], sum(rows["step_time"]), sum(rows["impact_energy_loss"]), sum(rows["step_length"])]
            blocks += [rows[name][k] for k in range(self.steps) for name in ("step_time", "step_length")]
            J = np.vstack(blocks)
        errors = [s.jacobian_error for s in chain if s.jacobian_error is not None]
        return Step(x, time, float(loss), values, index, J, max(errors) if errors else None)

    def energy(self, v) -> float:
        return self.walker.energy(v)

    def energy_gradient(self, v) -> np.ndarray:
        return self.walker.energy_gradient(v)

    def hip_impulse_direction(self, v) -> np.ndarray:
        return self.walker.hip_impulse_direction(v)
