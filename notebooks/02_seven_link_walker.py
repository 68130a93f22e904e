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
# # 2. The realistic seven-link walker
#
# Section II-B and Table I: upper body, two upper legs, two lower legs, two feet; a
# bisecting hip, latched knees, round heels and toes, rigid unilateral contacts, a
# PD-tracked hip trajectory and an ankle push-off.  `symbolic.multibody` derives any
# planar tree of bodies by Lagrange's equations in absolute angles (the bias in
# d'Alembert's form, the same equations in fewer operations); constraints
# (joints, contacts) enter as rows with Lagrange multipliers.

# %%
import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from symbolic.fixed_point import fixed_point
from symbolic.latex import show
from symbolic.multibody import Body, PlanarMultibody
from symbolic.realistic_walker import RealisticSetup, designed_walker
from symbolic.seven_link import (
    CIRCLES,
    IMPACT_ORDER,
    RealisticWalkerParameters,
    bisecting_hip,
    candidate_rows,
    multibody,
)

# %% [markdown]
# ## The method on a textbook case: a double pendulum
#
# Two uniform rods pinned at the origin (the pin is two constraint rows on the root's
# position).  The derived mass matrix is the textbook one:

# %%
pendulum = PlanarMultibody(
    [Body("a", 1.3, 1.3 * 0.9**2 / 12, 0.9, 0.45), Body("b", 0.7, 0.7 * 0.6**2 / 12, 0.6, 0.3, parent="a")]
)
names = {"q_2": r"\theta_1", "q_3": r"\theta_2", "qd_2": r"\dot\theta_1", "qd_3": r"\dot\theta_2"}
show(r"M_{\theta\theta}", pendulum.mass_matrix[2:, 2:], names)

# %% [markdown]
# Textbook: M₁₁ = (m₁/3 + m₂) l₁² = 0.918, M₂₂ = m₂ l₂²/3 = 0.084 and
# M₁₂ = m₂ l₁ l₂ cos(θ₁ − θ₂)/2 = 0.189 cos(θ₁ − θ₂) (the tests check the whole
# equations, `tests/symbolic/test_multibody.py`).

# %% [markdown]
# ## The walker of Table I
#
# Nine coordinates: the hip position (x, y) and the seven absolute angles.  The mass
# matrix has the structure of the tree: each leg couples to the others only through
# the hip.

# %%
p = RealisticWalkerParameters()
mb = multibody(p)
M = ca.Function("M", [mb.q], [mb.mass_matrix])
q0 = np.array([0.0, 0.6, 0.05, 0.2, 0.2, 0.35, -0.15, -0.15, -0.1])
labels = ["x", "y", "body", "upper 1", "lower 1", "foot 1", "upper 2", "lower 2", "foot 2"]
fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
axes[0].imshow(np.log10(np.abs(np.array(M(q0))) + 1e-6), cmap="magma")
axes[0].set_xticks(range(9), labels, rotation=60, fontsize=7)
axes[0].set_yticks(range(9), labels, fontsize=7)
axes[0].set_title("log10 |M(q)|", fontsize=9)

# %% [markdown]
# The bisecting hip keeps the upper body midway between the upper legs (one
# bilateral row); one entry of the mass matrix, rendered from the derivation:

# %%
show(r"\Phi_{hip}", bisecting_hip(mb), {"q_2": r"\theta_b", "q_3": r"\theta_{u1}", "q_6": r"\theta_{u2}"})
show(r"M_{x, \theta_{u1}}", mb.mass_matrix[0, 3], {"q_3": r"\theta_{u1}"})

# %% [markdown]
# ## Contacts and modes
#
# Every candidate constraint row at once (`candidate_rows`): the hip, the two knees
# (a latch or a hyperextension stop), per foot a heel and a toe circle of radius
# r_f, each with a horizontal (rolling) and a vertical row, and the two knees' flexion
# stops (at 1.75 rad, an assumption: the paper gives none).  A mode is a set of active
# rows.  Contacts are released when a computation without them shows their point
# accelerating away; they are created when their gap closes, with the impact
# iteration below.

# %%
anchors = ca.SX.sym("x0", 6)
rows = candidate_rows(mb, p, anchors)
print("candidate rows:", rows.numel(), "  floor circles:", CIRCLES)
print("impact iteration checks existing contacts in the order", IMPACT_ORDER)

# %% [markdown]
# ## One step of the gait, with its contact events
#
# The designed gait at the GSN optimum's neighbourhood (-0.45): every event located
# to 1e-12 s, and the contact set over the step.

# %%
walker = designed_walker(RealisticSetup(retraction_speed=-0.45))
gait = fixed_point(walker)
q, qd, active, anc, pending = walker.section_state(gait.state)
record = []
walked = walker.walk_step(q, qd, active, anc, pending, record=record)
for t, kind, names_, loss in walked.events:
    print(f"{t:8.4f} s  {kind:<8} {', '.join(names_):<28} {loss:8.4f} J")
print("step time", walked.step_time, "s; step length", walked.step_length, "m")

modes = sorted({tuple(sorted(c.name for c in s[3])) for s in record})
times = np.array([s[0] for s in record])
index = [modes.index(tuple(sorted(c.name for c in s[3]))) for s in record]
axes[1].step(times, index, where="post")
axes[1].set_yticks(range(len(modes)), [", ".join(m) for m in modes], fontsize=5)
axes[1].set_xlabel("t [s]")
axes[1].set_title("active contact set over one step", fontsize=9)
fig.tight_layout()
plt.show()
assert abs(walked.step_time - walker.control.step_time) < 1e-6
assert abs(walked.step_length - 0.54 * walker.parameters.leg_length) < 1e-6  # the designed 0.3348 m

# %% [markdown]
# ## The impact iteration at heel strike
#
# At the section the leading heel is about to land while the trailing foot stands flat.
# The impact keeps the existing contacts first and checks their impulses in the stated
# order; a contact that would pull on the floor is released and the impact solved
# again, until every impulse pushes:

# %%
q, qd, active, anc, pending = walker.section_state(gait.state)
result = walker.mechanics.impact(q, qd, active, list(pending), anc)
print("contacts before:", [c.name for c in active], " landing:", [c.name for c in pending])
print("released by the iteration:", result.released)
for name, impulse in result.impulses.items():
    print(f"  {name:<8} impulse {np.round(impulse, 4)} N s")
normal = {c.name: result.impulses[c.name][c.rows.index(c.normal_row)] for c in result.active if c.unilateral}
assert all(value >= -1e-9 for value in normal.values())
energy = walker.mechanics.energy
print(f"energy lost in the impact: {energy(q, qd) - energy(q, result.qd):.4f} J")
assert result.released == ("toe_2",) and abs(energy(q, qd) - energy(q, result.qd) - 0.0673) < 5e-4

# %% [markdown]
# ## The walker drawn at a few instants

# %%
fig, ax = plt.subplots(figsize=(7, 2.8))
for k in range(0, len(record), max(1, len(record) // 8)):
    pts = walker.mechanics.points(record[k][1])
    ax.plot(pts[0, [0, 1]], pts[1, [0, 1]], "k-", lw=2)
    for leg in (0, 1):
        i = 2 + 4 * leg
        ax.plot(pts[0, [1, i, i + 1]], pts[1, [1, i, i + 1]], "-", color=("tab:blue", "tab:red")[leg])
ax.axhline(0, color="k", lw=0.5)
ax.set_aspect("equal")
ax.set_title("one step, every few time steps (leg 1 blue, leg 2 red)", fontsize=9)
plt.show()
