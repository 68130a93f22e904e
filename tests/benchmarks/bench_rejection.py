"""Benchmark: random-floor trials and the whole Fig. 19 (left) on 1 and 2 local workers.

    python tests/benchmarks/bench_rejection.py [--speeds N] [--trials N] [--criterion NAME] [--compare-criteria]

Measures one 80-step trial at -0.35 (an on-floor trial that does not fall), then the
whole Fig. 19 (left) computation (default: the 24 speeds -0.8:0.12:0.04 and 200 trials
per size, under the default criterion) on a local Dask cluster of 1 worker and of 2
workers, from a clean result store each time.  It checks that both give identical
results and prints the speed-up.  Targets: the figure in under 2 minutes on 2 cores, a
2-worker speed-up of at least 1.7.  ``--compare-criteria`` estimates every criterion
from the same trials (the walks continue after each fall for the per-step reading:
about four times the work) and prints each criterion's R^2.
"""

import argparse
import json
import tempfile
import time

import numpy as np

from linsys.execution import ResultStore, Runner
from linsys.rejection import CRITERIA, DEFAULT_CRITERION, floor_normals, rejection_sweep, walk
from symbolic import SimpleWalker, fixed_point


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--speeds", type=int, default=24)
    p.add_argument("--trials", type=int, default=200)
    p.add_argument("--criterion", choices=tuple(CRITERIA), default=DEFAULT_CRITERION)
    p.add_argument("--compare-criteria", action="store_true")
    args = p.parse_args()
    walker = SimpleWalker(retraction_speed=-0.35)
    start = fixed_point(walker).state
    heights = 0.001 * floor_normals(0, 1, 80)[0] / 2  # a 1 mm floor: all 80 steps are walked
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < 2.0:
        done, _ = walk(walker, start, heights)
        assert done == 80
        n += 1
    print(f"one 80-step trial: {(time.perf_counter() - t0) / n * 1e3:.2f} ms")
    speeds = np.round(np.linspace(-0.8, 0.12, args.speeds), 10)
    times, reports = {}, {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as folder, Runner(workers=workers) as runner:
            runner.map(abs, [0])  # cluster start-up is not the figure's cost
            t0 = time.perf_counter()
            reports[workers] = rejection_sweep(
                "simple",
                {},
                speeds,
                trials=args.trials,
                criterion=args.criterion,
                compare_criteria=args.compare_criteria,
                runner=runner,
                store=ResultStore(folder),
            )
            times[workers] = time.perf_counter() - t0
        print(
            f"Fig. 19 left, {len(speeds)} speeds x {args.trials} trials, {workers} worker(s): "
            f"{times[workers]:.1f} s   (target on 2 workers: < 120 s)"
        )
    same = json.dumps(reports[1], sort_keys=True) == json.dumps(reports[2], sort_keys=True)
    print(f"2-worker speed-up: {times[1] / times[2]:.2f}   (target >= 1.7); results identical: {same}")
    print(f"R^2 = {reports[2]['r2']:.3f} ({args.criterion})")
    for name, summary in reports[2].get("criteria", {}).items():
        print(
            f"  {name}: R^2 = {summary['r2']:.3f}, actual / (1/GSN) {summary['ratio_min']:.2f} to "
            f"{summary['ratio_max']:.2f}, best {summary['best_mm']:.2f} mm at {summary['best_speed']:+.2f}"
        )


if __name__ == "__main__":
    main()
