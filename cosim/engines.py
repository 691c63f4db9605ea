"""The master's engines: they interpret the system's execution plan (:mod:`cosim.plan`), with
the tick clock (:mod:`cosim.clock`), recording and failure handling.

* ``CosimEngine``: the Python reference engine. Each component advances on its own over a
  macro step with its inputs held (zero-order hold), in Gauss-Seidel order (a component sees
  the outputs that components before it already produced at the end of the step) or Jacobi
  order (everyone sees the values at the start of the step).
* ``MonolithicEngine``: every native block's states in one ODE, RK4 at the micro step with the
  outputs re-evaluated at every stage: the strong-coupling reference the co-simulation must
  converge to as the macro step shrinks.
* other engines plug in through :func:`register_engine`, or the entry point group
  ``skidsteer_cosim.engines`` of an installed package: the ``compiled`` engine (generated C,
  ``fmu.compiled``) is one, found without this package importing ``fmu``.

An engine holds no state of a run: everything a run changes lives in the run's own
variables (and in the components' buffers), so runs of one engine object, or of several
engines of one system, follow each other in any order with the same results. The components
of a system hold one Python run at a time: a second one started while a run of the same
system is in progress is refused.
"""
from __future__ import annotations

import logging
import math
import threading
from contextlib import contextmanager
from math import isfinite
from typing import Callable, NamedTuple, Optional

import numpy as np

from .clock import Clock
from .component import BlockComponent, as_slice, check_outputs, check_substeps, rk4_step
from .plan import Evaluation, Group
from .results import Recorder, SimulationError, add_stream_note, recorded_variables

log = logging.getLogger(__name__)

#: the entry point group in which installed packages declare engines: name = "module:factory"
ENTRY_POINT_GROUP = "skidsteer_cosim.engines"
ORDERS = ("gauss-seidel", "jacobi")


class LoopConvergenceError(SimulationError):
    """Fixed-point iteration of an algebraic loop did not converge."""


class Engine:
    """What every engine shares: the plan of the system's structure, checked for a run, and
    the options of the master. Subclasses implement :meth:`run`."""

    #: the name ``System.simulate(engine=...)`` knows it by (results name the engine that ran)
    name = "engine"

    def __init__(self, system, order="gauss-seidel", algebraic_loops="error",
                 loop_tolerance=1e-10, loop_max_iterations=100):
        if order not in ORDERS:
            raise ValueError(f"order must be 'gauss-seidel' or 'jacobi', got {order!r}")
        self.plan = system.plan()
        self.plan.check(algebraic_loops)
        self.system = system
        self.components = system.components
        self.order = order
        self.algebraic_loops = algebraic_loops
        self.loop_tolerance = loop_tolerance
        self.loop_max_iterations = loop_max_iterations

    def run(self, start, stop, step, output_interval=None, record=None,
            progress=None, stream_to=None):  # pragma: no cover
        """Simulate from ``start`` to ``stop`` [s] in macro steps of ``step``, recording every
        ``output_interval``; the structured array of the recorded variables (``stream_to``:
        written to that file a chunk at a time, :class:`cosim.results.ResultWriter`; its
        Path). ``progress``: None or ``progress(t)``, told the simulated time t [s] as the run
        advances (at output points; the compiled engine from another thread, a few times a
        second)."""
        raise NotImplementedError


class OutputGroup(NamedTuple):
    """A plan's Group bound to its component: the outputs evaluated in one call, their flat
    indices in ``component.y`` and, when consecutive, the slice of them."""
    component: object
    outputs: tuple
    loop: int
    indices: list
    slice: Optional[slice]


class Pass(NamedTuple):
    """An Evaluation bound to the components: ``segments`` (OutputGroups; a list of them is
    an algebraic loop), ``steps`` ((component, refresh OutputGroups) in step order) and
    ``stale`` (components pulled again before derivatives)."""
    segments: list
    steps: list
    stale: list


_RUNNING: set = set()
_RUNNING_LOCK = threading.Lock()


@contextmanager
def _exclusive(system):
    """The run of ``system`` in progress: a second one at the same time is refused (its
    components' buffers hold one run)."""
    with _RUNNING_LOCK:
        if id(system) in _RUNNING:
            raise SimulationError(f"{system.name}: a Python engine is running this system "
                                  f"already; its components hold one run at a time (run "
                                  f"another System, or engine='compiled', in parallel)")
        _RUNNING.add(id(system))
    try:
        yield
    finally:
        with _RUNNING_LOCK:
            _RUNNING.discard(id(system))


class PythonEngine(Engine):
    """The Python run loop: the plan's evaluation in schedule order, algebraic loops iterated,
    recording, failures. Subclasses implement :meth:`advance`."""

    def __init__(self, system, **kwargs):
        super().__init__(system, **kwargs)
        comps = self.components
        # per target component, its incoming runs: (source, source slice or index, target
        # slice or index, (gain, offset) or None for a copy); one element by index, which
        # allocates no list (the hot path)
        self._incoming = {}
        for name, runs in self.plan.runs.items():
            entries = []
            for r in runs:
                single = r.target_stop - r.target_start == 1
                s = r.source_start if single else slice(r.source_start, r.source_stop)
                d = r.target_start if single else slice(r.target_start, r.target_stop)
                entries.append((comps[r.source], s, d, None if r.copy else (r.gain, r.offset)))
            self._incoming[name] = entries
        self._passes: dict = {}

    @property
    def everything(self) -> Pass:
        """The Pass of every output (linearization, ``rhs``, ``evaluate_outputs`` by default)."""
        return self.bound(None)

    def bound(self, read: Optional[frozenset]) -> Pass:
        """The plan's Evaluation for outputs ``read`` (None: all), bound to the components."""
        found = self._passes.get(read)
        if found is None:
            found = self._passes[read] = self._bind(self.plan.evaluation(read))
        return found

    def read_of(self, p: Pass) -> Optional[tuple]:
        """(the outputs read,) that :meth:`bound` made the Pass ``p`` for (None: read
        everything), or None if ``p`` is not one of this engine's: what identifies a pass
        among the passes of the plan."""
        for read, known in self._passes.items():
            if known is p:
                return (read,)
        return None

    def _bind(self, evaluation: Evaluation) -> Pass:
        comps = self.components

        def group(g):
            idx = list(g.indices)
            return OutputGroup(comps[g.component], g.outputs, g.loop, idx, as_slice(idx))

        segments = [group(seg) if isinstance(seg, Group) else [group(g) for g in seg]
                    for seg in evaluation.segments]
        bound = {id(g): b for g, b in zip(evaluation.groups(), _flat(segments))}
        steps = [(comps[s.component], [bound[id(g)] for g in s.refresh])
                 for s in evaluation.steps]
        return Pass(segments, steps, [comps[c] for c in evaluation.stale])

    # -- signal flow -----------------------------------------------------------------------------
    def incoming(self, name: str) -> list:
        """The transfers into component ``name``: (source component, source index or slice,
        target index or slice, (gain, offset) or None for a copy)."""
        return self._incoming[name]

    def pull_inputs(self, comp) -> None:
        """Copy the connected outputs into ``comp.u`` (the plan's transfers)."""
        u = comp.u
        for src, s, d, linear in self._incoming[comp.name]:
            if linear is None:
                u[d] = src.y[s]  # an element (int indices) or a port (slices)
            elif s.__class__ is int:
                u[d] = linear[0] * src.y[s] + linear[1]
            else:
                u[d] = [linear[0] * v + linear[1] for v in src.y[s]]

    def _evaluate_group(self, t, comp, outputs, idx, sl):
        self.pull_inputs(comp)
        self._evaluate(t, comp, outputs, idx, sl)

    @staticmethod
    def _evaluate(t, comp, outputs, idx, sl) -> None:
        """``comp``'s outputs at t, checked finite; any failure names the component."""
        try:
            if comp.evaluate(t, outputs) is False:  # unchanged since computed (and checked)
                return
        except SimulationError:
            raise
        except Exception as err:
            raise SimulationError(f"{comp.name}: {type(err).__name__} evaluating "
                                  f"{', '.join(outputs or comp.outputs)} at t = {t:.9g} s: {err}",
                                  time=t, component=comp.name) from err
        y = comp.y
        values = y[sl] if sl is not None else [y[i] for i in idx]
        if not isfinite(sum(values)):  # a finite sum: every value is finite (the hot path)
            check_outputs(comp, t, idx, values)

    def evaluate_outputs(self, t: float, segments: Optional[list] = None) -> None:
        """The outputs at time t [s] in schedule order (``segments`` of a Pass; default every
        output), algebraic loops iterated to a fixed point."""
        evaluate = self._evaluate_group
        for segment in self.everything.segments if segments is None else segments:
            if segment.__class__ is OutputGroup:
                comp, outputs, _, idx, sl = segment
                evaluate(t, comp, outputs, idx, sl)
            else:
                self._iterate_loop(t, segment)

    def _iterate_loop(self, t, members):
        for it in range(self.loop_max_iterations):
            before = [[g.component.y[i] for i in g.indices] for g in members]
            for g in members:
                self._evaluate_group(t, g.component, g.outputs, g.indices, g.slice)
            change = max(abs(g.component.y[i] - b) / (1 + abs(b))
                         for g, old in zip(members, before) for i, b in zip(g.indices, old))
            if change <= self.loop_tolerance:
                return
        ports = ", ".join(f"{g.component.name}.{o}" for g in members for o in g.outputs)
        raise LoopConvergenceError(f"algebraic loop over {ports} did not converge in "
                                   f"{self.loop_max_iterations} iterations at t = {t:.9g} s "
                                   f"(last relative change {change:.3g}, tolerance "
                                   f"{self.loop_tolerance:g})", time=t)

    # -- recording -------------------------------------------------------------------------------
    def _recorder(self, record, capacity, stream_to=None) -> tuple[Recorder, set]:
        """The recorder of ``record`` and the outputs it reads, {(component, port)}."""
        names, parts, outputs = [], [], set()
        probes: dict = {}  # of the components something other than an output is recorded of

        def probes_of(comp):
            if comp.name not in probes:
                probes[comp.name] = comp.probes()
            return probes[comp.name]

        for cname, name, port, where in recorded_variables(self.system, record, probes_of):
            names.append(name)
            if port is None:
                parts.append(probes[cname][where])
                continue
            outputs.add((cname, port))
            y = self.components[cname].y
            last = parts[-1] if parts else None
            if last.__class__ is tuple and last[0] is y and last[2] == where:
                parts[-1] = (y, last[1], where + 1)  # the next element: one slice per sample
            else:
                parts.append((y, where, where + 1))
        return Recorder(names, parts, capacity, stream_to), outputs

    # -- the run ---------------------------------------------------------------------------------
    def setup(self, t0: float) -> None:
        """Every component at its start at ``t0`` [s], its outputs zero (an algebraic loop's
        first guess: a run must not start from the outputs a previous run left), the fixed
        inputs set."""
        for comp in self.components.values():
            comp.setup(t0)
            comp.y[:] = [0.0] * len(comp.y)  # in place: the recorder and macro step hold y
        for (cname, _), (ref, values) in self.system.fixed_inputs.items():
            self.components[cname].u[ref.slice] = values.tolist()

    def advance(self, t: float, h: float, t_end: float, p: Pass) -> None:  # pragma: no cover
        """Advance every component from ``t`` by ``h`` [s] to ``t_end`` (the exact tick time,
        which ``t + h`` may miss by a rounding), with the run's Pass ``p``."""
        raise NotImplementedError

    def stepper(self, p: Pass) -> Callable:
        """``step(t, h, t_end)`` of a run with the Pass ``p``: one macro step (:meth:`advance`),
        then the outputs at ``t_end`` [s] that ``p`` reads."""
        advance, evaluate, segments = self.advance, self.evaluate_outputs, p.segments

        def step(t, h, t_end):
            advance(t, h, t_end, p)
            evaluate(t_end, segments)
        return step

    def run(self, start, stop, step, output_interval=None, record=None, progress=None,
            stream_to=None):
        clock = Clock(start, stop, step, output_interval)
        recorder, recorded = self._recorder(record, clock.n_outputs(), stream_to)
        # outputs nobody reads are not evaluated: an FMU's unread outputs cost a get call each
        p = self.bound(frozenset(recorded) | self.plan.connected)
        segments = p.segments
        t = clock.start
        with _exclusive(self.system):
            try:
                self.setup(t)
                self.evaluate_outputs(t, segments)
                recorder.record(t)
                macro = self.stepper(p)
                for tick, h_ticks in clock.macro_steps():
                    t, t_next = clock.time(tick), clock.time(tick + h_ticks)
                    macro(t, h_ticks / clock.D, t_next)
                    if clock.is_output_tick(tick + h_ticks):
                        recorder.record(t_next)
                        if progress is not None:
                            progress(t_next)
            except SimulationError as err:
                err.result = recorder.result()
                err.time = t if err.time is None else err.time
                if recorder.writer is not None:
                    add_stream_note(err, recorder.writer)
                raise
            except Exception as err:
                failure = SimulationError(f"{self.system.name}: {type(err).__name__} at t = "
                                          f"{t:.9g} s: {err}", result=recorder.result(), time=t)
                if recorder.writer is not None:
                    add_stream_note(failure, recorder.writer)
                raise failure from err
            finally:
                for comp in self.components.values():
                    if isinstance(comp, BlockComponent):  # the generated steps wrote y and x
                        comp.forget()  # behind evaluate's memo: a later call computes anew
                    comp.terminate()
        return recorder.result()


class CosimEngine(PythonEngine):
    """Held-input co-simulation, Gauss-Seidel or Jacobi (the plan's steps and refreshes).

    ``fused`` (default True): a Gauss-Seidel run's macro step and output pass are one
    generated Python function of the plan's pass (:func:`cosim.fused.fused_macro_step`),
    native blocks printed inline, any other component (an FMU) through the per-block
    operations; bit-identical to the per-block reference path (:meth:`advance` then
    :meth:`evaluate_outputs`, ``fused=False``), which stays the readable definition and the
    fallback of a part that fails. A Jacobi run takes the reference path."""

    name = "cosim"

    def __init__(self, system, fused=True, **kwargs):
        super().__init__(system, **kwargs)
        self.fused = bool(fused)
        self._macros: dict = {}  # id of a Pass -> its generated macro step (None: reference)

    def macro_step(self, p: Pass) -> Optional[Callable]:
        """The generated ``macro(t, h, t_end)`` of the run's Pass ``p`` (built once per Pass),
        or None where the reference path runs (``fused=False``, Jacobi, no native block).
        ``macro.bind()`` (returning it) reads the parameters and the buffers for a run; the
        run's :meth:`stepper` calls it."""
        if not self.fused or self.order != "gauss-seidel":
            return None
        key = id(p)
        if key not in self._macros:
            from .fused import fused_macro_step
            ops = (self.pull_inputs, self._step,
                   lambda t, g: self._evaluate(t, g.component, g.outputs, g.indices, g.slice),
                   lambda t, g: self._evaluate_group(t, g.component, g.outputs, g.indices,
                                                     g.slice),
                   self._iterate_loop)
            self._macros[key] = fused_macro_step(self, p, ops, self.read_of(p))
        return self._macros[key]

    def stepper(self, p: Pass) -> Callable:
        macro = self.macro_step(p)
        if macro is not None:
            try:  # the run's parameters, and what the step computes of them alone
                return macro.bind()
            except Exception:  # e.g. a division by a parameter: the reference reports it
                pass
        return PythonEngine.stepper(self, p)

    def advance(self, t, h, t_end, p):
        if self.order == "jacobi":
            for comp, _ in p.steps:
                self.pull_inputs(comp)
            for comp, _ in p.steps:
                self._step(comp, t, h)
            return
        for comp, refresh in p.steps:
            self.pull_inputs(comp)
            self._step(comp, t, h)
            for _, outputs, _, idx, sl in refresh:  # for the components stepped after it
                self._evaluate(t_end, comp, outputs, idx, sl)

    @staticmethod
    def _step(comp, t, h) -> None:
        try:
            comp.do_step(t, h)
        except SimulationError:
            raise
        except Exception as err:
            raise SimulationError(f"{comp.name}: {type(err).__name__} in the step "
                                  f"[{t:.9g}, {t + h:.9g}] s: {err}", time=t,
                                  component=comp.name) from err


class MonolithicEngine(PythonEngine):
    """All native states in one ODE, classical RK4 with ``substeps`` per macro step.

    ``fused`` (default True): a run's macro step (RK4 step, states, output pass) is one
    generated function of the plan's pass (:func:`cosim.fused.monolithic_macro`; with
    substeps, each RK4 step is one, :func:`cosim.fused.fused_rk4`), every block's generated
    functions inlined, or where that cannot be printed each RK4 stage is one
    (:func:`cosim.fused.fused_stage`); all are bit-identical to the per-block reference path
    :meth:`rates` (``fused=False``), which stays the readable definition and runs again a
    step that fails."""

    name = "monolithic"

    def __init__(self, system, substeps=None, fused=True, **kwargs):
        super().__init__(system, **kwargs)
        foreign = [c.name for c in self.components.values() if not isinstance(c, BlockComponent)]
        if foreign:
            raise ValueError(f"{system.name}: the monolithic engine needs native blocks only; "
                             f"not native: {', '.join(foreign)} (use engine='cosim')")
        self.substeps = self.plan.monolithic_substeps if substeps is None else \
            check_substeps(substeps, f"{system.name} (monolithic engine)")
        # each block's states in the system state vector: the plan's X layout
        self._spans = [(self.components[name], slice(lay.x_off, lay.x_off + lay.n_states))
                       for name, lay in self.plan.layouts.items() if lay.n_states]
        self.blocks = [comp for comp, _ in self._spans]
        self.fused = bool(fused)
        self._stages: dict = {}  # id of a Pass -> its fused stage (None: not fusable)
        self._rk4: dict = {}  # id of a Pass -> its generated whole RK4 step (None: stages)
        self._first: dict = {}  # the same, its first stage's outputs read from the buffers
        self._outputs: dict = {}  # id of a Pass's segments -> its fused output evaluation
        self._macros: dict = {}  # id of a Pass -> its generated macro step (None: the steps)

    @property
    def state_spans(self) -> list:
        """(component, slice of the system state vector) per block with states."""
        return self._spans

    def set_states(self, X) -> None:
        """Put the system state vector ``X`` (every native state, in component order) into
        the blocks."""
        X = list(X)
        for comp, span in self._spans:
            comp.x = X[span]

    def rhs(self, t, X) -> np.ndarray:
        """dX/dt of the whole system at (t [s], X): every native state, in component order."""
        return np.array(self.rates(t, np.asarray(X, dtype=float).tolist(), self.everything))

    def rates(self, t, X: list, p: Pass) -> list:
        """dX/dt (a list) at (t [s], X) with the run's Pass ``p``: the per-block reference
        path (each group's inputs pulled and outputs evaluated in schedule order)."""
        for comp, span in self._spans:
            comp.x = X[span]
        self.reference_outputs(t, p.segments)
        for comp in p.stale:  # inputs pulled with an earlier group may predate later ones
            self.pull_inputs(comp)
        rates = []
        for comp in self.blocks:
            try:
                rates += comp.derivatives(t, comp.x)
            except SimulationError:
                raise
            except Exception as err:  # named by block, as the other engines' failures are
                raise SimulationError(f"{comp.name}: {type(err).__name__} in its derivatives "
                                      f"at t = {t:.9g} s: {err}", time=t,
                                      component=comp.name) from err
        return rates

    def stepper(self, p: Pass) -> Callable:
        """As :meth:`PythonEngine.stepper`: each step starts where the output pass before it
        left the outputs, which the generated step's first stage reads (fused). Fused, the
        whole macro step (RK4 step, states, output pass) is one generated function bound to
        the run's parameters (:func:`cosim.fused.monolithic_macro`), which runs this step for
        a step it cannot take."""
        advance, evaluate, segments = self._advance, self.evaluate_outputs, p.segments

        def step(t, h, t_end):
            advance(t, h, t_end, p, True)
            evaluate(t_end, segments)

        macro = self.macro_step(p)
        if macro is not None:
            try:  # the run's parameters, and what the step computes of them alone
                return macro.bind(step)
            except Exception:  # e.g. a division by a parameter: the reference reports it
                pass
        return step

    def macro_step(self, p: Pass) -> Optional[Callable]:
        """The generated, unbound ``macro(t, h, t_end)`` of the run's Pass ``p`` (built once
        per Pass; :func:`cosim.fused.monolithic_macro`), or None where the steps run
        (``fused=False``, substeps, a pass that cannot be printed)."""
        if self._stage(p) is None:
            return None
        key = id(p)
        if key not in self._macros:
            from .fused import monolithic_macro
            self._macros[key] = monolithic_macro(self, p, self.read_of(p))
        return self._macros[key]

    def advance(self, t, h, t_end, p):
        self._advance(t, h, t_end, p, False)

    def _advance(self, t, h, t_end, p, after_outputs: bool) -> None:
        """:meth:`advance`; ``after_outputs``: the components' outputs are those of ``p`` at
        (t, the states), as the output pass left them."""
        if not self.blocks:
            return
        X = [v for c in self.blocks for v in c.x]
        dt = h / self.substeps
        stage = self._stage(p)
        start = X
        whole = self.whole_step(p)
        if whole is not None:
            first = self._first.get(id(p)) if after_outputs else None
            try:
                for k in range(self.substeps):
                    X = (first if k == 0 and first is not None else whole)(t + k * dt, X, dt)
            except Exception:  # an exception or a non-finite output: the reference reports
                X = [math.nan]
        elif stage is not None:
            for k in range(self.substeps):
                X = rk4_step(stage, t + k * dt, X, dt)
        if stage is None or not isfinite(sum(X)):  # a failure: reported by the reference
            X = start
            for k in range(self.substeps):
                X = rk4_step(self.rates, t + k * dt, X, dt, (p,))
        self.set_states(X)
        for comp in self.blocks:
            comp.check_states(t_end)

    def evaluate_outputs(self, t: float, segments: Optional[list] = None) -> None:
        """As :meth:`PythonEngine.evaluate_outputs`; a run's pass fused (:mod:`cosim.fused`)."""
        fast = self._outputs.get(id(segments)) if self.fused and segments is not None else None
        if fast is None:
            return self.reference_outputs(t, segments)
        fast(t)

    def reference_outputs(self, t: float, segments: Optional[list] = None) -> None:
        """The per-block reference path of :meth:`evaluate_outputs`."""
        PythonEngine.evaluate_outputs(self, t, segments)

    def whole_step(self, p: Pass) -> Optional[Callable]:
        """The generated ``step(t, X, h) -> X`` of the run's Pass ``p``: one RK4 step of the
        whole system, every block's functions inlined (:func:`cosim.fused.fused_rk4`); None
        where the fused stages (or the reference path) run."""
        self._stage(p)
        return self._rk4.get(id(p))

    def _stage(self, p: Pass):
        """The fused stage of ``p`` (built once per Pass; None: the reference path)."""
        if not self.fused:
            return None
        key = id(p)
        if key not in self._stages:
            from .fused import fused_stage
            # the stages need the groups that feed derivatives only: the recorded outputs
            # are evaluated at the output points (a non-finite unconnected output is then
            # found there, at the end of its step)
            self._stages[key] = fused_stage(self, p, self.plan.connected)
            if self._stages[key] is not None:  # the stages' step, inlined where it can be
                from .fused import fused_rk4
                self._rk4[key] = fused_rk4(self, p, self.plan.connected, self.read_of(p))
                self._first[key] = fused_rk4(self, p, self.plan.connected, self.read_of(p),
                                             buffered=True)
            from .fused import fused_outputs
            found = fused_outputs(self, p, self.read_of(p))
            if found is not None:
                self._outputs[id(p.segments)] = found
        return self._stages[key]


# -- the registry ------------------------------------------------------------------------------
_FACTORIES: dict[str, Callable] = {"cosim": CosimEngine, "monolithic": MonolithicEngine}


def register_engine(name: str, factory: Callable) -> None:
    """Make ``factory(system, **options)`` the engine ``System.simulate(engine=name)`` runs
    (a plugin registers itself when imported; installed ones are found by their entry point
    in the group ``skidsteer_cosim.engines``)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"engine name must be a non-empty string, got {name!r}")
    _FACTORIES[name] = factory


def _discover(name: str) -> Optional[Callable]:
    """The factory that an installed package declares for engine ``name`` (its entry point),
    registered; None if none does. A plugin that fails to load is an error naming it."""
    from importlib.metadata import entry_points
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            try:
                factory = ep.load()
            except Exception as err:
                raise ValueError(f"engine {name!r}: its plugin {ep.value} (entry point group "
                                 f"{ENTRY_POINT_GROUP}) cannot be loaded: "
                                 f"{type(err).__name__}: {err}") from err
            return _FACTORIES.setdefault(name, factory)
    return None


def make_engine(system, engine: str, **kwargs) -> Engine:
    """The engine named ``engine`` for ``system`` ('cosim', 'monolithic', or a registered or
    installed plugin such as 'compiled'); kwargs are its options."""
    factory = _FACTORIES.get(engine) if isinstance(engine, str) else None
    if factory is None and isinstance(engine, str):
        factory = _discover(engine)
    if factory is None:
        known = ", ".join(repr(n) for n in _FACTORIES)
        hint = (" (the 'compiled' engine is a plugin of the fmu package: install the project, "
                "pip install ., or import fmu to register it)" if engine == "compiled" else "")
        raise ValueError(f"unknown engine {engine!r}: use {known}{hint}")
    return factory(system, **kwargs)


def _flat(segments) -> list:
    """Every OutputGroup of a Pass's segments, loop members included."""
    return [g for seg in segments for g in (seg if isinstance(seg, list) else [seg])]


__all__ = ["Engine", "PythonEngine", "CosimEngine", "MonolithicEngine", "LoopConvergenceError",
           "OutputGroup", "Pass", "make_engine", "register_engine", "ENTRY_POINT_GROUP"]
