"""What a walker is to the analysis chain.

Every walker (simple, passive, seven-link, the co-simulated prototype) offers the
same small interface, so fixed points, Floquet analysis, the step-to-step system
and the GSN never ask which walker they have:

* ``state_names`` and ``nominal_state``: the step-to-step state ``v`` (the
  independent initial conditions of a step, just after heel strike);
* ``nominal_step_time`` [model time units];
* ``length_unit`` [m per model length unit], to give floor heights in metres;
* ``weight`` [model energy units per model length unit]: ``M g``, the energy a
  unit step-down adds;
* ``step(v, floor_height, jacobian)`` -> :class:`Step` or :class:`Fall`;
* ``energy(v)`` and ``energy_gradient(v)``: mechanical energy of a start-of-step
  state [model energy units], for the mode energies of Figs. 9 and 10.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class FallKind(enum.Enum):
    """How a step failed."""

    BACKWARD = "backward"  #: the stance leg never passed vertical
    FORWARD = "forward"  #: the swing foot did not land before the hip reached the floor
    #: the step ended in a state the step-to-step coordinates cannot describe (for the
    #: seven-link walker: a heel strike with other contacts than the section's)
    OFF_SECTION = "off_section"
    #: not a fall: the simulation could not go on (a contact solver with no admissible set,
    #: a singular contact set, a non-finite state); the reason says which, the time when
    NUMERICAL = "numerical"


@dataclass(frozen=True)
class Fall:
    """A step that ended in a fall, or in a numerical failure (kind NUMERICAL): a typed result,
    never a NaN."""

    kind: FallKind
    reason: str
    time: float = float("nan")  #: time into the step when the fall or the failure happened [model time units]
    fell: bool = field(default=True, init=False)


@dataclass(frozen=True)
class Step:
    """A completed step.

    Attributes
    ----------
    next_state : ndarray, shape (n_v,)
        Step-to-step state at the start of the next step.
    step_time : float
        Duration of this step [model time units].
    impact_energy_loss : float
        Kinetic energy lost at heel strike (>= 0) [model energy units].
    values : ndarray
        All outputs of the reset stacked; ``index`` maps each name to its rows.
    index : dict
        ``{output name: slice}`` into ``values`` and the rows of ``jacobian``.
    jacobian : ndarray, shape (n_values, n_v + 1), optional
        Derivatives of ``values`` with respect to ``(v, h)``.
    jacobian_error : float, optional
        For a finite-difference Jacobian, the largest change of an entry when the
        difference step is made four times larger (None for exact derivatives).
    """

    next_state: np.ndarray
    step_time: float
    impact_energy_loss: float
    values: np.ndarray
    index: dict
    jacobian: np.ndarray | None = None
    jacobian_error: float | None = None
    fell: bool = field(default=False, init=False)

    def output(self, name: str):
        """One named output: a float, or an array for vector outputs."""
        rows = self.values[self.index[name]]
        return float(rows[0]) if len(rows) == 1 else rows.copy()

    @property
    def outputs(self) -> dict:
        """Every named output (interleg angle, step length, ...)."""
        return {name: self.output(name) for name in self.index}

    def derivative(self, output: str) -> np.ndarray:
        """Rows of ``output`` in the Jacobian: shape (n_rows, n_v + 1), last column d/dh."""
        if self.jacobian is None:
            raise ValueError("this step was evaluated without its Jacobian; call step(..., jacobian=True)")
        return self.jacobian[self.index[output]]


StepResult = Step | Fall
