"""Benchmark: the realistic walker's step map, its fixed point, and the whole retraction sweep.

    python tests/benchmarks/bench_realistic.py [--sweep] [--no-exact]

(a) one step map ``RealisticWalker.step(v)`` (a full step with its heel strike,
    push-off, swing, knee impact and every contact event) at the default time step
    of 4 ms and at 2 ms, with the change of step time between them, in five
    configurations alternating in this one run: the whole step in one C call
    (``walk_step.c``) on the steps specialized to each active set (the default; the
    warm-up waits for their compiles), every phase in a C call of its own with the
    phases' logic in Python (``seven_link.PYTHON_PHASES``, the configuration before),
    the whole step on the generic step (``seven_link.GENERIC_STEP``),
    the compiled time steps with the events handled in Python (``seven_link.PYTHON_EVENTS``),
    and the Python loop (``seven_link.PYTHON_LOOP``, the baseline); prints the ratios,
    the wall and the process's CPU time (a machine shared with other work varies less in
    CPU time), and the step map's compiled work on its own, on both steps;
(b) the baseline of the compiled step: the same 0.3 s of single support integrated with
    the same RK4, projection and release test per time step, but evaluated in numpy
    from the compiled model terms (the numpy baseline), against the compiled step
    (one C call per time step); prints the ratio;
(c) one nominal-gait design (push-off torque and phi*) and one fixed point with its
    finite-difference Jacobian, in the five configurations; then a step with its Jacobian
    and the fixed point with both Jacobian methods side by side (``jacobian_method``
    ``"differences"`` and ``"exact"``, on the compiled sensitivities, waited for), with
    their ratio and their largest difference (not with ``--no-exact``);
(d) with ``--sweep``: ``python -m linsys.gsn --model realistic --workers 2`` over
    its default 31 speeds, in the five configurations (``SWINGLEG_PYTHON_PHASES=1``, ``SWINGLEG_GENERIC_STEP=1``,
    ``SWINGLEG_PYTHON_EVENTS=1``, ``SWINGLEG_PYTHON_LOOP=1``), after a warm-up run that
    compiles the sets the sweep meets (``SWINGLEG_WAIT_FOR_STEPS=1``).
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
from symbolic.step_sensitivity import derivatives_of


def best_of(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


#: the configurations timed against each other: the flags of symbolic.seven_link they set
CONFIGURATIONS = {
    "whole step in C": {},
    "Python phases": {"PYTHON_PHASES": True},
    "generic step": {"GENERIC_STEP": True},
    "Python events": {"PYTHON_EVENTS": True},
    "Python loop": {"PYTHON_LOOP": True},
}
ENVIRONMENT = {
    "PYTHON_PHASES": "SWINGLEG_PYTHON_PHASES",
    "GENERIC_STEP": "SWINGLEG_GENERIC_STEP",
    "PYTHON_EVENTS": "SWINGLEG_PYTHON_EVENTS",
    "PYTHON_LOOP": "SWINGLEG_PYTHON_LOOP",
}


def on(configuration, fn):
    """``fn()`` in one of :data:`CONFIGURATIONS`."""
    flags = CONFIGURATIONS[configuration]
    for name, value in flags.items():
        setattr(seven_link, name, value)
    try:
        return fn()
    finally:
        for name in flags:
            setattr(seven_link, name, False)


def alternating(fn, rounds=8, calls=10):
    """Best per-call wall and CPU times of ``fn`` in each configuration, in alternating rounds
    (so that all see the same load): ``{configuration: (wall, cpu)}``."""
    best = {c: [np.inf, np.inf] for c in CONFIGURATIONS}
    for _ in range(rounds):
        for configuration in CONFIGURATIONS:
            wall, cpu = time.perf_counter(), time.process_time()
            on(configuration, lambda: [fn() for _ in range(calls)])
            wall, cpu = (time.perf_counter() - wall) / calls, (time.process_time() - cpu) / calls
            best[configuration] = [min(best[configuration][0], wall), min(best[configuration][1], cpu)]
    return best


def compared(best, unit=1e3, digits=2):
    """One line per configuration: wall and CPU time, and the ratios of the others' to it."""
    first = next(iter(CONFIGURATIONS))
    (wall, cpu) = best[first]
    parts = [f"{first} {unit * wall:.{digits}f} ms (CPU {unit * cpu:.{digits}f})"]
    for other in list(CONFIGURATIONS)[1:]:
        o_wall, o_cpu = best[other]
        parts.append(
            f"{other} {unit * o_wall:.{digits}f} ms (CPU {unit * o_cpu:.{digits}f}), "
            f"ratio {o_wall / wall:.2f} (CPU {o_cpu / cpu:.2f})"
        )
    return "; ".join(parts)


def compiled_work(walker, v):
    """The step map's time in the compiled step and start functions alone: every call it
    makes, replayed (the same inputs) without Python around it, on the generic step and on
    each set's own step (the generic one where a set has none): ``(generic, specialized,
    calls, calls on a set's own step)``."""
    m = walker.mechanics
    head, _, hold_at = m.mode_layout()
    own = {}  # packed view -> (its step, its start)
    for key, compiled in m._specialized.items():
        if compiled is not None:
            own[key] = tuple(compiled[name] for name in m._variant_names(key)[1:])
    calls = []  # (0 for the step, 1 for the start; the inputs)
    for which, f in enumerate((m._step, m._start)):
        original = f.call_flat

        def recording(*args, original=original, which=which):
            calls.append((which, [np.array(a, dtype=float) for a in args]))
            return original(*args)

        f.call_flat = recording
    try:
        on("Python loop", lambda: walker.step(v))  # the Python loop makes each call through call_flat
    finally:
        del m._step.call_flat, m._start.call_flat
    bound = {}

    def replay(f, args):
        if f.name not in bound:
            inputs = [np.zeros(r * c) for r, c in f._in_sizes]
            bound[f.name] = inputs, f.bind(inputs, [np.zeros(r * c) for r, c in f._out_sizes])
        return (*bound[f.name], args)

    generic, special = [], []
    for which, args in calls:
        generic.append(replay((m._step, m._start)[which], args))
        key = np.concatenate([args[1][:head], args[1][hold_at + 1 :]]).tobytes()
        special.append(replay(own[key][which] if key in own else (m._step, m._start)[which], args))
    on_own = sum(np.concatenate([a[1][:head], a[1][hold_at + 1 :]]).tobytes() in own for _, a in calls)
    return _replayed(generic), _replayed(special), len(calls), on_own


def _replayed(calls, repeat=5):
    """The least total time of the calls ``(inputs, bound call, arguments)`` over ``repeat`` rounds."""
    best = np.inf
    for _ in range(repeat):
        total = 0.0
        for inputs, call, args in calls:
            for buffer, a in zip(inputs, args):
                buffer[:] = a
            t0 = time.perf_counter()
            call()
            total += time.perf_counter() - t0
        best = min(best, total)
    return best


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


def jacobian_methods(walker):
    """(c) continued: a step with its Jacobian and a fixed point with both Jacobian methods."""
    n = len(walker.state_names) + 1
    compiled = derivatives_of(walker.mechanics, n).wait()  # the exact one's compiled sensitivities
    v = fixed_point(walker).state
    timed, jacobians = {}, {}
    for method in ("differences", "exact"):
        walker.jacobian_method = method
        try:
            step_wall, step = best_of(lambda: walker.step(v, jacobian=True))
            fp_wall, fp = best_of(lambda: fixed_point(walker))
        finally:
            walker.jacobian_method = "differences"
        timed[method], jacobians[method] = (step_wall, fp_wall), (step.jacobian, fp)
    (step_d, fp_d), (step_e, fp_e) = timed["differences"], timed["exact"]
    difference = np.max(np.abs(jacobians["exact"][0] - jacobians["differences"][0]))
    scale = np.max(np.abs(jacobians["differences"][0]))
    multipliers = {m: np.sort(np.abs(np.linalg.eigvals(j[1].jacobian[:5, :5])))[-1] for m, j in jacobians.items()}
    print(
        f"    Jacobian methods (wall, best of 5): a step with its Jacobian {1e3 * step_d:.1f} ms by differences, "
        f"{1e3 * step_e:.1f} ms exact ({'compiled' if compiled else 'virtual machine'}), ratio {step_e / step_d:.2f}; "
        f"the fixed point with it {1e3 * fp_d:.1f} ms / {1e3 * fp_e:.1f} ms, ratio {fp_e / fp_d:.2f}; "
        f"largest entry difference {difference:.1e} (of entries up to {scale:.0f}), dominant multiplier "
        f"{multipliers['differences']:.7f} / {multipliers['exact']:.7f}"
    )


def main():
    seven_link.WAIT_FOR_STEPS = True  # the warm-up compiles each set's own step as the C runs ask for it
    walker = designed_walker(RealisticSetup(retraction_speed=-0.5))
    v = fixed_point(walker).state
    fine = designed_walker(RealisticSetup(retraction_speed=-0.5, dt=2e-3))
    for w in (walker, fine):
        fixed_point(w)
        n_own = w.mechanics.wait_for_specialized_steps()
    seven_link.WAIT_FOR_STEPS = False
    print(f"    warm-up: {n_own} active sets with a step of their own")
    step4, step = on("generic step", lambda: walker.step(v)), fine.step(v)
    for configuration in CONFIGURATIONS:
        other = on(configuration, lambda: walker.step(v))
        if not np.array_equal(other.next_state, step4.next_state) or other.step_time != step4.step_time:
            difference = np.max(np.abs(other.next_state - step4.next_state))
            print(
                f"    {configuration}: the step differs by {difference:.1e} from the generic step's (not bit for bit)"
            )
    for label, w in (("4 ms (the default)", walker), ("2 ms", fine)):
        best = alternating(lambda w=w: w.step(v))
        print(f"(a) one step map, dt = {label}: {compared(best)}; target <= 1 ms and >= 7x the Python loop")
    generic, special, n_calls, n_own = compiled_work(walker, v)
    print(
        f"    its compiled work alone: {1e3 * special:.2f} ms on the specialized steps ({n_own} of {n_calls} "
        f"calls on a set's own step), {1e3 * generic:.2f} ms on the generic step; "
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
    print(
        f"(c) nominal-gait design {design:.2f} s; fixed point with its Jacobian ({fp.iterations} Newton "
        f"iterations, residual {fp.residual:.1e}): {compared(best, digits=0)}; target <= 20 ms"
    )
    if "--no-exact" not in sys.argv:  # its derivative library takes 7 to 11 minutes to compile once
        jacobian_methods(walker)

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
        warm = dict(os.environ, SWINGLEG_WAIT_FOR_STEPS="1")
        subprocess.run(command, capture_output=True, text=True, env=warm, check=True)  # compiles its sets
        walls, cpus = {}, {}
        for configuration, flags in CONFIGURATIONS.items():
            env = dict(os.environ, **{v: "1" if k in flags else "0" for k, v in ENVIRONMENT.items()})
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            done = subprocess.run(command, capture_output=True, text=True, env=env)
            walls[configuration] = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            # the command, its workers and their nannies: every process it waited for
            cpus[configuration] = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
            if done.returncode != 0:
                raise SystemExit(done.stderr)
        timed = ", ".join(f"{c} {walls[c]:.1f} s (CPU {cpus[c]:.1f} s)" for c in CONFIGURATIONS)
        print(
            f"(d) the whole realistic sweep (31 speeds, edges and optimum refined) on 2 workers: {timed}; target < 10 s"
        )


if __name__ == "__main__":
    main()
