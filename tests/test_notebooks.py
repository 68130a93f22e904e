"""Every derivation notebook runs top to bottom; each asserts its own numbers."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("[0-9][0-9]_*.py"))
#: what each notebook shows, read back from what it printed: (pattern with one number, value, tolerance)
SHOWN = {
    "01": [
        (r"largest difference from eq\. \(3\): ([-+0-9.e]+)", 0.0, 1e-12),
        (r"step time T\* = ([0-9.]+)", 3.375, 1e-9),
        (r"step length = ([0-9.]+)", 0.54, 1e-12),
    ],
    "02": [
        (r"step length ([0-9.]+) m", 0.3348, 1e-6),
        (r"energy lost in the impact: ([0-9.]+) J", 0.0673, 5e-4),
    ],
    "03": [
        (r"GSN = ([0-9.]+) per metre", 214.3305, 1e-3),
        (r"1/GSN = ([0-9.]+) mm", 4.666, 1e-3),
        (r"eq\. \(8\) from a 0\.1 mm step-down: ([0-9.]+) per metre", 212.57, 0.01),
    ],
    "04": [
        (r"SEA stiffness = .* = ([0-9.]+) N m/rad", 20.0, 1e-9),
        (r"final torque ([0-9.]+) N m", 7.3464, 5e-3),
    ],
    "05": [
        (r"optimum ([-+0-9.]+), 1/GSN", -0.36656, 1e-5),
        (r"\} 1/GSN ([0-9.]+) mm", 74.78, 0.01),
        (r"kappa 0\.30: own speed ([-+0-9.]+)", -0.322, 1e-3),
        (r"second indicator: ([0-9.]+) mm", 3.854, 1e-3),
    ],
}


def test_there_is_a_notebook_per_derivation():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05"]


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_the_notebook_runs(notebook, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run(
        [sys.executable, str(notebook)], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    for pattern, value, tolerance in SHOWN[notebook.name[:2]]:
        found = re.search(pattern, done.stdout)
        assert found, (pattern, done.stdout[-2000:])
        assert abs(float(found.group(1)) - value) <= tolerance, (pattern, found.group(0))


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_the_notebook_asserts_what_it_shows(notebook):
    # a chapter that prints a number checks it too: at least one assert per number read back above
    asserts = len(re.findall(r"^\s*assert ", notebook.read_text(), re.MULTILINE))
    assert asserts >= len(SHOWN[notebook.name[:2]]), asserts


def test_a_casadi_expression_renders_simplified():
    import casadi as ca

    from symbolic.latex import latex

    t = ca.SX.sym("theta")
    assert latex(ca.sin(t) ** 2 + ca.cos(t) ** 2) == "1"
    assert latex(2 * t, {"theta": r"\vartheta"}) == r"2 \vartheta"
    assert latex(ca.fmax(t, 0), simplify=False) == r"\max\left(0, \theta\right)"
