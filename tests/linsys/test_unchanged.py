"""The commands' numbers, as they were before the layers were drawn (recorded from the JSON
of ``python -m linsys.gsn --json``, ``--model passive``, ``linsys.optimize --json`` and a short
``linsys.rejection``): a refactoring must leave them as they are."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from linsys.swingleg import main

ROOT = Path(__file__).resolve().parents[2]

#: python -m linsys.gsn --json --no-figures
SIMPLE = {
    "stable_range": [-0.8442578125, 0.1229296875],
    "optimal_retraction_speed": -0.36655650342909807,
    "max_inverse_gsn_mm": 4.668446191437914,
    "first_step_energy_share_range": [0.8553441940285922, 0.9168818184493719],
}
#: python -m linsys.gsn --model passive --json --no-figures: Garcia's two gaits
PASSIVE = {
    "long-period": (3.882463783469188, [0.20031090054509232, -0.19983247298942108], 1.2108074260774542),
    "short-period": (3.096105879394316, [0.19393736982900517, -0.20386692743911156], None),
}
#: python -m linsys.optimize --json
OPTIMUM = {"retraction_speed": -0.36655748358397, "inverse_gsn_mm": 4.668446797469018, "jacobians": 5}
#: python -m linsys.rejection --speeds=-0.3 --trials 2 --steps 5 --json
REJECTION = {"actual_rejection_mm": 11.069145629729862, "ci_mm": [11.068023119836841, 18.49541783084756]}


def swingleg_json(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_the_simple_sweep_is_unchanged(capsys):
    report = swingleg_json(capsys, "gsn", "--json", "--no-figures")
    for key, value in SIMPLE.items():
        assert report[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert len(report["sweep"]) == 66


def test_garcias_gaits_are_unchanged(capsys):
    report = swingleg_json(capsys, "gsn", "--model", "passive", "--json", "--no-figures")
    rows = {row["gait"]: row for row in report["sweep"]}
    assert set(rows) == set(PASSIVE)
    for name, (step_time, state, inverse) in PASSIVE.items():
        assert rows[name]["step_time"] == pytest.approx(step_time, rel=1e-9)
        assert rows[name]["fixed_point"] == pytest.approx(state, rel=1e-9)
        assert rows[name]["inverse_gsn_mm"] == (None if inverse is None else pytest.approx(inverse, rel=1e-9))


def test_the_optimum_is_unchanged(capsys):
    result = swingleg_json(capsys, "optimize", "--json")
    assert result["parameters"]["retraction_speed"] == pytest.approx(OPTIMUM["retraction_speed"], abs=1e-9)
    assert result["inverse_gsn_mm"] == pytest.approx(OPTIMUM["inverse_gsn_mm"], rel=1e-9)
    assert result["jacobian_evaluations"] == OPTIMUM["jacobians"]


def test_a_short_rejection_is_unchanged(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "linsys.rejection", "--speeds=-0.3", "--trials", "2", "--steps", "5"]
        + ["--out", str(tmp_path), "--json", "--workers", "0"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    (row,) = json.loads(done.stdout)["sweep"]
    assert row["actual_rejection_mm"] == pytest.approx(REJECTION["actual_rejection_mm"], rel=1e-9)
    assert row["ci_mm"] == pytest.approx(REJECTION["ci_mm"], rel=1e-9)


#: python -m linsys.gsn --model realistic --speeds=-0.6,-0.5 --tolerance 0.05 --json: per speed
#: the totter multiplier and 1/GSN [mm] (to 1e-6: the seven-link map's Jacobian is a central
#: difference, whose rounding noise OpenBLAS's kernels move by 3e-5 of a multiplier: these are the
#: Haswell kernels' of tests/conftest.py; the SkylakeX ones gave -0.36962322 and -0.26398984),
#: with the events located by symbolic.roots.event_root (the search before it gave -0.36962522
#: and -0.26397108: the same noise, 1.9e-5 of a multiplier), with the bias in d'Alembert's form
#: and the mass matrix factorized leaves first (symbolic.multibody; before it -0.36960736 and
#: -0.26398962, 1/GSN 3.72411289 and 3.78724422 mm: 1.8e-7 and 6.2e-7 of a multiplier), and with
#: the constraint algebra in Delassus form (symbolic.seven_link.Delassus; before it -0.36960718
#: and -0.26398900, 1/GSN 3.72411346 and 3.78724415 mm: 3.9e-7 and 1.9e-6 of a multiplier)
REALISTIC = {-0.6: (-0.36960757146106366, 3.724111437139004), -0.5: (-0.26399092282925185, 3.7872410478607392)}


def test_the_realistic_sweep_is_unchanged(capsys):
    report = swingleg_json(
        capsys, "gsn", "--model", "realistic", "--speeds=-0.6,-0.5", "--tolerance", "0.05", "--no-figures", "--json"
    )
    assert report["nominal"]["step_time"] == pytest.approx(0.8484673175737683, rel=1e-9)
    for row in report["sweep"]:
        multiplier, inverse = REALISTIC[row["retraction_speed"]]
        assert row["floquet_multipliers"][0] == pytest.approx([multiplier, 0.0], rel=1e-6, abs=1e-9)
        assert row["inverse_gsn_mm"] == pytest.approx(inverse, rel=1e-6)
