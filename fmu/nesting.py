"""External FMUs nested in a fused model: the C that drives them next to the native blocks.

A :class:`cosim.System` may hold :class:`fmu.importer.FMUComponent` s (FMI 2.0 or 3.0
co-simulation) next to native blocks. :class:`fmu.codegen.FusedModel` then lays each FMU out like a block
without states (its inputs in ``U``, its outputs in ``Y``, through :class:`NestedFMU`), and
instead of the monolithic RK4 the generated code (:func:`mixed_source`) translates the
plan's evaluation (:class:`cosim.plan.Evaluation`), as :class:`cosim.engines.CosimEngine`
interprets it in Gauss-Seidel order:

* outputs (``sk_mixed_outputs``): the plan's groups in order; before each group the
  component's inputs are pulled (the plan's transfers); a native group calls its generated
  output function, an FMU group writes the FMU's inputs and reads the group's outputs;
* a macro step (``sk_mixed_step``): every component in the plan's step order pulls its
  inputs, then a native block integrates its own states with RK4 over the macro step with its
  inputs held (its ``substeps`` equal steps, as ``BlockComponent.do_step``) and an FMU gets
  its inputs and one ``fmi2DoStep``/``fmi3DoStep`` (exit of initialization mode before the
  first); then the step's refresh groups are evaluated at the step's end. After the step
  all outputs are evaluated at the step's end in the plan's order.

The runtime part (dlopen, instantiation, logging, status handling) is ``runtime/sk_nest.c``,
the same file in the exported FMU and in the compiled engine.
"""
from __future__ import annotations

import shutil
import sys
import zipfile
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from . import build
from .csource import ExportError, c_float, c_string
from .fmi_calls import type_name
from blocks.lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none

NEST_SOURCE = "sk_nest.c"
#: FMI variable type -> the runtime's type code (FMI 2.0 Integer and FMI 3.0 Int32 share one)
_TYPE = {"Real": "SK_NEST_REAL", "Integer": "SK_NEST_INTEGER", "Boolean": "SK_NEST_BOOLEAN",
         "Float64": "SK_NEST_REAL", "Float32": "SK_NEST_FLOAT32", "Int32": "SK_NEST_INTEGER",
         "Int8": "SK_NEST_INT8", "UInt8": "SK_NEST_UINT8", "Int16": "SK_NEST_INT16",
         "UInt16": "SK_NEST_UINT16", "UInt32": "SK_NEST_UINT32", "Int64": "SK_NEST_INT64",
         "UInt64": "SK_NEST_UINT64"}


def _type_code(comp, fmi_type: str) -> str:
    return _TYPE[type_name(comp.fmi_version, fmi_type)]  # an enumeration as FMI passes it


def is_fmu(component) -> bool:
    """Whether ``component`` is an in-process FMU (it can be nested in generated C)."""
    # no FMU exists before fmu.importer is imported: a process that loads none (the compiled
    # engine on native blocks) need not import it and fmpy
    importer = sys.modules.get("fmu.importer")
    return importer is not None and isinstance(component, importer.FMUComponent)


def check_nestable(system_name: str, comp) -> None:
    """ExportError unless ``comp`` is an FMU the C runtime can nest (FMI 2.0 or 3.0
    co-simulation, variables of the supported types)."""
    if comp.fmi_version not in (2, 3):
        raise ExportError(f"{system_name}: cannot nest FMU {comp.name} ({comp.path.name}): "
                          f"FMI {comp.fmi_version} is not supported")
    if comp.kind != "cs":
        raise ExportError(f"{system_name}: cannot nest FMU {comp.name} ({comp.path.name}): it is "
                          f"loaded for model exchange; nesting supports co-simulation FMUs "
                          f"only (load it with kind='cs', or use engine='cosim')")
    for s in comp.in_signals + comp.out_signals:
        if s.size > 1:  # sk_nest.c passes one value per value reference
            raise ExportError(f"{system_name}: cannot nest FMU {comp.name} ({comp.path.name}): "
                              f"variable {s.variable.name!r} is an FMI 3.0 array of {s.size} "
                              f"elements; the generated C nests scalar variables only (run "
                              f"the system with engine='cosim')")
        if s.fmi_type not in _TYPE and s.fmi_type != "Enumeration":
            raise ExportError(f"{system_name}: cannot nest FMU {comp.name} ({comp.path.name}): "
                              f"variable {s.variable.name!r} has type {s.fmi_type}")


class _Equations:
    """What FusedModel reads of ``block.equations``, for an FMU: ports, no states or
    parameters, and outputs as sums of the input symbols they depend on directly (the FMU's
    declared feedthrough), so that output dependencies follow the connections as for blocks."""

    def __init__(self, comp):
        self.inputs = list(comp.inputs.values())
        self.outputs = list(comp.outputs.values())
        self.parameters, self.states = [], []
        self.state_symbols, self.parameter_symbols = [], []
        self.input_symbols = [sp.Symbol(f"{comp.name}_u{i}") for i in range(len(comp.u))]
        self.derivative_exprs = []
        self.output_exprs = []
        for port in self.outputs:
            deps = [i for p in sorted(comp.feedthrough.get(port.name, ()))
                    for i in range(comp.input_slices[p].start, comp.input_slices[p].stop)]
            expr = sp.Add(*[self.input_symbols[i] for i in deps]) if deps else sp.Integer(0)
            self.output_exprs += [expr] * port.shape


class NestedFMU:
    """An FMU component in a FusedModel's layout: the attributes the model reads of a Block."""

    def __init__(self, comp):
        self.component = comp
        self.name = comp.name
        self.equations = _Equations(comp)
        self.input_slices, self.output_slices = comp.input_slices, comp.output_slices
        self.n_inputs, self.n_outputs, self.n_states = len(comp.u), len(comp.y), 0
        self.parameter_vector = np.zeros(0)
        index = {s: i for i, s in enumerate(self.equations.input_symbols)}
        #: as Block.dependencies: per output the inputs of its declared feedthrough
        self.dependencies = {"derivatives": [], "outputs": [
            (frozenset(index[s] for s in e.free_symbols), frozenset(), frozenset())
            for e in self.equations.output_exprs]}

    def __repr__(self):
        return f"NestedFMU({self.name!r}, {self.component.path.name})"


_c, _s = c_float, c_string


def nested_names(model) -> list[str]:
    """The names of the model's nested FMU components, in layout order."""
    return [c for c, lay in model.layouts.items() if isinstance(lay.block, NestedFMU)]


def header_lines(model) -> list[str]:
    """The C preprocessor lines of the nesting runtime for ``model``."""
    return [f"#define SK_NFMU {len(model.nested)}"]


def _library(comp, platform: Optional["build.Target"] = None) -> str:
    """The nested FMU's binary for ``platform`` (default: this machine's), as sk_nest.c
    looks for it (sk_dynlib.h: SK_PLATFORM2/3 and SK_LIB_SUFFIX)."""
    ident = comp.model_description.coSimulation.modelIdentifier
    if platform is None:
        return (f"binaries/{build.fmi_platform(comp.fmi_version)}/{ident}"
                f"{build.shared_library_suffix()}")
    return f"binaries/{platform.folder(comp.fmi_version)}/{ident}{platform.suffix}"


def _tables(model) -> list[str]:
    L = ["/* ---- nested FMUs: variables and start values ---- */"]
    infos = []
    for k, cname in enumerate(model.nested):
        lay = model.layouts[cname]
        comp = lay.block.component

        def var(s, base):
            kind = _type_code(comp, s.fmi_type)
            return (f"    {{{s.vr}u, {kind}, {base + s.index}, {_c(s.unit.scale)}, "
                    f"{_c(s.unit.offset)}, {_s(s.variable.name)}}}")

        ins = [var(s, lay.u_off) for s in comp.in_signals]
        outs = [var(s, lay.y_off) for s in comp.out_signals]
        starts = []
        for vname, value in comp.start_values.items():
            v = comp.variables[vname]
            kind = _type_code(comp, v.type)
            starts.append(f"    {{{v.valueReference}u, {kind}, {_c(value)}, {_s(vname)}}}")
        for name, rows, ctype in ((f"nest{k}_in", ins, "SkNestVar"),
                                  (f"nest{k}_out", outs, "SkNestVar"),
                                  (f"nest{k}_start", starts, "SkNestStart")):
            if rows:
                L.append(f"static const {ctype} {name}[{len(rows)}] = {{\n" + ",\n".join(rows)
                         + "\n};")
        md = comp.model_description
        infos.append("    {" + ", ".join([
            str(comp.fmi_version), _s(cname), _s(comp.path.name),
            _s(md.coSimulation.modelIdentifier), _s(md.guid), str(len(ins)), str(len(outs)), str(len(starts)),
            f"nest{k}_in" if ins else "NULL", f"nest{k}_out" if outs else "NULL",
            f"nest{k}_start" if starts else "NULL",
            # the tolerance the component has (fmu.load's), as the Python engines give it
            "0" if comp.tolerance is None else "1",
            _c(0.0 if comp.tolerance is None else comp.tolerance)]) + "}")
    L.append("const SkNestInfo sk_nest_info[SK_NFMU] = {\n" + ",\n".join(infos) + "\n};")
    return L


def mixed_source(model, group_fn: dict, comp_index: dict, start_lines: list) -> str:
    """C of the held-input co-simulation of ``model`` (a FusedModel nesting FMUs), after
    ``start_lines`` (the model's sk_start): the plan's evaluation (``model.evaluation``)
    translated, its groups in ``sk_mixed_outputs``, its steps and their refreshes in
    ``sk_mixed_step`` (the rule: :class:`cosim.plan.Evaluation`). ``group_fn``: the C
    function of each native group."""
    nest_index = {c: k for k, c in enumerate(model.nested)}
    L = ["/* ---- held-input co-simulation of native blocks and nested FMUs (fmu.nesting) ---- */",
         "#include <stdio.h>"]
    L += _tables(model)
    L += ["", *start_lines]

    def evaluate(g, t, L):
        """The group ``g`` (a cosim.plan.Group) at time ``t``, from the inputs as they are."""
        lay = model.layouts[g.component]
        if g.component not in nest_index:
            L.append(f"    {group_fn[g]}({t}, {model.call_args(lay)});")
            return
        k = nest_index[g.component]
        comp = lay.block.component
        ports = set(g.outputs)
        rows = [i for i, sig in enumerate(comp.out_signals) if sig.port in ports]
        L.append(f"    if ((s = sk_nest_write(m, {k}, {t})) != SK_OK) return s;")
        if len(rows) == len(comp.out_signals):
            L.append(f"    if ((s = sk_nest_read(m, {k}, {t}, NULL, 0)) != SK_OK) return s;")
        elif rows:
            L.append(f"    {{ static const int rows[{len(rows)}] = {{{', '.join(map(str, rows))}}};")
            L.append(f"      if ((s = sk_nest_read(m, {k}, {t}, rows, {len(rows)})) != SK_OK) "
                     f"return s; }}")

    L += ["int sk_mixed_outputs(SkModel *m, double t)", "{",
          "    double *X = m->X, *U = m->U, *Y = m->Y;", "    const double *P = m->P;",
          "    int s = SK_OK;"]
    for g in model.evaluation.groups():
        L.append(f"    /* {g.component}: {', '.join(g.outputs)} */")
        L += model.pull_lines(g.component)
        evaluate(g, "t", L)
    L += ["    (void)X; (void)U; (void)Y; (void)P;", "    return s;", "}", ""]

    L += ["int sk_mixed_step(SkModel *m, double t, double h, double t_end, int n)", "{",
          "    double *X = m->X, *U = m->U, *Y = m->Y;", "    const double *P = m->P;",
          "    int s = SK_OK, i;"]
    for step in model.evaluation.steps:
        cname = step.component
        lay = model.layouts[cname]
        L.append(f"    /* {cname} */")
        L += model.pull_lines(cname)
        if cname in nest_index:
            L.append(f"    if ((s = sk_nest_step(m, {nest_index[cname]}, t, h)) != SK_OK) return s;")
        elif lay.block.n_states:
            ci = comp_index[cname]
            nx = lay.block.n_states
            sub = model.plan.layouts[cname].substeps
            L.append(f"    sk_rk4_held(c{ci}_deriv, t, h, n * {sub}, "
                     f"X + {lay.x_off}, {nx}, U + {lay.u_off}, P + {lay.p_off}, m);")
            # the check of cosim.component.BlockComponent.check_states: the first state that
            # is not finite, at t + h
            L.append(f"    for (i = {lay.x_off}; i < {lay.x_off + nx}; i++)")
            L.append("        if (!isfinite(X[i])) {")
            L.append("            m->fail_kind = SK_FAIL_STATE; m->fail_index = i;")
            L.append("            m->fail_time = t + h; m->fail_value = X[i];")
            L.append('            snprintf(m->msg, sizeof m->msg, "state %s is %g at t = %.9g s", '
                     'sk_var_name[sk_x_vr[i]], X[i], t + h);')
            L.append("            return SK_NONFINITE; }")
        for g in step.refresh:  # read by a component stepped after it (cosim.plan.Evaluation)
            evaluate(g, "t_end", L)
    L += ["    (void)X; (void)U; (void)Y; (void)P; (void)i; (void)n; (void)t_end;",
          "    return s;", "}", ""]
    return "\n".join(L)


def extract(model, root: Path, platforms: Sequence["build.Target"] = ()) -> None:
    """Unzip every nested FMU of ``model`` into ``root/<instance>/`` (with an empty
    resources/ folder if the FMU has none), where sk_nest.c looks for it. ExportError if a
    nested FMU has no binary for one of ``platforms`` (default: this machine's)."""
    for cname in model.nested:
        comp = model.layouts[cname].block.component
        target = Path(root) / cname
        if target.exists():
            shutil.rmtree(target)
        target.mkdir(parents=True)
        with zipfile.ZipFile(comp.path) as zf:
            for info in zf.infolist():
                dest = (target / info.filename).resolve()
                if not str(dest).startswith(str(target.resolve())):
                    raise ExportError(f"{comp.path}: archive member {info.filename!r} "
                                      f"points outside the FMU")
            zf.extractall(target)
        (target / "resources").mkdir(exist_ok=True)
        for platform in platforms or [None]:
            lib = _library(comp, platform)
            if not (target / lib).exists():
                where = f"the platform {platform.name}" if platform else "this platform"
                have = sorted(p.name for p in (target / "binaries").glob("*") if p.is_dir()) \
                    if (target / "binaries").is_dir() else []
                raise ExportError(f"cannot nest FMU {cname} ({comp.path.name}) for {where}: "
                                  f"it has no binary {lib}; its binaries: "
                                  f"{', '.join(have) or 'none'}")


__all__ = ["NestedFMU", "is_fmu", "check_nestable", "mixed_source", "extract", "NEST_SOURCE"]
