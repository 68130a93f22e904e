"""The writer of every FMU of the project (:class:`FmuSpec`, :func:`write_fmu`), and Meta's
drives as its first FMU (:func:`build_fmu`); the controller's is :mod:`fmu.controller_fmu`,
the seven-link mechanics' :mod:`fmu.mechanics_fmu`, and ``python -m fmu.export``
(:mod:`fmu.export`) is the command line of all of them and of the SSP system.

The drives' FMU is generated from the CasADi derivation in :mod:`hardware.dynamics`: CasADi's code
generator writes the step function (RK4 over each call, inputs held), the shared core
(``fmu/c/fmu_core.h``) and a generic FMI 2.0 wrapper (``fmu/c/fmi2_cosimulation.c``, no
equations) store the variables and call it, and ``model_config.h`` gives the core the sizes
and start values.  The archive holds:

* ``modelDescription.xml``: every variable with its unit (and the unit's SI base units),
  description, start value, causality and variability (parameters are ``fixed``: set them
  before initialization); each output's dependencies on the inputs, from the CasADi
  sparsity; the project's version, author and license; a generation time that is
  reproducible and a GUID that is a hash of the model description and every source;
* ``binaries/linux64/MetaHardware.so``, compiled here;
* ``sources/``: the generated and wrapper C, ``model_config.h`` and the FMI headers, listed
  in the model description, so tools on other platforms can compile it
  (``cc -shared -fPIC sources/*.c -Isources -lm``).

With ``fmi_version="3.0"`` the same derivation and core give an FMI 3.0 co-simulation FMU
(``binaries/x86_64-linux``, ``sources/buildDescription.xml``).

The C core checks at the end of initialization that every parameter lies in its range, with
checks written here from :data:`hardware.parameters.PARAMETER_RANGES`.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import re
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from xml.sax.saxutils import quoteattr

import casadi as ca

from hardware.dynamics import (
    INPUT_NAMES,
    INPUT_UNITS,
    OUTPUT_NAMES,
    OUTPUT_UNITS,
    STATE_NAMES,
    STATE_UNITS,
    hardware_model,
)
from hardware.parameters import PARAMETER_RANGES, PARAMETER_UNITS, MetaHardware, Range
from symbolic.compiled import dense
from symbolic.version import project_metadata

MODEL_IDENTIFIER = "MetaHardware"
DESCRIPTION = (
    "Meta's hip and ankle drives (maxon RE 35, gearheads, cable drives, series elastic ankles), "
    "generated from the CasADi derivation in swingleg's hardware.dynamics"
)
#: longest time one call of the generated step function covers [s]; a communication step is split
#: into equal substeps no longer than this
MAX_STEP = 1e-3
#: most substeps in one communication step: a longer step is refused rather than left to run
#: for hours (1000 s of drive time, about half a minute of computing)
MAX_SUBSTEPS = 1_000_000
C_SOURCES = Path(__file__).with_name("c")
PROJECT_ROOT = Path(__file__).resolve().parent.parent

#: descriptions by causality and the last part of a name
DESCRIPTIONS = {
    "parameter": {
        "resistance": "terminal resistance",
        "inductance": "terminal inductance",
        "torque_constant": "torque constant (equal to the back-emf constant)",
        "rotor_inertia": "rotor inertia",
        "viscous_friction": "viscous friction at the motor",
        "coulomb_friction": "Coulomb friction at the motor",
        "gear_ratio": "planetary gearhead ratio",
        "cable_ratio": "cable-drive reduction",
        "efficiency": "gearhead efficiency",
        "gear_inertia": "gearhead inertia reflected to the motor",
        "stiffness": "coupling stiffness at the joint (cable or series elastic element)",
        "damping": "coupling damping at the joint",
        "voltage": "supply voltage, the largest motor voltage",
        "current_limit": "amplifier current limit",
    },
    "input": {
        "voltage": "commanded motor voltage (clipped to the supply voltage and to the current limit)",
        "joint_angle": "joint angle from the mechanics",
        "joint_rate": "joint rate from the mechanics",
    },
    "output": {
        "torque": "torque on the joint",
        "motor_current": "motor current (sensor)",
        "drive_angle": "motor angle over the total ratio (encoder, at the joint)",
        "drive_rate": "motor speed over the total ratio (at the joint)",
    },
    "local": {"current": "motor current", "motor_angle": "motor shaft angle", "motor_speed": "motor shaft speed"},
}

#: the SI base units of the unit symbols used here, as exponents
_SI = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "A": {"A": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
}


def base_unit(unit: str) -> dict:
    """The exponents of the SI base units (and rad) of a unit written as the FMI standard's
    examples do (``N.m.s/rad``, ``kg.m2``, ``1``); raises ValueError for an unknown symbol."""
    exponents: dict = {}
    numerator, _, denominator = unit.partition("/")
    for sign, part in ((1, numerator), (-1, denominator)):
        for token in filter(None, part.split(".")):
            if token == "1":
                continue
            match = re.fullmatch(r"([A-Za-z]+)(-?\d*)", token)
            if not match or match[1] not in _SI:
                raise ValueError(f"unit {unit!r}: unknown symbol {token!r}")
            power = int(match[2] or 1)
            for base, k in _SI[match[1]].items():
                exponents[base] = exponents.get(base, 0) + sign * power * k
    return {base: k for base, k in exponents.items() if k != 0}


def generation_time() -> datetime:
    """When the FMU was generated, reproducibly: ``SOURCE_DATE_EPOCH`` when set (the
    reproducible-builds convention), else the last commit of the FMU's sources, else the
    newest modification of those files."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is None and (PROJECT_ROOT / "pyproject.toml").exists():  # a source checkout, not an install
        try:
            done = subprocess.run(
                [
                    "git",
                    "-C",
                    str(PROJECT_ROOT),
                    "log",
                    "-1",
                    "--format=%ct",
                    "--",
                    "fmu",
                    "hardware",
                    "symbolic",  # the mechanics FMU's C and its CasADi model live there
                    "pyproject.toml",
                ],
                capture_output=True,
                text=True,
                timeout=30,
            )
            epoch = done.stdout.strip() if done.returncode == 0 else None
        except (OSError, subprocess.TimeoutExpired):
            epoch = None
    if not epoch:
        files = [
            *C_SOURCES.iterdir(),
            *(PROJECT_ROOT / "symbolic" / "c").iterdir(),
            Path(__file__),
            *(PROJECT_ROOT / "hardware").glob("*.py"),
        ]
        epoch = max(f.stat().st_mtime for f in files)
    return datetime.fromtimestamp(int(float(epoch)), tz=timezone.utc)


def _fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def _units(rows) -> list:
    return sorted({r[5] for r in rows} | {"s"})


def _describe(name: str, causality: str) -> str:
    owner, _, last = name.rpartition(".")
    return f"{owner.replace('_', ' ')}: {DESCRIPTIONS[causality][last]}"


def variables(hardware: MetaHardware) -> list:
    """Every variable once, for both FMI versions: ``(name, value reference, causality,
    variability, initial, unit, start)``; value references follow the wrapper's layout."""
    rows = [
        (name, "parameter", "fixed", "exact", PARAMETER_UNITS[name.rpartition(".")[2]], value)
        for name, value in hardware.flat().items()
    ]
    rows += [(name, "input", "continuous", None, unit, 0.0) for name, unit in zip(INPUT_NAMES, INPUT_UNITS)]
    rows += [(name, "output", "continuous", "calculated", unit, None) for name, unit in zip(OUTPUT_NAMES, OUTPUT_UNITS)]
    rows += [(name, "local", "continuous", "exact", unit, 0.0) for name, unit in zip(STATE_NAMES, STATE_UNITS)]
    return [(name, vr, *rest) for vr, (name, *rest) in enumerate(rows)]


@dataclass(frozen=True)
class FmuSpec:
    """What one FMU of the project is, for the generic writer: its identifier and description,
    its variables ``(name, value reference, causality, variability, initial, unit, start,
    description)`` in the core's layout [parameters | inputs | outputs | states], the generated
    C file and the CasADi Functions in it (``step``, ``output``, the core's layout), each
    output's dependencies (as :func:`dependencies`), the text of ``model_config.h`` but the
    GUID (a function of the GUID) and the default communication step."""

    identifier: str
    description: str
    rows: tuple
    c_file: str
    functions: tuple
    dependencies: dict
    config: Callable
    step_size: float
    #: hand-written files beside the generated one, ``{name: text}``: the ``.c`` among them
    #: are compiled into the binary too
    extra_sources: tuple = ()


def drive_spec(hardware: MetaHardware) -> FmuSpec:
    """The drives' FMU (read at call time, so that the module's constants can be changed)."""
    model = _model()
    rows = tuple((*r, _describe(r[0], r[2])) for r in variables(hardware))
    return FmuSpec(
        MODEL_IDENTIFIER,
        DESCRIPTION,
        rows,
        "meta_hardware_step.c",
        (dense(model.step), dense(model.output)),
        dependencies(),
        functools.partial(_config_header, hardware),
        MAX_STEP,
    )


def _attributes(row):
    name, vr, causality, variability, initial, *_, description = row
    text = (
        f'name={quoteattr(name)} valueReference="{vr}" description={quoteattr(description)} '
        f'causality="{causality}" variability="{variability}"'
    )
    return text + (f' initial="{initial}"' if initial else "")


@functools.lru_cache(maxsize=1)
def _model():
    return hardware_model()


@functools.lru_cache(maxsize=1)
def dependencies() -> dict:
    """Which knowns each output depends on, from the sparsity of the CasADi output function
    ``y(x, u, p)``: ``{"direct": [(input indices, kinds)] per output, "initial": [(indices into
    [parameters | inputs | states])] per output}``.  A kind is ``constant`` (a constant
    factor), ``fixed`` (a factor of parameters only) or ``dependent``."""
    model = _model()
    x, u = ca.SX.sym("x", len(STATE_NAMES)), ca.SX.sym("u", len(INPUT_NAMES))
    p = ca.SX.sym("p", len(model.parameter_names))
    y = model.output(x, u, p)
    direct = ca.jacobian(y, u)
    varying = ca.vertcat(x, u)
    initial = ca.jacobian(y, ca.vertcat(p, u, x)).sparsity()
    rows_direct, rows_initial = [], []
    for i in range(y.shape[0]):
        inputs = [j for j in range(u.shape[0]) if direct.sparsity().has_nz(i, j)]
        kinds = [
            "dependent"
            if ca.depends_on(direct[i, j], varying)
            else "fixed"
            if ca.depends_on(direct[i, j], p)
            else "constant"
            for j in inputs
        ]
        rows_direct.append((inputs, kinds))
        rows_initial.append([j for j in range(initial.size2()) if initial.has_nz(i, j)])
    return {"direct": rows_direct, "initial": rows_initial}


def _unit_definitions(rows) -> str:
    def unit(name):
        exponents = " ".join(f'{base}="{k}"' for base, k in base_unit(name).items())
        return f'    <Unit name="{name}">\n      <BaseUnit{" " + exponents if exponents else ""}/>\n    </Unit>'

    return "\n".join(unit(u) for u in _units(rows))


def model_description(
    hardware: MetaHardware, guid: str, fmi_version: str = "2.0", generated: datetime | None = None
) -> str:
    """The drives' modelDescription.xml text for FMI 2.0 or 3.0 (``generated``: the generation
    time, left out when None)."""
    return spec_description(drive_spec(hardware), guid, fmi_version, generated)


def spec_description(spec: FmuSpec, guid: str, fmi_version: str = "2.0", generated: datetime | None = None) -> str:
    """The modelDescription.xml text of an FMU for FMI 2.0 or 3.0."""
    rows = spec.rows
    outputs = [r for r in rows if r[2] == "output"]
    meta = project_metadata()
    # value references (3.0) or 1-based variable indices (2.0) of the knowns: the inputs, and for
    # the initial unknowns [parameters | inputs | states] too
    vr_inputs = [r[1] for r in rows if r[2] == "input"]
    vr_known = [r[1] for r in rows if r[2] == "parameter"] + vr_inputs + [r[1] for r in rows if r[2] == "local"]
    offset = 1 if fmi_version == "2.0" else 0
    found = spec.dependencies

    def unknowns(tag, key, initial):
        lines = []
        for r, direct, known in zip(outputs, found["direct"], found["initial"]):
            if initial:
                attributes = f'dependencies="{" ".join(str(vr_known[j] + offset) for j in known)}"'
            else:
                attributes = f'dependencies="{" ".join(str(vr_inputs[j] + offset) for j in direct[0])}"'
                attributes += f' dependenciesKind="{" ".join(direct[1])}"' if direct[0] and direct[1] else ""
            lines.append(f'{tag} {key}="{r[1] + offset}" {attributes}/>')
        return "\n".join(lines)

    def middle(body):
        return (
            f"  <UnitDefinitions>\n{_unit_definitions(rows)}\n  </UnitDefinitions>\n"
            f'  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="{spec.step_size!r}"/>\n'
            f"  <ModelVariables>\n{body}\n  </ModelVariables>"
        )

    when = f'generationDateAndTime="{generated.strftime("%Y-%m-%dT%H:%M:%SZ")}" ' if generated else ""
    head = (
        f'modelName="{spec.identifier}" description={quoteattr(spec.description)}\n'
        f"  author={quoteattr(meta['author'])} version={quoteattr(meta['version'])}\n"
        f"  copyright={quoteattr('Copyright (c) ' + meta['author'])} license={quoteattr(meta['license'])}\n"
        f'  generationTool="swingleg {meta["version"]} fmu.export" {when}variableNamingConvention="structured"'
    )
    if fmi_version == "2.0":
        body = "\n".join(
            f'    <ScalarVariable {_attributes(r)}>\n      <Real unit="{r[5]}"'
            + (f' start="{r[6]!r}"' if r[6] is not None else "")
            + "/>\n    </ScalarVariable>"
            for r in rows
        )
        compiled = (spec.c_file, "fmi2_cosimulation.c", *(n for n, _ in spec.extra_sources if n.endswith(".c")))
        sources = "\n".join(f'        <File name="{f}"/>' for f in compiled)
        return f'''<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" guid="{guid}" {head} numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{spec.identifier}" canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true">
    <SourceFiles>
{sources}
    </SourceFiles>
  </CoSimulation>
{middle(body)}
  <ModelStructure>
    <Outputs>
{unknowns("      <Unknown", "index", False)}
    </Outputs>
    <InitialUnknowns>
{unknowns("      <Unknown", "index", True)}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
'''
    time_vr = len(rows)  # the wrapper's reference for the independent variable
    body = "\n".join(
        f'    <Float64 {_attributes(r)} unit="{r[5]}"' + (f' start="{r[6]!r}"' if r[6] is not None else "") + "/>"
        for r in rows
    )
    body = (
        f'    <Float64 name="time" valueReference="{time_vr}" causality="independent" variability="continuous" '
        f'description="simulation time" unit="s"/>\n' + body
    )
    structure = (
        unknowns("    <Output", "valueReference", False)
        + "\n"
        + unknowns("    <InitialUnknown", "valueReference", True)
    )
    return f'''<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" instantiationToken="{guid}" {head}>
  <CoSimulation modelIdentifier="{spec.identifier}" canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false" providesIntermediateUpdate="false"
    canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false"/>
{middle(body)}
  <ModelStructure>
{structure}
  </ModelStructure>
</fmiModelDescription>
'''


#: the FMI 3.0 functions fmi3_cosimulation.c implements; fmi3_stubs.c answers the rest
FMI3_IMPLEMENTED = {
    "fmi3GetVersion",
    "fmi3SetDebugLogging",
    "fmi3InstantiateCoSimulation",
    "fmi3FreeInstance",
    "fmi3EnterInitializationMode",
    "fmi3ExitInitializationMode",
    "fmi3EnterStepMode",
    "fmi3Terminate",
    "fmi3Reset",
    "fmi3GetFloat64",
    "fmi3SetFloat64",
    "fmi3DoStep",
}


def fmi3_stubs() -> str:
    """C definitions, from the FMI 3.0 header, of every function this FMU does not offer:
    they return an error (or no instance)."""
    import re

    header = (_fmi_headers() / "fmi3FunctionTypes.h").read_text()
    out = [
        "/* written by swingleg's fmu/export.py from fmi3FunctionTypes.h: what this FMU does not offer */",
        '#include "fmi3Functions.h"',
        "",
    ]
    for returns, name, params in re.findall(r"typedef\s+([\w\s\*]+?)\s*(fmi3\w+)TYPE\s*\(([^;]*?)\);", header, re.S):
        if name in FMI3_IMPLEMENTED:
            continue
        params = " ".join(params.split())
        body = {"fmi3Status": "return fmi3Error;", "fmi3Instance": "return NULL;", "void": ""}[returns.strip()]
        out.append(f"{returns.strip()} {name}({params}) {{ {body} }}")
    return "\n".join(out) + "\n"


def _build_description(spec: FmuSpec) -> str:
    files = "\n".join(f'      <SourceFile name="{f}"/>' for f in (spec.c_file, "fmi3_cosimulation.c", "fmi3_stubs.c"))
    return f'''<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="{spec.identifier}">
    <SourceFileSet language="C99">
{files}
    </SourceFileSet>
  </BuildConfiguration>
</fmiBuildDescription>
'''


def c_condition(rule: Range, v: str = "v") -> str:
    """The C test of a parameter range, on a value named ``v``."""
    terms = [f"isfinite({v})"]
    if rule.lower != -math.inf:
        terms.append(f"{v} {'>=' if rule.lower_closed else '>'} {rule.lower!r}")
    if rule.upper != math.inf:
        terms.append(f"{v} {'<=' if rule.upper_closed else '<'} {rule.upper!r}")
    return " && ".join(terms)


def _config_header(hardware: MetaHardware, guid: str) -> str:
    def array(values):
        return "{" + ", ".join(repr(float(v)) for v in values) + "}"

    names = list(hardware.flat())
    rules = [PARAMETER_RANGES[n.rpartition(".")[2]] for n in names]
    cases = "\n".join(f"        case {k}: return {c_condition(rule)};" for k, rule in enumerate(rules))
    return f'''/* written by swingleg's fmu/export.py: sizes, start values, the GUID of this FMU and the
 * parameters' ranges (hardware/parameters.py's PARAMETER_RANGES) */
#include <math.h>
#define MODEL_GUID "{guid}"
#define STEP_FUNCTION meta_hardware_step
#define OUTPUT_FUNCTION meta_hardware_output
#define N_PARAMETERS {len(names)}
#define N_INPUTS {len(INPUT_NAMES)}
#define N_OUTPUTS {len(OUTPUT_NAMES)}
#define N_STATES {len(STATE_NAMES)}
#define MAX_STEP {MAX_STEP!r}
#define MAX_SUBSTEPS {MAX_SUBSTEPS}LL
#define PARAMETER_START {array(hardware.flat().values())}
#define INPUT_START {array([0.0] * len(INPUT_NAMES))}
#define STATE_START {array([0.0] * len(STATE_NAMES))}
#define PARAMETER_NAMES {{{", ".join(f'"{n}"' for n in names)}}}
#define PARAMETER_RULES {{{", ".join(f'"{r.describe()}"' for r in rules)}}}

static int parameter_admissible(int k, double v) {{
    switch (k) {{
{cases}
        default: return 0;
    }}
}}
'''


#: per FMI version: the wrapper, the headers, the platform folder of the binary
VERSIONS = {
    "2.0": ("fmi2_cosimulation.c", ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"), "linux64"),
    "3.0": ("fmi3_cosimulation.c", ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"), "x86_64-linux"),
}


def _sources(spec: FmuSpec, fmi_version: str, guid: str) -> dict:
    """The archive's text and sources but the binary, by their paths in it, with this GUID."""
    wrapper, headers, _ = VERSIONS[fmi_version]
    with tempfile.TemporaryDirectory() as tmp:
        generator = ca.CodeGenerator(spec.c_file, {"with_header": True})
        for function in spec.functions:
            generator.add(function)
        generator.generate(tmp + "/")
        files = {f"sources/{f.name}": f.read_bytes() for f in Path(tmp).iterdir()}
    files["sources/model_config.h"] = spec.config(guid).encode()
    for name in (wrapper, "fmu_core.h"):
        files[f"sources/{name}"] = (C_SOURCES / name).read_bytes()
    for name, text in spec.extra_sources:
        files[f"sources/{name}"] = text
    for header in headers:
        files[f"sources/{header}"] = (_fmi_headers() / header).read_bytes()
    if fmi_version == "3.0":
        files["sources/fmi3_stubs.c"] = fmi3_stubs().encode()
        files["sources/buildDescription.xml"] = _build_description(spec).encode()
    return files


def spec_guid(spec: FmuSpec, fmi_version: str = "2.0") -> str:
    """The GUID (2.0) or instantiation token (3.0): a hash of the model description and of every
    source the binary is compiled from, so that it changes whenever the model or its sources do
    (but not with the generation time)."""
    files = _sources(spec, fmi_version, "")
    files["modelDescription.xml"] = spec_description(spec, "", fmi_version).encode()
    digest = hashlib.md5()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name] + b"\0")
    return "{" + str(uuid.UUID(digest.hexdigest())) + "}"


def fmu_guid(hardware: MetaHardware, fmi_version: str = "2.0") -> str:
    """The drives' FMU's GUID (:func:`spec_guid`)."""
    return spec_guid(drive_spec(hardware), fmi_version)


def build_fmu(out: Path, hardware: MetaHardware | None = None, fmi_version: str = "2.0") -> Path:
    """Write ``out/MetaHardware.fmu`` (FMI 2.0 or 3.0 co-simulation) and return its path
    (:func:`write_fmu`)."""
    out = Path(out)
    return write_fmu(drive_spec(hardware or MetaHardware()), out / f"{MODEL_IDENTIFIER}.fmu", fmi_version)


def write_fmu(spec: FmuSpec, target: Path, fmi_version: str = "2.0") -> Path:
    """Write the FMU of ``spec`` to the file ``target`` (FMI 2.0 or 3.0 co-simulation).

    The same sources give the same archive: its entries carry the generation time
    (:func:`generation_time`) and the binary is compiled from paths inside the archive's tree.
    Raises ValueError for another FMI version and RuntimeError when the C compiler fails
    (with its message)."""
    if fmi_version not in VERSIONS:
        raise ValueError(f"fmi_version must be one of {sorted(VERSIONS)}, got {fmi_version!r}")
    wrapper, _, platform = VERSIONS[fmi_version]
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise RuntimeError("no C compiler (cc or gcc) on PATH: the FMU's binary cannot be built")
    guid = spec_guid(spec, fmi_version)
    generated = generation_time()
    files = _sources(spec, fmi_version, guid)
    files["modelDescription.xml"] = spec_description(spec, guid, fmi_version, generated).encode()
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for name, data in files.items():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_bytes(data)
        binary = f"binaries/{platform}/{spec.identifier}.so"
        (root / binary).parent.mkdir(parents=True)
        c_files = [f"sources/{spec.c_file}", f"sources/{wrapper}"]
        c_files += ["sources/fmi3_stubs.c"] if fmi_version == "3.0" else []
        c_files += [f"sources/{n}" for n, _ in spec.extra_sources if n.endswith(".c")]
        cmd = [compiler, "-shared", "-fPIC", "-O2", "-std=c99", "-I", "sources", *c_files, "-o", binary, "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True, cwd=root)
        if done.returncode != 0:
            raise RuntimeError(f"compiling the FMU failed:\n{done.stderr[-2000:]}")
        files[binary] = (root / binary).read_bytes()
    return write_archive(target, files, generated)


def write_archive(target: Path, files: dict, generated: datetime) -> Path:
    """A zip archive of ``files`` (name -> bytes) whose bytes depend only on them and on
    ``generated``: sorted names, one timestamp, fixed permissions (FMUs and SSP archives)."""
    # zip's timestamps start in 1980
    stamp = max(generated, datetime(1980, 1, 1, tzinfo=timezone.utc)).timetuple()[:6]
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=stamp)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, files[name])
    return target
