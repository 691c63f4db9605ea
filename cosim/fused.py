"""The monolithic engine's fused stage: one generated Python function per execution-plan
pass that evaluates every output group in schedule order, moves the plan's transfers and
returns dX/dt of the whole system, calling each block's generated functions directly.

It performs the reference path's operations (:meth:`cosim.engines.MonolithicEngine.rates`:
``BlockComponent.evaluate`` per group, ``pull_inputs``, ``derivatives``) in the same order on
the same values, without the per-call bookkeeping (the memo of evaluated outputs, list
copies, per-group dispatch), so its results are bit-identical (tests/test_fused.py). Anything
unusual in a stage (a non-finite output, an arithmetic exception, an error in a block) makes
the stage run again on the reference path, which reports it as it always has.

The co-simulation engine's macro step likewise (:func:`fused_macro_step`): one generated
function per pass performs :meth:`cosim.engines.CosimEngine.advance` (Gauss-Seidel) and the
output pass after it, native blocks inline, everything else through the engine's per-block
operations; bit-identical to them (tests/test_macro_step.py).

Where the blocks' functions can be printed inline (:mod:`cosim.inline`), the monolithic
engine's whole RK4 step (:func:`fused_rk4`) and its output pass (:func:`outputs_source`) are
one straight-line function each, and the macro step prints every native block's functions
inline; what they compute of the parameters alone, and repetitions, are computed once. The
generated source depends on the plan's structure only and is made once per plan and pass.
"""
from __future__ import annotations

import ast
import weakref
from math import isfinite
from typing import Callable

from .component import BlockComponent, as_slice
from .inline import MATH, hoist, inline, reuse_names, simplify


class Fallback(Exception):
    """A fused stage met something the reference path reports (a non-finite output)."""


def transfer_pairs(s, d) -> list:
    """(source element, target element) of a transfer of ``incoming`` (index or slice)."""
    if isinstance(s, int):
        return [(s, d)]
    return list(zip(range(s.start, s.stop), range(d.start, d.stop)))


def pull_lines(engine, comp, number: dict) -> list:
    """The lines of :meth:`cosim.engines.PythonEngine.pull_inputs` for ``comp``, printed one
    element per line (``u4[2] = y1[5]``: a slice assignment builds a list and costs several
    times the element copies of a short run); ``u{i}``/``y{j}`` are the buffers of the
    components numbered ``number[name]``. The same values as the reference's copies."""
    i, lines = number[comp.name], []
    for src, s, d, linear in engine.incoming(comp.name):
        j = number[src.name]
        for a, b in transfer_pairs(s, d):
            value = f"y{j}[{a}]" if linear is None else \
                f"{linear[0]!r} * y{j}[{a}] + {linear[1]!r}"
            lines.append(f"u{i}[{b}] = {value}")
    return lines


def fused_stage_source(engine, p, needed=None, rates=True) -> tuple[str, dict] | None:
    """(source of ``make(comps) -> stage(t, X)``, the names it needs) for the bound Pass ``p``
    of the MonolithicEngine ``engine`` (only its groups holding an output of ``needed``, if
    given); None if the pass has an algebraic loop (iterated by the reference path only).
    ``rates`` False: ``outputs(t)``, the outputs at the blocks' own states, returning None."""
    comps = list(engine.components.values())
    number = {c.name: i for i, c in enumerate(comps)}
    spans = {c.name: span for c, span in engine.state_spans}
    env: dict = {"isfinite": isfinite, "Fallback": Fallback}
    lines = ["def make(comps):"]
    for i, c in enumerate(comps):
        lines.append(f"    c{i} = comps[{i}]; u{i} = c{i}.u; y{i} = c{i}.y; b{i} = c{i}.block")
    lines.append("    def stage(t, X):" if rates else "    def stage(t):")
    body = []
    for c in comps:
        i = number[c.name]
        if c.name in spans and rates:
            sl = spans[c.name]
            body.append(f"x{i} = X[{sl.start}:{sl.stop}]")
        else:
            body.append(f"x{i} = c{i}.x")

    def pull(comp):
        body.extend(pull_lines(engine, comp, number))

    for n, segment in enumerate(p.segments):
        if isinstance(segment, list):
            return None  # an algebraic loop: iterated by the reference path
        comp, outputs = segment.component, segment.outputs
        pull(comp)  # also for a group skipped: the derivatives may read what it pulls
        if needed is not None and not any((comp.name, o) in needed
                                          for o in (outputs or comp.outputs)):
            continue
        i = number[comp.name]
        fn, idx, contiguous = comp.output_group(outputs)
        env[f"g{n}"] = fn
        body.append(f"v = g{n}(t, x{i}, u{i}, b{i}.parameter_args)")
        if contiguous is not None:
            body.append(f"y{i}[{contiguous.start}:{contiguous.stop}] = v")
        else:
            body.append(f"for k, w in zip({list(idx)!r}, v): y{i}[k] = w")
        body.append("if not isfinite(sum(v)): raise Fallback")
    if not rates:
        body.append("return None")
        lines += ["        " + line for line in body]
        return "\n".join(lines + ["    return stage"]) + "\n", env
    for comp in p.stale:
        pull(comp)
    parts = []
    for comp in engine.blocks:
        i = number[comp.name]
        env[f"f{i}"] = comp.derivative_function
        parts.append(f"*f{i}(t, x{i}, u{i}, b{i}.parameter_args)")
    body.append(f"return [{', '.join(parts)}]")
    lines += ["        " + line for line in body]
    lines.append("    return stage")
    return "\n".join(lines) + "\n", env


def fused_rk4_source(engine, p, needed=None, buffered=False,
                     rates=False) -> tuple[str, dict] | None:
    """(source of ``make(comps) -> step(t, X, h)``, the names it needs): one whole RK4 step
    of h [s] from (t, X) of the MonolithicEngine ``engine`` with its bound Pass ``p``,
    returning the new state vector (a list), every block's generated functions inlined
    (:func:`cosim.inline.inline`) and the plan's transfers reduced to names.

    Its four stages are those of :func:`blocks.rk4.rk4_step` over :func:`fused_stage`
    (the groups holding an output of ``needed``, the others skipped; the outputs' values are
    kept in locals, not written into the components' buffers, which the output pass after
    the step fills): the same operations on the same values, so the same bits. A stage whose
    outputs are not all finite raises ``Fallback``. None where a stage cannot be printed so:
    an algebraic loop, a function that cannot be inlined, or an input read before the value
    it copies is computed in the stage (the reference then reads the buffer).

    ``buffered``: the first stage's outputs are read from the components' buffers, for a
    step whose (t, X) is where the output pass before it left them (the run's step after
    its output point: the same functions at the same time, states and inputs, so the same
    values), the C engine's first stage reused from the output refresh.

    ``rates``: ``rates(t, X) -> dX/dt`` instead (a list): the first stage alone, the whole
    system's right-hand side as one straight-line function (the benchmarks' fused peer)."""
    parts = rk4_lines(engine, p, needed, buffered, rates)
    if parts is None:
        return None
    params, fixed, body, results = parts
    comps = list(engine.components.values())
    n = len(results)
    env: dict = dict(MATH, isfinite=isfinite, Fallback=Fallback)
    lines = ["def make(comps):"]
    lines += [f"    c{i} = comps[{i}]" for i in range(len(comps))]
    lines.append("    def step(t, X):" if rates else "    def step(t, X, h):")
    head = [f"[{', '.join(f'X{j}' for j in range(n))}] = X" if n else "pass"]
    body = head + params + fixed + body + [f"return [{', '.join(results)}]"]
    # the outputs nothing reads dropped, what repeats (the parameters' subexpressions, the
    # functions of time alone at t + h/2) computed once
    lines += ["        " + line for statement in reuse_names(simplify(body, keep=set()), set())
              for line in statement.splitlines()]
    lines.append("    return step")
    return "\n".join(lines) + "\n", env


def rk4_lines(engine, p, needed=None, buffered=False, rates=False,
              last: dict | None = None) -> tuple | None:
    """The parts of :func:`fused_rk4_source`'s step from (t, X{j}, h): (the lines unpacking
    the parameters into ``_q{i}_{k}``, the lines unpacking the inputs nothing drives, the
    stages' lines, the expressions of the new states, or of dX/dt with ``rates``); every
    name assigned once. None where the step cannot be printed. ``last``: filled with
    {(component number, output index): its value's name} of the last stage's outputs of the
    functions of time alone (:func:`time_only`), which the stage computes at t + h."""
    from blocks.rk4 import HALF, SIXTH, STAGES, UPDATE, element

    comps = list(engine.components.values())
    number = {c.name: i for i, c in enumerate(comps)}
    spans = {c.name: span for c, span in engine.state_spans}
    n = sum(sl.stop - sl.start for sl in spans.values())
    if any(isinstance(segment, list) for segment in p.segments):
        return None  # an algebraic loop: iterated by the reference path
    body, head_params, head_fixed = [], [], []
    params, fixed = {}, {}  # per component: the names of its parameters, of its inputs' values
    for i, c in enumerate(comps):
        count = len(c.block.parameter_args)
        params[c.name] = [f"_q{i}_{k}" for k in range(count)]
        if count:
            head_params.append(f"[{', '.join(params[c.name])}] = c{i}.block.parameter_args")
        free = free_inputs(engine, c)
        fixed[c.name] = [f"_v{i}_{b}" if b in free else None for b in range(len(c.u))]
        if any(fixed[c.name]):  # inputs nothing drives: constant over the run
            head_fixed.append(f"[{', '.join(v or '_' for v in fixed[c.name])}] = c{i}.u")
    if not rates:
        body.append(f"h2 = {HALF}")
    taken = {"t", "X", "h", "h2", "h6", "t_end"}
    port_of = {c.name: {i: name for name, sl in c.output_slices.items()
                        for i in range(sl.start, sl.stop)} for c in comps}
    counter = [0]

    def fresh(what):
        counter[0] += 1
        return f"_{what}{counter[0]}"

    first: dict = {}  # buffered: (component, output index) -> its name in the first stage
    if buffered:
        for segment in p.segments:
            comp, outputs = segment.component, segment.outputs
            if needed is not None and not any((comp.name, o) in needed
                                              for o in (outputs or comp.outputs)):
                continue
            i = number[comp.name]
            fn, idx, _ = comp.output_group(outputs)
            sl = spans.get(comp.name)
            states = [] if sl is None else [f"X{j}" for j in range(sl.start, sl.stop)]
            done = inline(fn, "_s_", ["t", states, [f"_s{b}" for b in range(len(comp.u))],
                                      params[comp.name]], taken) if states else None
            for k, a in enumerate(idx):  # an output that is a state's value: that state
                copy = done.results[k] if done is not None else None
                first[(i, a)] = copy if copy in states else fresh("y")
        for i, c in enumerate(comps):
            read = {a: first[(i, a)] for a in range(len(c.y))
                    if (i, a) in first and first[(i, a)].startswith("_y")}
            if 2 * len(read) >= len(c.y):  # most of the list: unpacked, cheaper than reads
                body.append(f"[{', '.join(read.get(a, '_') for a in range(len(c.y)))}]"
                            f" = c{i}.y")
            else:
                body += [f"{name} = c{i}.y[{a}]" for a, name in read.items()]
    slopes: dict = {}  # (stage, state element) -> its value's name or literal
    for k, (time, state) in enumerate(STAGES[:1] if rates else STAGES, start=1):
        tz = {"t": "t", "t + h2": "_th2", "t + h": "_th"}[time]
        if tz != "t" and f"{tz} = {time}" not in body:
            body.append(f"{tz} = {time}")
        if state == "x":
            z = [f"X{j}" for j in range(n)]
        else:
            z = [f"_z{k}_{j}" for j in range(n)]
            body += [f"_z{k}_{j} = " + element(state, {"x": f"X{j}", **{
                f"k{m}": slopes[(m, j)] for m in range(1, 4) if (m, j) in slopes}})
                for j in range(n)]
        y: dict = {}  # (component, output index) -> its value's name in this stage
        u = {c.name: list(fixed[c.name]) for c in comps}

        def pull(comp):
            for src, s, d, linear in engine.incoming(comp.name):
                for a, b in transfer_pairs(s, d):
                    value = y.get((src.name, a))
                    if value is not None and linear is not None:
                        name = fresh("u")
                        body.append(f"{name} = {linear[0]!r} * {value} + {linear[1]!r}")
                        value = name
                    u[comp.name][b] = value

        def xs(comp):
            sl = spans.get(comp.name)
            return [] if sl is None else z[sl.start:sl.stop]

        checked = []
        for segment in p.segments:
            comp, outputs = segment.component, segment.outputs
            pull(comp)  # also for a group skipped: the derivatives may read what it pulls
            if needed is not None and not any((comp.name, o) in needed
                                              for o in (outputs or comp.outputs)):
                continue
            fn, idx, _ = comp.output_group(outputs)
            if buffered and k == 1:  # computed (and checked) by the output pass before
                i = number[comp.name]
                for a in idx:
                    y[(comp.name, a)] = first[(i, a)]
                continue
            done = inline(fn, fresh("g") + "_", [tz, xs(comp), u[comp.name],
                                                 params[comp.name]], taken)
            if done is None:
                return None
            body += done.lines
            if last is not None and k == len(STAGES) and time_only(engine, comp):
                last.update(((number[comp.name], a), v) for a, v in zip(idx, done.results))
            for a, value in zip(idx, done.results):
                y[(comp.name, a)] = value
                if value.isidentifier() and (needed is None or
                                             (comp.name, port_of[comp.name][a]) in needed):
                    checked.append(value)
        if checked:
            body.append(f"if not isfinite({' + '.join(checked)}): raise Fallback")
        for comp in p.stale:
            pull(comp)
        for comp in engine.blocks:
            sl = spans[comp.name]
            done = inline(comp.derivative_function, fresh("f") + "_",
                          [tz, xs(comp), u[comp.name], params[comp.name]], taken)
            if done is None:
                return None
            body += done.lines
            for j, value in zip(range(sl.start, sl.stop), done.results):
                slopes[(k, j)] = value
    if rates:
        return head_params, head_fixed, body, [slopes[(1, j)] for j in range(n)]
    body.append(f"h6 = {SIXTH}")
    return head_params, head_fixed, body, [
        element(UPDATE, {"x": f"X{j}", **{f"k{m}": slopes[(m, j)] for m in range(1, 5)}})
        for j in range(n)]


#: plan -> {what and the pass's key: (compiled source, source, names) or None}: a generated
#: step depends on the plan's structure only (parameters are read when it runs), so the
#: systems sharing a plan (cosim.plan's cache: a repeated simulate, a sweep) share it
SSA = True
_MADE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _compiled(engine, key, make: Callable, what: str):
    """(code, source, names) of ``make()``'s (source, names) for ``engine``'s plan and
    ``key``, compiled once per plan; None if ``make()`` is."""
    known = _MADE.setdefault(engine.plan, {})
    if key not in known:
        found = make()
        known[key] = None if found is None else (
            compile(found[0], f"<{what} of {engine.system.name}>", "exec"), *found)
    return known[key]


def fused_rk4(engine, p, needed=None, key=None, buffered=False, rates=False):
    """``step(t, X, h) -> X`` (one RK4 step, a list) of the run's Pass ``p``
    (:func:`fused_rk4_source`); it raises where the reference path must run the step again
    (an exception, ``Fallback``). None if the step cannot be printed. ``key``: what
    identifies ``p`` among the plan's passes (its read set; None: not shared); ``buffered``:
    its first stage's outputs read from the buffers; ``rates``: ``rates(t, X) -> dX/dt``
    instead (:func:`fused_rk4_source`; not shared)."""
    if key is None or rates:
        found = fused_rk4_source(engine, p, needed, buffered, rates)
        found = None if found is None else (compile(found[0], "<RK4 step>", "exec"), *found)
    else:
        found = _compiled(engine, ("rk4", key, needed, buffered),
                          lambda: fused_rk4_source(engine, p, needed, buffered),
                          "fused RK4 step")
    if found is None:
        return None
    code, source, env = found
    namespace = dict(env)
    exec(code, namespace)
    step = namespace["make"](list(engine.components.values()))
    step.source = source
    return step


def _made(engine, found: tuple, what: str):
    """(the function ``found``'s source makes, bound to the engine's components, source)."""
    source, env = found
    exec(compile(source, f"<fused {what} of {engine.system.name}>", "exec"), env)
    return env["make"](list(engine.components.values())), source


def fused_stage(engine, p, needed=None):
    """``stage(t, X) -> dX/dt`` (a list) of the run's Pass ``p``, falling back to the engine's
    reference ``rates`` with ``p`` for a stage that raises; None if it cannot be fused.
    ``needed``: {(component, port)} the stage must evaluate (None: all of ``p``); groups of
    ``p`` with none of them are skipped, the others computed by the same functions."""
    found = fused_stage_source(engine, p, needed)
    if found is None:
        return None
    fast, source = _made(engine, found, "stage")
    reference = engine.rates

    def stage(t, X):
        try:
            return fast(t, X)
        except Exception:  # the reference path computes the stage again and reports it
            return reference(t, X, p)

    stage.source = source
    return stage


def outputs_source(engine, p) -> tuple[str, dict] | None:
    """(source of ``make(comps) -> outputs(t)``, the names it needs): every output of the
    Pass ``p`` of the MonolithicEngine ``engine`` at the blocks' current states, written into
    their ``y`` (and the inputs pulled into their ``u``) as the reference's output pass
    writes them, every block's functions inlined, the values computed in the pass read from
    locals, repeated expressions computed once; ``Fallback`` if a value is not finite. None
    where it cannot be printed so (an algebraic loop, a function that cannot be inlined)."""
    parts = output_lines(engine, p)
    if parts is None:
        return None
    comps = list(engine.components.values())
    env: dict = dict(MATH, isfinite=isfinite, Fallback=Fallback)
    lines = ["def make(comps):"]
    lines += [f"    c{i} = comps[{i}]; u{i} = c{i}.u; y{i} = c{i}.y" for i in range(len(comps))]
    lines.append("    def outputs(t):")
    lines += ["        " + line for statement in reuse_names(simplify(parts[0] + parts[1]),
                                                             set())
              for line in statement.splitlines()]
    lines.append("    return outputs")
    return "\n".join(lines) + "\n", env


def output_lines(engine, p, states: dict | None = None, time: str = "t",
                 given: dict | None = None) -> tuple | None:
    """The parts of :func:`outputs_source`'s pass at ``time``: (the lines unpacking the
    parameters into ``_q{i}_{k}``, the pass's lines: inputs pulled into ``u{i}``, outputs
    written into ``y{i}``, ``Fallback`` unless all finite); every name assigned once.
    ``states``: {component name: the names of its states} (None: read from ``c{i}.x``).
    ``given``: {(component number, output index): a name or literal} of groups whose values
    are known already (all of a group's outputs: it is not computed again). None where the
    pass cannot be printed."""
    comps = list(engine.components.values())
    number = {c.name: i for i, c in enumerate(comps)}
    if any(isinstance(segment, list) for segment in p.segments):
        return None
    head, body, values, checked, taken = [], [], {}, [], {"t", "t_end"}
    states = dict(states or {})
    counter = iter(range(1 << 30))
    for i, c in enumerate(comps):
        if c.block.parameter_args:
            head.append(f"[{', '.join(f'_q{i}_{k}' for k in range(len(c.block.parameter_args)))}]"
                        f" = c{i}.block.parameter_args")
    for segment in p.segments:
        comp = segment.component
        i = number[comp.name]
        free = free_inputs(engine, comp)
        us = [f"_v{i}_{b}" if b in free else None for b in range(len(comp.u))]
        if free:  # the inputs nothing drives, read as they are
            body.append(f"[{', '.join(v or '_' for v in us)}] = u{i}")
        for src, s, d, linear in engine.incoming(comp.name):
            j = number[src.name]
            for a, b in transfer_pairs(s, d):
                value = values.get((j, a), f"y{j}[{a}]")
                if linear is not None:
                    value = f"{linear[0]!r} * {value} + {linear[1]!r}"
                name = f"_u{next(counter)}"
                body += [f"{name} = {value}", f"u{i}[{b}] = {name}"]
                us[b] = name
        if comp.name not in states:
            states[comp.name] = [f"_x{i}_{e}" for e in range(comp.block.n_states)]
            if states[comp.name]:
                body.append(f"[{', '.join(states[comp.name])}] = c{i}.x")
        fn, idx, _ = comp.output_group(segment.outputs)
        if given and all((i, a) in given for a in idx):
            results = [given[(i, a)] for a in idx]
        else:
            done = inline(fn, f"_g{next(counter)}_", [time, states[comp.name], us,
                                                      [f"_q{i}_{k}" for k in
                                                       range(len(comp.block.parameter_args))]],
                          taken)
            if done is None:
                return None
            body += done.lines
            results = done.results
        for a, value in zip(idx, results):
            body.append(f"y{i}[{a}] = {value}")
            values[(i, a)] = value
            if value.isidentifier() and value not in checked:
                checked.append(value)
    if checked:
        body.append(f"if not isfinite({' + '.join(checked)}): raise Fallback")
    return head, body


def fused_outputs(engine, p, key=None):
    """``outputs(t)``: every output of the Pass ``p`` at the blocks' current states, written
    into their ``y`` as :meth:`cosim.engines.PythonEngine.evaluate_outputs` does (the same
    functions in the same order: :func:`outputs_source`, else the calls of
    :func:`fused_stage_source`), falling back to it for a time that raises; None if the pass
    cannot be fused. ``key``: what identifies ``p`` among the plan's passes (None: not
    shared)."""
    found = None
    if key is not None:
        found = _compiled(engine, ("outputs", key), lambda: outputs_source(engine, p),
                          "fused outputs")
    if found is not None:
        code, source, env = found
        namespace = dict(env)
        exec(code, namespace)
        fast = namespace["make"](list(engine.components.values()))
    else:
        found = fused_stage_source(engine, p, rates=False)
        if found is None:
            return None
        fast, source = _made(engine, found, "outputs")
    reference = engine.reference_outputs

    def outputs(t):
        try:
            fast(t)
        except Exception:  # the reference path evaluates again and reports it
            reference(t, p.segments)

    outputs.source = source
    return outputs



# -- the monolithic engine's macro step ---------------------------------------------------------
def monolithic_macro_source(engine, p) -> tuple[str, dict] | None:
    """(source of ``make(comps, reference) -> macro(t, h, t_end)``, the names it needs): a run's
    whole macro step of the MonolithicEngine ``engine`` (one RK4 step) for its bound Pass
    ``p``, as its :meth:`~cosim.engines.MonolithicEngine.stepper` does it: the buffered RK4
    step of :func:`fused_rk4_source` from the blocks' states, the new states written into the
    blocks, then the output pass at ``t_end`` of :func:`outputs_source` reading them; where
    ``t_end`` is t + h to the bit, the pass takes the outputs of the functions of time alone
    (:func:`time_only`: the brush, the reference) from the RK4 step's last stage, at t + h.
    The same operations on the same values: the same bits.

    ``macro.bind(fallback)`` (returning it) reads the run's parameters and computes what the
    step and the pass compute of them alone, once per run (:func:`cosim.inline.hoist`).
    A step that raises or ends non-finite leaves the states as they were and runs
    ``fallback(t, h, t_end)`` (the engine's step, which reports it); an output pass that
    raises runs ``reference(t_end, p.segments)``. None if the engine substeps, has no state,
    or the step or the pass cannot be printed."""
    spans = engine.state_spans
    if engine.substeps != 1 or not spans:
        return None
    last: dict = {}  # the last stage's outputs of the functions of time alone, at t + h
    step = rk4_lines(engine, p, engine.plan.connected, buffered=True, last=last)
    if step is None:
        return None
    params, fixed, body, results = step
    new = [f"_n{j}" for j in range(len(results))]
    comps = list(engine.components.values())
    number = {c.name: i for i, c in enumerate(comps)}
    states = {c.name: new[sl.start:sl.stop] for c, sl in spans}
    passed = output_lines(engine, p, states, "t_end")
    if passed is None:
        return None
    # where t_end is t + h to the bit (most steps), the pass takes the functions of time
    # alone from the last stage: the same functions at the same time, the same values
    from_last = {key: f"_e{key[0]}_{key[1]}" if v.isidentifier() else v
                 for key, v in last.items()}
    exported = new + [from_last[key] for key, v in last.items() if v.isidentifier()] + \
        (["_t4"] if last else [])
    reused = output_lines(engine, p, states, "t_end", from_last) if last else None
    constant = {f"_q{i}_{k}" for i, c in enumerate(comps)
                for k in range(len(c.block.parameter_args))}
    count = iter(range(1 << 30))

    def once(lines: list, read_after: set) -> tuple[list, list]:
        """(lines left, lines moved to bind): what reads only the parameters moved out, the
        rest renamed to reuse dead names but ``read_after`` (read by a later part)."""
        left, moved = bound_once(lines, constant, lambda: f"_k{next(count)}",
                                 frozenset(read_after))
        return [line for st in reuse_names(left, read_after) for line in st.splitlines()], moved

    unpack = [f"[{', '.join(f'X{j}' for j in range(sl.start, sl.stop))}] = c{number[c.name]}.x"
              for c, sl in spans]
    stepped = simplify(unpack + fixed + body + [f"_n{j} = {r}" for j, r in zip(range(len(new)),
                                                                             results)]
                       + [f"{from_last[key]} = {v}" for key, v in last.items()
                          if v.isidentifier()]
                       + (["_t4 = _th"] if last else [])
                       + [f"if not isfinite({' + '.join(new)}): raise Fallback"],
                       keep=set(exported), exported=frozenset(exported))
    step_lines, moved = once(stepped, set(exported))
    pass_lines, moved_too = once(simplify(passed[1]), set(exported))
    if reused is not None:
        reused_lines, moved_reused = once(simplify(reused[1]), set(exported))
        moved_too += moved_reused
        pass_lines = ["if t_end == _t4:"] + ["    " + line for line in reused_lines or ["pass"]] + \
            ["else:"] + ["    " + line for line in pass_lines or ["pass"]]
    cells = sorted(constant) + [n for i in range(len(comps)) for n in (f"u{i}", f"y{i}")] + \
        ["fallback"]
    lines = ["def make(comps, reference):"]
    lines += [f"    c{i} = comps[{i}]" for i in range(len(comps))]
    lines += bind_head(cells, "bind(ours)")
    lines.append("        fallback = ours")
    lines += [f"        u{i} = c{i}.u; y{i} = c{i}.y" for i in range(len(comps))]
    lines += ["        " + line for line in params + moved + moved_too]
    lines.append("        return macro")
    lines.append("    def macro(t, h, t_end):")
    lines.append("        try:")
    lines += ["            " + line for line in step_lines]
    lines.append("        except Exception:  # the engine's step runs it again and reports it")
    lines.append("            return fallback(t, h, t_end)")
    lines += [f"        c{number[c.name]}.x = [{', '.join(new[sl.start:sl.stop])}]"
              for c, sl in spans]
    if pass_lines:
        lines.append("        try:")
        lines += ["            " + line for line in pass_lines]
        lines.append("        except Exception:  # the reference evaluates it again, reports it")
        lines.append("            reference(t_end, segments)")
    lines.append("    macro.bind = bind")
    lines.append("    return macro")
    env: dict = dict(MATH, isfinite=isfinite, Fallback=Fallback)
    return "\n".join(lines) + "\n", env


def bind_head(cells: list, signature: str) -> list:
    """Lines of a generated ``make``: its closure's ``cells`` (None until bound), then the
    head of its ``def {signature}`` declaring them nonlocal (the values a run binds, read
    by the generated step as fast as its locals)."""
    rows = [cells[k:k + 8] for k in range(0, len(cells), 8)]
    return [f"    {' = '.join(row)} = None" for row in rows] + [f"    def {signature}:"] + \
        [f"        nonlocal {', '.join(row)}" for row in rows]


def bound_once(lines: list, constant: set, name, stay: frozenset = frozenset()) -> tuple:
    """(``lines`` left, lines moved to a run's bind) of one straight-line part: what reads
    only ``constant`` moved out (:func:`cosim.inline.hoist`, names from ``name()``, the
    assignments to ``stay`` kept), each finite check reading a value once
    (:func:`finite_checks`), the values fixed for the run checked once at bind (bind raises
    ``Fallback`` if one is not finite)."""
    kept, moved = hoist(lines, constant, name, stay)
    kept, fixed_values = finite_checks(kept, constant)
    if fixed_values:
        moved.append(f"if not isfinite({' + '.join(fixed_values)}): raise Fallback")
    return kept, moved


def finite_checks(lines: list, constant: set) -> tuple[list, list]:
    """(``lines`` with each check ``if not isfinite(a + b + ...): raise Fallback`` reading
    every value once and none of ``constant``, the names of ``constant`` they read): a
    value read twice (two outputs with one value) or fixed for the run need not be summed
    at every step. A check left with nothing to read is dropped."""
    out, fixed = [], []
    for line in lines:
        node = ast.parse(line).body[0]
        test = node.test if isinstance(node, ast.If) else None
        call = test.operand if isinstance(test, ast.UnaryOp) and \
            isinstance(test.op, ast.Not) else None
        if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and
                call.func.id == "isfinite" and len(call.args) == 1):
            out.append(line)
            continue
        terms, stack = [], [call.args[0]]
        while stack:  # a + b + c: the names of the sum, in order
            n = stack.pop()
            if isinstance(n, ast.BinOp) and isinstance(n.op, ast.Add):
                stack += [n.right, n.left]
            else:
                terms.append(n)
        if not all(isinstance(n, ast.Name) for n in terms):
            out.append(line)
            continue
        names = list(dict.fromkeys(n.id for n in terms))
        fixed += [n for n in names if n in constant and n not in fixed]
        names = [n for n in names if n not in constant]
        if names:
            out.append(f"if not isfinite({' + '.join(names)}): raise Fallback")
    return out, fixed


def monolithic_macro(engine, p, key=None):
    """``macro(t, h, t_end)`` of the run's Pass ``p`` (:func:`monolithic_macro_source`), not
    yet bound (``macro.bind(fallback)``); None if it cannot be printed. ``key``: what
    identifies ``p`` among the plan's passes (None: not shared)."""
    if key is None:
        found = monolithic_macro_source(engine, p)
        found = None if found is None else (compile(found[0], "<monolithic macro step>",
                                                     "exec"), *found)
    else:
        found = _compiled(engine, ("monolithic macro", key, engine.substeps),
                          lambda: monolithic_macro_source(engine, p), "monolithic macro step")
    if found is None:
        return None
    code, source, env = found
    namespace = dict(env, segments=p.segments)
    exec(code, namespace)
    macro = namespace["make"](list(engine.components.values()), engine.reference_outputs)
    macro.source = source
    return macro


# -- the co-simulation engine's Gauss-Seidel macro step ----------------------------------------
def macro_step_source(engine, p) -> tuple[str, dict] | None:
    """(source of ``make(comps, groups, ops) -> macro(t, h, t_end)``, the names it needs): the
    Gauss-Seidel macro step of the CosimEngine ``engine`` for its bound Pass ``p``, followed by
    the output pass at ``t_end`` (:meth:`cosim.engines.CosimEngine.advance` then
    ``evaluate_outputs(t_end, p.segments)``); None if no component is a native block.

    A native block's part (pull its inputs, its RK4 steps, its refreshes; one output group of
    the output pass) is printed inline, each part in a ``try``: a part that raises or meets a
    non-finite value puts the block's state back and runs again through ``ops``, the engine's
    per-block reference operations, which report it as they always have. Any other component
    (an FMU, a compiled subsystem) and an algebraic loop run through ``ops`` only. ``groups``
    are the Pass's OutputGroups, indexed as ``G{k}`` in the source."""
    comps = list(engine.components.values())
    # exactly BlockComponent: a subclass may step or evaluate otherwise (the operations run it)
    native = {c.name for c in comps if type(c) is BlockComponent}
    if not native:
        return None
    number = {c.name: i for i, c in enumerate(comps)}
    env: dict = {"isfinite": isfinite, "Fallback": Fallback}
    groups: list = []

    def ref(g) -> str:  # the name of OutputGroup g in the generated source
        for k, known in enumerate(groups):
            if known is g:
                return f"G{k}"
        groups.append(g)
        return f"G{len(groups) - 1}"

    lines = ["def make(comps, groups, ops):",
             "    pull, step, refresh, evaluate, iterate = ops"]
    head = []  # bound once per run (bind): the components' buffers, which stay the same lists
    for i, c in enumerate(comps):
        lines.append(f"    c{i} = comps[{i}]")
        head.append(f"u{i} = c{i}.u; y{i} = c{i}.y")
    body = []
    unchanged, refreshed = _unchanged_groups(engine, p, native)
    env.update((k, v) for k, v in MATH.items() if k not in env)
    taken = {"t", "h", "t_end", "x", "z", "v", "dt", "k", "pull", "step", "refresh",
             "evaluate", "iterate"}
    fresh = iter(range(1 << 30))
    free = {c.name: free_inputs(engine, c) for c in comps if c.name in native}

    def pulled(comp) -> tuple[list, list]:
        """(lines of comp's pull, the names of its input values): the values read from the
        sources' buffers into locals, then written into comp's buffer as the reference's
        pull writes them."""
        i, out = number[comp.name], []
        names = [f"_w{b}" if b in free[comp.name] else None for b in range(len(comp.u))]
        for src, s, d, linear in engine.incoming(comp.name):
            j = number[src.name]
            for a, b in transfer_pairs(s, d):
                value = f"y{j}[{a}]" if linear is None else \
                    f"{linear[0]!r} * y{j}[{a}] + {linear[1]!r}"
                out += [f"_u{b} = {value}", f"u{i}[{b}] = _u{b}"]
                names[b] = f"_u{b}"
        if free[comp.name]:  # inputs nothing drives (fixed, or their start): read as they are
            out.insert(0, f"[{', '.join(v if v and v.startswith('_w') else '_' for v in names)}]"
                          f" = u{i}")
        return out, names

    # bound once per run (``bind``): the parameters, and what the parts compute of them alone
    bound, constant = [], set()
    for i, c in enumerate(comps):
        if c.name in native and c.block.parameter_args:
            names = [f"_p{i}_{k}" for k in range(len(c.block.parameter_args))]
            bound.append(f"[{', '.join(names)}] = c{i}.block.parameter_args")
            constant.update(names)
    hoisted = iter(range(1 << 30))

    def params(i, comp) -> tuple[list, list]:
        return [], [f"_p{i}_{k}" for k in range(len(comp.block.parameter_args))]

    def once(lines: list) -> list:
        """``lines`` (one part: straight-line, each local assigned once) with what repeats
        computed once (the tracker's step and outputs share the sine and cosine of the
        heading), what they compute of the parameters alone moved to bind, the rest renamed
        to reuse dead names."""
        kept, moved = bound_once(simplify(lines), constant, lambda: f"_k{next(hoisted)}")
        bound.extend(moved)
        return [line for statement in reuse_names(kept, set()) for line in statement.splitlines()]

    slot = [0]  # the functions of one part: their locals' prefixes. The parts use the same
    # names: a value of the part before is released when its name is assigned again, which
    # keeps fewer floats alive (faster: Python reuses their memory)

    def call(fn, what, args) -> tuple[list, list]:
        """(lines, result names) of ``fn`` with ``args``: inlined, else called."""
        slot[0] += 1
        done = inline(fn, f"_{what}{slot[0]}_", args, taken, ssa=SSA)
        if done is not None:
            return done.lines, done.results
        name = f"{what}{next(fresh)}"
        env[name] = fn
        printed = [a if isinstance(a, str) else f"[{', '.join(a)}]" for a in args]
        return [f"_r{name} = {name}({', '.join(printed)})"], f"_r{name}"

    def outputs_of(fn, i, g, time, xs, us, qs, known=()) -> list:
        """Lines computing group g of component i into y{i}, checked finite (but for the
        values ``known`` to be)."""
        lines, results = call(fn, "g", [time, xs, us, qs])
        idx = list(g.indices)
        if isinstance(results, str):  # called: its list, as the reference writes it
            contiguous = as_slice(idx)
            if contiguous is not None:
                lines.append(f"y{i}[{contiguous.start}:{contiguous.stop}] = {results}")
            else:
                lines.append(f"for k, w in zip({idx!r}, {results}): y{i}[k] = w")
            return lines + [f"if not isfinite(sum({results})): raise Fallback"]
        lines += [f"y{i}[{a}] = {r}" for a, r in zip(idx, results)]
        checked = list(dict.fromkeys(r for r in results if r.isidentifier() and
                                     r not in known))  # each value once
        if checked:
            lines.append(f"if not isfinite({' + '.join(checked)}): raise Fallback")
        return lines

    for comp, refresh in p.steps:
        i = number[comp.name]
        body.append(f"# step of {comp.name}")
        if comp.name not in native:
            body.append(f"pull(c{i}); step(c{i}, t, h)")
            body += [f"refresh(t_end, {ref(g)})" for g in refresh]
            continue
        stateful = bool(comp.block.n_states)
        if not stateful and not refresh:  # nothing to step, nothing read before the pass
            body += pull_lines(engine, comp, number)
            continue
        if stateful:
            body.append(f"x = c{i}.x")
        slot[0] = 0
        part, us = pulled(comp)
        qlines, qs = params(i, comp)
        part += qlines
        xs = [f"_x{e}" for e in range(comp.block.n_states)]
        if stateful:
            part.append(f"[{', '.join(xs)}] = x")
            k = comp.substeps
            part.append(f"dt = h / {k}")  # the reference's substeps: t + k * dt, dt = h / k
            for sub in range(k):
                part.append(f"_t{sub} = t + {sub} * dt")
                lines_, results = call(comp.step_function, "s", [f"_t{sub}", xs, us, qs,
                                                                 "dt"])
                if isinstance(results, str):  # called: its list unpacked
                    lines_.append(f"[{', '.join(f'_z{sub}_{e}' for e in range(len(xs)))}]"
                                  f" = {results}")
                    results = [f"_z{sub}_{e}" for e in range(len(xs))]
                part += lines_
                xs = results
            part.append(f"if not isfinite({' + '.join(xs)}): raise Fallback")
            part.append(f"c{i}.x = [{', '.join(xs)}]")
        for g in refresh:
            fn = comp.output_group(g.outputs)[0]
            part += outputs_of(fn, i, g, "t_end", xs, us, qs, set(xs) if stateful else ())
        body.append("try:")
        body += ["    " + line for line in once(part)]
        if comp.name in refreshed:
            body.append(f"    m{i} = u{i}[:]  # the inputs its refreshed outputs were computed at")
        body.append("except Exception:  # the reference operations run it again and report it")
        body.append(f"    c{i}.x = x; c{i}.forget()" if stateful else f"    c{i}.forget()")
        if comp.name in refreshed:
            body.append(f"    m{i} = None")
        body.append(f"    pull(c{i}); step(c{i}, t, h)")
        body += [f"    refresh(t_end, {ref(g)})" for g in refresh]

    body.append("# the output pass at t_end")
    for segment in p.segments:
        if isinstance(segment, list):
            body.append(f"iterate(t_end, [{', '.join(ref(g) for g in segment)}])")
            continue
        comp = segment.component
        i = number[comp.name]
        if comp.name not in native:
            body.append(f"evaluate(t_end, {ref(segment)})")
            continue
        if id(segment) in unchanged:
            continue
        slot[0] = 0
        part, us = pulled(comp)
        qlines, qs = params(i, comp)
        xs = [f"_x{e}" for e in range(comp.block.n_states)]
        evaluation = qlines + ([f"[{', '.join(xs)}] = c{i}.x"] if xs else []) + \
            outputs_of(comp.output_group(segment.outputs)[0], i, segment, "t_end", xs, us, qs)
        body.append("try:")
        body += ["    " + line for line in part]
        if comp.name in refreshed and any(g is segment for _, r in p.steps for g in r):
            body.append(f"    if m{i} is None or u{i} != m{i}:")
            body += ["        " + line for line in once(evaluation)]
        else:
            body += ["    " + line for line in once(evaluation)]
        body.append("except Exception:  # the reference evaluates it again and reports it")
        body.append(f"    c{i}.forget()")
        body.append(f"    evaluate(t_end, {ref(segment)})")

    lines += [f"    G{k} = groups[{k}]" for k in range(len(groups))]
    cells = sorted(constant) + [n for i in range(len(comps)) for n in (f"u{i}", f"y{i}")]
    lines += bind_head(cells, "bind()")
    lines += ["        " + line for line in head + bound] + ["        return macro"]
    lines.append("    def macro(t, h, t_end):")
    lines += ["        " + line for line in body]
    lines.append("    macro.bind = bind")
    lines.append("    return macro")
    env["groups"] = [_where(p, g) for g in groups]  # resolved in each engine's own pass
    return "\n".join(lines) + "\n", env


def time_only(engine, comp) -> bool:
    """Whether ``comp``'s outputs are functions of time alone (and of its parameters and the
    inputs nothing drives, fixed for a run): no states, no input a transfer writes."""
    return not comp.block.n_states and not engine.incoming(comp.name)


def free_inputs(engine, comp) -> set:
    """The input elements of ``comp`` no transfer writes."""
    driven = {b for _, _, d, _ in engine.incoming(comp.name)
              for b in ((d,) if isinstance(d, int) else range(d.start, d.stop))}
    return set(range(len(comp.u))) - driven


def _unchanged_groups(engine, p, native) -> tuple[set, set]:
    """(ids of the output pass's groups that need no code, names of the native blocks whose
    refreshed groups are checked at run time) of the macro step of the Pass ``p``.

    A group a native block's step refreshed was computed at the same (t_end, x, p) as the
    output pass's: its values are unchanged if the block's inputs are (the reference's memo,
    ``BlockComponent.evaluate``). They are if no element its connections read is written
    between its step's pull and its pull in the output pass: by the refreshes of blocks
    stepped after it, by anything else stepped after it (an FMU's step may write its outputs)
    or by a group of the output pass before it that has code. Otherwise its inputs are
    compared with those of the refresh when the step runs."""
    steps = list(p.steps)
    after: dict = {}  # component name -> elements (component, index) written after its pull
    written: set = set()
    for comp, refresh in reversed(steps):
        own = {(comp.name, e) for g in refresh for e in g.indices}
        after[comp.name] = written | own  # its own refresh too: it may read its outputs
        if comp.name not in native:
            written.update((comp.name, e) for e in range(len(comp.y)))
        written.update(own)
    refreshed_groups = {id(g) for _, r in steps for g in r}
    unchanged, dynamic, in_pass = set(), set(), set()
    for segment in p.segments:
        members = segment if isinstance(segment, list) else [segment]
        if not isinstance(segment, list) and segment.component.name in native and \
                id(segment) in refreshed_groups:
            comp = segment.component
            read = {(src.name, e) for src, s, _, _ in engine.incoming(comp.name)
                    for e in ((s,) if isinstance(s, int) else range(s.start, s.stop))}
            if not read & (after[comp.name] | in_pass):
                unchanged.add(id(segment))
                continue
            dynamic.add(comp.name)
        for g in members:
            c = g.component
            in_pass.update((c.name, e) for e in (g.indices if c.name in native
                                                 else range(len(c.y))))
    return unchanged, dynamic


def fused_macro_step(engine, p, ops, key=None):
    """``macro(t, h, t_end)``: the Gauss-Seidel macro step and the output pass of the bound
    Pass ``p`` (:func:`macro_step_source`); ``ops``: the engine's reference operations
    ``(pull(comp), step(comp, t, h), refresh(t, group), evaluate(t, group), iterate(t,
    groups))`` (a refresh evaluates a group, an evaluation pulls its inputs first). None if
    no component is native. ``key``: what identifies ``p`` among the plan's passes (its read
    set; None: not shared), for the source made once per plan."""
    if key is None:
        found = macro_step_source(engine, p)
        found = None if found is None else (compile(found[0], "<macro step>", "exec"), *found)
    else:
        found = _compiled(engine, ("macro", key), lambda: macro_step_source(engine, p),
                          "macro step")
    if found is None:
        return None
    code, source, env = found
    namespace = dict(env)
    groups = [_group_at(p, where) for where in namespace.pop("groups")]
    exec(code, namespace)
    macro = namespace["make"](list(engine.components.values()), groups, ops)
    macro.source = source
    return macro


def _where(p, g) -> tuple:
    """The place of the OutputGroup ``g`` in the Pass ``p``: ('step', i, k) for the k-th
    refresh of step i, ('segment', i, k) for member k of segment i (-1: the segment)."""
    for i, (_, refresh) in enumerate(p.steps):
        for k, r in enumerate(refresh):
            if r is g:
                return ("step", i, k)
    for i, segment in enumerate(p.segments):
        if segment is g:
            return ("segment", i, -1)
        if isinstance(segment, list):
            for k, member in enumerate(segment):
                if member is g:
                    return ("segment", i, k)
    raise ValueError(f"{g} is not a group of the pass")


def _group_at(p, where: tuple):
    """The OutputGroup of the Pass ``p`` at ``where`` (:func:`_where`)."""
    kind, i, k = where
    if kind == "step":
        return p.steps[i][1][k]
    return p.segments[i] if k < 0 else p.segments[i][k]


__all__ = ["fused_stage", "fused_outputs", "fused_stage_source", "fused_rk4",
           "fused_rk4_source", "outputs_source", "monolithic_macro", "monolithic_macro_source",
           "fused_macro_step", "macro_step_source", "pull_lines", "transfer_pairs", "Fallback"]
