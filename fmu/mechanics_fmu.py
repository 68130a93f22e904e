"""The seven-link mechanics in C: the decisions that :class:`~symbolic.seven_link.SevenLinkMechanics`
takes in Python between its compiled steps, written again in ``fmu/c/mechanics_core.c`` (the
mode view, the exact release test, impacts and contacts) and ``fmu/c/mechanics_run.c``
(``simulate_until`` around ``symbolic/c/step_loop.c``), for the mechanics' FMU.

:func:`library` compiles them with the CasADi-generated step, start and terms of a
mechanics into one shared library; :class:`CoreLibrary` calls the pieces through ctypes, so
that each is tested against its Python twin on states recorded from real walks.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from symbolic import seven_link as sl
from symbolic.compiled import cache_dir, dense

C_SOURCES = Path(__file__).with_name("c")
STEP_LOOP = Path(sl.__file__).with_name("c") / "step_loop.c"
#: hand-written C of the mechanics, in the order they are compiled
HAND_WRITTEN = (STEP_LOOP, C_SOURCES / "mechanics_core.c", C_SOURCES / "mechanics_run.c")
HEADERS = (C_SOURCES / "mechanics_core.h", C_SOURCES / "mechanics_run.h")
#: the generated C's file name
GENERATED = "seven_link_mechanics.c"
#: portable flags that keep the generated step's numbers the in-house library's: no fused
#: multiply-adds (the in-house build adds -march=native, which changes no operation then)
CFLAGS = ("-O2", "-ffp-contract=off")

#: every candidate constraint in the C core's numbering (``MC_HIP`` ... ``MC_FLEXION_2``)
CONSTRAINTS = (
    sl.HIP,
    sl.KNEE_STOP["1"],
    sl.KNEE_STOP["2"],
    sl.KNEE_LATCH["1"],
    sl.KNEE_LATCH["2"],
    sl.HEEL["1"],
    sl.TOE["1"],
    sl.HEEL["2"],
    sl.TOE["2"],
    sl.KNEE_FLEXION["1"],
    sl.KNEE_FLEXION["2"],
)
#: the C core's return codes, for messages
FAILURES = {
    1: "a generated function failed",
    2: "a singular contact set",
    3: "more unilateral contacts than the compiled step's four",
    4: "no admissible set of contacts for this impact",
    5: "the integration diverged (a non-finite state)",
}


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


def generate(mech: sl.SevenLinkMechanics, directory: Path) -> Path:
    """Write the generated C into ``directory``; its path."""
    cg = ca.CodeGenerator(GENERATED, {"with_header": False})
    for f in generated_functions(mech):
        cg.add(f)
    cg.generate(str(directory) + os.sep)
    return Path(directory, GENERATED)


def sources_digest(generated: bytes, extra: bytes = b"") -> str:
    """A hash of every source the mechanics' C is built from."""
    text = generated + b"".join(p.read_bytes() for p in HAND_WRITTEN + HEADERS) + extra
    return hashlib.sha256(text).hexdigest()


def compile_shared(sources, target: Path, include: Path, flags=CFLAGS):
    cmd = ["cc", *flags, "-fPIC", "-shared", f"-I{include}", *map(str, sources), "-o", str(target), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"compiling the mechanics failed:\n{done.stderr[-3000:]}")


@functools.lru_cache(maxsize=None)
def library(mech: sl.SevenLinkMechanics) -> ctypes.CDLL:
    """The shared library of the mechanics' C (cached on disk by its sources)."""
    with tempfile.TemporaryDirectory() as tmp:
        generated = generate(mech, Path(tmp))
        digest = sources_digest(generated.read_bytes())[:16]
        target = cache_dir() / f"seven_link_mechanics_{digest}.so"
        if not target.exists():
            partial = target.with_suffix(f".{os.getpid()}.tmp")
            compile_shared([generated, *HAND_WRITTEN], partial, C_SOURCES)
            os.replace(partial, target)
    return ctypes.CDLL(str(target))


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


N_PACKED = sl.N_ROWS + 2 * sl.N_ROWS * sl.MAX_FLOOR_CONTACTS + 2 * sl.N_ROWS + sl.MAX_FLOOR_CONTACTS


class View(ctypes.Structure):
    _fields_ = [
        ("packed", ctypes.c_double * N_PACKED),
        ("exact", ctypes.c_int * (1 + sl.MAX_FLOOR_CONTACTS)),
        ("floor", ctypes.c_int * sl.MAX_FLOOR_CONTACTS),
        ("n_floor", ctypes.c_int),
    ]


class Impact(ctypes.Structure):
    _fields_ = [
        ("qd", ctypes.c_double * 9),
        ("active", ctypes.c_int * len(CONSTRAINTS)),
        ("n_active", ctypes.c_int),
        ("released", ctypes.c_int * len(CONSTRAINTS)),
        ("n_released", ctypes.c_int),
    ]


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
    """The C pieces of :data:`HAND_WRITTEN` on a mechanics, one Python call each."""

    def __init__(self, mech: sl.SevenLinkMechanics):
        self.mech = mech
        self.lib = lib = library(mech)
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


class Mechanics(ctypes.Structure):
    """``MR_Mechanics`` of ``fmu/c/mechanics_run.h``."""

    _fields_ = [
        ("active", ctypes.c_int * len(CONSTRAINTS)),
        ("n_active", ctypes.c_int),
        ("anchors", ctypes.c_double * sl.N_ANCHORS),
        ("law", ctypes.c_double * 13),
        ("view", View),
        ("mode", ctypes.c_double * 256),
        ("n_end", ctypes.c_int),
        ("event_tolerance", ctypes.c_double),
        ("swing_side", ctypes.c_int),
        ("level_set", ctypes.c_int),
        ("swings", ctypes.c_int),
        ("n_floor_heights", ctypes.c_int),
        ("floor_heights", ctypes.c_double * 4096),
        ("n_events", ctypes.c_long),
        ("last_event", ctypes.c_int),
        ("last_event_time", ctypes.c_double),
        ("dissipated", ctypes.c_double),
        ("failure_time", ctypes.c_double),
    ]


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
