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
# # 1. The simple point-mass walker
#
# Section II-A of Hobbelen and Wisse (2008): Garcia's simplest walking model with a
# prescribed swing leg and an impulsive push-off.  Everything below is derived by
# `symbolic.simple_walker` with CasADi; the equations are rendered from those
# expressions (through SymPy, which simplifies them), not typed.
#
# Conventions (README): θ is the stance leg's angle from the slope normal, positive
# with the stance foot ahead of the hip; φ is the interleg angle; heel strike on level
# floor is φ = 2θ.  Units: g = l = M = 1.

# %%
import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from symbolic.latex import show
from symbolic.simple_walker import (
    SimpleWalker,
    equations_of_motion,
    heel_strike_and_push_off,
    swing_foot_height,
    swing_start,
)
from symbolic.swing_leg import desired_interleg_angle

theta, phi, thetadot, phidot, gamma, E = (ca.SX.sym(n) for n in ("theta", "phi", "thetadot", "phidot", "gamma", "E"))
names = {"thetadot": r"\dot\theta", "phidot": r"\dot\phi", "E": "E_{push}"}

# %% [markdown]
# ## Equations of motion
#
# Lagrange's equations of the hip mass M and the foot mass m, in the limit m/M → 0:
# the stance row keeps only the hip's terms, the swing row is divided by m.

# %%
eom = equations_of_motion(0.0)
qdd = eom(ca.vertcat(theta, phi), ca.vertcat(thetadot, phidot), gamma)
show(r"\begin{bmatrix}\ddot\theta \\ \ddot\phi\end{bmatrix}", qdd, names)

# %% [markdown]
# These are Garcia's equations: θ̈ = sin(θ − γ) and
# φ̈ = θ̈ + θ̇² sin φ − cos(θ − γ) sin φ.  With the prescribed swing leg only the
# first row matters; the second is the passive model's.

# %%
garcia = ca.vertcat(
    ca.sin(theta - gamma), ca.sin(theta - gamma) + thetadot**2 * ca.sin(phi) - ca.cos(theta - gamma) * ca.sin(phi)
)
check = ca.Function("check", [theta, phi, thetadot, phidot, gamma], [qdd - garcia])
rng = np.random.default_rng(0)
worst = max(float(ca.norm_inf(check(*rng.normal(size=5) * 0.4))) for _ in range(100))
print(f"largest difference from Garcia's equations at 100 random states: {worst:.1e}")
assert worst < 1e-12

# %% [markdown]
# ## Heel strike and push-off
#
# Heel strike is a plastic impact of the hip mass on the new stance leg; the push-off
# is an impulse along the trailing leg that adds the energy E.  Both come from
# impulse-momentum balance.  With E = 0 the stance rate after heel strike is:

# %%
transition = heel_strike_and_push_off()
after = transition(theta, thetadot, phi, E)
show(r"\theta^+", after[0], names)
show(r"\dot\theta^+\big|_{E=0}", transition(theta, thetadot, phi, 0.0)[1], names)

# %% [markdown]
# The paper's eq. (3), at φ = 2θ⁻, reads θ⁺ = −θ⁻, φ⁺ = −2θ⁻ and
# θ̇⁺ = −√(E + (cos(2θ⁻) θ̇⁻)²).  Ours against it at random pre-impact states:

# %%
worst = 0.0
for _ in range(200):
    th = rng.uniform(-0.4, -0.1)
    thd = rng.uniform(-0.6, -0.1)
    e = rng.uniform(0.0, 0.05)
    th_p, thd_p, ph_p, phd_p, loss, impulse = (float(x) for x in transition(th, thd, 2 * th, e))
    paper = (-th, -np.sqrt(2 * e + (np.cos(2 * th) * thd) ** 2), -2 * th)
    worst = max(worst, abs(th_p - paper[0]), abs(thd_p - paper[1]), abs(ph_p - paper[2]))
print(f"largest difference from eq. (3): {worst:.1e}")
assert worst < 1e-12

# %% [markdown]
# Eq. (3) holds with the paper's E_push-off read as 2E/M: the paper's √E is the speed
# the push-off adds, ours E the energy it adds (in M g l), and ½ M v² = E.

# %% [markdown]
# ## The swing-leg trajectory
#
# A cubic from the actual interleg angle and rate after heel strike (eq. 3's
# φ⁺ = 2θ⁺, φ̇⁺ = (1 − cos 2θ⁺) θ̇⁺) to a knot at 0.8 T*, then a straight line through
# the nominal heel strike (T*, φ*) whose slope is the retraction speed of eq. (1).

# %%
fig, ax = plt.subplots(figsize=(5.5, 3.4))
for speed in (-0.8, -0.35, 0.0, 0.12):
    walker = SimpleWalker(retraction_speed=speed)
    T, phi_star = walker.nominal.step_time, walker.nominal.interleg_angle
    tr = walker.trajectory
    t = np.linspace(0, 1.1 * T, 200)
    v = walker.nominal_state
    phi0, phid0 = (float(x) for x in swing_start(v[0], v[1]))
    curve = [float(desired_interleg_angle(tk, phi0, phid0, *tr.parameters())) for tk in t]
    ax.plot(t / T, curve, label=f"φ̄ = {speed:+.2f}")
ax.plot([1.0], [phi_star], "ko")
ax.set_xlabel("t / T*")
ax.set_ylabel("desired interleg angle φ [rad]")
ax.legend(fontsize=8)
ax.grid(alpha=0.3)
plt.show()

# %% [markdown]
# ## One step and the fixed point
#
# Heel strike is the first armed zero of the swing foot's height:

# %%
show("h_{foot}", swing_foot_height(theta, phi), names)
walker = SimpleWalker(retraction_speed=-0.35)
step = walker.step(walker.nominal_state, jacobian=True)
print("fixed point", walker.nominal_state, "residual", np.max(np.abs(step.next_state - walker.nominal_state)))
print("step time T* =", step.step_time, " step length =", step.output("step_length"))
# the designed gait: L = 0.54 and T* = L / Fr = 0.54 / 0.16
assert abs(step.step_time - 3.375) < 1e-9 and abs(step.output("step_length") - 0.54) < 1e-12
assert np.max(np.abs(step.next_state - walker.nominal_state)) < 1e-10
