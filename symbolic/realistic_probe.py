"""Looking inside one step of the realistic walker: controller variants and the swing-start state.

Two tools for the mode-structure study (docs/realistic_modes.md), built on the walker as it
is (nothing here changes :mod:`symbolic.realistic_walker`):

* :class:`ControlVariant`: the walker with some :class:`~symbolic.realistic_walker.RealisticControl`
  fields changed (extra knot, hip gains, push-off range, ...), its nominal gait solved by
  :func:`~symbolic.realistic_walker.design_gait` at every retraction speed.  A frozen dataclass
  with ``__call__(speed)``, so a sweep can send it to other processes.
* :func:`swing_start`: the state where the swing phase starts (the push-off has turned the
  trailing ankle through its range), reached from a section state by the walker's own heel
  strike and push-off.  Its time, energy and stance-leg angle are three numbers that carry
  everything the double support passes on to the swing (the step map has rank 3), so the
  step-to-step map can be read in them (:func:`swing_start_jacobian`).

(An earlier version had a diagnostic that started the hip reference from the nominal swing
start by replacing the walker module's ``swing_parameters``; it was removed: a monkeypatch does
not reach Dask workers, and the trajectory rule it assumed has changed.  Its result, computed
with the previous code, is recorded in docs/realistic_modes.md.)

The push-off part of :meth:`RealisticWalker.walk_step` is repeated here (heel strike,
projection, constant-torque push-off to the ankle witness); :func:`swing_start` checks that it
reaches the swing phase at the time the walker's own step reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .realistic_walker import (
    RealisticSetup,
    RealisticWalker,
    control_changes,
    designed_walker,
    push_off_parameters,
)
from .seven_link import END_Q, Witness

#: the swing-start quantities :func:`swing_start` returns, in order, and their units
SWING_START_NAMES = (
    "swing_start_time",
    "energy",
    "kinetic_energy",
    "stance_angle",
    "stance_rate",
    "interleg_angle",
    "interleg_rate",
)
SWING_START_UNITS = ("s", "J", "J", "rad", "rad/s", "rad", "rad/s")
#: the three the study reads the step map in (energy, stance-leg angle and time at swing start)
REDUCED = ("energy", "stance_angle", "swing_start_time")
#: their labels with the units the study uses (the time in T*)
REDUCED_LABELS = ("E_s [J]", "theta_s [rad]", "t_s [T*]")


@dataclass(frozen=True)
class ControlVariant:
    """The realistic walker with ``changes`` to its controller, designed at each speed.

    ``changes`` is a tuple of ``(RealisticControl field, value)`` pairs (a tuple, so the
    variant is hashable and picklable), e.g. ``(("extra_knot", (0.45, 0.75)),)``.  Calling it
    with a normalized retraction speed returns the walker with the nominal gait of
    :class:`~symbolic.realistic_walker.GaitTarget` (step length 0.54 l, Froude 0.16) solved
    and its fixed point as the nominal state.

    Raises (on call) :class:`~symbolic.realistic_walker.GaitDesignFailed` where no gait exists.
    """

    changes: tuple = ()
    step_length: float = 0.54
    froude: float = 0.16
    dt: float = 4e-3
    #: the feet's Coulomb friction coefficient, None for rigid no-slip contact
    #: (:class:`~symbolic.seven_link.RealisticWalkerParameters`)
    friction: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "changes", control_changes(self.changes))

    @classmethod
    def of(cls, **changes) -> ControlVariant:
        return cls(control_changes(changes))

    @property
    def label(self) -> str:
        label = ", ".join(f"{k}={v}" for k, v in self.changes) or "default controller"
        return label if self.friction is None else f"{label}, friction {self.friction:g}"

    def setup(self, speed: float) -> RealisticSetup:
        """The :class:`~symbolic.realistic_walker.RealisticSetup` of this variant at ``speed``."""
        return RealisticSetup(
            retraction_speed=float(speed),
            step_length=self.step_length,
            froude=self.froude,
            dt=self.dt,
            control=self.changes,
            friction=self.friction,
        )

    def __call__(self, speed: float) -> RealisticWalker:
        return designed_walker(self.setup(speed))


def swing_start(walker: RealisticWalker, v) -> np.ndarray:
    """The swing-start quantities (:data:`SWING_START_NAMES`) of the step from section state ``v``.

    Heel strike, then the push-off with the walker's constant ankle torque until the
    trailing ankle has turned through ``push_off_range``: the time since heel strike [s],
    the mechanical and kinetic energy [J], the stance (leading) leg's angle and rate and the
    interleg angle and rate (trailing minus stance upper leg) there."""
    m, c = walker.mechanics, walker.control
    q, qd, active, anchors, pending = walker.section_state(v)
    anchors = np.array(anchors, dtype=float)
    qd, active, _ = m.make_contacts(q, qd, list(active), list(pending), anchors)
    q, qd = m.project(q, qd, active, anchors)
    ankle_end = q[8] - q[7] - c.push_off_range
    push = push_off_parameters(c)
    push[0] = c.push_off_torque_for(walker.kinetic_energy(q, qd))
    q, qd, _, _, _, t = m.simulate_until(
        q,
        qd,
        active,
        anchors,
        2.0,
        law_parameters=push,
        # as walk_step's push-off: evaluated in the compiled loop
        witness=Witness.affine(((END_Q + 8, 1.0), (END_Q + 7, -1.0)), (-ankle_end,)),
        dt=walker.dt,
        hold=walker.hold,
        event_tolerance=walker.event_tolerance,
    )
    return np.array([t, float(m.energy(q, qd)), walker.kinetic_energy(q, qd), q[3], qd[3], q[6] - q[3], qd[6] - qd[3]])


def swing_start_jacobian(walker: RealisticWalker, v, steps=None) -> np.ndarray:
    """``d swing_start / d v`` over the walker's dynamic section states (all but the floor
    offset) by central differences with the walker's own difference steps; shape (7, 5)."""
    v = np.asarray(v, dtype=float)
    names = walker.state_names
    keep = [i for i, n in enumerate(names) if n not in walker.disturbance_states]
    steps = walker.difference_steps if steps is None else steps
    cols = []
    for i in keep:
        d = np.zeros(len(v))
        d[i] = steps[i]
        cols.append((swing_start(walker, v + d) - swing_start(walker, v - d)) / (2 * steps[i]))
    return np.column_stack(cols)
