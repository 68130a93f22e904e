"""Meta's drive dynamics, derived with CasADi: the equations the FMU is generated from.

Three drives (the hip, ankle 1, ankle 2), each a brushed DC motor, a gearhead and a cable
drive coupled to its joint through a spring and damper (the cable, or at the ankles the
series elastic element):

    L di/dt        = V_eff - R i - k_t w_m
    d theta_m/dt   = w_m
    J dw_m/dt      = k_t i - b w_m - tau_c tanh(w_m / w_eps) - tau / (eta N)
    tau            = k (theta_m / N - theta_j) + d (w_m / N - w_j)

with ``J`` the rotor plus gearhead inertia, ``N`` the total ratio and ``tau`` the torque
on the joint (the drive's output).  ``V_eff`` is the commanded voltage clipped to the
supply, and clipped again so that the current cannot be driven past the amplifier's limit
(``|V_eff - k_t w_m| <= R i_max``).  The efficiency is applied to the transmitted torque
in both directions (a simplification: a back-driven gearhead is less efficient still).

States ``x`` (9): per drive ``(i [A], theta_m [rad at the motor], w_m [rad/s at the motor])``.
Inputs ``u`` (9): the three motor voltages [V], the three joint angles [rad] and the three
joint rates [rad/s] (hip: interleg angle, leg 2 minus leg 1; ankles: foot minus lower
leg).  Outputs ``y`` (12): the three joint torques [N m], the three motor currents [A],
the three drive angles ``theta_m / N`` [rad at the joint] and their rates [rad/s].
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .parameters import MetaHardware

DRIVES = ("hip", "ankle_1", "ankle_2")
STATE_NAMES = tuple(f"{d}.{n}" for d in DRIVES for n in ("current", "motor_angle", "motor_speed"))
STATE_UNITS = ("A", "rad", "rad/s") * 3
INPUT_NAMES = (
    tuple(f"{d}.voltage" for d in DRIVES)
    + tuple(f"{d}.joint_angle" for d in DRIVES)
    + tuple(f"{d}.joint_rate" for d in DRIVES)
)
INPUT_UNITS = ("V",) * 3 + ("rad",) * 3 + ("rad/s",) * 3
OUTPUT_NAMES = (
    tuple(f"{d}.torque" for d in DRIVES)
    + tuple(f"{d}.motor_current" for d in DRIVES)
    + tuple(f"{d}.drive_angle" for d in DRIVES)
    + tuple(f"{d}.drive_rate" for d in DRIVES)
)
OUTPUT_UNITS = ("N.m",) * 3 + ("A",) * 3 + ("rad",) * 3 + ("rad/s",) * 3
#: speed below which Coulomb friction is smoothed [rad/s at the motor]
FRICTION_SMOOTHING = 0.1
#: Runge-Kutta substeps per call of the step function (the electrical time constant is 0.13 ms)
SUBSTEPS = 20


def parameter_names() -> tuple:
    return tuple(MetaHardware().flat())


@dataclass(frozen=True)
class HardwareModel:
    """CasADi Functions of the drives: ``rhs(x, u, p)``, ``output(x, u, p)`` and
    ``step(x, u, p, h) -> (x after h, y after h)`` (RK4, :data:`SUBSTEPS` substeps, inputs held)."""

    rhs: ca.Function
    output: ca.Function
    step: ca.Function
    parameter_names: tuple

    def parameters(self, hardware: MetaHardware | None = None) -> np.ndarray:
        values = (hardware or MetaHardware()).flat()
        return np.array([values[n] for n in self.parameter_names])


def _drive_terms(x, voltage, joint_angle, joint_rate, p, drive):
    i, theta_m, w_m = x[0], x[1], x[2]
    R, L, kt, Jm, b, tau_c = (
        p[f"{drive}.motor.{n}"]
        for n in (
            "resistance",
            "inductance",
            "torque_constant",
            "rotor_inertia",
            "viscous_friction",
            "coulomb_friction",
        )
    )
    N = p[f"{drive}.gear_ratio"] * p[f"{drive}.cable_ratio"]
    eta, Jg, k, d = (p[f"{drive}.{n}"] for n in ("efficiency", "gear_inertia", "stiffness", "damping"))
    v_s, i_max = p["supply.voltage"], p["supply.current_limit"]
    torque = k * (theta_m / N - joint_angle) + d * (w_m / N - joint_rate)
    v = ca.fmin(ca.fmax(voltage, -v_s), v_s)
    back_emf = kt * w_m
    v = ca.fmin(ca.fmax(v, back_emf - R * i_max), back_emf + R * i_max)
    di = (v - R * i - back_emf) / L
    dw = (kt * i - b * w_m - tau_c * ca.tanh(w_m / FRICTION_SMOOTHING) - torque / (eta * N)) / (Jm + Jg)
    return ca.vertcat(di, w_m, dw), torque, i, ca.vertcat(theta_m / N, w_m / N)


def hardware_model() -> HardwareModel:
    """Derive the drive equations once (parameters are inputs, so one model serves every setting)."""
    names = parameter_names()
    x, u = ca.SX.sym("x", 9), ca.SX.sym("u", 9)
    p_vec = ca.SX.sym("p", len(names))
    p = {n: p_vec[k] for k, n in enumerate(names)}
    rates, torques, currents, angles = [], [], [], []
    for k, drive in enumerate(DRIVES):
        kind = "hip" if drive == "hip" else "ankle"
        r, tau, i, angle = _drive_terms(x[3 * k : 3 * k + 3], u[k], u[3 + k], u[6 + k], p, kind)
        rates.append(r)
        torques.append(tau)
        currents.append(i)
        angles.append(angle)
    rhs = ca.Function("meta_hardware_rhs", [x, u, p_vec], [ca.vertcat(*rates)], ["x", "u", "p"], ["xdot"])
    output = ca.Function(
        "meta_hardware_output",
        [x, u, p_vec],
        [ca.vertcat(*torques, *currents, *[a[0] for a in angles], *[a[1] for a in angles])],
        ["x", "u", "p"],
        ["y"],
    )
    h = ca.SX.sym("h")
    xs, dt = x, h / SUBSTEPS
    for _ in range(SUBSTEPS):
        k1 = rhs(xs, u, p_vec)
        k2 = rhs(xs + dt / 2 * k1, u, p_vec)
        k3 = rhs(xs + dt / 2 * k2, u, p_vec)
        k4 = rhs(xs + dt * k3, u, p_vec)
        xs = xs + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function(
        "meta_hardware_step", [x, u, p_vec, h], [xs, output(xs, u, p_vec)], ["x", "u", "p", "h"], ["x_next", "y"]
    )
    return HardwareModel(rhs, output, step, names)
