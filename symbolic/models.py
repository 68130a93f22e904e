"""Walker models by name, for command lines and for tasks sent to other processes.

A task carries ``(model name, parameter dict)``, not a walker: the receiving
process rebuilds the walker (and loads its compiled step map from the cache).
"""

from __future__ import annotations

import dataclasses

from .fixed_point import FixedPointNotFound
from .realistic_walker import GaitDesignFailed, GaitTarget, RealisticSetup, RealisticWalkerParameters, designed_walker
from .simple_walker import PassiveWalker, PassiveWalkerParameters, SimpleWalker, SimpleWalkerParameters
from .spring_swing_walker import NoSpringDesign, SpringSwingParameters, SpringSwingWalker

#: every walker a command accepts: name -> (parameter dataclass, constructor from it)
MODELS = {
    "simple": (SimpleWalkerParameters, SimpleWalker),
    "passive": (PassiveWalkerParameters, PassiveWalker),
    "spring": (SpringSwingParameters, SpringSwingWalker),
    "realistic": (RealisticSetup, designed_walker),
}


#: what a walker's constructor raises when no gait of the asked kind exists at these parameters
#: (the parameters themselves are valid: a sweep records the reason and goes on)
NO_GAIT = (GaitDesignFailed, NoSpringDesign, FixedPointNotFound)


def build_walker(model: str, parameters: dict | None = None):
    """The walker called ``model`` with the given parameter fields."""
    try:
        params_cls, walker_cls = MODELS[model]
    except KeyError:
        raise ValueError(f"unknown model {model!r}; choose from {', '.join(MODELS)}") from None
    return walker_cls(params_cls(**(parameters or {})))


def parameters_of(walker) -> dict:
    """The fields ``build_walker`` takes for this walker, as a plain dict (JSON-ready)."""
    return dataclasses.asdict(getattr(walker, "setup", walker.parameters))


@dataclasses.dataclass(frozen=True)
class WalkerAtSpeed:
    """Picklable ``speed -> SimpleWalker`` for sweeps that run on other processes."""

    base: SimpleWalkerParameters

    def __call__(self, speed):
        return SimpleWalker(self.base, retraction_speed=float(speed))

    def nominal(self) -> dict:
        """The gait every speed shares: ``step_time`` [sqrt(l/g)], ``step_length`` [l] and the
        ``fixed_point``; a ``ValueError`` if no such gait exists."""
        gait = self(0.0).nominal
        return {"step_time": gait.step_time, "step_length": gait.step_length, "fixed_point": gait.fixed_point.tolist()}


@dataclasses.dataclass(frozen=True)
class RealisticAtSpeed:
    """Picklable ``speed -> realistic walker`` with the nominal gait solved at that speed."""

    base: RealisticSetup

    def __call__(self, speed):
        return designed_walker(dataclasses.replace(self.base, retraction_speed=float(speed)))

    def nominal(self) -> dict:
        """The gait every speed shares: ``step_time`` [s] and ``step_length`` [m] of Table I's
        walker; its ``fixed_point`` is None (each speed's gait is designed on its own)."""
        target, table = GaitTarget(self.base.step_length, self.base.froude), RealisticWalkerParameters()
        return {
            "step_time": target.step_time(table),
            "step_length": target.step_length * table.leg_length,
            "fixed_point": None,
        }


def walker_of_gait(step_length, step_time, speed):
    """The simple walker with a given nominal step length [l], step time [sqrt(l/g)] and speed."""
    return SimpleWalker(
        SimpleWalkerParameters(step_length=step_length, froude=step_length / step_time), retraction_speed=float(speed)
    )
