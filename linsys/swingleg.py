"""``swingleg SUBCOMMAND [OPTIONS]``: every command of the project under one name.

A subcommand runs the ``main`` of its ``python -m`` module with the rest of the
arguments, so its options, output, JSON and exit codes are that module's; ``swingleg
SUBCOMMAND --help`` shows them and an example.  Bad input (an unknown subcommand)
exits 2 with one line naming it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Callable

from linsys import cli


def _gsn(argv):
    from linsys.gsn import main

    return main(argv)


def _rejection(argv):
    from linsys.rejection import main

    return main(argv)


def _optimize(argv):
    from linsys.optimize import main

    return main(argv)


def _figures(argv):
    from linsys.figures import main

    return main(argv)


def _reproduce(argv):
    from linsys.reproduce import main

    return main(argv)


def _passive_retraction(argv):
    from linsys.passive_retraction import main

    return main(argv)


def _mode_structure(argv):
    from linsys.mode_structure import main

    return main(argv)


def _basin_boundary(argv):
    from linsys.basin_boundary import main

    return main(argv)


def _controller_study(argv):
    from linsys.controller_study import main

    return main(argv)


def _validate_gsn(argv):
    from linsys.validate_gsn import main

    return main(argv)


def _animation(argv):
    from linsys.animation import main

    return main(argv)


def _export_fmu(argv):
    from fmu.export import main

    return main(argv)


def _prototype(argv):
    from fmu.experiments import main

    return main(argv)


@dataclass(frozen=True)
class Subcommand:
    run: Callable[[list], int]
    module: str  #: the ``python -m`` entry point it runs
    summary: str
    example: str


SUBCOMMANDS = {
    "gsn": Subcommand(
        _gsn,
        "linsys.gsn",
        "sweep a walker over retraction speeds: Floquet multipliers, stable range, 1/GSN",
        "swingleg gsn --speeds=-0.6:0.1:0.1 --no-figures --json",
    ),
    "rejection": Subcommand(
        _rejection,
        "linsys.rejection",
        "actual disturbance rejection on random floors against 1/GSN (Fig. 19)",
        "swingleg rejection --speeds=-0.3 --trials 2 --steps 5 --out /tmp/rejection --json",
    ),
    "optimize": Subcommand(
        _optimize,
        "linsys.optimize",
        "maximize 1/GSN over design parameters with exact gradients",
        "swingleg optimize --parameters retraction_speed,push_off_gain --json",
    ),
    "figures": Subcommand(
        _figures,
        "linsys.figures",
        "the paper's figures of the simulation models (Figs. 7 to 11, 14 to 19)",
        "swingleg figures --quick --model simple --out figures/ --workers 0",
    ),
    "reproduce": Subcommand(
        _reproduce,
        "linsys.reproduce",
        "every figure and the report against the paper's numbers",
        "swingleg reproduce --quick --out reproduction/",
    ),
    "passive-retraction": Subcommand(
        _passive_retraction,
        "linsys.passive_retraction",
        "the swing leg on a hip spring against the prescribed trajectory",
        "swingleg passive-retraction --stiffness 0.1,0.3 --steps 5 --no-figures --json",
    ),
    "mode-structure": Subcommand(
        _mode_structure,
        "linsys.mode_structure",
        "eigenmodes by state, rank and column sensitivities of the step-to-step map",
        "swingleg mode-structure --speeds=-0.3,0.0 --json",
    ),
    "basin-boundary": Subcommand(
        _basin_boundary,
        "linsys.basin_boundary",
        "the saddle gaits on the edge of a gait's basin, and the fold that ends its stable range",
        "swingleg basin-boundary --model simple --speeds=0.1,0.12 --sides up",
    ),
    "controller-study": Subcommand(
        _controller_study,
        "linsys.controller_study",
        "a space-filling design over the realistic walker's unstated controller choices",
        "swingleg controller-study --candidates 4 --out study/",
    ),
    "validate-gsn": Subcommand(
        _validate_gsn,
        "linsys.validate_gsn",
        "the GSN and the calibrated norm against the actual rejection",
        "swingleg validate-gsn --search 0 --trials 20 --out validation/",
    ),
    "animation": Subcommand(
        _animation,
        "linsys.animation",
        "an animation of the realistic walker's gait (GIF or MP4)",
        "swingleg animation --steps 1 --out walk.gif",
    ),
    "export-fmu": Subcommand(
        _export_fmu,
        "fmu.export",
        "Meta's drives, controller and mechanics as FMUs, and the SSP system of the virtual Meta",
        "swingleg export-fmu --system build/ --with-mechanics",
    ),
    "prototype": Subcommand(
        _prototype,
        "fmu.experiments",
        "the virtual prototype's experiments (Figs. 6, 15 and 18) in co-simulation",
        "swingleg prototype retraction --speeds=-0.5 --steps 20 --out prototype/ --json",
    ),
}


def _help() -> str:
    width = max(map(len, SUBCOMMANDS))
    rows = "\n".join(f"  {name:<{width}}  {c.summary}" for name, c in SUBCOMMANDS.items())
    examples = "\n".join(f"  {c.example}" for c in SUBCOMMANDS.values())
    return (
        "usage: swingleg SUBCOMMAND [OPTIONS]   (swingleg SUBCOMMAND --help for its options)\n\n"
        "Hobbelen & Wisse 2008, swing-leg retraction, made rerunnable.\n\n"
        f"subcommands:\n{rows}\n\n"
        f"each is its python -m module (python -m linsys.gsn is swingleg gsn); examples:\n{examples}\n"
    )


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        sys.stdout.write(_help())
        return cli.EXIT_OK if argv else cli.EXIT_BAD_INPUT
    if argv[0] == "--version":
        from symbolic.version import __version__

        print(f"swingleg {__version__}")
        return cli.EXIT_OK
    name, rest = argv[0], argv[1:]
    command = SUBCOMMANDS.get(name)
    if command is None:
        return cli.fail("swingleg", f"unknown subcommand {name!r}; choose from {', '.join(SUBCOMMANDS)}", 2)
    asks_help = any(a in ("-h", "--help") for a in rest)
    try:
        with cli.program_name(f"swingleg {name}"):
            return command.run(rest)
    except SystemExit as exc:
        if asks_help and exc.code in (0, None):
            print(f"\nexample:\n  {command.example}")
        raise


if __name__ == "__main__":
    sys.exit(main())
