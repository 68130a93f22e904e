"""The event search (symbolic.roots.event_root) on functions with a known first sign change, and
on the realistic walker's own events against the ITP search it replaced."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from symbolic import roots, seven_link
from symbolic.realistic_walker import designed_walker

H = 4e-3  # a time step [s]
TOLERANCE = 1e-12


def _counted(f):
    calls = []

    def g(s):
        calls.append(s)
        return f(s)

    return g, calls


def _check(f, root, tolerance=TOLERANCE):
    """The located end lies within the tolerance past the first sign change, where f <= 0, in
    at most three trials more than bisection."""
    g, calls = _counted(f)
    located = roots.event_root(g, H, f(0.0), f(H), tolerance)
    assert f(located) <= 0
    assert root - 1e-17 <= located <= root + tolerance
    assert len(calls) <= math.ceil(math.log2(H / tolerance)) + 3
    return len(calls)


@pytest.mark.parametrize(
    "f, root",
    [
        (lambda s: 1e-3 * (2.1e-3 - s), 2.1e-3),  # straight: the secant finds it
        (lambda s: 1e-9 + 4.0 * s - 2e3 * s * s, 0.5 * (4.0 + math.sqrt(16.0 + 8e-6)) / 2e3),  # rises, then falls
        (lambda s: 1e-9 - 1e3 * s * s, math.sqrt(1e-12)),  # starts flat
        (lambda s: min(3e-3 - s, 2.0 * (2.5e-3 - s)), 2.5e-3),  # the smaller of two: a kink
        (lambda s: math.cos(1e3 * s) - 0.2, math.acos(0.2) / 1e3),  # bends within the step
    ],
    ids=["straight", "rises-then-falls", "flat-start", "kink", "bent"],
)
def test_each_kind_of_event_is_located_to_its_tolerance(f, root):
    assert _check(f, root) <= 8


def test_a_step_function_takes_no_more_than_bisection_and_three():
    """No interpolation helps a jump: the projection onto the midpoint's neighbourhood bounds it."""
    n = _check(lambda s: 1.0 if s < 1.234567e-3 else -1.0, 1.234567e-3)
    assert n >= 25  # it is a search, not a lucky guess


@settings(max_examples=200, deadline=None)
@given(
    st.floats(1e-6, 3.99e-3),  # the root [s]
    st.floats(-5e5, 5e5),  # the curvature
    st.floats(1e-4, 1e2),  # the slope at the root
)
def test_any_parabola_through_a_sign_change_is_located(root, curvature, slope):
    def f(s):
        return -slope * (s - root) + curvature * (s - root) ** 2

    if not (f(0.0) > 0 >= f(H)) or any(f(s) <= 0 for s in np.linspace(0.0, root, 50)[:-1]):
        return  # not a first sign change at the root
    _check(f, root)


def test_it_takes_fewer_trials_than_itp_on_the_walkers_events(monkeypatch):
    """Eight steps of the realistic walker in the Python loop, on floors of up to 4 mm: every event
    the loop locates, searched by both. Measured: 102 events, 4.5 trials each against ITP's 7.3,
    at most 6, the two located ends within the tolerance of each other."""
    walker = designed_walker()
    start = walker.nominal_state
    counts = {"event_root": 0, "bracket_root": 0, "events": 0, "most": 0}

    def locate(g, h, tolerance, g_start, g_end):
        if not g_start > 0:
            return 0.0
        new, calls = _counted(g)
        located = roots.event_root(new, h, g_start, g_end, tolerance)
        old, old_calls = _counted(g)
        itp = roots.bracket_root(old, 0.0, h, g_start, g_end, tolerance)[1]
        assert abs(located - itp) <= tolerance
        counts["event_root"] += len(calls)
        counts["bracket_root"] += len(old_calls)
        counts["events"] += 1
        counts["most"] = max(counts["most"], len(calls))
        return located

    monkeypatch.setattr(seven_link, "_locate", locate)
    monkeypatch.setattr(seven_link, "PYTHON_LOOP", True)
    rng = np.random.default_rng(3)
    for _ in range(8):
        walker.step(start, floor_height=float(rng.uniform(-4e-3, 4e-3)))
    assert counts["events"] >= 80
    assert counts["event_root"] / counts["events"] < 5.0
    assert counts["bracket_root"] / counts["events"] > 6.5
    assert counts["most"] <= 8
