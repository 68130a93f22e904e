"""Meta's hardware exported as an FMI co-simulation FMU, and the fmpy master algorithm.

Not built yet: issue 5 adds ``python -m fmu.export`` and the co-simulation with the
seven-link mechanics.
"""
