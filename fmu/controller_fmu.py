"""Meta's 1 kHz controller as an FMU: its variables, parameters and generated functions.

Section II-C's controller (:class:`hardware.controller.MetaController` as
:func:`fmu.cosimulation.co_simulate` runs it) as CasADi expressions, for the C code generator:
the sensor quantization, the torque law and the voltage law are the compiled sample's
(:func:`hardware.controller.sample_function`, called on symbols), and the phase logic is
written here once more in the same operations as the Python it mirrors, so that the FMU's
numbers are the in-house controller's:

* the first sample starts a push-off on the stance leg (the state ``stance``), its start the
  trailing ankle's angle as the master gave it, as ``co_simulate`` starts its controller;
* a push-off ends when the trailing ankle's reading has turned through ``push_off_range``;
  the swing starts there (:func:`symbolic.realistic_walker.swing_parameters` on the
  readings, the swing knee's latch released);
* a heel strike is the swing leg's heel switch closed with its knee latched, later than
  0.3 T* after the last one: the stance swaps and the next push-off starts.

Every sample is one doStep of a whole number of sample times (the inputs held); the
outputs at a communication point are the voltages of the sample taken there, on the inputs
set there (direct feedthrough, the way the in-house master uses the controller): a master
that sets the controller's inputs before it reads its outputs gets the in-house loop, one
that transfers all values after the step (libcosim) gets them a communication step later.
The state (phase, stance, heel-strike time, push-off start, the torque law's parameters)
changes in doStep only.

Switches are reals (closed above 0.5), and so are the phase and the stance, so that one
array of reals holds every variable of the shared C core (``fmu/c/fmu_core.h``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import casadi as ca

from hardware.controller import (
    CONTROLLER_RANGES,
    SAMPLE_CONSTANTS,
    SAMPLE_INPUTS,
    SAMPLE_READ_Q,
    SAMPLE_READ_QD,
    ControllerParameters,
    DriveGains,
    SensorParameters,
    sample_function,
)
from hardware.parameters import FRACTION, NON_NEGATIVE, PARAMETER_RANGES, POSITIVE, MetaHardware, Range
from symbolic.realistic_walker import LAW_PARAMETERS, RealisticControl

MODEL_IDENTIFIER = "MetaController"
DESCRIPTION = (
    "Meta's 1 kHz controller (section II-C: sensor quantization, push-off, swing, heel-strike "
    "detection, the torque and voltage laws), generated from the CasADi expressions of swingleg's "
    "hardware.controller"
)
LINKS = ("upper_leg_1", "lower_leg_1", "foot_1", "upper_leg_2", "lower_leg_2", "foot_2")
DRIVES = ("hip", "ankle_1", "ankle_2")
#: what the controller reads: the legs' absolute angles and rates (q[3:9], qd[3:9] of the
#: seven-link mechanics), the drives' encoders and rates, the heel and knee-latch switches
INPUTS = (
    tuple((f"{link}.angle", "rad", f"{link.replace('_', ' ')}: absolute angle (encoder)") for link in LINKS)
    + tuple((f"{link}.rate", "rad/s", f"{link.replace('_', ' ')}: absolute rate (encoder)") for link in LINKS)
    + tuple((f"{d}.drive_angle", "rad", f"{d.replace('_', ' ')}: drive encoder, at the joint") for d in DRIVES)
    + tuple((f"{d}.drive_rate", "rad/s", f"{d.replace('_', ' ')}: drive rate, at the joint") for d in DRIVES)
    + tuple((f"heel_{k}.contact", "1", f"leg {k}: heel switch (closed above 0.5)") for k in "12")
    + tuple((f"knee_{k}.latched", "1", f"leg {k}: knee latch engaged (above 0.5)") for k in "12")
)
#: what it commands: the motor voltages (the drives' inputs), the knee latches' release (the
#: mechanics' input), and which leg stands and the phase
OUTPUTS = (
    tuple((f"{d}.voltage", "V", f"{d.replace('_', ' ')}: commanded motor voltage") for d in DRIVES)
    + tuple((f"knee_{k}.release", "1", f"leg {k}: the knee latch released (1 in its swing)") for k in "12")
    + (
        ("stance", "1", "the stance leg (1 or 2) of the sample"),
        ("phase", "1", "the phase of the sample: 1 push-off, 2 swing"),
    )
)
#: the controller's memory between samples (phase 0: before the first sample)
STATES = (
    ("phase", "1", "phase after the last sample: 0 none yet, 1 push-off, 2 swing", 0.0),
    ("stance", "1", "stance leg (1 or 2) after the last sample", 1.0),
    ("heel_strike_time", "s", "time of the last heel strike (the push-off's start)", 0.0),
    ("push_off_start", "rad", "trailing ankle's angle at the push-off's start", 0.0),
) + tuple((f"law.{n}", "1", f"torque law's parameter {n}", 0.0) for n in LAW_PARAMETERS)
_N_IN, _N_STATE = len(INPUTS), len(STATES)

FINITE = Range(lower=-math.inf)
BOOLEAN = "0 (exact readings) or 1 (quantized)"


@dataclass(frozen=True)
class Parameter:
    """One of the FMU's parameters: its name, unit, description and admissible values (a
    range, or the text of a rule that is not one)."""

    name: str
    unit: str
    description: str
    rule: Range | str


def _control(name, unit, description, rule=FINITE):
    return Parameter(f"control.{name}", unit, description, rule)


#: the FMU's parameters in their order; the controller's drive constants are the hardware's names
PARAMETERS = (
    (
        _control("retraction_speed", "1", "normalized retraction speed, eq. (1)"),
        _control("step_time", "s", "nominal step time T*", POSITIVE),
        _control("interleg_angle", "rad", "nominal interleg angle phi* at heel strike"),
        _control("knot_fraction", "1", "the join with the final line [fraction of T*]", Range(upper=1.0)),
        _control("minimum_swing", "1", "shortest time from the swing start to the join [fraction of T*]", FRACTION),
        _control("extra_knot_time", "1", "the extra knot's time [fraction of T*]", Range(upper=1.0)),
        _control("extra_knot_angle", "1", "the extra knot's angle [fraction of the way to phi*]", Range(upper=1.0)),
        _control("extra_knot_share", "1", "the extra knot's least share of the swing's time", Range(upper=1.0)),
        _control("hip_kp", "N.m/rad", "hip PD gain on the interleg angle", NON_NEGATIVE),
        _control("hip_kd", "N.m.s/rad", "hip PD gain on the interleg rate", NON_NEGATIVE),
        _control("ankle_kp", "N.m/rad", "swing ankle PD gain on the angle", NON_NEGATIVE),
        _control("ankle_kd", "N.m.s/rad", "swing ankle PD gain on the rate", NON_NEGATIVE),
        _control("swing_ankle_angle", "rad", "swing foot's angle to the lower leg"),
        _control("push_off_torque", "N.m", "push-off ankle torque"),
        _control("push_off_range", "rad", "ankle rotation of the push-off"),
        Parameter(
            "controller.sample_time", "s", "sample time (a doStep is whole samples)", CONTROLLER_RANGES["sample_time"]
        ),
        Parameter("sensors.encoder", "rad", "resolution of the joint and drive encoders", CONTROLLER_RANGES["encoder"]),
        Parameter(
            "sensors.knee_encoder", "rad", "resolution of the lower legs' encoders", CONTROLLER_RANGES["knee_encoder"]
        ),
        Parameter("sensors.quantize", "1", "readings quantized (1) or exact (0)", BOOLEAN),
        Parameter("gains.hip", "V/rad", "hip motor loop's gain", CONTROLLER_RANGES["hip"]),
        Parameter("gains.ankle", "V/rad", "ankle motor loops' gain", CONTROLLER_RANGES["ankle"]),
        Parameter("gains.damping", "V.s/rad", "motor loops' gain on the rate error", CONTROLLER_RANGES["damping"]),
    )
    + tuple(
        Parameter(f"{drive}.{name}", unit, f"the drive's {text}, as the controller knows it", PARAMETER_RANGES[last])
        for drive in ("hip", "ankle")
        for name, last, unit, text in (
            ("motor.resistance", "resistance", "Ohm", "terminal resistance"),
            ("motor.torque_constant", "torque_constant", "N.m/A", "torque constant"),
            ("gear_ratio", "gear_ratio", "1", "gearhead ratio"),
            ("cable_ratio", "cable_ratio", "1", "cable-drive reduction"),
            ("efficiency", "efficiency", "1", "gearhead efficiency"),
            ("stiffness", "stiffness", "N.m/rad", "coupling stiffness"),
        )
    )
    + (Parameter("supply.voltage", "V", "supply voltage, the largest command", PARAMETER_RANGES["voltage"]),)
)
_P = {p.name: k for k, p in enumerate(PARAMETERS)}
#: the rule that joins two parameters, as RealisticControl states it
CONSISTENCY = "control.extra_knot_time must be less than control.knot_fraction (the extra knot comes before the join)"


def describe(rule) -> str:
    if rule is FINITE:
        return "a finite number"
    return rule if isinstance(rule, str) else rule.describe()


def parameter_values(
    control: RealisticControl, hardware: MetaHardware | None = None, parameters: ControllerParameters | None = None
) -> dict:
    """Every parameter's value by its name, from the Python objects."""
    if control.hip_spring is not None:
        raise ValueError("the controller FMU tracks the hip trajectory: control.hip_spring must be None")
    hardware, parameters = hardware or MetaHardware(), parameters or ControllerParameters()
    c, s, g = control, parameters.sensors, parameters.gains
    values = {
        **{f"control.{f}": getattr(c, f) for f in ("retraction_speed", "step_time", "interleg_angle")},
        "control.knot_fraction": c.knot_fraction,
        "control.minimum_swing": c.minimum_swing,
        "control.extra_knot_time": c.extra_knot[0],
        "control.extra_knot_angle": c.extra_knot[1],
        "control.extra_knot_share": c.extra_knot_share,
        "control.hip_kp": c.hip_gains[0],
        "control.hip_kd": c.hip_gains[1],
        "control.ankle_kp": c.ankle_gains[0],
        "control.ankle_kd": c.ankle_gains[1],
        "control.swing_ankle_angle": c.swing_ankle_angle,
        "control.push_off_torque": c.push_off_torque,
        "control.push_off_range": c.push_off_range,
        "controller.sample_time": parameters.sample_time,
        "sensors.encoder": s.encoder,
        "sensors.knee_encoder": s.knee_encoder,
        "sensors.quantize": 1.0 if s.quantize else 0.0,
        "gains.hip": g.hip,
        "gains.ankle": g.ankle,
        "gains.damping": g.damping,
    }
    flat = hardware.flat()
    values.update({p.name: flat[p.name] for p in PARAMETERS if p.name in flat})
    return {p.name: float(values[p.name]) for p in PARAMETERS}


def from_values(values: dict, control: RealisticControl | None = None):
    """``(control, hardware, parameters)`` with the named parameters changed: the Python
    objects' own checks decide (ValueError names the parameter); unknown names are refused."""
    control = control or RealisticControl()
    base = parameter_values(control)
    unknown = sorted(set(values) - set(base))
    if unknown:
        raise ValueError(f"unknown controller parameter(s) {unknown}; known: {sorted(base)}")
    v = {**base, **{k: float(x) for k, x in values.items()}}
    for name, x in v.items():
        if not math.isfinite(x):
            raise ValueError(f"{name} must be finite, got {x!r}")
    if v["sensors.quantize"] not in (0.0, 1.0):
        raise ValueError(f"sensors.quantize must be {BOOLEAN}, got {v['sensors.quantize']!r}")
    control = replace(
        control,
        **{f: v[f"control.{f}"] for f in ("retraction_speed", "step_time", "interleg_angle", "knot_fraction")},
        minimum_swing=v["control.minimum_swing"],
        extra_knot=(v["control.extra_knot_time"], v["control.extra_knot_angle"]),
        extra_knot_share=v["control.extra_knot_share"],
        hip_gains=(v["control.hip_kp"], v["control.hip_kd"]),
        ankle_gains=(v["control.ankle_kp"], v["control.ankle_kd"]),
        swing_ankle_angle=v["control.swing_ankle_angle"],
        push_off_torque=v["control.push_off_torque"],
        push_off_range=v["control.push_off_range"],
    )
    hardware = MetaHardware.from_flat({k: x for k, x in v.items() if k in MetaHardware().flat()})
    parameters = ControllerParameters(
        sample_time=v["controller.sample_time"],
        sensors=SensorParameters(
            encoder=v["sensors.encoder"], knee_encoder=v["sensors.knee_encoder"], quantize=v["sensors.quantize"] == 1.0
        ),
        gains=DriveGains(hip=v["gains.hip"], ankle=v["gains.ankle"], damping=v["gains.damping"]),
    )
    return control, hardware, parameters


def c_checks() -> tuple:
    """The C text of the parameters' checks: ``(per-parameter conditions on v, the joint rule)``."""
    from .writer import c_condition

    conditions = []
    for p in PARAMETERS:
        if p.rule is BOOLEAN:
            conditions.append("v == 0.0 || v == 1.0")
        elif p.rule is FINITE:
            conditions.append("isfinite(v)")
        else:
            conditions.append(c_condition(p.rule))
    joint = f"r[{_P['control.extra_knot_time']}] < r[{_P['control.knot_fraction']}]"
    return conditions, joint


def constants_function() -> ca.Function:
    """``p -> c``: the compiled sample's constants (:data:`hardware.controller.SAMPLE_CONSTANTS`)
    from the FMU's parameters, each in the operations of :class:`MetaController`'s."""
    p = ca.SX.sym("p", len(PARAMETERS))
    par = {name: p[k] for name, k in _P.items()}
    constants = {name: [] for name in ("compliance", "hold", "follow")}
    for drive in ("hip", "ankle", "ankle"):
        R, kt = par[f"{drive}.motor.resistance"], par[f"{drive}.motor.torque_constant"]
        ratio = par[f"{drive}.gear_ratio"] * par[f"{drive}.cable_ratio"]
        constants["compliance"].append(1.0 / par[f"{drive}.stiffness"])
        constants["hold"].append(R / (par[f"{drive}.efficiency"] * ratio * kt))
        constants["follow"].append(kt * ratio)
    enc, knee, dt = par["sensors.encoder"], par["sensors.knee_encoder"], par["controller.sample_time"]
    constants["gain"] = [par["gains.hip"], par["gains.ankle"], par["gains.ankle"]]
    constants["damping"] = [par["gains.damping"]]
    constants["supply"] = [par["supply.voltage"]]
    constants["resolution"] = [enc, enc, knee, enc, enc, knee, enc]
    constants["encoder"] = [enc]
    constants["rate_resolution"] = [enc / dt]
    constants["rate_inverse"] = [dt / enc]
    flat = [c for name, _ in SAMPLE_CONSTANTS for c in constants[name]]
    return ca.Function("meta_controller_constants", [p], [ca.vertcat(*flat)])


def _sample_input(q, qd, drive_angles, drive_rates, s, law, constants):
    """The compiled sample's flat input (hardware.controller's layout) from the FMU's inputs."""
    zeros = ca.MX.zeros(3)
    return ca.vertcat(s, zeros, q, zeros, qd, ca.MX.zeros(6), drive_angles, drive_rates, law, constants)


def _select(condition, a, b):
    return ca.if_else(condition, a, b)


def _swing_law(par, start_angle, start_rate, s):
    """:func:`symbolic.realistic_walker.swing_parameters` (trajectory tracking), operation for operation."""
    T, phi = par["control.step_time"], par["control.interleg_angle"]
    rate = par["control.retraction_speed"] * phi / T  # symbolic.swing_leg.interleg_rate
    join = ca.fmax(par["control.knot_fraction"] * T, s + par["control.minimum_swing"] * T) - s
    knot = ca.fmax(par["control.extra_knot_time"] * T - s, par["control.extra_knot_share"] * join)
    knot_angle = start_angle + par["control.extra_knot_angle"] * (phi - start_angle)
    return ca.vertcat(
        0.0,
        par["control.hip_kp"],
        par["control.hip_kd"],
        par["control.ankle_kp"],
        par["control.ankle_kd"],
        par["control.swing_ankle_angle"],
        start_angle,
        start_rate,
        T - s,
        phi,
        rate,
        join,
        knot,
        knot_angle,
        s,
    )


def _push_off_law(par):
    """:func:`symbolic.realistic_walker.push_off_parameters`."""
    law = [0.0] * len(LAW_PARAMETERS)
    law[8], law[11], law[12] = 1.0, 1.0, 0.5
    return ca.vertcat(par["control.push_off_torque"], *law[1:])


def _labelled(v, stance_b):
    """The stance-labelled legs (leg 1 first when leg 1 stands) of six link values (3:9 of q)."""
    return _select(stance_b, ca.vertcat(v[3:6], v[0:3]), v)


def decision_function() -> ca.Function:
    """``(x, u, p, q_read, qd_read, t) -> x_next``: the phase logic of one sample at ``t`` on
    the readings of the six leg links, in the operations of the Python it mirrors."""
    x, u, p = ca.SX.sym("x", _N_STATE), ca.SX.sym("u", _N_IN), ca.SX.sym("p", len(PARAMETERS))
    q_read, qd_read, t = ca.SX.sym("q_read", 6), ca.SX.sym("qd_read", 6), ca.SX.sym("t")
    par = {name: p[k] for name, k in _P.items()}
    q = u[0:6]
    heel, latched = u[18:20] > 0.5, u[20:22] > 0.5
    phase, stance_b, strike_time, push_off_start, law = x[0], x[1] == 2, x[2], x[3], x[4:]
    # the first sample: co_simulate's heel_strike(0, q) on the unquantized angles
    waiting = phase == 0
    lab = _labelled(q, stance_b)
    push_off_start = _select(waiting, lab[5] - lab[4], push_off_start)
    strike_time = _select(waiting, t, strike_time)
    law = _select(waiting, _push_off_law(par), law)
    phase = _select(waiting, 1, phase)
    s = t - strike_time
    lab_q, lab_qd = _labelled(q_read, stance_b), _labelled(qd_read, stance_b)
    # MetaController.push_off_over and start_swing
    trailing = lab_q[5] - lab_q[4]
    swing_starts = ca.logic_and(phase == 1, trailing - push_off_start <= -par["control.push_off_range"])
    swing_law = _swing_law(par, lab_q[3] - lab_q[0], lab_qd[3] - lab_qd[0], s)
    # co_simulate's heel strike: the swing leg's heel and latch, not too early
    swing_heel = _select(stance_b, heel[0], heel[1])
    swing_latched = _select(stance_b, latched[0], latched[1])
    early = 0.3 * par["control.step_time"]
    strikes = ca.logic_and(ca.logic_and(phase == 2, swing_heel), ca.logic_and(swing_latched, s > early))
    new_b = _select(strikes, 1 - stance_b, stance_b)
    new_lab = _labelled(q_read, new_b)
    x_next = ca.vertcat(
        _select(swing_starts, 2, _select(strikes, 1, phase)),
        _select(new_b, 2, 1),
        _select(strikes, t, strike_time),
        _select(strikes, new_lab[5] - new_lab[4], push_off_start),
        _select(swing_starts, swing_law, _select(strikes, _push_off_law(par), law)),
    )
    return ca.Function("meta_controller_decision", [x, u, p, q_read, qd_read, t], [x_next])


def controller_functions() -> tuple:
    """``(step, output)``: ``step(x, u, p, h, t) -> (x after the sample at t, y at t + h)`` and
    ``output(x, u, p, t) -> y``, the layout of the shared C core.

    The compiled samples of :func:`hardware.controller.sample_function` are called, not
    inlined, as are the constants and the phase logic: CasADi simplifies an expression
    built on expressions (``a * (1 / b)`` becomes ``a / b``), which would change the last
    bits of the numbers; calls keep each the operations it was written with."""
    x, u, p = ca.MX.sym("x", _N_STATE), ca.MX.sym("u", _N_IN), ca.MX.sym("p", len(PARAMETERS))
    t, h = ca.MX.sym("t"), ca.MX.sym("h")
    q, qd, drive_angles, drive_rates = u[0:6], u[6:12], u[12:15], u[15:18]
    constants = constants_function()(p)
    quantized = p[_P["sensors.quantize"]] == 1
    samples = {(st, qu): sample_function(st, qu) for st in ("A", "B") for qu in (True, False)}

    def sample(stance, state, time):
        arg = _sample_input(q, qd, drive_angles, drive_rates, time - state[2], state[4:], constants)
        return ca.if_else(quantized, samples[stance, True](arg), samples[stance, False](arg))

    # the readings do not depend on the stance or the law: either sample reads them
    read = sample("A", x, t)
    x_next = decision_function()(x, u, p, read[SAMPLE_READ_Q][3:9], read[SAMPLE_READ_QD][3:9], t)
    b, phase = x_next[1] == 2, x_next[0]
    volts = ca.if_else(b, sample("B", x_next, t), sample("A", x_next, t))[SAMPLE_INPUTS][0:3]
    swinging = phase == 2
    release = ca.vertcat(ca.logic_and(swinging, b), ca.logic_and(swinging, ca.logic_not(b)))
    output = ca.Function("meta_controller_output", [x, u, p, t], [ca.vertcat(volts, release, x_next[1], phase)])
    # the state a doStep from t leaves behind, and the outputs at its end with the inputs held
    step = ca.Function("meta_controller_step", [x, u, p, h, t], [x_next, output(x_next, u, p, t + h)])
    return step, output


def dependencies() -> dict:
    """Which knowns each output depends on, symbolically (a switch decides an output without a
    derivative): ``{"direct": [(input indices, no kinds)], "initial": [indices into
    [parameters | inputs | states]]}`` per output, as :func:`fmu.export.dependencies`."""
    output = controller_functions()[1].expand()
    x, u = ca.SX.sym("x", _N_STATE), ca.SX.sym("u", _N_IN)
    p, t = ca.SX.sym("p", len(PARAMETERS)), ca.SX.sym("t")
    y = output(x, u, p, t)
    knowns = [*ca.vertsplit(p), *ca.vertsplit(u), *ca.vertsplit(x)]
    direct, initial = [], []
    for i in range(y.shape[0]):
        inputs = [j for j in range(_N_IN) if ca.depends_on(y[i], u[j])]
        direct.append((inputs, []))
        initial.append([j for j, known in enumerate(knowns) if ca.depends_on(y[i], known)])
    return {"direct": direct, "initial": initial}


def _rows(values: dict) -> tuple:
    rows = [(p.name, "parameter", "fixed", "exact", p.unit, values[p.name], p.description) for p in PARAMETERS]
    rows += [(n, "input", "continuous", None, unit, 0.0, d) for n, unit, d in INPUTS]
    rows += [(n, "output", "discrete", "calculated", unit, None, d) for n, unit, d in OUTPUTS]
    rows += [(f"state.{n}", "local", "discrete", "exact", unit, start, d) for n, unit, d, start in STATES]
    return tuple((name, vr, *rest) for vr, (name, *rest) in enumerate(rows))


def _config_header(values: dict, guid: str) -> str:
    from .writer import MAX_SUBSTEPS

    def array(v):
        return "{" + ", ".join(repr(float(x)) for x in v) + "}"

    conditions, joint = c_checks()
    cases = "\n".join(f"        case {k}: return {c};" for k, c in enumerate(conditions))
    return f'''/* written by swingleg's fmu/export.py: sizes, start values, the GUID of the controller's FMU
 * and the parameters' rules (those of RealisticControl, ControllerParameters, MetaHardware) */
#include <math.h>
#include <stddef.h>
#define MODEL_GUID "{guid}"
#define STEP_FUNCTION meta_controller_step
#define OUTPUT_FUNCTION meta_controller_output
#define N_PARAMETERS {len(PARAMETERS)}
#define N_INPUTS {_N_IN}
#define N_OUTPUTS {len(OUTPUTS)}
#define N_STATES {_N_STATE}
#define MAX_STEP {values["controller.sample_time"]!r}
#define MAX_SUBSTEPS {MAX_SUBSTEPS}LL
#define SAMPLE_PERIOD(r) ((r)[{_P["controller.sample_time"]}])
#define OUTPUTS_FOLLOW_TIME 1
#define PARAMETERS_CONSISTENT(r) ({joint} ? NULL : "{CONSISTENCY}")
#define PARAMETER_START {array(values[p.name] for p in PARAMETERS)}
#define INPUT_START {array([0.0] * _N_IN)}
#define STATE_START {array(start for *_, start in STATES)}
#define PARAMETER_NAMES {{{", ".join(f'"{p.name}"' for p in PARAMETERS)}}}
#define PARAMETER_RULES {{{", ".join(f'"{describe(p.rule)}"' for p in PARAMETERS)}}}

static int parameter_admissible(int k, double v) {{
    switch (k) {{
{cases}
        default: return 0;
    }}
}}
'''


def controller_spec(
    control: RealisticControl, hardware: MetaHardware | None = None, parameters: ControllerParameters | None = None
):
    """The controller's FMU for :func:`fmu.export.write_fmu`, with these start values."""
    from symbolic.compiled import dense

    from .writer import FmuSpec

    values = parameter_values(control, hardware, parameters)
    step, output = controller_functions()
    return FmuSpec(
        MODEL_IDENTIFIER,
        DESCRIPTION,
        _rows(values),
        "meta_controller.c",
        (dense(step), dense(output)),
        dependencies(),
        lambda guid: _config_header(values, guid),
        values["controller.sample_time"],
    )


def build_controller_fmu(
    target,
    control: RealisticControl | None = None,
    hardware: MetaHardware | None = None,
    parameters: ControllerParameters | None = None,
    fmi_version: str = "2.0",
):
    """Write the controller's FMU to the file ``target``; ``control`` defaults to the designed
    gait's (:func:`symbolic.realistic_walker.designed_walker` at its defaults)."""
    from pathlib import Path

    from .writer import write_fmu

    if control is None:
        from symbolic.realistic_walker import RealisticSetup, designed_walker

        control = designed_walker(RealisticSetup()).control
    return write_fmu(controller_spec(control, hardware, parameters), Path(target), fmi_version)


def trace_inputs(trace) -> tuple:
    """The FMU's inputs per sample of a trace of :func:`fmu.cosimulation.co_simulate`:
    ``(times (n,), inputs (n, len(INPUTS)))``, in the order of :data:`INPUTS`."""
    import numpy as np

    times = np.array([t for t, *_ in trace])
    rows = []
    for _, x, _, heels, latches in trace:
        q, qd, drives = x[1:10], x[10:19], x[19:31]
        rows.append(
            np.concatenate([q[3:9], qd[3:9], drives[6:12], np.asarray(heels, float), np.asarray(latches, float)])
        )
    return times, np.array(rows)


def replay(trace, control: RealisticControl, hardware=None, parameters=None) -> dict:
    """The in-house controller (:class:`hardware.controller.MetaController`, with the phase
    decisions of :func:`fmu.cosimulation.co_simulate`) on a recorded trace: per sample the
    voltages it commands, the stance (1, 2) and the phase (1 push-off, 2 swing)."""
    import numpy as np

    from hardware.controller import SAMPLE_TRAILING_ANKLE, MetaController

    hardware, parameters = hardware or MetaHardware(), parameters or ControllerParameters()
    ctrl = MetaController(control, hardware, parameters)
    early = 0.3 * control.step_time
    volts, stances, phases = [], [], []
    for k, (t, x, _, heels, latches) in enumerate(trace):
        q, qd, drives = x[1:10], x[10:19], x[19:31]
        if k == 0:
            ctrl.stance = "B"
            ctrl.heel_strike(t, q)
        out = ctrl.sample(t, q, qd, drives)
        swing = 0 if ctrl.stance == "B" else 1
        if ctrl.push_off_over(out[SAMPLE_TRAILING_ANKLE]):
            ctrl.start_swing(t, out[SAMPLE_READ_Q].copy(), out[SAMPLE_READ_QD].copy())
            out = ctrl.sample(t, q, qd, drives)
        elif ctrl.phase == "swing" and heels[swing] and latches[swing] and t - ctrl.heel_strike_time > early:
            ctrl.heel_strike(t, out[SAMPLE_READ_Q].copy())
            out = ctrl.sample(t, q, qd, drives)
        volts.append(out[SAMPLE_INPUTS][:3].copy())
        stances.append(1 if ctrl.stance == "A" else 2)
        phases.append(1 if ctrl.phase == "push_off" else 2)
    return {"voltages": np.array(volts), "stance": np.array(stances), "phase": np.array(phases)}


def fmu_replay(path, times, inputs, step, start_values: dict | None = None, read_first: bool = True) -> dict:
    """The controller's FMU (FMI 2.0 or 3.0, through fmpy) on a trace's inputs, one doStep of
    ``step`` (a number, or one per sample) per sample from ``times[0]``: per sample the
    outputs (:data:`OUTPUTS`, by name).
    ``read_first``: outputs read after the inputs are set and before the step (the in-house
    master's order); else after the step (a master that transfers values after stepping)."""
    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave_type = FMU2Slave if md.fmiVersion == "2.0" else FMU3Slave
    fmu = slave_type(
        guid=md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="controller",
    )
    set_real = fmu.setReal if md.fmiVersion == "2.0" else fmu.setFloat64
    get_real = fmu.getReal if md.fmiVersion == "2.0" else fmu.getFloat64
    in_vr = [vr[n] for n, *_ in INPUTS]
    out_vr = [vr[n] for n, *_ in OUTPUTS]
    fmu.instantiate()
    try:
        if md.fmiVersion == "2.0":
            fmu.setupExperiment(startTime=float(times[0]))
        if start_values:
            set_real([vr[n] for n in start_values], [float(v) for v in start_values.values()])
        set_real(in_vr, list(inputs[0]))
        if md.fmiVersion == "2.0":
            fmu.enterInitializationMode()
        else:
            fmu.enterInitializationMode(startTime=float(times[0]))
        fmu.exitInitializationMode()
        rows = []
        for t, u, h in zip(times, inputs, np.broadcast_to(step, len(times))):
            set_real(in_vr, list(u))
            if read_first:
                rows.append(get_real(out_vr))
            fmu.doStep(currentCommunicationPoint=float(t), communicationStepSize=float(h))
            if not read_first:
                rows.append(get_real(out_vr))
        fmu.terminate()
    finally:
        fmu.freeInstance()
    values = np.array(rows)
    return {name: values[:, k] for k, (name, *_) in enumerate(OUTPUTS)}


__all__ = [
    "CONSISTENCY",
    "DESCRIPTION",
    "INPUTS",
    "MODEL_IDENTIFIER",
    "OUTPUTS",
    "PARAMETERS",
    "STATES",
    "Parameter",
    "build_controller_fmu",
    "constants_function",
    "controller_functions",
    "controller_spec",
    "decision_function",
    "dependencies",
    "fmu_replay",
    "from_values",
    "parameter_values",
    "replay",
    "trace_inputs",
]


@functools.lru_cache(maxsize=1)
def default_control():
    """The designed gait's controller (the co-simulation's)."""
    from symbolic.realistic_walker import RealisticSetup, designed_walker

    return designed_walker(RealisticSetup()).control
