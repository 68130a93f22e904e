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
