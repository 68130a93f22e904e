"""The co-simulation master loop as it was before its compiled controller and quiet mechanics
steps: the benchmark's baseline, run in the same process as :func:`fmu.cosimulation.co_simulate`.

Kept as it was (a per-sample Python controller with numpy arithmetic, every millisecond
through :meth:`~symbolic.seven_link.SevenLinkMechanics.simulate_until`, the FMU unpacked
for every trial); only its clock counts fmi2GetReal under the FMU, as the new loop does.
It walks bit for bit as the new loop does, which the benchmark checks.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fmu.cosimulation import CoSimulationResult, coupling_law
from hardware.controller import ControllerParameters, MetaController, joint_angles
from hardware.dynamics import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES
from hardware.parameters import MetaHardware
from symbolic.realistic_walker import FALL_HIP_HEIGHT, WALK_HIP_LOW, fall_reason
from symbolic.seven_link import HEEL, KNEE_LATCH, KNEE_STOP, TOE, shared_mechanics
from symbolic.walker import Fall, FallKind


class BaselineDriveFMU:
    """The FMU's drives through fmpy's FMI 2.0 interface.

    The per-millisecond calls (fmi2SetReal, fmi2DoStep, fmi2GetReal) go to the FMI
    functions fmpy loaded, with value-reference and value arrays allocated once: fmpy's
    ``setReal``/``getReal`` build both on every call, which cost more than the drives'
    own step."""

    def __init__(self, path: Path, hardware: MetaHardware):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(path))
        self._dir = extract(str(path))
        self.fmu = FMU2Slave(
            guid=md.guid, unzipDirectory=self._dir, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="meta"
        )
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.parameters = [(vr[n], v) for n, v in hardware.flat().items()]
        self.inputs = [vr[n] for n in INPUT_NAMES]
        self.outputs = [vr[n] for n in OUTPUT_NAMES]
        self.states = [vr[n] for n in STATE_NAMES]
        self.fmu.instantiate()
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        functions = self.fmu._functions
        self._set, self._get, self._do = functions["fmi2SetReal"], functions["fmi2GetReal"], functions["fmi2DoStep"]
        self._in_vr = (fmi2ValueReference * len(self.inputs))(*self.inputs)
        self._in_values = (fmi2Real * len(self.inputs))()
        self._out_vr = (fmi2ValueReference * len(self.outputs))(*self.outputs)
        self._out_values = (fmi2Real * len(self.outputs))()
        self._in_view = np.frombuffer(self._in_values, dtype=np.float64)
        self._out_view = np.frombuffer(self._out_values, dtype=np.float64)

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
        self._check("fmi2GetReal", self._get(self.fmu.component, self._out_vr, len(self.outputs), self._out_values))
        return self._out_view.copy()

    def step(self, t, h, inputs):
        self._in_view[:] = inputs
        self._check("fmi2SetReal", self._set(self.fmu.component, self._in_vr, len(self.inputs), self._in_values))
        self._check("fmi2DoStep", self._do(self.fmu.component, t, h, 1))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def baseline_co_simulate(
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
) -> CoSimulationResult:
    """Walk ``steps`` steps from the realistic walker's section state ``state``.

    ``walker`` (a :class:`~symbolic.realistic_walker.RealisticWalker`) gives the Table I
    mechanics, the controller's gait parameters and the start; the drives start in
    equilibrium with the torques the controller asks for.  ``step`` is the communication
    step and the controller's sample time [s].  ``floor_heights`` [m, step-down positive]:
    the floor under each step's landing foot, below the stance foot's; the swing foot moves
    to it once it is clear of both floors.  The result holds the heel strikes as the
    controller detected them, and the reason of a fall (None if it walked ``steps``
    steps).  ``timings``: a dict that receives the wall time spent in the FMU, the
    mechanics and the controller [s], for the benchmark."""
    clock = {"fmu": 0.0, "mechanics": 0.0, "controller": 0.0}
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
    fmu = BaselineDriveFMU(Path(fmu_path), hardware)
    fmu.start(x0, [0.0, 0.0, 0.0, *angles, *rates])
    stiffness = np.array([d.stiffness for d in drives])
    damping = np.array([d.damping for d in drives])
    strikes, interleg, t, fall, kind = [0.0], [], 0.0, None, None
    level_set = False  # has this step's swing foot moved to its landing floor?
    horizon = max_time if max_time is not None else 2.0 * steps * walker.control.step_time
    try:
        while len(strikes) <= steps and t < horizon:
            start_of_sample = time.perf_counter()
            y = fmu.outputs_now()
            got = time.perf_counter()
            drive_angle, drive_rate = y[6:9], y[9:12]
            q_read, qd_read = ctrl.read(q, qd)
            swing = "B" if ctrl.stance == "A" else "A"
            swing_side = "2" if swing == "B" else "1"
            names = {c.name for c in active}
            if ctrl.push_off_done(q_read):
                ctrl.start_swing(t, q_read, qd_read)
                active = [KNEE_STOP[swing_side] if c.name == f"knee_{swing_side}" else c for c in active]
                level_set = False
            elif (
                ctrl.phase == "swing"
                and f"heel_{swing_side}" in names
                and KNEE_LATCH[swing_side] in active
                and t - ctrl.heel_strike_time > 0.3 * walker.control.step_time
            ):
                ctrl.heel_strike(t, q_read)
                strikes.append(t)
                interleg.append(abs(q[6] - q[3]))
            elif ctrl.phase == "swing" and not level_set and not {f"heel_{swing_side}", f"toe_{swing_side}"} & names:
                # the floor levels are anchors 4 (foot 1) and 5 (foot 2)
                own, other = (4, 5) if swing_side == "1" else (5, 4)
                landing = anchors[other] - heights[len(strikes) - 1]
                gaps = mech.terms(q, qd, np.zeros(3), anchors)[4]
                lowest = min(gaps[HEEL[swing_side].normal_row], gaps[TOE[swing_side].normal_row]) + anchors[own]
                if lowest > max(landing, anchors[own]):
                    anchors = anchors.copy()
                    anchors[own] = landing
                    level_set = True
            angles_read, rates_read = joint_angles(q_read, qd_read)
            torque = ctrl.desired_torques(t, q_read, qd_read)
            volts = ctrl.voltages(torque, angles_read, rates_read, ctrl.read_drives(drive_angle), drive_rate)
            angles, rates = joint_angles(q, qd)
            tick = time.perf_counter()
            fmu.step(t, step, [*volts, *angles, *rates])
            tock = time.perf_counter()
            law = np.concatenate([drive_angle, drive_rate, stiffness, damping, [t]])
            q, qd, active, anchors, _ = mech.simulate_until(
                q, qd, active, anchors, step, dt=step, law_parameters=law, hold=False, start_time=t, consistent=True
            )[:5]
            clock["fmu"] += tock - tick + got - start_of_sample
            clock["mechanics"] += time.perf_counter() - tock
            clock["controller"] += tick - got
            t += step
            if q[1] < FALL_HIP_HEIGHT:
                fall, kind = fall_reason(WALK_HIP_LOW, 0.0), FallKind.FORWARD if qd[0] > 0 else FallKind.BACKWARD
                break
    except (RuntimeError, np.linalg.LinAlgError) as exc:  # no admissible contacts, a singular set, a NaN
        fall, kind = str(exc), FallKind.NUMERICAL
    finally:
        fmu.close()
    if timings is not None:
        timings.update(clock)
    ended_in = Fall(kind, fall, t - strikes[-1]) if fall is not None else None  # as co_simulate reports it
    return CoSimulationResult(np.array(strikes), np.array(interleg), ended_in, t)
