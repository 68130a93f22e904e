"""What a walker is to the analysis chain: the :class:`Walker` protocol, :class:`Step` and
:class:`Fall`.

Every walker (simple, passive, spring, seven-link, the co-simulated prototype) offers the
same small interface, so fixed points, Floquet analysis, the step-to-step system, the GSN
and the random-floor trials never ask which walker they have.  What to analyse (which
disturbances, which indicators, their weights) is not the walker's: it travels beside it
(:class:`linsys.step_to_step.AnalysisSpec`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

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
        For a finite-difference Jacobian, an estimate of its error (None for exact
        derivatives): the realistic walker's is the largest change of an entry when the
        difference step is made four times larger; the virtual Meta's the largest
        disagreement of a column's forward and backward differences, relative to the column
        (``fmu.cosimulation.VirtualMeta.differences``).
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


@runtime_checkable
class Walker(Protocol):
    """What the analysis needs of a walker.

    A walker class states it by deriving from this protocol, which also gives it the
    defaults below; any other object with these members is a walker too
    (``isinstance(obj, Walker)`` checks that they exist).

    Attributes
    ----------
    name : str
        The model's name (:data:`symbolic.models.MODELS`).
    state_names : tuple of str
        The step-to-step state ``v``: the independent initial conditions of a step.
    nominal_state : ndarray
        Where a fixed-point search starts.
    nominal_step_time : float
        [model time units].
    length_unit : float
        Metres per model length unit, to give floor heights in metres.
    weight : float
        ``M g`` [model energy units per model length unit]: the energy a unit step-down adds.
    disturbance_names : tuple of str
        The disturbances that act on it (``floor_height``; ``hip_impulse`` if it has
        :meth:`hip_impulse_direction`).
    indicator_names : tuple of str
        The gait indicators its steps report (named outputs of :class:`Step`).
    disturbance_states : tuple of str
        States that only carry the last disturbance (Floquet analysis leaves them out).
    section_before_impact : bool
        Whether ``v`` is taken just before the heel strike that closes a step.
    fixed_point_tolerance : float
        ``max |P(v) - v|`` a fixed point needs.
    fixed_point_polish : bool
        Whether one more Newton step below the tolerance reaches rounding level (an exact
        step map) or not (a map accurate to about the tolerance).
    """

    name: str
    state_names: tuple
    nominal_state: np.ndarray
    nominal_step_time: float
    length_unit: float
    weight: float
    disturbance_names: tuple = ("floor_height",)
    indicator_names: tuple = ("step_time", "step_length")
    disturbance_states: tuple = ()
    section_before_impact: bool = False
    fixed_point_tolerance: float = 1e-10
    fixed_point_polish: bool = True

    def step(self, v, floor_height: float = 0.0, jacobian: bool = False) -> Step | Fall:
        """One step from ``v`` over a floor ``floor_height`` lower [model length units]."""
        ...

    def energy(self, v) -> float:
        """Mechanical energy of a start-of-step state [model energy units]."""
        ...

    def energy_gradient(self, v) -> np.ndarray:
        """d energy / d v, for the mode energies of Figs. 9 and 10."""
        ...

    def hip_impulse_direction(self, v) -> np.ndarray:
        """d v / d (the hip's horizontal velocity change [m/s]) at the start of a step."""
        raise ValueError(f"the {self.name} walker does not model a hip impulse; its disturbances: floor_height")

    def walk(self, start, heights) -> tuple:
        """Walk over the floor ``heights`` [model length units] from ``start``: (steps
        completed, the :class:`Fall` or None).  A walker that carries more state from step
        to step than ``v`` (the seven-link walker) walks itself."""
        v = start
        for k, h in enumerate(heights):
            step = self.step(v, h)
            if step.fell:
                return k, step
            v = step.next_state
        return len(heights), None
