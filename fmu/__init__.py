"""Meta's hardware and controller exported as FMI 2.0 or 3.0 co-simulation FMUs, and the SSP system.

``python -m fmu.export --out DIR`` builds ``MetaHardware.fmu`` from the CasADi derivation in
:mod:`hardware.dynamics` (see :mod:`fmu.export`), ``--controller FILE.fmu`` the controller's
FMU (:mod:`fmu.controller_fmu`) and ``--system DIR`` the SSP archive of both
(:mod:`fmu.ssp`); :mod:`fmu.cosimulation` is the fmpy master algorithm that co-simulates
the drives with the seven-link mechanics; :mod:`fmu.experiments` the virtual prototype's
experiments (Figs. 6, 15 and 18).
"""
