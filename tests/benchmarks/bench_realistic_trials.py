"""Benchmark: the seven-link walker's random-floor trials near its critical floor size.

    python tests/benchmarks/bench_realistic_trials.py [--speed S] [--size MM] [--trials N]

Walks ``--trials`` trials of 80 steps at ``--size`` mm (default 10 at 5 mm, -0.2: near the
critical size, where falls are common), restarting after every fall as the per-step reading
does, twice in this one run and alternating:

* the default: a C run whose events outgrow its list (a falling walker's chattering contacts)
  runs again in C on a list 16 times longer (``seven_link.EVENT_LIST_GROWTH``);
* the baseline: the list never grows (``LARGEST_RUN_EVENTS = MAX_RUN_EVENTS``), so such a run
  runs again on Python's events, as before the longer lists;
* a call a step: the default's lists, but each step one C call (``walk_in_c``) where a trial's
  steps are otherwise one call for the whole floor (``walk_steps_in_c``), as before that loop.

It checks that all three give the same falls, at the same steps and times, and prints the ratios.
The compiled steps are warmed up first (the specialized ones compiled and loaded).
"""

import argparse
import time

import symbolic.seven_link as seven_link
from linsys.rejection import falls_on, floor_normals, trial_heights
from symbolic import fixed_point
from symbolic.realistic_walker import RealisticSetup, RealisticWalker, designed_walker


def walk_all(walker, start, floors):
    """Every fall of every trial, restarting after each: (steps from its restart, kind, time)."""
    return [
        (n, fall.kind.value, round(fall.time, 9)) for heights in floors for n, fall in falls_on(walker, start, heights)
    ]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--speed", type=float, default=-0.2)
    p.add_argument("--size", type=float, default=5.0)
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()
    walker = designed_walker(RealisticSetup(retraction_speed=args.speed))
    start = fixed_point(walker).state
    floors = trial_heights(walker, args.size, floor_normals(0, args.trials, 80))
    walk_all(walker, start, floors)  # warm-up: the sets these trials meet get their steps
    walker.mechanics.wait_for_specialized_steps()
    largest, loop = seven_link.LARGEST_RUN_EVENTS, RealisticWalker._walk_steps_in_c
    configurations = {
        "grown": (largest, loop),
        "python": (seven_link.MAX_RUN_EVENTS, loop),
        "a call a step": (largest, lambda self, *a: None),
    }
    times, results = {name: [] for name in configurations}, {}
    for _ in range(args.repeats):
        for name, (limit, walks) in configurations.items():
            seven_link.LARGEST_RUN_EVENTS, RealisticWalker._walk_steps_in_c = limit, walks
            walker.mechanics._c_state.__dict__.clear()  # a fresh, short event list each time
            t0 = time.process_time()  # CPU time: a shared machine moves wall time more
            results[name] = walk_all(walker, start, floors)
            times[name].append(time.process_time() - t0)
    seven_link.LARGEST_RUN_EVENTS, RealisticWalker._walk_steps_in_c = largest, loop
    assert all(r == results["grown"] for r in results.values()), "the configurations give different falls"
    falls = len(results["grown"])
    best = {k: min(v) for k, v in times.items()}
    print(
        f"{args.trials} trials of 80 steps at {args.size:g} mm, speed {args.speed:+g}: "
        f"{falls} falls, the same in all three\n"
        f"  longer C lists: {best['grown']:.2f} s; rerun on Python's events: {best['python']:.2f} s; "
        f"ratio {best['python'] / best['grown']:.2f}\n"
        f"  a C call a step: {best['a call a step']:.2f} s; ratio {best['a call a step'] / best['grown']:.2f}"
    )


if __name__ == "__main__":
    main()
