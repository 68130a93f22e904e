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
# # 3. The step-to-step system and the Gait Sensitivity Norm
#
# Sections IV and V, eqs. (4) to (8).  A walking step is a map v_{n+1} = P(v_n, e_n)
# from one Poincaré section to the next, with e the floor height of the step.  Its
# linearization at the fixed point v* is the discrete system of eq. (5):
#
#     Δv_{n+1} = A Δv_n + B e_n,    g_n = C Δv_n + D e_n
#
# with the gait indicator g the step time.  The Gait Sensitivity Norm (eq. 7) is the
# H2 norm of that system, weighted so that one unit of output is a step-time deviation
# of 0.2 T* and one unit of input a metre of floor height.

# %%
import control
import matplotlib.pyplot as plt
import numpy as np
import sympy as sp

from linsys.gait_sensitivity import gait_sensitivity_norm, gsn_by_sum, gsn_estimate, inverse_gsn_mm
from linsys.impulse_response import linear_impulse_response, nonlinear_impulse_response
from linsys.step_to_step import step_to_step_system
from symbolic.fixed_point import fixed_point
from symbolic.simple_walker import SimpleWalker

walker = SimpleWalker(retraction_speed=-0.35)
gait = fixed_point(walker)
system = step_to_step_system(walker, gait)

# %% [markdown]
# ## (A, B, C, D): exact derivatives of the step map
#
# The Jacobian comes from CasADi through the integrator, with the implicit-function
# correction for the event time that moves with the state (see `symbolic.hybrid`).

# %%
for name in "ABCD":
    print(f"{name} =", sp.latex(sp.Matrix(np.round(getattr(system, name), 5))))
print("Floquet multipliers (eigenvalues of A):", np.linalg.eigvals(system.A))
assert np.allclose(np.sort(np.linalg.eigvals(system.A).real), [-0.26040, 0.24798], atol=1e-5)

# %% [markdown]
# ## The python-control object and its H2 norm

# %%
ss = system.statespace
print(ss)
gsn = control.norm(ss, p=2)
print(f"GSN = {gsn:.4f} per metre, 1/GSN = {1000 / gsn:.3f} mm (l = 1 m)")
assert abs(gsn - 214.3305) < 1e-3
assert abs(gsn - gait_sensitivity_norm(system)) < 1e-9 * gsn

# %% [markdown]
# Eq. (7) as its series, Σ_k |C A^k B|² + |D|², gives the same number:

# %%
series = gsn_by_sum(system)
print(f"series: {series:.10f}, H2: {gsn:.10f}, difference {abs(series - gsn):.1e}")
assert abs(series - gsn) < 1e-8

# %% [markdown]
# ## The impulse response (eq. 6) against the nonlinear walker
#
# A 4 mm step-down at step 0; the linear response of eq. (6) and the full model's.

# %%
fig, ax = plt.subplots(figsize=(5.5, 3.4))
for speed, colour in ((-0.6, "tab:blue"), (-0.35, "tab:green"), (0.0, "tab:red")):
    w = SimpleWalker(retraction_speed=speed)
    g = fixed_point(w)
    s = step_to_step_system(w, g)
    lin = linear_impulse_response(s)
    non = nonlinear_impulse_response(w, g)
    k = np.arange(len(lin.normalized))
    ax.plot(k, 100 * lin.normalized, "-", color=colour, label=f"φ̄ = {speed:+.2f}, eq. (6)")
    ax.plot(k, 100 * non.normalized, "o", color=colour, ms=4)
    print(f"{speed:+.2f}: linear {np.round(100 * lin.normalized, 3)} %")
    print(f"       nonlinear {np.round(100 * non.normalized, 3)} %")
ax.axhline(0, color="k", lw=0.5)
ax.set_xlabel("step after the 4 mm step-down")
ax.set_ylabel("(T_k − T*)/T* [%]")
ax.legend(fontsize=7)
plt.show()

# %% [markdown]
# ## Eq. (8): the GSN from a measured response
#
# On a prototype the GSN is estimated from the step-time deviations after one known
# step-down e: GSN ≈ √(Σ_k (ΔT_k / (0.2 T*))²) / e.  From the nonlinear walk, the
# estimate approaches the H2 norm as the step-down shrinks (4 mm is large next to this
# walker's 1/GSN of 4.7 mm):

# %%
for step_down in (4e-3, 1e-3, 1e-4):
    non = nonlinear_impulse_response(walker, gait, steps=30, floor_step=step_down)
    estimate = gsn_estimate(non.step_time_deviation, gait.step_time, non.floor_step)
    print(f"eq. (8) from a {1000 * step_down:g} mm step-down: {estimate:.2f} per metre; the H2 norm: {gsn:.2f}")
assert abs(estimate / gsn - 1) < 0.01

# %% [markdown]
# ## 1/GSN over retraction speeds (Fig. 16)

# %%
speeds = np.linspace(-0.8, 0.1, 19)
values = []
for s in speeds:
    w = SimpleWalker(retraction_speed=float(s))
    values.append(inverse_gsn_mm(step_to_step_system(w, fixed_point(w))))
fig, ax = plt.subplots(figsize=(5.5, 3.2))
ax.plot(speeds, values, "k.-")
ax.set_xlabel("normalized retraction speed φ̄")
ax.set_ylabel("1/GSN [mm]")
plt.show()
print("best of this grid:", speeds[int(np.argmax(values))], max(values))
assert abs(speeds[int(np.argmax(values))] + 0.35) < 1e-9 and abs(max(values) - 4.6657) < 1e-3
