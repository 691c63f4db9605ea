"""The component interface the master drives, and its implementation for native blocks.

Every component (a native block, an external FMU, a compiled subsystem) exposes typed ports,
its direct feedthrough, flat input/output buffers ``u`` and ``y`` laid out by
``input_slices``/``output_slices``, and four operations: ``setup``, ``evaluate`` (outputs at
the current time from the current inputs), ``do_step`` (advance over one macro step with the
inputs held) and get/set of its internal state (for retries and rollbacks).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Optional

import numpy as np

from blocks.block import Block
from blocks.ports import Parameter, Port


class Component(ABC):
    """What the co-simulation master needs of any component."""

    name: str
    inputs: dict[str, Port]
    outputs: dict[str, Port]
    parameters: dict[str, Parameter]
    feedthrough: dict[str, set[str]]
    input_slices: dict[str, slice]
    output_slices: dict[str, slice]
    u: np.ndarray
    y: np.ndarray

    def probes(self) -> dict[str, callable]:
        """Variables recordable besides outputs (states...): name -> callable giving the value."""
        return {}

    @abstractmethod
    def set_parameters(self, **values) -> None: ...

    @abstractmethod
    def setup(self, start_time: float) -> None:
        """Reset internal states to their start values at ``start_time`` [s]."""

    @abstractmethod
    def evaluate(self, t: float, outputs: Optional[list[str]] = None) -> None:
        """Write the outputs (all, or the named ports) into ``y`` at time ``t`` [s]."""

    @abstractmethod
    def do_step(self, t: float, h: float) -> None:
        """Advance internal states from ``t`` to ``t + h`` [s] with the inputs ``u`` held."""

    def get_state(self):
        return None

    def set_state(self, state) -> None:
        pass

    def terminate(self) -> None:
        pass


class BlockComponent(Component):
    """A native block in the Python engine: fixed-step RK4 with ``substeps`` per macro step."""

    def __init__(self, block: Block, substeps: int = 1):
        if not isinstance(block, Block):
            raise TypeError(f"expected a Block, got {block!r}")
        self.block = block
        self.name = block.name
        self.inputs, self.outputs = block.inputs, block.outputs
        self.parameters = block.parameters
        self.feedthrough = block.feedthrough
        self.input_slices, self.output_slices = block.input_slices, block.output_slices
        self.u = block.input_vector()
        self.y = np.zeros(block.n_outputs)
        self.x = block.initial_state()
        self.substeps = int(substeps)
        self._f = block._compiled.f
        self._group_functions: dict[tuple, tuple] = {}

    def set_parameters(self, **values) -> None:
        self.block.set_parameters(**values)

    def probes(self):
        names = [e for s in self.block.equations.states for e in s.elements]
        return {n: (lambda i=i: self.x[i]) for i, n in enumerate(names)}

    @property
    def state_names(self) -> list[str]:
        return [e for s in self.block.equations.states for e in s.elements]

    def setup(self, start_time: float) -> None:
        self.x = self.block.initial_state()

    def _group(self, outputs):
        key = tuple(outputs) if outputs is not None else None
        if key not in self._group_functions:
            if key is None:
                idx = list(range(self.block.n_outputs))
            else:
                idx = [i for name in key for i in range(self.output_slices[name].start,
                                                        self.output_slices[name].stop)]
            self._group_functions[key] = (self.block.output_function(idx), np.array(idx, int))
        return self._group_functions[key]

    def _call(self, fn, t, x, u=None):
        # Plain lists: scalar arithmetic on Python floats is about 3x faster than on numpy
        # scalars. Python floats raise where IEEE arithmetic gives inf or nan; then the call
        # is redone on numpy scalars so that the master's finite checks name the state or port.
        u = self.u.tolist() if u is None else u
        try:
            return fn(t, x, u, self.block.parameter_args)
        except (OverflowError, ZeroDivisionError):
            with np.errstate(all="ignore"):
                return fn(t, np.array(x, float), np.array(u, float), self.block.parameter_args)

    def evaluate(self, t, outputs=None):
        fn, idx = self._group(outputs)
        self.y[idx] = self._call(fn, t, self.x.tolist())

    def derivatives(self, t, x) -> list:
        """dx/dt [state units/s] at (t, x) with the current inputs, as a list."""
        return self._call(self._f, t, x.tolist() if isinstance(x, np.ndarray) else list(x))

    def do_step(self, t, h):
        if self.block.n_states == 0:
            return
        n = self.substeps
        dt = h / n
        u = self.u.tolist()  # held over the step

        def f(tt, xx):
            return self._call(self._f, tt, xx, u)

        x = self.x.tolist()
        for k in range(n):
            x = rk4_step(f, t + k * dt, x, dt)
        self.x = np.array(x)

    def get_state(self):
        return self.x.copy()

    def set_state(self, state):
        self.x = np.array(state, dtype=float)


def rk4_step(f, t, x, h):
    """One classical Runge-Kutta step of dx/dt = f(t, x) on lists of floats (for the few
    states of a block, list arithmetic beats numpy's per-call overhead)."""
    h2 = h / 2
    k1 = f(t, x)
    k2 = f(t + h2, [a + h2 * b for a, b in zip(x, k1)])
    k3 = f(t + h2, [a + h2 * b for a, b in zip(x, k2)])
    k4 = f(t + h, [a + h * b for a, b in zip(x, k3)])
    h6 = h / 6
    return [a + h6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]


def first_non_finite(values: np.ndarray) -> Optional[int]:
    """Index of the first NaN/inf in ``values``, or None."""
    if np.isfinite(values).all():
        return None
    return int(np.flatnonzero(~np.isfinite(values))[0])


__all__ = ["Component", "BlockComponent", "rk4_step", "first_non_finite"]
