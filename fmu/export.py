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

FMI 3.0 is not written yet (see the README).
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
WRAPPER = Path(__file__).with_name("c") / "fmi2_cosimulation.c"
HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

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
    return sorted(set(PARAMETER_UNITS.values()) | set(STATE_UNITS) | set(INPUT_UNITS) | set(OUTPUT_UNITS))


def _describe(name: str) -> str:
    owner, _, last = name.rpartition(".")
    return f"{owner.replace('_', ' ')}: {DESCRIPTIONS[last]}"


def model_description(hardware: MetaHardware, guid: str) -> str:
    """The FMI 2.0 modelDescription.xml text."""
    parameters = hardware.flat()
    rows, vr = [], 0

    def variable(name, causality, variability, unit, start=None, initial=None):
        nonlocal vr
        attrs = f'name={quoteattr(name)} valueReference="{vr}" description={quoteattr(_describe(name))} ' \
                f'causality="{causality}" variability="{variability}"'
        if initial:
            attrs += f' initial="{initial}"'
        start_attr = f' start="{start!r}"' if start is not None else ""
        rows.append(f'    <ScalarVariable {attrs}>\n      <Real unit="{unit}"{start_attr}/>\n    </ScalarVariable>')
        vr += 1
        return vr

    for name, value in parameters.items():
        variable(name, "parameter", "fixed", PARAMETER_UNITS[name.rpartition(".")[2]], value, "exact")
    for name, unit in zip(INPUT_NAMES, INPUT_UNITS):
        variable(name, "input", "continuous", unit, 0.0)
    first_output = vr + 1
    for name, unit in zip(OUTPUT_NAMES, OUTPUT_UNITS):
        variable(name, "output", "continuous", unit, None, "calculated")
    for name, unit in zip(STATE_NAMES, STATE_UNITS):
        variable(name, "local", "continuous", unit, 0.0, "exact")
    outputs = "\n".join(f'      <Unknown index="{first_output + k}"/>' for k in range(len(OUTPUT_NAMES)))
    units = "\n".join(f'    <Unit name="{u}"/>' for u in _units())
    sources = "\n".join(f'        <File name="{f}"/>' for f in ("meta_hardware_step.c", "fmi2_cosimulation.c"))
    variables = "\n".join(rows)
    return f'''<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{MODEL_IDENTIFIER}" guid="{guid}"
  description="{DESCRIPTION}"
  generationTool="swingleg fmu.export" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true">
    <SourceFiles>
{sources}
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
{units}
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="{MAX_STEP!r}"/>
  <ModelVariables>
{variables}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{outputs}
    </Outputs>
    <InitialUnknowns>
{outputs}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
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


def build_fmu(out: Path, hardware: MetaHardware | None = None, fmi_version: str = "2.0") -> Path:
    """Write ``out/MetaHardware.fmu`` and return its path.

    Raises ValueError for an FMI version other than 2.0 and RuntimeError when the C
    compiler fails (with its message)."""
    if fmi_version != "2.0":
        raise ValueError(f"fmi_version must be '2.0' (FMI 3.0 is not written yet), got {fmi_version!r}")
    hardware = hardware or MetaHardware()
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise RuntimeError("no C compiler (cc or gcc) on PATH: the FMU's linux64 binary cannot be built")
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
        shutil.copy(WRAPPER, sources / WRAPPER.name)
        for header in HEADERS:
            shutil.copy(_fmi_headers() / header, sources / header)
        (root / "modelDescription.xml").write_text(model_description(hardware, guid))
        binaries = root / "binaries" / "linux64"
        binaries.mkdir(parents=True)
        cmd = [compiler, "-shared", "-fPIC", "-O2", "-I", str(sources), str(sources / "meta_hardware_step.c"),
               str(sources / WRAPPER.name), "-o", str(binaries / f"{MODEL_IDENTIFIER}.so"), "-lm"]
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
    p.add_argument("--fmi-version", choices=("2.0",), default="2.0", help="FMI version (2.0)")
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
