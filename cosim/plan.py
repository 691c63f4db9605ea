"""The execution plan of a System: what its structure means for a run, built once per
structure and shared by every engine (docs/master.md, "Architecture").

A System's *structure* fixes what a run does but not its numbers: the components (for a
native block its class, ``structure()`` and substeps), the connections (ends, unit factor,
gain, offset) and which input elements have fixed values. Parameter values and fixed-input
values are not structure: a sweep that only changes them runs on one plan, and the compiled
engine keeps its generated C and its library with the plan (:meth:`ExecutionPlan.derived`).

The plan holds

* the flat layout (:class:`Layout`): per component its offsets in the flat arrays P
  (parameters), X (states), U (inputs) and Y (outputs); a native block's parameters and
  states are in P and X, any other component keeps its own;
* the transfers (:class:`Transfer`): for every connected input element ``u = gain * y +
  offset`` (gain: the unit factor times the connection's gain), a plain copy when the gain
  is 1 and the offset 0; per target component the same as runs of consecutive elements
  (:class:`Run`);
* the fixed input elements, and those neither connected nor fixed (a run refuses them);
* the evaluation groups (the outputs of one component at one level, in schedule order,
  :mod:`cosim.schedule`) and the algebraic loops;
* the step order, and per step what it must refresh (:meth:`ExecutionPlan.evaluation`);
* the substeps of each component.

The Python engines (:mod:`cosim.engines`) interpret it, or run it as Python printed from it
(:mod:`cosim.fused`: the monolithic engine's stages, the co-simulation's macro step); the C
generator (:mod:`fmu.codegen`, :mod:`fmu.stage`, :mod:`fmu.nesting`) translates it into the C
of the compiled engine and of exported FMUs. The time grid is not structure: :class:`cosim.clock.Clock` per run.
"""
from __future__ import annotations

import threading
from types import MappingProxyType
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Optional, Union

from .component import BlockComponent
from .schedule import AlgebraicLoopError, build_schedule

#: plans kept for systems of shareable structure (the oldest goes first)
CACHE_SIZE = 64


class WiringError(ValueError):
    """A connection or fixed input is invalid, or an input is neither; the message names the
    ends, the port or the element at fault."""


class Layout(NamedTuple):
    """One component in the flat arrays. ``native``: a native block, whose parameters and
    states are in P and X (``n_parameters``, ``n_states``); ``inputs`` and ``outputs``: per
    port (name, first element, end) in the component's own ``u`` and ``y``."""

    name: str
    native: bool
    n_parameters: int
    n_states: int
    n_inputs: int
    n_outputs: int
    p_off: int
    x_off: int
    u_off: int
    y_off: int
    substeps: int
    inputs: tuple
    outputs: tuple


class Transfer(NamedTuple):
    """One connected input element: ``U[target] = gain * Y[source] + offset`` (flat indices;
    ``target_index`` and ``source_index`` in the components' own ``u`` and ``y``), a plain
    copy when ``copy``. The gain is the unit factor times the connection's gain."""

    target: int
    source: int
    gain: float
    offset: float
    target_component: str
    target_index: int
    source_component: str
    source_index: int

    @property
    def copy(self) -> bool:
        """A plain copy: gain 1 and offset 0 (no rounding, as a connection without units)."""
        return self.gain == 1 and self.offset == 0


class Run(NamedTuple):
    """Consecutive transfers into one component from one source with one gain and offset:
    ``u[target_start:target_stop]`` from ``y[source_start:source_stop]`` of ``source``."""

    source: str
    source_start: int
    source_stop: int
    target_start: int
    target_stop: int
    gain: float
    offset: float

    @property
    def copy(self) -> bool:
        """Whether the transfer is a plain copy (gain 1, offset 0)."""
        return self.gain == 1 and self.offset == 0


class Group(NamedTuple):
    """Outputs of one component evaluated in one call: the ports, the loop they are on (0:
    none) and their elements in the component's ``y``."""

    component: str
    outputs: tuple
    loop: int
    indices: tuple


class Step(NamedTuple):
    """One component's macro step, and the groups evaluated at t + h right after it."""

    component: str
    refresh: tuple


Segment = Union[Group, tuple]  # a Group, or the Groups of one algebraic loop (iterated)


@dataclass(frozen=True)
class Evaluation:
    """What a run evaluates, for the set of outputs it reads.

    * ``segments``: the groups in schedule order, restricted to the outputs read; a tuple of
      groups is an algebraic loop. Neighbouring groups of one component outside loops are
      one call (unless the component reads its own outputs: the later group needs the inputs
      pulled after the earlier one).
    * ``steps``: the step order, and per step its refresh. The rule (Gauss-Seidel): after a
      component's step, its groups (of ``segments``) holding an output that a component
      stepped after it reads are evaluated at t + h, so that component sees the new value.
      Nothing else is refreshed: every output is evaluated again at t + h after the last
      step (the output point), so refreshing an output no later component reads would
      compute a value nobody uses before it is computed again (for an FMU, a get call per
      output and step); whole groups are refreshed, so the output point finds a native
      block's values in its memo. Jacobi uses the same order and no refresh: every
      component pulls its inputs before any steps.
    * ``stale``: native blocks with states whose inputs must be pulled again after the
      output pass before their derivatives (monolithic engine): a block whose last group is
      evaluated before one of its sources' last group pulled its inputs too early.
    """

    read: Optional[frozenset]
    segments: tuple
    steps: tuple
    stale: tuple

    def groups(self) -> list:
        """Every group of ``segments``, loop members included, in order."""
        return [g for seg in self.segments for g in ((seg,) if isinstance(seg, Group) else seg)]


@dataclass(frozen=True, eq=False)
class ExecutionPlan:
    """The immutable plan of one system structure (see the module docstring). It memoizes
    what is derived from it: evaluations per read set, and engines' artifacts (``derived``)."""

    name: str
    key: Optional[tuple]
    layouts: dict
    NP: int
    NX: int
    NU: int
    NY: int
    transfers: tuple
    runs: dict
    fixed: tuple
    free_inputs: tuple
    groups: tuple
    loops: tuple
    step_order: tuple
    links: tuple
    _memo: dict = field(default_factory=dict, repr=False)
    _lock: threading.RLock = field(default_factory=threading.RLock, repr=False)

    def check(self, algebraic_loops: str = "error") -> None:
        """Refuse a run of this structure: WiringError naming the inputs neither connected nor
        given a value, AlgebraicLoopError naming the loops unless ``algebraic_loops`` is
        'iterate' (ValueError for another value)."""
        if algebraic_loops not in ("error", "iterate"):
            raise ValueError(f"algebraic_loops must be 'error' or 'iterate', got "
                             f"{algebraic_loops!r}")
        if self.free_inputs:
            raise WiringError(f"{self.name}: unconnected inputs with no value: "
                              f"{', '.join(self.free_inputs)} (connect them or use set_input)")
        if self.loops and algebraic_loops == "error":
            raise AlgebraicLoopError([list(loop) for loop in self.loops])

    @property
    def connected(self) -> frozenset:
        """(component, port) of every output a connection reads."""
        return frozenset((src, port) for src, port, _ in self.links)

    @property
    def monolithic_substeps(self) -> int:
        """RK4 steps per macro step of the monolithic engines: the most any component asks."""
        return max([lay.substeps for lay in self.layouts.values()] or [1])

    def output_indices(self, component: str, outputs) -> tuple:
        """The elements of ``component``'s ``y`` that hold the ports ``outputs``."""
        spans = {name: (a, b) for name, a, b in self.layouts[component].outputs}
        return tuple(i for o in outputs for i in range(*spans[o]))

    def evaluation(self, read: Optional[frozenset] = None) -> Evaluation:
        """The Evaluation of a run reading ``read`` ({(component, port)}: the connections'
        sources and the recorded outputs), or of every output (None: the generated C, which
        computes and checks all)."""
        key = ("evaluation", read)
        found = self._memo.get(key)
        if found is None:
            found = self.derived(key, lambda: self._evaluation(read))
        return found

    def derived(self, key, make: Callable):
        """``make()``, once per ``key`` for this plan (thread-safe): what engines derive from a
        structure (the compiled engine's library), kept as long as the plan."""
        try:
            return self._memo[key]
        except KeyError:
            pass
        with self._lock:
            if key not in self._memo:
                self._memo[key] = make()
            return self._memo[key]

    # -- the evaluation ------------------------------------------------------------------------
    def _evaluation(self, read) -> Evaluation:
        self_reading = {src for src, _, dst in self.links if src == dst}
        calls = []
        for g in self.groups:
            outputs = g.outputs if read is None else \
                tuple(o for o in g.outputs if (g.component, o) in read)
            if not outputs:
                continue
            if calls and not g.loop and not calls[-1][2] and calls[-1][0] == g.component \
                    and g.component not in self_reading:
                calls[-1] = (g.component, calls[-1][1] + outputs, 0)
            else:
                calls.append((g.component, outputs, g.loop))
        segments = []
        for cname, outputs, loop in calls:
            group = Group(cname, outputs, loop, self.output_indices(cname, outputs))
            if not loop:
                segments.append(group)
            elif segments and isinstance(segments[-1], list) and segments[-1][0].loop == loop:
                segments[-1].append(group)
            else:
                segments.append([group])
        segments = tuple(tuple(s) if isinstance(s, list) else s for s in segments)
        flat = [g for seg in segments for g in ((seg,) if isinstance(seg, Group) else seg)]

        position = {c: k for k, c in enumerate(self.step_order)}
        read_later = {c: set() for c in self.step_order}
        for src, port, dst in self.links:
            if position[dst] > position[src]:
                read_later[src].add(port)
        of_component = {c: [] for c in self.step_order}
        for g in flat:
            of_component[g.component].append(g)
        steps = tuple(Step(c, tuple(g for g in of_component[c]
                                    if read_later[c].intersection(g.outputs)))
                      for c in self.step_order)

        last = {}
        for k, seg in enumerate(segments):
            for g in ((seg,) if isinstance(seg, Group) else seg):
                last[g.component] = k
        sources = {c: {r.source for r in self.runs[c]} for c in self.layouts}
        stale = tuple(c for c, lay in self.layouts.items() if lay.native and lay.n_states and (
            c not in last or any(last.get(s, len(segments)) >= last[c] for s in sources[c])))
        return Evaluation(read, segments, steps, stale)


# -- building ----------------------------------------------------------------------------------
def structure_key(system) -> Optional[tuple]:
    """What the plan of ``system`` depends on, or None if a component cannot be compared with
    another system's (its plan is then the system's own)."""
    comps = []
    for comp in system.components.values():
        key = comp.structure_key()
        if key is None:
            return None
        comps.append(key)
    cons = tuple((c.source_ref.component, c.source_ref.slice.start, c.source_ref.slice.stop,
                  c.source_ref.port, c.target_ref.component, c.target_ref.slice.start,
                  c.target_ref.slice.stop, c.factor, c.gain, c.offset)
                 for c in system.connections)
    fixed = tuple(sorted((ref.component, ref.slice.start, ref.slice.stop)
                         for ref, _ in system.fixed_inputs.values()))
    return (system.name, tuple(comps), cons, fixed)


_CACHE: dict = {}
_CACHE_LOCK = threading.Lock()


def plan_of(system) -> ExecutionPlan:
    """The plan of ``system``'s structure: one built before for an equal structure (kept for
    the last CACHE_SIZE structures), else a new one."""
    key = structure_key(system)
    if key is None:
        return build_plan(system, None)
    with _CACHE_LOCK:
        plan = _CACHE.get(key)
        if plan is not None:
            _CACHE[key] = _CACHE.pop(key)  # most recently used last
            return plan
    plan = build_plan(system, key)
    with _CACHE_LOCK:
        plan = _CACHE.setdefault(key, plan)
        while len(_CACHE) > CACHE_SIZE:
            del _CACHE[next(iter(_CACHE))]
    return plan


def build_plan(system, key: Optional[tuple] = None) -> ExecutionPlan:
    """A new plan of ``system`` (``key``: its structure_key, kept on the plan)."""
    layouts, p, x, u, y = {}, 0, 0, 0, 0
    for name, comp in system.components.items():
        native = isinstance(comp, BlockComponent)
        n_p = len(comp.block.equations.parameters) if native else 0
        n_x = comp.block.n_states if native else 0
        n_u, n_y = len(comp.u), len(comp.y)
        layouts[name] = Layout(
            name, native, n_p, n_x, n_u, n_y, p, x, u, y,
            int(getattr(comp, "substeps", 1)),
            tuple((port, s.start, s.stop) for port, s in comp.input_slices.items()),
            tuple((port, s.start, s.stop) for port, s in comp.output_slices.items()))
        p, x, u, y = p + n_p, x + n_x, u + n_u, y + n_y

    transfers = []
    for con in system.connections:
        src, dst = con.source_ref, con.target_ref
        k = con.factor * con.gain
        for i in range(dst.size):
            transfers.append(Transfer(layouts[dst.component].u_off + dst.slice.start + i,
                                      layouts[src.component].y_off + src.slice.start + i,
                                      k, con.offset, dst.component, dst.slice.start + i,
                                      src.component, src.slice.start + i))
    transfers.sort(key=lambda tr: tr.target)
    runs = {name: [] for name in layouts}
    for tr in transfers:
        entries = runs[tr.target_component]
        last = entries[-1] if entries else None
        if last is not None and last.source == tr.source_component and \
                last.source_stop == tr.source_index and last.target_stop == tr.target_index \
                and last.gain == tr.gain and last.offset == tr.offset:
            entries[-1] = last._replace(source_stop=last.source_stop + 1,
                                        target_stop=last.target_stop + 1)
        else:
            entries.append(Run(tr.source_component, tr.source_index, tr.source_index + 1,
                               tr.target_index, tr.target_index + 1, tr.gain, tr.offset))

    fixed = tuple(sorted((ref.component, ref.slice.start, ref.slice.stop)
                         for ref, _ in system.fixed_inputs.values()))
    driven = {tr.target for tr in transfers}
    driven.update(layouts[c].u_off + i for c, a, b in fixed for i in range(a, b))
    free = tuple(f"{name}.{port}" for name, lay in layouts.items()
                 for port, a, b in lay.inputs
                 if not all(lay.u_off + i in driven for i in range(a, b)))

    schedule = build_schedule(system.components, system.connections, allow_loops=True)
    spans = {(name, port): (a, b) for name, lay in layouts.items() for port, a, b in lay.outputs}
    groups = tuple(Group(g.component, tuple(g.outputs), g.loop,
                         tuple(i for o in g.outputs for i in range(*spans[g.component, o])))
                   for g in schedule.groups)
    links = tuple(sorted({(c.source_ref.component, c.source_ref.port, c.target_ref.component)
                          for c in system.connections}))
    return ExecutionPlan(system.name, key, MappingProxyType(layouts), p, x, u, y,
                         tuple(transfers),
                         MappingProxyType({n: tuple(r) for n, r in runs.items()}), fixed, free,
                         groups,
                         tuple(tuple(loop) for loop in schedule.loops),
                         tuple(schedule.step_order), links)


__all__ = ["WiringError", "ExecutionPlan", "Evaluation", "Layout", "Transfer", "Run", "Group", "Step",
           "plan_of", "build_plan", "structure_key", "CACHE_SIZE"]
