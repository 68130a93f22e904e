"""Meta's hardware exported as an FMI 2.0 or 3.0 co-simulation FMU.

``python -m fmu.export --out DIR`` builds ``MetaHardware.fmu`` from the CasADi derivation in
:mod:`hardware.dynamics` (see :mod:`fmu.export`); :mod:`fmu.cosimulation` is the fmpy master
algorithm that co-simulates it with the seven-link mechanics; :mod:`fmu.experiments` the
virtual prototype's experiments (Figs. 6, 15 and 18).
"""
