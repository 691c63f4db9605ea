"""A block's generated function printed into a caller's generated code (:mod:`cosim.fused`).

The blocks' functions (``blocks.block``: lambdify's output functions and derivatives,
``blocks.pystep``'s RK4 step) are straight-line Python: their arguments unpacked, one
assignment per line, one ``return [...]``. :func:`inline` reprints such a function's body
with its locals renamed under a prefix, its unpacked arguments replaced by the caller's
names and its returned values given names, so that a system-level step computes every block
without a call, without building argument or result lists, and without copying values
between buffers. The statements are the function's own, in its order, on the same values:
the results are those of calling it, bit for bit. A function of another form (loops, nested
functions, an argument used otherwise than unpacked) is not inlined (None).
"""
from __future__ import annotations

import ast
import builtins
import math
from typing import NamedTuple, Optional, Union

#: names the inlined code may read besides its arguments: the math module (as the blocks'
#: functions are compiled with, ``blocks.block``) and the builtins
MATH = {k: getattr(math, k) for k in dir(math) if not k.startswith("_")}


class Inlined(NamedTuple):
    """An inlined call: its ``lines`` (unindented) and the expression of each returned value
    (a name, or a literal number)."""
    lines: list
    results: list


Argument = Union[str, list]
"""What the caller passes for an argument: a name (a scalar: time, step) or, for an argument
the function unpacks, a list of one name or literal per element (None: an element the caller
does not have; the function must not read it)."""


def inline(fn, prefix: str, args: list, taken: set, ssa: bool = True) -> Optional[Inlined]:
    """``fn`` (a generated function with its text in ``fn.source``) inlined for a call with
    ``args`` (one :data:`Argument` per parameter): its locals renamed ``prefix + name``.
    ``taken``: the caller's own names, which the function's global names (math functions,
    ``pi``) must not shadow. ``ssa``: a local assigned again (the stages of an RK4 step)
    gets a new name each time, as :func:`simplify` needs; without, it is assigned again
    (fewer values alive at once: faster where nothing is simplified). None if ``fn``
    cannot be inlined or reads an element given as None."""
    source = getattr(fn, "source", None)
    if source is None:
        return None
    try:
        module = ast.parse(source)
    except SyntaxError:
        return None
    defs = [n for n in module.body if isinstance(n, ast.FunctionDef)]
    if len(defs) != 1 or len(module.body) != 1:
        return None
    node = defs[0]
    params = [a.arg for a in node.args.args]
    if len(params) != len(args) or node.args.vararg or node.args.kwarg or \
            node.args.kwonlyargs or node.args.defaults or node.decorator_list:
        return None
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]  # a docstring
    if not body or not isinstance(body[-1], ast.Return) or \
            not isinstance(body[-1].value, (ast.List, ast.Tuple)):
        return None
    scalar = {p: a for p, a in zip(params, args) if isinstance(a, str)}
    mapped: dict = {}  # unpacked element name -> the caller's name or literal (or None)
    statements = []
    for st in body[:-1]:
        if not isinstance(st, ast.Assign) or len(st.targets) != 1:
            return None
        target = st.targets[0]
        if isinstance(target, (ast.List, ast.Tuple)) and isinstance(st.value, ast.Name) and \
                st.value.id in params and not isinstance(args[params.index(st.value.id)], str):
            given = args[params.index(st.value.id)]
            if len(target.elts) != len(given) or \
                    not all(isinstance(e, ast.Name) for e in target.elts):
                return None
            mapped.update((e.id, g) for e, g in zip(target.elts, given))
            continue
        if not isinstance(target, ast.Name):
            return None
        statements.append(st)
    local = {st.targets[0].id for st in statements}
    if local & set(params) or local & set(mapped) or set(mapped) & set(params):
        return None

    version: dict = {}  # a local assigned again (a step's stages) gets a new name: SSA

    def current(n: str) -> str:
        k = version.get(n, 0)
        return prefix + n if k < 2 or not ssa else f"{prefix}{n}__{k}"

    class Rename(ast.NodeTransformer):
        failed = False

        def visit_Name(self, name):
            if name.id in local:
                if isinstance(name.ctx, ast.Load) and name.id not in version:
                    self.failed = True  # read before assigned
                return ast.copy_location(ast.Name(current(name.id), name.ctx), name)
            if name.id in mapped:
                value = mapped[name.id]
                if value is None:
                    self.failed = True
                    return name
                return ast.copy_location(ast.parse(value, mode="eval").body, name)
            if name.id in scalar:
                return ast.copy_location(ast.Name(scalar[name.id], name.ctx), name)
            if name.id in params or name.id in taken or not (
                    name.id in MATH or hasattr(builtins, name.id)):
                self.failed = True  # an argument used whole, a shadowed or unknown global
            return name

        def generic_visit(self, n):
            if isinstance(n, (ast.Lambda, ast.comprehension, ast.NamedExpr)):
                self.failed = True
            return super().generic_visit(n)

    rename = Rename()
    lines = []
    for st in statements:
        value = rename.visit(st.value)
        target = st.targets[0].id
        version[target] = version.get(target, 0) + 1
        lines.append(f"{current(target)} = {ast.unparse(value)}")
    results = []
    for k, value in enumerate(body[-1].value.elts):
        value = rename.visit(value)
        if isinstance(value, ast.Name) or (isinstance(value, ast.Constant) and
                                           isinstance(value.value, (int, float))):
            results.append(ast.unparse(value))
        else:
            lines.append(f"{prefix}r{k} = {ast.unparse(value)}")
            results.append(f"{prefix}r{k}")
    if rename.failed:
        return None
    return Inlined(lines, results)





def simplify(lines: list, keep: Optional[set] = None, exported: frozenset = frozenset()) -> list:
    """Straight-line ``lines`` (unindented; every ``name = expression`` assigned once) with a
    repeated expression of the same values computed once (its later names read the first;
    a name of ``exported``, read after the lines, is then a copy of the first), a copy of a
    name replaced by that name and, if
    ``keep`` is given, the assignments nothing reads dropped (``keep``: names read after the
    lines). Exact: the expressions are pure (arithmetic, comparisons, conditional
    expressions, math functions) and IEEE arithmetic is deterministic, so a repetition gives
    the bits of its first computation."""
    alias: dict = {}
    seen: dict = {}
    out = []

    class Alias(ast.NodeTransformer):
        def visit_Name(self, name):
            if name.id in alias and isinstance(name.ctx, ast.Load):
                return ast.copy_location(ast.Name(alias[name.id], ast.Load()), name)
            return name

    for line in lines:
        node = ast.parse(line).body[0]
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and \
                isinstance(node.targets[0], ast.Name):
            value = Alias().visit(node.value)
            if isinstance(value, ast.Name) and node.targets[0].id not in exported:
                alias[node.targets[0].id] = value.id  # a copy: its readers read the original
                continue
            key = ast.dump(value) if _pure(value) else None  # a buffer's element may change
            first = seen.get(key) if key is not None else None
            if first is not None:
                if node.targets[0].id in exported:
                    node.value = ast.Name(first, ast.Load())
                    out.append(node)
                else:
                    alias[node.targets[0].id] = first
                continue
            if key is not None:
                seen[key] = node.targets[0].id
            node.value = value
            out.append(node)
        else:
            out.append(Alias().visit(node))
    if keep is not None:
        live = set(keep) | {alias.get(k, k) for k in keep}
        kept = []
        for node in reversed(out):
            if isinstance(node, ast.Assign) and len(node.targets) == 1 and \
                    isinstance(node.targets[0], ast.Name) and node.targets[0].id not in live:
                continue
            live |= {n.id for n in ast.walk(node) if isinstance(n, ast.Name)
                     and isinstance(n.ctx, ast.Load)}
            kept.append(node)
        out = kept[::-1]
    return [ast.unparse(node) for node in out]  # one statement each


def reuse_names(lines: list, fixed: set) -> list:
    """Straight-line ``lines`` (every name assigned once, :func:`simplify`'s output) with
    each assigned name not in ``fixed`` renamed to a name whose value is no longer read
    (``_r0``, ``_r1``...): a value is then released as soon as it is dead, so that far fewer
    floats are alive at once (Python recycles their memory: faster). The same values."""
    nodes = [ast.parse(line).body[0] for line in lines]
    last: dict = {}
    for k, node in enumerate(nodes):
        for n in ast.walk(node):
            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load):
                last[n.id] = k
    free: list = []
    names: dict = {}  # original -> register
    holder: dict = {}  # register -> the original whose value it holds now
    count = [0]

    class Rename(ast.NodeTransformer):
        def visit_Name(self, n):
            if n.id in names:
                return ast.copy_location(ast.Name(names[n.id], n.ctx), n)
            return n

    out = []
    for k, node in enumerate(nodes):
        if isinstance(node, ast.Assign):
            node.value = Rename().visit(node.value)
        else:
            node = Rename().visit(node)
        # the values read here for the last time: their registers are free from now on
        for n in ast.walk(node):
            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load):
                original = holder.get(n.id)
                if original is not None and last.get(original) == k and n.id not in free:
                    free.append(n.id)
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and \
                isinstance(node.targets[0], ast.Name) and node.targets[0].id not in fixed:
            original = node.targets[0].id
            if free:
                register = free.pop()
            else:
                register = f"_r{count[0]}"
                count[0] += 1
            names[original] = register
            holder[register] = original
            node.targets[0] = ast.Name(register, ast.Store())
            if original not in last:  # never read: free again at once
                free.append(register)
        elif isinstance(node, ast.Assign):
            node.targets = [Rename().visit(t) for t in node.targets]
        out.append(ast.unparse(node))
    return out  # one statement each


def _pure(node) -> bool:
    """``node`` reads only names and calls only math functions (no element, no attribute)."""
    for n in ast.walk(node):
        if isinstance(n, (ast.Subscript, ast.Attribute, ast.Starred)) or (
                isinstance(n, ast.Call) and not (isinstance(n.func, ast.Name) and
                                                 n.func.id in MATH)):
            return False
    return True




def hoist(lines: list, constant: set, name, stay: frozenset = frozenset()) -> tuple[list, list]:
    """(the ``lines`` left, the lines moved out) of straight-line ``lines``: an assignment
    whose value reads only names of ``constant`` (the parameters, and what is moved before
    it) and math functions is moved out, to be computed once where the constants are set,
    its target renamed ``name()`` (a fresh unique name, added to ``constant``). A name
    assigned more than once in ``lines`` stays, and so does an assignment to a name of
    ``stay`` (read after the lines). In what stays, a subexpression reading only
    such names (a whole node of the expression's tree: ``(p * q) * x`` has ``p * q``,
    ``p * (q * x)`` has none) is moved out likewise, each distinct one once. The same
    operations on the same values; what a branch not taken would compute is computed too
    (an exception there is the caller's to handle where the constants are set)."""
    nodes = [ast.parse(line).body[0] for line in lines]
    count: dict = {}
    for node in nodes:
        for target in getattr(node, "targets", ()):
            for n in ast.walk(target):
                if isinstance(n, ast.Name):
                    count[n.id] = count.get(n.id, 0) + 1
    renamed: dict = {}

    class Rename(ast.NodeTransformer):
        def visit_Name(self, n):
            if n.id in renamed and isinstance(n.ctx, ast.Load):
                return ast.copy_location(ast.Name(renamed[n.id], ast.Load()), n)
            return n

    def fixed(node) -> bool:  # reads only constants and math functions
        return _pure(node) and all(n.id in constant or n.id in MATH for n in ast.walk(node)
                                   if isinstance(n, ast.Name))

    lifted: dict = {}  # a subexpression moved out (its dump) -> its name

    class Lift(ast.NodeTransformer):
        def visit(self, n):
            if isinstance(n, ast.expr) and not isinstance(n, (ast.Name, ast.Constant)) and \
                    any(isinstance(m, ast.Name) for m in ast.walk(n)) and fixed(n):
                key = ast.dump(n)
                if key not in lifted:
                    lifted[key] = name()
                    constant.add(lifted[key])
                    moved.append(f"{lifted[key]} = {ast.unparse(n)}")
                return ast.copy_location(ast.Name(lifted[key], ast.Load()), n)
            return super().visit(n)

    kept, moved = [], []
    for node in nodes:
        node = Rename().visit(node)
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and \
                isinstance(node.targets[0], ast.Name) and count[node.targets[0].id] == 1 and \
                node.targets[0].id not in stay and fixed(node.value):
            new = name()
            renamed[node.targets[0].id] = new
            constant.add(new)
            moved.append(f"{new} = {ast.unparse(node.value)}")
            continue
        if isinstance(node, ast.Assign):
            node.value = Lift().visit(node.value)
        else:
            node = Lift().visit(node)
        kept.append(ast.unparse(node))
    return kept, moved  # one statement each


__all__ = ["inline", "simplify", "hoist", "reuse_names", "Inlined", "MATH"]
