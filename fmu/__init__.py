"""Meta's hardware exported as an FMI 2.0 co-simulation FMU (issue 5).

``python -m fmu.export --out DIR`` builds ``MetaHardware.fmu`` from the CasADi derivation in
:mod:`hardware.dynamics` (see :mod:`fmu.export`).  Still to come: the fmpy master algorithm
that co-simulates it with the seven-link mechanics, and FMI 3.0.
"""
