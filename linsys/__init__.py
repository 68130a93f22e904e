"""Step-to-step analysis of any walker: Floquet modes, (A, B, C, D), GSN, impulse responses, sweeps."""

from symbolic.version import __version__

from .floquet import FloquetAnalysis, FloquetMode, floquet_analysis
from .gait_sensitivity import UnstableGait, gait_sensitivity_norm, inverse_gsn_mm
from .impulse_response import ImpulseResponse, linear_impulse_response, nonlinear_impulse_response
from .step_to_step import AnalysisSpec, StepToStepSystem, step_to_step_system
from .sweep import GaitAnalysis, analyse_gait, parameter_study, retraction_sweep

__all__ = [
    "FloquetAnalysis",
    "FloquetMode",
    "floquet_analysis",
    "UnstableGait",
    "gait_sensitivity_norm",
    "inverse_gsn_mm",
    "ImpulseResponse",
    "linear_impulse_response",
    "nonlinear_impulse_response",
    "AnalysisSpec",
    "StepToStepSystem",
    "step_to_step_system",
    "GaitAnalysis",
    "analyse_gait",
    "parameter_study",
    "retraction_sweep",
    "__version__",
]
