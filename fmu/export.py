"""``python -m fmu.export``: Meta's FMUs and its SSP system for external FMI tools.

    python -m fmu.export --out DIR                 the drives' MetaHardware.fmu (fmu.writer)
    python -m fmu.export --controller FILE.fmu     the controller's FMU (fmu.controller_fmu)
    python -m fmu.export --mechanics FILE.fmu      the seven-link mechanics' FMU (fmu.mechanics_fmu)
    python -m fmu.export --system DIR [--with-mechanics]   the SSP archive (fmu.ssp)

The writer's public names are here too (``from fmu.export import build_fmu``), so that a user
of the drives' FMU needs one module.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hardware.parameters import MetaHardware
from linsys.cli import BadInput, Parser, check_out_file, check_out_folder, run

from .controller_fmu import build_controller_fmu, default_control, from_values, parameter_values
from .mechanics_fmu import build_mechanics_fmu
from .ssp import write_system
from .writer import VERSIONS, FmuSpec, base_unit, build_fmu, fmu_guid, spec_guid, write_fmu

__all__ = ["FmuSpec", "base_unit", "build_fmu", "fmu_guid", "main", "spec_guid", "write_fmu"]


def _assignment(text: str):
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"--set needs NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--set {name}: the value must be a number, got {value!r}") from None


PROG = "python -m fmu.export"


def main(argv=None) -> int:
    """The command line; bad input exits 2 with one line naming the value (:mod:`linsys.cli`)."""
    return run(PROG, _main, argv)


def _main(argv) -> int:
    p = Parser(
        prog=PROG,
        description="Build Meta's drives (--out), its controller (--controller), the seven-link mechanics "
        "(--mechanics) or the SSP system of them (--system, with --with-mechanics the whole virtual Meta) as FMI "
        "co-simulation FMUs for external tools.",
    )
    p.add_argument("--out", type=Path, help="folder for the drives' MetaHardware.fmu")
    p.add_argument("--controller", type=Path, metavar="FILE.fmu", help="the controller's FMU, to this file")
    p.add_argument(
        "--system",
        type=Path,
        metavar="DIR",
        help="folder for MetaSystem.ssp: both FMUs (FMI 2.0) and their connections",
    )
    p.add_argument(
        "--mechanics",
        type=Path,
        metavar="FILE.fmu",
        help="the seven-link mechanics' FMU (FMI 2.0), starting at the designed gait's fixed point, to this file",
    )
    p.add_argument(
        "--with-mechanics",
        action="store_true",
        help="with --system: the mechanics' FMU in the archive too, connected (the whole virtual Meta)",
    )
    p.add_argument("--fmi-version", choices=tuple(VERSIONS), default="2.0", help="FMI version of the FMUs (2.0)")
    p.add_argument(
        "--set",
        type=_assignment,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="change a parameter's start value, e.g. --set ankle.stiffness=25 or --set control.push_off_torque=3.2 "
        "(names as in the model descriptions; a hardware name sets the drives and the controller's knowledge of them)",
    )
    args = p.parse_args(argv)
    if args.out is None and args.controller is None and args.system is None and args.mechanics is None:
        p.error("give --out DIR, --controller FILE.fmu, --mechanics FILE.fmu or --system DIR")
    if args.with_mechanics and args.system is None:
        p.error("--with-mechanics goes with --system DIR")
    if args.mechanics is not None and args.fmi_version != "2.0":
        p.error("--mechanics: the mechanics' FMU is FMI 2.0 only")
    if args.out is not None:
        check_out_folder(args.out)
    if args.controller is not None:
        check_out_file(args.controller, "--controller")
    if args.system is not None:
        check_out_folder(args.system, "--system")
    if args.mechanics is not None:
        check_out_file(args.mechanics, "--mechanics")
    try:
        values = dict(args.set)
        hardware_names = set(MetaHardware().flat())
        paths = []
        if args.controller is None and args.system is None:
            hardware = MetaHardware.from_flat(values)
        else:
            known = set(parameter_values(default_control()))
            unknown = sorted(set(values) - hardware_names - known)
            if unknown:
                raise ValueError(f"unknown hardware parameter(s) or controller parameter(s) {unknown}")
            hardware = MetaHardware.from_flat({k: v for k, v in values.items() if k in hardware_names})
            control, _, controller = from_values({k: v for k, v in values.items() if k in known}, default_control())
        if args.out is not None:
            paths.append(build_fmu(args.out, hardware, args.fmi_version))
        if args.controller is not None:
            paths.append(build_controller_fmu(args.controller, control, hardware, controller, args.fmi_version))
        if args.system is not None:
            paths.append(write_system(args.system, control, hardware, controller, mechanics=args.with_mechanics))
        if args.mechanics is not None:
            paths.append(build_mechanics_fmu(args.mechanics, hardware=hardware))
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
