"""The virtual Meta as an SSP 1.0 system: the FMUs, their connections and parameters in one archive.

``python -m fmu.export --system DIR`` writes ``DIR/MetaSystem.ssp`` (:func:`write_system`), a
zip of

* ``SystemStructure.ssd``: the system ``Meta`` with the components ``controller``
  (``resources/MetaController.fmu``) and ``drives`` (``resources/MetaHardware.fmu``), both FMI
  2.0 co-simulation; every input and output as a connector with its unit (the units with
  their SI base units); the connections of :data:`CONNECTIONS` (the controller's voltages to
  the drives, the drives' encoders and rates to the controller); a default experiment with
  libcosim's fixed-step annotation at the controller's sample time;
* ``resources/controller.ssv`` and ``resources/drives.ssv``: every parameter's value, bound
  to its component (``ssd:ParameterBinding``).

Without the mechanics the seven-link mechanics' connectors, the open slot, are the inputs
left unconnected and the outputs no one reads (:data:`MECHANICS_SLOT`), listed in the SSD's
annotation of type :data:`SLOT_ANNOTATION` so that a tool can fill them; with
``mechanics=True`` the mechanics' FMU (:mod:`fmu.mechanics_fmu`) fills the slot.

:func:`read_system` reads an archive back (components, connectors, connections, parameter
values, the open slot), and :func:`simulate_system` is a master on fmpy that takes its
connections from the archive, in one of two orders: libcosim's fixed-step algorithm
(every component steps from the values transferred after the last step, so the
controller's outputs reach the drives a step late: a controller with a sample of output
delay), or the in-house one (the controller samples on the values of the step's start and
its outputs act in the same step, as Meta's 1 kHz controller and co_simulate's).
"""

from __future__ import annotations

import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree
from xml.sax.saxutils import quoteattr

import numpy as np

from hardware.controller import ControllerParameters
from hardware.dynamics import INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS, STATE_NAMES, STATE_UNITS
from hardware.parameters import PARAMETER_UNITS, MetaHardware
from symbolic.realistic_walker import RealisticControl

from . import controller_fmu
from .writer import MODEL_IDENTIFIER as DRIVES_IDENTIFIER
from .writer import base_unit, build_fmu, generation_time, write_archive

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
SWINGLEG = "urn:swingleg:ssp"
#: the type of the SSD's annotation that lists the mechanics' open connectors
SLOT_ANNOTATION = "org.swingleg.mechanics-slot"
SYSTEM_NAME = "MetaSystem"
DRIVE_NAMES = ("hip", "ankle_1", "ankle_2")

#: ``(start element, start connector, end element, end connector)``: output to input
CONNECTIONS = tuple(("controller", f"{d}.voltage", "drives", f"{d}.voltage") for d in DRIVE_NAMES) + tuple(
    ("drives", f"{d}.{kind}", "controller", f"{d}.{kind}")
    for kind in ("drive_angle", "drive_rate")
    for d in DRIVE_NAMES
)


def _slot() -> tuple:
    """``(element, connector, kind, what the mechanics give or take)`` of every connector left open."""
    connected = {(a, b) for a, b, _, _ in CONNECTIONS} | {(c, d) for _, _, c, d in CONNECTIONS}
    rows = []
    for name, _, description in controller_fmu.INPUTS:
        if ("controller", name) not in connected:
            rows.append(("controller", name, "input", f"from the mechanics: {description}"))
    for name, _, description in controller_fmu.OUTPUTS:
        if ("controller", name) not in connected and name.startswith("knee_"):
            rows.append(("controller", name, "output", f"to the mechanics: {description}"))
    for name in INPUT_NAMES:
        if ("drives", name) not in connected:
            rows.append(("drives", name, "input", "from the mechanics: the joint's angle or rate"))
    for name in OUTPUT_NAMES:
        if name.endswith((".torque", ".drive_angle", ".drive_rate")):
            rows.append(("drives", name, "output", "to the mechanics: the coupling's torque, or the drive's motion"))
    return tuple(rows)


#: the connectors the seven-link mechanics' FMU will take: the leg links' angles and rates and
#: the switches into the controller, the joints' angles and rates into the drives; the knee
#: latches' release from the controller, the drives' torques and motion (the in-house master
#: keeps the couplings' springs on the mechanics' side: it reads the drives' angles and rates)
MECHANICS_SLOT = _slot()


def _mechanics_connections() -> tuple:
    """The slot's connectors joined to the mechanics' FMU (:mod:`fmu.mechanics_fmu`): every one
    but the drives' torques (the mechanics take the drives' motion, as the in-house master)."""
    rows = []
    for element, connector, kind, _ in MECHANICS_SLOT:
        if connector.endswith(".torque"):
            continue
        if kind == "input":
            rows.append(("mechanics", connector, element, connector))
        else:
            rows.append((element, connector, "mechanics", connector))
    return tuple(rows)


#: with the mechanics in the system (``write_system(..., mechanics=True)``): the slot filled
MECHANICS_CONNECTIONS = _mechanics_connections()


def _connectors(kind_units) -> str:
    return "\n".join(
        f'          <ssd:Connector name={quoteattr(n)} kind="{kind}"><ssc:Real unit="{unit}"/></ssd:Connector>'
        for n, kind, unit in kind_units
    )


def _units(units) -> str:
    def unit(name):
        exponents = " ".join(f'{base}="{k}"' for base, k in base_unit(name).items())
        return f'    <ssc:Unit name="{name}"><ssc:BaseUnit{" " + exponents if exponents else ""}/></ssc:Unit>'

    return "\n".join(unit(u) for u in sorted(units))


def parameter_set(name: str, values: dict) -> str:
    """The text of an SSP 1.0 parameter set (``.ssv``) of these real values of the controller's
    or the drives' parameters (their units from the FMUs')."""
    from . import mechanics_fmu

    units = {p.name: p.unit for p in controller_fmu.PARAMETERS}
    units.update({n: PARAMETER_UNITS[n.rpartition(".")[2]] for n in MetaHardware().flat()})
    units.update(dict(zip(STATE_NAMES, STATE_UNITS)))  # the drives' start state
    units.update({n: u for n, u, *_ in mechanics_fmu.parameter_rows(MetaHardware(), 1e-3, ())})
    params = "\n".join(
        f'    <ssv:Parameter name={quoteattr(n)}><ssv:Real value="{v!r}" unit="{units[n]}"/></ssv:Parameter>'
        for n, v in values.items()
    )
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="{SSV}" xmlns:ssc="{SSC}" version="1.0" name="{name}">
  <ssv:Parameters>
{params}
  </ssv:Parameters>
  <ssv:Units>
{_units(set(units[n] for n in values))}
  </ssv:Units>
</ssv:ParameterSet>
"""


def system_description(step_size: float, generated=None, mechanics: bool = False) -> str:
    """The text of ``SystemStructure.ssd``; with ``mechanics`` the mechanics' FMU fills the slot."""
    from . import mechanics_fmu

    controller = [(n, "input", u) for n, u, _ in controller_fmu.INPUTS]
    controller += [(n, "output", u) for n, u, _ in controller_fmu.OUTPUTS]
    drives = [(n, "input", u) for n, u in zip(INPUT_NAMES, INPUT_UNITS)]
    drives += [(n, "output", u) for n, u in zip(OUTPUT_NAMES, OUTPUT_UNITS)]
    mechanics_connectors = [(n, "input", u) for n, u, _ in mechanics_fmu.INPUTS]
    mechanics_connectors += [(n, "output", u) for n, u, _ in mechanics_fmu.OUTPUTS]
    units = {u for *_, u in controller + drives + (mechanics_connectors if mechanics else [])}
    connections = "\n".join(
        f'      <ssd:Connection startElement="{a}" startConnector="{b}" endElement="{c}" endConnector="{d}"/>'
        for a, b, c, d in CONNECTIONS + (MECHANICS_CONNECTIONS if mechanics else ())
    )
    slot = "\n".join(
        f'          <swingleg:OpenConnector element="{e}" connector="{n}" kind="{k}" description={quoteattr(text)}/>'
        for e, n, k, text in MECHANICS_SLOT
    )
    annotations = f"""    <ssd:Annotations>
      <ssc:Annotation type="{SLOT_ANNOTATION}">
        <swingleg:Slot name="mechanics">
{slot}
        </swingleg:Slot>
      </ssc:Annotation>
    </ssd:Annotations>
"""
    if mechanics:
        annotations = ""
    what = (
        "Meta's controller, drives and seven-link mechanics"
        if mechanics
        else ("Meta's controller and drives; the seven-link mechanics are the open slot")
    )
    when = f' generationDateAndTime="{generated.strftime("%Y-%m-%dT%H:%M:%SZ")}"' if generated else ""

    def component(name, identifier, connectors):
        kind = "application/x-fmu-sharedlibrary"
        return f"""      <ssd:Component name="{name}" type="{kind}" source="resources/{identifier}.fmu">
        <ssd:Connectors>
{_connectors(connectors)}
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="resources/{name}.ssv"/>
        </ssd:ParameterBindings>
      </ssd:Component>"""

    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="{SSD}" xmlns:ssc="{SSC}" xmlns:osp="{OSP}" xmlns:swingleg="{SWINGLEG}"
  version="1.0" name="{SYSTEM_NAME}" generationTool="swingleg fmu.ssp"{when}>
  <ssd:System name="Meta" description="{what}">
    <ssd:Elements>
{component("controller", controller_fmu.MODEL_IDENTIFIER, controller)}
{component("drives", DRIVES_IDENTIFIER, drives)}
{component("mechanics", mechanics_fmu.MODEL_IDENTIFIER, mechanics_connectors) if mechanics else ""}
    </ssd:Elements>
    <ssd:Connections>
{connections}
    </ssd:Connections>
{annotations}  </ssd:System>
  <ssd:Units>
{_units(units)}
  </ssd:Units>
  <ssd:DefaultExperiment startTime="0.0">
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{step_size!r}"/></osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def write_system(
    out,
    control: RealisticControl | None = None,
    hardware: MetaHardware | None = None,
    parameters: ControllerParameters | None = None,
    mechanics: bool = False,
) -> Path:
    """Write ``out/MetaSystem.ssp`` and return its path: both FMUs (FMI 2.0) built with these
    parameters, which the parameter sets bind too.  With ``mechanics`` the seven-link mechanics'
    FMU (:mod:`fmu.mechanics_fmu`) fills the slot, starting where
    :func:`fmu.cosimulation.co_simulate` starts the designed gait (its walker's state at the
    fixed point), and the drives' parameter set holds their start state there too: the whole
    virtual Meta."""
    hardware, parameters = hardware or MetaHardware(), parameters or ControllerParameters()
    if control is None:
        control = controller_fmu.default_control()
    controller_values = controller_fmu.parameter_values(control, hardware, parameters)
    drive_values = hardware.flat()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    generated = generation_time()
    with tempfile.TemporaryDirectory() as tmp:
        files = {
            f"resources/{controller_fmu.MODEL_IDENTIFIER}.fmu": controller_fmu.build_controller_fmu(
                Path(tmp) / f"{controller_fmu.MODEL_IDENTIFIER}.fmu", control, hardware, parameters
            ).read_bytes(),
            f"resources/{DRIVES_IDENTIFIER}.fmu": build_fmu(Path(tmp), hardware).read_bytes(),
        }
        if mechanics:
            from . import mechanics_fmu

            walker, state = mechanics_fmu.designed_start()
            if walker.control != control:
                raise ValueError("the mechanics in the system start on the designed gait: give its control")
            path = Path(tmp) / f"{mechanics_fmu.MODEL_IDENTIFIER}.fmu"
            files[f"resources/{mechanics_fmu.MODEL_IDENTIFIER}.fmu"] = mechanics_fmu.build_mechanics_fmu(
                path, walker, state, hardware
            ).read_bytes()
            drive_states = mechanics_fmu.drive_start(walker, state, hardware, parameters)
            mechanics_values = mechanics_fmu.parameter_values(hardware, parameters.sample_time)
    files["resources/controller.ssv"] = parameter_set("controller", controller_values).encode()
    if mechanics:
        files["resources/drives.ssv"] = parameter_set("drives", {**drive_values, **drive_states}).encode()
        files["resources/mechanics.ssv"] = parameter_set("mechanics", mechanics_values).encode()
    else:
        files["resources/drives.ssv"] = parameter_set("drives", drive_values).encode()
    files["SystemStructure.ssd"] = system_description(parameters.sample_time, generated, mechanics).encode()
    return write_archive(out / f"{SYSTEM_NAME}.ssp", files, generated)


@dataclass(frozen=True)
class System:
    """An SSP archive as read back: per component its FMU's path in the archive and its
    connectors ``{name: (kind, unit)}``, the connections, the bound parameter values per
    component, the open slot's connectors and the fixed step [s] (None if not given)."""

    sources: dict
    connectors: dict
    connections: tuple
    parameters: dict
    slot: tuple
    step_size: float | None


def read_system(path) -> System:
    """Read an SSP archive written by :func:`write_system` (or any SSP 1.0 archive of FMU
    components with parameter sets in files or inline)."""
    ns = {"ssd": SSD, "ssc": SSC, "ssv": SSV, "osp": OSP, "swingleg": SWINGLEG}
    with zipfile.ZipFile(path) as zf:
        root = ElementTree.fromstring(zf.read("SystemStructure.ssd"))
        system = root.find("ssd:System", ns)
        sources, connectors, parameters = {}, {}, {}
        for c in system.find("ssd:Elements", ns).findall("ssd:Component", ns):
            name = c.get("name")
            sources[name] = c.get("source")
            connectors[name] = {
                k.get("name"): (k.get("kind"), next(iter(k), ElementTree.Element("x")).get("unit"))
                for k in c.iterfind("ssd:Connectors/ssd:Connector", ns)
            }
            values = {}
            for binding in c.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", ns):
                if binding.get("source"):
                    sets = [ElementTree.fromstring(zf.read(binding.get("source")))]
                else:
                    sets = binding.findall("ssd:ParameterValues/ssv:ParameterSet", ns)
                for s in sets:
                    for p in s.iterfind("ssv:Parameters/ssv:Parameter", ns):
                        real = p.find("ssv:Real", ns)
                        if real is not None:
                            values[p.get("name")] = float(real.get("value"))
            parameters[name] = values
    connections = tuple(
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in system.iterfind("ssd:Connections/ssd:Connection", ns)
    )
    slot = tuple(
        (o.get("element"), o.get("connector"), o.get("kind"), o.get("description"))
        for o in system.iterfind(f"ssd:Annotations/ssc:Annotation[@type='{SLOT_ANNOTATION}']/swingleg:Slot/*", ns)
    )
    fixed = root.find("ssd:DefaultExperiment//osp:FixedStepAlgorithm", ns)
    step = float(fixed.get("baseStepSize")) if fixed is not None else None
    return System(sources, connectors, connections, parameters, slot, step)


def simulate_system(
    path,
    inputs: dict,
    steps: int,
    outputs,
    step: float | None = None,
    order: str = "jacobi",
    start_values: dict | None = None,
    times=None,
) -> dict:
    """Run the archive's components through fmpy with the archive's connections and parameter
    values; the open inputs ``inputs`` (``{"element.connector": values per step}``) are set
    before each step, ``start_values`` (``{"element.variable": value}``, e.g. the drives'
    states) before initialization.  Returns ``{"element.connector": values per step}`` for
    ``outputs``.

    ``order="jacobi"``: as libcosim's fixed-step algorithm (integer-nanosecond times, a step
    the difference of its ends): every component steps, then the connections' values are
    transferred; at initialization one pass of transfers per component; ``outputs`` are read
    after each step.  ``order="gauss-seidel"``: as the in-house master, before each step the
    connections are transferred from the components whose connected outputs do not depend
    on their inputs (the drives) first, then from the others (the controller, on the values
    just given to it); ``outputs`` are read then, before the step; the steps start at
    ``times`` (default ``k * step``)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    if order not in ("jacobi", "gauss-seidel"):
        raise ValueError(f"order must be 'jacobi' or 'gauss-seidel', got {order!r}")
    system = read_system(path)
    step = step or system.step_size
    nanoseconds = round(step * 1e9)
    with tempfile.TemporaryDirectory() as tmp, zipfile.ZipFile(path) as zf:
        zf.extractall(tmp)
        slaves, refs, feedthrough = {}, {}, set()
        for name, source in system.sources.items():
            fmu_path = str(Path(tmp) / source)
            md = read_model_description(fmu_path)
            slave = FMU2Slave(
                guid=md.guid,
                unzipDirectory=extract(fmu_path, unzipdir=str(Path(tmp) / f"{name}.d")),
                modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName=name,
            )
            slave.instantiate()
            slave.setupExperiment(startTime=0.0)
            vr = {v.name: v.valueReference for v in md.modelVariables}
            values = {**system.parameters.get(name, {})}
            values.update({k.partition(".")[2]: v for k, v in (start_values or {}).items() if k.startswith(f"{name}.")})
            if values:
                slave.setReal([vr[n] for n in values], [float(v) for v in values.values()])
            slaves[name] = slave
            refs.update({f"{name}.{n}": (name, r) for n, r in vr.items()})
            feedthrough |= {(name, u.variable.name) for u in md.outputs if u.dependencies}
        # the components whose connected outputs are known before their inputs go first
        first = {a for a, b, _, _ in system.connections if (a, b) not in feedthrough}
        ordered = sorted(system.connections, key=lambda c: c[0] not in first or (c[0], c[1]) in feedthrough)
        pending: dict = {}

        def transfer(connections, now):
            for a, b, c, d in connections:
                pending[f"{c}.{d}"] = value = slaves[a].getReal([refs[f"{a}.{b}"][1]])[0]
                if now:  # the others pending hold what they were last set to
                    name, ref = refs[f"{c}.{d}"]
                    slaves[name].setReal([ref], [float(value)])

        def apply(extra):
            for key, value in {**pending, **extra}.items():
                name, ref = refs[key]
                slaves[name].setReal([ref], [float(value)])

        def read():
            for name in outputs:
                owner, ref = refs[name]
                result[name].append(slaves[owner].getReal([ref])[0])

        for slave in slaves.values():
            slave.enterInitializationMode()
        for _ in slaves:
            apply({})
            transfer(system.connections, False)
        for slave in slaves.values():
            slave.exitInitializationMode()
        result = {name: [] for name in outputs}
        for k in range(steps):
            apply({key: values[k] for key, values in inputs.items()})
            if order == "jacobi":
                # libcosim's times are integer nanoseconds; a step is the difference of its ends in seconds
                t, h = k * nanoseconds / 1e9, (k + 1) * nanoseconds / 1e9 - k * nanoseconds / 1e9
            else:
                t, h = (k * step if times is None else float(times[k])), step
                transfer(ordered, True)
                read()
            for slave in slaves.values():
                slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            if order == "jacobi":
                transfer(system.connections, False)
                read()
        for slave in slaves.values():
            slave.terminate()
            slave.freeInstance()
    return {name: np.array(v) for name, v in result.items()}
