"""The exact Jacobian of the realistic walker's step map: forward sensitivities of the numerical map.

The step map is the discrete map the simulation computes: RK4 steps of the compiled step
function on a time grid that restarts at every event, each event located in time, the
impact maps and contact changes between them.  Along the run of one step (its pieces
recorded by :meth:`~symbolic.seven_link.SevenLinkMechanics.simulate_until` and
:meth:`~symbolic.realistic_walker.RealisticWalker.walk_step` with ``trace=``) the
sensitivity matrix ``S = d(state) / d(v, h)`` of the section state ``v`` and the floor
height ``h`` is carried through

* every full RK4 step: CasADi's forward derivative of the compiled step function (the
  same expressions, so the derivative of the map the numbers come from), with the
  rolling anchors and the torque law's parameters as state where they move;
* every located step: its length ``s`` is the implicit function ``g(Phi_s(x)) = 0`` of
  the located event value (a gap closing, the quick release test's margin, or the
  phase's witness), so ``ds = -(dg/dx dPhi/dx S) / (dg/dx dPhi/ds)``, and the clock
  (the torque law's time) moves with it;
* every impact: the plastic impact map ``qd+ = qd- - M^-1 J^T (J M^-1 J^T)^-1 J qd-`` of
  the set it leaves, differentiated by CasADi; every contact made sets its rolling
  anchor where its circle is, a state too;
* every start (after an event): the compiled start's projection, differentiated;
* the swing start: the trajectory is planned from the state there, so the law's
  parameters are functions of the interleg angle, its rate and the swing start time (their
  derivative by central differences of that piecewise-linear map, exact to rounding away
  from its kinks);
* the section's map ``v -> (q, qd, anchors)`` at the start (implicit function theorem
  on its contact rows) and the outputs at the end.

A projection onto constraints the state already meets to first order (the Python one of
the heel strike and of a run's first state) has the identity as its derivative, so it
is left out.  The step's discrete structure (its contact sets, the number of grid
steps between events) is that of the nominal run: the derivative is the one-sided
limit where a perturbation would change it, as central differences average it.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
from pathlib import Path

import casadi as ca
import numpy as np

from .compiled import compile_library_later
from .contacts import RELEASE_TOLERANCE
from .seven_link import _RUN_END, _RUN_EVENT, _RUN_RELEASE, _RUN_WITNESS, N_ANCHORS, N_ROWS

#: the replay's nominal state may differ from the run's by this much at a run's end [state
#: units]: the derivative functions evaluate the same expressions, so they agree to rounding
REPLAY_TOLERANCE = 1e-9
#: the swing law's central-difference step [rad, rad/s, s]: its knots are piecewise linear
#: in the start angle, rate and time, so the difference is exact up to rounding (1e-11)
LAW_STEP = 1e-5
#: whether the derivative functions' library (24.5 MB of C, 7 to 11 minutes of one niced core)
#: is compiled in the background at their first use; without it they run on CasADi's virtual
#: machine unless the library is already cached (``SWINGLEG_COMPILE_EXACT_JACOBIAN=1`` sets it
#: in every process; :meth:`StepDerivatives.wait` compiles it now)
COMPILE = os.environ.get("SWINGLEG_COMPILE_EXACT_JACOBIAN", "") not in ("", "0")


class SensitivityUnavailable(RuntimeError):
    """The exact Jacobian cannot be formed for this step (a configuration it does not
    cover, or a replay that does not follow the run); ``reason`` says why."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class StepDerivatives:
    """The derivative functions of one mechanics' compiled step, start and impact map, for
    ``n`` sensitivity columns, called by name (:meth:`__call__`).

    They run on CasADi's virtual machine unless their library is compiled (the same numbers; a
    Jacobian three times slower).  The library is 24.5 MB of C, 7 to 11 minutes of one niced
    core, so it is compiled only when asked: :data:`COMPILE` (``SWINGLEG_COMPILE_EXACT_JACOBIAN=1``)
    compiles it in the background at the first use (niced, cached like the step's own:
    :func:`~symbolic.compiled.compile_library_later`), and :meth:`wait` compiles it now.  A
    library already in the cache is always loaded."""

    def __init__(self, mechanics, n: int):
        self.n, self._mechanics = n, mechanics
        step = mechanics._step.function
        self._n_mode, self._n_end = step.size1_in(1), step.size1_out(0)
        self.layout = mechanics.mode_layout()
        self._n_moving = N_ANCHORS + self.layout[2] - self.layout[1]
        self._compiled = None
        library = mechanics._step.library
        key = b"" if library is None else Path(library._name).name.encode()
        # the code that builds the functions, not the whole module: the replay may change
        # without recompiling them
        code = "".join(inspect.getsource(f) for f in (type(self).functions.func, type(self)._sizes))
        key += hashlib.sha256(code.encode()).digest() + str(n).encode()
        self._key = key
        self._later = self._library(compile=COMPILE)

    def _library(self, **options):
        """:func:`~symbolic.compiled.compile_library_later` of the derivative functions."""
        return compile_library_later(
            lambda: list(self.functions.values()), "seven_link_sensitivity", self._key, self._placeholders(), **options
        )

    def __call__(self, name: str, *args) -> tuple:
        """The outputs of the function ``name`` at ``args``, as float arrays."""
        if self._compiled is None and self._later is not None and self._later.done():
            self._take()
        function = self._compiled[name] if self._compiled else self.functions[name]
        out = function(*args)
        return tuple(np.array(o, dtype=float) for o in (out if isinstance(out, tuple) else (out,)))

    def wait(self) -> bool:
        """Compile the library now if it is neither compiling nor cached, and wait for it:
        whether the calls go to it from now on (not after a failed compile, whose functions
        stay on the virtual machine)."""
        if self._later is None:
            self._later = self._library(background=False)
        return self._take()

    def _take(self) -> bool:
        try:
            self._compiled = self._later.result()
        except (RuntimeError, OSError):
            self._compiled = {}
        return bool(self._compiled)

    def _sizes(self) -> dict:
        """Each function's inputs and outputs ``(rows, columns)``, as :attr:`functions` builds them."""
        n, n_mode, moving = self.n, self._n_mode, self._n_moving
        step_in = [(28, 1), (1, 1), (n_mode, 1), (28, n), (moving, n)]
        return {
            "full_step_sensitivity": (step_in, [(28, 1), (28, n)]),
            "located_step_sensitivity": (step_in, [(42, 1), (42, n + 1)]),
            "start_sensitivity": ([(9, 1), (9, 1), (1, 1), (n_mode, 1), (19, n), (moving, n)], [(28, 1), (28, n)]),
            "impact_sensitivity": ([(9, 1), (9, 1), (N_ROWS, 1), (9, n), (9, n)], [(9, 1), (9, n)]),
            "rolled_jacobian": ([(9, 1)], [(4, 9)]),
            "energy_gradient": ([(9, 1), (9, 1)], [(1, 18)]),
        }

    def _placeholders(self) -> list:
        """Functions of :meth:`_sizes`, for a library that loads from the cache unbuilt."""
        out = []
        for name, (inputs, outputs) in self._sizes().items():
            args = [ca.MX.sym(f"i{i}", *size) for i, size in enumerate(inputs)]
            out.append(ca.Function(name, args, [ca.MX.zeros(*size) for size in outputs]))
        return out

    @functools.cached_property
    def functions(self) -> dict:
        """The CasADi Functions by name (built on first need: a few seconds)."""
        mechanics, n = self._mechanics, self.n
        step, start = mechanics._step.function, mechanics._start.function
        n_mode, n_end = self._n_mode, self._n_end
        head, law, hold_at = self.layout
        n_p = hold_at - law
        x, h = ca.SX.sym("x", 28), ca.SX.sym("h")  # x = (q, qd, qdd, t)
        anchors, p = ca.SX.sym("anchors", N_ANCHORS), ca.SX.sym("p", n_p)
        mode = ca.vertcat(ca.SX.sym("head", head), anchors, p, ca.SX.sym("tail", n_mode - hold_at))
        Sx, Sm = ca.SX.sym("Sx", 28, n), ca.SX.sym("Sm", N_ANCHORS + n_p, n)
        moving = ca.vertcat(anchors, p)
        end = step(ca.vertcat(x[:27], h, x[27]), mode)
        lean = ca.vertcat(end[:27], x[27] + h)
        functions = [
            ca.Function(
                "full_step_sensitivity",
                [x, h, mode, Sx, Sm],
                [lean, ca.jtimes(lean, ca.vertcat(x, moving), ca.vertcat(Sx, Sm))],
            )
        ]
        # the located step: q, qd, qdd, the gaps, the closing gap and the release margin, and
        # their derivatives along S and, in the last column, along the step's length
        located = ca.vertcat(end[:40], end[n_end - 2], end[n_end - 1])
        seeds = ca.vertcat(
            ca.horzcat(Sx, ca.DM.zeros(28, 1)),
            ca.horzcat(ca.DM.zeros(1, n), ca.DM.ones(1, 1)),
            ca.horzcat(Sm, ca.DM.zeros(Sm.shape[0], 1)),
        )
        functions.append(
            ca.Function(
                "located_step_sensitivity",
                [x, h, mode, Sx, Sm],
                [located, ca.jtimes(located, ca.vertcat(x, h, moving), seeds)],
            )
        )
        q, qd, t = ca.SX.sym("q", 9), ca.SX.sym("qd", 9), ca.SX.sym("t")
        Sqt = ca.SX.sym("Sqt", 19, n)
        begun = start(ca.vertcat(q, qd, ca.DM.zeros(9), 0.0, t), mode)
        begun = ca.vertcat(begun[:27], t)
        functions.append(
            ca.Function(
                "start_sensitivity",
                [q, qd, t, mode, Sqt, Sm],
                [begun, ca.jtimes(begun, ca.vertcat(q, qd, t, moving), ca.vertcat(Sqt, Sm))],
            )
        )
        M, _, J, _, _, energy, rolled = mechanics._terms_function(q, qd, ca.DM.zeros(3), anchors)
        mask = ca.SX.sym("mask", N_ROWS)
        D = ca.diag(mask)
        Minv_JT = ca.solve(M, J.T)
        schur = D @ (J @ Minv_JT) @ D + ca.diag(1 - mask)
        after = qd - Minv_JT @ (mask * ca.solve(schur, mask * (J @ qd)))
        Sq, Sqd = ca.SX.sym("Sq", 9, n), ca.SX.sym("Sqd", 9, n)
        functions += [
            ca.Function(
                "impact_sensitivity",
                [q, qd, mask, Sq, Sqd],
                [after, ca.jtimes(after, ca.vertcat(q, qd), ca.vertcat(Sq, Sqd))],
            ),
            ca.Function("rolled_jacobian", [q], [ca.jacobian(rolled, q)]),
            ca.Function("energy_gradient", [q, qd], [ca.jacobian(energy, ca.vertcat(q, qd))]),
        ]
        return {f.name(): f for f in functions}

    @functools.cached_property
    def section(self) -> ca.Function:
        """``(v, (q[1], q[5])) -> (dq/dv, dqd/dv, danchors/dv)`` of the section's map at its solution ``q``
        (:meth:`~symbolic.realistic_walker.RealisticWalker.section_state`): the hip height
        and the landing foot's angle solve the two heel gaps (implicit function theorem),
        the rolling anchors are where the circles are, the velocities solve the contacts."""
        v, free = ca.SX.sym("v", 6), ca.SX.sym("free", 2)
        theta, phi, thetadot, phidot, foot_rate, offset = ca.vertsplit(v)
        q = ca.vertcat(0, free[0], theta + 0.5 * phi, theta, theta, free[1], theta + phi, theta + phi, 0)
        floors = ca.vertcat(0, 0, 0, 0, 0, offset)
        _, _, J, _, rows, _, rolled = self._mechanics._terms_function(q, ca.DM.zeros(9), ca.DM.zeros(3), floors)
        gaps = rows[[4, 8]]
        dfree = -ca.solve(ca.jacobian(gaps, free), ca.jacobian(gaps, v))
        known, unknown = [3, 5, 6], [0, 1, 2, 4, 7, 8]
        Js = J[[0, 1, 2, 7, 8, 10], :]
        qd_known = ca.vertcat(thetadot, foot_rate, thetadot + phidot)
        qd_unknown = ca.solve(Js[:, unknown], -Js[:, known] @ qd_known)
        qd = ca.SX.zeros(9)
        qd[known], qd[unknown] = qd_known, qd_unknown
        anchors = ca.vertcat(rolled, 0, offset)
        outs = [ca.jacobian(y, v) + ca.jacobian(y, free) @ dfree for y in (q, qd, anchors)]
        return ca.Function("section_sensitivity", [v, free], outs)


@functools.lru_cache(maxsize=None)
def derivatives_of(mechanics, n: int) -> StepDerivatives:
    """One :class:`StepDerivatives` per mechanics and number of columns."""
    return StepDerivatives(mechanics, n)


def _dense(x) -> np.ndarray:
    return np.array(x, dtype=float)


class Replay:
    """The sensitivity ``S`` (columns: the section state, then the floor height) carried along
    a traced step: ``x = (q, qd, qdd, t)``, the anchors and the law's parameters."""

    def __init__(self, mechanics, n: int):
        self.m, self.n = mechanics, n
        self.d = derivatives_of(mechanics, n)
        head, law, hold_at = self.d.layout
        self.Sx = np.zeros((28, n))
        self.Sa = np.zeros((N_ANCHORS, n))
        self.Sp = np.zeros((hold_at - law, n))
        self.witness_constant = np.zeros(n)
        self.until = None

    # -- the mechanics' pieces ----------------------------------------------------------
    def start(self, t, q, qd, mode, out):
        Sqt = np.vstack([self.Sx[:18], self.Sx[27:28]])
        x1, S1 = self.d("start_sensitivity", q, qd, t, mode, Sqt, np.vstack([self.Sa, self.Sp]))
        self._check(_dense(x1).ravel()[:27], out[:27], "a start")
        self.Sx = _dense(S1)

    def contact(self, q, qd_before, qd_after, set_anchors, kind, mask):
        if set_anchors:
            rolled = self.d("rolled_jacobian", q)[0]
            for k in set_anchors:
                self.Sa[k] = rolled[k] @ self.Sx[:9]
        if kind == "impact":
            self.Sx[9:18] = self.impact(q, qd_before, qd_after, mask)

    def impact(self, q, qd_before, qd_after, mask) -> np.ndarray:
        """``d qd+`` of the plastic impact onto the rows ``mask`` at ``(q, qd_before)``."""
        after, S = self.d("impact_sensitivity", q, qd_before, mask, self.Sx[:9], self.Sx[9:18])
        self._check(_dense(after).ravel(), qd_after, "an impact")
        return _dense(S)

    def run(self, t, now, skip, code, t_out, now_out, mode):
        dt, end_time, witness = self.until
        x = np.concatenate([now[:27], [t]])
        Sm = np.vstack([self.Sa, self.Sp])
        first = True
        if code in (_RUN_END, _RUN_RELEASE):
            target = end_time - 1e-12 if code == _RUN_END else t_out
            while t < target:
                h = min(dt, end_time - t)
                x, S = self.d("full_step_sensitivity", x, h, mode, self.Sx, Sm)
                x, self.Sx, t = _dense(x).ravel(), _dense(S), t + h
        elif code in (_RUN_EVENT, _RUN_WITNESS):
            while True:
                h = min(dt, end_time - t)
                if t + h >= t_out:
                    break
                x, S = self.d("full_step_sensitivity", x, h, mode, self.Sx, Sm)
                x, self.Sx, t, first = _dense(x).ravel(), _dense(S), t + h, False
            h = t_out - t
            end, D = self.d("located_step_sensitivity", x, h, mode, self.Sx, Sm)
            end, D = _dense(end).ravel(), _dense(D)
            if code == _RUN_WITNESS:
                dg = self._witness_derivative(witness, end, D)
            else:
                # the quick release test takes part unless the run began without it (its
                # first step after a release the exact test kept)
                with_release = not (first and skip and now[-1] < 0)
                row = 41 if with_release and end[41] + RELEASE_TOLERANCE < end[40] else 40
                dg = D[row]
            if h == 0.0:
                # the event value is not positive at the step's start: the event is there, for
                # every nearby state, not where the value crosses zero
                ds = np.zeros(self.n)
            elif abs(dg[-1]) > 0:
                ds = -dg[:-1] / dg[-1]
            else:
                raise SensitivityUnavailable(f"an event at t = {t_out:.6g} s is met tangentially")
            self.Sx = np.vstack([D[:27, :-1] + np.outer(D[:27, -1], ds), self.Sx[27] + ds])
            x = np.concatenate([end[:27], [t_out]])
        else:
            raise SensitivityUnavailable(f"a run ended with code {code}")
        self._check(x[:27], now_out[:27], f"a run to t = {t_out:.6g} s")

    def _witness_derivative(self, witness, end, D) -> np.ndarray:
        """``dg`` of the phase's witness at a located end: the Affine row that sets its value
        (the smallest group's largest row), with the phase's constants' derivative."""
        best, chosen = np.inf, None
        for group in witness.groups:
            values = [row.value(end) for row in group]
            i = int(np.argmax(values))
            if values[i] < best:
                best, chosen = values[i], group[i]
        dg = np.zeros(self.n + 1)
        for index, weight in chosen.terms:
            if index >= 40:
                raise SensitivityUnavailable(f"a witness reads entry {index} of the compiled end")
            dg += weight * D[index]
        dg[:-1] += self.witness_constant
        return dg

    def _check(self, replayed, traced, what):
        error = float(np.max(np.abs(np.asarray(replayed) - np.asarray(traced))))
        if not error <= REPLAY_TOLERANCE:
            raise SensitivityUnavailable(f"the replay of {what} differs from the run by {error:.2g}")

    def follow(self, entry):
        """Carry ``S`` through one piece of a mechanics' run."""
        kind, *data = entry
        if kind == "until":
            self.until = (data[0], data[1], data[2])
        elif kind == "start":
            self.start(*data)
        elif kind == "run":
            self.run(*data)
        elif kind == "contact":
            self.contact(*data)
        else:
            raise SensitivityUnavailable(f"a trace entry {kind!r} this replay does not know")


def walker_jacobian(walker, v, floor_height: float, trace, step) -> np.ndarray:
    """``d step.values / d (v, floor height)`` of the realistic walker's step from its trace
    (:meth:`~symbolic.realistic_walker.RealisticWalker.walk_step` with ``trace=``): rows
    as ``step.index``, columns the section state, then the floor height."""
    m, c = walker.mechanics, walker.control
    if m.friction is not None:
        raise SensitivityUnavailable("friction's stick and slide decisions have no derivative here")
    if c.push_off_gain:
        raise SensitivityUnavailable("a push-off policy's torque follows the kinetic energy (not covered)")
    v = np.asarray(v, dtype=float)
    n = len(v) + 1
    replay = Replay(m, n)
    d = replay.d
    q0 = walker.section_state(v)[0]
    dq, dqd, da = (_dense(y) for y in d.section(v, q0[[1, 5]]))
    replay.Sx[:9, :-1], replay.Sx[9:18, :-1], replay.Sa[:, :-1] = dq, dqd, da
    loss = np.zeros(n)
    floor = np.zeros(n)
    floor[-1] = -1.0  # the landing floor is -h
    for entry in trace:
        kind, *data = entry
        if kind == "strike":
            q_, qd_, _, qd1, active, event = data
            before = d("energy_gradient", q_, qd_)[0].ravel() @ replay.Sx[:18]
            if event[1] == "impact":  # a heel met slowly only joins the contacts: qd stays
                mask = m.masks(q_, list(active), np.zeros(N_ANCHORS)).mask
                replay.Sx[9:18] = replay.impact(q_, qd_, qd1, mask)
            # the impact's energy loss, at the state before its projection (which moves it by rounding)
            loss = before - d("energy_gradient", q_, qd1)[0].ravel() @ replay.Sx[:18]
        elif kind == "phase":
            if data[0] == "push_off":
                # the witness's constant is minus the ankle's angle at the push-off's start
                replay.witness_constant = -(replay.Sx[8] - replay.Sx[7])
            elif data[0] == "landing":
                replay.witness_constant = -replay.Sa[5] + floor
            else:
                replay.witness_constant = np.zeros(n)
        elif kind == "swing":
            start, angle, rate = data
            replay.Sp = _law_jacobian(walker, angle, rate, start) @ np.vstack(
                [replay.Sx[6] - replay.Sx[3], replay.Sx[15] - replay.Sx[12], replay.Sx[27]]
            )
        elif kind == "floor":
            replay.Sa[5] = floor
        else:
            replay.follow(entry)
    Sq, Sqd = replay.Sx[:9], replay.Sx[9:18]
    last = next(e for e in reversed(trace) if e[0] == "run")
    q = last[6][:9]
    r = walker.parameters.foot_radius
    rolled = d("rolled_jacobian", q)[0]
    length = (rolled[2] - rolled[0]) @ Sq - r * Sq[8] + r * Sq[5]
    rows = [
        Sq[6],
        Sq[3] - Sq[6],
        Sqd[6],
        Sqd[3] - Sqd[6],
        Sqd[8],
        replay.Sa[4] - replay.Sa[5],
        replay.Sx[27],
        loss,
        length,
        Sq[6] - Sq[3],
    ]
    J = np.vstack(rows)
    if J.shape[0] != len(step.values):
        raise SensitivityUnavailable(f"the step has {len(step.values)} outputs, the replay {J.shape[0]}")
    return J


def _law_jacobian(walker, angle, rate, start) -> np.ndarray:
    """``d p / d (start angle, start rate, start time)`` of the swing's law parameters."""
    from_state = walker.swing_law
    base = np.array([angle, rate, start], dtype=float)
    columns = []
    for i in range(3):
        dz = np.zeros(3)
        dz[i] = LAW_STEP
        columns.append((from_state(*(base + dz)) - from_state(*(base - dz))) / (2 * LAW_STEP))
    return np.column_stack(columns)


__all__ = ["SensitivityUnavailable", "StepDerivatives", "Replay", "derivatives_of", "walker_jacobian"]
