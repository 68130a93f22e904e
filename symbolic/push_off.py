"""The push-off policy (shared by every walker): how much energy the trailing leg adds.

The paper's push-off adds the same energy at every step.  Its section VI asks for a
push-off whose energy depends on the state of the same step, to cancel the first-step
effect of a disturbance that swing-leg retraction cannot touch.  A policy here is

    E = clip(E0 + gain * (K* - K), 0, maximum)

with ``K`` the kinetic energy just after heel strike (before the push-off), ``K*`` its
value on the nominal gait and ``E0`` the nominal push-off energy.  ``gain = 0`` is the
paper's constant push-off; ``gain = 1`` restores the nominal post-push-off kinetic
energy to first order.  A push-off cannot take energy out (the lower limit 0), and an
actuator has a maximum.  On the nominal gait ``K = K*``, so every policy keeps the
nominal gait: a policy changes how the walker rejects disturbances, not how it walks.

The same formula serves numbers (the realistic walker sets its ankle torque per step)
and CasADi expressions (the simple walker's compiled step map), through ``fmin`` and
``fmax`` arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: the "no maximum" of a compiled step map, in the walker's energy units
UNLIMITED = 1e9


@dataclass(frozen=True)
class PushOffPolicy:
    """Push-off energy as a function of the kinetic energy after heel strike.

    Attributes
    ----------
    gain : float
        Energy added per unit of kinetic-energy deficit after heel strike [-]
        (0: constant push-off, as in the paper).
    maximum : float or None
        Largest push-off energy [the walker's energy unit: M g l for the simple
        walker, J for the realistic one]; None for no limit.
    """

    gain: float = 0.0
    maximum: float | None = None

    def __post_init__(self):
        if not (isinstance(self.gain, (int, float)) and math.isfinite(self.gain)):
            raise ValueError(f"push-off gain must be a finite number, got {self.gain!r}")
        if self.maximum is not None and not (isinstance(self.maximum, (int, float)) and self.maximum > 0):
            raise ValueError(f"push-off maximum must be positive or None (no limit), got {self.maximum!r}")

    @property
    def limit(self) -> float:
        """The maximum as a number (:data:`UNLIMITED` for None)."""
        return UNLIMITED if self.maximum is None else float(self.maximum)

    def energy(self, nominal_energy, nominal_kinetic, kinetic, fmin=min, fmax=max):
        """Push-off energy for kinetic energy ``kinetic`` after heel strike."""
        return policy_energy(nominal_energy, self.gain, self.limit, nominal_kinetic, kinetic, fmin, fmax)


def policy_energy(nominal_energy, gain, maximum, nominal_kinetic, kinetic, fmin=min, fmax=max):
    """``clip(E0 + gain (K* - K), 0, maximum)``; numbers or CasADi expressions alike."""
    return fmin(fmax(nominal_energy + gain * (nominal_kinetic - kinetic), 0.0), maximum)


__all__ = ["PushOffPolicy", "UNLIMITED", "policy_energy"]
