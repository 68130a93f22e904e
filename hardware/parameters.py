"""Meta's actuators as data: motors, gearboxes, cable drives and the series elastic ankle.

Every value is a field a user can change.  Where a value comes from, stated once:

* **data sheet**: the maxon RE 35 (graphite brushes, 90 W) with its 24 V winding, as we know
  its catalogue page: terminal resistance 0.611 ohm, terminal inductance 0.082 mH, torque
  constant 30.2 mN m/A (speed constant 316 rpm/V), rotor inertia 67.9 g cm^2, no-load
  current 0.137 A at 7 220 rpm, maximum continuous current about 3.2 A.  Check them against
  the data sheet of your motor.  The paper (section II-C) gives the type only.
* **paper**: the gear ratios (hip 103:1 planetary and a cable drive; ankle 23:1 planetary
  and a 4:1 cable reduction), the encoder resolutions (2e-4 rad on actuated joints, 3e-3
  rad on the knees) and the SEA torque resolution (4e-3 N m).
* **derived**: the SEA stiffness.  The ankle torque is read from the elongation of the
  series elastic element; a torque resolution of 4e-3 N m from an elongation read at the
  actuated-joint encoder resolution of 2e-4 rad gives ``k = 4e-3 / 2e-4 = 20 N m/rad`` at
  the ankle joint.
* **assumption** (no source; chosen as typical of such drives and stated here): the
  planetary gearheads' efficiencies (three stages 0.72, two stages 0.81) and inertias
  (reflected to the motor, 0.8 and 0.4 g cm^2), the hip cable drive's ratio (1:1) and
  stiffness (2000 N m/rad at the joint), the cable damping, the motors' viscous friction,
  a 36 V supply and a 30 A amplifier current limit.  Meta's own are not given.  With a
  24 V supply the hip's back-emf limits the swing and the co-simulated gait limps (step
  times alternate between 0.77 and 1.0 s); at 36 V the motor stays below its 12 000 rpm
  limit (no-load speed 11 400 rpm).  The swing's first 0.1 s asks the hip for about 20 A
  (the winding's stall current is 39 A); at 15 A the swing lags behind its trajectory on
  every other step and the gait limps (0.79 and 1.0 s), at 30 A it does not.

Angles of a drive are measured at its joint; a drive's torque acts on its joint (the hip:
on the swing leg relative to the stance leg, as the seven-link model's ``u[0]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields


@dataclass(frozen=True)
class Range:
    """The values a parameter may take: finite, above ``lower`` and below ``upper``, each bound
    included when its ``*_closed`` flag is set.  The FMU's C checks are written from these."""

    lower: float = 0.0
    lower_closed: bool = False
    upper: float = math.inf
    upper_closed: bool = False

    def admits(self, value) -> bool:
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            return False
        above = value >= self.lower if self.lower_closed else value > self.lower
        below = value <= self.upper if self.upper_closed else value < self.upper
        return above and below

    def describe(self) -> str:
        if self.upper == math.inf and self.lower == 0.0:
            return f"a finite {'non-negative' if self.lower_closed else 'positive'} number"
        return (
            f"a number in {'[' if self.lower_closed else '('}{self.lower:g}, {self.upper:g}"
            f"{']' if self.upper_closed else ')'}"
        )


POSITIVE = Range()
NON_NEGATIVE = Range(lower_closed=True)
FRACTION = Range(upper=1.0, upper_closed=True)

#: the admissible range of every parameter, by the last part of its name: the one statement of
#: the rules, used by the dataclasses below and written into the FMU's C checks
PARAMETER_RANGES = {
    "resistance": POSITIVE,
    "inductance": POSITIVE,
    "torque_constant": POSITIVE,
    "rotor_inertia": POSITIVE,
    "viscous_friction": NON_NEGATIVE,
    "coulomb_friction": NON_NEGATIVE,
    "gear_ratio": POSITIVE,
    "cable_ratio": POSITIVE,
    "efficiency": FRACTION,
    "gear_inertia": NON_NEGATIVE,
    "stiffness": POSITIVE,
    "damping": NON_NEGATIVE,
    "voltage": POSITIVE,
    "current_limit": POSITIVE,
}


def _check_fields(owner, instance):
    for f in fields(instance):
        if f.name in PARAMETER_RANGES:
            value = getattr(instance, f.name)
            if not PARAMETER_RANGES[f.name].admits(value):
                raise ValueError(f"{owner}.{f.name} must be {PARAMETER_RANGES[f.name].describe()}, got {value!r}")


@dataclass(frozen=True)
class MotorParameters:
    """A brushed DC motor (defaults: maxon RE 35, 24 V winding, data sheet).

    Attributes
    ----------
    resistance : float          terminal resistance [ohm]
    inductance : float          terminal inductance [H]
    torque_constant : float     [N m/A], equal to the back-emf constant [V s/rad]
    rotor_inertia : float       [kg m^2]
    viscous_friction : float    [N m s/rad] (assumption)
    coulomb_friction : float    [N m]: no-load current times torque constant (data sheet)
    """

    resistance: float = 0.611
    inductance: float = 0.082e-3
    torque_constant: float = 30.2e-3
    rotor_inertia: float = 67.9e-7
    viscous_friction: float = 1.0e-6
    coulomb_friction: float = 0.137 * 30.2e-3

    def __post_init__(self):
        _check_fields("motor", self)


@dataclass(frozen=True)
class DriveParameters:
    """A motor, its gearhead and cable drive, and the compliant coupling to the joint.

    Attributes
    ----------
    motor : MotorParameters
    gear_ratio : float          planetary gearhead ratio [-] (paper)
    cable_ratio : float         cable-drive reduction [-] (paper for the ankle, assumption for the hip)
    efficiency : float          gearhead efficiency, applied to the transmitted torque [-] (assumption)
    gear_inertia : float        gearhead inertia reflected to the motor [kg m^2] (assumption)
    stiffness : float           coupling stiffness at the joint [N m/rad]: the SEA spring
                                (derived) or the cable (assumption)
    damping : float             coupling damping at the joint [N m s/rad] (assumption)
    """

    motor: MotorParameters = field(default_factory=MotorParameters)
    gear_ratio: float = 103.0
    cable_ratio: float = 1.0
    efficiency: float = 0.72
    gear_inertia: float = 0.8e-7
    stiffness: float = 2000.0
    damping: float = 1.0

    def __post_init__(self):
        _check_fields("drive", self)

    @property
    def ratio(self) -> float:
        """Motor turns per joint turn [-]."""
        return self.gear_ratio * self.cable_ratio


def hip_drive() -> DriveParameters:
    """Hip: RE 35, 103:1 planetary (three stages), cable drive (ratio and stiffness assumed)."""
    return DriveParameters(
        gear_ratio=103.0, cable_ratio=1.0, efficiency=0.72, gear_inertia=0.8e-7, stiffness=2000.0, damping=1.0
    )


#: SEA stiffness at the ankle joint, from the paper's sensor figures [N m/rad]
SEA_TORQUE_RESOLUTION = 4e-3
ENCODER_RESOLUTION = 2e-4
KNEE_ENCODER_RESOLUTION = 3e-3
SEA_STIFFNESS = SEA_TORQUE_RESOLUTION / ENCODER_RESOLUTION


def ankle_drive() -> DriveParameters:
    """Ankle: RE 35, 23:1 planetary (two stages), 4:1 cable with the series elastic element."""
    return DriveParameters(
        gear_ratio=23.0, cable_ratio=4.0, efficiency=0.81, gear_inertia=0.4e-7, stiffness=SEA_STIFFNESS, damping=0.01
    )


@dataclass(frozen=True)
class SupplyParameters:
    """The amplifiers' limits (assumptions).

    Attributes
    ----------
    voltage : float         supply voltage, the largest motor voltage [V]
    current_limit : float   amplifier current limit [A]
    """

    voltage: float = 36.0
    current_limit: float = 30.0

    def __post_init__(self):
        _check_fields("supply", self)


@dataclass(frozen=True)
class MetaHardware:
    """All of Meta's actuators: the hip drive, two identical ankle drives, the supply."""

    hip: DriveParameters = field(default_factory=hip_drive)
    ankle: DriveParameters = field(default_factory=ankle_drive)
    supply: SupplyParameters = field(default_factory=SupplyParameters)

    def flat(self) -> dict:
        """Every parameter by its structured name (``hip.motor.resistance``, ``supply.voltage``, ...)."""
        out = {}
        for drive in ("hip", "ankle"):
            d = getattr(self, drive)
            for f in fields(MotorParameters):
                out[f"{drive}.motor.{f.name}"] = float(getattr(d.motor, f.name))
            for f in fields(DriveParameters):
                if f.name != "motor":
                    out[f"{drive}.{f.name}"] = float(getattr(d, f.name))
        for f in fields(SupplyParameters):
            out[f"supply.{f.name}"] = float(getattr(self.supply, f.name))
        return out

    @classmethod
    def from_flat(cls, values: dict) -> "MetaHardware":
        """The hardware with the named parameters changed; unknown names are refused."""
        base = cls().flat()
        unknown = sorted(set(values) - set(base))
        if unknown:
            raise ValueError(f"unknown hardware parameter(s) {unknown}; known: {sorted(base)}")
        merged = {**base, **{k: float(v) for k, v in values.items()}}

        def drive(name):
            motor = MotorParameters(**{f.name: merged[f"{name}.motor.{f.name}"] for f in fields(MotorParameters)})
            rest = {f.name: merged[f"{name}.{f.name}"] for f in fields(DriveParameters) if f.name != "motor"}
            return DriveParameters(motor=motor, **rest)

        supply = SupplyParameters(**{f.name: merged[f"supply.{f.name}"] for f in fields(SupplyParameters)})
        return cls(drive("hip"), drive("ankle"), supply)


#: units of the parameters, by the last part of their names
PARAMETER_UNITS = {
    "resistance": "Ohm",
    "inductance": "H",
    "torque_constant": "N.m/A",
    "rotor_inertia": "kg.m2",
    "viscous_friction": "N.m.s/rad",
    "coulomb_friction": "N.m",
    "gear_ratio": "1",
    "cable_ratio": "1",
    "efficiency": "1",
    "gear_inertia": "kg.m2",
    "stiffness": "N.m/rad",
    "damping": "N.m.s/rad",
    "voltage": "V",
    "current_limit": "A",
}
