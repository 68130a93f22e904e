"""Meta's hardware: motors, gearboxes, cable drives, series elastic ankles, sensors, 1 kHz control.

Not built yet: issue 5 adds it, as CasADi expressions with frozen parameter
dataclasses, for the FMU in :mod:`fmu`.
"""
