"""One step of a hybrid walker: a flow, a guard (witness function) and a reset.

A walking step starts just after heel strike from the step-to-step state ``v``
(the Poincare section coordinates), flows under the stance dynamics, and ends at
the first time the guard (swing-foot height above the floor it lands on) crosses
zero from above while the crossing is *armed* (the swing leg is ahead of the
stance leg, so mid-stance scuffing is ignored).  The reset gives the next
step-to-step state and any gait outputs.

``HybridStep`` turns the symbolic pieces into compiled Functions:

* the flow is integrated in scaled time ``s = t / T`` with ``steps`` classic
  Runge-Kutta steps, so the state at the unknown event time ``T`` is a smooth
  function of ``T``;
* the event time is found by Newton iteration on the guard, unrolled inside the
  compiled code, from a guess (the previous or nominal step time);
* the Jacobian of the outputs with respect to ``v`` and the floor height is the
  derivative through the integrator plus the event-time correction of the
  implicit function theorem, ``dy/dv - dy/dT (dg/dT)^-1 dg/dv``, both by CasADi's
  algorithmic differentiation;
* the guard, arming and fall witnesses are also returned at every integrator node,
  so the Python side can verify that the root found is the *first* valid
  crossing, and fall back to a scan over a long horizon when it is not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .compiled import compile_library


@dataclass(frozen=True)
class HybridPhase:
    """Symbolic description of one walking step (all CasADi SX).

    Attributes
    ----------
    state, time, start, floor, params : casadi.SX
        Symbols for the continuous state ``x`` (n_x), time ``t`` (1), the
        step-to-step state ``v`` at the start of the step (n_v), the floor height
        ``h`` of the landing foot (1, positive = step-down) and the parameters ``p``.
    lift : casadi.SX
        ``x(0)`` as a function of ``(v, p)``.
    flow : casadi.SX
        ``dx/dt`` as a function of ``(x, t, v, p)``.
    guard : casadi.SX
        Swing-foot height above its landing floor, ``(x, t, v, h, p)``; heel
        strike is a downward zero crossing.
    armed : casadi.SX
        Positive when a guard crossing counts as heel strike, ``(x, t, v, p)``.
    fallen : casadi.SX
        Positive once the walker has fallen (for example the hip on the floor),
        ``(x, t, p)``.
    outputs : dict[str, casadi.SX]
        Named outputs at the event, ``(x, t, v, h, p)``; must hold ``next_state``.
    """

    state: ca.SX
    time: ca.SX
    start: ca.SX
    floor: ca.SX
    params: ca.SX
    lift: ca.SX
    flow: ca.SX
    guard: ca.SX
    armed: ca.SX
    fallen: ca.SX
    outputs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RawStep:
    """Numbers of one successfully found heel strike (model units)."""

    step_time: float
    outputs: np.ndarray  #: stacked outputs, see HybridStep.output_slice
    jacobian: np.ndarray | None  #: (n_y, n_v + 1): d outputs / d (v, h)


class NoHeelStrike(Exception):
    """The swing foot found no valid floor contact before a fall witness fired."""

    def __init__(self, reason: str, time: float):
        super().__init__(reason)
        self.reason = reason
        self.time = time


class HybridStep:
    """Compiled event-located step map of a :class:`HybridPhase`.

    Parameters
    ----------
    phase : HybridPhase
    name : str
        Prefix of the generated C symbols (one per model kind).
    steps : int
        Runge-Kutta steps over one step time.
    newton_iterations : int
        Newton iterations on the event time unrolled in the fast path.
    scan_horizon : float
        Robust path horizon as a multiple of the step-time guess.
    """

    def __init__(
        self, phase: HybridPhase, name: str, steps: int = 120, newton_iterations: int = 3, scan_horizon: float = 4.0
    ):
        self.phase = phase
        self.steps = steps
        self.scan_horizon = scan_horizon
        self.output_names = list(phase.outputs)
        self.output_sizes = [int(phase.outputs[k].numel()) for k in self.output_names]
        offsets = np.cumsum([0, *self.output_sizes])
        self.output_index = {k: slice(int(a), int(b)) for k, a, b in zip(self.output_names, offsets, offsets[1:])}
        ph = phase
        x, t, v, h, p = ph.state, ph.time, ph.start, ph.floor, ph.params
        n_x, n_v, n_p = x.numel(), v.numel(), p.numel()
        dt = ca.SX.sym("dt")
        f = ca.Function(f"{name}_f", [x, t, v, p], [ph.flow])
        k1 = f(x, t, v, p)
        k2 = f(x + dt / 2 * k1, t + dt / 2, v, p)
        k3 = f(x + dt / 2 * k2, t + dt / 2, v, p)
        k4 = f(x + dt * k3, t + dt, v, p)
        x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        # One SX Function advances `group` RK4 steps (unrolled, so the C compiler sees
        # straight-line code) and returns every intermediate node; mapaccum loops over groups.
        coarse = steps // 2
        group = next(
            g
            for g in (10, 8, 6, 5, 4, 3, 2, 1)
            if steps % g == 0 and coarse % g == 0 and round(coarse * scan_horizon) % g == 0
        )
        S = ca.SX.sym("S", n_x, n_v)
        S_next = ca.mtimes(ca.jacobian(x_next, x), S) + ca.jacobian(x_next, v)
        rk4 = ca.Function(f"{name}_rk4", [x, t, dt, v, p], [x_next])
        z = ca.vertcat(x, ca.vec(S))
        rk4_sens_one = ca.Function(f"{name}_rk4s1", [z, t, dt, v, p], [ca.vertcat(x_next, ca.vec(S_next))])

        def grouped(one, width, label):
            zs = ca.SX.sym("z", width)
            t0, h_ = ca.SX.sym("t0"), ca.SX.sym("dt")
            zk, nodes = zs, []
            for i in range(group):
                zk = one(zk, t0 + i * h_, h_, v, p)
                nodes.append(zk)
            return ca.Function(f"{name}_{label}", [zs, t0, h_, v, p], [zk, ca.vertcat(*nodes)])

        rk4 = grouped(rk4, n_x, "rk4g")
        rk4_sens = grouped(rk4_sens_one, n_x * (1 + n_v), "rk4sg")
        gdot = ca.jtimes(ph.guard, x, ph.flow) + ca.jacobian(ph.guard, t)
        g_rate = ca.Function(f"{name}_gr", [x, t, v, h, p], [ph.guard, gdot])
        wit = ca.Function(f"{name}_w", [x, t, v, h, p], [ph.guard, ph.armed, ph.fallen])
        y_expr = ca.vertcat(*[ca.vec(ph.outputs[k]) for k in self.output_names])
        y = ca.Function(f"{name}_y", [x, t, v, h, p], [y_expr, ca.jtimes(y_expr, x, ph.flow) + ca.jacobian(y_expr, t)])
        # outputs' Jacobian at the event from the state sensitivity S (chain rule plus the
        # implicit-function correction for the event time, which moves with v and h)
        ydot = ca.jtimes(y_expr, x, ph.flow) + ca.jacobian(y_expr, t)
        dg = ca.horzcat(ca.mtimes(ca.jacobian(ph.guard, x), S) + ca.jacobian(ph.guard, v), ca.jacobian(ph.guard, h))
        dy_fixed_t = ca.horzcat(ca.mtimes(ca.jacobian(y_expr, x), S) + ca.jacobian(y_expr, v), ca.jacobian(y_expr, h))
        dy = dy_fixed_t - ca.mtimes(ydot, dg) / gdot
        y_jac = ca.Function(f"{name}_yj", [x, S, t, v, h, p], [y_expr, dy])
        lift_expr = ph.lift
        lift = ca.Function(f"{name}_lift", [v, p], [lift_expr])
        lift_sens = ca.Function(f"{name}_lifts", [v, p], [ca.vertcat(lift_expr, ca.vec(ca.jacobian(lift_expr, v)))])

        V, H, P, T = ca.MX.sym("v", n_v), ca.MX.sym("h"), ca.MX.sym("p", n_p), ca.MX.sym("T")

        def integrate(T_, n, stepper, start):
            """States at the n+1 nodes (columns) of an n-step RK4 over [0, T_], and their times."""
            times = T_ * ca.DM(np.arange(n + 1) / n).T
            m = n // group
            x0 = start(V, P)
            width = x0.numel()
            _, nodes = stepper.mapaccum(f"{stepper.name()}_acc{n}", m)(
                x0, times[:, :n:group], ca.repmat(T_ / n, 1, m), ca.repmat(V, 1, m), ca.repmat(P, 1, m)
            )
            return ca.horzcat(x0, ca.reshape(nodes, width, n)), times

        def witnesses(X, times, n):
            G, A, F = wit.map(n + 1)(
                X[:n_x, :], times, ca.repmat(V, 1, n + 1), ca.repmat(H, 1, n + 1), ca.repmat(P, 1, n + 1)
            )
            return G.T, A.T, F.T

        def verdict(X, times, n):
            """Counts that decide if the root ends the step: armed downward crossings before the
            last interval, nodes past a fall witness, and whether the end is armed and descending."""
            G, A, F = witnesses(X, times, n)
            early = ca.sum1((G[: n - 1] > 0) * (G[1:n] <= 0) * (A[1:n] > 0))
            return ca.vertcat(early, ca.sum1(F > 0), (A[n] > 0) * (G[n - 1] >= G[n]))

        X, times = integrate(T, steps, rk4, lift)
        gT, gTdot = g_rate(X[:, -1], T, V, H, P)
        guard_fun = ca.Function(f"{name}_guard", [V, H, P, T], [gT, gTdot])
        Xc, _ = integrate(T, coarse, rk4, lift)
        guard_coarse = ca.Function(f"{name}_guardc", [V, H, P, T], list(g_rate(Xc[:, -1], T, V, H, P)))
        yT, ydotT = y(X[:, -1], T, V, H, P)
        eval_nj = ca.Function(f"{name}_evalnj", [V, H, P, T], [yT, ydotT, gT, gTdot, verdict(X, times, steps)])
        Xs, _ = integrate(T, steps, rk4_sens, lift_sens)
        x_end = Xs[:n_x, -1]
        yT, dyT = y_jac(x_end, ca.reshape(Xs[n_x:, -1], n_x, n_v), T, V, H, P)
        _, ydotT = y(x_end, T, V, H, P)
        g_end, gdot_end = g_rate(x_end, T, V, H, P)
        eval_fun = ca.Function(
            f"{name}_eval", [V, H, P, T], [yT, dyT, ydotT, g_end, gdot_end, verdict(Xs, times, steps)]
        )
        # Newton on the coarse grid; the fine pass then corrects T and y to first order
        Tk = ca.MX.sym("T_guess")
        T_root = Tk
        for _ in range(newton_iterations):
            gk, gkd = guard_coarse(V, H, P, T_root)
            T_root = T_root - gk / gkd
        fast = ca.Function(f"{name}_fast", [V, H, P, Tk], [T_root, *eval_fun(V, H, P, T_root)])
        fast_nj = ca.Function(f"{name}_fastnj", [V, H, P, Tk], [T_root, *eval_nj(V, H, P, T_root)])
        n_scan = int(round(coarse * scan_horizon))
        Xscan, times_s = integrate(T, n_scan, rk4, lift)
        scan = ca.Function(f"{name}_scan", [V, H, P, T], list(witnesses(Xscan, times_s, n_scan)))
        lib = compile_library([fast, fast_nj, guard_fun, scan, eval_fun, eval_nj], name)
        self._fast, self._fast_nj = lib[fast.name()], lib[fast_nj.name()]
        self._guard, self._scan = lib[guard_fun.name()], lib[scan.name()]
        self._eval, self._eval_nj = lib[eval_fun.name()], lib[eval_nj.name()]
        self.n_scan = n_scan

    @property
    def compiled(self) -> bool:
        return self._fast.compiled

    def output_slice(self, name: str) -> slice:
        """Rows of output ``name`` in the stacked output vector and the Jacobian."""
        return self.output_index[name]

    @staticmethod
    def _first_crossing(G, A, F):
        """Index k of the first armed downward crossing in (k, k+1], or a fall index."""
        down = (G[:-1] > 0) & (G[1:] <= 0) & (A[1:] > 0)
        fallen = F > 0
        k_down = int(np.argmax(down)) if down.any() else None
        k_fall = int(np.argmax(fallen)) if fallen.any() else None
        return k_down, k_fall

    def evaluate(self, v, h, p, T_guess, jacobian=True) -> RawStep:
        """Locate heel strike and evaluate the step; raise :class:`NoHeelStrike`.

        The fast path runs the unrolled Newton iteration on a grid of ``steps / 2``
        from ``T_guess``, then integrates on the full grid (with sensitivities if
        asked) and moves the event time and outputs by the last Newton correction,
        ``dT = -g / gdot`` (first order, so exact to O(dT^2), about 1e-14).  The
        root is accepted only if no armed crossing or fall witness precedes it;
        otherwise the robust path scans ``scan_horizon * T_guess`` for the first
        crossing and solves it on the full grid.
        """
        fast = self._fast if jacobian else self._fast_nj
        T = T_guess
        for _ in range(3):
            res = fast(v, h, p, T)
            T = res[0]
            if not (math.isfinite(T) and 0 < T < self.scan_horizon * T_guess):
                break
            gT, gdot, verdict = res[-3], res[-2], res[-1]
            correction = -gT / gdot
            if abs(correction) <= 1e-7 * T:
                if verdict[0] == 0 and verdict[1] == 0 and verdict[2] > 0:
                    return self._corrected(
                        T, correction, res[1], res[3] if jacobian else res[2], res[2] if jacobian else None
                    )
                break
            T += correction
        T = self._robust_time(v, h, p, T_guess)
        ev = self._eval if jacobian else self._eval_nj
        r = ev(v, h, p, T)
        correction = -r[-3] / r[-2]
        return self._corrected(T, correction, r[0], r[2] if jacobian else r[1], r[1] if jacobian else None)

    @staticmethod
    def _corrected(T, correction, y, ydot, jac):
        return RawStep(T + correction, y + ydot * correction, jac)

    def _robust_time(self, v, h, p, T_guess):
        T_end = self.scan_horizon * T_guess
        G, A, F = self._scan(v, h, p, T_end)
        k_down, k_fall = self._first_crossing(G, A, F)
        dt = T_end / self.n_scan
        if k_down is None or (k_fall is not None and k_fall <= k_down + 1):
            when = (k_fall if k_fall is not None else self.n_scan) * dt
            reason = (
                "the hip reached the floor before the swing foot landed"
                if k_fall is not None
                else f"no heel strike within {self.scan_horizon:g} nominal step times"
            )
            raise NoHeelStrike(reason, when)
        lo, hi = k_down * dt, (k_down + 1) * dt
        # bracketed: safeguarded Newton (Newton step if it stays inside, else bisection)
        g_lo = float(G[k_down])
        Tk = lo + (hi - lo) * g_lo / (g_lo - float(G[k_down + 1]))
        for _ in range(100):
            gk, gd = (float(a) for a in self._guard(v, h, p, Tk))
            if abs(gk) <= 1e-13:
                break
            if gk > 0:
                lo = Tk
            else:
                hi = Tk
            Tn = Tk - gk / gd if gd != 0 else 0.5 * (lo + hi)
            Tk = Tn if lo < Tn < hi else 0.5 * (lo + hi)
            if hi - lo < 1e-15 * max(1.0, hi):
                break
        return Tk
