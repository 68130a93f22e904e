"""Benchmark: the realistic walker's step map, its fixed point, and the whole retraction sweep.

    python tests/benchmarks/bench_realistic.py [--sweep]

(a) one step map ``RealisticWalker.step(v)`` (a full step with its heel strike,
    push-off, swing, knee impact and every contact event) at the default time step
    of 4 ms and at 2 ms, with the change of step time between them, each on the
    compiled loop (``symbolic/c/step_loop.c``) and on the Python loop it replaced
    (``seven_link.PYTHON_LOOP``, the baseline), alternating in this one run; prints
    their ratio, the wall and the process's CPU time (a machine shared with other
    work varies less in CPU time), and the step map's compiled work on its own;
(b) the baseline of the compiled step: the same 0.3 s of single support integrated with
    the same RK4, projection and release test per time step, but evaluated in numpy
    from the compiled model terms (the numpy baseline), against the compiled step
    (one C call per time step); prints the ratio;
(c) one nominal-gait design (push-off torque and phi*) and one fixed point with its
    finite-difference Jacobian, on both loops;
(d) with ``--sweep``: ``python -m linsys.gsn --model realistic --workers 2`` over
    its default 31 speeds, on both loops (``SWINGLEG_PYTHON_LOOP=1`` for the baseline).
Targets: (a) <= 1 ms and >= 7 times the Python loop, (c) fixed point <= 20 ms,
(d) < 10 s on two cores.
"""

import os
import resource
import subprocess
import sys
import time

import numpy as np

from symbolic import seven_link
from symbolic.fixed_point import fixed_point
from symbolic.realistic_walker import RealisticSetup, designed_walker, swing_parameters


def best_of(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def on_loop(python_loop, fn):
    """``fn()`` on the Python loop (the baseline) or on the compiled one."""
    seven_link.PYTHON_LOOP = python_loop
    try:
        return fn()
    finally:
        seven_link.PYTHON_LOOP = False


def alternating(fn, rounds=8, calls=10):
    """Best per-call wall and CPU times of ``fn`` on the compiled and the Python loop, in
    alternating rounds (so that both see the same load): ``{python_loop: (wall, cpu)}``."""
    best = {False: [np.inf, np.inf], True: [np.inf, np.inf]}
    for _ in range(rounds):
        for python_loop in (False, True):
            wall, cpu = time.perf_counter(), time.process_time()
            on_loop(python_loop, lambda: [fn() for _ in range(calls)])
            wall, cpu = (time.perf_counter() - wall) / calls, (time.process_time() - cpu) / calls
            best[python_loop] = [min(best[python_loop][0], wall), min(best[python_loop][1], cpu)]
    return best


def compiled_work(walker, v):
    """The step map's time in the compiled step and start functions alone: every call it
    makes, replayed (the same inputs) without Python around it."""
    m = walker.mechanics
    calls = []
    for f in (m._step, m._start):
        inputs = [np.zeros(r * c) for r, c in f._in_sizes]
        call = f.bind(inputs, [np.zeros(r * c) for r, c in f._out_sizes])
        original = f.call_flat

        def recording(*args, original=original, inputs=inputs, call=call):
            calls.append((inputs, call, [np.array(a, dtype=float) for a in args]))
            return original(*args)

        f.call_flat = recording
    try:
        on_loop(True, lambda: walker.step(v))  # the Python loop makes each call through call_flat
    finally:
        del m._step.call_flat, m._start.call_flat
    best = np.inf
    for _ in range(5):
        total = 0.0
        for inputs, call, args in calls:
            for buffer, a in zip(inputs, args):
                buffer[:] = a
            t0 = time.perf_counter()
            call()
            total += time.perf_counter() - t0
        best = min(best, total)
    return best, len(calls)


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
    fine = designed_walker(RealisticSetup(retraction_speed=-0.5, dt=2e-3))
    step4, step = walker.step(v), fine.step(v)
    for python_loop in (False, True):
        other = on_loop(python_loop, lambda: walker.step(v))
        if np.max(np.abs(other.next_state - step4.next_state)) > 1e-10:
            raise SystemExit("the compiled and the Python loop give different steps")
    for label, w in (("4 ms (the default)", walker), ("2 ms", fine)):
        best = alternating(lambda w=w: w.step(v))
        (wall, cpu), (base_wall, base_cpu) = best[False], best[True]
        print(
            f"(a) one step map, dt = {label}: compiled loop {1e3 * wall:.2f} ms (CPU {1e3 * cpu:.2f}), "
            f"Python loop {1e3 * base_wall:.2f} ms (CPU {1e3 * base_cpu:.2f}), ratio {base_wall / wall:.2f} "
            f"(CPU {base_cpu / cpu:.2f}); target <= 1 ms and >= 7x"
        )
    work, n_calls = compiled_work(walker, v)
    print(
        f"    its compiled work alone: {1e3 * work:.2f} ms in {n_calls} calls of the compiled step and start; "
        f"step time differs by {abs(step.step_time - step4.step_time):.1e} s between 4 and 2 ms"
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
    fp = fixed_point(walker)
    best = alternating(lambda: fixed_point(walker), rounds=3, calls=2)
    (fp_wall, fp_cpu), (base_wall, base_cpu) = best[False], best[True]
    print(
        f"(c) nominal-gait design {design:.2f} s; fixed point with its Jacobian {1e3 * fp_wall:.0f} ms "
        f"(CPU {1e3 * fp_cpu:.0f}; Python loop {1e3 * base_wall:.0f} ms, CPU {1e3 * base_cpu:.0f}; "
        f"{fp.iterations} Newton iterations, residual {fp.residual:.1e}); target <= 20 ms"
    )

    if "--sweep" in sys.argv:
        command = [
            sys.executable,
            "-m",
            "linsys.gsn",
            "--model",
            "realistic",
            "--workers",
            "2",
            "--no-figures",
            "--json",
        ]
        walls, cpus = {}, {}
        for python_loop in (False, True):
            env = dict(os.environ, SWINGLEG_PYTHON_LOOP="1" if python_loop else "0")
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            done = subprocess.run(command, capture_output=True, text=True, env=env)
            walls[python_loop] = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            # the command, its workers and their nannies: every process it waited for
            cpus[python_loop] = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
            if done.returncode != 0:
                raise SystemExit(done.stderr)
        print(
            f"(d) the whole realistic sweep (31 speeds, edges and optimum refined) on 2 workers: "
            f"{walls[False]:.1f} s, CPU {cpus[False]:.1f} s (Python loop {walls[True]:.1f} s, CPU {cpus[True]:.1f} s); "
            "target < 10 s"
        )


if __name__ == "__main__":
    main()
