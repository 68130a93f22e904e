"""Meta's drives as an FMI 2.0 co-simulation FMU: ``python -m fmu.export --out DIR``.

The FMU is generated from the CasADi derivation in :mod:`hardware.dynamics`: CasADi's code
generator writes the step function (RK4 over each call, inputs held), a generic FMI 2.0
wrapper (``fmu/c/fmi2_cosimulation.c``, no equations) stores the variables and calls it, and
``model_config.h`` gives the wrapper the sizes and start values.  The archive holds:

* ``modelDescription.xml``: every variable with its unit, description, start value,
  causality and variability (parameters are ``fixed``: set them before initialization);
* ``binaries/linux64/MetaHardware.so``, compiled here;
* ``sources/``: the generated and wrapper C, ``model_config.h`` and the FMI headers, listed
  in the model description, so tools on other platforms can compile it
  (``cc -shared -fPIC sources/*.c -Isources -lm``).

With ``--fmi-version 3.0`` the same derivation and core give an FMI 3.0 co-simulation FMU
(``binaries/x86_64-linux``, ``sources/buildDescription.xml``).
"""
from __future__ import annotations

import argparse
import hashlib
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import casadi as ca

from hardware.dynamics import INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS, STATE_NAMES, STATE_UNITS, \
    hardware_model
from hardware.parameters import PARAMETER_UNITS, MetaHardware
from symbolic.compiled import dense

MODEL_IDENTIFIER = "MetaHardware"
DESCRIPTION = ("Meta's hip and ankle drives (maxon RE 35, gearheads, cable drives, series elastic ankles), "
               "generated from the CasADi derivation in swingleg's hardware.dynamics")
#: longest time one call of the generated step function covers [s]; a communication step is split
MAX_STEP = 1e-3
C_SOURCES = Path(__file__).with_name("c")

DESCRIPTIONS = {
    "resistance": "terminal resistance", "inductance": "terminal inductance",
    "torque_constant": "torque constant (equal to the back-emf constant)", "rotor_inertia": "rotor inertia",
    "viscous_friction": "viscous friction at the motor", "coulomb_friction": "Coulomb friction at the motor",
    "gear_ratio": "planetary gearhead ratio", "cable_ratio": "cable-drive reduction",
    "efficiency": "gearhead efficiency", "gear_inertia": "gearhead inertia reflected to the motor",
    "stiffness": "coupling stiffness at the joint (cable or series elastic element)",
    "damping": "coupling damping at the joint", "voltage": "supply voltage", "current_limit": "amplifier current limit",
    "current": "motor current", "motor_angle": "motor shaft angle", "motor_speed": "motor shaft speed",
    "joint_angle": "joint angle from the mechanics", "joint_rate": "joint rate from the mechanics",
    "torque": "torque on the joint", "motor_current": "motor current (sensor)",
    "drive_angle": "motor angle over the total ratio (encoder, at the joint)",
    "drive_rate": "motor speed over the total ratio (at the joint)",
}


def _fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def _units() -> list:
    return sorted(set(PARAMETER_UNITS.values()) | set(STATE_UNITS) | set(INPUT_UNITS) | set(OUTPUT_UNITS) | {"s"})


def _describe(name: str) -> str:
    owner, _, last = name.rpartition(".")
    return f"{owner.replace('_', ' ')}: {DESCRIPTIONS[last]}"


def variables(hardware: MetaHardware) -> list:
    """Every variable once, for both FMI versions: ``(name, value reference, causality,
    variability, initial, unit, start)``; value references follow the wrapper's layout."""
    rows = [(name, "parameter", "fixed", "exact", PARAMETER_UNITS[name.rpartition(".")[2]], value)
            for name, value in hardware.flat().items()]
    rows += [(name, "input", "continuous", None, unit, 0.0) for name, unit in zip(INPUT_NAMES, INPUT_UNITS)]
    rows += [(name, "output", "continuous", "calculated", unit, None) for name, unit in zip(OUTPUT_NAMES, OUTPUT_UNITS)]
    rows += [(name, "local", "continuous", "exact", unit, 0.0) for name, unit in zip(STATE_NAMES, STATE_UNITS)]
    return [(name, vr, *rest) for vr, (name, *rest) in enumerate(rows)]


def _attributes(name, vr, causality, variability, initial):
    text = (f'name={quoteattr(name)} valueReference="{vr}" description={quoteattr(_describe(name))} '
            f'causality="{causality}" variability="{variability}"')
    return text + (f' initial="{initial}"' if initial else "")


def model_description(hardware: MetaHardware, guid: str, fmi_version: str = "2.0") -> str:
    """The modelDescription.xml text for FMI 2.0 or 3.0."""
    rows = variables(hardware)
    units = "\n".join(f'    <Unit name="{u}"/>' for u in _units())
    outputs = [r for r in rows if r[2] == "output"]

    def middle(body):
        return (f'  <UnitDefinitions>\n{units}\n  </UnitDefinitions>\n'
                f'  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="{MAX_STEP!r}"/>\n'
                f'  <ModelVariables>\n{body}\n  </ModelVariables>')

    head = (f'modelName="{MODEL_IDENTIFIER}" description="{DESCRIPTION}"\n  generationTool="swingleg fmu.export" '
            'variableNamingConvention="structured"')
    if fmi_version == "2.0":
        body = "\n".join(f'    <ScalarVariable {_attributes(*r[:5])}>\n      <Real unit="{r[5]}"'
                         + (f' start="{r[6]!r}"' if r[6] is not None else "") + '/>\n    </ScalarVariable>'
                         for r in rows)
        unknowns = "\n".join(f'      <Unknown index="{r[1] + 1}"/>' for r in outputs)
        sources = "\n".join(f'        <File name="{f}"/>' for f in ("meta_hardware_step.c", "fmi2_cosimulation.c"))
        return f'''<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" guid="{guid}" {head} numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true">
    <SourceFiles>
{sources}
    </SourceFiles>
  </CoSimulation>
{middle(body)}
  <ModelStructure>
    <Outputs>
{unknowns}
    </Outputs>
    <InitialUnknowns>
{unknowns}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
'''
    time_vr = len(rows)     # the wrapper's reference for the independent variable
    body = "\n".join(f'    <Float64 {_attributes(*r[:5])} unit="{r[5]}"' + (f' start="{r[6]!r}"' if r[6] is not None
                                                                            else "") + "/>" for r in rows)
    body = (f'    <Float64 name="time" valueReference="{time_vr}" causality="independent" variability="continuous" '
            f'description="simulation time" unit="s"/>\n' + body)
    structure = "\n".join(f'    <Output valueReference="{r[1]}"/>' for r in outputs)
    structure += "\n" + "\n".join(f'    <InitialUnknown valueReference="{r[1]}"/>' for r in outputs)
    return f'''<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" instantiationToken="{guid}" {head}>
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false" providesIntermediateUpdate="false"
    canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false"/>
{middle(body)}
  <ModelStructure>
{structure}
  </ModelStructure>
</fmiModelDescription>
'''


#: the FMI 3.0 functions fmi3_cosimulation.c implements; fmi3_stubs.c answers the rest
FMI3_IMPLEMENTED = {"fmi3GetVersion", "fmi3SetDebugLogging", "fmi3InstantiateCoSimulation", "fmi3FreeInstance",
                    "fmi3EnterInitializationMode", "fmi3ExitInitializationMode", "fmi3EnterStepMode",
                    "fmi3Terminate", "fmi3Reset", "fmi3GetFloat64", "fmi3SetFloat64", "fmi3DoStep"}


def fmi3_stubs() -> str:
    """C definitions, from the FMI 3.0 header, of every function this FMU does not offer:
    they return an error (or no instance)."""
    import re

    header = (_fmi_headers() / "fmi3FunctionTypes.h").read_text()
    out = ["/* written by swingleg's fmu/export.py from fmi3FunctionTypes.h: what this FMU does not offer */",
           '#include "fmi3Functions.h"', ""]
    for returns, name, params in re.findall(r"typedef\s+([\w\s\*]+?)\s*(fmi3\w+)TYPE\s*\(([^;]*?)\);", header, re.S):
        if name in FMI3_IMPLEMENTED:
            continue
        params = " ".join(params.split())
        body = {"fmi3Status": "return fmi3Error;", "fmi3Instance": "return NULL;", "void": ""}[returns.strip()]
        out.append(f"{returns.strip()} {name}({params}) {{ {body} }}")
    return "\n".join(out) + "\n"


def _build_description() -> str:
    files = "\n".join(f'      <SourceFile name="{f}"/>' for f in ("meta_hardware_step.c", "fmi3_cosimulation.c",
                                                                      "fmi3_stubs.c"))
    return f'''<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="{MODEL_IDENTIFIER}">
    <SourceFileSet language="C99">
{files}
    </SourceFileSet>
  </BuildConfiguration>
</fmiBuildDescription>
'''


def _config_header(hardware: MetaHardware, guid: str) -> str:
    def array(values):
        return "{" + ", ".join(repr(float(v)) for v in values) + "}"

    return f'''/* written by swingleg's fmu/export.py: sizes, start values and the GUID of this FMU */
#define MODEL_GUID "{guid}"
#define STEP_FUNCTION meta_hardware_step
#define N_PARAMETERS {len(hardware.flat())}
#define N_INPUTS {len(INPUT_NAMES)}
#define N_OUTPUTS {len(OUTPUT_NAMES)}
#define N_STATES {len(STATE_NAMES)}
#define MAX_STEP {MAX_STEP!r}
#define PARAMETER_START {array(hardware.flat().values())}
#define INPUT_START {array([0.0] * len(INPUT_NAMES))}
#define STATE_START {array([0.0] * len(STATE_NAMES))}
'''


#: per FMI version: the wrapper, the headers, the platform folder of the binary
VERSIONS = {
    "2.0": ("fmi2_cosimulation.c", ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"), "linux64"),
    "3.0": ("fmi3_cosimulation.c", ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
            "x86_64-linux"),
}


def build_fmu(out: Path, hardware: MetaHardware | None = None, fmi_version: str = "2.0") -> Path:
    """Write ``out/MetaHardware.fmu`` (FMI 2.0 or 3.0 co-simulation) and return its path.

    Raises ValueError for another FMI version and RuntimeError when the C compiler fails
    (with its message)."""
    if fmi_version not in VERSIONS:
        raise ValueError(f"fmi_version must be one of {sorted(VERSIONS)}, got {fmi_version!r}")
    wrapper, headers, platform = VERSIONS[fmi_version]
    hardware = hardware or MetaHardware()
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise RuntimeError("no C compiler (cc or gcc) on PATH: the FMU's binary cannot be built")
    model = hardware_model()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        sources = root / "sources"
        sources.mkdir()
        generator = ca.CodeGenerator("meta_hardware_step.c", {"with_header": True})
        generator.add(dense(model.step))
        generator.generate(str(sources) + "/")
        generated = (sources / "meta_hardware_step.c").read_bytes()
        guid = "{" + str(uuid.UUID(hashlib.md5(generated + repr(hardware).encode()).hexdigest())) + "}"
        (sources / "model_config.h").write_text(_config_header(hardware, guid))
        for name in (wrapper, "drive_core.h"):
            shutil.copy(C_SOURCES / name, sources / name)
        for header in headers:
            shutil.copy(_fmi_headers() / header, sources / header)
        c_files = [sources / "meta_hardware_step.c", sources / wrapper]
        if fmi_version == "3.0":
            (sources / "fmi3_stubs.c").write_text(fmi3_stubs())
            (sources / "buildDescription.xml").write_text(_build_description())
            c_files.append(sources / "fmi3_stubs.c")
        (root / "modelDescription.xml").write_text(model_description(hardware, guid, fmi_version))
        binaries = root / "binaries" / platform
        binaries.mkdir(parents=True)
        cmd = [compiler, "-shared", "-fPIC", "-O2", "-std=c99", "-I", str(sources), *map(str, c_files),
               "-o", str(binaries / f"{MODEL_IDENTIFIER}.so"), "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"compiling the FMU failed:\n{done.stderr[-2000:]}")
        target = out / f"{MODEL_IDENTIFIER}.fmu"
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(root.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(root).as_posix())
    return target


def _assignment(text: str):
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"--set needs NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--set {name}: the value must be a number, got {value!r}") from None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m fmu.export",
                                description="Build Meta's drives as an FMI co-simulation FMU for external tools.")
    p.add_argument("--out", type=Path, required=True, help="folder for MetaHardware.fmu")
    p.add_argument("--fmi-version", choices=tuple(VERSIONS), default="2.0", help="FMI version (2.0)")
    p.add_argument("--set", type=_assignment, action="append", default=[], metavar="NAME=VALUE",
                   help="change a hardware parameter's start value, e.g. --set ankle.stiffness=25 "
                        "(names as in the model description)")
    args = p.parse_args(argv)
    try:
        hardware = MetaHardware.from_flat(dict(args.set))
        path = build_fmu(args.out, hardware, args.fmi_version)
    except (ValueError, RuntimeError) as exc:
        p.exit(2, f"python -m fmu.export: error: {exc}\n")
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
