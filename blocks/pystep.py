"""One classical RK4 step of a block's state equations, generated as straight-line Python.

The Python engine's hot path. ``rk4_step(f, ...)`` (cosim.component) calls the generated
derivative function four times and builds the stage states as lists; here the derivative code
is printed inline for each stage from the block's symbolic derivatives (one common-subexpression
elimination, the same code in every stage), so a step allocates no intermediate lists and calls
no Python function, and what depends on the held inputs and the parameters alone (common
subexpressions, any whole subexpression, the held terms of a sum and factors of a product) is
computed once per step, not per stage. The stages are those of :mod:`blocks.rk4` (the one definition of
RK4's operation order), printed per element; the derivatives' sums and products may be printed
in another term order than lambdify's, so results agree with ``rk4_step`` to rounding.
"""
from __future__ import annotations

import math
from functools import lru_cache

from .lazy import lazy
from .rk4 import HALF, SIXTH, STAGES, UPDATE, element

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none

# the printer settings sympy.lambdify uses for modules="math"
_PRINTER = dict(fully_qualified_modules=False, inline=True, allow_unknown_functions=True,
                user_functions={})


class _Printer:
    """Prints the block's symbols under the step's variable names (SymPy's
    ``PythonCodePrinter`` mixed in when the first is made: importing this module imports no
    SymPy)."""

    def __new__(cls, *args, **kwargs):
        if cls is _Printer:
            cls = _sympy_printer()
        return super().__new__(cls)

    def __init__(self, names: dict):
        super().__init__(_PRINTER)
        self._names = names

    def _print_Symbol(self, expr):
        return self._names.get(expr) or super()._print_Symbol(expr)


@lru_cache(maxsize=1)
def _sympy_printer() -> type:
    from sympy.printing.pycode import PythonCodePrinter
    return type("_Printer", (_Printer, PythonCodePrinter), {"__module__": __name__})


def rk4_source(eq, name: str = "rk4") -> str:
    """Source of ``name(t, x, u, p, h) -> list``: x after one RK4 step of h [s] from (t, x)
    with u and p held, for the :class:`blocks.block.Equations` ``eq``."""
    n = len(eq.state_symbols)
    names = {eq.time: "tz"}
    names.update({s: f"z{i}" for i, s in enumerate(eq.state_symbols)})
    names.update({s: f"u{i}" for i, s in enumerate(eq.input_symbols)})
    names.update({s: f"p{i}" for i, s in enumerate(eq.parameter_symbols)})
    temps, reduced = sp.cse(list(eq.derivative_exprs))  # as lambdify(cse=True) does
    printer = _Printer(names)
    # Temporaries of inputs and parameters alone are the same in all four stages: computed once.
    moving = {eq.time, *eq.state_symbols}
    held, body, moved = [], [], []
    for sym, expr in temps:
        if expr.free_symbols & moving:
            moving.add(sym)
            moved.append((sym, expr))
        else:
            held.append(f"    {printer.doprint(sym)} = {printer.doprint(expr)}")
    # whole subexpressions of held values inside the moving ones: also computed once per step
    lifted: dict = {}

    def lift(expr):
        if not expr.args:
            return expr
        if not expr.free_symbols & moving and not expr.is_number and \
                isinstance(expr, (sp.Expr, sp.logic.boolalg.Boolean)):
            if expr not in lifted:
                lifted[expr] = sp.Symbol(f"hw{len(lifted)}")
                held.append(f"    hw{len(lifted) - 1} = {printer.doprint(expr)}")
            return lifted[expr]
        args = [sp.Pow(lift(a.base), a.exp) if expr.is_Mul and a.is_Pow and a.exp.is_negative
                else lift(a) for a in expr.args]  # a divisor stays one: x / p, not x * (1/p)
        if expr.is_Add or expr.is_Mul:  # the held terms (factors) of a sum (product): one
            kept = [a for a in args if a.free_symbols & moving
                    or (expr.is_Mul and a.is_Pow and a.exp.is_negative)]
            fixed = [a for a in args if not any(a is k for k in kept)]
            if len(fixed) > 1 and not all(a.is_number for a in fixed):
                args = [lift(expr.func(*fixed))] + kept
        same = len(args) == len(expr.args) and all(a == b for a, b in zip(args, expr.args))
        return expr if same else expr.func(*args)

    body = [f"    {printer.doprint(sym)} = {printer.doprint(lift(expr))}" for sym, expr in moved]
    reduced = [lift(expr) for expr in reduced]
    lines = [f"def {name}(t, x, u, p, h):"]
    for count, prefix, source in ((n, "s", "x"), (len(eq.input_symbols), "u", "u"),
                                  (len(eq.parameter_symbols), "p", "p")):
        if count:
            lines.append(f"    [{', '.join(f'{prefix}{i}' for i in range(count))}] = {source}")
    lines += held + [f"    h2 = {HALF}"]

    def of(i):  # the names of element i in the step
        return {"x": f"s{i}", **{f"k{k}": f"k{k}_{i}" for k in range(1, 5)}}

    for k, (time, state) in enumerate(STAGES, start=1):
        lines.append(f"    tz = {time}")
        lines += [f"    z{i} = {element(state, of(i))}" for i in range(n)]
        lines += body
        lines += [f"    k{k}_{i} = {printer.doprint(expr)}" for i, expr in enumerate(reduced)]
    lines.append(f"    h6 = {SIXTH}")
    lines.append("    return [" + ", ".join(element(UPDATE, of(i)) for i in range(n)) + "]")
    return "\n".join(lines) + "\n"


def rk4_function(eq):
    """The compiled function of :func:`rk4_source` (math functions as lambdify's 'math')."""
    namespace = {k: getattr(math, k) for k in dir(math) if not k.startswith("_")}
    exec(compile(rk4_source(eq), f"<rk4 step of {len(eq.state_symbols)} states>", "exec"),
         namespace)
    return namespace["rk4"]


__all__ = ["rk4_source", "rk4_function"]
