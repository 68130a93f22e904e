"""Why the calibrated norm overestimates the realistic walker's rejection from -0.8 to -0.5.

    python docs/reproduction/overestimate.py [--trials N]

For five retraction speeds, at about each one's walked rejection (per step, Fig. 19 right at the
paper's size), it walks ``--trials`` random floors of 80 steps (seed 5, restarting on the gait
after each fall) and prints, per speed:

* the falls, by kind;
* how many of them the linear step-to-step output saw coming: its step time past the
  calibrated short- or long-step threshold (docs/calibrated_gsn.md's table) within the three
  steps up to the fall;
* the walked step time of the step before each fall (median, in T*);
* how many falls come right after a step whose swing foot touched the floor before its knee
  latched (a scuff: a contact sequence the linearization cannot hold).

Then, from the fixed point, the step times of the two steps after one floor change of 4 mm and
6 mm each way, walked against the linear map's.  docs/calibrated_gsn.md quotes the output.
"""

import argparse

import numpy as np

from linsys.rejection import trial_heights
from symbolic import fixed_point
from symbolic.floor import floor_normals
from symbolic.realistic_walker import RealisticSetup, designed_walker
from symbolic.walker import Fall

#: speed -> (floor size [mm] near its walked rejection, short- and long-step thresholds [T*])
CASES = {
    -0.9: (2.5, 0.142, 0.200),
    -0.7: (2.95, 0.313, 0.224),
    -0.5: (3.75, 0.316, 0.253),
    -0.2: (4.8, 0.319, 0.304),
    0.0: (4.85, 0.320, 0.332),
}


def linearization(walker):
    """The fixed point and the step map's linear part: (gait, A, b, c, d) for the next state and
    the step time, b and d the floor height's columns."""
    gait = fixed_point(walker)
    next_state, step_time = gait.step.derivative("next_state"), np.ravel(gait.step.derivative("step_time"))
    return gait, next_state[:, :-1], next_state[:, -1], step_time[:-1], step_time[-1]


def scuffed(events) -> bool:
    """Whether the swing foot touched the floor before the swing knee latched."""
    swinging = False
    for _, kind, names, _ in events:
        swinging = swinging or kind == "swing"
        if swinging and kind == "impact" and names and names[0] == "knee_2":
            return False
        if swinging and kind in ("impact", "contact") and names and names[0] in ("heel_2", "toe_2"):
            return True
    return False


def random_floors(walker, gait, A, b, c, d, size_mm, short, long_, trials):
    """The falls on ``trials`` random floors and what came before each."""
    falls, seen, after_scuff, before, kinds = 0, 0, 0, [], {}
    for heights in trial_heights(walker, size_mm, floor_normals(5, trials, 80)):
        state, x, outputs, last_time, last_scuff = walker.section_state(gait.state), 0 * b, [], np.nan, False
        for h in heights:
            step = walker.walk_step(*state, floor_height=float(h))
            outputs.append((c @ x + d * h) / gait.step_time)
            if isinstance(step, Fall):
                falls += 1
                kinds[step.kind.value] = kinds.get(step.kind.value, 0) + 1
                seen += any(y > long_ or y < -short for y in outputs[-3:])
                after_scuff += last_scuff
                before.append(last_time)
                state, x, outputs, last_time, last_scuff = walker.section_state(gait.state), 0 * b, [], np.nan, False
                continue
            last_time, last_scuff = (step.step_time - gait.step_time) / gait.step_time, scuffed(step.events)
            x = A @ x + b * h
            state = (step.q, step.qd, list(step.active), step.anchors, step.pending)
    return falls, kinds, seen, after_scuff, np.nanmedian(before)


def after_one_floor_change(walker, gait, A, b, c, h):
    """The two steps after a floor change ``h`` [m] from the fixed point: walked and linear
    step-time deviations [T*] (NaN after a fall)."""
    walked, x = [], b * h
    step = walker.walk_step(*walker.section_state(gait.state), floor_height=h)
    linear = []
    for _ in range(2):
        linear.append(c @ x / gait.step_time)
        x = A @ x
        if isinstance(step, Fall):
            walked.append(np.nan)
            continue
        step = walker.walk_step(step.q, step.qd, list(step.active), step.anchors, step.pending, floor_height=0.0)
        walked.append(np.nan if isinstance(step, Fall) else (step.step_time - gait.step_time) / gait.step_time)
    return walked, linear


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--trials", type=int, default=40)
    args = p.parse_args()
    for speed, (size, short, long_) in CASES.items():
        walker = designed_walker(RealisticSetup(retraction_speed=speed))
        gait, A, b, c, d = linearization(walker)
        thresholds = (size, short, long_)
        falls, kinds, seen, after_scuff, median = random_floors(walker, gait, A, b, c, d, *thresholds, args.trials)
        print(
            f"{speed:+.1f} at {size} mm: {falls} falls {kinds}; the linear output past a threshold within the "
            f"3 steps up to it: {seen} ({seen / max(falls, 1):.0%}); the walked step before a fall: median "
            f"{median:+.3f} T*; right after a scuffing step: {after_scuff} ({after_scuff / max(falls, 1):.0%})"
        )
        changes = []
        for h_mm in (-6, -4, 4, 6):
            walked, linear = after_one_floor_change(walker, gait, A, b, c, h_mm / 1000)
            pairs = ", ".join(f"{w:+.3f}/{lin:+.3f}" for w, lin in zip(walked, linear))
            changes.append(f"{h_mm:+d} mm: {pairs}")
        print("    two steps after one floor change, walked/linear [T*]: " + "; ".join(changes), flush=True)


if __name__ == "__main__":
    main()
