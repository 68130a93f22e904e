"""Benchmark: a frictional step map of the seven-link walker, its decisions in C against Python.

    python tests/benchmarks/bench_friction.py [--speed S] [--friction MU] [--rounds N]

Times ``RealisticWalker.step`` on a rubber sole (MU = 0.6 by default, its designed gait at
``--speed``) from the nominal state over flat floor and floors 3 mm up and down, alternating in
this one run between

* the default: the friction release tests and impacts in ``mechanics_core.c``
  (``mc_friction_release``, ``mc_friction_impact``);
* the baseline: the same decisions in Python (``contacts.friction_release`` and
  ``friction_impact``, as ``SWINGLEG_PYTHON_EVENTS=1`` runs them).

It checks that both give the same next states and step times to the bit, prints each one's
best time per step map and their ratio, and the rigid walker's step map at the same speed for
scale.
"""

import argparse
import time

import numpy as np

import symbolic.seven_link as seven_link
from symbolic.realistic_walker import RealisticSetup, designed_walker

FLOORS = (0.0, 0.003, -0.003)


def step_maps(walker):
    """The step maps from the nominal state over FLOORS: (next states, step times)."""
    v = walker.nominal_state
    steps = [walker.step(v, floor_height=h) for h in FLOORS]
    return [s.next_state for s in steps], [s.step_time for s in steps]


def best_time(walker, rounds: int) -> float:
    """The best time [s] of one step map over ``rounds`` passes over FLOORS."""
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        step_maps(walker)
        best = min(best, (time.perf_counter() - t0) / len(FLOORS))
    return best


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--speed", type=float, default=-0.4)
    p.add_argument("--friction", type=float, default=seven_link.FRICTION_RUBBER)
    p.add_argument("--rounds", type=int, default=5)
    args = p.parse_args()
    walker = designed_walker(RealisticSetup(retraction_speed=args.speed, friction=args.friction))
    rigid = designed_walker(RealisticSetup(retraction_speed=args.speed))
    rigid.mechanics.wait_for_specialized_steps()
    if walker.mechanics._c_friction is None:
        raise SystemExit("the C core has no numpy LAPACK here: there are no C friction decisions to time")
    results, times = {}, {"c": [], "python": []}
    for _ in range(2):
        for name, python in (("c", False), ("python", True)):
            seven_link.PYTHON_EVENTS = python
            results[name] = step_maps(walker)
            times[name].append(best_time(walker, args.rounds))
    seven_link.PYTHON_EVENTS = False
    (a, ta), (b, tb) = results["c"], results["python"]
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and ta == tb, "the C and Python decisions differ"
    c, python, flat = min(times["c"]), min(times["python"]), best_time(rigid, args.rounds)
    print(
        f"friction {args.friction:g} at {args.speed:+g}, one step map (best of {2 * args.rounds} passes over "
        f"{len(FLOORS)} floors), the same numbers to the bit:\n"
        f"  decisions in C: {c * 1e3:.2f} ms; in Python: {python * 1e3:.2f} ms; ratio {python / c:.2f}\n"
        f"  rigid contact: {flat * 1e3:.2f} ms (a frictional step costs {c / flat:.1f} of them)"
    )


if __name__ == "__main__":
    main()
