"""Bracketing root searches: :func:`bracket_root` for the rejection estimator, :func:`event_root`
for locating the seven-link walker's events within a time step."""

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
        s, towards = _secant_trial(lo, hi, f_lo, f_hi, middle, width, k1)
        s = _projected(s, towards, lo, hi, middle, radius, epsilon)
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


def _secant_trial(lo: float, hi: float, f_lo: float, f_hi: float, middle: float, width: float, k1: float) -> tuple:
    """ITP's interpolation and truncation: the secant's root through the bracket's ends, moved
    towards the midpoint by ``k1 width**2`` (onto it where that is nearer); and the direction
    from the secant's root to the midpoint, ``(trial, direction)``."""
    s = (hi * f_lo - lo * f_hi) / (f_lo - f_hi) if math.isfinite(f_hi) and f_hi != f_lo else middle
    towards = math.copysign(1.0, middle - s)
    delta = k1 * width * width
    return (s + towards * delta if delta <= abs(middle - s) else middle), towards


def _projected(s: float, towards: float, lo: float, hi: float, middle: float, radius: float, epsilon: float) -> float:
    """ITP's projection: the trial ``s`` kept within ``radius`` of the midpoint (moved back along
    ``towards``) and ``epsilon`` inside the bracket."""
    if abs(s - middle) > radius:
        s = middle - towards * radius
    return min(max(s, lo + epsilon), hi - epsilon)


#: the first trial's push towards the midpoint, as a share of the bracket (ITP's truncation,
#: shrinking with the square of the bracket where a later trial falls back to the secant);
#: 0.05 gave the fewest trials over 877 events of eleven realistic steps (0.02: 5.0 a locate,
#: 0.05: 4.4, 0.1: 4.5, 0.4: 4.6), and the C loop (``step_loop.c``) uses the same
EVENT_PUSH = 0.05


def _parabola_root(lo: float, f_lo: float, hi: float, f_hi: float, x3: float, f3: float):
    """The root in ``(lo, hi)`` of the parabola through the three points, or None.

    With ``f_lo > 0 >= f_hi`` it has exactly one there; rounding can lose it, and then the
    caller falls back to the secant."""
    width = hi - lo
    d1 = (f_hi - f_lo) / width
    d2 = ((f3 - f_lo) / (x3 - lo) - d1) / (x3 - hi)
    # in u = s - lo: d2 u^2 + (d1 - d2 width) u + f_lo
    a, b, c = d2, d1 - d2 * width, f_lo
    if not (math.isfinite(a) and math.isfinite(b)):
        return None
    if a == 0.0:
        u = -c / b if b != 0.0 else -1.0
        return lo + u if 0.0 < u < width else None
    disc = b * b - 4.0 * a * c
    if not disc >= 0.0:
        return None
    q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    u1 = q / a
    u2 = c / q if q != 0.0 else -1.0
    best = -1.0
    for u in (u1, u2):
        if 0.0 < u < width and (best < 0.0 or u < best):
            best = u
    return lo + best if best > 0.0 else None


def event_root(f, h: float, f_start: float, f_end: float, tolerance: float) -> float:
    """The first ``s`` in ``(0, h]`` where ``f(s) <= 0``, given ``f(0) = f_start > 0 >= f(h) =
    f_end``, to ``tolerance``: the right end of the final bracket.

    An event value over one time step is smooth but seldom straight: it starts flat at a
    contact that was just made or kept at zero force, it rises before it falls, or it bends
    within the step.  So the first trial is the secant, pushed towards the midpoint by
    :data:`EVENT_PUSH` of the bracket, and every later one the root of the parabola through the
    bracket and the point it last gave up (a bracketed Muller step), a quarter of the tolerance
    past it, away from the nearer end.  ITP's projection keeps each trial within a shrinking
    distance of the midpoint, so it never needs more than three trials beyond bisection.  On
    the realistic walker's events it takes 4.5 trials where :func:`bracket_root` takes 7.3, at
    most 6 where ITP took up to 35 (a part that rises before it falls; tests/symbolic/test_roots.py).
    """
    if not f_start > 0:  # already violated at the start: the event is at the start
        return 0.0
    lo, hi, f_lo, f_hi = 0.0, h, f_start, f_end
    if not hi - lo > tolerance:
        return hi
    epsilon = 0.5 * tolerance
    n_max = math.ceil(math.log2((hi - lo) / tolerance)) + 3
    k1 = EVENT_PUSH / (hi - lo)
    third = None
    j = 0
    while hi - lo > tolerance:
        middle, width = 0.5 * (lo + hi), hi - lo
        radius = epsilon * 2.0 ** (n_max - j) - 0.5 * width
        s = _parabola_root(lo, f_lo, hi, f_hi, third[0], third[1]) if third is not None else None
        if s is not None:
            # a quarter of the tolerance past the parabola's root, away from the nearer end:
            # near the end the root is known far better than that, and a trial on it would
            # take its side from rounding (a run on another BLAS, or the FMU, would end a
            # tolerance apart); this way each trial's side is decided by the search
            s += 0.5 * epsilon if s - lo < hi - s else -0.5 * epsilon
        else:
            s = _secant_trial(lo, hi, f_lo, f_hi, middle, width, k1)[0]
        s = _projected(s, math.copysign(1.0, middle - s), lo, hi, middle, radius, epsilon)
        f_s = f(s)
        j += 1
        if f_s <= 0:
            third = (hi, f_hi)
            hi, f_hi = s, f_s
        else:
            third = (lo, f_lo)
            lo, f_lo = s, f_s
    return hi
