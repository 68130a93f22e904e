"""Benchmark: the virtual prototype's speed against real time, against the loop it replaced, and
where a communication step goes.

    python tests/benchmarks/bench_cosimulation.py [--repeats N] [--steps N]

Co-simulates ten steps of the virtual Meta (desired retraction -0.45, Meta's drives with
friction, quantized sensors and supply limits, 1 ms communication steps) with
:func:`fmu.cosimulation.co_simulate` and with the master loop it replaced
(``baseline_cosimulation.py`` beside this file: a Python controller, every millisecond
through ``simulate_until``, the FMU unpacked per trial), alternating the two ``repeats``
times in this process, and checks that both walk bit for bit alike.  It prints, per loop,
simulated seconds per wall-clock second and per process CPU second (the CPU time is what
a machine shared with other work still measures faithfully), the ratio of the two loops,
and the cost per communication step from the fastest run of each, split into the FMU
(fmi2GetReal, fmi2SetReal, fmi2DoStep), the mechanics (one millisecond of the seven-link
walker with its contact events) and the controller (sensors, logic, voltages); the new
loop's compiled millisecond (the controller's sample and the mechanics' start and step in
one call) has a line of its own, the mechanics' and controller's lines then hold the rest
(the test of the compiled ends and the milliseconds with an event; the phase logic).  The
ideal-actuator realistic walker over the same steps (the mechanics alone, with its torques
evaluated in the compiled step) is printed for scale.  Target: at least 30 times
faster than real time on one core.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from baseline_cosimulation import baseline_co_simulate

from fmu.cosimulation import co_simulate
from fmu.export import build_fmu
from symbolic.fixed_point import fixed_point
from symbolic.realistic_walker import RealisticSetup, designed_walker


def timed(loop, path, walker, state, steps):
    timings = {}
    wall, cpu = time.perf_counter(), time.process_time()
    result = loop(path, walker, state, steps=steps, timings=timings)
    return result, time.perf_counter() - wall, time.process_time() - cpu, timings


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--steps", type=int, default=10)
    args = p.parse_args()
    walker = designed_walker(RealisticSetup(retraction_speed=-0.45))
    gait = fixed_point(walker)
    loops = {"baseline": baseline_co_simulate, "compiled": co_simulate}
    runs = {name: [] for name in loops}
    with tempfile.TemporaryDirectory() as tmp:
        path = build_fmu(tmp)
        for loop in loops.values():
            loop(path, walker, gait.state, steps=1)  # warm the caches
        for _ in range(args.repeats):
            for name, loop in loops.items():
                runs[name].append(timed(loop, path, walker, gait.state, args.steps))
    results = [r[0] for rs in runs.values() for r in rs]
    same = all(
        np.array_equal(r.heel_strikes, results[0].heel_strikes)
        and np.array_equal(r.interleg_angles, results[0].interleg_angles)
        and r.fall == results[0].fall
        for r in results
    )
    simulated = results[0].time
    samples = simulated / 1e-3
    print(
        f"{args.steps} steps, {simulated:.2f} s simulated, {args.repeats} alternating runs per loop; "
        f"heel strikes and interleg angles bit for bit alike in all runs: {same}"
    )
    best = {}
    for name, rs in runs.items():
        walls, cpus = [r[1] for r in rs], [r[2] for r in rs]
        best[name] = min(rs, key=lambda r: r[1])
        print(
            f"{name:<9} times real time: wall {', '.join(f'{simulated / w:.1f}' for w in walls)} "
            f"(best {simulated / min(walls):.1f}); CPU {', '.join(f'{simulated / c:.1f}' for c in cpus)} "
            f"(best {simulated / min(cpus):.1f})"
        )
    pairs = list(zip(runs["baseline"], runs["compiled"]))
    wall_ratios = [b[1] / c[1] for b, c in pairs]
    cpu_ratios = [b[2] / c[2] for b, c in pairs]
    print(
        f"ratio compiled / baseline speed, run by run: wall {', '.join(f'{r:.2f}' for r in wall_ratios)} "
        f"(median {np.median(wall_ratios):.2f}); CPU {', '.join(f'{r:.2f}' for r in cpu_ratios)} "
        f"(median {np.median(cpu_ratios):.2f})"
    )
    print(
        f"compiled loop: {simulated / min(r[2] for r in runs['compiled']):.1f} times real time on one CPU "
        "(target >= 30)"
    )
    print(f"{'us per communication step':<28}{'baseline':>10}{'compiled':>10}   (fastest wall run of each)")
    parts = {
        "fmu": "fmu",
        "compiled": "compiled millisecond",
        "mechanics": "mechanics (Python, events)",
        "controller": "controller (Python)",
    }
    for part, label in parts.items():
        print(
            f"  {label:<26}"
            + "".join(
                f"{1e6 * best[n][3][part] / samples:10.1f}" if part in best[n][3] else f"{'-':>10}" for n in loops
            )
        )
    print(
        f"  {'rest (master loop)':<26}"
        + "".join(f"{1e6 * (best[n][1] - sum(best[n][3].values())) / samples:10.1f}" for n in loops)
    )
    print(f"  {'total':<26}" + "".join(f"{1e6 * best[n][1] / samples:10.1f}" for n in loops))
    v = gait.state
    t0 = time.perf_counter()
    for _ in range(args.steps):
        v = walker.step(v).next_state
    ideal = time.perf_counter() - t0
    print(
        f"for scale, ideal actuators (the realistic step map, 2 ms steps): {args.steps * gait.step_time / ideal:.1f} "
        "times real time"
    )


if __name__ == "__main__":
    main()
