"""Benchmark: the realistic walker's step map, its fixed point, and the whole retraction sweep.

    python tests/benchmarks/bench_realistic.py [--sweep]

(a) one step map ``RealisticWalker.step(v)`` (a full step with its heel strike,
    push-off, swing, knee impact and every contact event) at the default time step
    of 4 ms and at 2 ms, with the change of step time between them;
(b) the baseline: the same 0.3 s of single support integrated with the same RK4,
    projection and release test per time step, but evaluated in numpy from the
    compiled model terms (the numpy baseline), against the compiled step
    (one C call per time step); prints the ratio;
(c) one nominal-gait design (push-off torque and phi*) and one fixed point with its
    finite-difference Jacobian;
(d) with ``--sweep``: ``python -m linsys.gsn --model realistic --workers 2`` over
    its default 31 speeds (about two minutes).
Targets: (a) < 20 ms, (d) < 2 minutes on two cores.
"""

import subprocess
import sys
import time

import numpy as np

from symbolic.fixed_point import fixed_point
from symbolic.realistic_walker import RealisticSetup, designed_walker, swing_parameters


def best_of(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def numpy_baseline(mechanics, q, qd, active, anchors, law, duration, dt):
    """RK4 with the torque law, numpy KKT solves, projection and the release test per step."""
    law_f = mechanics.torque_law
    t = 0.0
    while t < duration - 1e-12:

        def rhs(tau, q_, qd_):
            u = np.array(law_f(t + tau, q_, qd_, law)).ravel()
            return qd_, mechanics.acceleration(q_, qd_, u, active, anchors)

        u0 = np.array(law_f(t, q, qd, law)).ravel()
        active = mechanics.release(q, qd, u0, active, anchors)
        k1 = rhs(0, q, qd)
        k2 = rhs(dt / 2, q + dt / 2 * k1[0], qd + dt / 2 * k1[1])
        k3 = rhs(dt / 2, q + dt / 2 * k2[0], qd + dt / 2 * k2[1])
        k4 = rhs(dt, q + dt * k3[0], qd + dt * k3[1])
        q = q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        qd = qd + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        q, qd = mechanics.project(q, qd, active, anchors)
        t += dt
    return q, qd


def main():
    walker = designed_walker(RealisticSetup(retraction_speed=-0.5))
    v = fixed_point(walker).state
    step_4ms, step4 = best_of(lambda: walker.step(v))
    fine = designed_walker(RealisticSetup(retraction_speed=-0.5, dt=2e-3))
    step_2ms, step = best_of(lambda: fine.step(v))
    print(
        f"(a) one step map: {1e3 * step_4ms:.1f} ms at the default dt = 4 ms, {1e3 * step_2ms:.1f} ms at 2 ms "
        f"(step time differs by {abs(step.step_time - step4.step_time):.1e} s); target < 20 ms"
    )

    # the longest stretch of the step without a contact event
    q, qd, active, anchors, pending = walker.section_state(v)
    record = []
    walked = walker.walk_step(q, qd, active, anchors, pending, record=record)
    swing_start = next(e[0] for e in walked.events if e[1] == "swing")
    times = [0.0] + [e[0] for e in walked.events if e[1] in ("release", "impact", "contact")] + [walked.step_time]
    gap = int(np.argmax(np.diff(times)))
    t_from = max(times[gap], swing_start) + 0.01
    _, q0, qd0, contacts, anchors0 = next(s for s in record if s[0] >= t_from)
    first = next(s for s in record if s[0] > swing_start)
    law = swing_parameters(walker.control, first[1][6] - first[1][3], first[2][6] - first[2][3], swing_start)
    law[-1] -= t_from  # the window starts the clock at 0
    m = walker.mechanics
    duration, dt = 0.9 * (times[gap + 1] - t_from), walker.dt
    ours, (_, _, _, _, events) = best_of(
        lambda: m.simulate(q0, qd0, contacts, anchors0, duration, dt=dt, law_parameters=law, hold=False)
    )
    if events:
        raise SystemExit(f"the benchmark window is meant to hold no contact event, got {events}")
    base, _ = best_of(lambda: numpy_baseline(m, q0, qd0, contacts, anchors0, law, duration, dt), repeat=2)
    print(
        f"(b) {duration:.3f} s without contact events: compiled {1e3 * ours:.1f} ms, numpy {1e3 * base:.0f} ms, "
        f"ratio {base / ours:.0f}x"
    )

    design, _ = best_of(lambda: designed_walker(RealisticSetup(retraction_speed=-0.5)), repeat=2)
    fp_time, fp = best_of(lambda: fixed_point(walker), repeat=2)
    print(
        f"(c) nominal-gait design {design:.2f} s; fixed point with its Jacobian {fp_time:.2f} s "
        f"({fp.iterations} Newton iterations, residual {fp.residual:.1e})"
    )

    if "--sweep" in sys.argv:
        t0 = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-m", "linsys.gsn", "--model", "realistic", "--workers", "2", "--no-figures", "--json"],
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
        if done.returncode != 0:
            raise SystemExit(done.stderr)
        print(
            f"(d) the whole realistic sweep (31 speeds, edges and optimum refined) on 2 workers: {wall:.0f} s; "
            "target < 120 s"
        )


if __name__ == "__main__":
    main()
