"""Benchmark: one step map with Jacobian, ours against plain solve_ivp, and the CLI cold start.

    python tests/benchmarks/bench_step_map.py

(a) ``SimpleWalker.step(v, h, jacobian=True)``: compiled RK4 with event location,
    sensitivities and the event-time correction;
(b) the same quantities from ``scipy.integrate.solve_ivp`` (DOP853, event
    location, rtol = atol = 1e-10, which matches our ~1e-8 step-time accuracy) with
    the Jacobian by forward differences (three more solves);
(c) ``python -m linsys.gsn --no-figures`` wall time from a cold start (empty
    compile cache) and warm.
Prints the times and the ratios; targets: (a) <= 50 us, (b)/(a) >= 100, (c) < 10 s.
"""

import math
import os
import subprocess
import sys
import tempfile
import time

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from symbolic import SimpleWalker
from symbolic.simple_walker import SCUFFING_BAND
from symbolic.swing_leg import desired_interleg_angle


def scipy_step_map(walker, v, h, tol=1e-10):
    """Plain reference: solve_ivp with a heel-strike event, then eq. (3)."""
    traj = walker.trajectory
    t = ca.SX.sym("t")
    phi0, phid0 = 2 * v[0], (1 - math.cos(2 * v[0])) * v[1]
    phi = ca.Function("phi", [t], [desired_interleg_angle(t, phi0, phid0, *traj.parameters())])

    def strike(time_, x):
        p = float(phi(time_))
        return math.cos(x[0]) - math.cos(x[0] - p) + h if p < -SCUFFING_BAND else 1.0

    strike.terminal, strike.direction = True, -1
    sol = solve_ivp(
        lambda _, x: [x[1], math.sin(x[0])],
        (0, 4 * walker.nominal_step_time),
        v,
        method="DOP853",
        events=strike,
        rtol=tol,
        atol=tol,
    )
    T = sol.t_events[0][0]
    th, thd = sol.y_events[0][0]
    p = float(phi(T))
    e = walker.nominal.push_off_energy
    thd_plus = -math.sqrt(2 * e + (math.cos(p) * thd) ** 2)
    return np.array([th - p, thd_plus, T])


def scipy_with_jacobian(walker, v, h, eps=1e-6):
    base = scipy_step_map(walker, v, h)
    cols = []
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        cols.append((scipy_step_map(walker, v + d[:2], h + d[2]) - base) / eps)
    return base, np.column_stack(cols)


def per_call(fn, seconds=1.0):
    fn()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        n += 1
    return (time.perf_counter() - start) / n


def main():
    walker = SimpleWalker(retraction_speed=-0.35)
    v, h = walker.nominal_state + [0.003, -0.002], 0.002
    ours = per_call(lambda: walker.step(v, h, jacobian=True))
    ref = per_call(lambda: scipy_with_jacobian(walker, v, h), seconds=2.0)
    step = walker.step(v, h, jacobian=True)
    base, _ = scipy_with_jacobian(walker, v, h)
    print(f"(a) ours, step map + Jacobian: {ours * 1e6:9.1f} us   (target <= 50 us)")
    print(f"(b) solve_ivp + finite diffs:  {ref * 1e6:9.1f} us")
    print(
        f"    ratio (b)/(a): {ref / ours:8.0f}x   (target >= 100x); "
        f"step times differ by {abs(step.step_time - base[2]):.1e}"
    )
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        env["SWINGLEG_CACHE"] = cache
        for label in ("cold start (empty compile cache)", "warm"):
            start = time.perf_counter()
            subprocess.run(
                [sys.executable, "-m", "linsys.gsn", "--out", os.path.join(cache, "figures")],
                env=env,
                check=True,
                capture_output=True,
            )
            print(f"(c) python -m linsys.gsn, {label}: {time.perf_counter() - start:6.2f} s   (target < 10 s)")


if __name__ == "__main__":
    main()
