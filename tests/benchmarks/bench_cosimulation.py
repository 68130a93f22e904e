"""Benchmark: the virtual prototype's speed against real time, and where a communication step goes.

    python tests/benchmarks/bench_cosimulation.py

Co-simulates ten steps of the virtual Meta (desired retraction -0.45, Meta's drives with
friction, quantized sensors and supply limits, 1 ms communication steps) and prints
simulated seconds per wall-clock second and the cost per communication step split into the
FMU (fmpy's setReal, doStep, getReal), the mechanics (one millisecond of the seven-link
walker with its contact events) and the controller (sensors, logic, voltages).  The
baseline in the same run is the ideal-actuator realistic walker over the same steps (the
mechanics alone, with its torques evaluated in the compiled step).  Target: at
least 10 times faster than real time on one core.
"""
import time



from fmu.cosimulation import co_simulate
from fmu.export import build_fmu
from symbolic.fixed_point import fixed_point
from symbolic.realistic_walker import RealisticSetup, designed_walker


def main():
    import tempfile

    walker = designed_walker(RealisticSetup(retraction_speed=-0.45))
    gait = fixed_point(walker)
    with tempfile.TemporaryDirectory() as tmp:
        path = build_fmu(tmp)
        co_simulate(path, walker, gait.state, steps=1)            # warm the caches
        timings = {}
        t0 = time.perf_counter()
        result = co_simulate(path, walker, gait.state, steps=10, timings=timings)
        wall = time.perf_counter() - t0
    samples = result.time / 1e-3
    print(f"co-simulation: {result.time:.2f} s simulated in {wall:.2f} s: {result.time / wall:.1f} times real time "
          "(target >= 10)")
    for name in ("fmu", "mechanics", "controller"):
        print(f"  {name:<11} {1e6 * timings[name] / samples:7.1f} us per communication step")
    rest = wall - sum(timings.values())
    print(f"  {'rest':<11} {1e6 * rest / samples:7.1f} us per communication step (master loop)")
    v = gait.state
    t0 = time.perf_counter()
    for _ in range(10):
        v = walker.step(v).next_state
    ideal = time.perf_counter() - t0
    print(f"baseline, ideal actuators (the realistic step map, 2 ms steps): {10 * gait.step_time / ideal:.1f} times "
          "real time")



if __name__ == "__main__":
    main()
