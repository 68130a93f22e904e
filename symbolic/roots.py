"""A bracketing root search shared by event location and the rejection estimator."""
from __future__ import annotations

import math


def illinois(f, lo: float, hi: float, f_lo: float, f_hi: float, tolerance: float) -> tuple:
    """Shrink ``[lo, hi]`` around the first sign change of ``f`` to width ``tolerance``.

    Needs ``f(lo) = f_lo > 0 >= f_hi = f(hi)``; returns the final ``(lo, hi)`` with the
    same signs.  Illinois regula falsi (the weight of an end that stays put is halved)
    keeps the root bracketed like bisection in far fewer evaluations of ``f``; a trial
    that would fall within a quarter tolerance of an end bisects instead.
    """
    side = 0
    while hi - lo > tolerance:
        s = hi - f_hi * (hi - lo) / (f_hi - f_lo) if math.isfinite(f_hi) and f_hi != f_lo else 0.5 * (lo + hi)
        if not lo + 0.25 * tolerance < s < hi - 0.25 * tolerance:
            s = 0.5 * (lo + hi)
        f_s = f(s)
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
