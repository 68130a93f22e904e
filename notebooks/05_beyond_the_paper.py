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
# # 5. Beyond the paper: push-off policies, design optimization, passive retraction
#
# Section VI of the paper names two open directions: a push-off whose energy depends
# on the state of the same step, and swing-leg retraction by mechanical design.  This
# chapter answers both with the tool, and lets it find the best design by itself.

# %%
import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from linsys.gait_sensitivity import gait_sensitivity_norm, inverse_gsn_mm
from linsys.optimize import DesignProblem, optimize_design
from linsys.passive_retraction import analyse_stiffness
from linsys.step_to_step import Disturbance, Indicator, step_to_step_system
from symbolic.fixed_point import fixed_point
from symbolic.latex import show
from symbolic.push_off import policy_energy
from symbolic.simple_walker import SimpleWalker

# %% [markdown]
# ## The push-off policy
#
# Written once (`symbolic.push_off`) and used by both walkers; K is the kinetic energy
# just after heel strike, K* its nominal value:

# %%
E0, gain, E_max, K_star, K = (ca.SX.sym(n) for n in ("E_0", "g", "E_max", "K^*", "K"))
show("E_{push}", policy_energy(E0, gain, E_max, K_star, K, ca.fmin, ca.fmax), simplify=False)

# %% [markdown]
# On the nominal gait K = K*, so every gain keeps the nominal gait; it changes only how
# a disturbance is rejected.

# %%
for g in (0.0, 1.0, 2.0):
    w = SimpleWalker(retraction_speed=-0.2, push_off_gain=g)
    step = w.step(w.nominal_state)
    print(f"gain {g}: fixed-point residual {np.max(np.abs(step.next_state - w.nominal_state)):.1e}")
    assert np.max(np.abs(step.next_state - w.nominal_state)) < 1e-13

# %% [markdown]
# ## The optimizer: exact gradients through the step map and the H2 norm
#
# `optimize_design` maximizes 1/GSN with SLSQP.  CasADi differentiates the step map
# twice (`symbolic.sensitivity`); the GSN's gradient follows from its Lyapunov
# equation.  First the paper's question, the retraction speed alone:

# %%
one = optimize_design(names=("retraction_speed",))
print(
    f"optimum {one.parameters['retraction_speed']:+.5f}, 1/GSN {one.inverse_gsn_mm:.4f} mm, "
    f"{one.jacobian_evaluations} step-map Jacobians (the sweep: -0.3666)"
)
assert abs(one.parameters["retraction_speed"] + 0.3666) < 1e-4 and abs(one.inverse_gsn_mm - 4.6684) < 1e-4
assert one.jacobian_evaluations <= 6

# %% [markdown]
# Then the policy and the retraction speed together, with every multiplier inside 0.7:

# %%
both = optimize_design(names=("retraction_speed", "push_off_gain"), margin=0.3)
print(both.parameters, f"1/GSN {both.inverse_gsn_mm:.2f} mm, {both.jacobian_evaluations} Jacobians")
print(f"{both.inverse_gsn_mm / one.inverse_gsn_mm:.1f} times the best constant push-off")
assert abs(both.parameters["retraction_speed"] - 0.0499) < 1e-3 and abs(both.parameters["push_off_gain"] - 2.367) < 1e-2
assert abs(both.inverse_gsn_mm - 74.78) < 0.05 and both.success

problem = DesignProblem(names=("retraction_speed", "push_off_gain"))
speeds, gains = np.linspace(-0.8, 0.4, 25), np.linspace(-0.5, 3.0, 25)
Z = np.array([[problem.evaluate([s, g]).inverse_gsn_mm for s in speeds] for g in gains])
fig, ax = plt.subplots(figsize=(5.6, 4.0))
mesh = ax.contourf(speeds, gains, Z, levels=25, cmap="viridis")
fig.colorbar(mesh, ax=ax, label="1/GSN [mm]")
ax.plot(*zip(*[(h[0]["retraction_speed"], h[0]["push_off_gain"]) for h in both.history]), "r.-", lw=0.7, ms=3)
ax.plot([both.parameters["retraction_speed"]], [both.parameters["push_off_gain"]], "r*", ms=12)
ax.set_xlabel("retraction speed")
ax.set_ylabel("push-off gain")
plt.show()

# %% [markdown]
# The README's table puts the actual rejection on random floors beside it: 3.82 mm for
# the best constant push-off, 14.7 mm at this optimum (`python -m linsys.rejection
# --speeds=0.05 --push-off-gain 2.367 --criterion mean-fraction`).

# %% [markdown]
# ## Passive retraction by design
#
# A swing leg that swings freely on a hip spring, its rest angle solved so that every
# stiffness walks the nominal gait.  Fig. 6's fit gives its effective retraction speed;
# beside it the prescribed trajectory at the same effective speed:

# %%
rows = [analyse_stiffness(k, steps=120) for k in (0.15, 0.2, 0.25, 0.3)]
for r in rows:
    print(
        f"kappa {r.hip_stiffness:.2f}: own speed {r.swing_speed:+.3f}, effective "
        f"{r.effective_speed if r.effective_speed is None else round(r.effective_speed, 3)}, "
        f"1/GSN {r.inverse_gsn_mm}, prescribed {r.prescribed_inverse_gsn_mm}  {r.reason or ''}"
    )
# a softer spring swings the leg forward at heel strike, a stiffer one retracts it; past about
# 0.3 the gait is unstable, and where both exist the prescribed trajectory rejects more
assert [round(r.swing_speed, 3) for r in rows] == [0.592, 0.296, -0.009, -0.322]
assert rows[-1].inverse_gsn_mm is None and "spectral radius" in rows[-1].reason
assert all(r.prescribed_inverse_gsn_mm > r.inverse_gsn_mm for r in rows[:-1])

# %% [markdown]
# ## Other disturbances and indicators
#
# A hip impulse (a forward velocity jump at the start of a step) beside the floor
# height, and the step length beside the step time.  Each disturbance is scaled to the
# size that counts as one unit (here 4 mm of floor and 0.05 m/s at the hip), and the GSN
# of two disturbances is the root sum of squares of each one's.

# %%
w = SimpleWalker(retraction_speed=-0.35)
gait = fixed_point(w)
floor_4mm, hip_5cm = Disturbance("floor_height", 0.004), Disturbance("hip_impulse", 0.05)
floor = step_to_step_system(w, gait, disturbances=(floor_4mm,))
hip = step_to_step_system(w, gait, disturbances=(hip_5cm,))
both_inputs = step_to_step_system(w, gait, disturbances=(floor_4mm, hip_5cm))
print(
    f"GSN floor {gait_sensitivity_norm(floor):.2f}, hip {gait_sensitivity_norm(hip):.2f}, "
    f"both {gait_sensitivity_norm(both_inputs):.2f} = "
    f"{np.hypot(gait_sensitivity_norm(floor), gait_sensitivity_norm(hip)):.2f}"
)
assert (
    abs(gait_sensitivity_norm(both_inputs) - np.hypot(gait_sensitivity_norm(floor), gait_sensitivity_norm(hip))) < 1e-12
)
assert abs(gait_sensitivity_norm(floor) - 0.86) < 0.005 and abs(gait_sensitivity_norm(hip) - 1.03) < 0.005
two = step_to_step_system(w, gait, indicators=(Indicator(), Indicator("step_length", 0.1)))
print(f"1/GSN with the step length as a second indicator: {inverse_gsn_mm(two):.3f} mm")
# a second indicator adds a channel: the norm grows, its inverse falls below the step time's alone
assert abs(inverse_gsn_mm(two) - 3.854) < 1e-3
assert inverse_gsn_mm(two) < inverse_gsn_mm(step_to_step_system(w, gait))  # the step time's alone: 4.666
