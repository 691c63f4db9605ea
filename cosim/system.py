"""cosim.System: components, checked connections, fixed inputs and parameters."""
from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from blocks.block import Block
from blocks.ports import BOOLEAN, INTEGER, REAL
from blocks.units import UnitError, conversion_factor

from .component import BlockComponent, Component
from .engines import make_engine
from .plan import ExecutionPlan, WiringError, plan_of
from .results import check_stream_path

_REF = re.compile(r"^(?P<comp>[A-Za-z_][\w]*)\.(?P<port>[A-Za-z_]\w*)(\[(?P<index>\d+)\])?$")
_TYPE_OK = {(REAL, REAL), (INTEGER, INTEGER), (BOOLEAN, BOOLEAN), (INTEGER, REAL), (BOOLEAN, REAL)}


@dataclass(frozen=True)
class PortRef:
    """``component.port`` or ``component.port[i]`` (i from 1) resolved to buffer indices."""

    component: str
    port: str
    index: Optional[int]
    slice: slice

    def __str__(self):
        return f"{self.component}.{self.port}" + (f"[{self.index}]" if self.index else "")

    @property
    def size(self) -> int:
        """Number of elements the reference covers."""
        return self.slice.stop - self.slice.start


@dataclass(frozen=True)
class Connection:
    source_ref: PortRef
    target_ref: PortRef
    factor: float
    offset: float
    gain: float

    @property
    def source(self):
        """(component, port) of the source."""
        return (self.source_ref.component, self.source_ref.port)

    @property
    def target(self):
        """(component, port) of the target."""
        return (self.target_ref.component, self.target_ref.port)


class System:
    """A set of components wired by checked connections.

    Units: a connection between compatible units is scaled automatically (mm -> m: 1e-3);
    incompatible dimensions are an error. An optional linear transform
    ``target = gain * converted(source) + offset`` is applied after conversion, in the
    target's unit.
    """

    def __init__(self, name: str = "system"):
        self.name = name
        self.components: dict[str, Component] = {}
        self.connections: list[Connection] = []
        self.fixed_inputs: dict[tuple[str, str], tuple[PortRef, np.ndarray]] = {}
        #: (start, stop, step) read from a system file (fmu.load_ssp), else None
        self.default_experiment = None
        #: keeps a system file's extracted archive alive while its FMUs are loaded
        self.ssp_source = None
        self._changes = 0  # structural changes (add, connect, set_input): the plan's stamp
        self._plan: Optional[tuple] = None  # (stamp, ExecutionPlan)

    # -- building ------------------------------------------------------------------------------
    def add(self, component: Union[Block, Component], substeps: int = 1) -> Component:
        """Add a block (wrapped for the Python engine, ``substeps`` RK4 steps per macro step)
        or any Component (which has its own substeps, e.g. ``fmu.load(..., substeps=)``);
        names must be unique."""
        comp = self._component(component, substeps)
        if comp.name in self.components:
            raise ValueError(f"{self.name}: a component named {comp.name!r} exists already")
        if not re.match(r"^[A-Za-z_]\w*$", comp.name):
            raise ValueError(f"{self.name}: component name {comp.name!r} is not an identifier")
        self.components[comp.name] = comp
        self._changes += 1
        return comp

    def _component(self, component, substeps) -> Component:
        """``component`` as a Component: a Block wrapped for the Python engine."""
        if isinstance(component, Block):
            return BlockComponent(component, substeps)  # it checks substeps
        if not isinstance(component, Component):
            raise TypeError(f"{self.name}: cannot add {component!r}: not a Block or Component")
        if isinstance(substeps, bool) or substeps != 1:
            raise ValueError(f"{self.name}: {component.name}: substeps={substeps!r} applies to "
                             f"blocks only; a component brings its own (e.g. "
                             f"fmu.load(path, substeps=...))")
        return component

    def replace(self, name: str, component: Union[Block, Component],
                substeps: int = 1) -> Component:
        """Put ``component`` (a Block or any Component, e.g. an FMU from ``fmu.load(path,
        name=name)``) in place of the component ``name``, keeping its connections (gain and
        offset) and fixed inputs; returns the new component.

        The new component must have the same name (the connections and the recorded columns
        refer to it), every port a connection or a fixed input uses, with the same size, a
        compatible type and a unit of the same dimension (a factor such as mm -> m is
        applied): otherwise a WiringError naming the port, and the system is unchanged. Its
        other inputs must be connected or given a value before a run, as any input. The
        replaced component's parameter values do not carry over: the new one has its own.
        """
        old = self[name]
        new = self._component(component, substeps)
        if new.name != name:
            raise ValueError(f"{self.name}: cannot replace {name} by a component named "
                             f"{new.name!r}: the connections and results refer to {name!r} "
                             f"(name it so, e.g. fmu.load(path, name={name!r}))")
        # rebuilt on a copy with the same checks as connect and set_input: all or nothing
        trial = System(self.name)
        trial.components = {n: new if n == name else c for n, c in self.components.items()}
        try:
            for con in self.connections:
                trial.connect(str(con.source_ref), str(con.target_ref), gain=con.gain,
                              offset=con.offset)
            for ref, values in self.fixed_inputs.values():
                if ref.component == name:
                    trial.set_input(str(ref), values)
                else:
                    trial.fixed_inputs[(ref.component, str(ref))] = (ref, values)
        except WiringError as err:
            detail = str(err).replace(f"{self.name}: ", "")  # one system prefix, not three
            raise WiringError(f"{self.name}: cannot replace {name} ({_describe(old)}) by "
                              f"{_describe(new)}: {detail}") from None
        self.components, self.connections = trial.components, trial.connections
        self.fixed_inputs = trial.fixed_inputs
        self._changes += 1
        return new

    def __getitem__(self, name: str) -> Component:
        try:
            return self.components[name]
        except KeyError:
            raise KeyError(f"{self.name}: no component named {name!r}; "
                           f"known: {', '.join(self.components)}") from None

    def port_ref(self, ref: str, direction: str) -> PortRef:
        """``ref`` ('component.port' or 'component.port[i]', i from 1) as a PortRef into the
        component's buffers; ``direction``: 'input' or 'output'. WiringError naming the
        component, the port or the index at fault."""
        m = _REF.match(ref.strip()) if isinstance(ref, str) else None
        if not m:
            raise WiringError(f"{self.name}: {ref!r} is not of the form 'component.port' or "
                                  f"'component.port[i]'")
        if m.group("comp") not in self.components:
            raise WiringError(f"{self.name}: no component named {m.group('comp')!r} (in {ref!r}); "
                              f"known: {', '.join(self.components)}")
        comp = self.components[m.group("comp")]
        port_name = m.group("port")
        ports = comp.outputs if direction == "output" else comp.inputs
        if port_name not in ports:
            other = comp.inputs if direction == "output" else comp.outputs
            hint = f" ({port_name!r} is an {'input' if direction == 'output' else 'output'})" \
                if port_name in other else ""
            raise WiringError(f"{self.name}: {comp.name} has no {direction} {port_name!r}"
                                  f"{hint}; its {direction}s: {', '.join(ports)}")
        port = ports[port_name]
        whole = (comp.output_slices if direction == "output" else comp.input_slices)[port_name]
        index = m.group("index")
        if index is None:
            return PortRef(comp.name, port_name, None, whole)
        i = int(index)
        if not 1 <= i <= port.shape:
            raise WiringError(f"{self.name}: index {i} of {comp.name}.{port_name} is out of "
                                  f"range 1..{port.shape}")
        return PortRef(comp.name, port_name, i, slice(whole.start + i - 1, whole.start + i))

    def connect(self, source: str, target: str, gain: float = 1.0, offset: float = 0.0) -> Connection:
        """Wire an output to an input, checking direction, type, shape, units and drivers."""
        src = self.port_ref(source, "output")
        dst = self.port_ref(target, "input")
        sport = self.components[src.component].outputs[src.port]
        dport = self.components[dst.component].inputs[dst.port]
        where = f"{self.name}: connect {src} -> {dst}"
        for what, value in (("gain", gain), ("offset", offset)):
            if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                    or not math.isfinite(value):
                raise WiringError(f"{where}: {what} must be a finite number, got {value!r}")
        if (sport.type, dport.type) not in _TYPE_OK:
            raise WiringError(f"{where}: type {sport.type} cannot drive type {dport.type}")
        if src.size != dst.size:
            raise WiringError(f"{where}: shape mismatch, {src.size} values into {dst.size}")
        try:
            factor = conversion_factor(sport.unit, dport.unit)
        except UnitError as err:
            raise WiringError(f"{where}: {err}") from None
        for existing in self.connections:
            if existing.target_ref.component == dst.component and _overlap(existing.target_ref.slice, dst.slice):
                raise WiringError(f"{where}: {dst} is already driven by {existing.source_ref}")
        for (cname, pname), (ref, _) in self.fixed_inputs.items():
            if cname == dst.component and _overlap(ref.slice, dst.slice):
                raise WiringError(f"{where}: {ref} has a fixed value already")
        con = Connection(src, dst, float(factor), float(offset), float(gain))
        self.connections.append(con)
        self._changes += 1
        return con

    def set_input(self, target: str, value) -> None:
        """Give an unconnected input (or one element) a constant value, in the input's unit."""
        dst = self.port_ref(target, "input")
        try:
            given = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            given = None
        if given is None or given.ndim > 1 or given.size not in (1, dst.size) or \
                isinstance(value, (str, bytes)):
            raise WiringError(f"{self.name}: value for {dst} must be a number or "
                              f"{dst.size} numbers (its size), got {value!r}")
        values = np.broadcast_to(given.reshape(-1), (dst.size,)).copy()
        if not np.isfinite(values).all():
            raise WiringError(f"{self.name}: value for {dst} is not finite: {value!r}")
        for con in self.connections:
            if con.target_ref.component == dst.component and _overlap(con.target_ref.slice, dst.slice):
                raise WiringError(f"{self.name}: {dst} is driven by {con.source_ref}; "
                                      f"cannot also fix its value")
        key = (dst.component, str(dst))
        if key not in self.fixed_inputs:  # a new value of a fixed input is no new structure
            self._changes += 1
        self.fixed_inputs[key] = (dst, values)

    def set_parameters(self, component: str, **values) -> None:
        """Set parameters of the component ``component`` (validated by it)."""
        self[component].set_parameters(**values)

    # -- checks --------------------------------------------------------------------------------
    def driven_inputs(self, cname: str, fixed: bool = False) -> np.ndarray:
        """Per input element of ``cname``: driven by a connection (or, with ``fixed``, given a
        value by set_input)."""
        driven = np.zeros(len(self.components[cname].u), dtype=bool)
        for con in self.connections:
            if con.target_ref.component == cname:
                driven[con.target_ref.slice] = True
        if fixed:
            for (c, _), (ref, _) in self.fixed_inputs.items():
                if c == cname:
                    driven[ref.slice] = True
        return driven

    def validate(self) -> None:
        """Every input element must be connected or given a value (WiringError naming the
        inputs that are neither)."""
        self.plan().check(algebraic_loops="iterate")

    def plan(self) -> ExecutionPlan:
        """The execution plan of the system's structure (:mod:`cosim.plan`), built once: again
        only after ``add``, ``connect`` or ``set_input``, and shared with every system of the
        same structure (a sweep's runs). Parameter values are not part of it."""
        stamp = (self._changes, len(self.components), len(self.connections),
                 len(self.fixed_inputs))
        if self._plan is None or self._plan[0] != stamp:
            self._plan = (stamp, plan_of(self))
        return self._plan[1]

    # -- running -------------------------------------------------------------------------------
    def simulate(self, start_time=0.0, stop_time=1.0, step=1e-3, output_interval=None,
                 record=None, engine="cosim", order="gauss-seidel", algebraic_loops="error",
                 loop_tolerance=1e-10, loop_max_iterations=100, stream_to=None, progress=None,
                 events=None, solver=None):
        """Run the system; returns a structured array (fields 'time', then 'component.port').

        engine: 'cosim' (each component steps on its own, inputs held over the macro step),
        'monolithic' (all native states as one ODE, RK4 at ``step``/substeps) or 'compiled'
        (the monolithic equations in generated C). order: 'gauss-seidel' or 'jacobi'.
        On failure a SimulationError carries the results computed so far in ``.result``.
        stream_to: a .npy or .csv file path: the rows are written there a chunk at a time
        (memory stays bounded however long the run; :class:`cosim.results.ResultWriter`) and
        the file's Path is returned (read it with :func:`cosim.results.read_result`); on a
        failure the file holds the rows computed so far, ``.result`` is its Path and the
        message says so. A path that cannot be written is a ValueError before the run.
        ``progress``: None or a callable ``progress(t)`` told the simulated time t [s] as the
        run advances (e.g. a :class:`cosim.progress.RunProgress`).
        ``events``: None, or ``'land'`` (engine='compiled' only): the steps are split at the
        blocks' declared time events and land on the state events located from their
        switching functions (the saturations' onsets and ends), so that RK4 keeps its order
        across the switches.
        ``solver`` (engine='compiled' only): None (fixed-step RK4), ``'dopri5'`` or
        ``{'method': 'dopri5', 'rtol': ..., 'atol': ...}``: Dormand-Prince 5(4) with error
        control within each step (:class:`fmu.compiled.CompiledEngine`).
        """
        options = {} if stream_to is None else {"stream_to": check_stream_path(stream_to)}
        compiled = {k: v for k, v in (("events", events), ("solver", solver)) if v is not None}
        if compiled and engine != "compiled":
            raise ValueError(f"{self.name}: {', '.join(f'{k}={v!r}' for k, v in compiled.items())}"
                             f": an option of engine='compiled', not of engine={engine!r}")
        runner = make_engine(self, engine, order=order, algebraic_loops=algebraic_loops,
                             loop_tolerance=loop_tolerance,
                             loop_max_iterations=loop_max_iterations, **compiled)
        return runner.run(start_time, stop_time, step, output_interval, record,
                          progress=progress, **options)

    def linearize(self, *args, **kwargs):
        """Linearize the system about an operating point:
        :func:`cosim.linearize.linearize_system`."""
        from .linearize import linearize_system
        return linearize_system(self, *args, **kwargs)


def _overlap(a: slice, b: slice) -> bool:
    return a.start < b.stop and b.start < a.stop


def _describe(component: Component) -> str:
    """A component for an error text: a block's class, else the component's repr (an FMU's
    names its file)."""
    block = getattr(component, "block", None)
    return f"block {type(block).__name__}" if isinstance(block, Block) else repr(component)
