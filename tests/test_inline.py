"""cosim.inline: a block's generated function printed into generated code gives the bits of
calling it; what it cannot print is refused; repeated expressions are computed once."""
from __future__ import annotations

import math

import pytest

from cosim.duct.scenarios import duct_cleaning
from cosim.inline import MATH, hoist, inline, simplify


def run(lines, env):
    namespace = dict(MATH, **env)
    exec("\n".join(lines), namespace)
    return namespace


@pytest.mark.parametrize("name", ["tracker", "brush", "platform", "motor"])
def test_inlined_functions_give_the_bits_of_the_calls(name):
    block = duct_cleaning("reproduction").components[name].block
    x = [0.3 + 0.1 * i for i in range(block.n_states)]
    u = [0.2 - 0.05 * i for i in range(block.n_inputs)]
    p = block.parameter_args
    for fn, extra in ((block.compiled.g, []), (block.compiled.f, []),
                      (block.compiled.rk4 if block.n_states else None, ["dt"])):
        if fn is None:
            continue
        names = {f"X{i}": v for i, v in enumerate(x)} | {f"U{i}": v for i, v in enumerate(u)} | \
            {f"P{i}": v for i, v in enumerate(p)} | {"tt": 1.7, "dt": 1e-3}
        done = inline(fn, "_a_", ["tt", [f"X{i}" for i in range(len(x))],
                                  [f"U{i}" for i in range(len(u))],
                                  [f"P{i}" for i in range(len(p))], *extra], set(names))
        assert done is not None
        env = run(done.lines + [f"OUT = [{', '.join(done.results)}]"], names)
        assert env["OUT"] == fn(1.7, x, u, p, *([1e-3] if extra else []))  # bit for bit


def _fn(source):
    namespace = dict(MATH)
    exec(source, namespace)
    fn = namespace["f"]
    fn.source = source
    return fn


def test_what_cannot_be_inlined_is_refused():
    args = ["t", ["a"], ["b"], ["c"]]
    plain = _fn("def f(t, x, u, p):\n    [a] = x\n    [b] = u\n    [c] = p\n"
                "    y = a * b + c\n    return [y, 0]\n")
    done = inline(plain, "_i_", args, set())
    assert done.results == ["_i_y", "0"] and done.lines == ["_i_y = a * b + c"]
    assert inline(plain, "_i_", ["t", ["a"], [None], ["c"]], set()) is None  # b not given
    indexed = _fn("def f(t, x, u, p):\n    return [x[0] * t]\n")
    assert inline(indexed, "_i_", args, set()) is None  # an argument not unpacked
    looping = _fn("def f(t, x, u, p):\n    s = 0\n    for v in x:\n        s += v\n"
                  "    return [s]\n")
    assert inline(looping, "_i_", args, set()) is None
    shadowing = _fn("def f(t, x, u, p):\n    [a] = x\n    return [cos(a)]\n")
    assert inline(shadowing, "_i_", args, {"cos"}) is None  # the caller's cos is not math's
    assert inline(lambda t: t, "_i_", ["t"], set()) is None  # no printed source


def test_simplify_computes_a_repetition_once_and_drops_what_nothing_reads():
    lines = ["a = cos(t) * 2.0", "b = cos(t) * 2.0", "c = a + b", "d = sin(t)",
             "e = c + 1.0", "if not isfinite(e): raise ValueError", "r = [e, b]"]
    out = simplify(lines, keep={"r"})
    assert "b = cos(t) * 2.0" not in out and not any(line.startswith("d =") for line in out)
    assert "c = a + a" in out
    env = run(out, {"t": 0.3, "isfinite": math.isfinite})
    assert env["r"] == [math.cos(0.3) * 2.0 * 2 + 1.0, math.cos(0.3) * 2.0]


def test_hoist_moves_what_reads_only_constants():
    lines = ["a = 1 / p", "b = x * a", "c = sqrt(a) + q", "a2 = x", "a2 = a2 + c",
             "d = y[0] * p"]
    names = iter(["K0", "K1", "K2"])
    constant = {"p", "q"}
    kept, moved = hoist(lines, constant, lambda: next(names))
    assert moved == ["K0 = 1 / p", "K1 = sqrt(K0) + q"]
    assert kept == ["b = x * K0", "a2 = x", "a2 = a2 + K1", "d = y[0] * p"]
    assert constant == {"p", "q", "K0", "K1"}


def test_hoist_moves_a_subexpression_of_constants_once_and_keeps_the_bits():
    # ((p * q) * x) has the node p * q; p * (q * x) has no node of constants alone
    lines = ["a = p * q * x + sqrt(p) * x", "b = p * (q * x)", "c = x if x > 0 else p * q",
             "d = p * q * x"]
    names = iter(["K0", "K1", "K2"])
    kept, moved = hoist(lines, {"p", "q"}, lambda: next(names))
    assert moved == ["K0 = p * q", "K1 = sqrt(p)"]  # each distinct one once
    assert kept == ["a = K0 * x + K1 * x", "b = p * (q * x)", "c = x if x > 0 else K0",
                    "d = K0 * x"]
    for x in (0.3, -1.7, 1e-300):
        env = {"p": 0.1, "q": 3.0, "x": x, "sqrt": math.sqrt}
        before, after = run(lines, dict(env)), run(moved + kept, dict(env))
        assert all(before[k] == after[k] for k in "abcd")  # the same operations: the same bits


def test_simplify_replaces_a_copy_by_its_original():
    out = simplify(["a = x * 2.0", "b = a", "c = b + 1.0", "r = [b, c]"], keep={"r"})
    assert out == ["a = x * 2.0", "c = a + 1.0", "r = [a, c]"]
    # an exported copy stays, as a copy (read after the lines)
    assert simplify(["a = x * 2.0", "b = a"], exported=frozenset({"b"})) == \
        ["a = x * 2.0", "b = a"]
