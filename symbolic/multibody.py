"""Planar multibody dynamics derived by CasADi: the equations of motion plus constraints.

A tree of rigid bodies in the plane (x forward, y up) is described by data:
each :class:`Body` has a mass, a central moment of inertia, a length and a centre
of mass offset, and hangs from a point of its parent.  The generalized
coordinates are the position of the root body's proximal point and the
*absolute* angle of every body::

    q = [x_root, y_root, theta_1, ..., theta_n]

A body's axis points from its proximal point along ``a(theta) = (sin theta,
-cos theta)`` (straight down at ``theta = 0``); ``n(theta) = (cos theta, sin theta)``
is the axis turned a quarter counter-clockwise.  A point of the body is
``proximal + along * a + across * n``.

From this CasADi derives, symbolically and once:

* the mass matrix ``M(q) = sum m J_cᵀ J_c + I e_thetaᵀ e_theta``;
* the bias ``h(q, qd)`` = Coriolis/centrifugal terms minus gravity forces, so that
  ``M qdd + h = Q``, in d'Alembert's form ``h = sum m J_cᵀ (Jdot_c qd + g e_y)``: for planar
  bodies, whose inertia about their centre of mass is constant, it equals Lagrange's
  ``d/dt(M qd) - dT/dq + dV/dq`` (tested), at a quarter of its operations;
* an elimination order of ``M`` (:attr:`PlanarMultibody.elimination_order`) in which its
  factorization creates no fill-in;
* the Jacobian and the velocity-product term ``Jdot qd`` of any constraint
  ``phi(q) = 0`` (a point pinned to the floor, a locked knee, a bisecting hip);
* the constrained forward dynamics (a KKT system) and the impulsive impact map
  ``[[M, Jᵀ], [J, 0]] [qd+; -Lambda] = [M qd-; 0]``.

Nothing here knows about walking: :mod:`symbolic.seven_link` builds the walker
from these pieces, and later models can reuse them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

GRAVITY = 9.81  #: [m/s^2]


@dataclass(frozen=True)
class Body:
    """One rigid body of a planar tree.

    Attributes
    ----------
    name : str
    mass : float
        [kg]
    inertia : float
        Moment of inertia about the centre of mass [kg m^2].
    length : float
        Distance from the proximal to the distal point along the axis [m].
    com_along, com_across : float
        Centre of mass from the proximal point, along and across the axis [m].
    parent : str or None
        The body this one hangs from (None for the root).
    attach_along, attach_across : float
        Where on the parent the proximal point sits [m]; ``attach_along=None``
        means the parent's distal point.
    """

    name: str
    mass: float
    inertia: float
    length: float
    com_along: float = 0.0
    com_across: float = 0.0
    parent: str | None = None
    attach_along: float | None = None
    attach_across: float = 0.0

    def __post_init__(self):
        if not self.mass > 0 or self.inertia < 0:
            raise ValueError(
                f"body {self.name!r}: mass must be positive and inertia non-negative, "
                f"got {self.mass!r}, {self.inertia!r}"
            )


def axis(theta):
    return ca.vertcat(ca.sin(theta), -ca.cos(theta))


def normal(theta):
    return ca.vertcat(ca.cos(theta), ca.sin(theta))


class PlanarMultibody:
    """Symbolic kinematics and dynamics of a planar tree of bodies.

    Parameters
    ----------
    bodies : sequence of Body
        The root (``parent=None``) first; every parent before its children.
    gravity : float
        [m/s^2], acting along -y.
    """

    def __init__(self, bodies, gravity: float = GRAVITY):
        self.bodies = tuple(bodies)
        names = [b.name for b in self.bodies]
        if len(set(names)) != len(names):
            raise ValueError(f"body names must be unique, got {names}")
        roots = [b for b in self.bodies if b.parent is None]
        if len(roots) != 1 or roots[0] is not self.bodies[0]:
            raise ValueError("exactly one body, the first, must have no parent")
        self.index = {b.name: i for i, b in enumerate(self.bodies)}
        for b in self.bodies[1:]:
            if b.parent not in self.index or self.index[b.parent] >= self.index[b.name]:
                raise ValueError(f"body {b.name!r}: parent {b.parent!r} must be listed before it")
        if not (isinstance(gravity, (int, float)) and math.isfinite(gravity) and gravity > 0):
            # without gravity nothing brings a walker's foot back to the floor
            raise ValueError(f"gravity must be a positive finite number [m/s^2], got {gravity!r}")
        self.gravity = gravity
        n = 2 + len(self.bodies)
        self.q = ca.SX.sym("q", n)
        self.qd = ca.SX.sym("qd", n)
        self._proximal = {}
        for b in self.bodies:
            if b.parent is None:
                self._proximal[b.name] = self.q[:2]
            else:
                parent = self.bodies[self.index[b.parent]]
                along = parent.length if b.attach_along is None else b.attach_along
                self._proximal[b.name] = self.point(parent.name, along, b.attach_across)
        self.mass_matrix, self.bias, self.kinetic_energy, self.potential_energy = self._equations_of_motion()

    @property
    def n(self) -> int:
        """Number of generalized coordinates."""
        return self.q.numel()

    def angle(self, body: str):
        """Absolute angle of ``body`` (an entry of q)."""
        return self.q[2 + self.index[body]]

    def point(self, body: str, along: float, across: float = 0.0):
        """Position of a point of ``body``, ``along`` and ``across`` its axis from its proximal point."""
        th = self.angle(body)
        return self._proximal[body] + along * axis(th) + across * normal(th)

    def com(self, body: str):
        b = self.bodies[self.index[body]]
        return self.point(body, b.com_along, b.com_across)

    def velocity(self, expression):
        """Time derivative of a position-level expression along qd."""
        return ca.jtimes(expression, self.q, self.qd)

    @property
    def elimination_order(self) -> list:
        """The coordinates' indices, every body's angle before its parent's and the root's
        position last.  A body's angle couples in ``M`` only to its ancestors', its
        descendants' and the root's position, so eliminating descendants first leaves each
        pivot's remaining neighbours already coupled: ``M``'s LDLᵀ factorization in this order
        has no fill-in, where the listed order fills the legs' blocks (the seven-link walker's
        solve with six right-hand sides: 652 operations against 1,128)."""
        return list(range(self.n - 1, -1, -1))

    def _equations_of_motion(self):
        q, qd = self.q, self.qd
        M = ca.SX.zeros(self.n, self.n)
        h = ca.SX.zeros(self.n)
        V = 0
        up = ca.vertcat(0, self.gravity)
        for b in self.bodies:
            c = self.com(b.name)
            Jc = ca.jacobian(c, q)
            Jw = ca.jacobian(self.angle(b.name), q)
            M += b.mass * ca.mtimes(Jc.T, Jc) + b.inertia * ca.mtimes(Jw.T, Jw)
            # d'Alembert: the centre's acceleration at qdd = 0 and gravity, mapped back by Jcᵀ;
            # a planar body's rotation adds no velocity-product term (its inertia is constant)
            h += b.mass * ca.mtimes(Jc.T, ca.jtimes(ca.mtimes(Jc, qd), q, qd) + up)
            V += b.mass * self.gravity * c[1]
        T = 0.5 * ca.mtimes([qd.T, M, qd])
        return M, h, T, V

    def constraint_terms(self, constraints):
        """Jacobian ``J`` and ``Jdot qd`` of stacked position constraints ``phi(q) = 0``."""
        phi = ca.vertcat(*constraints) if isinstance(constraints, (list, tuple)) else constraints
        J = ca.jacobian(phi, self.q)
        return J, ca.jtimes(ca.mtimes(J, self.qd), self.q, self.qd)

    def forward_dynamics(self, generalized_force, constraints=()):
        """Symbolic ``(qdd, lambda)`` under ``generalized_force`` Q and the given constraints.

        ``lambda`` are the constraint forces, acting as ``Jᵀ lambda`` on the system.
        """
        Q = generalized_force
        if len(constraints) == 0:
            return ca.solve(self.mass_matrix, Q - self.bias), ca.SX(0, 1)
        J, Jdqd = self.constraint_terms(constraints)
        m = J.shape[0]
        kkt = ca.blockcat([[self.mass_matrix, J.T], [J, ca.SX.zeros(m, m)]])
        sol = ca.solve(kkt, ca.vertcat(Q - self.bias, -Jdqd))
        return sol[: self.n], -sol[self.n :]

    def impact(self, constraints, qd_minus):
        """Symbolic ``(qd_plus, impulse)`` of a perfectly plastic impact that enforces ``J qd_plus = 0``."""
        J, _ = self.constraint_terms(constraints)
        m = J.shape[0]
        kkt = ca.blockcat([[self.mass_matrix, J.T], [J, ca.SX.zeros(m, m)]])
        sol = ca.solve(kkt, ca.vertcat(ca.mtimes(self.mass_matrix, qd_minus), ca.SX.zeros(m)))
        return sol[: self.n], -sol[self.n :]

    def joint_torque_force(self, child: str, torque):
        """Generalized force of a torque acting on ``child`` and, reversed, on its parent."""
        b = self.bodies[self.index[child]]
        relative = self.angle(child) - (self.angle(b.parent) if b.parent else 0)
        return ca.gradient(relative, self.q) * torque
