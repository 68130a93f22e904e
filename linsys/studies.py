"""The paper's studies of the simulation models, which its figures draw.

Simple walker: the retraction sweep (Figs. 7 to 10 and 16), the impulse responses
(Fig. 14), the parameter study (Fig. 17) and the random-floor trials (Fig. 19, left).
Realistic walker: the sweep (Figs. 11 and 18), the impulse responses (Fig. 15) and, if
asked, the random-floor trials (Fig. 19, right).  Each function returns what it computed
by name; :mod:`linsys.plots` draws it and :mod:`linsys.reproduce` compares it with the paper.
"""

from __future__ import annotations

import numpy as np

from symbolic.models import RealisticAtSpeed, WalkerAtSpeed, walker_of_gait
from symbolic.realistic_walker import RealisticSetup
from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters

from .cli import parse_speeds
from .impulse_response import nonlinear_impulse_response
from .rejection import DEFAULT_REJECTION_SPEEDS, DEFAULT_STEPS, DEFAULT_TRIALS, rejection_sweep
from .sweep import analyse_gait, parameter_study, retraction_sweep

#: Fig. 14's retraction speeds
SIMPLE_RESPONSE_SPEEDS = (-0.6, -0.3, 0.0)
#: Fig. 15's retraction speeds: fast retraction, the GSN optimum's neighbourhood, none
REALISTIC_RESPONSE_SPEEDS = (-1.0, -0.5, 0.0)
#: Fig. 17's grid of nominal step lengths [l] and step times [sqrt(l/g)]
STUDY_LENGTHS, STUDY_TIMES = (0.44, 0.54, 0.64), (3.0, 3.375, 3.75)


def impulse_responses(walkers) -> list:
    """``(speed, linear, nonlinear)`` impulse responses of each ``(speed, walker)``."""
    out = []
    for speed, walker in walkers:
        gait = analyse_gait(walker)
        out.append((speed, gait.impulse_response, nonlinear_impulse_response(gait.walker, gait.fixed_point)))
    return out


def simple_studies(quick: bool = False, runner=None, store=None) -> dict:
    """``simple_sweep``, ``simple_responses``, ``parameter_study`` and ``simple_rejection``
    (every reading of the paper's 97.5 % from the same trials, kept in ``store``)."""
    mapper = runner.map if runner else map
    step = 0.05 if quick else 0.02
    speeds = np.round(np.arange(-1.0, 0.3 + 1e-9, step), 10)
    results = {"simple_sweep": retraction_sweep(WalkerAtSpeed(SimpleWalkerParameters()), speeds, mapper=mapper)}
    results["simple_responses"] = impulse_responses(
        [(s, SimpleWalker(retraction_speed=s)) for s in SIMPLE_RESPONSE_SPEEDS]
    )
    study_speeds = np.round(np.arange(-1.0, 0.3 + 1e-9, 0.1 if quick else 0.05), 10)
    results["parameter_study"] = parameter_study(
        walker_of_gait, study_speeds, STUDY_LENGTHS, STUDY_TIMES, mapper=mapper
    )
    if quick:
        r_speeds, trials = np.round(np.arange(-0.8, 0.12 + 1e-9, 0.115), 10), 50
    else:
        r_speeds, trials = np.round(np.arange(-0.8, 0.12 + 1e-9, 0.04), 10), 200
    results["simple_rejection"] = rejection_sweep(
        "simple", {}, r_speeds, trials=trials, compare_criteria=True, runner=runner, store=store
    )
    return results


def realistic_studies(quick: bool = False, runner=None, with_rejection=False, store=None) -> dict:
    """``realistic_sweep``, ``realistic_responses`` and with ``with_rejection``
    ``realistic_rejection`` (True: the command line's defaults; or a dict of ``speeds``,
    ``trials``, ``steps`` and ``compare_criteria``)."""
    mapper = runner.map if runner else map
    make = RealisticAtSpeed(RealisticSetup())
    speeds = np.round(np.arange(-1.5, 0.6 + 1e-9, 0.15 if quick else 0.07), 10)
    results = {"realistic_sweep": retraction_sweep(make, speeds, tol=1e-2 if quick else 2e-3, mapper=mapper)}
    results["realistic_responses"] = impulse_responses([(s, make(s)) for s in REALISTIC_RESPONSE_SPEEDS])
    if with_rejection:
        parameters = {"step_length": 0.54, "froude": 0.16, "dt": RealisticSetup.dt}  # as the command line's
        plan = with_rejection if isinstance(with_rejection, dict) else {}
        results["realistic_rejection"] = rejection_sweep(
            "realistic",
            parameters,
            plan.get("speeds", parse_speeds(DEFAULT_REJECTION_SPEEDS["realistic"])),
            trials=plan.get("trials", DEFAULT_TRIALS["realistic"]),
            steps=plan.get("steps", DEFAULT_STEPS["realistic"]),
            tolerance_mm=0.02,
            compare_criteria=plan.get("compare_criteria", False),
            runner=runner,
            store=store,
        )
    return results
