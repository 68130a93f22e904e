"""LaTeX from CasADi expressions, so that the notebooks show the equations the code uses.

``to_sympy(expr)`` walks a CasADi SX expression graph (its operations, their arguments,
symbols and constants) and rebuilds it in SymPy, which can simplify it (CasADi keeps
the derivation's raw form: products of sines and cosines that cancel).
``latex(expr, names)`` writes it as LaTeX, simplified by SymPy when SymPy is installed
(the ``test`` and ``notebooks`` extras have it) and printed directly otherwise, with
symbol names mapped by ``names`` (for example ``{"thetadot": r"\\dot\\theta"}``).  The
operations covered are those our derivations produce (arithmetic, powers, the
trigonometric and exponential functions, minimum and maximum); anything else raises a
``ValueError`` naming the operation.  ``show(label, expr)`` displays it in a notebook
(IPython's Math) and prints it elsewhere.
"""
from __future__ import annotations

import casadi as ca

# precedence: higher binds tighter
_ADD, _MUL, _UNARY, _POW, _ATOM = 1, 2, 3, 4, 5

_FUNCTIONS = {ca.OP_SIN: r"\sin", ca.OP_COS: r"\cos", ca.OP_TAN: r"\tan", ca.OP_ASIN: r"\arcsin",
              ca.OP_ACOS: r"\arccos", ca.OP_ATAN: r"\arctan", ca.OP_EXP: r"\exp", ca.OP_LOG: r"\log",
              ca.OP_SINH: r"\sinh", ca.OP_COSH: r"\cosh", ca.OP_TANH: r"\tanh"}


def _number(value: float) -> str:
    if value == int(value) and abs(value) < 1e6:
        return str(int(value))
    return f"{value:.6g}".replace("e-0", "e-").replace("e+0", "e")


def _latex(e: ca.SX, names: dict, depth: int) -> tuple:
    """``(text, precedence)`` of a scalar SX."""
    if depth > 400:
        raise ValueError("expression too deep to print")
    if e.is_symbolic():
        name = e.name()
        return names.get(name, name), _ATOM
    if e.is_constant():
        value = float(e)
        return _number(value), (_ATOM if value >= 0 else _UNARY)
    op = e.op()
    args = [_latex(e.dep(i), names, depth + 1) for i in range(e.n_dep())]

    def wrap(arg, level):
        text, prec = arg
        return f"\\left({text}\\right)" if prec < level else text

    if op == ca.OP_ADD:
        right = args[1][0]
        sign = "" if right.startswith("-") else "+"
        return f"{wrap(args[0], _ADD)} {sign} {wrap(args[1], _ADD)}", _ADD
    if op == ca.OP_SUB:
        return f"{wrap(args[0], _ADD)} - {wrap(args[1], _MUL)}", _ADD
    if op == ca.OP_MUL:
        return f"{wrap(args[0], _MUL)} \\, {wrap(args[1], _MUL + 0.5)}", _MUL
    if op == ca.OP_DIV:
        return f"\\frac{{{args[0][0]}}}{{{args[1][0]}}}", _ATOM
    if op == ca.OP_NEG:
        return f"-{wrap(args[0], _MUL + 0.5)}", _UNARY
    if op == ca.OP_TWICE:
        return f"2 \\, {wrap(args[0], _MUL + 0.5)}", _MUL
    if op == ca.OP_INV:
        return f"\\frac{{1}}{{{args[0][0]}}}", _ATOM
    if op == ca.OP_SQ:
        return f"{wrap(args[0], _ATOM)}^{{2}}", _POW
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        return f"{wrap(args[0], _ATOM)}^{{{args[1][0]}}}", _POW
    if op == ca.OP_SQRT:
        return f"\\sqrt{{{args[0][0]}}}", _ATOM
    if op == ca.OP_FABS:
        return f"\\left|{args[0][0]}\\right|", _ATOM
    if op in _FUNCTIONS:
        return f"{_FUNCTIONS[op]}\\left({args[0][0]}\\right)", _ATOM
    if op == ca.OP_FMIN:
        return f"\\min\\left({args[0][0]}, {args[1][0]}\\right)", _ATOM
    if op == ca.OP_FMAX:
        return f"\\max\\left({args[0][0]}, {args[1][0]}\\right)", _ATOM
    if op == ca.OP_ATAN2:
        return f"\\operatorname{{atan2}}\\left({args[0][0]}, {args[1][0]}\\right)", _ATOM
    raise ValueError(f"no LaTeX for CasADi operation code {op} in {e}")


def _sympy_scalar(e: ca.SX, sp, cache: dict):
    key = str(e) if e.is_symbolic() or e.is_constant() else None
    if e.is_symbolic():
        return cache.setdefault(key, sp.Symbol(e.name(), real=True))
    if e.is_constant():
        value = float(e)
        return sp.Integer(int(value)) if value == int(value) else sp.Float(value)
    op = e.op()
    a = [_sympy_scalar(e.dep(i), sp, cache) for i in range(e.n_dep())]
    table = {ca.OP_ADD: lambda: a[0] + a[1], ca.OP_SUB: lambda: a[0] - a[1], ca.OP_MUL: lambda: a[0] * a[1],
             ca.OP_DIV: lambda: a[0] / a[1], ca.OP_NEG: lambda: -a[0], ca.OP_TWICE: lambda: 2 * a[0],
             ca.OP_INV: lambda: 1 / a[0], ca.OP_SQ: lambda: a[0] ** 2, ca.OP_POW: lambda: a[0] ** a[1],
             ca.OP_CONSTPOW: lambda: a[0] ** a[1], ca.OP_SQRT: lambda: sp.sqrt(a[0]), ca.OP_FABS: lambda: sp.Abs(a[0]),
             ca.OP_SIN: lambda: sp.sin(a[0]), ca.OP_COS: lambda: sp.cos(a[0]), ca.OP_TAN: lambda: sp.tan(a[0]),
             ca.OP_ASIN: lambda: sp.asin(a[0]), ca.OP_ACOS: lambda: sp.acos(a[0]), ca.OP_ATAN: lambda: sp.atan(a[0]),
             ca.OP_EXP: lambda: sp.exp(a[0]), ca.OP_LOG: lambda: sp.log(a[0]), ca.OP_FMIN: lambda: sp.Min(a[0], a[1]),
             ca.OP_FMAX: lambda: sp.Max(a[0], a[1]), ca.OP_ATAN2: lambda: sp.atan2(a[0], a[1]),
             ca.OP_SINH: lambda: sp.sinh(a[0]), ca.OP_COSH: lambda: sp.cosh(a[0]), ca.OP_TANH: lambda: sp.tanh(a[0])}
    if op not in table:
        raise ValueError(f"no SymPy form for CasADi operation code {op} in {e}")
    return table[op]()


def to_sympy(expr):
    """The SymPy form of a CasADi SX scalar (an expression) or matrix (a ``Matrix``)."""
    import sympy as sp

    expr, cache = ca.SX(expr), {}
    if expr.is_scalar():
        return _sympy_scalar(expr, sp, cache)
    return sp.Matrix(expr.size1(), expr.size2(),
                     lambda i, j: _sympy_scalar(expr[int(i), int(j)], sp, cache))


def latex(expr, names: dict | None = None, simplify: bool = True) -> str:
    """LaTeX of a CasADi SX scalar, vector or matrix (a ``bmatrix``)."""
    expr = ca.SX(expr)
    names = names or {}
    try:
        import sympy as sp
    except ImportError:
        sp = None
    if sp is not None:
        form = to_sympy(expr)
        if simplify:
            form = form.applyfunc(sp.simplify) if isinstance(form, sp.MatrixBase) else sp.simplify(form)
        symbols = {s: names[s.name] for s in form.free_symbols if s.name in names}
        return sp.latex(form, symbol_names=symbols, mat_delim="[")
    if expr.is_scalar():
        return _latex(expr, names, 0)[0]
    rows = []
    for i in range(expr.size1()):
        rows.append(" & ".join(_latex(expr[i, j], names, 0)[0] for j in range(expr.size2())))
    return "\\begin{bmatrix}" + " \\\\ ".join(rows) + "\\end{bmatrix}"


def show(label: str, expr, names: dict | None = None, simplify: bool = True) -> str:
    """Display ``label = expr`` (IPython's Math in a notebook, text elsewhere); returns the LaTeX."""
    text = f"{label} = {latex(expr, names, simplify)}"
    try:
        from IPython import get_ipython
        from IPython.display import Math, display

        if get_ipython() is not None:
            display(Math(text))
            return text
    except ImportError:
        pass
    print(text)
    return text


__all__ = ["latex", "show", "to_sympy"]
