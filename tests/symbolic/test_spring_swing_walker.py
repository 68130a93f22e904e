"""Passive swing-leg retraction by design: the simple walker with a sprung swing leg."""

import json
import subprocess
import sys

import numpy as np
import pytest

from symbolic.fixed_point import fixed_point
from symbolic.floor import floor_heights, floor_normals
from symbolic.simple_walker import SimpleWalker, equations_of_motion
from symbolic.spring_swing_walker import NoSpringDesign, SpringSwingWalker
from symbolic.swing_leg import fitted_retraction_speed


def test_without_its_spring_the_swing_leg_moves_as_garcias():
    plain, sprung = equations_of_motion(0.0), equations_of_motion(0.0, hip_spring=True)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, qd = rng.normal(size=2) * 0.3, rng.normal(size=2) * 0.3
        assert np.allclose(np.array(plain(q, qd, 0.01)), np.array(sprung(q, qd, 0.01, 0.0, 0.7)), atol=1e-14)
        # the spring pulls the swing leg towards its rest angle: phi'' falls by kappa (phi - rest)
        diff = np.array(sprung(q, qd, 0.01, 0.5, 0.1)) - np.array(plain(q, qd, 0.01))
        assert diff[0, 0] == pytest.approx(0.0, abs=1e-14)
        assert diff[1, 0] == pytest.approx(-0.5 * (q[1] - 0.1), rel=1e-12)


@pytest.mark.parametrize("stiffness", [0.15, 0.25])
def test_every_stiffness_walks_the_nominal_gait(stiffness):
    walker = SpringSwingWalker(hip_stiffness=stiffness)
    step = walker.step(walker.nominal_state)
    assert np.max(np.abs(step.next_state - walker.nominal_state)) < 1e-10
    assert step.step_time == pytest.approx(walker.nominal.step_time, rel=1e-10)
    assert step.output("interleg_angle") == pytest.approx(walker.nominal.interleg_angle, abs=1e-10)
    gait = fixed_point(walker)
    assert gait.residual < 1e-10


def test_a_stiffer_spring_swings_back_sooner():
    speeds = [SpringSwingWalker(hip_stiffness=k).swing_retraction_speed for k in (0.1, 0.2, 0.3)]
    assert speeds[0] > speeds[1] > speeds[2]
    assert speeds[2] < 0 < speeds[0]
    with pytest.raises(NoSpringDesign, match="hip_stiffness 0"):
        SpringSwingWalker(hip_stiffness=0.0)  # without a spring the rest angle has no effect


def test_the_fig6_fit_recovers_a_prescribed_retraction_speed():
    walker = SimpleWalker(retraction_speed=-0.3)
    v = fixed_point(walker).state
    times, angles = [], []
    for h in next(iter(floor_heights(floor_normals(3, 1, 100), 0.25e-3, "differences"))):
        step = walker.step(v, floor_height=h)
        times.append(step.step_time)
        angles.append(step.output("interleg_angle"))
        v = step.next_state
    effective = fitted_retraction_speed(times, angles, walker.nominal.step_time, walker.nominal.interleg_angle)[0]
    assert effective == pytest.approx(-0.3, abs=1e-6)


def test_the_passive_retraction_command(tmp_path):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "linsys.passive_retraction",
            "--stiffness=0.2,0.35",
            "--steps",
            "60",
            "--out",
            str(tmp_path),
            "--json",
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)["rows"]
    stable, unstable = rows
    assert stable["inverse_gsn_mm"] > 2.0 and stable["effective_speed"] < 0 < stable["swing_speed"]
    assert stable["prescribed_inverse_gsn_mm"] > stable["inverse_gsn_mm"]
    assert unstable["inverse_gsn_mm"] is None and unstable["multipliers"][0] > 1
    assert (tmp_path / "passive_retraction_simple.png").exists()
