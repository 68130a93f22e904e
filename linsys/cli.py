"""What every command line does with bad input and with failures.

Exit codes, the same for every command (``docs/bad_input.md`` lists the cases):

* 0: success;
* 2: bad input or an impossible request (a value out of range, a gait that does not
  exist, an ``--out`` that cannot be written): one line ``PROG: error: ...`` naming the
  value and what is allowed;
* 1: a failure of the machinery (a scheduler that does not answer or goes away, Ctrl-C,
  memory, a bug): one line ``PROG: error: ...`` saying what happened and what was saved.

Never a traceback: set ``SWINGLEG_TRACEBACK=1`` to see one when reporting a bug.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import sys
from pathlib import Path

import numpy as np

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2

#: the name a command is called by, when not its ``python -m`` one (``swingleg gsn``)
_program_name: str | None = None


@contextlib.contextmanager
def program_name(name: str):
    """Within: every :class:`Parser` and :func:`run` call themselves ``name``, so that
    usage lines and error lines show how the command was called."""
    global _program_name
    previous, _program_name = _program_name, name
    try:
        yield
    finally:
        _program_name = previous


class BadInput(ValueError):
    """Bad input or an impossible request: the command exits with 2 and this one line."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``PROG: error: ...``), exit 2."""

    def __init__(self, *args, **kwargs):
        if _program_name is not None:
            kwargs["prog"] = _program_name
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {_one_line(message)} (see --help)\n")


def _one_line(message) -> str:
    return " ".join(str(message).split()) or "no message"


def fail(prog: str, message, code: int) -> int:
    print(f"{prog}: error: {_one_line(message)}", file=sys.stderr)
    return code


def run(prog: str, body, argv=None) -> int:
    """``body(argv)`` with every failure turned into one line on stderr and its exit code."""
    prog = _program_name or prog
    from .execution import RunInterrupted, SchedulerLost, SchedulerUnreachable

    if os.environ.get("SWINGLEG_TRACEBACK"):
        return body(argv)
    # the Dask client logs its own tracebacks when a scheduler goes away; the one line says it
    from . import execution

    execution.QUIET_DASK = True
    try:
        return body(argv)
    except BadInput as exc:
        return fail(prog, exc, EXIT_BAD_INPUT)
    except (SchedulerUnreachable, SchedulerLost) as exc:
        return fail(prog, exc, EXIT_FAILURE)
    except RunInterrupted as exc:
        return fail(prog, exc, EXIT_FAILURE)
    except KeyboardInterrupt:
        return fail(prog, "interrupted before any result was saved", EXIT_FAILURE)
    except MemoryError:
        return fail(prog, "out of memory", EXIT_FAILURE)
    except BrokenPipeError:
        return EXIT_FAILURE
    except Exception as exc:  # a bug: still one line, and how to see more
        return fail(
            prog, f"internal error {type(exc).__name__}: {exc} (SWINGLEG_TRACEBACK=1 shows where)", EXIT_FAILURE
        )


def bad_input(exc) -> BadInput:
    """A parameter dataclass's ``ValueError`` (or a refused design) as bad input."""
    return BadInput(getattr(exc, "reason", None) or str(exc))


def check_out_folder(path, what: str = "--out") -> Path:
    """Make sure ``path`` is, or can become, a writable folder; before any work is done."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise BadInput(f"{what} {str(path)!r} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"{what} {str(path)!r} cannot be created: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise BadInput(f"{what} {str(path)!r} is not writable")
    return path


def check_out_file(path, what: str) -> Path:
    """Make sure a file can be written at ``path`` (its folder made if needed)."""
    path = Path(path)
    if path.is_dir():
        raise BadInput(f"{what} {str(path)!r} is a folder, not a file name")
    check_out_folder(path.parent if str(path.parent) else Path("."), f"the folder of {what}")
    if path.exists() and not os.access(path, os.W_OK):
        raise BadInput(f"{what} {str(path)!r} is not writable")
    return path


def strict(value):
    """``value`` with every non-finite float (NaN, infinity) replaced by ``None``, for strict JSON."""
    if isinstance(value, float) or type(value).__name__ in ("float32", "float64"):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    if hasattr(value, "tolist"):
        return strict(value.tolist())
    return value


def dump_json(value, stream=None, **options) -> None:
    """Strict JSON (no NaN, no Infinity: those are ``null``) and a newline."""
    stream = sys.stdout if stream is None else stream
    json.dump(strict(value), stream, allow_nan=False, **options)
    stream.write("\n")


#: a value that starts with '-' but is a number (or a START:STOP:STEP of one), not an option
_NEGATIVE = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


def join_negative_values(argv):
    """``--speeds -1:0.3:0.1`` -> ``--speeds=-1:0.3:0.1``, for every ``--option``: argparse
    reads a leading '-' as an option unless the value looks like a plain integer or decimal."""
    argv, out, i = list(argv), [], 0
    while i < len(argv):
        arg = argv[i]
        if arg.startswith("--") and "=" not in arg and i + 1 < len(argv) and _NEGATIVE.match(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
        else:
            out.append(arg)
            i += 1
    return out


#: most speeds one sweep takes: more would take days (a realistic speed costs about a second)
MAX_SPEEDS = 10_000
#: the largest normalized retraction speed a sweep takes: eq. (1)'s speeds of real gaits lie within
#: +-1.5; far beyond, the swing-leg line leaves any reach of the leg
MAX_ABS_SPEED = 1e3


def parse_speeds(text: str) -> np.ndarray:
    """``START:STOP:STEP`` (STOP included) or a comma list of normalized retraction speeds."""
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if step <= 0 or stop < start:
                raise argparse.ArgumentTypeError(f"speeds {text!r}: need START <= STOP and STEP > 0 in START:STOP:STEP")
            count = math.floor((stop - start) / step + 1e-9) + 1 if math.isfinite((stop - start) / step) else math.inf
            if not count <= MAX_SPEEDS:
                raise argparse.ArgumentTypeError(
                    f"speeds {text!r} give {count:.3g} speeds; at most {MAX_SPEEDS} are allowed"
                )
            values = start + step * np.arange(int(count))
        else:
            values = np.array([float(p) for p in text.split(",") if p.strip()])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"cannot read speeds {text!r}: give START:STOP:STEP (e.g. -1:0.3:0.02) or a comma list"
        ) from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"speeds {text!r} must be finite numbers")
    if np.max(np.abs(values)) > MAX_ABS_SPEED:
        raise argparse.ArgumentTypeError(
            f"speeds {text!r}: a normalized retraction speed must lie within "
            f"+-{MAX_ABS_SPEED:g} (the paper's lie within +-1.5)"
        )
    if values.size > MAX_SPEEDS:
        raise argparse.ArgumentTypeError(f"speeds {text!r} give {values.size} speeds; at most {MAX_SPEEDS} are allowed")
    # rounding strips the grid's float noise; it would overflow a speed near the float limit
    rounded = np.round(values, 12)
    return np.where(np.isfinite(rounded), rounded, values)


def finite(name, positive=False):
    """An argparse type: a finite number (and positive, if asked), named in its error."""

    def check(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        if positive and not value > 0:
            raise argparse.ArgumentTypeError(f"{name} must be positive, got {text}")
        return value

    return check


def positive(name):
    """An argparse type: a finite positive number, named in its error."""
    return finite(name, positive=True)


# A model parameter's range is its parameter dataclass's (SimpleWalkerParameters,
# RealisticSetup, ...), the one place that states it: the command lines read numbers and show
# the dataclass's error, as one line with exit 2 (bad_input).


def step_length(text):
    """An argparse type: a nominal step length [leg lengths], a finite number; its range is
    the model's (simple (0, 2), realistic (0, 1.5)), checked by the model's parameters."""
    return finite("step length")(text)


def slope(text):
    """An argparse type: a floor slope [rad], a finite number; its range is the model's."""
    return finite("slope")(text)


def model_parameter(parameters, field_name: str, label: str | None = None):
    """An argparse type: a number for ``field_name`` of the dataclass ``parameters``, checked
    there (its ``__post_init__``) with the other fields at their defaults."""
    read = finite(label or field_name)

    def check(text):
        value = read(text)
        try:
            parameters(**{field_name: value})
        except ValueError as exc:
            raise argparse.ArgumentTypeError(getattr(exc, "reason", None) or str(exc)) from None
        return value

    return check


def whole(name, minimum=1, maximum=None):
    """An argparse type: a whole number in [minimum, maximum], named in its error."""

    def check(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be at least {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"{name} must be at most {maximum}, got {value}")
        return value

    return check


def add_time_step_option(p: argparse.ArgumentParser):
    """``--dt``: the realistic model's integration time step."""
    from symbolic.realistic_walker import RealisticSetup

    p.add_argument(
        "--dt",
        type=model_parameter(RealisticSetup, "dt"),
        default=RealisticSetup.dt,
        help=f"realistic model: integration time step [s] ({RealisticSetup.dt:g}; events are located "
        "to 1e-12 s whatever it is)",
    )


def add_execution_options(p: argparse.ArgumentParser, default_workers: str):
    """``--workers`` and ``--scheduler``: where the work runs."""
    g = p.add_argument_group("where the work runs (results are identical everywhere)")
    g.add_argument(
        "--workers",
        type=whole("workers", 0, 1024),
        default=None,
        help=f"local Dask cluster of N worker processes; 0 runs in this process ({default_workers})",
    )
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of an existing Dask scheduler, e.g. tcp://10.0.0.5:8786",
    )


def prepare_workers(argv, preload: tuple) -> None:
    """Where ``argv`` asks for a local cluster (``--workers N``, N >= 1, no ``--scheduler``),
    start the server its workers will be forked from, importing ``preload``, before the command
    loads its own modules (python-control, CasADi, SciPy: about 2 s, then as long again in each
    worker). Options it cannot read are left to the command's parser to refuse."""
    reader = argparse.ArgumentParser(add_help=False, exit_on_error=False)
    add_execution_options(reader, "")
    try:
        known, _ = reader.parse_known_args(sys.argv[1:] if argv is None else list(argv))
    except (argparse.ArgumentError, SystemExit):
        return
    if known.workers and known.scheduler is None:
        from .execution import start_worker_server

        start_worker_server(preload)


def make_runner(args, progress: bool, auto_workers: int | None = None):
    """The Runner the options ask for; ``auto_workers`` when neither option is given."""
    from .execution import Runner

    workers = args.workers if args.workers is not None else auto_workers
    runner = Runner(scheduler=args.scheduler, workers=workers or None, progress=progress)
    # an address that does not answer is told at once, not after the work before the first map
    return runner.connect() if args.scheduler else runner


def add_push_off_options(p):
    """``--push-off-gain`` and ``--push-off-maximum``: the push-off policy."""
    p.add_argument(
        "--push-off-gain",
        type=finite("push-off gain"),
        default=0.0,
        help="state-dependent push-off: energy per unit of kinetic-energy deficit after heel strike "
        "(0: the paper's constant push-off)",
    )
    p.add_argument(
        "--push-off-maximum",
        type=positive("push-off maximum"),
        default=None,
        help="largest push-off energy (M g l for simple, J for realistic; default: no limit)",
    )


# -- the options the commands share, each defined once --------------------------------------
def add_model_option(p: argparse.ArgumentParser, choices, help_text: str | None = None):
    """``--model``: one of ``choices``, the first the default."""
    p.add_argument(
        "--model", choices=tuple(choices), default=choices[0], help=help_text or f"walker model (default: {choices[0]})"
    )


def add_speeds_option(p: argparse.ArgumentParser, defaults):
    """``--speeds``: normalized retraction speeds; ``defaults`` a text (parsed as the default) or
    ``{model: text}`` (default None: each model's own)."""
    per_model = isinstance(defaults, dict)
    shown = ", ".join(f"{m} {s}" for m, s in defaults.items()) if per_model else defaults
    p.add_argument(
        "--speeds",
        type=parse_speeds,
        default=None if per_model else parse_speeds(defaults),
        help=f"normalized retraction speeds, START:STOP:STEP or a comma list (default {shown})",
    )


def add_friction_option(p):
    """``--friction MU``: the realistic walker's Coulomb friction at the feet (rigid without it)."""
    p.add_argument(
        "--friction",
        type=positive("friction"),
        default=None,
        metavar="MU",
        help="realistic model: the feet's Coulomb friction coefficient on the floor (default: rigid "
        "no-slip contact, the paper's)",
    )


def parse_control_change(text: str) -> tuple:
    """``FIELD=VALUE[,VALUE...]``: one change to the realistic controller
    (:class:`~symbolic.realistic_walker.RealisticControl`'s field, in its units)."""
    name, sep, values = text.partition("=")
    try:
        numbers = tuple(float(v) for v in values.split(","))
    except ValueError:
        numbers = None
    if not sep or not name or numbers is None or not all(math.isfinite(v) for v in numbers):
        raise argparse.ArgumentTypeError(
            f"a control change is FIELD=VALUE or FIELD=VALUE,VALUE with finite numbers, got {text!r}"
        )
    return name, numbers[0] if len(numbers) == 1 else numbers


def add_control_option(p):
    """``--control FIELD=VALUE ...``: changes to the realistic walker's controller."""
    p.add_argument(
        "--control",
        type=parse_control_change,
        nargs="+",
        default=None,
        metavar="FIELD=VALUE",
        help="realistic model: changes to the controller (RealisticControl's fields in SI units), e.g. "
        "hip_gains=211,18.8 extra_knot=0.401,0.616 push_off_range=0.402 (default: the default controller)",
    )


def realistic_control(args) -> tuple:
    """``--control``'s changes, checked (a BadInput naming a bad field or value); () without it."""
    from symbolic.realistic_walker import control_changes

    try:
        return control_changes(getattr(args, "control", None) or ())
    except ValueError as exc:
        raise bad_input(exc) from None


def check_realistic_options(args):
    """``--friction`` and ``--control`` belong to the realistic model (its parameters carry them
    by name)."""
    for option in ("friction", "control"):
        if getattr(args, option, None) is not None and args.model != "realistic":
            raise BadInput(f"--{option} applies to the realistic model only")


def add_gait_options(p: argparse.ArgumentParser):
    """``--step-length``, ``--froude`` and ``--leg-length``: the simple walkers' nominal gait."""
    p.add_argument("--step-length", type=step_length, default=0.54, help="nominal step length [leg lengths] (0.54)")
    p.add_argument("--froude", type=finite("Froude number"), default=0.16, help="nominal Froude number (0.16)")
    p.add_argument(
        "--leg-length",
        type=finite("leg length"),
        default=1.0,
        help="simple and passive models: leg length [m], converts floor heights to metres (1.0); "
        "the realistic model's is Table I's 0.62 m",
    )


def add_count_option(p: argparse.ArgumentParser, name: str, default, help_text: str, minimum=1, maximum=None):
    """``--NAME``: a whole number within [minimum, maximum]; ``default`` None means the model's own."""
    p.add_argument(f"--{name}", type=whole(name, minimum, maximum), default=default, help=help_text)


def add_output_options(p: argparse.ArgumentParser, out: Path, out_help: str, figures: str | None = None):
    """``--out`` (default ``out``), ``--no-figures`` (when ``figures`` says what it leaves out)
    and ``--json``."""
    p.add_argument("--out", type=Path, default=out, help=out_help)
    if figures is not None:
        p.add_argument("--no-figures", action="store_true", help=f"do not write {figures}")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
