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
import time
from dataclasses import dataclass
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
from symbolic.seven_link import HEEL, KNEE_LATCH, KNEE_STOP, TOE, quiet_end, shared_mechanics
from symbolic.walker import FallKind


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
    after the first [rad, magnitude]; ``fall`` is a reason or None, ``fall_kind`` its kind:
    forward or backward by the hip's motion when the hip dropped below 0.3 m, NUMERICAL when
    the mechanics could not go on (no admissible contact set, a non-finite state); ``time``
    when the run ended [s]."""

    heel_strikes: np.ndarray
    interleg_angles: np.ndarray
    fall: str | None
    time: float
    fall_kind: FallKind | None = None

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
def _unpacked(path: str, modified: int, size: int):
    """The FMU at ``path`` unpacked once per process and its model description (keyed by the
    file's modification time and size, so that a rebuilt FMU is unpacked again): a trial
    then only loads the drives' library."""
    from fmpy import extract, read_model_description

    return read_model_description(path), extract(path)


class DriveFMU:
    """The FMU's drives through fmpy's FMI 2.0 interface.

    The per-millisecond calls (fmi2SetReal, fmi2DoStep, fmi2GetReal) go to the FMI
    functions fmpy loaded, with value-reference and value arrays allocated once: fmpy's
    ``setReal``/``getReal`` build both on every call, which cost more than the drives'
    own step."""

    def __init__(self, path: Path, hardware: MetaHardware):
        from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference

        path = Path(path).resolve()
        stat = path.stat()
        md, self._dir = _unpacked(str(path), stat.st_mtime_ns, stat.st_size)
        self.fmu = FMU2Slave(
            guid=md.guid, unzipDirectory=self._dir, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="meta"
        )
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.parameters = [(vr[n], v) for n, v in hardware.flat().items()]
        self.inputs = [vr[n] for n in INPUT_NAMES]
        self.outputs = [vr[n] for n in OUTPUT_NAMES]
        self.states = [vr[n] for n in STATE_NAMES]
        self.fmu.instantiate()
        functions = self.fmu._functions
        self._set, self._get, self._do = functions["fmi2SetReal"], functions["fmi2GetReal"], functions["fmi2DoStep"]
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
    def _check(name, status):
        if status > 1:  # fmi2Warning: anything worse is an error
            raise RuntimeError(f"the drives' FMU: {name} returned status {status}")

    def outputs_now(self) -> np.ndarray:
        """The twelve outputs (:data:`~hardware.dynamics.OUTPUT_NAMES`) in a buffer that the
        next call overwrites."""
        status = self._get(self._component, self._out_vr, self._n_out, self._out_values)
        if status > 1:
            self._check("fmi2GetReal", status)
        return self._out_view

    def step(self, t, h, inputs):
        self._in_view[:] = inputs
        status = self._set(self._component, self._in_vr, self._n_in, self._in_values)
        if status > 1:
            self._check("fmi2SetReal", status)
        status = self._do(self._component, t, h, 1)
        if status > 1:
            self._check("fmi2DoStep", status)

    def bind(self, outputs: np.ndarray, inputs: np.ndarray):
        """``(get, advance)`` on pointers taken once: ``get()`` writes the twelve outputs into
        ``outputs``, ``advance(t, h)`` sets the nine inputs from ``inputs`` and steps the drives
        from ``t`` by ``h`` (views of a caller's buffers, which must outlive the calls)."""
        from fmpy.fmi2 import fmi2Real

        for a, n in ((outputs, self._n_out), (inputs, self._n_in)):
            if a.dtype != np.float64 or not a.flags.c_contiguous or a.size != n:
                raise ValueError(f"the drives' FMU: a buffer of {n} contiguous doubles expected")
        out_ptr = ctypes.cast(outputs.ctypes.data, ctypes.POINTER(fmi2Real))
        in_ptr = ctypes.cast(inputs.ctypes.data, ctypes.POINTER(fmi2Real))
        get_real, set_real, do_step, component = self._get, self._set, self._do, self._component
        out_vr, in_vr, n_out, n_in, check = self._out_vr, self._in_vr, self._n_out, self._n_in, self._check

        def get():
            status = get_real(component, out_vr, n_out, out_ptr)
            if status > 1:
                check("fmi2GetReal", status)

        def advance(t, h):
            status = set_real(component, in_vr, n_in, in_ptr)
            if status > 1:
                check("fmi2SetReal", status)
            status = do_step(component, t, h, 1)
            if status > 1:
                check("fmi2DoStep", status)

        get.buffers = advance.buffers = (outputs, inputs)
        return get, advance

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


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
    in_fmu = in_mechanics = in_controller = in_compiled = 0.0
    heights = np.zeros(steps) if floor_heights is None else np.asarray(floor_heights, dtype=float)
    if heights.shape != (steps,) or not np.all(np.isfinite(heights)):
        raise ValueError(f"floor_heights must hold {steps} finite heights, got shape {heights.shape}")
    hardware = hardware or MetaHardware()
    controller = controller or ControllerParameters(sample_time=step)
    mech = shared_mechanics(walker.parameters, coupling_law)
    ctrl = MetaController(walker.control, hardware, controller)
    q, qd, active, anchors, pending = walker.section_state(state)
    qd, active, _ = mech.make_contacts(q, qd, active, list(pending), anchors)
    q, qd = mech.project(q, qd, active, anchors)
    ctrl.stance = "B"
    ctrl.heel_strike(0.0, q)
    drives = [hardware.hip, hardware.ankle, hardware.ankle]
    angles, rates = joint_angles(q, qd)
    torques = ctrl.desired_torques(0.0, q, qd)
    x0 = []
    for d, a, r, tau in zip(drives, angles, rates, torques):
        x0 += [tau / (d.efficiency * d.ratio * d.motor.torque_constant), d.ratio * (a + tau / d.stiffness), d.ratio * r]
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
    # the coupling law's parameters: the springs and dampers stay, the drives' angles and rates
    # and the step's start the compiled millisecond takes from x and the clock
    coupling = np.zeros(13)
    coupling[6:9] = [d.stiffness for d in drives]
    coupling[9:12] = [d.damping for d in drives]
    strikes, interleg, t, fall, kind = [0.0], [], 0.0, None, None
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
    fmu.start(x0, [0.0, 0.0, 0.0, *angles, *rates])
    get_drives, advance_drives = fmu.bind(x[SAMPLE_DRIVES], sampled[SAMPLE_INPUTS])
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
                q_end, qd_end, active, anchors, _ = mech.simulate_until(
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
                )[:5]
                q[:], qd[:] = q_end, qd_end
            in_fmu += tock - tick + got - start_of_sample
            in_mechanics += perf_counter() - tock
            in_controller += tick - got
            t += step
            if q[1] < 0.3:
                fall, kind = "the hip dropped below 0.3 m", FallKind.FORWARD if qd[0] > 0 else FallKind.BACKWARD
                break
    except (RuntimeError, np.linalg.LinAlgError) as exc:  # no admissible contacts, a singular set, a NaN
        fall, kind = str(exc), FallKind.NUMERICAL
    finally:
        fmu.close()
    if timings is not None:
        # the compiled millisecond ran inside the controller's part of the clock
        timings.update(fmu=in_fmu, compiled=in_compiled, mechanics=in_mechanics, controller=in_controller - in_compiled)
    return CoSimulationResult(np.array(strikes), np.array(interleg), fall, t, kind)
