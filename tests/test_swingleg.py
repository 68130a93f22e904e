"""The one command: ``swingleg SUBCOMMAND`` covers every ``python -m`` entry point and gives
what the entry point gives."""

import json
import os
import pkgutil
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from linsys.swingleg import SUBCOMMANDS, main

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def entry_points() -> set:
    """Every module of the project that runs as ``python -m``."""
    found = set()
    for package in ("linsys", "fmu", "symbolic", "hardware"):
        for path in (ROOT / package).glob("*.py"):
            if re.search(r'^if __name__ == "__main__":', path.read_text(), re.MULTILINE):
                found.add(f"{package}.{path.stem}")
    return found


def test_the_console_script_is_the_dispatcher():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert pkgutil.resolve_name(scripts["swingleg"].replace(":", ".")) is main


def test_every_entry_point_is_a_subcommand():
    points = entry_points()
    assert {"linsys.gsn", "linsys.rejection", "fmu.export", "fmu.experiments"} <= points
    # the dispatcher itself runs as python -m linsys.swingleg too
    assert {c.module for c in SUBCOMMANDS.values()} == points - {"linsys.swingleg"}


def test_help_lists_every_subcommand_with_an_example():
    done = subprocess.run(
        [sys.executable, "-m", "linsys.swingleg", "--help"], capture_output=True, text=True, env=ENV, timeout=60
    )
    assert done.returncode == 0, done.stderr
    listed = re.findall(r"^  (\S+) {2,}", done.stdout, re.MULTILINE)
    assert listed == list(SUBCOMMANDS)
    for name, command in SUBCOMMANDS.items():
        assert command.example.startswith(f"swingleg {name} ")
        assert f"  {command.example}\n" in done.stdout


@pytest.mark.parametrize("name", list(SUBCOMMANDS))
def test_each_subcommand_help_ends_with_its_example(name, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([name, "--help"])
    assert exit_.value.code in (0, None)
    out = capsys.readouterr().out
    assert "usage:" in out
    assert out.rstrip().endswith(SUBCOMMANDS[name].example)


def test_an_unknown_subcommand_is_one_line_and_exit_2(capsys):
    assert main(["gnss"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'gnss'" in err and "gsn" in err


def test_a_subcommand_prints_the_json_of_its_module():
    args = ["--speeds=-0.4,-0.2,0.0", "--no-figures", "--json"]
    by_module = subprocess.run(
        [sys.executable, "-m", "linsys.gsn", *args], capture_output=True, text=True, env=ENV, timeout=300
    )
    by_name = subprocess.run(
        [sys.executable, "-m", "linsys.swingleg", "gsn", *args], capture_output=True, text=True, env=ENV, timeout=300
    )
    assert by_module.returncode == by_name.returncode == 0, by_name.stderr
    report = json.loads(by_name.stdout)
    assert report == json.loads(by_module.stdout)
    assert [row["retraction_speed"] for row in report["sweep"]] == [-0.4, -0.2, 0.0]
    assert all(row["stable"] for row in report["sweep"])


def test_bad_input_names_the_subcommand(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["gsn", "--tolerance", "-1"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("swingleg gsn: error:") and "tolerance" in err and err.count("\n") == 1
