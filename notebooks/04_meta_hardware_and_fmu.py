# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 4. Meta's hardware, its FMU and the virtual prototype
#
# Section II-C: the hip is a maxon RE 35 with a 103:1 planetary gearhead and a cable
# drive; each ankle an RE 35 with 23:1 and a 4:1 cable with a series elastic element.
# `hardware.dynamics` derives the drive equations in CasADi; `fmu.export` generates an
# FMI 2.0 or 3.0 co-simulation FMU from that derivation; `fmu.cosimulation` walks the
# seven-link mechanics with it through fmpy.

# %%
import tempfile
from pathlib import Path

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from fmu.cosimulation import co_simulate
from fmu.export import build_fmu
from hardware.dynamics import hardware_model
from hardware.parameters import SEA_STIFFNESS, MetaHardware
from symbolic.fixed_point import fixed_point
from symbolic.latex import show
from symbolic.realistic_walker import RealisticSetup, designed_walker

# %% [markdown]
# ## The drive equations
#
# Per drive, the state is the motor current i, the motor angle θ_m and its rate ω_m;
# the inputs are the voltage V and the joint's angle and rate.  The derivation with
# symbolic parameters (the hip drive's shown; the supply clips the voltage and the
# current limit the back-emf margin):

# %%
model = hardware_model()
symbols = {}
short = {
    "motor.resistance": "R",
    "motor.inductance": "L",
    "motor.torque_constant": "k_t",
    "motor.rotor_inertia": "J_m",
    "motor.viscous_friction": "b",
    "motor.coulomb_friction": "tau_c",
    "gear_ratio": "N_g",
    "cable_ratio": "N_c",
    "efficiency": "eta",
    "gear_inertia": "J_g",
    "stiffness": "k",
    "damping": "d",
}
p = []
for name in model.parameter_names:
    part = name.split(".", 1)
    label = short.get(part[1], part[1]) if part[0] == "hip" else name.replace(".", "_")
    symbols[name] = ca.SX.sym(label)
    p.append(symbols[name])
p = ca.vertcat(*p)
x, u = ca.SX.sym("x", 9), ca.SX.sym("u", 9)
state = [ca.SX.sym(n) for n in ("i", "theta_m", "omega_m")]
x_hip = ca.vertcat(*state, *[ca.SX.sym(f"x{k}") for k in range(3, 9)])
u_hip = ca.vertcat(ca.SX.sym("V"), 0, 0, ca.SX.sym("phi"), 0, 0, ca.SX.sym("phidot"), 0, 0)
rhs = model.rhs(x_hip, u_hip, p)[:3]
names = {
    "theta_m": r"\theta_m",
    "omega_m": r"\omega_m",
    "phi": r"\varphi",
    "phidot": r"\dot\varphi",
    "tau_c": r"\tau_c",
    "eta": r"\eta",
    "supply_voltage": "V_s",
    "supply_current_limit": "i_{max}",
}
show(r"\frac{d}{dt}\begin{bmatrix} i \\ \theta_m \\ \omega_m \end{bmatrix}", rhs, names, simplify=False)

# %% [markdown]
# The torque on the joint is the coupling's spring and damper,
# τ = k (θ_m/N − φ) + d (ω_m/N − φ̇), with N = N_g N_c; on the ankles k is the series
# elastic element, whose stiffness follows from the paper's sensor figures:
# 4e-3 N m of torque resolution read at 2e-4 rad gives

# %%
print(f"SEA stiffness = 4e-3 / 2e-4 = {SEA_STIFFNESS:g} N m/rad")

# %% [markdown]
# ## The FMU: export, validation, simulation

# %%
out = Path(tempfile.mkdtemp())
fmu = build_fmu(out)
md = read_model_description(str(fmu))
print(md.fmiVersion, md.coSimulation.modelIdentifier, len(md.modelVariables), "variables")
problems = validate_fmu(str(fmu))
print("fmpy.validate_fmu:", problems or "no problems")
assert problems == []

# %% [markdown]
# A locked ankle driven at 2 V winds its series elastic element up to the stall
# torque η N k_t V / R (Coulomb friction off, so the stall point is unique):

# %%
inputs = np.zeros(2, dtype=[("time", float), ("ankle_1.voltage", float)])
inputs["time"] = [0.0, 3.0]
inputs["ankle_1.voltage"] = [2.0, 2.0]
result = simulate_fmu(
    str(fmu),
    stop_time=3.0,
    step_size=1e-3,
    input=inputs,
    start_values={"ankle.motor.coulomb_friction": 0.0},
    output=["ankle_1.torque", "ankle_1.motor_current"],
)
hw = MetaHardware()
stall = hw.ankle.efficiency * hw.ankle.ratio * hw.ankle.motor.torque_constant * 2.0 / hw.ankle.motor.resistance
fig, ax = plt.subplots(figsize=(5.5, 3.2))
ax.plot(result["time"], result["ankle_1.torque"], label="ankle torque [N m]")
ax.plot(result["time"], result["ankle_1.motor_current"], label="motor current [A]")
ax.axhline(stall, color="k", ls=":", lw=0.8, label=f"stall torque {stall:.2f} N m")
ax.set_xlabel("t [s]")
ax.legend(fontsize=8)
plt.show()
print(f"final torque {result['ankle_1.torque'][-1]:.4f} N m against the stall torque {stall:.4f}")
assert 0.99 * stall < result["ankle_1.torque"][-1] <= stall

# %% [markdown]
# ## The virtual prototype: a few co-simulated steps
#
# The controller (sensors, section II-C's logic, 1 kHz) sets the motor voltages; the
# FMU advances the drives; the mechanics advance with the drives' couplings and handle
# every contact event.  Near-ideal drives approach the ideal-actuator gait; Meta's
# own walk about 5 % faster.

# %%
walker = designed_walker(RealisticSetup(retraction_speed=-0.45))
gait = fixed_point(walker)
result = co_simulate(fmu, walker, gait.state, steps=5)
print("fall:", result.fall)
print("step times [s]:", np.round(result.step_times, 3), " ideal:", round(gait.step_time, 4))
# it walks every step, about 5 % faster than with ideal actuators
assert result.fall is None and len(result.step_times) == 5
assert 0.92 < np.mean(result.step_times) / gait.step_time < 0.98
fig, ax = plt.subplots(figsize=(5.5, 3.0))
ax.plot(result.step_times, "o-", label="virtual Meta")
ax.axhline(gait.step_time, color="k", ls=":", label="ideal actuators")
ax.set_xlabel("step")
ax.set_ylabel("step time [s]")
ax.legend(fontsize=8)
plt.show()
