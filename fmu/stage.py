"""The stage of a fused system without nested FMUs, as straight-line C per connected part.

``sk_stage(t, X, ...)`` is one stage of :class:`cosim.engines.MonolithicEngine`: every output
in the master's schedule order, every connected input and every state derivative, from one
``sympy.cse`` per connected part of the system (components linked by connections), so a
subexpression is computed once per stage, within a block and across blocks.
``sk_derivatives_only`` is the same code cut down to what the state derivatives need (the
outputs that feed them through connections; no stores to Y or U): the runtime's RK4 stages
that no one reads the outputs of. Its values are those of sk_stage bit for bit (the same
lines of the same elimination, only fewer). Their
subexpressions of fixed parameters only go to ``sk_constants`` and those of time and fixed
parameters only to ``sk_time_functions``, which the runtime evaluates less often;
``sk_derivative_time_functions`` is that cut down to the time functions sk_derivatives_only
reads (the brush's force magnitudes and contact geometry feed outputs only). Copies of a
part with the same structure (N loops in one System) share one generated text, re-indexed.
:func:`stage_source` is what :class:`fmu.codegen.FusedModel` calls; the groups, their order
and the connections are the plan's (:mod:`cosim.plan`).
"""
from __future__ import annotations

import re
from typing import Optional, Sequence

import sympy as sp

from .csource import ComponentLayout, CPrinter, block_key, kept
from .stage_cut import unused_line

def _parts(model) -> list[list[str]]:
    """The components grouped in connected parts (no connection leaves a part), each in
    component order, the parts in the order of their first components."""
    root = {c: c for c in model.layouts}

    def find(c):
        while root[c] != c:
            c = root[c]
        return c

    for tr in model.plan.transfers:
        root[find(tr.target_component)] = find(tr.source_component)
    parts: dict[str, list[str]] = {}
    for c in model.layouts:
        parts.setdefault(find(c), []).append(c)
    return list(parts.values())


def stage_source(model) -> tuple[str, int, int]:
    """(C of ``sk_constants``, ``sk_time_functions``, ``sk_stage``, ``sk_derivatives_only``
    and ``sk_derivative_time_functions``, number of constants, number of time functions) of a
    FusedModel:
    each connected part's stage functions from the code of its structure (one ``sympy.cse``
    per distinct structure: N copies of a loop cost one), re-indexed into the model's arrays;
    the ``sk_`` functions call them all."""
    C, calls = [], tuple([] for _ in _STAGE_FUNCTIONS)
    nk = ntf = 0
    for n, members in enumerate(_parts(model)):
        part = _Part(model, members, nk, ntf)
        code = kept(_TEMPLATES, part.key, lambda: _Stage(part).source())
        *bodies, part_nk, part_ntf = code
        C.append(f"/* ---- connected part {n}: {', '.join(members)} ---- */")
        for (name, signature, args), body, call in zip(_STAGE_FUNCTIONS, bodies, calls):
            C += [f"static void part{n}_{name}({signature})", "{",
                  *(part.reindex(line) for line in body), unused_line(args), "}", ""]
            call.append(f"    part{n}_{name}({args});")
        nk, ntf = nk + part_nk, ntf + part_ntf
    for (name, signature, args), call, comment in zip(_STAGE_FUNCTIONS, calls,
                                                       _STAGE_COMMENTS):
        C += [comment, f"void sk_{name}({signature})", "{", *call, unused_line(args), "}", ""]
    return "\n".join(C), nk, ntf



#: the stage functions of a model (sk_<name>) and of each connected part (part<n>_<name>)
_STAGE_FUNCTIONS = (
    ("constants", "const double *P, double *K", "P, K"),
    ("time_functions", "double t, const double *P, const double *K, double *TF", "t, P, K, TF"),
    ("stage", "double t, const double *X, double *U, double *Y, const double *P, "
              "const double *K, const double *TF, double *DX", "t, X, U, Y, P, K, TF, DX"),
    ("derivatives_only", "double t, const double *X, const double *U, const double *P, "
                         "const double *K, const double *TF, double *DX", "t, X, U, P, K, TF, DX"),
    ("derivative_time_functions", "double t, const double *P, const double *K, double *TF",
     "t, P, K, TF"))
_STAGE_COMMENTS = (
    "/* the subexpressions of fixed parameters only: computed before the model runs */",
    "/* the subexpressions of time and fixed parameters only, at time t */",
    "/* outputs in schedule order, connected inputs and state derivatives at (t, X) */",
    "/* the state derivatives at (t, X) alone: sk_stage's lines that they need */",
    "/* the time functions sk_derivatives_only reads, at time t: sk_time_functions' lines that\n"
    "   they need (the others are left as they were) */")

#: _Stage.source per part structure (N copies of a loop, or a sweep's systems, share one)
_TEMPLATES: dict = {}


class _Part:
    """A connected part of a FusedModel laid out on its own (offsets from 0, as if it were the
    whole model): its stage code depends only on ``key``, and ``reindex`` moves that code into
    the model's arrays (constants and time functions after those of the previous parts)."""

    _INDEXED = re.compile(r"\b(DX|X|U|Y|P|K|TF)\[(\d+)\]")

    def __init__(self, model, members: list[str], k_off: int, tf_off: int):
        self.layouts: dict[str, ComponentLayout] = {}
        index = {"P": [], "X": [], "U": [], "Y": []}  # local index -> the model's
        for cname in members:
            lay, b = model.layouts[cname], model.layouts[cname].block
            self.layouts[cname] = ComponentLayout(cname, b, len(index["P"]), len(index["X"]),
                                                  len(index["U"]), len(index["Y"]))
            for arr, off, n in (("P", lay.p_off, len(b.equations.parameters)),
                                ("X", lay.x_off, b.n_states), ("U", lay.u_off, b.n_inputs),
                                ("Y", lay.y_off, b.n_outputs)):
                index[arr] += range(off, off + n)
        local = {arr: {g: k for k, g in enumerate(ix)} for arr, ix in index.items()}
        self.NY = len(index["Y"])
        # the plan's transfers into the part, in local indices
        self.driver = {local["U"][j]: tr._replace(target=local["U"][j],
                                                  source=local["Y"][tr.source])
                       for j, tr in model.driver.items() if j in local["U"]}
        self.exposed_p = {local["P"][p] for p in model.exposed_p if p in local["P"]}
        self.groups = [g for g in model.evaluation.groups() if g.component in self.layouts]
        position = {c: k for k, c in enumerate(members)}
        self.key = (tuple(block_key(self.layouts[c].block) for c in members),
                    tuple((position[g.component], g.outputs) for g in self.groups),
                    tuple((j, tr.source, tr.gain, tr.offset)
                          for j, tr in sorted(self.driver.items())),
                    tuple(sorted(self.exposed_p)))
        self._index = dict(index, DX=index["X"])
        self._offset = {"K": k_off, "TF": tf_off}

    def reindex(self, line: str) -> str:
        """A line of the part's code with the model's array indices."""
        def moved(m):
            arr, k = m[1], int(m[2])
            k = self._offset[arr] + k if arr in self._offset else self._index[arr][k]
            return f"{arr}[{k}]"
        return self._INDEXED.sub(moved, line)


#: how often a value changes: the levels of the stage's leaves and subexpressions
_FIXED, _TIME, _VARYING = 0, 1, 2


class _Stage:
    """The stage code of a connected part, from one ``sympy.cse`` over the whole part, in
    five functions (called by the model's sk_stage, sk_derivatives_only, sk_constants,
    sk_time_functions and sk_derivative_time_functions):

    * stage(t, X, U, Y, P, K, TF, DX): every output in schedule order, every connected input
      and every state derivative at (t, X). A subexpression is computed once per stage: shared
      by a block's output groups and its derivatives, and across blocks where an input is
      another block's state (the tracker's measured heading is the platform's state).
    * derivatives_only(t, X, U, P, K, TF, DX): the lines of stage that the DX stores need,
      the same text (so the same values, bit for bit), without the Y and U stores.
    * constants(P, K): the largest subexpressions of fixed parameters only (``1/m``,
      ``atan2(w, l/2)``...), taken out of the stage: the runtime computes them before the
      model runs (fixed parameters cannot change later), not at every stage.
    * time_functions(t, P, K, TF): those of time and fixed parameters only (the reference,
      the brush load): the runtime computes them once per distinct stage time (RK4 has two
      stages at its midpoint, and its last stage is often at the next step's start).
    * derivative_time_functions(t, P, K, TF): the lines of time_functions that the TF
      elements derivatives_only reads need (the same bits), stores of those alone: the
      runtime's lean RK4 stages, 2.33 distinct times per step on the duct loop.

    Values are expressions of the leaves t, X[i], P[i], U[j] (inputs no connection drives),
    K[i] and TF[i]. An output that is not a leaf or a number, and a connected input with a
    gain or an offset, gets a name (``y<i>``, ``v<j>``) that its consumers use: block
    expressions are not composed into each other (that would repeat them inside each
    consumer's tree, which SymPy is slow to rebuild and to eliminate again), and a
    connection's ``y * gain + offset`` is rounded as in the Python engines.
    """

    def __init__(self, part: _Part):
        self.part = part
        self.c_names: dict = {}   # leaf symbol -> its C text
        self.level: dict = {}     # leaf symbol -> _FIXED, _TIME or _VARYING
        self.defs: dict = {}      # named or hoisted value symbol -> expression
        self.hoisted = ({}, {})   # per level (_FIXED, _TIME): expression -> its K or TF symbol
        self.y: dict = {}         # Y index -> value
        self.u: dict = {}         # connected U index -> value
        self._memo: dict = {}     # expression -> its level
        self.t = self._leaf("t", _TIME)

    def _leaf(self, text: str, level: int = _VARYING) -> sp.Symbol:
        sym = sp.Symbol(text, real=True)
        self.c_names[sym] = text
        self.level[sym] = level
        return sym

    def _level_of(self, expr) -> int:
        """The highest level of the leaves in ``expr`` (_FIXED for a number)."""
        if expr not in self._memo:
            self._memo[expr] = max((self.level.get(s, _VARYING) for s in expr.free_symbols),
                                   default=_FIXED)
        return self._memo[expr]

    def _hoisted(self, expr: sp.Expr, level: int) -> sp.Symbol:
        """The K or TF element computing ``expr`` (its own lower-level parts hoisted)."""
        table = self.hoisted[level]
        if expr not in table:
            body = self._hoist(expr, level)
            k = len(table)
            name, array = ("k", "K") if level == _FIXED else ("s", "TF")
            sym = sp.Symbol(f"{name}{k}", real=True)  # its name where it is computed
            self.c_names[sym], self.level[sym] = f"{array}[{k}]", level
            table[expr], self.defs[sym] = sym, body
        return table[expr]

    def _hoist(self, expr, top: int = _VARYING):
        """``expr`` with its largest subexpressions of a level below ``top`` hoisted into K or
        TF (numbers alone stay: the C compiler folds them)."""
        if expr.is_Atom:
            return expr
        level = self._level_of(expr)
        if level < top and isinstance(expr, sp.Expr):
            return self._hoisted(expr, level) if expr.free_symbols else expr
        if isinstance(expr, (sp.Add, sp.Mul)):
            low = [a for a in expr.args if self._level_of(a) < top]
            if len(low) > 1 and any(a.free_symbols for a in low):
                # (1/2)*l*x: the factor (1/2)*l is hoisted
                rest = [self._hoist(a, top) for a in expr.args if self._level_of(a) >= top]
                return expr.func(self._hoist(expr.func(*low), top), *rest)
        return expr.func(*[self._hoist(a, top) for a in expr.args])

    def _value(self, name: str, expr: sp.Expr) -> sp.Expr:
        """``expr`` (hoisted) itself if it is a leaf or a number: copies cost nothing; else
        its name."""
        expr = self._hoist(expr)
        if expr.is_Atom:
            return expr
        sym = sp.Symbol(name, real=True)
        self.defs[sym] = expr
        return sym

    def _input(self, j: int) -> Optional[sp.Expr]:
        """Value of U[j]; None if its source is not evaluated yet."""
        if j not in self.part.driver:
            return self._leaf(f"U[{j}]")
        if j not in self.u:
            tr = self.part.driver[j]
            if tr.source not in self.y:
                return None
            y = self.y[tr.source]  # the plan's Transfer: a plain copy, or y * gain + offset
            self.u[j] = y if tr.copy else \
                self._value(f"v{j}", y * sp.Float(tr.gain) + sp.Float(tr.offset))
        return self.u[j]

    def _env(self, lay: ComponentLayout) -> dict:
        """The block's symbols -> their values in the system."""
        eq = lay.block.equations
        env = {eq.time: self.t}
        env.update((s, self._leaf(f"X[{lay.x_off + i}]")) for i, s in enumerate(eq.state_symbols))
        exposed = self.part.exposed_p  # inputs: they may change at every communication point
        env.update((s, self._leaf(f"P[{lay.p_off + i}]",
                                  _VARYING if lay.p_off + i in exposed else _FIXED))
                   for i, s in enumerate(eq.parameter_symbols))
        for i, s in enumerate(eq.input_symbols):
            value = self._input(lay.u_off + i)
            if value is not None:  # the schedule puts a group after the sources it reads
                env[s] = value
        return env

    def source(self) -> tuple[list, list, list, list, list, int, int]:
        """Bodies of the part's constants, time functions, stage, derivatives alone and the
        time functions they read (C lines), numbers of constants and of time functions."""
        part = self.part
        for g in part.groups:
            lay = part.layouts[g.component]
            env, eq, block = self._env(lay), lay.block.equations, lay.block
            for o in g.outputs:
                for i in range(block.output_slices[o].start, block.output_slices[o].stop):
                    self.y[lay.y_off + i] = self._value(f"y{lay.y_off + i}",
                                                        eq.output_exprs[i].xreplace(env))
        derivatives = []
        for lay in part.layouts.values():
            if lay.block.n_states:
                env = self._env(lay)
                derivatives += [self._hoist(e.xreplace(env))
                                for e in lay.block.equations.derivative_exprs]
        stores = ([(f"Y[{i}]", self.y[i]) for i in range(part.NY)] +
                  [(f"U[{j}]", self._input(j)) for j in sorted(part.driver)] +
                  [(f"DX[{k}]", e) for k, e in enumerate(derivatives)])
        constants, times = (list(h.values()) for h in self.hoisted)
        stage, derivatives_only = self._body(
            [s for s in self.defs if s not in self.level], stores, "w",
            lambda target: target.startswith("DX["))
        read = set(re.findall(r"\bTF\[\d+\]", "\n".join(derivatives_only)))
        time_functions, derivative_times = self._body(
            times, [(self.c_names[s], s) for s in times], "c", read.__contains__, sink=True)
        return (self._body(constants, [(self.c_names[s], s) for s in constants], "c")[0],
                time_functions, stage, derivatives_only, derivative_times, len(constants),
                len(times))

    def _body(self, named: list, stores: list, prefix: str, only=None, sink=False) -> list:
        """C lines of one function: the ``named`` values and the ``stores``; the hoisted
        values a function computes are its locals (``k<i>``, ``s<i>``) before their store.
        With ``only`` (a test of a store's target), also the lines of the stores it keeps;
        ``sink``: values one branch alone needs are computed in it (:func:`_straight_line`)."""
        own = set(named)
        c_names = {s: n for s, n in self.c_names.items() if s not in own}
        return _straight_line({s: self.defs[s] for s in named}, stores, c_names, prefix, only,
                              sink)


def _straight_line(named: dict, stores: Sequence[tuple], c_names: dict, prefix: str,
                   only=None, sink=False) -> list:
    """C lines of function bodies: the ``named`` values (symbol -> expression) and the
    ``stores`` (C target, expression) after one ``sympy.cse``; temporaries in dependency
    order, then the stores, so that no store can alias a later load. Returns [body], or with
    ``only`` (a test of a store's target) [body, the body of the kept stores alone]: the same
    lines, those the kept stores do not need left out, so their values are the same bits.
    ``sink``: in each body, a temporary that only one conditional branch of a Piecewise
    needs (:func:`_branch_homes`) is assigned in that branch, evaluated only where it is
    (the same operations on the same values where it is: the same bits)."""
    syms = list(named)
    temps, reduced = sp.cse([named[s] for s in syms] + [e for _, e in stores],
                            symbols=sp.numbered_symbols(prefix))
    values = dict(temps)
    values.update(zip(syms, reduced))
    stored = list(zip((target for target, _ in stores), reduced[len(syms):]))
    stored = _share_calls(values, stored, c_names, prefix, only)
    printer = CPrinter(c_names)
    lines = {sym: f"    const double {sym} = {printer.doprint(values[sym])};"
             for sym in values}  # one printing per temporary, shared by both bodies
    bodies = []
    for chosen in [stored] + ([[s for s in stored if only(s[0])]] if only else []):
        order = _dependency_order(values, [e for _, e in chosen])
        homes = _branch_homes(values, order, [e for _, e in chosen]) if sink else {}
        if not homes:
            bodies.append([lines[sym] for sym in order] +
                          [f"    {target} = {printer.doprint(e)};" for target, e in chosen])
            continue
        sunk = CPrinter(c_names)
        for sym in order:  # in dependency order: each after the values it uses
            if sym in homes:
                sunk.branch_assignments.setdefault(homes[sym], []).append(
                    (str(sym), values[sym]))
        bodies.append([f"    double {sym}; /* assigned in the branch that needs it */"
                       if sym in homes else f"    const double {sym} = "
                       f"{sunk.doprint(values[sym])};" for sym in order] +
                      [f"    {target} = {sunk.doprint(e)};" for target, e in chosen])
    return bodies


def _branch_homes(values: dict, order: list, roots: Sequence[sp.Expr]) -> dict:
    """{temporary: (Piecewise, slot)} for the temporaries of ``order`` (in dependency order,
    values: symbol -> expression) that a single conditional branch needs: every use of it,
    in the later temporaries and the ``roots`` (the stores), lies inside that branch of
    that Piecewise (slot ("e", k): the expression of its k-th pair, ("c", k), k > 0: the
    condition), directly or through temporaries assigned there. The deepest such branch;
    a temporary some store or unconditional code needs has none. E.g. the brush's contact
    angle: sin and cos of it only in the contact case that needs them."""
    position = {s: k for k, s in enumerate(order)}
    paths: dict = {}  # temporary -> the branches its uses share, outermost first

    def uses(expr, path, found):
        """found[s]: the paths (tuples of (Piecewise, slot)) of each use of a temporary"""
        if expr in position:
            found.setdefault(expr, []).append(path)
            return
        if isinstance(expr, sp.Piecewise):
            for k, (e, c) in enumerate(expr.args):
                uses(c, path if k == 0 else path + ((expr, ("c", k)),), found)
                uses(e, path + ((expr, ("e", k)),), found)
            return
        for a in expr.args:
            uses(a, path, found)

    found: dict = {}
    for root in roots:
        uses(root, (), found)
    for sym in reversed(order):  # its users, later in the order, have their paths
        common = None
        for path in found.get(sym, [()]):
            common = path if common is None else common[:_common_length(common, path)]
        paths[sym] = common or ()
        uses(values[sym], paths[sym], found)
    return {s: p[-1] for s, p in paths.items() if p}


def _common_length(a: tuple, b: tuple) -> int:
    """The length of the longest common prefix of a and b."""
    n = 0
    while n < len(a) and n < len(b) and a[n] == b[n]:
        n += 1
    return n


#: the functions whose calls _share_calls shares: costly enough to skip for a comparison
_SHARED_CALLS = (sp.tanh, sp.sinh, sp.cosh, sp.exp, sp.log, sp.sin, sp.cos, sp.tan, sp.asin,
                 sp.acos, sp.atan)


#: at most this many earlier calls of its family a call compares its argument with
_SHARED_CANDIDATES = 8


class _Reuse(sp.Function):
    """``_Reuse(a, f(a), b1, fb1, b2, fb2...)``: f(a), taken from the first fbi = f(bi)
    whose bi is the same double as a bit for bit (``sk_same``, fmu/runtime/sk_runtime.h)."""

    def _ccode(self, printer):
        a, call, *pairs = (printer.doprint(x) for x in self.args)
        text = f"({call})"
        for b, fb in reversed(list(zip(pairs[::2], pairs[1::2]))):
            text = f"(sk_same({a}, {b}) ? ({fb}) : {text})"
        return text


def _share_calls(values: dict, stored: list, c_names: dict, prefix: str, only=None) -> list:
    """Calls of one costly function (_SHARED_CALLS) whose arguments are the same expression
    but for their parameter and constant leaves (``K[i]``, ``P[i]``, ``TF[i]``) share their
    value when the arguments turn out equal at run time: a block's model of another with
    the same parameter values (the tracker's model of the platform: 4 of the duct loop's 8
    tanh per stage). Every call of such a family becomes a temporary with its argument in
    another; the first (in dependency order, those the ``only`` stores need before the
    others) calls the function, each later one is ``_Reuse(a, f(a), a_earlier, f_earlier,
    ...)`` (the _SHARED_CANDIDATES calls before it): the same bits as f(a) always. Adds the
    temporaries to ``values``; returns ``stored`` with the calls replaced."""
    fixed = {s for s, name in c_names.items() if re.match(r"(K|P|TF)\[", name)}
    order = _dependency_order(values, [e for _, e in stored])
    needed = set(_dependency_order(values, [e for t, e in stored if only(t)])) if only else set()
    families: dict = {}
    for k, (sym, expr) in enumerate([(s, values[s]) for s in order] + stored):
        rank = (0 if sym in needed or (only and isinstance(sym, str) and only(sym)) else 1, k)
        for call in sp.preorder_traversal(expr):
            if isinstance(call, _SHARED_CALLS) and len(call.args) == 1:
                arg = call.args[0]
                shape = arg.xreplace({s: _FIXED_LEAF for s in arg.free_symbols & fixed})
                family = families.setdefault((call.func, shape), {})
                family[call] = min(family.get(call, rank), rank)
    families = [sorted(f, key=f.__getitem__) for f in families.values() if len(f) > 1]
    if not families:
        return stored
    names = sp.numbered_symbols(f"{prefix}r")
    mapping = {call: next(names) for calls in families for call in calls}
    for sym in list(values):
        values[sym] = values[sym].xreplace(mapping)
    for calls in families:
        arg = {}
        for call in calls:
            arg[call] = next(names)
            values[arg[call]] = call.args[0].xreplace(mapping)
        for k, call in enumerate(calls):
            earlier = calls[max(0, k - _SHARED_CANDIDATES):k]
            values[mapping[call]] = _Reuse(arg[call], call.func(arg[call]), *(
                x for c in earlier for x in (arg[c], mapping[c]))) if earlier else \
                call.func(arg[call])
    return [(target, e.xreplace(mapping)) for target, e in stored]


_FIXED_LEAF = sp.Symbol("_fixed_leaf", real=True)


def _dependency_order(values: dict, roots: Sequence[sp.Expr]) -> list:
    """The symbols of ``values`` (symbol -> expression) that ``roots`` use, each after the ones
    its expression uses; ties in the order of ``values``. Iterative: no recursion limit."""
    rank = {s: k for k, s in enumerate(values)}
    done, order = set(), []

    def uses(expr):
        return sorted((s for s in expr.free_symbols if s in rank and s not in done),
                      key=rank.__getitem__, reverse=True)

    for root in roots:
        stack = [(s, False) for s in uses(root)]
        while stack:
            sym, ready = stack.pop()
            if sym in done:
                continue
            if ready:
                done.add(sym)
                order.append(sym)
            else:
                stack.append((sym, True))
                stack.extend((s, False) for s in uses(values[sym]))
    return order


__all__ = ["stage_source"]
