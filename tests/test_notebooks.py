"""Every derivation notebook runs top to bottom; each asserts its own numbers."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("[0-9][0-9]_*.py"))


def test_there_is_a_notebook_per_derivation():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05"]


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_the_notebook_runs(notebook, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run(
        [sys.executable, str(notebook)], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "= " in done.stdout  # it printed its rendered equations or numbers


def test_a_casadi_expression_renders_simplified():
    import casadi as ca

    from symbolic.latex import latex

    t = ca.SX.sym("theta")
    assert latex(ca.sin(t) ** 2 + ca.cos(t) ** 2) == "1"
    assert latex(2 * t, {"theta": r"\vartheta"}) == r"2 \vartheta"
    assert latex(ca.fmax(t, 0), simplify=False) == r"\max\left(0, \theta\right)"
