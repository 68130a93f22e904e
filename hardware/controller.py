"""Meta's sensors and 1 kHz controller (section II-C), as the co-simulation runs them.

Every millisecond the controller reads its sensors, held over the sample (zero-order
hold both ways):

* joint encoders: the hip's interleg angle and the ankles at 2e-4 rad, the knees at
  3e-3 rad (quantized when ``quantize``);
* the drives' encoders (the motor angle over the ratio) and the SEA torque, read from
  the spring's elongation at 4e-3 N m;
* the heel switches (a heel on the floor).

It runs the section II-C logic: a heel switch of the swing leg starts the push-off (the
trailing ankle commands a constant spring elongation, that is a constant torque), which
ends when the trailing ankle has travelled its range; then the swing starts (the swing
knee's latch is released, the swing ankle is position controlled, the hip follows the
desired trajectory).  The desired joint torques are the realistic walker's torque law
(:func:`symbolic.realistic_walker.torque_law`), so that with ideal hardware the two
walkers coincide.  Each drive realizes its torque through its compliant coupling: the
motor is position controlled to ``joint angle + torque / stiffness``, with a static
feedforward of the voltage that holds that torque.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from symbolic.realistic_walker import (
    LAW_PARAMETERS,
    SWAP,
    RealisticControl,
    push_off_parameters,
    swing_parameters,
    torque_law,
)

from .parameters import (
    ENCODER_RESOLUTION,
    KNEE_ENCODER_RESOLUTION,
    NON_NEGATIVE,
    POSITIVE,
    SEA_TORQUE_RESOLUTION,
    MetaHardware,
)

#: the admissible range of every number of the controller's parameters, by its field's name:
#: the one statement of the rules, used by the dataclasses below and the controller FMU's C checks
CONTROLLER_RANGES = {
    "sample_time": POSITIVE,
    "encoder": POSITIVE,
    "knee_encoder": POSITIVE,
    "sea_torque": POSITIVE,
    "hip": NON_NEGATIVE,
    "ankle": NON_NEGATIVE,
    "damping": NON_NEGATIVE,
}


def _check(owner, instance):
    for name, rule in CONTROLLER_RANGES.items():
        if hasattr(instance, name) and not rule.admits(getattr(instance, name)):
            raise ValueError(f"{owner}.{name} must be {rule.describe()}, got {getattr(instance, name)!r}")


@dataclass(frozen=True)
class SensorParameters:
    """Sensor resolutions [rad, N m] (the paper's) and whether readings are quantized."""

    encoder: float = ENCODER_RESOLUTION
    knee_encoder: float = KNEE_ENCODER_RESOLUTION
    sea_torque: float = SEA_TORQUE_RESOLUTION
    quantize: bool = True

    def __post_init__(self):
        _check("sensors", self)


@dataclass(frozen=True)
class DriveGains:
    """Gains of the motor loops [V/rad and V s/rad] (limited, as on Meta)."""

    hip: float = 700.0
    ankle: float = 250.0
    damping: float = 5.0  #: [V s/rad] on the rate error, both drives

    def __post_init__(self):
        _check("gains", self)


@dataclass(frozen=True)
class ControllerParameters:
    """The 1 kHz controller: sample time [s], sensors, drive gains."""

    sample_time: float = 1e-3
    sensors: SensorParameters = field(default_factory=SensorParameters)
    gains: DriveGains = field(default_factory=DriveGains)

    def __post_init__(self):
        _check("controller", self)


@functools.lru_cache(maxsize=None)
def _compiled_law():
    from symbolic.compiled import CompiledFunction

    return CompiledFunction(torque_law())


def _quantized(value, resolution, on):
    return resolution * np.rint(np.asarray(value) / resolution) if on else np.asarray(value, dtype=float)


#: the compiled sample's flat input: the time since heel strike, the mechanics' (q, qd), the
#: drives' twelve FMU outputs, the torque law's parameters, then the constants of
#: SAMPLE_CONSTANTS
SAMPLE_TIME, SAMPLE_STATE, SAMPLE_DRIVES = 0, slice(1, 19), slice(19, 31)
SAMPLE_LAW = slice(31, 31 + len(LAW_PARAMETERS))
#: the constants of a compiled sample, in its input after the law's parameters: the drives'
#: compliances, holding-voltage and back-emf factors and gains (hip, ankle A, ankle B), the
#: rate gain, the supply voltage, the seven joint-angle resolutions of q[2:], the drives'
#: encoder resolution, and the rate resolution and its inverse
SAMPLE_CONSTANTS = (
    ("compliance", 3),
    ("hold", 3),
    ("follow", 3),
    ("gain", 3),
    ("damping", 1),
    ("supply", 1),
    ("resolution", 7),
    ("encoder", 1),
    ("rate_resolution", 1),
    ("rate_inverse", 1),
)
_CONSTANTS = slice(SAMPLE_LAW.stop, SAMPLE_LAW.stop + sum(n for _, n in SAMPLE_CONSTANTS))
#: the compiled sample's flat output: the FMU's inputs (voltages, joint angles, joint rates),
#: the readings (q, qd), and the trailing ankle's reading (the push-off's progress)
SAMPLE_INPUTS, SAMPLE_READ_Q, SAMPLE_READ_QD, SAMPLE_TRAILING_ANKLE = slice(0, 9), slice(9, 18), slice(18, 27), 27


def _rint(x):
    """numpy's ``rint`` (to the nearest integer, halves to even, the sign kept, also of a
    zero) in exact operations, which CasADi has no operator for: ``a - floor(a)`` of
    ``a = |x|`` is exact, so the comparisons with one half decide as rint does."""
    a = ca.fabs(x)
    whole = ca.floor(a)
    part = a - whole
    return ca.copysign(whole + (part > 0.5) + (part == 0.5) * ca.fmod(whole, 2), x)


def sample_function(stance: str, quantize: bool) -> ca.Function:
    """One sample of the controller, for one stance leg: ``x -> out`` (flat vectors).

    The same arithmetic as :meth:`MetaController.read`, :meth:`~MetaController.read_drives`,
    :meth:`~MetaController.desired_torques` and :meth:`~MetaController.voltages`, operation
    for operation, so that the numbers are bit for bit theirs: the readings of the state,
    the torque law on them, the voltages; besides the voltages it gives the drives' joint
    angles and rates of the true state (the FMU's other inputs).  Constants are inputs, so
    one library serves every hardware and sensor setting."""
    x = ca.SX.sym("x", _CONSTANTS.stop)
    s, q, qd, y, law = x[SAMPLE_TIME], x[1:10], x[10:19], x[SAMPLE_DRIVES], x[SAMPLE_LAW]
    c, k = {}, _CONSTANTS.start
    for name, n in SAMPLE_CONSTANTS:
        c[name], k = x[k : k + n], k + n
    if quantize:
        q_read = ca.vertcat(q[0:2], c["resolution"] * _rint(q[2:] / c["resolution"]))
        qd_read = c["rate_resolution"] * _rint(qd * c["rate_inverse"])
        drive_read = c["encoder"] * _rint(y[6:9] / c["encoder"])
    else:
        q_read, qd_read, drive_read = q, qd, y[6:9]
    drive_rate = y[9:12]
    swap = [int(i) for i in SWAP]

    def labelled(v):
        return v[swap] if stance == "B" else v

    u = torque_law()(s, labelled(q_read), labelled(qd_read), law)
    torque = u if stance == "A" else ca.vertcat(-u[0], u[2], u[1])
    distal, proximal = [int(i) for i in _DISTAL], [int(i) for i in _PROXIMAL]
    angles_read, rates_read = q_read[distal] - q_read[proximal], qd_read[distal] - qd_read[proximal]
    target = angles_read + torque * c["compliance"]
    out = (
        c["gain"] * (target - drive_read)
        + c["damping"] * (rates_read - drive_rate)
        + c["follow"] * rates_read
        + c["hold"] * torque
    )
    volts = ca.fmin(ca.fmax(out, -c["supply"]), c["supply"])
    lab = labelled(q_read)
    name = f"meta_sample_{stance}_{'quantized' if quantize else 'exact'}"
    return ca.Function(
        name,
        [x],
        [ca.vertcat(volts, q[distal] - q[proximal], qd[distal] - qd[proximal], q_read, qd_read, lab[8] - lab[7])],
        {"cse": True},
    )


@functools.lru_cache(maxsize=None)
def _sample_library() -> dict:
    from symbolic.compiled import compile_library

    functions = [sample_function(stance, quantize) for stance in ("A", "B") for quantize in (True, False)]
    return compile_library(functions, "meta_controller_sample")


class MetaController:
    """The discrete controller; :meth:`voltages` is called once per sample.

    Legs are physical (A = mechanics leg 1, B = leg 2); ``stance`` says which one stands.
    """

    def __init__(self, control: RealisticControl, hardware: MetaHardware, parameters: ControllerParameters):
        self.control, self.hardware, self.parameters = control, hardware, parameters
        self._law = _compiled_law()
        self.stance = "A"
        self.phase = "push_off"
        self.heel_strike_time = 0.0
        self.push_off_start = None
        self.law = push_off_parameters(control)
        self.events = []
        # per-drive constants of the torque loops (hip, ankle A, ankle B), as arrays
        drives = (hardware.hip, hardware.ankle, hardware.ankle)
        g = parameters.gains
        self._compliance = np.array([1.0 / d.stiffness for d in drives])
        self._hold = np.array([d.motor.resistance / (d.efficiency * d.ratio * d.motor.torque_constant) for d in drives])
        self._follow = np.array([d.motor.torque_constant * d.ratio for d in drives])
        self._gain = np.array([g.hip, g.ankle, g.ankle])
        s = parameters.sensors
        # joint-angle resolutions of q[2:] (body, legs, feet; the knees' lower legs coarser)
        self._resolution = np.full(7, s.encoder)
        self._resolution[[2, 5]] = s.knee_encoder
        self._sample_in, self._sample_out, self._samples = None, None, None

    # -- the sensor readings -------------------------------------------------------
    def read(self, q, qd):
        """``(q, qd)`` as the encoders see them: angles quantized to their resolution, rates
        to the resolution per sample (what a difference of two readings can resolve)."""
        s = self.parameters.sensors
        if not s.quantize:
            return np.array(q, dtype=float), np.array(qd, dtype=float)
        dt = self.parameters.sample_time
        q_read = np.array(q, dtype=float)
        q_read[2:] = self._resolution * np.rint(q_read[2:] / self._resolution)
        qd_read = (s.encoder / dt) * np.rint(np.asarray(qd, float) * (dt / s.encoder))
        return q_read, qd_read

    def read_drives(self, drive_angles):
        """The drives' encoders (motor angle over the ratio) [rad at the joint]."""
        s = self.parameters.sensors
        return _quantized(drive_angles, s.encoder, s.quantize)

    # -- the compiled sample -----------------------------------------------------------
    def sample(self, t, q, qd, drive_outputs) -> np.ndarray:
        """One sample, compiled: the readings of ``(q, qd)`` and of the drives' FMU outputs
        ``drive_outputs`` (12), the torque law on them and the voltages, in one call.

        Returns the compiled sample's output buffer (overwritten by the next call): at
        :data:`SAMPLE_INPUTS` the FMU's nine inputs (the voltages of :meth:`voltages` for
        the torques of :meth:`desired_torques` on the readings, then the joint angles and
        rates of the true state), at :data:`SAMPLE_READ_Q` and :data:`SAMPLE_READ_QD` the
        readings of :meth:`read`, at :data:`SAMPLE_TRAILING_ANKLE` the stance-labelled
        trailing ankle's reading.  The numbers are bit for bit those of the methods."""
        if self._samples is None:
            self._prepare_samples()
        x = self._sample_in
        x[SAMPLE_TIME] = t - self.heel_strike_time
        x[1:10], x[10:19], x[SAMPLE_DRIVES], x[SAMPLE_LAW] = q, qd, drive_outputs, self.law
        self._samples[self.stance]()
        return self._sample_out

    def sample_input(self) -> np.ndarray:
        """A compiled sample's flat input (see :data:`SAMPLE_TIME` and the slices after it)
        with this controller's constants in place, the rest zero."""
        s = self.parameters.sensors
        dt = self.parameters.sample_time
        # the same doubles as read() and read_drives() use
        constants = {
            "compliance": self._compliance,
            "hold": self._hold,
            "follow": self._follow,
            "gain": self._gain,
            "damping": self.parameters.gains.damping,
            "supply": self.hardware.supply.voltage,
            "resolution": self._resolution,
            "encoder": s.encoder,
            "rate_resolution": s.encoder / dt,
            "rate_inverse": dt / s.encoder,
        }
        x = np.zeros(_CONSTANTS.stop)
        x[_CONSTANTS] = np.concatenate(
            [np.atleast_1d(np.asarray(constants[n], dtype=float)) for n, _ in SAMPLE_CONSTANTS]
        )
        return x

    def _prepare_samples(self):
        library = _sample_library()
        mode = "quantized" if self.parameters.sensors.quantize else "exact"
        self._sample_in = self.sample_input()
        self._sample_out = np.zeros(SAMPLE_TRAILING_ANKLE + 1)
        self._samples = {
            stance: library[f"meta_sample_{stance}_{mode}"].bind([self._sample_in], [self._sample_out])
            for stance in ("A", "B")
        }

    def push_off_over(self, trailing_ankle) -> bool:
        """:meth:`push_off_done` on the trailing ankle's reading (the sample's
        :data:`SAMPLE_TRAILING_ANKLE`), two float comparisons."""
        return self.phase == "push_off" and trailing_ankle - self.push_off_start <= -self.control.push_off_range

    # -- the phase logic ---------------------------------------------------------------
    def heel_strike(self, t, q):
        """The swing leg's heel switch closed: swap stance, start the push-off."""
        self.stance = "B" if self.stance == "A" else "A"
        self.phase = "push_off"
        self.heel_strike_time = t
        self.law = push_off_parameters(self.control)
        lab_q = self._labelled(q)
        self.push_off_start = lab_q[8] - lab_q[7]
        self.events.append((t, "heel_strike", self.stance))

    def start_swing(self, t, q, qd):
        lab_q, lab_qd = self._labelled(q), self._labelled(qd)
        s = t - self.heel_strike_time
        self.law = swing_parameters(self.control, lab_q[6] - lab_q[3], lab_qd[6] - lab_qd[3], s)
        self.phase = "swing"
        self.events.append((t, "swing", self.stance))

    def push_off_done(self, q) -> bool:
        lab_q = self._labelled(q)
        return self.phase == "push_off" and (lab_q[8] - lab_q[7]) - self.push_off_start <= -self.control.push_off_range

    # -- the torques and the voltages ---------------------------------------------------
    def _labelled(self, x):
        return x[SWAP] if self.stance == "B" else x

    def desired_torques(self, t, q, qd) -> np.ndarray:
        """The torque law on the readings, in physical drives ``(hip: B relative to A, ankle A, ankle B)``."""
        u = self._law(t - self.heel_strike_time, self._labelled(q), self._labelled(qd), self.law)[0]
        if self.stance == "A":
            return u
        return np.array([-u[0], u[2], u[1]])

    def voltages(self, torques, joint_angles, joint_rates, drive_angles, drive_rates) -> np.ndarray:
        """Each drive's motor voltage for its desired joint torque (physical order).

        The motor follows ``joint angle + torque / stiffness`` with a PD loop, the back-emf
        of the joint's own motion fed forward (so that a drive asked for no torque moves
        with its joint instead of dragging it) and the voltage that holds the torque."""
        target = joint_angles + torques * self._compliance
        out = (
            self._gain * (target - drive_angles)
            + self.parameters.gains.damping * (joint_rates - drive_rates)
            + self._follow * joint_rates
            + self._hold * torques
        )
        v = self.hardware.supply.voltage
        return np.minimum(np.maximum(out, -v), v)


_DISTAL, _PROXIMAL = np.array([6, 5, 8]), np.array([3, 4, 7])


def joint_angles(q, qd):
    """The drives' joints (hip: leg B minus leg A upper leg; ankles: foot minus lower leg)."""
    return q[_DISTAL] - q[_PROXIMAL], qd[_DISTAL] - qd[_PROXIMAL]


__all__ = [
    "SAMPLE_DRIVES",
    "SAMPLE_INPUTS",
    "SAMPLE_LAW",
    "SAMPLE_READ_Q",
    "SAMPLE_READ_QD",
    "SAMPLE_STATE",
    "SAMPLE_TIME",
    "SAMPLE_TRAILING_ANKLE",
    "ControllerParameters",
    "DriveGains",
    "MetaController",
    "SensorParameters",
    "joint_angles",
    "sample_function",
]
