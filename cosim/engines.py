"""The master's engines. All share the schedule, the tick clock, recording and failure handling.

* ``CosimEngine``: the Python reference engine. Each component advances on its own over a
  macro step with its inputs held (zero-order hold), in Gauss-Seidel order (a component sees
  the outputs that components before it already produced at the end of the step) or Jacobi
  order (everyone sees the values at the start of the step).
* ``MonolithicEngine``: every native block's states in one ODE, RK4 at the micro step with the
  outputs re-evaluated at every stage: the strong-coupling reference the co-simulation must
  converge to as the macro step shrinks.
* ``compiled``: the monolithic equations in generated C (``fmu.compiled``), same schedule.
"""
from __future__ import annotations

import logging

import numpy as np

from .clock import Clock
from .component import BlockComponent, first_non_finite, rk4_step
from .results import NonFiniteError, Recorder, SimulationError
from .schedule import build_schedule

log = logging.getLogger(__name__)


class LoopConvergenceError(SimulationError):
    """Fixed-point iteration of an algebraic loop did not converge."""


class Engine:
    """Common run loop: clock, output evaluation in schedule order, recording, failures."""

    def __init__(self, system, order="gauss-seidel", algebraic_loops="error",
                 loop_tolerance=1e-10, loop_max_iterations=100):
        if order not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"order must be 'gauss-seidel' or 'jacobi', got {order!r}")
        if algebraic_loops not in ("error", "iterate"):
            raise ValueError(f"algebraic_loops must be 'error' or 'iterate', got {algebraic_loops!r}")
        system.validate()
        self.system = system
        self.components = system.components
        self.order = order
        self.schedule = build_schedule(system.components, system.connections,
                                       allow_loops=algebraic_loops == "iterate")
        self.loop_tolerance = loop_tolerance
        self.loop_max_iterations = loop_max_iterations
        self._incoming = self._gather_plan(system)
        self._groups = [(self.components[g.component], g.outputs, g.loop, _indices(
            self.components[g.component], g.outputs)) for g in self.schedule.groups]

    # -- signal flow -----------------------------------------------------------------------------
    def _gather_plan(self, system):
        """Per target component, one indexed copy per source component (the hot path)."""
        plan = {name: {} for name in self.components}
        for con in system.connections:
            entry = plan[con.target_ref.component].setdefault(con.source_ref.component,
                                                              ([], [], [], []))
            src, dst = con.source_ref.slice, con.target_ref.slice
            entry[0].extend(range(src.start, src.stop))
            entry[1].extend(range(dst.start, dst.stop))
            entry[2].extend([con.factor * con.gain] * (src.stop - src.start))
            entry[3].extend([con.offset] * (src.stop - src.start))
        result = {}
        for target, sources in plan.items():
            result[target] = []
            for source, (s_idx, d_idx, k, off) in sources.items():
                k, off = np.array(k), np.array(off)
                linear = None if (np.all(k == 1) and np.all(off == 0)) else (k, off)
                result[target].append((self.components[source], np.array(s_idx), np.array(d_idx),
                                       linear))
        return result

    def pull_inputs(self, comp) -> None:
        for src, s_idx, d_idx, linear in self._incoming[comp.name]:
            if linear is None:
                comp.u[d_idx] = src.y[s_idx]
            else:
                comp.u[d_idx] = src.y[s_idx] * linear[0] + linear[1]

    def _evaluate_group(self, t, comp, outputs, idx):
        self.pull_inputs(comp)
        comp.evaluate(t, outputs)
        bad = first_non_finite(comp.y[idx])
        if bad is not None:
            port = _port_at(comp, int(idx[bad]))
            raise NonFiniteError(f"{comp.name}.{port} is {comp.y[idx][bad]} at t = {t:.9g} s "
                                 f"(inputs: {_describe_inputs(comp)})", time=t, component=comp.name)

    def evaluate_outputs(self, t: float) -> None:
        """All outputs at time t, in schedule order; algebraic loops iterated to a fixed point."""
        groups = self._groups
        i = 0
        while i < len(groups):
            comp, outputs, loop, idx = groups[i]
            if not loop:
                self._evaluate_group(t, comp, outputs, idx)
                i += 1
                continue
            j = i
            while j < len(groups) and groups[j][2] == loop:
                j += 1
            self._iterate_loop(t, groups[i:j])
            i = j

    def _iterate_loop(self, t, members):
        for it in range(self.loop_max_iterations):
            before = [comp.y[idx].copy() for comp, _, _, idx in members]
            for comp, outputs, _, idx in members:
                self._evaluate_group(t, comp, outputs, idx)
            change = max(float(np.max(np.abs(comp.y[idx] - old) / (1 + np.abs(old))))
                         for (comp, _, _, idx), old in zip(members, before))
            if change <= self.loop_tolerance:
                return
        ports = ", ".join(f"{c.name}.{o}" for c, outs, _, _ in members for o in outs)
        raise LoopConvergenceError(f"algebraic loop over {ports} did not converge in "
                                   f"{self.loop_max_iterations} iterations at t = {t:.9g} s "
                                   f"(last relative change {change:.3g}, tolerance "
                                   f"{self.loop_tolerance:g})", time=t)

    def check_states(self, t: float, comp) -> None:
        if isinstance(comp, BlockComponent):
            bad = first_non_finite(comp.x)
            if bad is not None:
                raise NonFiniteError(f"{comp.name}: state {comp.state_names[bad]} is "
                                     f"{comp.x[bad]} at t = {t:.9g} s", time=t, component=comp.name)

    # -- recording -------------------------------------------------------------------------------
    def _recorder(self, record, capacity) -> Recorder:
        names, getters = [], []
        if record is None:
            record = [f"{c}.{p}" for c, comp in self.components.items() for p in comp.outputs]
        for ref in record:
            cname, _, var = ref.partition(".")
            comp = self.system[cname]
            base = var.split("[")[0]
            if base in comp.outputs:
                sl = comp.output_slices[base]
                elems = comp.outputs[base].elements
                for k, elem in enumerate(elems):
                    if var in (base, elem):
                        names.append(f"{cname}.{elem}")
                        getters.append(lambda y=comp.y, i=sl.start + k: y[i])
                continue
            probes = comp.probes()
            hits = [n for n in probes if n == var or n.split("[")[0] == var]
            if not hits:
                raise KeyError(f"cannot record {ref!r}: {cname} has no output or state "
                               f"{var!r}; outputs: {', '.join(comp.outputs)}; "
                               f"states: {', '.join(probes) or 'none'}")
            for n in hits:
                names.append(f"{cname}.{n}")
                getters.append(probes[n])
        return Recorder(names, getters, capacity)

    # -- the run ---------------------------------------------------------------------------------
    def setup(self, t0: float) -> None:
        for comp in self.components.values():
            comp.setup(t0)
        for (cname, _), (ref, values) in self.system.fixed_inputs.items():
            self.components[cname].u[ref.slice] = values

    def advance(self, t: float, h: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def run(self, start, stop, step, output_interval=None, record=None):
        clock = Clock(start, stop, step, output_interval)
        recorder = self._recorder(record, clock.n_outputs())
        t = clock.start
        try:
            self.setup(t)
            self.evaluate_outputs(t)
            recorder.record(t)
            for tick, h_ticks in clock.macro_steps():
                t = clock.time(tick)
                t_next = clock.time(tick + h_ticks)
                self.advance(t, h_ticks / clock.D)
                self.evaluate_outputs(t_next)
                if clock.is_output_tick(tick + h_ticks):
                    recorder.record(t_next)
        except SimulationError as err:
            err.result = recorder.result()
            err.time = t if err.time is None else err.time
            raise
        except Exception as err:
            raise SimulationError(f"{self.system.name}: {type(err).__name__} at t = {t:.9g} s: "
                                  f"{err}", result=recorder.result(), time=t) from err
        finally:
            for comp in self.components.values():
                comp.terminate()
        return recorder.result()


class CosimEngine(Engine):
    """Held-input co-simulation, Gauss-Seidel or Jacobi."""

    def __init__(self, system, **kwargs):
        super().__init__(system, **kwargs)
        order = self.schedule.step_order
        readers = {name: set() for name in order}
        for con in system.connections:
            readers[con.source_ref.component].add(con.target_ref.component)
        # Gauss-Seidel refreshes a component's outputs after its step only if a component
        # stepped after it reads them; everything is re-evaluated at t + h anyway.
        self._read_later = {name: bool(readers[name] & set(order[k + 1:]))
                            for k, name in enumerate(order)}

    def advance(self, t, h):
        order = [self.components[n] for n in self.schedule.step_order]
        if self.order == "jacobi":
            for comp in order:
                self.pull_inputs(comp)
            for comp in order:
                comp.do_step(t, h)
                self.check_states(t + h, comp)
            return
        for comp in order:
            self.pull_inputs(comp)
            comp.do_step(t, h)
            self.check_states(t + h, comp)
            if self._read_later[comp.name]:
                comp.evaluate(t + h)  # fresh outputs for the components stepped after this one


class MonolithicEngine(Engine):
    """All native states in one ODE, classical RK4 with ``substeps`` per macro step."""

    def __init__(self, system, substeps=None, **kwargs):
        super().__init__(system, **kwargs)
        foreign = [c.name for c in self.components.values() if not isinstance(c, BlockComponent)]
        if foreign:
            raise ValueError(f"{system.name}: the monolithic engine needs native blocks only; "
                             f"not native: {', '.join(foreign)} (use engine='cosim')")
        self.blocks = [c for c in self.components.values() if c.block.n_states]
        self.substeps = substeps or max([c.substeps for c in self.components.values()] or [1])
        sizes = [c.block.n_states for c in self.blocks]
        self._splits = np.cumsum(sizes)[:-1]

    def _scatter(self, X):
        for comp, x in zip(self.blocks, np.split(X, self._splits)):
            comp.x = x

    def rhs(self, t, X) -> np.ndarray:
        """dX/dt of the whole system at (t [s], X): every native state, in component order."""
        return np.array(self._rates(t, X))

    def _rates(self, t, X) -> list:
        self._scatter(np.asarray(X, dtype=float))
        self.evaluate_outputs(t)
        for comp in self.blocks:  # inputs pulled during output evaluation may predate later groups
            self.pull_inputs(comp)
        return [d for comp in self.blocks for d in comp.derivatives(t, comp.x)]

    def advance(self, t, h):
        if not self.blocks:
            return
        X = np.concatenate([c.x for c in self.blocks]).tolist()
        dt = h / self.substeps
        for k in range(self.substeps):
            X = rk4_step(self._rates, t + k * dt, X, dt)
        self._scatter(np.array(X))
        for comp in self.blocks:
            self.check_states(t + h, comp)


def make_engine(system, engine: str, **kwargs) -> Engine:
    if engine == "cosim":
        return CosimEngine(system, **kwargs)
    if engine == "monolithic":
        return MonolithicEngine(system, **kwargs)
    if engine == "compiled":
        from fmu.compiled import make_compiled_engine
        return make_compiled_engine(system, **kwargs)
    raise ValueError(f"unknown engine {engine!r}: use 'cosim', 'monolithic' or 'compiled'")


def _indices(comp, outputs):
    return np.array([i for o in outputs for i in range(comp.output_slices[o].start,
                                                       comp.output_slices[o].stop)], dtype=int)


def _port_at(comp, index: int) -> str:
    for name, sl in comp.output_slices.items():
        if sl.start <= index < sl.stop:
            elems = comp.outputs[name].elements
            return elems[index - sl.start]
    return f"#{index}"


def _describe_inputs(comp) -> str:
    parts = []
    for name, sl in comp.input_slices.items():
        vals = comp.u[sl]
        parts.append(f"{name}={vals[0]:.6g}" if len(vals) == 1 else
                     f"{name}=[{', '.join(f'{v:.6g}' for v in vals)}]")
    return ", ".join(parts) or "none"
