"""Meta's hardware: motors, gearboxes, cable drives and series elastic ankles.

:mod:`hardware.parameters` holds the drives as frozen dataclasses (data-sheet values,
the paper's ratios and sensor figures, the derived SEA stiffness, and the stated
assumptions); :mod:`hardware.dynamics` derives their equations with CasADi, the source
of the FMU in :mod:`fmu`; :mod:`hardware.controller` is Meta's 1 kHz controller with its
sensors, for the co-simulation in :mod:`fmu.cosimulation`.
"""

from .dynamics import hardware_model
from .parameters import DriveParameters, MetaHardware, MotorParameters, SupplyParameters

__all__ = ["DriveParameters", "MetaHardware", "MotorParameters", "SupplyParameters", "hardware_model"]
