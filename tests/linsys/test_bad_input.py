"""Bad input and impossible requests: exit 2 and one line; failures of the machinery: exit 1 and one
line; never a traceback, never a NaN passed on (docs/bad_input.md lists every case).

Commands run in-process through their ``main(argv)`` wherever they refuse before any work; the
property-based tests parse only, or call the walker APIs with small budgets."""

import contextlib
import io
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fmu import experiments
from linsys import cli, commands, figures, optimize, passive_retraction, rejection, reproduce
from linsys.gsn import main as gsn_main
from linsys.rejection import main as rejection_main
from symbolic.realistic_walker import RealisticSetup
from symbolic.simple_walker import PassiveWalkerParameters, SimpleWalkerParameters
from tests.linsys.test_execution import _Listener

MAINS = {
    "gsn": gsn_main,
    "rejection": rejection_main,
    "figures": figures.main,
    "reproduce": reproduce.main,
    "optimize": optimize.main,
    "passive_retraction": passive_retraction.main,
    "experiments": experiments.main,
}


def call(main, argv):
    """``(exit code, stdout, stderr)`` of ``main(argv)`` in this process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def refused(main, argv, code=2):
    """The one line a refused command prints (asserting its exit code and that it is one line)."""
    got, _, err = call(main, argv)
    lines = [ln for ln in err.splitlines() if not ln.startswith(("warning:", "tasks:", "rejection:"))]
    assert got == code, err
    assert len(lines) == 1 and ": error: " in lines[0] and "Traceback" not in err, err
    return lines[0]


# --------------------------------------------------------------------------- wrong results refused
def test_a_gait_whose_stance_leg_would_pull_on_the_floor_is_refused():
    line = refused(gsn_main, ["--speeds=-0.3", "--froude", "5", "--json", "--no-figures"])
    assert "froude 5" in line and "pull on the floor" in line
    # below the limit the gait stands: Fr 0.8 at L = 0.54 keeps thetadot^2 < cos theta
    code, out, _ = call(gsn_main, ["--speeds=-0.3", "--froude", "0.8", "--json", "--no-figures"])
    assert code == 0 and json.loads(out)["sweep"][0]["stable"]


def test_the_force_check_is_the_walkers_own():
    from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters

    with pytest.raises(ValueError, match="pull on the floor"):
        SimpleWalker(SimpleWalkerParameters(froude=1.2))
    theta = math.asin(0.27)
    walker = SimpleWalker(SimpleWalkerParameters(froude=0.9))
    rate = walker.nominal.fixed_point[1]
    assert rate**2 < math.cos(theta)


# --------------------------------------------------------------------------- lost work
def test_a_gait_less_speed_is_a_row_and_the_others_stay():
    from linsys.sweep import retraction_sweep
    from symbolic.models import WalkerAtSpeed
    from symbolic.realistic_walker import GaitDesignFailed
    from symbolic.simple_walker import SimpleWalkerParameters

    simple = WalkerAtSpeed(SimpleWalkerParameters())

    def make(speed):
        if speed > 1:
            raise GaitDesignFailed("no convergence in 12 iterations (residual 0.62)")
        return simple(speed)

    sweep = retraction_sweep(make, [-0.5, -0.3, 2.0], tol=0.05)
    assert sweep.gaits[2].failure.startswith("no convergence") and not sweep.gaits[2].stable
    assert sweep.gaits[0].stable and sweep.gaits[1].inverse_gsn_mm > 4
    assert sweep.stable_range is not None


def test_the_realistic_sweep_keeps_a_gait_less_speed():
    code, out, err = call(gsn_main, ["--model", "realistic", "--speeds=2", "--no-figures", "--json"])
    assert code == 0, err
    row = json.loads(out)["sweep"][0]
    assert row["stable"] is False and row["inverse_gsn_mm"] is None and "convergence" in row["failure"]


def test_a_rejection_speed_without_a_gait_is_a_row(monkeypatch):
    from linsys import rejection
    from symbolic.realistic_walker import GaitDesignFailed

    def no_gait(model, parameters):
        raise GaitDesignFailed("the walker falls during the design (backward: no heel strike)")

    monkeypatch.setattr(rejection, "build_walker", no_gait)
    row = rejection.rejection_task(
        {
            "model": "realistic",
            "parameters": {"retraction_speed": 2.0},
            "steps": 5,
            "trials": 2,
            "seed": 0,
            "tolerance_mm": 1,
            "bootstrap": 5,
        }
    )
    assert row == {
        "retraction_speed": 2.0,
        "stable": False,
        "criterion": rejection.DEFAULT_CRITERION,
        "inverse_gsn_mm": None,
        "actual_rejection_mm": None,
        "ci_mm": None,
        "failure": "the walker falls during the design (backward: no heel strike)",
    }


def test_a_prototype_speed_without_a_gait_is_a_row(monkeypatch, tmp_path):
    import symbolic.realistic_walker as realistic
    from symbolic.realistic_walker import GaitDesignFailed

    def no_gait(setup):
        raise GaitDesignFailed("no convergence in 12 iterations (residual 0.5)")

    monkeypatch.setattr(realistic, "designed_walker", no_gait)
    row = experiments.effective_retraction_task(
        {"retraction_speed": 5.0, "steps": 5, "roughness_mm": 0.5, "seed": 0, "fmu": "unused.fmu"}
    )
    assert row["stable"] is False and row["failure"].startswith("no convergence")
    assert experiments.retraction_figure({"sweep": [row]}, tmp_path / "fig.png") is None
    trial = experiments.response_task(
        {"retraction_speed": 5.0, "trial": 0, "warmup": 3, "roughness_mm": 0.5, "seed": 0, "fmu": "unused.fmu"}
    )
    assert trial["stable"] is False and trial["accepted"] is False


@pytest.mark.parametrize(
    "name, argv",
    [
        ("gsn", ["--speeds=-0.3"]),
        ("rejection", ["--speeds=-0.3"]),
        ("figures", ["--quick"]),
        ("reproduce", ["--quick"]),
        ("passive_retraction", ["--stiffness", "0.2"]),
        ("experiments", ["retraction"]),
    ],
)
def test_an_out_that_cannot_be_written_is_refused_before_any_work(name, argv, tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    command = ["retraction"] if name == "experiments" else []
    rest = argv[1:] if name == "experiments" else argv
    line = refused(MAINS[name], [*command, *rest, "--out", str(a_file)])
    assert "is a file, not a folder" in line
    line = refused(MAINS[name], [*command, *rest, "--out", str(a_file / "below")])
    assert "cannot be created" in line


def test_an_optimize_figure_that_cannot_be_written_is_refused_before_any_work(tmp_path):
    assert "is a folder" in refused(optimize.main, ["--figure", str(tmp_path)])
    assert "two design parameters" in refused(optimize.main, ["--figure", str(tmp_path / "f.png")])


@pytest.mark.parametrize(
    "name, argv",
    [
        ("gsn", ["--speeds=-0.3", "--no-figures"]),
        ("figures", ["--quick", "--model", "simple"]),
        ("reproduce", ["--quick"]),
        ("experiments", ["retraction"]),
        ("rejection", ["--speeds=-0.3", "--no-figures"]),
    ],
)
def test_an_unreachable_scheduler_is_one_line_everywhere(name, argv, tmp_path):
    server = _Listener("close")
    try:
        command = argv[:1] if name == "experiments" else []
        rest = argv[1:] if name == "experiments" else argv
        line = refused(MAINS[name], [*command, *rest, "--out", str(tmp_path), "--scheduler", server.address], code=1)
    finally:
        server.close()
    assert "no Dask scheduler answers" in line and server.address in line


# --------------------------------------------------------------------------- absurd numbers
@pytest.mark.parametrize(
    "name, argv, message",
    [
        ("gsn", ["--speeds=-1:0.3:1e-12"], "at most 10000"),
        ("gsn", ["--speeds=1e308"], "must lie within +-1000"),
        ("gsn", ["--speeds=nan"], "finite"),
        ("gsn", ["--step-length", "1e-9"], "no nominal gait of step length 1e-09"),
        ("gsn", ["--leg-length", "1e-300"], "leg_length must lie in [0.001, 1000.0]"),
        ("gsn", ["--model", "passive", "--slope", "0"], "slope must lie in (0.0, 0.5)"),
        ("gsn", ["--step-length", "1.5", "--froude", "0.01"], "choose a larger Froude number"),
        ("gsn", ["--model", "realistic", "--dt", "1"], "dt must lie in (0, 0.01]"),
        ("gsn", ["--model", "realistic", "--slope", "0.01"], "--slope applies to the simple and passive"),
        ("passive_retraction", ["--stiffness", "nan"], "stiffnesses must be finite numbers"),
        ("passive_retraction", ["--stiffness", "-1"], "hip_stiffness must lie in"),
        ("passive_retraction", ["--seed", "-1"], "seed must be at least 0"),
        ("passive_retraction", ["--roughness-mm", "inf"], "roughness must be finite"),
        ("passive_retraction", ["--damping", "nan"], "damping must be finite"),
        ("passive_retraction", ["--model", "realistic", "--damping", "-1"], "hip_damping must be >= 0"),
        ("passive_retraction", ["--steps", "2"], "steps must be at least 3"),
        ("optimize", ["--start", "retraction_speed=nan"], "must be a finite number"),
        ("optimize", ["--bounds", "retraction_speed=-inf:0"], "must be finite"),
        ("optimize", ["--start", "retraction_speed=5"], "outside its bounds"),
        ("optimize", ["--compare-sweep", "-3"], "compare-sweep must be at least 0"),
        ("optimize", ["--margin", "nan"], "margin must be finite"),
        ("optimize", ["--set", "froude=nan"], "froude must lie in"),
        ("rejection", ["--trials", "100000000"], "the limit is 1 GiB"),
        ("rejection", ["--bootstrap", "10000000", "--trials", "200"], "the limit is 1 GiB"),
        ("rejection", ["--model", "realistic", "--dt", "1"], "dt must lie in"),
        ("experiments", ["retraction", "--steps", "0"], "steps must be at least 1"),
        ("experiments", ["response", "--trials", "100000000"], "trials must be at most 10000"),
    ],
)
def test_absurd_numbers_exit_2_with_one_line(name, argv, message, tmp_path):
    extra = ([] if name == "optimize" else ["--out", str(tmp_path)]) + (
        ["--no-figures"] if name in ("gsn", "passive_retraction", "rejection") else []
    )
    line = refused(MAINS[name], [*argv, *extra])
    assert message in line


def test_the_trial_limit_is_told_before_any_work():
    import time

    start = time.perf_counter()
    refused(rejection_main, ["--trials", "100000000", "--no-figures"])
    assert time.perf_counter() - start < 1.0


# --------------------------------------------------------------------------- strict JSON
def test_json_has_no_nan():
    text = io.StringIO()
    cli.dump_json({"a": math.nan, "b": [math.inf, 1.0, np.float64("nan")], "c": np.array([1.0, np.nan])}, text)
    assert json.loads(text.getvalue(), parse_constant=_refuse) == {"a": None, "b": [None, 1.0, None], "c": [1.0, None]}


def _refuse(name):
    raise ValueError(f"not strict JSON: {name}")


def test_the_realistic_passive_retraction_row_has_no_nan_frequency(monkeypatch):
    from symbolic.realistic_walker import GaitDesignFailed

    def no_gait(*args):
        raise GaitDesignFailed("no convergence")

    monkeypatch.setattr(passive_retraction, "_spring_walker", no_gait)
    row = passive_retraction.analyse_stiffness(12.0, model="realistic")
    assert row.natural_frequency is None and row.reason == "no convergence"
    text = io.StringIO()
    cli.dump_json(row.__dict__, text)
    assert json.loads(text.getvalue(), parse_constant=_refuse)["natural_frequency"] is None


def test_passive_retraction_json_is_strict():
    code, out, err = call(passive_retraction.main, ["--stiffness", "0.2", "--steps", "5", "--no-figures", "--json"])
    assert code == 0, err
    row = json.loads(out, parse_constant=_refuse)["rows"][0]
    assert row["natural_frequency"] == pytest.approx(math.sqrt(1.2))


# --------------------------------------------------------------------------- smaller cases
def test_the_passive_table_without_a_gait_prints():
    code, out, err = call(gsn_main, ["--model", "passive", "--slope", "0.45", "--no-figures"])
    assert code == 0, err
    assert "no gait found" in out


def test_negative_values_in_exponent_form_are_values():
    args = commands.gsn_parser().parse_args(
        commands.join_negative_values(["--push-off-gain", "-5e-1", "--speeds", "-1:0.3:0.1"])
    )
    assert args.push_off_gain == -0.5 and args.speeds[0] == -1.0
    args = optimize.build_parser().parse_args(cli.join_negative_values(["--margin", "-.5"]))
    assert args.margin == -0.5
    assert cli.join_negative_values(["--json", "--speeds", "-0.5,0", "--no-figures", "--x", "-inf", "-1"]) == [
        "--json",
        "--speeds=-0.5,0",
        "--no-figures",
        "--x=-inf",
        "-1",
    ]


def test_help_shows_a_plain_percent_sign():
    code, out, _ = call(rejection_main, ["--help"])
    assert code == 0 and "97.5 % of its steps" in " ".join(out.split()) and "%%" not in out


def test_an_internal_error_is_one_line_with_exit_1():
    def bug(argv):
        return {}["missing"]

    code, _, err = call(lambda argv: cli.run("prog", bug, argv), [])
    assert code == 1 and err.count("\n") == 1 and "internal error KeyError" in err


def test_api_arguments_are_checked():
    from linsys.optimize import DesignError, optimize_design
    from symbolic.fixed_point import fixed_point
    from symbolic.multibody import Body, PlanarMultibody
    from symbolic.simple_walker import SimpleWalker

    walker = SimpleWalker()
    with pytest.raises(ValueError, match="max_iterations"):
        fixed_point(walker, max_iterations=-1)
    with pytest.raises(ValueError, match="guess"):
        fixed_point(walker, [math.nan, 0.0])
    with pytest.raises(ValueError, match="tol"):
        fixed_point(walker, tol=0.0)
    with pytest.raises(DesignError, match="max_iterations"):
        optimize_design(max_iterations=-1)
    with pytest.raises(ValueError, match="gravity"):
        PlanarMultibody([Body("body", 1.0, 0.1, 0.5, 0.25)], gravity=0.0)
    from symbolic.realistic_walker import RealisticWalker
    from symbolic.seven_link import RealisticWalkerParameters

    for gravity in (0.0, -9.81, math.nan):
        with pytest.raises(ValueError, match="gravity must be a positive finite number"):
            RealisticWalker(RealisticWalkerParameters(gravity=gravity))


def test_end_to_end_exit_codes_without_a_traceback():
    """A few cases through a fresh interpreter, as a user meets them."""
    for argv, code in (
        (["linsys.gsn", "--speeds=-0.3", "--froude", "5", "--json"], 2),
        (["linsys.gsn", "--speeds", "abc"], 2),
        (["linsys.rejection", "--trials", "100000000"], 2),
    ):
        done = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=120)
        assert done.returncode == code, done.stderr
        assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr and done.stdout == ""


# --------------------------------------------------------------------------- properties
PARSERS = {
    "gsn": commands.gsn_parser,
    "rejection": rejection.build_parser,
    "figures": figures.build_parser,
    "reproduce": reproduce.build_parser,
    "optimize": optimize.build_parser,
    "passive_retraction": passive_retraction.build_parser,
    "experiments": experiments.build_parser,
}


def _options(parser):
    names = []
    for action in parser._actions:
        names += [o for o in action.option_strings if o.startswith("--") and o != "--help"]
    return names


VALUES = st.one_of(
    st.sampled_from(
        [
            "nan",
            "-nan",
            "inf",
            "-inf",
            "1e308",
            "-1e308",
            "1e-300",
            "0",
            "-0",
            "-1",
            "1",
            "0.5",
            "-5e-1",
            "1e9",
            "100000000",
            "-1:0.3:1e-12",
            "-1:0.3:0.1",
            "0:-1:0.1",
            "1:2:0",
            "a:b:c",
            "",
            ",",
            "1,,2",
            "simple",
            "realistic",
            "passive",
            "spring",
            "floor_height:0",
            "step_time:-1",
            "retraction_speed=nan",
            "x=1",
            "retraction_speed=-1:0",
            "tcp://",
            "levels",
            "--json",
        ]
    ),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**12), max_value=10**12).map(str),
    st.text(max_size=12),
)


@st.composite
def command_lines(draw, name):
    parser = PARSERS[name]()
    options = _options(parser)
    argv = ["retraction" if draw(st.booleans()) else "response"] if name == "experiments" else []
    if name == "experiments":
        options = _options(parser._subparsers._group_actions[0].choices[argv[0]])
    for _ in range(draw(st.integers(0, 5))):
        argv.append(draw(st.sampled_from(options)))
        if draw(st.integers(0, 4)):
            argv.append(draw(VALUES))
    return argv


@pytest.mark.parametrize("name", sorted(PARSERS))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_command_line_parses_or_is_refused_in_one_line(name, data):
    argv = data.draw(command_lines(name))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            args = PARSERS[name]().parse_args(cli.join_negative_values(argv))
        except SystemExit as exc:
            assert exc.code == 2, (argv, err.getvalue())
            assert err.getvalue().count("\n") == 1 and ": error: " in err.getvalue(), (argv, err.getvalue())
            return
    for value in vars(args).values():  # what parses is finite: no NaN or infinity gets through
        if isinstance(value, float):
            assert math.isfinite(value), (argv, args)
        if isinstance(value, np.ndarray):
            assert np.all(np.isfinite(value)) and 0 < value.size <= commands.MAX_SPEEDS, (argv, args)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=30))
def test_speeds_parse_to_a_bounded_finite_grid_or_a_typed_error(text):
    import argparse

    try:
        speeds = commands.parse_speeds(text)
    except argparse.ArgumentTypeError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert 0 < speeds.size <= commands.MAX_SPEEDS and np.all(np.abs(speeds) <= commands.MAX_ABS_SPEED)


NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10, 10),
    st.sampled_from([0.54, 0.16, 0.3, -0.3, 0.009, 1.0]),
)


@settings(max_examples=40, deadline=None)
@given(step_length=NUMBERS, froude=NUMBERS, slope=NUMBERS, leg_length=NUMBERS, speed=NUMBERS, gain=NUMBERS)
def test_simple_walker_parameters_give_a_walker_or_a_value_error(step_length, froude, slope, leg_length, speed, gain):
    from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters

    try:
        walker = SimpleWalker(
            SimpleWalkerParameters(
                retraction_speed=speed,
                step_length=step_length,
                froude=froude,
                slope=slope,
                leg_length=leg_length,
                push_off_gain=gain,
            )
        )
    except ValueError as exc:
        assert str(exc)
        return
    assert np.all(np.isfinite(walker.nominal_state)) and walker.nominal.step_time > 0


@settings(max_examples=40, deadline=None)
@given(slope=NUMBERS, leg_length=NUMBERS, stiffness=NUMBERS, damping=NUMBERS, dt=NUMBERS)
def test_other_parameter_types_check_their_ranges(slope, leg_length, stiffness, damping, dt):
    from symbolic.realistic_walker import RealisticSetup
    from symbolic.simple_walker import PassiveWalkerParameters
    from symbolic.spring_swing_walker import SpringSwingParameters

    for make in (
        lambda: PassiveWalkerParameters(slope=slope, leg_length=leg_length),
        lambda: SpringSwingParameters(hip_stiffness=stiffness),
        lambda: RealisticSetup(hip_stiffness=stiffness, hip_damping=damping, dt=dt),
    ):
        try:
            make()
        except ValueError as exc:
            assert str(exc)


_WALKERS = {}


def _walker(name="simple"):
    from symbolic.simple_walker import PassiveWalker, SimpleWalker

    if name not in _WALKERS:
        _WALKERS[name] = SimpleWalker() if name == "simple" else PassiveWalker()
    return _WALKERS[name]


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(["simple", "passive"]), theta=NUMBERS, rate=NUMBERS, height=NUMBERS)
def test_a_step_from_any_state_is_a_step_a_fall_or_a_value_error(name, theta, rate, height):
    from symbolic.walker import Fall, Step

    try:
        result = _walker(name).step([theta, rate], floor_height=height)
    except ValueError as exc:
        assert not (math.isfinite(theta) and math.isfinite(rate) and math.isfinite(height)), exc
        return
    assert isinstance(result, (Step, Fall))
    if isinstance(result, Step):
        assert np.all(np.isfinite(result.next_state)) and result.step_time > 0


@settings(max_examples=25, deadline=None)
@given(theta=st.floats(-2, 2), rate=st.floats(-3, 3), iterations=st.integers(-3, 3))
def test_a_fixed_point_search_gives_a_gait_or_a_typed_error(theta, rate, iterations):
    from symbolic.fixed_point import FixedPoint, FixedPointNotFound, fixed_point

    try:
        fp = fixed_point(_walker(), [theta, rate], max_iterations=iterations)
    except FixedPointNotFound as exc:
        assert exc.reason
        return
    except ValueError as exc:
        assert iterations < 0, exc
        return
    assert isinstance(fp, FixedPoint) and np.all(np.isfinite(fp.state))


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=200) | st.text(max_size=80).map(str.encode))
def test_a_task_file_of_any_content_is_a_result_or_recomputed(tmp_path_factory, content):
    from linsys.execution import ResultStore, task_key

    store = ResultStore(tmp_path_factory.mktemp("store"))
    key = task_key("any", 1)
    store.path(key).write_bytes(content)
    with contextlib.redirect_stderr(io.StringIO()):
        assert store.load(key) is None


@settings(max_examples=100, deadline=None)
@given(
    st.recursive(
        st.floats(allow_nan=True, allow_infinity=True) | st.integers() | st.none() | st.text(max_size=5),
        lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=4), children, max_size=4),
        max_leaves=20,
    )
)
def test_every_json_output_is_strict(value):
    text = io.StringIO()
    cli.dump_json(value, text)
    json.loads(text.getvalue(), parse_constant=_refuse)


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=40))
def test_optimize_values_parse_or_give_a_design_error(text):
    from linsys.optimize import DesignError, _parse_values

    try:
        values = _parse_values(text)
    except DesignError as exc:
        assert "\n" not in str(exc)
        return
    assert all(isinstance(v, float) for v in values.values())


@pytest.mark.parametrize("name", ["gsn", "rejection", "figures", "reproduce", "passive_retraction", "experiments"])
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_any_command_line_with_an_unwritable_out_is_refused_in_one_line(name, data, tmp_path):
    """The whole command, in-process: with ``--out`` a file, every command refuses before any work,
    whatever else the command line holds (the checks after parsing included)."""
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    argv = [a for a in data.draw(command_lines(name)) if a not in ("--no-figures", "--out")]
    code, _, err = call(MAINS[name], [*cli.join_negative_values(argv), "--out", str(a_file)])
    lines = [ln for ln in err.splitlines() if not ln.startswith("warning:")]
    assert code == 2 and len(lines) == 1 and ": error: " in lines[0], (argv, err)


# --------------------------------------------------------------------------- one source of ranges
def _dataclass_error(make) -> str:
    with pytest.raises(ValueError) as refused_:
        make()
    return str(refused_.value)


@pytest.mark.parametrize(
    "name, argv, make",
    [
        ("gsn", ["--step-length", "2.5"], lambda: SimpleWalkerParameters(step_length=2.5)),
        ("gsn", ["--model", "realistic", "--step-length", "1.7"], lambda: RealisticSetup(step_length=1.7)),
        ("rejection", ["--model", "realistic", "--step-length", "1.6"], lambda: RealisticSetup(step_length=1.6)),
        ("rejection", ["--step-length", "2"], lambda: SimpleWalkerParameters(step_length=2.0)),
        ("gsn", ["--slope", "0.7"], lambda: SimpleWalkerParameters(slope=0.7)),
        ("gsn", ["--model", "passive", "--slope", "0.7"], lambda: PassiveWalkerParameters(slope=0.7)),
        ("gsn", ["--froude", "-1"], lambda: SimpleWalkerParameters(froude=-1.0)),
        ("gsn", ["--model", "realistic", "--froude", "0"], lambda: RealisticSetup(froude=0.0)),
        ("gsn", ["--leg-length", "0"], lambda: SimpleWalkerParameters(leg_length=0.0)),
        ("gsn", ["--model", "realistic", "--dt", "0.5"], lambda: RealisticSetup(dt=0.5)),
        (
            "gsn",
            ["--model", "realistic", "--control", "hip_gains=-1,2"],
            lambda: RealisticSetup(control={"hip_gains": (-1.0, 2.0)}),
        ),
        (
            "rejection",
            ["--model", "realistic", "--control", "knee_gain=3"],
            lambda: RealisticSetup(control={"knee_gain": 3.0}),
        ),
        (
            "rejection",
            ["--model", "realistic", "--control", "extra_knot=0.9,0.5"],
            lambda: RealisticSetup(control={"extra_knot": (0.9, 0.5)}),
        ),
    ],
)
def test_a_range_is_the_models_and_the_command_shows_its_error(name, argv, make, tmp_path):
    message = _dataclass_error(make)
    line = refused(MAINS[name], [*argv, "--out", str(tmp_path), "--no-figures"])
    assert message in line


@pytest.mark.parametrize("name", ["gsn", "rejection", "validate_gsn"])
def test_control_changes_belong_to_the_realistic_model(name, tmp_path):
    from linsys import validate_gsn

    main = {**MAINS, "validate_gsn": validate_gsn.main}[name]
    line = refused(main, ["--control", "hip_gains=300,15", "--out", str(tmp_path)])
    assert "--control applies to the realistic model only" in line


@pytest.mark.parametrize("text", ["hip_gains", "=3", "hip_gains=a,b", "hip_gains=nan,1", "push_off_range=inf"])
def test_a_control_change_that_is_not_field_equals_numbers_is_refused(text, tmp_path):
    line = refused(MAINS["gsn"], ["--model", "realistic", "--control", text, "--out", str(tmp_path)])
    assert "FIELD=VALUE" in line and repr(text) in line


def test_the_step_lengths_the_models_take_differ_and_the_commands_follow_them():
    # 1.6 leg lengths: a simple walker's step, not a realistic walker's
    SimpleWalkerParameters(step_length=1.6)
    assert "(0, 1.5)" in _dataclass_error(lambda: RealisticSetup(step_length=1.6))
