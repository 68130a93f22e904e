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
import json
import math
import os
import re
import sys
from pathlib import Path

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


class BadInput(ValueError):
    """Bad input or an impossible request: the command exits with 2 and this one line."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``PROG: error: ...``), exit 2."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {_one_line(message)} (see --help)\n")


def _one_line(message) -> str:
    return " ".join(str(message).split()) or "no message"


def fail(prog: str, message, code: int) -> int:
    print(f"{prog}: error: {_one_line(message)}", file=sys.stderr)
    return code


def run(prog: str, body, argv=None) -> int:
    """``body(argv)`` with every failure turned into one line on stderr and its exit code."""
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
