"""Symbolic models of limit cycle walkers, derived with CasADi and compiled once.

* :mod:`symbolic.simple_walker` -- the simple point-mass walker and Garcia's model;
* :mod:`symbolic.swing_leg` -- the prescribed swing-leg trajectory and eq. (1);
* :mod:`symbolic.hybrid` -- flow, guard and reset of one step, with event location;
* :mod:`symbolic.fixed_point` -- Newton iteration for limit cycles;
* :mod:`symbolic.walker` -- the interface every walker offers the analysis chain.
"""

from .fixed_point import FixedPoint, FixedPointNotFound, fixed_point
from .simple_walker import PassiveWalker, PassiveWalkerParameters, SimpleWalker, SimpleWalkerParameters
from .version import __version__
from .walker import Fall, FallKind, Step, Walker

__all__ = [
    "FixedPoint",
    "FixedPointNotFound",
    "fixed_point",
    "PassiveWalker",
    "PassiveWalkerParameters",
    "SimpleWalker",
    "SimpleWalkerParameters",
    "Fall",
    "FallKind",
    "Step",
    "Walker",
    "__version__",
]
