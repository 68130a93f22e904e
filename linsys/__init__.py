"""Step-to-step analysis of any walker: Floquet modes, (A, B, C, D), GSN, impulse responses, sweeps.

The names below load with their modules when first used (PEP 562), so that a command line
(``python -m linsys.gsn``) can start its Dask workers before python-control and the models
load; ``from linsys import gait_sensitivity_norm`` works as always.
"""

import importlib

#: each public name and the module that defines it
_EXPORTS = {
    "FloquetAnalysis": ".floquet",
    "FloquetMode": ".floquet",
    "floquet_analysis": ".floquet",
    "UnstableGait": ".gait_sensitivity",
    "gait_sensitivity_norm": ".gait_sensitivity",
    "inverse_gsn_mm": ".gait_sensitivity",
    "ImpulseResponse": ".impulse_response",
    "linear_impulse_response": ".impulse_response",
    "nonlinear_impulse_response": ".impulse_response",
    "AnalysisSpec": ".step_to_step",
    "StepToStepSystem": ".step_to_step",
    "step_to_step_system": ".step_to_step",
    "GaitAnalysis": ".sweep",
    "analyse_gait": ".sweep",
    "parameter_study": ".sweep",
    "retraction_sweep": ".sweep",
    "__version__": "symbolic.version",
}

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
