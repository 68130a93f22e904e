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
#: the three-step cycle of desired -0.45 with the phase held at 0.5 ms (exact sensors), the other
#: attractor beside the one-step cycle the orbit from nominal_state meets there today (the
#: fixed point of the three-step map, residual 9e-9, from the orbit the code of 27f23ba met)
THREE_STEP_CYCLE = [
    0.33065032553683166, -0.5721965671288556, -1.0677089891254086, 0.3085005943497121, -0.8716775212213247,
    0.0, 0.6242242389043042, -58.89169215490018, 32.406516971012856, -0.3504380782323398, 29.205704101468235,
    18.116701497252347, 0.18751106800945128, 22.180389349386, 69.8753599336509, 1.3624179386151576,
    0.34207715595099025, 2.2239467974349116, -0.5724915563886169, 0.31679438312992936, 0.24082272261750473,
    0.3095806049901011, 0.220793834870451, 0.7567417397020133, -0.5720802784043856, 0.317243697505695,
    0.24033290966279677, 0.31594749968516256, 0.2226948635685039, 0.7569492778680436,
]  # fmt: skip


def orbit_period(walker, start, steps=60, longest=8, tolerance=1e-6, states=None):
    """``(period, last state, step times)`` of ``steps`` steps from ``start``: the shortest period
    the last states repeat with to ``tolerance``, or minus the one they come nearest to.  A list
    ``states`` receives every state of the orbit."""
    states = [] if states is None else states
    states.append(np.asarray(start, float))
    times = []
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


def settling_ratio(states, fixed, period, scale) -> float | None:
    """The orbit's own contraction per cycle onto ``fixed``: exp of the slope of the log of its
    scaled distance from it over the steps where that lies between 1e-8 and 1e-2 (a fit, so
    that a complex pair's turning averages out), per ``period`` steps; None if fewer than four
    steps lie there.  It is the cycle's largest multiplier if the orbit meets no jump."""
    d = np.array([np.max(np.abs((x - fixed) / scale)) for x in states])
    k = np.flatnonzero((d > 1e-8) & (d < 1e-2))
    if len(k) < 4:
        return None
    return float(np.exp(np.polyfit(k, np.log(d[k]), 1)[0] * period))


def straddled(at, state, period) -> list:
    """Per step of the held cycle from ``state``: the one-sided differences' largest
    disagreement and the coordinate it is in (``VirtualMeta.differences``, on the columns
    :class:`AtClockPhase` differences; their largest is the cycle's ``jacobian_error``)."""
    names, n, found = (*at.state_names, "floor_height"), len(at.state_names), []
    for _ in range(period):
        x = np.append(state, at.phase)
        step = at.meta.step(x)
        _, error, column = at.meta.differences(x, 0.0, step, columns=[*range(n), n + 1])
        found.append((error, names[min(column, n)] if column is not None else "-"))
        state = step.next_state[:n]
    return found


def three_step_cycle(fmu, walker):
    """The other attractor at -0.45 and 0.5 ms: its multipliers by plain central differences and
    by differences taken again where their sides disagree (``VirtualMeta.fold_retries``)."""
    for retries in (0, VirtualMeta.fold_retries):
        held = VirtualMeta(fmu, walker, controller=EXACT)
        held.fold_retries = retries
        at = AtClockPhase(held, 5e-4)
        cycle = Cycle(at, 3)
        fp = fixed_point(cycle, guess=np.array(THREE_STEP_CYCLE))
        modes = floquet_analysis(cycle, fp).modes
        error = max(e for e, _ in straddled(at, fp.state, 3))  # the cycle's jacobian_error
        print(
            f"  the three-step cycle from THREE_STEP_CYCLE ({retries} retries of a difference): residual "
            f"{fp.residual:.1e}, cycle {fp.step_time:.4f} s, multipliers "
            f"{', '.join(f'{abs(m.multiplier):.3g}' for m in modes[:3])} (moduli), "
            f"the one-sided disagreement {error:.2g}"
        )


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
                orbit = []
                period, last, times = orbit_period(at, at.nominal_state, states=orbit)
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
                scale = np.maximum(np.abs(fp.state), held.difference_floor[:-1])
                ratio = settling_ratio(orbit, fp.state, period, scale)
                per_step = straddled(at, fp.state, period)
                error = max(e for e, _ in per_step)  # the cycle's jacobian_error
                worst = ", ".join(f"{e:.2g} in {name}" for e, name in per_step)
                straddles = f"per step {worst}: {'above' if error > held.fold_tolerance else 'within'} the tolerance"
                print(
                    f"  {period}-step map: residual {fp.residual:.1e}, cycle {fp.step_time:.4f} s, "
                    f"multipliers {', '.join(f'{abs(m.multiplier):.3g}' for m in modes[:3])} (moduli), "
                    f"1/GSN {cycle_inverse_gsn_mm(cycle, fp):.2f} mm; the differences' one-sided "
                    f"disagreement {error:.2g} ({straddles}); "
                    f"the orbit's own contraction per cycle {'none measured' if ratio is None else f'{ratio:.3g}'}"
                )
                print(
                    f"  realistic walker: T* {realistic.fixed_point.step_time:.4f} s, multipliers^{period} "
                    f"{', '.join(f'{abs(m) ** period:.3g}' for m in lam[:3])}, 1/GSN {realistic.inverse_gsn_mm:.2f} mm"
                )
            if speed == -0.45 and args.phase == 5e-4:
                three_step_cycle(fmu, walker)
            print(f"  ({time.process_time() - begin:.0f} s CPU)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
