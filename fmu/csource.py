"""What the C generators share (:mod:`fmu.codegen`, :mod:`fmu.stage`, :mod:`fmu.nesting`,
:mod:`fmu.export`): the error they raise, C literals, SymPy's C99 printer with the blocks'
symbols mapped to array elements, the key of a block's structure, and the C of a plan's
connections (:meth:`cosim.plan.ExecutionPlan.transfers`)."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Iterable

from blocks.lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


class ExportError(ValueError):
    """A system cannot be turned into C / an FMU; the message names the part at fault."""


@dataclass
class ComponentLayout:
    """A component in the flat C arrays: its equations (``block``: a Block, or the stand-in
    of a nested FMU) and its offsets in P, X, U and Y (:class:`cosim.plan.Layout`)."""

    name: str
    block: object
    p_off: int
    x_off: int
    u_off: int
    y_off: int


def c_float(value: float) -> str:
    """``value`` as a C double literal that reads back as the same double (ExportError for a
    NaN or an infinity: they have no literal)."""
    value = float(value)
    if not math.isfinite(value):
        raise ExportError(f"cannot write non-finite constant {value!r} into C")
    text = repr(value)
    return text if re.search(r"[.eE]", text) else text + ".0"


def c_string(text: str) -> str:
    """``text`` as a C string literal."""
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_array(ctype: str, name: str, values: Iterable, n: int) -> str:
    """A constant C array definition of at least one element (C has no empty arrays)."""
    values = list(values) or ["0"]
    body = ",\n    ".join(", ".join(str(x) for x in values[i:i + 6])
                          for i in range(0, len(values), 6))
    return f"const {ctype} {name}[{max(n, 1)}] = {{\n    {body}\n}};"


def block_key(block) -> tuple:
    """Blocks with equal keys have the same equations (:meth:`blocks.block.Block.structure`)."""
    return (type(block), block.structure())


def transfer_lines(transfers, what: str = "U", src: str = "Y", offsets: bool = True) -> list:
    """C lines applying the plan's ``transfers`` (:class:`cosim.plan.Transfer`): ``what[j] =
    src[i]`` for a copy, else ``src[i] * gain + offset`` (the rule is the Transfer's; without
    ``offsets`` the offset is left out: the directional derivative of the connection)."""
    lines = []
    for tr in transfers:
        rhs = f"{src}[{tr.source}]" if tr.gain == 1 else f"{src}[{tr.source}] * {c_float(tr.gain)}"
        if offsets and tr.offset != 0:
            rhs += f" + {c_float(tr.offset)}"
        lines.append(f"    {what}[{tr.target}] = {rhs};")
    return lines


#: SymPy functions -> the portable math functions of fmu/runtime/sk_math.c, which compute the
#: same bits on every platform (libm's differ between glibc, msvcrt and MinGW-w64 in the last
#: bit). Exact in IEEE 754, so libm's everywhere: sqrt, fabs, floor, ceil, fmin, fmax. The
#: rest SymPy's C99 printer knows (log10, log2, exp2, expm1, log1p, cbrt, hypot, erf, erfc,
#: gamma, loggamma, asinh, acosh, atanh) stay libm's: no block uses them, and their last bit
#: may differ between platforms (docs/fmu-export.md, "Math functions").
PORTABLE_FUNCTIONS = {name: f"sk_{name}" for name in (
    "sin", "cos", "tan", "exp", "log", "sinh", "cosh", "tanh", "atan", "atan2", "asin",
    "acos")}


class CPrinter:
    """SymPy's C99 printer with the blocks' symbols mapped to C names (``names``: symbol ->
    text such as ``X[3]``), integers printed as doubles, Piecewise as nested ``?:``, and the
    elementary functions and powers as the portable ``sk_*`` of fmu/runtime/sk_math.c.
    SymPy's ``C99CodePrinter`` is mixed in when the first printer is made, so importing this
    module imports no SymPy."""

    def __new__(cls, *args, **kwargs):
        if cls is CPrinter:
            cls = _sympy_c_printer()
        return super().__new__(cls)

    def __init__(self, names: dict):
        super().__init__({"user_functions": PORTABLE_FUNCTIONS})
        self.symbol_names = names
        #: (Piecewise, slot) -> [(C name, expression)]: assignments evaluated first where
        #: that branch is (slot ("e", k): the expression of the k-th pair, ("c", k): its
        #: condition), as ``(a = ..., b = ..., branch)``: values only one branch needs
        self.branch_assignments: dict = {}

    def _print_Symbol(self, expr):
        if expr in self.symbol_names:
            return self.symbol_names[expr]
        return super()._print_Symbol(expr)

    def _print_Integer(self, expr):
        # doubles everywhere: no integer division in ((c) ? 1 : 0) / ((d) ? 2 : 3)
        return f"{int(expr)}.0"

    def _print_Pow(self, expr):
        """x**-1 as 1.0/x and x**(1/2) as sqrt(x) (exact in IEEE 754, as SymPy prints them);
        every other power as ``sk_pow`` (also x**(1/3), which SymPy would print as cbrt: a
        negative base gives NaN, as in the Python engines' numpy power)."""
        if expr.exp.is_number and float(expr.exp) in (-1.0, 0.5):
            return super()._print_Pow(expr)
        return f"sk_pow({self._print(expr.base)}, {self._print(expr.exp)})"

    def _print_Piecewise(self, expr):
        """Nested ``?:`` on one line (SymPy's own spreads each branch over lines)."""
        if expr.args[-1].cond != sp.true:
            raise ExportError(f"Piecewise without a default (True) branch cannot be written "
                              f"as C: {expr}")
        def branch(slot, value):
            text = self._print(value)
            assigned = self.branch_assignments.get((expr, slot))
            if assigned:
                text = ", ".join([*(f"{n} = {self._print(v)}" for n, v in assigned), text])
            return text

        last = len(expr.args) - 1
        text = branch(("e", last), expr.args[-1].expr)
        for k in reversed(range(last)):
            e, c = expr.args[k]
            cond = self._print(c) if k == 0 else branch(("c", k), c)
            text = f"(({cond}) ? ({branch(('e', k), e)}) : ({text}))"
        return text


@lru_cache(maxsize=1)
def _sympy_c_printer() -> type:
    """CPrinter with SymPy's C99 printer behind it (its methods call it through super())."""
    from sympy.printing.c import C99CodePrinter
    return type("CPrinter", (CPrinter, C99CodePrinter),
                {"__module__": __name__, "__doc__": CPrinter.__doc__})


def kept(table: dict, key, make, size: int = 64):
    """``table[key]``, made by ``make()`` if missing; the oldest entry goes when full."""
    if key not in table:
        if len(table) >= size:
            del table[next(iter(table))]
        table[key] = make()
    return table[key]


__all__ = ["ExportError", "ComponentLayout", "c_float", "c_string", "c_array", "block_key",
           "transfer_lines", "CPrinter", "kept"]
