"""C code generation: a System of native blocks fused into one model, from ``block.equations``.

The generated C is the only model code an exported FMU or the compiled engine contains; the
hand-written runtime (``fmu/runtime``) integrates it. It translates the system's execution
plan (:mod:`cosim.plan`: layout, transfers, groups, steps and refreshes), which the Python
engines interpret, so the master's rules are written once. From the same SymPy expressions the
Python engines lambdify, with ``sympy.cse`` and SymPy's C99 printer (Piecewise becomes
``?:``, every branch evaluated), the generator emits:

* ``sk_stage``: the stage of :class:`cosim.engines.MonolithicEngine` as straight-line code,
  one common-subexpression elimination per connected part of the system: all outputs in the
  plan's order, the connected inputs (the plan's transfers) and all state derivatives. Its subexpressions of fixed parameters only are taken out into
  ``sk_constants``, those of time and fixed parameters only into ``sk_time_functions``: the
  runtime evaluates them less often (:mod:`fmu.stage`);
* per component, the exact output Jacobians C = dg/dx and D = dg/du (for directional
  derivatives);
* for a system nesting external FMUs instead of the stage: per component, one output
  function per evaluation group and the state derivatives, which the held-input
  co-simulation of :mod:`fmu.nesting` calls.

Flat arrays (the plan's layout): ``P`` parameters of all components, then fixed-input values,
then the solver step and the bound on substeps per doStep; ``X`` states of all components;
``U`` inputs; ``Y`` outputs; all in component order.
``K`` constants and ``TF`` time functions of the stage, per connected part.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from functools import cached_property
from typing import Optional, Sequence, Union

from blocks.block import Block, start_parameter_name
from blocks.symbolic import switching_functions
from blocks.units import BASE_UNITS, parse_unit
from cosim.component import BlockComponent
from cosim.schedule import AlgebraicLoopError
from cosim.system import System, WiringError

from . import nesting
from .csource import (ComponentLayout, CPrinter, ExportError, block_key, c_array, c_float,
                      c_string, kept, transfer_lines)
from blocks.lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none

#: kinds of variable (the FMI causality) and the flat array each lives in
PARAMETER, INPUT, OUTPUT, LOCAL, INDEPENDENT = "parameter", "input", "output", "local", "independent"
ARRAY_CODE = {"T": 0, "P": 1, "U": 2, "Y": 3, "X": 4, "DX": 5, "G": 6}
CAUSALITY_CODE = {INDEPENDENT: 0, PARAMETER: 1, INPUT: 2, OUTPUT: 3, LOCAL: 4}
SOLVER_STEP = "solver_step"
#: the parameter bounding the RK4 substeps one doStep may take, and its default
MAX_SUBSTEPS, MAX_SUBSTEPS_DEFAULT = "max_substeps", 1e6


@dataclass
class Variable:
    """One scalar model variable; its FMI value reference is its position in the table."""

    name: str
    causality: str
    array: str
    index: int
    unit: str = ""
    description: str = ""
    start: Optional[float] = None
    min: Optional[float] = None
    max: Optional[float] = None
    min_exclusive: bool = False
    max_exclusive: bool = False
    #: outputs and derivatives: value references of the exposed inputs they depend on directly
    dependencies: list[int] = field(default_factory=list)
    #: outputs and derivatives: value references of the states they depend on directly
    state_dependencies: list[int] = field(default_factory=list)
    #: derivatives: value reference of the state
    derivative_of: Optional[int] = None
    #: FMI variability: 'fixed' for parameters, else the port's ('continuous' or 'discrete')
    variability: str = "continuous"

    def __post_init__(self):
        if self.causality == PARAMETER:
            self.variability = "fixed"

    def declared_bounds(self) -> tuple[Optional[float], Optional[float]]:
        """(min, max) as the modelDescription declares them: FMI bounds are inclusive, so an
        exclusive bound b is declared as the nearest double inside the range (math.nextafter),
        the smallest (largest) value the FMU accepts."""
        lo, hi = self.min, self.max
        if lo is not None and self.min_exclusive:
            lo = math.nextafter(lo, math.inf)
        if hi is not None and self.max_exclusive:
            hi = math.nextafter(hi, -math.inf)
        return lo, hi


class FusedModel:
    """A System of native blocks (or one Block) laid out for C, with its variable table.

    ``exposed_inputs``: 'component.port' or 'component.port[i]' references of inputs that
    become model inputs (default: every input element neither connected nor fixed). A fixed
    input may be exposed: its value becomes the start value. Fixed inputs not exposed become
    parameters ``component.port[i]``. ``exposed_outputs``: outputs that become model outputs
    (default: all); the other outputs and all states are local variables.
    ``model_exchange``: also list the state derivatives ``der(component.state)``.
    ``qualified_names``: variables are named ``component.element``; False (an FMU holding one
    block, see :func:`fmu.export.export`) names them ``element``.
    """

    def __init__(self, target: Union[Block, System], exposed_inputs: Optional[Sequence[str]] = None,
                 exposed_outputs: Optional[Sequence[str]] = None, step: float = 1e-3,
                 model_exchange: bool = False, qualified_names: bool = True):
        if isinstance(target, Block):
            system = System(target.name)
            system.add(target)
        elif isinstance(target, System):
            system = target
        else:
            raise ExportError(f"cannot export {target!r}: expected a Block or a cosim.System")
        foreign = [n for n, c in system.components.items()
                   if not isinstance(c, BlockComponent) and not nesting.is_fmu(c)]
        if foreign:
            from .isolated import isolation_note  # the error's hint; fmu.isolated imports fmpy
            raise ExportError(f"{system.name}: only native blocks and FMUs can be generated as "
                              f"C; neither: {', '.join(foreign)}"
                              f"{''.join(isolation_note(system.components[n]) for n in foreign)}")
        for c in system.components.values():
            if nesting.is_fmu(c):
                nesting.check_nestable(system.name, c)
                if model_exchange:
                    raise ExportError(f"{system.name}: nests FMU {c.name} ({c.path.name}): a "
                                      f"model nesting FMUs is co-simulation only "
                                      f"(model_exchange=False)")
        if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ExportError(f"{system.name}: solver step must be a positive number of "
                              f"seconds, got {step!r}")
        self.system = system
        self.name = system.name
        self.step = float(step)
        #: the system's execution plan (cosim.plan): layout, transfers, groups, steps
        self.plan = system.plan()
        if self.plan.loops:  # the generated code does not iterate loops
            raise ExportError(f"{system.name}: "
                              f"{AlgebraicLoopError([list(loop) for loop in self.plan.loops])}")
        #: what the generated C evaluates: every output, in the plan's groups and steps
        self.evaluation = self.plan.evaluation(None)
        self.layouts: dict[str, ComponentLayout] = {}
        for cname, comp in system.components.items():
            lay = self.plan.layouts[cname]
            b = nesting.NestedFMU(comp) if nesting.is_fmu(comp) else comp.block
            self.layouts[cname] = ComponentLayout(cname, b, lay.p_off, lay.x_off, lay.u_off,
                                                  lay.y_off)
        self.n_block_params, self.NX, self.NU, self.NY = (self.plan.NP, self.plan.NX,
                                                          self.plan.NU, self.plan.NY)
        #: per component, the plan's transfers into its inputs
        self.transfers_into: dict[str, list] = {c: [] for c in self.layouts}
        for tr in self.plan.transfers:
            self.transfers_into[tr.target_component].append(tr)
        # flat U / Y index -> its component's layout (asked per element: a scan is O(N^2))
        self._owner = {"u_off": {}, "y_off": {}}
        for lay in self.layouts.values():
            for attr, size in (("u_off", lay.block.n_inputs), ("y_off", lay.block.n_outputs)):
                start = getattr(lay, attr)
                self._owner[attr].update(dict.fromkeys(range(start, start + size), lay))
        self._inputs_of_elements(exposed_inputs)
        self.NP = self.n_block_params + len(self.fixed) + 2
        self.p_step, self.p_max_substeps = self.NP - 2, self.NP - 1
        self.model_exchange = bool(model_exchange)
        self.qualified_names = bool(qualified_names)
        #: names of the nested FMU components (fmu.nesting), in component order
        self.nested = nesting.nested_names(self)
        self.variables = self._variable_table(exposed_outputs)

    # -- inputs: connected, fixed or exposed ---------------------------------------------------
    def _inputs_of_elements(self, exposed):
        system = self.system
        #: U index -> the plan's Transfer driving it
        self.driver = {tr.target: tr for tr in self.plan.transfers}
        fixed: dict[int, float] = {}
        for (cname, _), (ref, values) in system.fixed_inputs.items():
            for i, v in enumerate(values):
                fixed[self.layouts[cname].u_off + ref.slice.start + i] = float(v)
        names = self.input_element_names()
        self.exposed_p: list[int] = []  # block parameters exposed as inputs (P indices)
        if exposed is None:
            chosen = [j for j in range(self.NU) if j not in self.driver and j not in fixed]
        else:
            chosen = []
            for ref in exposed:
                p_index = self._parameter_ref(ref)
                if p_index is not None:
                    if p_index not in self.exposed_p:
                        self.exposed_p.append(p_index)
                    continue
                try:
                    pref = system.port_ref(ref, "input")
                except (WiringError, KeyError) as err:
                    raise ExportError(self._unknown_input(ref, err)) from None
                for i in range(pref.size):
                    j = self.layouts[pref.component].u_off + pref.slice.start + i
                    if j in self.driver:
                        src = self.driver[j].source
                        raise ExportError(f"{system.name}: cannot expose input {names[j]}: it is "
                                          f"connected to {self.output_element_names()[src]}")
                    if j not in chosen:
                        chosen.append(j)
        self.exposed_u = chosen
        self.u_start: dict[int, float] = {}
        for j in chosen:
            if j in fixed:
                self.u_start[j] = fixed.pop(j)
        missing = [names[j] for j in range(self.NU)
                   if j not in self.driver and j not in fixed and j not in chosen]
        if missing:
            raise ExportError(f"{system.name}: inputs neither connected, fixed nor exposed: "
                              f"{', '.join(missing)} (expose them, connect them or use set_input)")
        self.fixed = fixed  # U index -> value, stored in P after the block parameters
        self.fixed_p = {j: self.n_block_params + k for k, j in enumerate(sorted(fixed))}

    def _unknown_input(self, ref, err) -> str:
        """Why ``ref`` is neither an input nor a parameter, naming what the component has."""
        cname, _, name = str(ref).partition(".")
        lay = self.layouts.get(cname)
        if lay is None:
            return f"exposed input {ref!r}: {err}"
        inputs = [p.name for p in lay.block.equations.inputs]
        params = [p.name for p in lay.block.equations.parameters]
        return (f"exposed input {ref!r}: {cname} has no input or parameter {name!r}; its "
                f"inputs: {', '.join(inputs) or 'none'}; its parameters: "
                f"{', '.join(params) or 'none'}")

    def _parameter_ref(self, ref) -> Optional[int]:
        """P index of 'component.parameter' (a parameter exposed as an input), else None."""
        cname, _, pname = str(ref).partition(".")
        lay = self.layouts.get(cname)
        if lay is None:
            return None
        names = [p.name for p in lay.block.equations.parameters]
        return lay.p_off + names.index(pname) if pname in names else None

    def input_element_names(self) -> list[str]:
        """``component.input[i]`` of every scalar input, in the model's order."""
        return [f"{c}.{e}" for c, lay in self.layouts.items()
                for port in lay.block.equations.inputs for e in port.elements]

    def output_element_names(self) -> list[str]:
        """``component.output[i]`` of every scalar output, in the model's order."""
        return [f"{c}.{e}" for c, lay in self.layouts.items()
                for port in lay.block.equations.outputs for e in port.elements]

    def state_element_names(self) -> list[str]:
        """``component.state[i]`` of every scalar state, in the model's order."""
        return [f"{c}.{e}" for c, lay in self.layouts.items()
                for s in lay.block.equations.states for e in s.elements]

    # -- variable table ------------------------------------------------------------------------
    def _variable_table(self, exposed_outputs):
        vars_: list[Variable] = [Variable("time", INDEPENDENT, "T", 0, "s", "simulation time")]
        for cname, lay in self.layouts.items():
            values = lay.block.parameter_vector
            for k, par in enumerate(lay.block.equations.parameters):
                if lay.p_off + k not in self.exposed_p:
                    vars_.append(Variable(self.variable_name(cname, par.name), PARAMETER, "P", lay.p_off + k,
                                          par.unit, par.description, float(values[k]), par.min,
                                          par.max, par.min_exclusive, par.max_exclusive))
        in_ports = self._element_ports("inputs")
        for j, pj in sorted(self.fixed_p.items(), key=lambda kv: kv[1]):
            port, name = in_ports[j]
            vars_.append(Variable(name, PARAMETER, "P", pj, port.unit,
                                  f"fixed input: {port.description}", self.fixed[j]))
        vars_.append(Variable(SOLVER_STEP, PARAMETER, "P", self.p_step, "s",
                              "fixed internal step of the RK4 solver; a communication step h "
                              "takes h/solver_step equal substeps, rounded up (to the nearest "
                              "integer within rounding of one)", self.step, 0.0,
                              min_exclusive=True))
        vars_.append(Variable(MAX_SUBSTEPS, PARAMETER, "P", self.p_max_substeps, "1",
                              "most RK4 substeps one doStep may take: a longer communication "
                              "step is refused before any work", MAX_SUBSTEPS_DEFAULT, 1.0, 1e9))
        input_vr = {}
        for j in self.exposed_u:
            port, name = in_ports[j]
            lay = self._layout_of("u_off", j)
            local = j - lay.u_off
            start = self.u_start.get(j)
            if start is None:
                start = float(port.start[local - lay.block.input_slices[port.name].start]) \
                    if port.start is not None else 0.0
            input_vr[j] = len(vars_)
            vars_.append(Variable(name, INPUT, "U", j, port.unit, port.description, start,
                                  port.min, port.max, variability=port.variability))
        param_vr = {}
        for pj in self.exposed_p:
            lay = next(l for l in self.layouts.values()
                       if l.p_off <= pj < l.p_off + len(l.block.equations.parameters))
            par = lay.block.equations.parameters[pj - lay.p_off]
            param_vr[pj] = len(vars_)
            vars_.append(Variable(self.variable_name(lay.name, par.name), INPUT, "P", pj, par.unit,
                                  f"parameter as an input: {par.description}",
                                  float(lay.block.parameter_vector[pj - lay.p_off]), par.min,
                                  par.max, par.min_exclusive, par.max_exclusive))
        out_ports = self._element_ports("outputs")
        if exposed_outputs is None:
            exposed_y = list(range(self.NY))
        else:
            exposed_y = []
            for ref in exposed_outputs:
                try:
                    pref = self.system.port_ref(ref, "output")
                except (WiringError, KeyError) as err:
                    raise ExportError(f"exposed output {ref!r}: {err}") from None
                for i in range(pref.size):
                    j = self.layouts[pref.component].y_off + pref.slice.start + i
                    if j not in exposed_y:
                        exposed_y.append(j)
        deps, x_deps, p_deps = self._output_dependencies()
        first_state_vr = len(vars_) + len(exposed_y) + (self.NY - len(exposed_y))
        for j in exposed_y:
            port, name = out_ports[j]
            vars_.append(Variable(name, OUTPUT, "Y", j, port.unit, port.description,
                                  dependencies=sorted([input_vr[i] for i in deps[j]] +
                                                      [param_vr[i] for i in p_deps[j]]),
                                  state_dependencies=sorted(first_state_vr + i
                                                            for i in x_deps[j]),
                                  variability=port.variability))
        shown = set(exposed_y)
        for j in range(self.NY):
            if j not in shown:
                port, name = out_ports[j]
                vars_.append(Variable(name, LOCAL, "Y", j, port.unit, port.description,
                                      variability=port.variability))
        assert len(vars_) == first_state_vr
        state_units = []
        for cname, lay in self.layouts.items():
            k = lay.x_off
            for s in lay.block.equations.states:
                for e in s.elements:
                    vars_.append(Variable(self.variable_name(cname, e), LOCAL, "X", k, s.unit,
                                          f"state: {s.description}"))
                    state_units.append(s.unit)
                    k += 1
        if self.model_exchange:
            d_deps, d_x_deps, d_p_deps = self._derivative_dependencies()
            for k in range(self.NX):
                state = vars_[first_state_vr + k]
                vars_.append(Variable(f"der({state.name})", LOCAL, "DX", k,
                                      _per_second(state_units[k]),
                                      f"derivative of {state.name}",
                                      dependencies=sorted([input_vr[i] for i in d_deps[k]] +
                                                          [param_vr[i] for i in d_p_deps[k]]),
                                      state_dependencies=sorted(first_state_vr + i
                                                                for i in d_x_deps[k]),
                                      derivative_of=first_state_vr + k))
            # the event indicators, which FMI 3.0 declares as variables (EventIndicator)
            for cname, (off, n) in self.indicator_offsets.items():
                for i, g in enumerate(_indicator_exprs(self.layouts[cname].block)):
                    vars_.append(Variable(self.variable_name(cname, f"event_indicator[{i + 1}]"),
                                          LOCAL, "G", off + i, "",
                                          f"event indicator (a state event where it changes "
                                          f"sign): {g}"))
        seen = {}
        for v in vars_:
            if v.name in seen:
                raise ExportError(f"{self.name}: variable name {v.name!r} occurs twice "
                                  f"({seen[v.name]} and {v.causality})")
            seen[v.name] = v.causality
        return vars_

    def variable_name(self, component: str, element: str) -> str:
        """The FMI name of a component's parameter, port element or state element."""
        return f"{component}.{element}" if self.qualified_names else element

    def _layout_of(self, attr, j) -> ComponentLayout:
        """The component whose slice of U ('u_off') or Y ('y_off') holds flat index j."""
        try:
            return self._owner[attr][j]
        except KeyError:
            raise IndexError(f"{self.name}: no component holds {attr[0].upper()}[{j}]") from None

    def _element_ports(self, which):
        out = []
        for cname, lay in self.layouts.items():
            ports = lay.block.equations.inputs if which == "inputs" else lay.block.equations.outputs
            for port in ports:
                for e in port.elements:
                    out.append((port, self.variable_name(cname, e)))
        return out

    def _direct(self, lay, kind: str, i: int):
        """Flat (U, X, exposed P) indices of the inputs, states and input parameters of
        ``lay`` that its output (``kind`` 'outputs') or state derivative ('derivatives') ``i``
        contains (the block's dependencies, read off its expressions once per structure)."""
        u, x, p = lay.block.dependencies[kind][i]
        return ({lay.u_off + k for k in u}, {lay.x_off + k for k in x},
                {lay.p_off + k for k in p if lay.p_off + k in self.exposed_p})

    def _through_inputs(self, u_direct, memo):
        """Exposed inputs, states and input parameters reached from flat input indices
        through connections."""
        exposed, deps = set(self.exposed_u), (set(), set(), set())
        for ui in u_direct:
            if ui in exposed:
                deps[0].add(ui)
            elif ui in self.driver:
                for mine, theirs in zip(deps, self._of_output(self.driver[ui].source, memo)):
                    mine |= theirs
        return deps

    def _of_output(self, j, memo):
        if j not in memo:
            memo[j] = (set(), set(), set())  # no loops here (the plan's were refused)
            lay = self._layout_of("y_off", j)
            u_direct, x_direct, p_direct = self._direct(lay, "outputs", j - lay.y_off)
            u_deps, x_deps, p_deps = self._through_inputs(u_direct, memo)
            memo[j] = (u_deps, x_deps | x_direct, p_deps | p_direct)
        return memo[j]

    def _output_dependencies(self):
        """For each Y element: the exposed U elements, the X elements and the input
        parameters it depends on directly (feedthrough through connections; structural,
        read off the expressions)."""
        memo: dict = {}
        triples = [self._of_output(j, memo) for j in range(self.NY)]
        return tuple([t[k] for t in triples] for k in range(3))

    def initial_dependencies(self) -> dict[int, list[int]]:
        """Per initial unknown (value reference of an output; for model exchange also of a
        state or derivative): the value references of the knowns of Initialization Mode it
        depends on: exposed inputs and parameters, the fixed inputs' parameters and the state
        start parameters (the initial states), through connections. The same feedthrough as
        the outputs' dependencies, read off the blocks' expressions (structural)."""
        vr_of = {(v.array, v.index): vr for vr, v in enumerate(self.variables)
                 if v.causality in (PARAMETER, INPUT)}
        start_p = {x: p for lay in self.layouts.values() for x, p in state_start_indices(lay)}
        memo: dict[int, set] = {}

        def knowns(lay, u, x, p) -> set:
            found = {("P", lay.p_off + k) for k in p} | {("P", start_p[lay.x_off + k]) for k in x}
            for k in u:
                ui = lay.u_off + k
                if ui in self.driver:
                    found |= of_output(self.driver[ui].source)
                elif ui in self.fixed_p:
                    found.add(("P", self.fixed_p[ui]))
                else:
                    found.add(("U", ui))
            return found

        def of_output(j) -> set:
            if j not in memo:
                memo[j] = set()  # no loops here (the plan's were refused)
                lay = self._layout_of("y_off", j)
                memo[j] = knowns(lay, *lay.block.dependencies["outputs"][j - lay.y_off])
            return memo[j]

        out = {}
        for vr, v in enumerate(self.variables):
            if v.causality == OUTPUT:
                found = of_output(v.index)
            elif self.model_exchange and v.array == "X":
                found = {("P", start_p[v.index])}
            elif self.model_exchange and v.array == "DX":
                lay = next(l for l in self.layouts.values()
                           if l.x_off <= v.index < l.x_off + l.block.n_states)
                found = knowns(lay, *lay.block.dependencies["derivatives"][v.index - lay.x_off])
            else:
                continue
            out[vr] = sorted(vr_of[k] for k in found)
        return out

    def _derivative_dependencies(self):
        memo: dict = {}
        out = ([], [], [])
        for lay in self.layouts.values():
            for i in range(lay.block.n_states):
                u_direct, x_direct, p_direct = self._direct(lay, "derivatives", i)
                u_deps, x_deps, p_deps = self._through_inputs(u_direct, memo)
                out[0].append(u_deps)
                out[1].append(x_deps | x_direct)
                out[2].append(p_deps | p_direct)
        return out

    # -- C source ------------------------------------------------------------------------------
    def sources(self, values: bool = True) -> dict[str, str]:
        """Generated files: sk_model.h, sk_model.c (equations and structure) and
        sk_start_values.c (start values of parameters and inputs; zeros if not ``values``,
        for the compiled engine, which passes values at run time and so never rebuilds when
        they change)."""
        return {"sk_model.h": self._header(), "sk_model.c": self._source(),
                "sk_start_values.c": self._value_tables(values)}

    def _header(self) -> str:
        ncd = max([lay.block.n_outputs * max(lay.block.n_states, lay.block.n_inputs, 1)
                   for lay in self.layouts.values()] or [1])
        nk, ntf = (0, 0) if self.nested else self.stage[1:]  # sizes of K and TF
        return "\n".join([
            "/* Generated by skidsteer-cosim fmu.codegen from the blocks' symbolic equations."
            " Do not edit. */",
            "#ifndef SK_MODEL_H", "#define SK_MODEL_H",
            f'#define SK_MODEL_NAME "{self.name}"',
            f"#define SK_NP {self.NP}", f"#define SK_NX {self.NX}", f"#define SK_NU {self.NU}",
            f"#define SK_NY {self.NY}", f"#define SK_NVARS {len(self.variables)}",
            f"#define SK_P_STEP {self.p_step}", f"#define SK_P_MAX_SUBSTEPS {self.p_max_substeps}",
            f"#define SK_NCD {ncd}",
            f"#define SK_MODEL_EXCHANGE {int(self.model_exchange)}",
            f"#define SK_NK {nk}", f"#define SK_NTF {ntf}",
            f"#define SK_NG {self.NG}",
            *(nesting.header_lines(self) if self.nested else []),
            "#endif", ""])

    def _source(self) -> str:
        parts = [_PREAMBLE]
        comp_index = {c: i for i, c in enumerate(self.layouts)}
        if self.nested:  # per-group functions for the held-input co-simulation (fmu.nesting)
            groups_of: dict[str, list] = {c: [] for c in self.layouts}
            for g in self.evaluation.groups():
                groups_of[g.component].append(g)
            group_fn = {}
            for cname, lay in self.layouts.items():
                ci = comp_index[cname]
                if cname in self.nested:
                    parts.append(f"/* ---- component {cname}: nested FMU "
                                 f"{lay.block.component.path.name} ---- */")
                    continue
                code = _group_code(lay.block, tuple(g.outputs for g in groups_of[cname]))
                parts.append(f"/* ---- component {cname}: {type(lay.block).__name__} ---- */")
                parts.append(code.replace("@", f"c{ci}_"))
                for k, g in enumerate(groups_of[cname]):
                    group_fn[g] = f"c{ci}_out{k}"
            parts.append(nesting.mixed_source(self, group_fn, comp_index, start_source(self)))
        else:
            for cname, lay in self.layouts.items():
                parts.append(f"/* ---- component {cname}: {type(lay.block).__name__}, output "
                             f"Jacobians ---- */")
                parts.append(_jacobian_code(lay.block).replace("@", f"c{comp_index[cname]}_"))
            parts.append(self._fused(comp_index))
        parts.append(self._next_event(comp_index))
        parts.append(self._indicators(comp_index))
        parts.append(self._tables())
        return "\n".join(parts)

    def call_args(self, lay, x="X", u="U", p="P", y="Y"):
        """The C arguments of a block function: the arrays offset to the block ``lay``."""
        return f"{x} + {lay.x_off}, {u} + {lay.u_off}, {p} + {lay.p_off}, {y} + {lay.y_off}"

    def pull_lines(self, cname, what="U", src="Y", offsets=True) -> list[str]:
        """C lines setting the connected inputs of ``cname`` from their sources: the plan's
        transfers (:func:`fmu.csource.transfer_lines`)."""
        return transfer_lines(self.transfers_into[cname], what, src, offsets)

    def _fused(self, comp_index) -> str:
        L = [self.stage[0], "/* ---- fused system ---- */", *start_source(self)]
        # Directional derivatives: forward propagation in the plan's order, exact per block.
        L += ["void sk_directional(double t, const double *X, double *U, const double *P,",
              "                    const double *Y, const double *dX, double *dU, double *dY,",
              "                    double *C, double *D)", "{"]
        for g in self.evaluation.groups():
            lay = self.layouts[g.component]
            b = lay.block
            ci = comp_index[g.component]
            L += self.pull_lines(g.component)
            L += self.pull_lines(g.component, "dU", "dY", offsets=False)
            L.append(f"    c{ci}_jac(t, {self.call_args(lay)}, C, D);")
            rows = list(g.indices)
            L.append(f"    {{ static const int rows[{len(rows)}] = {{{', '.join(map(str, rows))}}};")
            L.append(f"      for (int r = 0; r < {len(rows)}; r++) {{ double s = 0.0; int i = rows[r];")
            if b.n_states:
                L.append(f"        for (int c = 0; c < {b.n_states}; c++) s += C[i * {b.n_states} + c]"
                         f" * dX[{lay.x_off} + c];")
            if b.n_inputs:
                L.append(f"        for (int c = 0; c < {b.n_inputs}; c++) s += D[i * {b.n_inputs} + c]"
                         f" * dU[{lay.u_off} + c];")
            L.append(f"        dY[{lay.y_off} + i] = s; }} }}")
        L += ["    (void)t; (void)X; (void)U; (void)P; (void)Y; (void)dX; (void)dU; (void)dY;",
              "    (void)C; (void)D;", "}", ""]
        return "\n".join(L)

    def _next_event(self, comp_index) -> str:
        """C of ``sk_next_event``: the earliest time event strictly after t [s] of the blocks
        that declare one (Block.next_event), HUGE_VAL if none."""
        L, calls = [], []
        for cname, lay in self.layouts.items():
            if cname in self.nested or lay.block.equations.next_event is None:
                continue
            prefix = f"c{comp_index[cname]}_"
            L.append(_next_event_code(lay.block).replace("@", prefix))
            calls += [f"    {prefix}next_event(t, NULL, NULL, P + {lay.p_off}, &e);",
                      "    if (e < te) te = e;"]
        return "\n".join([*L, "/* ---- next time event ---- */",
                          "double sk_next_event(double t, const double *P)", "{",
                          "    double te = HUGE_VAL, e;", *calls,
                          "    (void)t; (void)P; (void)e;", "    return te;", "}", ""])

    @cached_property
    def indicator_offsets(self) -> dict:
        """Component -> (offset, count) of its event indicators in G: the switching functions
        of its Piecewise conditions (:func:`blocks.symbolic.switching_functions`); none for a
        model nesting FMUs (its steps are held-input co-simulation)."""
        out, k = {}, 0
        for cname, lay in self.layouts.items():
            n = 0 if self.nested else len(_indicator_exprs(lay.block))
            if n:
                out[cname] = (k, n)
                k += n
        return out

    @property
    def NG(self) -> int:
        """Number of event indicators (state events: saturations, ``select`` switchings)."""
        return sum(n for _, n in self.indicator_offsets.values())

    def _indicators(self, comp_index) -> str:
        """C of ``sk_indicators``: the event indicators at (t, X) into G, from the connected
        inputs U of the stage at (t, X) (which must have been evaluated)."""
        L, calls = [], []
        for cname, (off, _) in self.indicator_offsets.items():
            lay, prefix = self.layouts[cname], f"c{comp_index[cname]}_"
            L.append(_indicator_code(lay.block).replace("@", prefix))
            calls.append(f"    {prefix}indicators(t, X + {lay.x_off}, U + {lay.u_off}, "
                         f"P + {lay.p_off}, G + {off});")
        return "\n".join([*L, "/* ---- event indicators ---- */",
                          "void sk_indicators(double t, const double *X, const double *U, "
                          "const double *P, double *G)", "{", *calls,
                          "    (void)t; (void)X; (void)U; (void)P; (void)G;", "}", ""])

    @cached_property
    def stage(self) -> tuple[str, int, int]:
        """(C of ``sk_constants``, ``sk_time_functions`` and ``sk_stage``, number of constants,
        number of time functions): :mod:`fmu.stage`."""
        from .stage import stage_source  # here: fmu.stage needs SymPy at import, a warm run none
        return stage_source(self)

    def _value_tables(self, values: bool) -> str:
        p_default, u_default = [0.0] * self.NP, [0.0] * self.NU
        if values:
            for v in self.variables:
                if v.array == "P":
                    p_default[v.index] = v.start
                elif v.array == "U":
                    u_default[v.index] = v.start
            for cname, lay in self.layouts.items():  # connected inputs start at the port start
                for port in lay.block.equations.inputs:
                    if port.start is not None:
                        for k, val in enumerate(port.start):
                            j = lay.u_off + lay.block.input_slices[port.name].start + k
                            if j not in self.exposed_u:
                                u_default[j] = float(val)
        return "\n".join([
            "/* Generated by skidsteer-cosim fmu.codegen: start values. Do not edit. */",
            '#include "sk_runtime.h"',
            c_array("double", "sk_p_default", map(c_float, p_default), self.NP),
            c_array("double", "sk_u_default", map(c_float, u_default), self.NU), ""])

    def _tables(self) -> str:
        p_min, p_max, p_flags = ["-HUGE_VAL"] * self.NP, ["HUGE_VAL"] * self.NP, [0] * self.NP
        for v in self.variables:
            if v.array == "P":
                if v.min is not None:
                    p_min[v.index] = c_float(v.min)
                if v.max is not None:
                    p_max[v.index] = c_float(v.max)
                p_flags[v.index] = int(v.min_exclusive) | 2 * int(v.max_exclusive)
        y_vr, x_vr = [0] * max(self.NY, 1), [0] * max(self.NX, 1)
        for vr, v in enumerate(self.variables):
            if v.array == "Y":
                y_vr[v.index] = vr
            elif v.array == "X":
                x_vr[v.index] = vr
        nominal = [c_float(s.nominal or 1.0) for lay in self.layouts.values()
                   for s in lay.block.equations.states for _ in s.elements]
        arr = c_array
        names = ",\n    ".join(c_string(v.name) for v in self.variables)
        return "\n".join([
            "/* ---- tables ---- */",
            arr("double", "sk_p_min", p_min, self.NP),
            arr("double", "sk_p_max", p_max, self.NP),
            arr("int", "sk_p_flags", p_flags, self.NP),
            arr("int", "sk_var_array", (ARRAY_CODE[v.array] for v in self.variables),
                len(self.variables)),
            arr("int", "sk_var_index", (v.index for v in self.variables), len(self.variables)),
            arr("int", "sk_var_causality", (CAUSALITY_CODE[v.causality] for v in self.variables),
                len(self.variables)),
            arr("int", "sk_y_vr", y_vr, self.NY), arr("int", "sk_x_vr", x_vr, self.NX),
            # the outputs in the plan's evaluation order: the non-finite check names the first
            # in this order, as the Python engines do (cosim.component.check_outputs)
            arr("int", "sk_y_order", (self.layouts[g.component].y_off + i
                                      for g in self.evaluation.groups() for i in g.indices),
                self.NY),
            arr("double", "sk_x_nominal", nominal, self.NX),
            f"const char *const sk_var_name[{len(self.variables)}] = {{\n    {names}\n}};", ""])


# ---- per-block code (one per block structure: identical blocks share the text) ---------------

_PREAMBLE = """/* Generated by skidsteer-cosim fmu.codegen from the blocks' symbolic equations
   (Block.declare in the blocks package). Do not edit: re-export instead. */
#include <math.h>
#include "sk_runtime.h"
#include "sk_math.h"
""" + "\n".join(f"#ifndef {name}\n#define {name} {value}\n#endif" for name, value in [
    ("M_E", "2.718281828459045235360287"), ("M_LOG2E", "1.442695040888963407359925"),
    ("M_LOG10E", "0.434294481903251827651129"), ("M_LN2", "0.693147180559945309417232"),
    ("M_LN10", "2.302585092994045684017991"), ("M_PI", "3.141592653589793238462643"),
    ("M_PI_2", "1.570796326794896619231322"), ("M_PI_4", "0.785398163397448309615661"),
    ("M_1_PI", "0.318309886183790671537767"), ("M_2_PI", "0.636619772367581343075535"),
    ("M_2_SQRTPI", "1.128379167095512573896159"), ("M_SQRT2", "1.414213562373095048801689"),
    ("M_SQRT1_2", "0.707106781186547524400844")]) + "\n"


def _function(name: str, exprs: Sequence[sp.Expr], targets: Sequence[str], names: dict,
              signature: str) -> str:
    temps, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("w"))
    printer = CPrinter(names)
    lines = [f"static void {name}({signature})", "{"]
    for sym, expr in temps:
        lines.append(f"    const double {sym} = {printer.doprint(expr)};")
    for target, expr in zip(targets, reduced):
        lines.append(f"    {target} = {printer.doprint(expr)};")
    lines.append("    (void)t; (void)x; (void)u; (void)p;")
    lines.append("}")
    return "\n".join(lines)


def _block_names(eq) -> dict:
    """Block symbols -> their C names inside a per-block function (t, x[i], u[i], p[i])."""
    names = {eq.time: "t"}
    for arr, syms in (("x", eq.state_symbols), ("u", eq.input_symbols), ("p", eq.parameter_symbols)):
        for i, s in enumerate(syms):
            names[s] = f"{arr}[{i}]"
    return names


def _make_group_code(block, groups) -> str:
    eq = block.equations
    names = _block_names(eq)
    sig_y = "double t, const double *x, const double *u, const double *p, double *y"
    out = []
    for k, outputs in enumerate(groups):
        idx = [i for o in outputs for i in range(block.output_slices[o].start,
                                                 block.output_slices[o].stop)]
        out.append(_function(f"@out{k}", [eq.output_exprs[i] for i in idx],
                             [f"y[{i}]" for i in idx], names, sig_y))
    if eq.state_symbols:
        out.append(_function("@deriv", eq.derivative_exprs,
                             [f"dx[{i}]" for i in range(len(eq.state_symbols))], names,
                             "double t, const double *x, const double *u, const double *p, "
                             "double *dx"))
    return "\n\n".join(out) + "\n"


def _make_jacobian_code(block) -> str:
    eq = block.equations
    g = sp.Matrix(eq.output_exprs)
    exprs, targets = [], []
    for arr, syms in (("C", eq.state_symbols), ("D", eq.input_symbols)):
        if syms and eq.output_exprs:
            J = g.jacobian(sp.Matrix(syms))
            for r in range(J.shape[0]):
                for c in range(J.shape[1]):
                    exprs.append(J[r, c])
                    targets.append(f"{arr}[{r * len(syms) + c}]")
    body = _function("@jac", exprs, targets, _block_names(eq),
                     "double t, const double *x, const double *u, const double *p, "
                     "const double *y, double *C, double *D")
    body = body.replace("    (void)t; (void)x; (void)u; (void)p;",
                        "    (void)t; (void)x; (void)u; (void)p; (void)y; (void)C; (void)D;")
    return body + "\n"


#: (block structure, what) -> C text: like a block's compiled equations, one per structure
_BLOCK_CODE: dict = {}


def _group_code(block: Block, groups: tuple) -> str:
    """C of one block's outputs, one function per evaluation group ('@out<k>'), and of its
    derivatives ('@deriv'); '@' becomes the component's prefix."""
    return kept(_BLOCK_CODE, (block_key(block), "groups", groups),
                lambda: _make_group_code(block, groups))


def _jacobian_code(block: Block) -> str:
    """C of one block's output Jacobians C = dg/dx and D = dg/du ('@jac')."""
    return kept(_BLOCK_CODE, (block_key(block), "jacobians"), lambda: _make_jacobian_code(block))


def _next_event_code(block: Block) -> str:
    """C of one block's declared next time event ('@next_event')."""
    return kept(_BLOCK_CODE, (block_key(block), "next_event"), lambda: _function(
        "@next_event", [block.equations.next_event], ["*te"], _block_names(block.equations),
        "double t, const double *x, const double *u, const double *p, double *te"))


def _indicator_exprs(block: Block) -> list:
    """One block's event indicators: the switching functions of the Piecewise conditions of
    its outputs and derivatives that depend on more than time and parameters."""
    eq = block.equations
    return kept(_BLOCK_CODE, (block_key(block), "indicator_exprs"), lambda: switching_functions(
        [*eq.output_exprs, *eq.derivative_exprs], [eq.time, *eq.parameter_symbols]))


def _indicator_code(block: Block) -> str:
    """C of one block's event indicators ('@indicators')."""
    return kept(_BLOCK_CODE, (block_key(block), "indicators"), lambda: _function(
        "@indicators", _indicator_exprs(block), [f"g[{i}]" for i in range(
            len(_indicator_exprs(block)))], _block_names(block.equations),
        "double t, const double *x, const double *u, const double *p, double *g"))


_SECOND = re.compile(r"^s(-?\d+)?$")


def _per_second(unit: str) -> str:
    """The unit of a time derivative in the standard unit syntax (Modelica Language Spec 19.1,
    one '/' and a product of factors below it): 'm' -> 'm/s', 'm/s' -> 'm/s2',
    'rad/s2' -> 'rad/s3', 'N/K' -> 'N/K.s'."""
    if unit in ("", "1"):
        return "1/s"
    if "/" not in unit:
        text = f"{unit}/s"
    else:
        num, den = unit.split("/", 1)
        factors = den.split(".")
        for k, factor in enumerate(factors):
            m = _SECOND.match(factor)
            if m:
                n = int(m.group(1) or 1) + 1
                factors[k] = "" if n == 0 else (f"s{n}" if n != 1 else "s")
                break
        else:
            factors.append("s")
        den = ".".join(f for f in factors if f)
        text = f"{num}/{den}" if den else num
    expected = parse_unit(unit).exponents
    got = parse_unit(text).exponents
    s_index = BASE_UNITS.index("s")
    if got != tuple(e - (i == s_index) for i, e in enumerate(expected)):
        raise ExportError(f"unit of the derivative of {unit!r}: {text!r} does not parse as "
                          f"{unit}/s")
    return text


def state_start_indices(lay) -> list[tuple[int, int]]:
    """(X index, P index of its ``*_start`` parameter) of each state element of a component."""
    index = {p.name: k for k, p in enumerate(lay.block.equations.parameters)}
    out, k = [], lay.x_off
    for s in lay.block.equations.states:
        for e in s.elements:
            out.append((k, lay.p_off + index[start_parameter_name(e)]))
            k += 1
    return out


def start_source(model) -> list:
    """C of ``sk_start``: states from their ``*_start`` parameters, fixed inputs from theirs."""
    L = ["void sk_start(const double *P, double *X, double *U)", "{"]
    for lay in model.layouts.values():
        for x, p in state_start_indices(lay):
            L.append(f"    X[{x}] = P[{p}];")
    for j, pj in sorted(model.fixed_p.items()):
        L.append(f"    U[{j}] = P[{pj}];")
    return L + ["    (void)P; (void)X; (void)U;", "}", ""]
