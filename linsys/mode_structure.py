"""The mode structure of a step-to-step map: which states carry memory from step to step.

For a fixed point with Jacobian ``A`` (over the walker's dynamic states, as in
:mod:`linsys.floquet`) this collects what tells the paper's two modes apart (Figs. 7, 8, 11):

* the eigenvalues and eigenvectors (unit length in the states' own units, faster-than-nominal
  sign as in Fig. 8), each named by state and classified: ``speed`` (real, positive),
  ``totter`` (real, negative), ``oscillatory`` (a complex pair), or ``near-zero`` when its
  modulus is below ``near_zero`` (the realistic walker's "irrelevant" modes of Fig. 11);
* the singular values of ``A`` and its numerical rank, the columns of ``A`` (how the next
  section state depends on each coordinate), columns that are zero and columns that are
  parallel (the map reads two coordinates only through one combination);
* the invariants of the characteristic polynomial ``c1 = tr A``, ``c2`` (the sum of the
  principal 2x2 minors), ``c3``, ... (``det(lambda I - A) = lambda^n - c1 lambda^(n-1) + c2
  lambda^(n-2) - ...``): for a map with two modes, ``lambda_1 + lambda_2 = c1`` and
  ``lambda_1 lambda_2 = c2``.  Two modes of opposite sign need ``c2 < 0`` of the size of
  ``c1^2``; with ``c2`` near zero one multiplier follows the trace and the other stays near 0.

:func:`in_coordinates` writes the same map in other coordinates ``z = F v`` (for the realistic
walker: energy, stance angle and time at swing start, :mod:`symbolic.realistic_probe`), where
``A = P F`` and the map on ``z`` is ``F P``; :func:`image_plane` restricts it to the plane its
image lies on.

``python -m linsys.mode_structure --model realistic --speeds -1.2,-0.6,0 --json`` prints it
per speed; ``--control extra_knot=0.45,0.75`` changes the realistic controller.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from dataclasses import dataclass

import numpy as np

from .floquet import dynamic_states

#: |multiplier| below which a mode counts as near-zero (Fig. 11's "irrelevant" modes)
NEAR_ZERO = 0.05
#: singular values below this fraction of the largest count as zero (the rank)
RANK_TOLERANCE = 1e-6
#: a column whose norm is below this fraction of the largest one is zero
ZERO_COLUMN = 1e-3
#: two columns with |cos(angle)| above this are parallel
PARALLEL = 0.9999


@dataclass(frozen=True)
class Mode:
    """One eigenmode: ``multiplier``, ``eigenvector`` (unit length, faster-than-nominal sign),
    ``components`` (state name -> entry), ``kind`` (``speed``, ``totter``, ``oscillatory``
    or ``near-zero``) and ``sign_name`` (``speed``/``totter`` by the sign of the real part,
    whatever the modulus; ``oscillatory`` for a complex pair)."""

    multiplier: complex
    eigenvector: np.ndarray
    components: dict
    kind: str
    sign_name: str

    def as_dict(self) -> dict:
        return {
            "multiplier": [self.multiplier.real, self.multiplier.imag],
            "kind": self.kind,
            "sign_name": self.sign_name,
            "eigenvector": {k: ([v.real, v.imag] if isinstance(v, complex) else v) for k, v in self.components.items()},
        }


@dataclass(frozen=True)
class ModeStructure:
    """The mode structure of one fixed point (see the module docstring)."""

    state_names: tuple
    A: np.ndarray
    singular_values: np.ndarray
    rank: int
    invariants: np.ndarray  #: c1, c2, ..., cn
    modes: tuple  #: largest multiplier first
    columns: dict  #: input state -> {output state: dA}
    zero_columns: tuple  #: inputs the next state does not depend on
    parallel_columns: tuple  #: (input a, input b, ratio of column a to column b)

    @property
    def multipliers(self) -> np.ndarray:
        return np.array([m.multiplier for m in self.modes])

    def kinds(self) -> tuple:
        return tuple(m.kind for m in self.modes)

    def nontrivial(self) -> tuple:
        """The modes that are not near-zero."""
        return tuple(m for m in self.modes if m.kind != "near-zero")

    def as_dict(self) -> dict:
        return {
            "state_names": list(self.state_names),
            "A": self.A.tolist(),
            "singular_values": self.singular_values.tolist(),
            "rank": self.rank,
            "invariants": self.invariants.tolist(),
            "modes": [m.as_dict() for m in self.modes],
            "columns": self.columns,
            "zero_columns": list(self.zero_columns),
            "parallel_columns": [list(p) for p in self.parallel_columns],
        }


def characteristic_invariants(A) -> np.ndarray:
    """``c_k``, the sum of the principal k x k minors of ``A`` (k = 1..n): the elementary
    symmetric functions of its eigenvalues (``c1`` the trace, ``cn`` the determinant)."""
    A = np.asarray(A, dtype=float)
    n = len(A)
    return np.array(
        [
            sum(np.linalg.det(A[np.ix_(idx, idx)]) for idx in itertools.combinations(range(n), k))
            for k in range(1, n + 1)
        ]
    )


def _classify(lam: complex, near_zero: float) -> tuple:
    real = abs(lam.imag) <= 1e-9 * max(1.0, abs(lam))
    sign_name = ("speed" if lam.real >= 0 else "totter") if real else "oscillatory"
    return ("near-zero" if abs(lam) < near_zero else sign_name), sign_name


def mode_structure(walker, fixed_point, near_zero: float = NEAR_ZERO) -> ModeStructure:
    """The mode structure of ``walker`` at ``fixed_point`` (over its dynamic states)."""
    keep = dynamic_states(walker)
    names = tuple(walker.state_names[i] for i in keep)
    A = np.asarray(fixed_point.jacobian, dtype=float)[np.ix_(keep, keep)]
    return structure_of(A, names, near_zero)


def structure_of(A, names, near_zero: float = NEAR_ZERO) -> ModeStructure:
    """:func:`mode_structure` of a matrix ``A`` over states ``names``."""
    A = np.asarray(A, dtype=float)
    names = tuple(names)
    sv = np.linalg.svd(A, compute_uv=False)
    rank = int(np.sum(sv > RANK_TOLERANCE * sv[0])) if sv[0] > 0 else 0
    values, vectors = np.linalg.eig(A)
    speed_index = names.index("thetadot") if "thetadot" in names else None
    modes = []
    for lam, w in zip(values, vectors.T):
        lam = complex(lam)
        kind, sign_name = _classify(lam, near_zero)
        if sign_name != "oscillatory":
            lam = complex(lam.real, 0.0)
            w = np.real(w)
            w = w / np.linalg.norm(w)
            if speed_index is not None and w[speed_index] > 0:
                w = -w
            components = {n: float(x) for n, x in zip(names, w)}
        else:
            # the largest entry real and positive, unit length
            w = w / np.linalg.norm(w)
            w = w * np.exp(-1j * np.angle(w[np.argmax(np.abs(w))]))
            components = {n: complex(x) for n, x in zip(names, w)}
        modes.append(Mode(lam, w, components, kind, sign_name))
    modes.sort(key=lambda m: (-abs(m.multiplier), m.multiplier.imag))
    norms = np.linalg.norm(A, axis=0)
    zero = tuple(n for n, c in zip(names, norms) if c < ZERO_COLUMN * norms.max())
    parallel = []
    for i, j in itertools.combinations(range(len(names)), 2):
        if names[i] in zero or names[j] in zero:
            continue
        cos = abs(A[:, i] @ A[:, j]) / (norms[i] * norms[j])
        if cos > PARALLEL:
            parallel.append((names[i], names[j], float(A[:, i] @ A[:, j] / norms[j] ** 2)))
    columns = {n: {m: float(A[k, j]) for k, m in enumerate(names)} for j, n in enumerate(names)}
    return ModeStructure(names, A, sv, rank, characteristic_invariants(A), tuple(modes), columns, zero, tuple(parallel))


@dataclass(frozen=True)
class ReducedMap:
    """The step map in coordinates ``z = F v``: ``M`` (``z_next = M z``), the coordinate
    ``names``, and ``residual = max |A - P F|`` (zero when ``z`` carries everything the map
    reads)."""

    M: np.ndarray
    names: tuple
    residual: float

    def pair_minors(self) -> dict:
        """``{"a,b": (minor, loop gain)}`` for every pair of coordinates: the principal 2x2
        minor ``M_aa M_bb - M_ab M_ba`` (they add up to ``c2``) and the loop gain
        ``M_ab M_ba`` (a changes b one step later, b changes a: a loop of positive gain
        adds ``-M_ab M_ba`` to ``c2``)."""
        out = {}
        for i, j in itertools.combinations(range(len(self.names)), 2):
            M = self.M
            out[f"{self.names[i]},{self.names[j]}"] = (
                float(M[i, i] * M[j, j] - M[i, j] * M[j, i]),
                float(M[i, j] * M[j, i]),
            )
        return out

    def as_dict(self) -> dict:
        return {
            "names": list(self.names),
            "M": self.M.tolist(),
            "residual": self.residual,
            "eigenvalues": [[z.real, z.imag] for z in np.linalg.eigvals(self.M)],
            "invariants": characteristic_invariants(self.M).tolist(),
            "pair_minors": {k: {"minor": m, "loop_gain": g} for k, (m, g) in self.pair_minors().items()},
        }


@dataclass(frozen=True)
class ImagePlane:
    """The map's image as a plane ``z_k = sum_j coefficients[j] z_j`` (k = ``dependent``) and
    the map on the other coordinates there (``reduced``): when a step can only reach states on
    that plane, its nonzero multipliers are those of ``reduced``.  ``residual`` is the largest
    miss of the plane over the rows of ``M`` (zero when ``M`` has rank ``k - 1``)."""

    dependent: str
    coefficients: dict
    residual: float
    reduced: ReducedMap

    def row_ratios(self) -> np.ndarray:
        """For a 2-coordinate ``reduced`` map: ``M[i, 1] / M[i, 0]`` per row.  Equal ratios
        mean that the next state reads the current one through one combination only, and the
        map has one nonzero multiplier."""
        M = self.reduced.M
        return M[:, 1] / M[:, 0]

    def as_dict(self) -> dict:
        return {
            "dependent": self.dependent,
            "coefficients": self.coefficients,
            "residual": self.residual,
            "reduced": self.reduced.as_dict(),
            "row_ratios": self.row_ratios().tolist() if self.reduced.M.shape == (2, 2) else None,
        }


def image_plane(reduced: ReducedMap, dependent: int = 0) -> ImagePlane:
    """Write coordinate ``dependent`` of a reduced map's image as a linear function of the
    others (least squares over the rows of ``M``) and restrict the map to that plane."""
    M = reduced.M
    others = [j for j in range(len(M)) if j != dependent]
    X = M[others].T
    coefficients = np.linalg.lstsq(X, M[dependent], rcond=None)[0]
    residual = float(np.max(np.abs(X @ coefficients - M[dependent])))
    # z_dep = c . z_others on the plane: the map on z_others
    R = M[np.ix_(others, others)] + np.outer(M[others, dependent], coefficients)
    names = tuple(reduced.names[j] for j in others)
    return ImagePlane(
        reduced.names[dependent],
        {n: float(c) for n, c in zip(names, coefficients)},
        residual,
        ReducedMap(R, names, residual),
    )


def in_coordinates(A, F, names) -> ReducedMap:
    """The map ``A`` written in the coordinates ``z = F v`` (``F``: k x n, rank k = rank A).

    When the next state depends on ``v`` only through ``z`` (``A = P F`` with ``P = A F^+``),
    ``z_next = F A v = (F P) z``: the k x k map ``M = F P`` has the nonzero eigenvalues of
    ``A``; ``M[i, j]`` is the change of ``z_i`` one step later per unit of ``z_j`` with the
    other coordinates held."""
    A, F = np.asarray(A, dtype=float), np.asarray(F, dtype=float)
    P = A @ np.linalg.pinv(F)
    return ReducedMap(F @ P, tuple(names), float(np.max(np.abs(A - P @ F))))


# -- command line ---------------------------------------------------------------------------
def _parse_control(items) -> dict:
    out = {}
    for item in items or ():
        key, _, text = item.partition("=")
        if not text:
            raise argparse.ArgumentTypeError(f"--control {item!r}: expected FIELD=VALUE[,VALUE]")
        values = tuple(float(x) for x in text.split(","))
        out[key] = values if len(values) > 1 else values[0]
    return out


def analyse_speed(
    model: str, speed: float, control: dict | None = None, swing_start: bool = False, near_zero: float = NEAR_ZERO
) -> dict:
    """The mode structure of ``model`` at one retraction speed, as a JSON-ready dict
    (``control``: realistic controller changes; ``swing_start``: add the realistic map in
    swing-start energy, stance angle and time)."""
    from symbolic.fixed_point import FixedPointNotFound, fixed_point
    from symbolic.realistic_walker import GaitDesignFailed
    from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters

    try:
        if model == "simple":
            if control:
                raise ValueError("--control changes the realistic controller only")
            walker = SimpleWalker(SimpleWalkerParameters(retraction_speed=speed))
        elif model == "realistic":
            from symbolic.realistic_probe import ControlVariant

            walker = ControlVariant.of(**(control or {}))(speed)
        else:
            raise ValueError(f"unknown model {model!r}; choose simple or realistic")
        fp = fixed_point(walker)
    except (GaitDesignFailed, FixedPointNotFound) as exc:
        return {"speed": speed, "failure": exc.reason}
    structure = mode_structure(walker, fp, near_zero)
    out = {"speed": speed, "fixed_point": dict(zip(walker.state_names, fp.state.tolist())), **structure.as_dict()}
    if swing_start and model == "realistic":
        from symbolic.realistic_probe import (
            REDUCED,
            REDUCED_LABELS,
            SWING_START_NAMES,
            swing_start_jacobian,
        )

        rows = [SWING_START_NAMES.index(n) for n in REDUCED]
        F = swing_start_jacobian(walker, fp.state)[rows]
        F[REDUCED.index("swing_start_time")] /= walker.nominal_step_time  # the time in T*
        reduced = in_coordinates(structure.A, F, REDUCED_LABELS)
        out["swing_start_map"] = reduced.as_dict()
        out["swing_start_plane"] = image_plane(reduced, 0).as_dict()
    return out


def _print_text(result: dict, out=sys.stdout):
    s = result["speed"]
    if "failure" in result:
        print(f"speed {s:+.3f}: no gait ({result['failure']})", file=out)
        return
    names = result["state_names"]
    print(
        f"speed {s:+.3f}: rank {result['rank']}, singular values "
        + " ".join(f"{x:.4g}" for x in result["singular_values"]),
        file=out,
    )
    print("   invariants c1..cn " + " ".join(f"{x:+.4g}" for x in result["invariants"]), file=out)
    for m in result["modes"]:
        re, im = m["multiplier"]
        vec = " ".join(f"{k}={(v[0] if isinstance(v, list) else v):+.3f}" for k, v in m["eigenvector"].items())
        print(f"   {m['kind']:11s} {re:+.4f}{im:+.4f}j  {vec}", file=out)
    if result["zero_columns"]:
        print(f"   zero columns: {', '.join(result['zero_columns'])}", file=out)
    for a, b, r in result["parallel_columns"]:
        print(f"   parallel columns: {a} = {r:.4g} x {b}", file=out)
    print("   columns of A (d next / d input):", file=out)
    for n in names:
        print(f"      d/d{n:12s} " + " ".join(f"{result['columns'][n][m]:+9.4f}" for m in names), file=out)
    if "swing_start_map" in result:
        red = result["swing_start_map"]
        print(f"   map in {', '.join(red['names'])} (residual {red['residual']:.1e}):", file=out)
        for row in red["M"]:
            print("      " + " ".join(f"{x:+8.4f}" for x in row), file=out)
        print(
            "   pair minors (sum c2) and loop gains: "
            + "; ".join(f"{k}: {v['minor']:+.4f} (loop {v['loop_gain']:+.4f})" for k, v in red["pair_minors"].items()),
            file=out,
        )
        plane = result["swing_start_plane"]
        terms = " + ".join(f"{c:+.3f} {n}" for n, c in plane["coefficients"].items())
        miss = plane["residual"]
        print(f"   image plane: {plane['dependent']} = {terms} (miss {miss:.1e}); the map on it:", file=out)
        for row in plane["reduced"]["M"]:
            print("      " + " ".join(f"{x:+8.4f}" for x in row), file=out)
        if plane["row_ratios"] is not None:
            print(
                "   row ratios (equal: one combination read) " + " ".join(f"{x:+.4f}" for x in plane["row_ratios"]),
                file=out,
            )


def main(argv=None) -> int:
    from .cli import run

    return run("python -m linsys.mode_structure", _main, argv)


def _main(argv=None) -> int:
    from .cli import Parser, dump_json, finite, join_negative_values, parse_speeds

    p = Parser(prog="python -m linsys.mode_structure", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", choices=("simple", "realistic"), default="realistic")
    p.add_argument(
        "--speeds",
        type=parse_speeds,
        default=parse_speeds("-1.2,-0.9,-0.6,-0.3,0,0.3"),
        help="normalized retraction speeds: a comma list or START:STOP:STEP",
    )
    p.add_argument(
        "--control",
        nargs="*",
        metavar="FIELD=VALUE",
        help="realistic controller changes, e.g. extra_knot=0.45,0.75 hip_gains=150,8",
    )
    p.add_argument(
        "--swing-start",
        action="store_true",
        help="realistic: also the map in swing-start time, energy and stance angle",
    )
    p.add_argument(
        "--near-zero",
        type=finite("near-zero", positive=True),
        default=NEAR_ZERO,
        help="|multiplier| below which a mode is near-zero",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    args = p.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    try:
        control = _parse_control(args.control)
    except (argparse.ArgumentTypeError, ValueError) as exc:
        p.error(str(exc))
    results = [analyse_speed(args.model, float(s), control, args.swing_start, args.near_zero) for s in args.speeds]
    if args.json:
        dump_json({"model": args.model, "control": control, "speeds": results}, indent=1)
    else:
        for r in results:
            _print_text(r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
