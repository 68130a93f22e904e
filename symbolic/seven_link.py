"""The realistic seven-link walker of Table I (section II-B): its parameters and mechanics.

Status (issue 4, in progress): the parameters, the multibody tree and the holonomic
constraints (bisecting hip, knee latches, rolling heel and toe contacts) are here;
the contact logic, the controllers and the step map come next.

Reading of Table I, stated once:

* upper body: 8 kg, 0.11 kg m^2, CoM 0.2 m above the hip and 0.02 m behind it (w < 0);
* upper and lower legs: 0.7 kg, 0.005 kg m^2, 0.3 m, CoM halfway;
* feet: 0.1 kg, 1e-4 kg m^2.  Each has a round heel and a round toe of radius
  ``r_f = 0.02`` m; their centres lie ``l_f = 0.085`` m apart on a line through the
  ankle, the heel centre ``h_f = 0.025`` m behind the ankle, so the toe centre is
  0.06 m ahead of it; the CoM is on that line ``w = 0.0175`` m ahead of the ankle
  (``c = 0``), which is exactly midway between the two centres.  The ankle is thus
  ``r_f`` above a flat floor, and the leg length (hip to floor, knee straight) is
  0.3 + 0.3 + 0.02 = 0.62 m.

Angles are absolute (see :mod:`symbolic.multibody`): a leg at angle 0 hangs straight
down; positive angles turn counter-clockwise, with the walker walking towards +x.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .compiled import CompiledFunction
from .contacts import Constraint, accelerations, impact, release
from .multibody import Body, PlanarMultibody


@dataclass(frozen=True)
class RealisticWalkerParameters:
    """Table I of the paper (SI units).

    Attributes
    ----------
    body_mass, body_inertia : float            [kg], [kg m^2]
    body_com_height, body_com_offset : float   CoM above the hip, and ahead of it [m]
    upper_leg_mass, upper_leg_inertia, upper_leg_length, upper_leg_com : float
        [kg], [kg m^2], [m], CoM below the hip [m]
    lower_leg_mass, lower_leg_inertia, lower_leg_length, lower_leg_com : float
        [kg], [kg m^2], [m], CoM below the knee [m]
    foot_mass, foot_inertia : float            [kg], [kg m^2]
    foot_length : float                        heel-to-toe centre distance [m]
    foot_com_offset : float                    CoM ahead of the ankle [m]
    foot_radius : float                        heel and toe radius r_f [m]
    heel_ankle : float                         heel centre behind the ankle h_f [m]
    gravity : float                            [m/s^2]
    """

    body_mass: float = 8.0
    body_inertia: float = 0.11
    body_com_height: float = 0.2
    body_com_offset: float = -0.02
    upper_leg_mass: float = 0.7
    upper_leg_inertia: float = 0.005
    upper_leg_length: float = 0.3
    upper_leg_com: float = 0.15
    lower_leg_mass: float = 0.7
    lower_leg_inertia: float = 0.005
    lower_leg_length: float = 0.3
    lower_leg_com: float = 0.15
    foot_mass: float = 0.1
    foot_inertia: float = 0.0001
    foot_length: float = 0.085
    foot_com_offset: float = 0.0175
    foot_radius: float = 0.02
    heel_ankle: float = 0.025
    gravity: float = 9.81

    @property
    def leg_length(self) -> float:
        """Hip to floor with the knee straight and the foot flat [m]."""
        return self.upper_leg_length + self.lower_leg_length + self.foot_radius


BODIES = ("body", "upper_leg_1", "lower_leg_1", "foot_1", "upper_leg_2", "lower_leg_2", "foot_2")


def multibody(p: RealisticWalkerParameters | None = None) -> PlanarMultibody:
    """The seven bodies as a tree hanging from the hip (the upper body's proximal point)."""
    p = p or RealisticWalkerParameters()
    # the upper body's axis points down at angle 0, so its CoM sits at a negative "along"
    bodies = [Body("body", p.body_mass, p.body_inertia, p.body_com_height, -p.body_com_height, p.body_com_offset)]
    for side in ("1", "2"):
        bodies += [
            Body(f"upper_leg_{side}", p.upper_leg_mass, p.upper_leg_inertia, p.upper_leg_length,
                 p.upper_leg_com, 0.0, "body", 0.0),
            Body(f"lower_leg_{side}", p.lower_leg_mass, p.lower_leg_inertia, p.lower_leg_length,
                 p.lower_leg_com, 0.0, f"upper_leg_{side}"),
            Body(f"foot_{side}", p.foot_mass, p.foot_inertia, 0.0, 0.0, p.foot_com_offset, f"lower_leg_{side}"),
        ]
    return PlanarMultibody(bodies, gravity=p.gravity)


def bisecting_hip(mb: PlanarMultibody):
    """The hip mechanism keeps the upper body midway between the upper legs.

    All angles are absolute and 0 is upright for the body (its CoM sits at a negative
    ``along``) as it is straight down for a leg, so "midway" is the mean angle."""
    return mb.angle("body") - 0.5 * (mb.angle("upper_leg_1") + mb.angle("upper_leg_2"))


def knee_latch(mb: PlanarMultibody, side: str):
    """A latched knee: the lower leg in line with the upper leg."""
    return mb.angle(f"lower_leg_{side}") - mb.angle(f"upper_leg_{side}")


def foot_circle_centres(mb: PlanarMultibody, p: RealisticWalkerParameters, side: str):
    """Heel and toe circle centres of a foot (ankle at along = 0)."""
    foot = f"foot_{side}"
    heel = mb.point(foot, 0.0, -p.heel_ankle)
    toe = mb.point(foot, 0.0, p.foot_length - p.heel_ankle)
    return heel, toe


def rolling_contact(mb: PlanarMultibody, p: RealisticWalkerParameters, centre, side: str, x0, floor=0.0):
    """A circle of the foot rolling without slip on a flat floor at height ``floor``.

    Vertical: the centre stays ``r_f`` above the floor.  Horizontal: the contact point
    has no velocity, ``xdot_c + r_f thetadot_foot = 0``, integrated to
    ``x_c + r_f theta_foot = x0``.
    """
    theta = mb.angle(f"foot_{side}")
    return ca.vertcat(centre[0] + p.foot_radius * theta - x0, centre[1] - p.foot_radius - floor)


# --------------------------------------------------------------------------- contact modes

#: Candidate constraint rows of the seven-link walker, in this order.
HIP = Constraint("hip", (0,))
KNEE_STOP = {s: Constraint(f"knee_{s}", (r,), normal_row=r) for s, r in (("1", 1), ("2", 2))}
KNEE_LATCH = {s: Constraint(f"knee_{s}", (r,)) for s, r in (("1", 1), ("2", 2))}
HEEL = {"1": Constraint("heel_1", (3, 4), normal_row=4), "2": Constraint("heel_2", (7, 8), normal_row=8)}
TOE = {"1": Constraint("toe_1", (5, 6), normal_row=6), "2": Constraint("toe_2", (9, 10), normal_row=10)}
#: a gap counts as a violation below this [m or rad]: a contact released at rest must not be
#: re-made by the rounding of the projection
GAP_TOLERANCE = 1e-9
#: a constraint met slower than this [m/s or rad/s] is joined without an impact: it ends the
#: Zeno cascade of ever smaller impacts between a landing flat foot and the trailing foot
CONTACT_SPEED = 1e-3
#: the four floor circles, in the order of the rolling anchors
CIRCLES = ("heel_1", "toe_1", "heel_2", "toe_2")
#: existing floor contacts are checked for a pulling impulse in this order (section II-B)
IMPACT_ORDER = ("toe_1", "toe_2", "heel_1", "heel_2")


def candidate_rows(mb: PlanarMultibody, p: RealisticWalkerParameters, anchors):
    """All 11 candidate constraint functions; ``anchors`` are the rolling anchors x0 of
    heel 1, toe 1, heel 2 and toe 2.  A floor contact's second row is its gap."""
    rows = [bisecting_hip(mb)]
    rows += [mb.angle(f"upper_leg_{s}") - mb.angle(f"lower_leg_{s}") for s in ("1", "2")]  # knee flexion >= 0
    k = 0
    for side in ("1", "2"):
        for centre in foot_circle_centres(mb, p, side):
            roll = rolling_contact(mb, p, centre, side, anchors[k])
            rows += [roll[0], roll[1]]
            k += 1
    return ca.vertcat(*rows)


class SevenLinkMechanics:
    """Numeric mode-switching dynamics of the passive or actuated seven-link walker.

    ``inputs u = [hip torque on leg 2 relative to leg 1, ankle 1 torque, ankle 2 torque]``
    [N m].  The state is ``(q, qd)`` with the active constraints and rolling anchors.
    """

    def __init__(self, parameters: RealisticWalkerParameters | None = None):
        self.parameters = p = parameters or RealisticWalkerParameters()
        mb = self.mb = multibody(p)
        u = ca.SX.sym("u", 3)
        anchors = ca.SX.sym("x0", 4)
        Q = (mb.joint_torque_force("upper_leg_2", u[0]) - mb.joint_torque_force("upper_leg_1", u[0])
             + mb.joint_torque_force("foot_1", u[1]) + mb.joint_torque_force("foot_2", u[2]))
        phi = candidate_rows(mb, p, anchors)
        J = ca.jacobian(phi, mb.q)
        Jd = ca.jtimes(ca.mtimes(J, mb.qd), mb.q, mb.qd)
        energy = mb.kinetic_energy + mb.potential_energy
        centres = ca.horzcat(*[c for s in ("1", "2") for c in foot_circle_centres(mb, p, s)])
        thetas = ca.vertcat(mb.angle("foot_1"), mb.angle("foot_1"), mb.angle("foot_2"), mb.angle("foot_2"))
        rolled = (centres[0, :].T + p.foot_radius * thetas)
        self._terms = CompiledFunction(ca.Function(
            "seven_link_terms", [mb.q, mb.qd, u, anchors],
            [mb.mass_matrix, Q - mb.bias, J, Jd, phi, energy, rolled]))
        self.n = mb.n

    def terms(self, q, qd, u, anchors):
        """``(M, f, J, Jdot qd, phi, energy, rolling anchors of the four circles now)``."""
        return self._terms(q, qd, u, anchors)

    def energy(self, q, qd):
        return self.terms(q, qd, np.zeros(3), np.zeros(4))[5]

    def acceleration(self, q, qd, u, active, anchors):
        M, f, J, Jd = self.terms(q, qd, u, anchors)[:4]
        return accelerations(M, f, J, Jd, active)[0]

    def project(self, q, qd, active, anchors, iterations=5):
        """Put (q, qd) back on the active constraints (Gauss-Newton, then the velocity null space)."""
        rows = [r for c in active for r in c.rows]
        if not rows:
            return q, qd
        for _ in range(iterations):
            _, _, J, _, phi = self.terms(q, qd, np.zeros(3), anchors)[:5]
            if np.max(np.abs(phi[rows])) < 1e-12:
                break
            q = q - np.linalg.lstsq(J[rows], phi[rows], rcond=None)[0]
        J = self.terms(q, qd, np.zeros(3), anchors)[2][rows]
        qd = qd - np.linalg.lstsq(J, J @ qd, rcond=None)[0]
        return q, qd

    def release(self, q, qd, u, active, anchors):
        M, f, J, Jd = self.terms(q, qd, u, anchors)[:4]
        return release(M, f, J, Jd, active)

    def impact(self, q, qd, active, new, anchors):
        M, _, J = self.terms(q, qd, np.zeros(3), anchors)[:3]
        return impact(M, J, qd, list(active), list(new), IMPACT_ORDER)

    # -- simulation --------------------------------------------------------------
    def _rk4(self, q, qd, u, active, anchors, dt):
        """One RK4 step; ``u`` is a torque vector held over the step, or ``(controller, t0)``
        for torques evaluated at every stage (continuous, ideal actuators)."""
        def rhs(q_, qd_, tau):
            if isinstance(u, tuple):
                controller, t0 = u
                torque = controller(t0 + tau, q_, qd_)
            else:
                torque = u
            return qd_, self.acceleration(q_, qd_, torque, active, anchors)

        k1 = rhs(q, qd, 0.0)
        k2 = rhs(q + dt / 2 * k1[0], qd + dt / 2 * k1[1], dt / 2)
        k3 = rhs(q + dt / 2 * k2[0], qd + dt / 2 * k2[1], dt / 2)
        k4 = rhs(q + dt * k3[0], qd + dt * k3[1], dt)
        q = q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        qd = qd + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        return self.project(q, qd, active, anchors)

    def _violations(self, q, anchors, active):
        """Inactive candidates whose gap is negative (a floor contact below the floor,
        an unlatched knee past full extension), with the gap values."""
        phi = self.terms(q, np.zeros(self.n), np.zeros(3), anchors)[4]
        names = {c.name for c in active}
        out = []
        for side in ("1", "2"):
            for c in (HEEL[side], TOE[side], KNEE_STOP[side]):
                if c.name not in names and phi[c.normal_row] < -GAP_TOLERANCE:
                    out.append((c, phi[c.normal_row]))
        return out

    def simulate(self, q, qd, active, anchors, duration, dt=1e-3, controller=None, event_tolerance=1e-9,
                 hold=True):
        """Integrate with contact release, creation and impacts (section II-B).

        ``controller(t, q, qd) -> u`` gives the joint torques (zero if None), held over
        each step of ``dt`` (a discrete controller) or, with ``hold=False``, evaluated at
        every Runge-Kutta stage (ideal continuous actuators).  Returns
        ``(q, qd, active, anchors, events)``; ``events`` lists ``(time, kind, names)``
        with kinds ``"release"``, ``"impact"``, ``"contact"``.  A floor contact is created
        where its circle touches the floor, a knee latches where it reaches full extension.
        """
        return self.simulate_until(q, qd, active, anchors, duration, dt, controller, event_tolerance, hold)[:5]

    def simulate_until(self, q, qd, active, anchors, duration, dt=1e-3, controller=None, event_tolerance=1e-9,
                       hold=True, witness=None, stop=None):
        """:meth:`simulate` that may end early; returns ``(..., events, time)``.

        ``witness(q, qd) -> float``: the run ends where it first becomes <= 0, located
        to ``event_tolerance`` (a ``"witness"`` event).  ``stop(q, qd, active, event)``:
        checked after every contact event; the run ends there when it returns True.
        """
        active, anchors = list(active), np.array(anchors, dtype=float)
        q, qd = self.project(np.asarray(q, float), np.asarray(qd, float), active, anchors)
        t, events = 0.0, []
        while t < duration - 1e-12:
            h = min(dt, duration - t)
            u = np.zeros(3) if controller is None else controller(t, q, qd)
            kept = self.release(q, qd, u, active, anchors)
            if controller is not None and not hold:
                u = (controller, t)
            if len(kept) != len(active):
                events.append((t, "release", tuple(c.name for c in active if c not in kept)))
                active = kept
                if stop is not None and stop(q, qd, active, events[-1]):
                    return q, qd, active, anchors, events, t
            q1, qd1 = self._rk4(q, qd, u, active, anchors, h)
            hits = self._violations(q1, anchors, active)
            if hits:
                lo, hi = 0.0, h     # bisect the step to the first violation
                while hi - lo > event_tolerance:
                    mid = 0.5 * (lo + hi)
                    qm, _ = self._rk4(q, qd, u, active, anchors, mid)
                    if self._violations(qm, anchors, active):
                        hi = mid
                    else:
                        lo = mid
                q1, qd1 = self._rk4(q, qd, u, active, anchors, hi)
                hits = self._violations(q1, anchors, active)
                new = []
                # the anchors shift only the rolling constraints' constants, not J
                terms = self.terms(q1, qd1, np.zeros(3), anchors)
                J, rolled = terms[2], terms[6]
                for c, _ in hits:
                    if c.name.startswith("knee"):
                        new.append(KNEE_LATCH[c.name[-1]])
                    else:
                        new.append(c)
                        k = CIRCLES.index(c.name)
                        anchors[k] = rolled[k]
                if max(abs(J[c.rows[-1]] @ qd1) for c in new) < CONTACT_SPEED:
                    # arriving at rest relative to the floor: no impact, the contact simply
                    # joins the active set and the release test decides whether it holds
                    events.append((t + hi, "contact", tuple(c.name for c in new)))
                    active = active + new
                else:
                    result = self.impact(q1, qd1, active, new, anchors)
                    events.append((t + hi, "impact",
                                   tuple(c.name for c in new) + tuple(f"-{n}" for n in result.released)))
                    active, qd1 = list(result.active), result.qd
                q1, qd1 = self.project(q1, qd1, active, anchors)
                h = hi
                if stop is not None and stop(q1, qd1, active, events[-1]):
                    return q1, qd1, active, anchors, events, t + h
            elif witness is not None and witness(q1, qd1) <= 0:
                lo, hi = 0.0, h     # bisect the step to where the witness reaches zero
                while hi - lo > event_tolerance:
                    mid = 0.5 * (lo + hi)
                    qm, qdm = self._rk4(q, qd, u, active, anchors, mid)
                    if witness(qm, qdm) <= 0:
                        hi = mid
                    else:
                        lo = mid
                q1, qd1 = self._rk4(q, qd, u, active, anchors, hi)
                events.append((t + hi, "witness", ()))
                return q1, qd1, active, anchors, events, t + hi
            q, qd, t = q1, qd1, t + h
        return q, qd, active, anchors, events, t
