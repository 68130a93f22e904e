"""A bracketing root search shared by event location and the rejection estimator."""

from __future__ import annotations

import math


def bracket_root(f, lo: float, hi: float, f_lo: float, f_hi: float, tolerance: float) -> tuple:
    """Shrink ``[lo, hi]`` around the first sign change of ``f`` to width ``tolerance``.

    Needs ``f(lo) = f_lo > 0 >= f_hi = f(hi)``; returns the final ``(lo, hi)`` with the
    same signs.  The ITP method (interpolate, truncate, project; Oliveira and Takahashi,
    ACM TOMS 2020) with the Illinois weighting: a regula falsi trial, pushed away from
    the nearer end by a step that shrinks with the square of the bracket, then kept
    within a shrinking distance of the midpoint.  It never needs more than one
    evaluation beyond bisection, and converges superlinearly on a smooth sign change;
    regula falsi alone crawls where the function starts flat (a contact met at zero
    speed), opens before it closes, or has a kink (the minimum of two event values).
    """
    if not hi - lo > tolerance:
        return lo, hi
    epsilon = 0.5 * tolerance
    n_max = math.ceil(math.log2((hi - lo) / tolerance)) + 3
    k1 = 0.02 / (hi - lo)
    side, j = 0, 0
    while hi - lo > tolerance:
        middle, width = 0.5 * (lo + hi), hi - lo
        radius = epsilon * 2.0 ** (n_max - j) - 0.5 * width
        if math.isfinite(f_hi) and f_hi != f_lo:
            s = (hi * f_lo - lo * f_hi) / (f_lo - f_hi)
        else:
            s = middle
        towards = math.copysign(1.0, middle - s)
        delta = k1 * width * width
        s = s + towards * delta if delta <= abs(middle - s) else middle
        if abs(s - middle) > radius:
            s = middle - towards * radius
        s = min(max(s, lo + epsilon), hi - epsilon)
        f_s = f(s)
        j += 1
        if f_s <= 0:
            hi, f_hi = s, f_s
            if side == -1:
                f_lo *= 0.5
            side = -1
        else:
            lo, f_lo = s, f_s
            if side == 1:
                f_hi *= 0.5
            side = 1
    return lo, hi
