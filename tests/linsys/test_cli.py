"""The options every command shares (linsys.cli), and the one rule for ``--workers``: 0 runs
in this process, as leaving it out does for the commands whose default is in-process."""

import json

import pytest

from linsys.cli import make_runner
from linsys.rejection import build_parser


def test_workers_zero_runs_in_this_process():
    args = build_parser().parse_args(["--workers", "0"])
    # rejection's default is a cluster of one worker per CPU; 0 is this process
    assert make_runner(args, progress=False, auto_workers=4).workers is None
    assert make_runner(build_parser().parse_args([]), progress=False, auto_workers=4).workers == 4


def test_validate_gsn_takes_workers_zero_as_rejection_does(capsys):
    from linsys.validate_gsn import main

    rows = []
    for extra in (["--workers", "0"], []):
        argv = ["--designs=-0.35:0", "--trials", "2", "--steps", "5", "--bootstrap", "10", "--json", *extra]
        assert main(argv) == 0
        rows.append(json.loads(capsys.readouterr().out)["designs"][0])
    assert rows[0]["actual_rejection_mm"] == rows[1]["actual_rejection_mm"] > 0


@pytest.mark.parametrize("bad", ["-1", "two"])
def test_a_bad_worker_count_names_the_value(bad, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--workers", bad])
    assert bad in capsys.readouterr().err
