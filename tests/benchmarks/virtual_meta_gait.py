"""The virtual Meta's gait through the analysis core, beside the realistic walker's.

    python tests/benchmarks/virtual_meta_gait.py [--speeds=-0.5,0] [--phase 5e-4]

Per desired retraction speed (a few minutes in all on one core):

1. the clock phase: the largest multiplier of the virtual Meta's step map
   (:class:`fmu.cosimulation.VirtualMeta`, exact sensors, central differences of 1e-6 of each
   coordinate's scale) at its section after 20 steps, and its right eigenvector's largest
   entry: the direction in which the map expands;
2. the phase held (:class:`fmu.cosimulation.AtClockPhase`, every impact ``--phase`` into its
   millisecond): 60 steps from there, the shortest period p <= 8 the last states repeat with
   (to 1e-6; else the one they come nearest to), for exact and for quantized sensors, and the
   mean of the odd and of the even steps' times of the last 16;
3. for the exact sensors: the fixed point of the p-step map
   (:class:`fmu.cosimulation.Cycle`, Newton from the orbit), its multipliers (Floquet
   analysis of the cycle) and the GSN of a floor step before the cycle's first step over every
   step of the cycle (each step time an indicator, weighted by 0.2 of its nominal);
4. the realistic walker at the same speed: its multipliers raised to the power p and its
   1/GSN.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fmu.cosimulation import SECTION_NAMES, AtClockPhase, Cycle, VirtualMeta
from fmu.experiments import cycle_inverse_gsn_mm
from fmu.export import build_fmu
from hardware.controller import ControllerParameters, SensorParameters
from linsys.floquet import floquet_analysis
from linsys.sweep import analyse_gait
from symbolic.fixed_point import FixedPointNotFound, fixed_point
from symbolic.realistic_walker import RealisticSetup, designed_walker

EXACT = ControllerParameters(sensors=SensorParameters(quantize=False))


def orbit_period(walker, start, steps=60, longest=8, tolerance=1e-6):
    """``(period, last state, step times)`` of ``steps`` steps from ``start``: the shortest period
    the last states repeat with to ``tolerance``, or minus the one they come nearest to."""
    states, times = [np.asarray(start, float)], []
    for _ in range(steps):
        s = walker.step(states[-1])
        if s.fell:
            raise RuntimeError(f"the virtual Meta fell with its clock phase held: {s.reason}")
        states.append(s.next_state)
        times.append(s.step_time)
    repeats = [np.max(np.abs(states[-1] - states[-1 - p])) for p in range(1, longest + 1)]
    for p, r in enumerate(repeats, 1):
        if r < tolerance:
            return p, states[-1], np.array(times)
    return -(int(np.argmin(repeats)) + 1), states[-1], np.array(times)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--speeds", default="-0.5,0")
    p.add_argument("--phase", type=float, default=5e-4)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        fmu = build_fmu(Path(folder))
        for speed in (float(s) for s in args.speeds.split(",")):
            begin = time.process_time()
            walker = designed_walker(RealisticSetup(retraction_speed=speed))
            meta = VirtualMeta(fmu, walker, controller=EXACT)
            meta.difference_step = 1e-6
            v = meta.nominal_state
            A = meta.step(v, jacobian=True).derivative("next_state")[:, :-1]
            values, vectors = np.linalg.eig(A)
            k = int(np.argmax(np.abs(values)))
            scaled = np.abs(vectors[:, k]) / np.maximum(np.abs(v), meta.difference_floor)
            print(f"desired {speed:+.2f}: free clock phase: largest multiplier {values[k].real:+.2f} along")
            print(f"  {SECTION_NAMES[int(np.argmax(scaled))]} (at the section after {meta.settling_steps} steps)")
            realistic = analyse_gait(walker)
            lam = [m.multiplier for m in realistic.floquet.modes]
            for sensors, controller in (("exact", EXACT), ("quantized", None)):
                held = VirtualMeta(fmu, walker, controller=controller)
                held.difference_step = 1e-6
                at = AtClockPhase(held, args.phase)
                period, last, times = orbit_period(at, at.nominal_state)
                odd, even = times[-16::2].mean(), times[-15::2].mean()
                print(
                    f"  phase held at {args.phase * 1e3:.2f} ms, {sensors} sensors: period "
                    f"{period if period > 0 else f'none <= 8 (nearest {-period})'}; odd and even step "
                    f"times {odd:.4f} and {even:.4f} s"
                )
                if sensors != "exact":
                    continue
                period = abs(period)
                cycle = Cycle(at, period)
                try:
                    fp = fixed_point(cycle, guess=last)
                except FixedPointNotFound as exc:
                    print(f"  no fixed point of the {period}-step map: {exc.reason}")
                    continue
                modes = floquet_analysis(cycle, fp).modes
                print(
                    f"  {period}-step map: residual {fp.residual:.1e}, cycle {fp.step_time:.4f} s, "
                    f"multipliers {', '.join(f'{abs(m.multiplier):.3g}' for m in modes[:3])} (moduli), "
                    f"1/GSN {cycle_inverse_gsn_mm(cycle, fp):.2f} mm"
                )
                print(
                    f"  realistic walker: T* {realistic.fixed_point.step_time:.4f} s, multipliers^{period} "
                    f"{', '.join(f'{abs(m) ** period:.3g}' for m in lam[:3])}, 1/GSN {realistic.inverse_gsn_mm:.2f} mm"
                )
            print(f"  ({time.process_time() - begin:.0f} s CPU)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
