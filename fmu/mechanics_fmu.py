"""The seven-link mechanics in C for the mechanics' FMU: the decisions that
:class:`~symbolic.seven_link.SevenLinkMechanics` takes between its compiled steps, in
``symbolic/c/mechanics_core.c`` (the mode view, the exact release test, impacts and contacts)
and ``symbolic/c/mechanics_run.c`` (``simulate_until`` around ``symbolic/c/step_loop.c``), the
same sources the step library is built from.

:func:`build_mechanics_fmu` compiles them with the CasADi-generated step, start and terms
of a mechanics into the FMU's binary (``fmu/c/mechanics_fmu.c`` is the FMU's step), which
exports the pieces too: :class:`CoreLibrary` calls them through ctypes, so that each is
tested against its Python twin on states recorded from real walks.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from symbolic import seven_link as sl
from symbolic.compiled import dense

C_SOURCES = Path(__file__).with_name("c")
#: hand-written C of the mechanics, in the order they are compiled (the step library's)
HAND_WRITTEN = sl.C_SOURCES
HEADERS = sl.C_HEADERS
#: the generated C's file name
GENERATED = "seven_link_mechanics.c"

#: every candidate constraint in the C core's numbering (``MC_HIP`` ... ``MC_FLEXION_2``)
CONSTRAINTS = sl.C_CONSTRAINTS
#: the C core's return codes, for messages
FAILURES = sl.C_FAILURES


def ids(active) -> list:
    """The C core's ids of an active set, in its order (a knee's stop and latch by identity)."""
    return [next(i for i, c in enumerate(CONSTRAINTS) if c is a) for a in active]


def constraints(numbers) -> list:
    return [CONSTRAINTS[int(i)] for i in numbers]


def generated_functions(mech: sl.SevenLinkMechanics) -> list:
    """The CasADi Functions the C calls: the step and start (``seven_link_step``,
    ``seven_link_start``) and the model's terms (``seven_link_terms``), dense."""
    start, step = mech.step_functions
    return [dense(f) for f in (step, start, mech._terms.function)]


class Terms(ctypes.Structure):
    _fields_ = [
        ("M", ctypes.c_double * 81),
        ("f", ctypes.c_double * 9),
        ("J", ctypes.c_double * (sl.N_ROWS * 9)),
        ("Jdqd", ctypes.c_double * sl.N_ROWS),
        ("phi", ctypes.c_double * sl.N_ROWS),
        ("energy", ctypes.c_double),
        ("rolled", ctypes.c_double * 4),
    ]


View = sl.CView
Impact = sl.CImpact


class CoreFailure(RuntimeError):
    """A C piece returned a failure code (``code``, see :data:`FAILURES`)."""

    def __init__(self, code: int):
        super().__init__(FAILURES.get(code, f"code {code}"))
        self.code = code


def _doubles(a):
    a = np.ascontiguousarray(a, dtype=np.float64)
    return a, a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _ints(values):
    return (ctypes.c_int * max(1, len(values)))(*values)


class CoreLibrary:
    """The C pieces of :data:`HAND_WRITTEN` on a mechanics, one Python call each, from
    ``binary``, a shared library that holds them compiled with that mechanics' generated
    functions: the binary of its FMU (``binaries/linux64/SevenLinkMechanics.so``)."""

    def __init__(self, mech: sl.SevenLinkMechanics, binary):
        self.mech = mech
        self.lib = lib = ctypes.CDLL(str(binary))
        for name in ("mc_terms", "mc_masks", "mc_release_at", "mc_impact", "mc_make_contacts"):
            getattr(lib, name).restype = ctypes.c_int

    def _check(self, code):
        if code:
            raise CoreFailure(code)

    def terms(self, q, qd, u, anchors) -> Terms:
        out = Terms()
        keep = [_doubles(a) for a in (q, qd, u, anchors)]
        self._check(self.lib.mc_terms(*(p for _, p in keep), ctypes.byref(out)))
        return out

    def masks(self, q, active, anchors) -> View:
        """:meth:`SevenLinkMechanics.masks` (``packed`` and ``exact`` to compare)."""
        terms = self.terms(q, np.zeros(9), np.zeros(3), anchors)
        view, numbers = View(), ids(active)
        self._check(self.lib.mc_masks(ctypes.byref(terms), _ints(numbers), len(numbers), ctypes.byref(view)))
        return view

    @staticmethod
    def view_of(view: sl.ModeView, active) -> View:
        """A Python mode view as the C core reads it."""
        out = View()
        out.packed[:] = list(view.packed)
        floor = ids([c for c in active if c.unilateral])
        out.exact[: len(view.exact)] = [int(e) for e in view.exact]
        out.floor[: len(floor)] = floor
        out.n_floor = len(floor)
        return out

    def release_at(self, end, active, anchors, view: View) -> list:
        """:meth:`SevenLinkMechanics._release_at`: the kept constraints."""
        numbers, kept, n_kept = ids(active), (ctypes.c_int * len(CONSTRAINTS))(), ctypes.c_int()
        end, end_p = _doubles(end)
        _, anchors_p = _doubles(anchors)
        code = self.lib.mc_release_at(
            end_p, _ints(numbers), len(numbers), anchors_p, ctypes.byref(view), kept, ctypes.byref(n_kept)
        )
        self._check(code)
        return constraints(kept[: n_kept.value])

    def make_contacts(self, q, qd, active, new, anchors) -> tuple:
        """:meth:`SevenLinkMechanics.make_contacts`: ``(qd after, active after, kind, loss)``."""
        a, n = ids(active), ids(new)
        out, impacted, loss = Impact(), ctypes.c_int(), ctypes.c_double()
        keep = [_doubles(x) for x in (q, qd, anchors)]
        code = self.lib.mc_make_contacts(
            keep[0][1],
            keep[1][1],
            _ints(a),
            len(a),
            _ints(n),
            len(n),
            keep[2][1],
            ctypes.byref(out),
            ctypes.byref(impacted),
            ctypes.byref(loss),
        )
        self._check(code)
        kind = "impact" if impacted.value else "contact"
        return np.array(out.qd[:]), constraints(out.active[: out.n_active]), kind, loss.value


Mechanics = sl.CMechanics


class CoreRun:
    """``mechanics_run.c`` on one state: :meth:`simulate` is ``simulate_until`` as
    :func:`fmu.cosimulation.co_simulate` calls it (``hold=False``, ``consistent=True``, one
    step of ``dt`` per communication step), :meth:`release_knee` and :meth:`landing_floor`
    its swing logic."""

    def __init__(self, core: CoreLibrary, q, qd, active, anchors, stiffness, damping, floor_heights=()):
        self.lib = lib = core.lib
        for name in ("mr_set_active", "mr_simulate", "mr_release_knee", "mr_landing_floor"):
            getattr(lib, name).restype = ctypes.c_int
        lib.mr_simulate.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p] + [ctypes.c_double] * 3
        lib.mr_set_active.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
        lib.mr_release_knee.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
        lib.mr_landing_floor.argtypes = [ctypes.c_void_p] * 3
        self.m = m = Mechanics()
        self.q, self.qd = np.array(q, float), np.array(qd, float)
        m.anchors[:] = list(map(float, anchors))
        m.law[6:9], m.law[9:12] = list(stiffness), list(damping)
        m.n_end = core.mech.step_functions[1].size1_out(0)
        m.event_tolerance = 1e-9
        heights = list(map(float, floor_heights))
        m.floor_heights[: len(heights)] = heights
        m.n_floor_heights = len(heights)
        numbers = _ints(ids(active))
        self._call(lib.mr_set_active(ctypes.addressof(m), ctypes.addressof(numbers), len(active), self.q.ctypes.data))

    def _call(self, code):
        if code:
            raise CoreFailure(code)

    @property
    def active(self) -> list:
        return constraints(self.m.active[: self.m.n_active])

    @property
    def anchors(self) -> np.ndarray:
        return np.array(self.m.anchors[:])

    def simulate(self, t, h, drive_angles, drive_rates):
        self.m.law[0:3], self.m.law[3:6], self.m.law[12] = list(drive_angles), list(drive_rates), t
        code = self.lib.mr_simulate(ctypes.addressof(self.m), self.q.ctypes.data, self.qd.ctypes.data, t, h, h)
        self._call(code)

    def release_knee(self, side: int):
        self._call(self.lib.mr_release_knee(ctypes.addressof(self.m), side, self.q.ctypes.data))

    def landing_floor(self):
        self._call(self.lib.mr_landing_floor(ctypes.addressof(self.m), self.q.ctypes.data, self.qd.ctypes.data))


# --------------------------------------------------------------------------- the FMU

MODEL_IDENTIFIER = "SevenLinkMechanics"
DESCRIPTION = (
    "The seven-link walker's mechanics (Table I of Hobbelen & Wisse 2008, with Meta's couplings): "
    "rigid unilateral contacts, impacts and knee latches handled inside, generated from swingleg's "
    "symbolic.seven_link and its C twins"
)
#: how many steps' landing floors the FMU's floor profile holds (floor.height[1] ... [N])
N_FLOORS = 64
LINKS = ("upper_leg_1", "lower_leg_1", "foot_1", "upper_leg_2", "lower_leg_2", "foot_2")
DRIVES = ("hip", "ankle_1", "ankle_2")
#: ``(name, unit, description)`` in the glue's layout (``fmu/c/mechanics_fmu.c``)
INPUTS = (
    tuple((f"{d}.drive_angle", "rad", f"{d.replace('_', ' ')}: the drive's position, at the joint") for d in DRIVES)
    + tuple((f"{d}.drive_rate", "rad/s", f"{d.replace('_', ' ')}: the drive's rate, at the joint") for d in DRIVES)
    + tuple((f"knee_{k}.release", "1", f"leg {k}: the knee latch released (a rising edge above 0.5)") for k in "12")
)
OUTPUTS = (
    tuple((f"{link}.angle", "rad", f"{link.replace('_', ' ')}: absolute angle") for link in LINKS)
    + tuple((f"{link}.rate", "rad/s", f"{link.replace('_', ' ')}: absolute rate") for link in LINKS)
    + tuple((f"heel_{k}.contact", "1", f"leg {k}: heel on the floor (1 or 0)") for k in "12")
    + tuple((f"knee_{k}.latched", "1", f"leg {k}: knee latch engaged (1 or 0)") for k in "12")
    + tuple((f"{d}.joint_angle", "rad", f"{d.replace('_', ' ')}: the joint's angle") for d in DRIVES)
    + tuple((f"{d}.joint_rate", "rad/s", f"{d.replace('_', ' ')}: the joint's rate") for d in DRIVES)
    + (
        ("hip.x", "m", "the hip's horizontal position"),
        ("hip.y", "m", "the hip's height above the first stance foot's floor"),
        ("body.angle", "rad", "the upper body's absolute angle"),
        ("mechanics.events", "1", "contact events handled so far (releases, impacts, contacts)"),
        ("mechanics.dissipated_energy", "N.m", "energy lost in impacts so far"),
        ("mechanics.last_impact_time", "s", "when the last impact happened, located to event_tolerance (-1: none yet)"),
    )
)
_Q_NAMES = ("hip_x", "hip_y", "body", *LINKS)
_Q_UNITS = ("m", "m") + ("rad",) * 7
#: the state's rows ``(name, unit, description)``, in the glue's layout
STATES = (
    tuple((f"q.{n}", u, f"generalized coordinate {n}") for n, u in zip(_Q_NAMES, _Q_UNITS))
    + tuple((f"qd.{n}", f"{u}/s", f"generalized velocity {n}") for n, u in zip(_Q_NAMES, _Q_UNITS))
    + tuple(
        (f"active[{k + 1}]", "1", "the active constraints in their order: id + 1 (0 past the end)")
        for k in range(len(CONSTRAINTS))
    )
    + tuple(
        (f"anchor.{n}", "m", f"contact constant {n}")
        for n in ("heel_1", "toe_1", "heel_2", "toe_2", "floor_1", "floor_2")
    )
    + (
        ("swing", "1", "the swinging leg (0 between a heel strike and the next release)"),
        ("level_set", "1", "the swing foot has moved to its landing floor"),
        ("swings", "1", "swings begun"),
        ("release_1", "1", "knee_1.release at the last step"),
        ("release_2", "1", "knee_2.release at the last step"),
        ("events", "1", "contact events handled"),
        ("dissipated", "N.m", "energy lost in impacts"),
        ("last_impact", "s", "the time of the last impact (-1: none yet)"),
    )
)


def parameter_rows(hardware, sample_time: float, floor_heights) -> list:
    """The FMU's parameters ``(name, unit, value, description)``."""
    drives = (hardware.hip, hardware.ankle, hardware.ankle)
    rows = [
        (f"{d}.stiffness", "N.m/rad", drive.stiffness, f"{d.replace('_', ' ')}: the coupling's stiffness")
        for d, drive in zip(DRIVES, drives)
    ]
    rows += [
        (f"{d}.damping", "N.m.s/rad", drive.damping, f"{d.replace('_', ' ')}: the coupling's damping")
        for d, drive in zip(DRIVES, drives)
    ]
    rows += [
        ("sample_time", "s", sample_time, "the integration step: one RK4 step per sample, as co_simulate's"),
        ("event_tolerance", "s", 1e-9, "events are located in time to this"),
    ]
    heights = list(floor_heights) + [0.0] * (N_FLOORS - len(floor_heights))
    rows += [
        (f"floor.height[{k + 1}]", "m", float(h), f"step {k + 1}: the landing floor below the stance floor")
        for k, h in enumerate(heights)
    ]
    return rows


def start_state(mech: sl.SevenLinkMechanics, walker, state) -> tuple:
    """``(q, qd, active, anchors)`` at the start of :func:`fmu.cosimulation.co_simulate` from the
    section state ``state``: the landing heel's impact made, the state projected."""
    q, qd, active, anchors, pending = walker.section_state(state)
    qd, active, _ = mech.make_contacts(q, qd, active, list(pending), anchors)
    q, qd = mech.project(q, qd, active, anchors)
    return q, qd, active, anchors


def _state_start(q, qd, active, anchors) -> list:
    numbers = [i + 1.0 for i in ids(active)]
    numbers += [0.0] * (len(CONSTRAINTS) - len(numbers))
    return [*map(float, q), *map(float, qd), *numbers, *map(float, anchors), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]


def _rows(parameters, start) -> tuple:
    rows = [(n, "parameter", "fixed", "exact", u, v, d) for n, u, v, d in parameters]
    rows += [(n, "input", "continuous", None, u, 0.0, d) for n, u, d in INPUTS]
    rows += [(n, "output", "continuous", "calculated", u, None, d) for n, u, d in OUTPUTS]
    rows += [(f"state.{n}", "local", "continuous", "exact", u, v, d) for (n, u, d), v in zip(STATES, start)]
    return tuple((name, vr, *rest) for vr, (name, *rest) in enumerate(rows))


#: what each output reads of the state (indices into STATES)
def _reads() -> list:
    q, qd, active = 0, 9, 18
    reads = [[q + 3 + k] for k in range(6)] + [[qd + 3 + k] for k in range(6)]
    reads += [list(range(active, active + len(CONSTRAINTS)))] * 4
    pairs = ((6, 3), (5, 4), (8, 7))
    reads += [[q + a, q + b] for a, b in pairs] + [[qd + a, qd + b] for a, b in pairs]
    reads += [[q], [q + 1], [q + 2], [len(STATES) - 3], [len(STATES) - 2], [len(STATES) - 1]]
    return reads


def dependencies(n_parameters: int) -> dict:
    """The outputs read the state only (no direct feedthrough); their initial dependencies are
    the states they read, as :func:`fmu.export.dependencies` lays them out."""
    offset = n_parameters + len(INPUTS)
    return {"direct": [([], [])] * len(OUTPUTS), "initial": [[offset + j for j in r] for r in _reads()]}


def _config_header(parameters, n_end: int, start, guid: str) -> str:
    from .writer import MAX_SUBSTEPS

    def array(values):
        return "{" + ", ".join(repr(float(v)) for v in values) + "}"

    rules = []
    for name, *_ in parameters:
        if name.endswith(".stiffness") or name in ("sample_time", "event_tolerance"):
            rules.append(("isfinite(v) && v > 0.0", "a positive finite number"))
        elif name.endswith(".damping"):
            rules.append(("isfinite(v) && v >= 0.0", "a non-negative finite number"))
        else:
            rules.append(("isfinite(v)", "a finite number"))
    cases = "\n".join(f"        case {k}: return {c};" for k, (c, _) in enumerate(rules))
    return f'''/* written by swingleg's fmu/mechanics_fmu.py: sizes, start values, the GUID of the mechanics'
 * FMU and the parameters' rules */
#include <math.h>
#define MODEL_GUID "{guid}"
#define STEP_FUNCTION mechanics_fmu_step
#define OUTPUT_FUNCTION mechanics_fmu_output
#define N_PARAMETERS {len(parameters)}
#define N_INPUTS {len(INPUTS)}
#define N_OUTPUTS {len(OUTPUTS)}
#define N_STATES {len(STATES)}
#define N_FLOORS {N_FLOORS}
#define N_END {n_end}
#define MAX_STEP 1e-3
#define MAX_SUBSTEPS {MAX_SUBSTEPS}LL
#define SAMPLE_PERIOD(r) ((r)[6])
const char *mechanics_fmu_failure(void);
#define STEP_FAILURE_MESSAGE() mechanics_fmu_failure()
#define PARAMETER_START {array(v for _, _, v, _ in parameters)}
#define INPUT_START {array([0.0] * len(INPUTS))}
#define STATE_START {array(start)}
#define PARAMETER_NAMES {{{", ".join(f'"{n}"' for n, *_ in parameters)}}}
#define PARAMETER_RULES {{{", ".join(f'"{r}"' for _, r in rules)}}}

static int parameter_admissible(int k, double v) {{
    switch (k) {{
{cases}
        default: return 0;
    }}
}}
'''


def mechanics_spec(walker, state, hardware=None, sample_time: float = 1e-3, floor_heights=()):
    """The mechanics' FMU for :func:`fmu.export.write_fmu`: the realistic walker ``walker``'s
    mechanics with Meta's couplings (:func:`fmu.cosimulation.coupling_law`), starting where
    :func:`fmu.cosimulation.co_simulate` starts from the section state ``state``."""
    from hardware.parameters import MetaHardware

    from .cosimulation import coupling_law
    from .writer import FmuSpec

    if len(floor_heights) > N_FLOORS:
        raise ValueError(f"the floor profile holds {N_FLOORS} steps, got {len(floor_heights)}")
    hardware = hardware or MetaHardware()
    mech = sl.shared_mechanics(walker.parameters, coupling_law)
    start = _state_start(*start_state(mech, walker, state))
    parameters = parameter_rows(hardware, sample_time, floor_heights)
    rows = _rows(parameters, start)
    n_end = mech.step_functions[1].size1_out(0)
    extra = tuple((p.name, p.read_bytes()) for p in (*HAND_WRITTEN, *HEADERS, C_SOURCES / "mechanics_fmu.c"))
    return FmuSpec(
        MODEL_IDENTIFIER,
        DESCRIPTION,
        rows,
        GENERATED,
        tuple(generated_functions(mech)),
        dependencies(len(parameters)),
        functools.partial(_config_header, parameters, n_end, start),
        sample_time,
        extra,
    )


def build_mechanics_fmu(target, walker=None, state=None, hardware=None, floor_heights=()) -> Path:
    """Write the mechanics' FMU to the file ``target``; ``walker`` and ``state`` default to the
    designed gait's walker and its fixed point (co_simulate's start)."""
    from .writer import write_fmu

    if walker is None or state is None:
        walker, state = designed_start()
    spec = mechanics_spec(walker, state, hardware, floor_heights=floor_heights)
    return write_fmu(spec, Path(target))


def parameter_values(hardware, sample_time: float = 1e-3, floor_heights=()) -> dict:
    """The FMU's parameter values by name (for a parameter set)."""
    return {n: v for n, _, v, _ in parameter_rows(hardware, sample_time, floor_heights)}


@functools.lru_cache(maxsize=1)
def designed_start() -> tuple:
    """The designed gait's walker and its fixed point's section state: where co_simulate starts."""
    from symbolic.fixed_point import fixed_point
    from symbolic.realistic_walker import RealisticSetup, designed_walker

    walker = designed_walker(RealisticSetup())
    return walker, fixed_point(walker).state


def drive_start(walker, state, hardware=None, parameters=None) -> dict:
    """The drives' start state as :func:`fmu.cosimulation.co_simulate` sets it (each drive in
    equilibrium with the torque the controller asks for at the start), by the drives' FMU's
    state names."""
    from hardware.controller import ControllerParameters, MetaController, joint_angles
    from hardware.dynamics import STATE_NAMES
    from hardware.parameters import MetaHardware

    from .cosimulation import coupling_law

    hardware = hardware or MetaHardware()
    mech = sl.shared_mechanics(walker.parameters, coupling_law)
    q, qd, _, _ = start_state(mech, walker, state)
    ctrl = MetaController(walker.control, hardware, parameters or ControllerParameters())
    ctrl.stance = "B"
    ctrl.heel_strike(0.0, q)
    angles, rates = joint_angles(q, qd)
    torques = ctrl.desired_torques(0.0, q, qd)
    x0 = []
    for d, a, r, tau in zip((hardware.hip, hardware.ankle, hardware.ankle), angles, rates, torques):
        x0 += [tau / (d.efficiency * d.ratio * d.motor.torque_constant), d.ratio * (a + tau / d.stiffness), d.ratio * r]
    return dict(zip(STATE_NAMES, map(float, x0)))
