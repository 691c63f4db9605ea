"""The component interface the master drives, and its implementation for native blocks.

Every component (a native block, an external FMU, a compiled subsystem) exposes typed ports,
its direct feedthrough, flat input/output buffers ``u`` and ``y`` laid out by
``input_slices``/``output_slices``, and four operations: ``setup``, ``evaluate`` (outputs at
the current time from the current inputs), ``do_step`` (advance over one macro step with the
inputs held) and get/set of its internal state (for retries and rollbacks).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
import math
import numbers
from typing import Optional

import numpy as np

from blocks.block import Block
from blocks.ports import Parameter, Port
from blocks.rk4 import rk4_step  # noqa: F401  (the one RK4, blocks.rk4; re-exported)

from .results import NonFiniteError


class Component(ABC):
    """What the co-simulation master needs of any component."""

    name: str
    inputs: dict[str, Port]
    outputs: dict[str, Port]
    parameters: dict[str, Parameter]
    feedthrough: dict[str, set[str]]
    input_slices: dict[str, slice]
    output_slices: dict[str, slice]
    u: list  # input values, a flat sequence of floats laid out by input_slices
    y: list  # output values, laid out by output_slices

    def probes(self) -> dict[str, callable]:
        """Variables recordable besides outputs (states...): name -> callable giving the value."""
        return {}

    def structure_key(self) -> Optional[tuple]:
        """What fixes this component's part of an execution plan (:mod:`cosim.plan`): two
        components with equal keys have the same name, ports, feedthrough and equations, and
        differ at most in parameter values. None (the default): it equals no other, and a
        system holding it gets a plan of its own."""
        return None

    @abstractmethod
    def set_parameters(self, **values) -> None:
        """Set parameter values by name (in the component's units); an unknown name or a bad value
        raises naming it."""

    @abstractmethod
    def setup(self, start_time: float) -> None:
        """Reset internal states to their start values at ``start_time`` [s]."""

    @abstractmethod
    def evaluate(self, t: float, outputs: Optional[tuple[str, ...]] = None) -> Optional[bool]:
        """Write the outputs (all, or the named ports) into ``y`` at time ``t`` [s]. Return
        False if they were already up to date (nothing written); None or True otherwise."""

    @abstractmethod
    def do_step(self, t: float, h: float) -> None:
        """Advance internal states from ``t`` to ``t + h`` [s] with the inputs ``u`` held."""

    def get_state(self):
        """A snapshot of the component's state for :meth:`set_state` (None: it cannot save one)."""
        return None

    def set_state(self, state) -> None:
        """Restore a snapshot of :meth:`get_state`."""
        pass

    def terminate(self) -> None:
        """End the component's simulation (an FMU terminates and frees its instance)."""
        pass


class BlockComponent(Component):
    """A native block in the Python engine: fixed-step RK4 with ``substeps`` per macro step
    (the block's generated step, :mod:`blocks.pystep`).

    ``u``, ``y`` and ``x`` are plain lists of floats: a block has a few values, and the
    generated functions do scalar arithmetic, which is about 3x faster on Python floats than
    on numpy scalars (and indexing a list is far cheaper than indexing an array).
    """

    def __init__(self, block: Block, substeps: int = 1):
        if not isinstance(block, Block):
            raise TypeError(f"expected a Block, got {block!r}")
        self.block = block
        self.name = block.name
        self.inputs, self.outputs = block.inputs, block.outputs
        self.parameters = block.parameters
        self.feedthrough = block.feedthrough
        self.input_slices, self.output_slices = block.input_slices, block.output_slices
        self.u = block.input_vector().tolist()
        self.y = [0.0] * block.n_outputs
        self.x = block.initial_state().tolist()
        self.substeps = check_substeps(substeps, block.name)
        self._f = block.compiled.f
        self._n_states = block.n_states
        self._rk4 = block.compiled.rk4 if block.n_states else None
        self._group_functions: dict[tuple, tuple] = {}
        self._evaluated: dict = {}  # output subset -> the (t, p, x, u) it was last computed at

    def set_parameters(self, **values) -> None:
        """Set the block's parameters (validated by the block)."""
        self.block.set_parameters(**values)

    def structure_key(self) -> tuple:
        """Name, block class, ``block.structure()`` and substeps: the block's equations are
        built once per (class, structure()), so these fix them (parameter values aside)."""
        return (self.name, type(self.block), self.block.structure(), self.substeps)

    def probes(self):
        return {n: (lambda i=i: self.x[i]) for i, n in enumerate(self.state_names)}

    @property
    def state_names(self) -> list[str]:
        """The block's state element names, in order."""
        return [e for s in self.block.equations.states for e in s.elements]

    def setup(self, start_time: float) -> None:
        self.x = self.block.initial_state().tolist()
        self._evaluated.clear()

    def _group(self, outputs):
        key = tuple(outputs) if outputs is not None else None
        if key not in self._group_functions:  # built on first use, per output subset
            if key is None:
                idx = list(range(self.block.n_outputs))
            else:
                idx = [i for name in key for i in range(self.output_slices[name].start,
                                                        self.output_slices[name].stop)]
            self._group_functions[key] = (self.block.output_function(idx), idx, as_slice(idx),
                                          frozenset(idx))
        return self._group_functions[key]

    def output_group(self, outputs) -> tuple:
        """(generated function ``g(t, x, u, p) -> values``, their indices in ``y``, those
        indices as a slice or None) of the output ports ``outputs`` (None: all)."""
        fn, idx, contiguous, _ = self._group_functions.get(outputs) or self._group(outputs)
        return fn, idx, contiguous

    @property
    def derivative_function(self):
        """The generated ``f(t, x, u, p) -> dx/dt`` (a list) of the block."""
        return self._f

    @property
    def step_function(self):
        """The generated ``rk4(t, x, u, p, h) -> x`` (one RK4 step, :mod:`blocks.pystep`) that
        :meth:`do_step` calls per substep; None for a block without states."""
        return self._rk4

    def forget(self) -> None:
        """Forget which outputs are up to date (:meth:`evaluate`'s memo): for a caller that
        wrote ``y`` or ``x`` itself (the co-simulation engine's generated macro step)."""
        self._evaluated.clear()

    def _call(self, fn, t, x, u):
        # Python floats raise where IEEE arithmetic gives inf or nan; then the call is redone
        # on numpy scalars so that the non-finite checks name the state or port at fault.
        try:
            return fn(t, x, u, self.block.parameter_args)
        except (OverflowError, ZeroDivisionError):
            return self._ieee_call(fn, t, x, u)

    def _ieee_call(self, fn, t, x, u) -> list:
        # every argument as numpy values, time and parameters too: 1 / (0.5 - t) at t = 0.5
        with np.errstate(all="ignore"):
            return [float(v) for v in fn(np.float64(t), np.array(x, float), np.array(u, float),
                                         np.array(self.block.parameter_args, float))]

    def evaluate(self, t, outputs=None):
        if outputs.__class__ is list:
            outputs = tuple(outputs)
        fn, idx, contiguous, written = self._group_functions.get(outputs) or self._group(outputs)
        # Outputs are a function of (t, p, x, u) alone: the same arguments give the same values,
        # so a Gauss-Seidel refresh at t + h is not computed again at the output point t + h.
        x, u, p = self.x, self.u, self.block.parameter_args
        memo = self._evaluated
        last = memo.get(outputs)
        if last is not None and last[0] == t and last[1] is p and last[2] == x and last[3] == u:
            return False
        try:
            values = fn(t, x, u, p)
        except (OverflowError, ZeroDivisionError):  # see _call
            values = self._ieee_call(fn, t, x, u)
        if contiguous is not None:
            self.y[contiguous] = values
        else:
            for i, v in zip(idx, values):
                self.y[i] = v
        if len(memo) > (last is not None):  # other subsets may share outputs just overwritten
            for other in [k for k in memo if k != outputs and
                          not self._group_functions[k][3].isdisjoint(written)]:
                del memo[other]
        if math.isfinite(sum(values)):
            memo[outputs] = (t, p, x[:], u[:])
        else:  # computed again (and reported by the master's check) every time
            memo.pop(outputs, None)
        return True

    def derivatives(self, t, x) -> list:
        """dx/dt [state units/s] at (t, x) with the current inputs, as a list."""
        return self._call(self._f, t, x, self.u)

    def do_step(self, t, h):
        if not self._n_states:
            return
        n = self.substeps
        dt = h / n
        u, p = self.u[:], self.block.parameter_args  # inputs held over the step
        x = self.x
        try:
            step = self._rk4
            for k in range(n):
                x = step(t + k * dt, x, u, p, dt)
        except (OverflowError, ZeroDivisionError):  # see _call: redo on IEEE arithmetic
            def ieee(tt, xx, uu, pp):
                return self._ieee_call(self._f, tt, xx, uu)
            x = self.x
            for k in range(n):
                x = rk4_step(ieee, t + k * dt, x, dt, (u, p))
        self.x = x
        self.check_states(t + h)

    def check_states(self, t: float) -> None:
        """Raise NonFiniteError naming the first NaN/inf state at ``t`` [s]."""
        bad = first_non_finite(self.x)
        if bad is not None:
            raise NonFiniteError(f"{self.name}: state {self.state_names[bad]} is "
                                 f"{self.x[bad]} at t = {t:.9g} s", time=t, component=self.name)

    def get_state(self):
        """The state vector (a copy)."""
        return np.array(self.x, dtype=float)

    def set_state(self, state):
        """Set the state vector."""
        self.x = [float(v) for v in state]


def check_substeps(value, owner: str) -> int:
    """``value`` as a number of RK4 substeps per macro step: a positive integer (a bool, a
    float such as 2.7, zero or a negative count is refused: ValueError naming ``owner``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{owner}: substeps must be a positive integer, got {value!r}")
    return int(value)


def first_non_finite(values) -> Optional[int]:
    """Index of the first NaN/inf in ``values`` (a sequence of floats), or None: the one
    non-finite check of the master (the C runtime's check_outputs and the generated state
    checks repeat it, and report the same element: tests/test_rk4.py)."""
    try:
        if math.isfinite(sum(values)):  # one C loop; a finite sum means every value is finite
            return None
    except OverflowError:  # a Python int too large for a float: scan
        pass
    for i, v in enumerate(values):
        if not math.isfinite(v):
            return i
    return None


def check_outputs(comp: Component, t: float, indices, values) -> None:
    """Raise NonFiniteError naming the output port element of ``comp`` whose freshly computed
    value (``values[k]`` is ``comp.y[indices[k]]``) is NaN or infinite at ``t`` [s]."""
    bad = first_non_finite(values)
    if bad is None:
        return
    port = output_element(comp, indices[bad])
    raise NonFiniteError(f"{comp.name}.{port} is {values[bad]} at t = {t:.9g} s "
                         f"(inputs: {describe_inputs(comp)})", time=t, component=comp.name)


def output_element(comp: Component, index: int) -> str:
    """Name of the scalar output ``comp.y[index]`` ('port' or 'port[i]')."""
    for name, sl in comp.output_slices.items():
        if sl.start <= index < sl.stop:
            return comp.outputs[name].elements[index - sl.start]
    return f"#{index}"


def describe_inputs(comp: Component) -> str:
    """'port=value, ...' of the current inputs, for error messages."""
    parts = []
    for name, sl in comp.input_slices.items():
        vals = list(comp.u[sl])
        parts.append(f"{name}={vals[0]:.6g}" if len(vals) == 1 else
                     f"{name}=[{', '.join(f'{v:.6g}' for v in vals)}]")
    return ", ".join(parts) or "none"


def as_slice(indices) -> Optional[slice]:
    """``indices`` as a slice if they are consecutive (faster list assignment), else None."""
    if indices and list(indices) == list(range(indices[0], indices[0] + len(indices))):
        return slice(indices[0], indices[0] + len(indices))
    return None


__all__ = ["Component", "BlockComponent", "check_substeps", "rk4_step", "first_non_finite",
           "check_outputs", "output_element", "describe_inputs", "as_slice"]
