"""LaTeX from CasADi expressions, so that the notebooks show the equations the code uses.

``to_sympy(expr)`` walks a CasADi SX expression graph (its operations, their arguments,
symbols and constants) and rebuilds it in SymPy, which can simplify it (CasADi keeps
the derivation's raw form: products of sines and cosines that cancel).
``latex(expr, names)`` writes it as LaTeX (SymPy's printer; the ``test`` and
``notebooks`` extras install SymPy), simplified unless asked not to, with symbol names
mapped by ``names`` (for example ``{"thetadot": r"\\dot\\theta"}``).  The operations
covered are those our derivations produce (arithmetic, powers, the trigonometric,
hyperbolic and exponential functions, minimum and maximum); anything else raises a
``ValueError`` naming the operation.  ``show(label, expr)`` displays it in a notebook
(IPython's Math) and prints it elsewhere.
"""

from __future__ import annotations

import casadi as ca


def _sympy(name: str):
    try:
        import sympy
    except ImportError:
        raise ImportError(f"symbolic.latex.{name} needs SymPy: pip install '.[notebooks]' (or '.[test]')") from None
    return sympy


def _sympy_scalar(e: ca.SX, sp, cache: dict):
    if e.is_symbolic():
        return cache.setdefault(e.name(), sp.Symbol(e.name(), real=True))
    if e.is_constant():
        value = float(e)
        return sp.Integer(int(value)) if value == int(value) else sp.Float(value)
    op = e.op()
    a = [_sympy_scalar(e.dep(i), sp, cache) for i in range(e.n_dep())]
    table = {
        ca.OP_ADD: lambda: a[0] + a[1],
        ca.OP_SUB: lambda: a[0] - a[1],
        ca.OP_MUL: lambda: a[0] * a[1],
        ca.OP_DIV: lambda: a[0] / a[1],
        ca.OP_NEG: lambda: -a[0],
        ca.OP_TWICE: lambda: 2 * a[0],
        ca.OP_INV: lambda: 1 / a[0],
        ca.OP_SQ: lambda: a[0] ** 2,
        ca.OP_POW: lambda: a[0] ** a[1],
        ca.OP_CONSTPOW: lambda: a[0] ** a[1],
        ca.OP_SQRT: lambda: sp.sqrt(a[0]),
        ca.OP_FABS: lambda: sp.Abs(a[0]),
        ca.OP_SIN: lambda: sp.sin(a[0]),
        ca.OP_COS: lambda: sp.cos(a[0]),
        ca.OP_TAN: lambda: sp.tan(a[0]),
        ca.OP_ASIN: lambda: sp.asin(a[0]),
        ca.OP_ACOS: lambda: sp.acos(a[0]),
        ca.OP_ATAN: lambda: sp.atan(a[0]),
        ca.OP_EXP: lambda: sp.exp(a[0]),
        ca.OP_LOG: lambda: sp.log(a[0]),
        ca.OP_FMIN: lambda: sp.Min(a[0], a[1]),
        ca.OP_FMAX: lambda: sp.Max(a[0], a[1]),
        ca.OP_ATAN2: lambda: sp.atan2(a[0], a[1]),
        ca.OP_SINH: lambda: sp.sinh(a[0]),
        ca.OP_COSH: lambda: sp.cosh(a[0]),
        ca.OP_TANH: lambda: sp.tanh(a[0]),
    }
    if op not in table:
        raise ValueError(f"no SymPy form for CasADi operation code {op} in {e}")
    return table[op]()


def to_sympy(expr):
    """The SymPy form of a CasADi SX scalar (an expression) or matrix (a ``Matrix``)."""
    sp = _sympy("to_sympy")
    expr, cache = ca.SX(expr), {}
    if expr.is_scalar():
        return _sympy_scalar(expr, sp, cache)
    return sp.Matrix(expr.size1(), expr.size2(), lambda i, j: _sympy_scalar(expr[int(i), int(j)], sp, cache))


def latex(expr, names: dict | None = None, simplify: bool = True) -> str:
    """LaTeX of a CasADi SX scalar, vector or matrix (a ``bmatrix``)."""
    sp = _sympy("latex")
    names = names or {}
    form = to_sympy(expr)
    if simplify:
        form = form.applyfunc(sp.simplify) if isinstance(form, sp.MatrixBase) else sp.simplify(form)
    symbols = {s: names[s.name] for s in form.free_symbols if s.name in names}
    return sp.latex(form, symbol_names=symbols, mat_delim="[")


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
