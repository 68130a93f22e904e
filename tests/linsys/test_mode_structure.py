"""The mode structure of the step maps (docs/realistic_modes.md): Fig. 7's two modes on the
simple walker, one mode on the realistic walker with its default controller, two with
another extra knot.  The realistic values are for the hip reference whose knots follow the swing
start (symbolic/realistic_walker.py: the extra knot's angle a share of the way from the start
angle to phi*)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from linsys.mode_structure import (
    characteristic_invariants,
    image_plane,
    in_coordinates,
    mode_structure,
    structure_of,
)
from symbolic.fixed_point import fixed_point
from symbolic.realistic_probe import (
    REDUCED,
    SWING_START_NAMES,
    ControlVariant,
    swing_start,
    swing_start_jacobian,
)
from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters


def simple_structure(speed):
    walker = SimpleWalker(SimpleWalkerParameters(retraction_speed=speed))
    return mode_structure(walker, fixed_point(walker))


@pytest.mark.parametrize(
    "speed, kinds, multipliers, c2",
    [
        (-0.6, ("totter", "speed"), (-0.6317, 0.1648), -0.1041),
        (-0.3, ("speed", "totter"), (0.2833, -0.1979), -0.05606),
        (0.0, ("speed", "near-zero"), (0.7297, 0.0), 0.0),
    ],
)
def test_the_simple_walker_has_fig_7s_speed_and_totter_modes(speed, kinds, multipliers, c2):
    s = simple_structure(speed)
    assert s.kinds() == kinds
    assert np.allclose(s.multipliers.real, multipliers, atol=2e-4)
    # two modes of opposite sign: their product is c2 = det A < 0 (zero at phibar = 0, where
    # the step length is fixed and the totter multiplier vanishes)
    assert s.invariants[1] == pytest.approx(c2, abs=2e-4)
    # the map is nearly rank one all the same: sigma_2 / sigma_1 about 0.01
    assert s.singular_values[1] / s.singular_values[0] < 0.012
    if speed < 0:
        totter, speed_mode = (
            s.modes[[m.kind for m in s.modes].index("totter")],
            s.modes[[m.kind for m in s.modes].index("speed")],
        )
        # Fig. 8: both faster than nominal; the totter mode has the larger step-length share
        assert speed_mode.components["thetadot"] < 0 and totter.components["thetadot"] < 0
        assert totter.components["theta"] > speed_mode.components["theta"] > 0


def test_invariants_are_the_symmetric_functions_of_the_eigenvalues():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))
    lam = np.linalg.eigvals(A)
    expected = np.real(np.poly(lam)[1:] * np.array([-1, 1, -1, 1]))
    assert np.allclose(characteristic_invariants(A), expected)


def test_a_map_in_other_coordinates_keeps_its_nonzero_multipliers():
    rng = np.random.default_rng(4)
    P, F = rng.normal(size=(5, 3)), rng.normal(size=(3, 5))
    A = P @ F
    reduced = in_coordinates(A, F, ("a", "b", "c"))
    assert reduced.residual < 1e-10
    nonzero = sorted(np.linalg.eigvals(A), key=abs)[-3:]
    assert np.allclose(
        sorted(np.linalg.eigvals(reduced.M), key=lambda z: (z.real, z.imag)),
        sorted(nonzero, key=lambda z: (z.real, z.imag)),
    )
    s = structure_of(A, "vwxyz")
    assert s.rank == 3 and s.kinds().count("near-zero") == 2


@pytest.fixture(scope="module")
def default_realistic():
    walker = ControlVariant()(-0.6)
    fp = fixed_point(walker)
    return walker, fp, mode_structure(walker, fp)


def test_the_default_realistic_walker_has_one_mode_and_rank_three(default_realistic):
    _, _, s = default_realistic
    assert s.state_names == ("theta", "phi", "thetadot", "phidot", "foot_rate")
    assert s.rank == 3
    # the landing foot's rate is absorbed at heel strike; thetadot and phidot enter only as
    # one combination (the double support leaves one velocity)
    assert s.zero_columns == ("foot_rate",)
    assert [(a, b) for a, b, _ in s.parallel_columns] == [("thetadot", "phidot")]
    assert s.parallel_columns[0][2] == pytest.approx(1.097, abs=0.005)
    # one totter mode; the rest within 0.03 of zero; |c2| twenty-five times smaller than the
    # simple walker's det at the same speed (-0.104); with the knot that follows the swing start
    # it is +0.004 (-0.005 with the previous rule's fixed knot angle 0.3 phi*)
    assert s.kinds() == ("totter", "near-zero", "near-zero", "near-zero", "near-zero")
    assert s.modes[0].multiplier.real == pytest.approx(-0.370, abs=0.005)
    assert max(abs(m.multiplier) for m in s.modes[1:]) < 0.03
    assert s.invariants[1] == pytest.approx(0.0041, abs=0.002)
    assert abs(s.invariants[1]) < 0.05 * 0.104
    # the near-zero pair is (99.9 % of its unit eigenvector) pre-impact velocity
    pair = s.modes[1]
    velocity = np.sqrt(sum(abs(pair.components[n]) ** 2 for n in ("thetadot", "phidot", "foot_rate")))
    assert velocity > 0.998


def test_the_swing_start_state_carries_the_map(default_realistic):
    walker, fp, s = default_realistic
    step = walker.walk_step(*walker.section_state(fp.state))
    swing_time = next(e[0] for e in step.events if e[1] == "swing")
    assert swing_start(walker, fp.state)[0] == pytest.approx(swing_time, abs=1e-9)
    rows = [SWING_START_NAMES.index(n) for n in REDUCED]
    F = swing_start_jacobian(walker, fp.state)[rows]
    F[2] /= walker.nominal_step_time
    reduced = in_coordinates(s.A, F, REDUCED)
    assert reduced.residual < 1e-4
    assert np.allclose(sorted(np.linalg.eigvals(reduced.M).real), sorted(s.multipliers.real[:3]), atol=1e-3)
    # c2 is the sum of the pair minors: the energy - stance angle loop (the simple walker's,
    # through the step length) and the energy - swing-start time loop cancel
    minors = reduced.pair_minors()
    assert sum(m for m, _ in minors.values()) == pytest.approx(s.invariants[1], abs=2e-4)
    assert minors["energy,stance_angle"][0] == pytest.approx(-0.203, abs=0.01)
    assert minors["energy,swing_start_time"][0] == pytest.approx(0.210, abs=0.01)
    # a later swing start gives the next swing start more energy: 1.58 J per T*
    assert reduced.M[0, 2] == pytest.approx(1.58, abs=0.05)
    # the step reaches a plane, E_s = -17.5 theta_s - 10.8 t_s (J, rad, T*), and the step after
    # reads that plane through one combination, theta_s + 0.63 t_s, to 0.1 %
    plane = image_plane(reduced, 0)
    assert plane.residual < 0.02
    assert list(plane.coefficients.values()) == pytest.approx([-17.50, -10.82], abs=0.1)
    ratios = plane.row_ratios()
    assert ratios == pytest.approx([0.627, 0.627], abs=0.003)
    assert abs(ratios[0] - ratios[1]) < 0.002


def test_another_extra_knot_gives_the_realistic_walker_both_modes():
    # the knot at 0.45 T*, three quarters of the way from the start angle to phi* (the previous
    # rule's (0.45 T*, 0.5 phi*) on the nominal gait, where phi_0 = -1.0 phi*)
    walker = ControlVariant.of(extra_knot=(0.45, 0.75))(-0.3)
    fp = fixed_point(walker)
    s = mode_structure(walker, fp)
    assert s.kinds()[:2] == ("speed", "totter")
    assert s.modes[0].multiplier.real == pytest.approx(0.250, abs=0.005)
    assert s.modes[1].multiplier.real == pytest.approx(-0.222, abs=0.005)
    assert s.invariants[1] == pytest.approx(-0.055, abs=0.003)  # the simple walker's -0.056 at -0.3
    assert s.rank == 3
    # the same plane; the step after reads it through two combinations (ratios 4 % apart)
    F = swing_start_jacobian(walker, fp.state)[[SWING_START_NAMES.index(n) for n in REDUCED]]
    F[2] /= walker.nominal_step_time
    plane = image_plane(in_coordinates(s.A, F, REDUCED), 0)
    assert list(plane.coefficients.values()) == pytest.approx([-17.5, -10.9], abs=0.15)
    ratios = plane.row_ratios()
    assert ratios[1] - ratios[0] > 0.015


def test_a_variant_names_only_controller_fields():
    with pytest.raises(ValueError, match="not a RealisticControl field"):
        ControlVariant.of(knee_gain=3.0)
    with pytest.raises(ValueError, match="not a RealisticControl field"):
        ControlVariant.of(retraction_speed=0.1)
    assert ControlVariant.of(extra_knot=[0.45, 0.75]) == ControlVariant((("extra_knot", (0.45, 0.75)),))


def test_the_command_prints_json():
    out = subprocess.run(
        [sys.executable, "-m", "linsys.mode_structure", "--model", "simple", "--speeds=-0.3", "--json"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    result = json.loads(out)["speeds"][0]
    assert [m["kind"] for m in result["modes"]] == ["speed", "totter"]
    assert result["invariants"][1] == pytest.approx(-0.05606, abs=2e-4)
