"""Symbolic primitives for discontinuities: every block writes sign, saturation and case
selection with these, never with a Python ``if`` on a value, so that numeric code, Jacobians,
feedthrough and generated C all see the same expression."""
from __future__ import annotations
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


def smooth_sign(v, width):
    """sgn(v) regularized as tanh(v / width); width [unit of v] > 0.

    Chosen over exact sign with event handling because the wheel velocities cross zero all
    the time (lateral wheel speeds are ~0 on a straight line): an event per crossing would
    chatter. tanh keeps v * sgn(v) >= 0, so friction never does positive work.
    """
    return sp.tanh(v / width)


def saturate(value, lower, upper):
    """value clipped to [lower, upper], as a Piecewise (differentiable away from the corners)."""
    return sp.Piecewise((lower, value < lower), (upper, value > upper), (value, True))


def positive_part(value):
    """max(value, 0) as a Piecewise."""
    return sp.Piecewise((value, value > 0), (0, True))


def select(*cases):
    """Piecewise from (expression, condition) pairs; the last condition may be True."""
    return sp.Piecewise(*cases)


def _order_relations() -> tuple:
    """SymPy's order relations (a function: SymPy is imported where it is used, not at import
    time, blocks.lazy)."""
    return (sp.StrictLessThan, sp.LessThan, sp.StrictGreaterThan, sp.GreaterThan)


def switching_functions(exprs, fixed) -> list:
    """The switching functions of the Piecewise conditions in ``exprs``: for each comparison
    ``a < b`` (or <=, >, >=) in a condition, g = a - b, whose sign change is where the case
    changes (a state event: a saturation's onset or end, a ``select`` switching). Comparisons
    of ``fixed`` symbols only (time and parameters: time events, declared apart, or
    constants) are left out, and so is a g that is another's or its negative. In the order
    of ``exprs``, then of SymPy's sort key: the same list for the same expressions."""
    fixed = set(fixed)
    out: list = []
    for e in exprs:
        for pw in sorted(sp.sympify(e).atoms(sp.Piecewise), key=sp.default_sort_key):
            for _, cond in pw.args:
                if cond in (sp.true, sp.false):
                    continue
                order = _order_relations()
                rels = cond.atoms(*order) if not isinstance(cond, order) else {cond}
                for rel in sorted(rels, key=sp.default_sort_key):
                    if rel.free_symbols <= fixed:
                        continue
                    g = rel.lhs - rel.rhs
                    if any(sp.expand(g - h) == 0 or sp.expand(g + h) == 0 for h in out):
                        continue
                    out.append(g)
    return out
