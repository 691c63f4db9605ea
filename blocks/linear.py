"""Linearization of a native block: operating points, trimming and a ``control.StateSpace``.

The matrices are the block's exact Jacobians (:meth:`Block.jacobians`, differentiated
symbolically), evaluated at an operating point (t, x, u). Signals keep the block's element
names: inputs ``tau[1]``, ``tau[2]``, outputs ``position[1]``, states ``X``, and the
StateSpace is named after the block, so in python-control's ``sys.signal`` notation they read
``platform.tau[1]`` and :func:`control.interconnect` wires blocks by those names (python-control
forbids dots inside signal names, hence the split between system and signal name).

Operating points come from explicit values, from a simulation result at a time, or from
:func:`trim_block` (states and inputs solved so that chosen derivatives and outputs take
chosen values, e.g. steady straight-line motion).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping, Optional, Sequence

import numpy as np
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


class OperatingPointError(ValueError):
    """An operating point names an unknown state, input or output, or has the wrong size."""


class TrimError(RuntimeError):
    """The trim problem has no solution within tolerance (names the largest residual)."""


@dataclass
class OperatingPoint:
    """Time t [s] and the state and input values of one block (flat, the block's layout)."""

    t: float
    x: np.ndarray
    u: np.ndarray
    info: dict = field(default_factory=dict)


# -- filling vectors from names -----------------------------------------------------------------
def layout(items, slices) -> list[tuple[str, int, slice]]:
    """(name, shape, slice) for states or ports, in declaration order."""
    return [(item.name, item.shape, slices[item.name]) for item in items]


def element_labels(items) -> list[str]:
    """The element names (``name[i]`` for a vector) of ``items`` (ports or states), flattened in
    order."""
    return [e for item in items for e in item.elements]


def fill_vector(owner: str, kind: str, groups, base: np.ndarray, values) -> np.ndarray:
    """``base`` with entries replaced from ``values``: a full-length sequence, or a mapping from
    names (``p1``, a vector ``tau`` with all its values, or one element ``tau[2]``; an
    ``owner.`` prefix is allowed) to values. Unknown names and wrong sizes raise
    OperatingPointError naming ``owner`` and the entry."""
    names = [n for n, _, _ in groups]
    size = sum(shape for _, shape, _ in groups)

    def check_size(arr):
        if arr.size != size:
            listing = ", ".join(f"{n}[{s}]" if s > 1 else n for n, s, _ in groups)
            raise OperatingPointError(f"{owner}: {kind} vector has {arr.size} values, expected "
                                      f"{size} ({listing or 'none'})")
        return arr

    def floats(value, what):
        try:
            return np.asarray(value, dtype=float).ravel()
        except (TypeError, ValueError):
            raise OperatingPointError(f"{owner}: {what} must be numbers, got {value!r}") from None

    out = check_size(np.array(base, dtype=float).ravel())
    if values is None:
        pass
    elif not isinstance(values, Mapping):
        out[:] = check_size(floats(values, f"the {kind} vector"))
    else:
        by_name = {n: (s, sl) for n, s, sl in groups}
        for key, value in values.items():
            name = key[len(owner) + 1:] if key.startswith(owner + ".") else key
            base_name, _, rest = name.partition("[")
            if name in by_name:
                shape, sl = by_name[name]
            elif rest.endswith("]") and rest[:-1].isdigit() and base_name in by_name:
                shape, whole = by_name[base_name]
                i = int(rest[:-1])
                if not 1 <= i <= shape:
                    raise OperatingPointError(f"{owner}: {kind} {key!r}: index {i} out of range "
                                              f"1..{shape}")
                shape, sl = 1, slice(whole.start + i - 1, whole.start + i)
            else:
                raise OperatingPointError(f"{owner}: no {kind} named {key!r}; {kind}s: "
                                          f"{', '.join(names) or 'none'}")
            arr = floats(value, f"{kind} {key!r}")
            if arr.size not in (1, shape):
                raise OperatingPointError(f"{owner}: {kind} {key!r} has {arr.size} values, "
                                          f"expected {shape}")
            out[sl] = arr
    bad = np.flatnonzero(~np.isfinite(out))
    if bad.size:
        raise OperatingPointError(f"{owner}: {kind} element {bad[0] + 1} is not finite")
    return out


def sample(result: np.ndarray, t: float, fields: Sequence[str], owner: str) -> np.ndarray:
    """Values of ``fields`` of a simulation result at time ``t`` [s], linearly interpolated
    between output points."""
    if result.dtype.names is None or "time" not in result.dtype.names:
        raise OperatingPointError(f"{owner}: a simulation result needs a 'time' field")
    if t is None:
        raise OperatingPointError(f"{owner}: linearizing about a simulation result needs t=")
    missing = [f for f in fields if f not in result.dtype.names]
    if missing:
        raise OperatingPointError(f"{owner}: the result does not hold {', '.join(missing)}; "
                                  f"record the states (record=[..., {missing[0]!r}])")
    time = result["time"]
    if not time[0] - 1e-12 <= t <= time[-1] + 1e-12:
        raise OperatingPointError(f"{owner}: t = {t} s is outside the result "
                                  f"[{time[0]}, {time[-1]}] s")
    return np.array([np.interp(t, time, result[f]) for f in fields], dtype=float)


def block_point(block, point=None, t=None, states=None, inputs=None) -> OperatingPoint:
    """Resolve an operating point of ``block``.

    ``point``: None (start states, start inputs, t = 0 unless given), an OperatingPoint, or a
    simulation result (structured array with fields ``block.state``; needs ``t``; a result
    holds no block inputs, so give them in ``inputs``, else the ports' start values are used;
    :meth:`System.linearize` derives them from the wiring instead). ``states`` and ``inputs``
    (sequences or name -> value mappings) override what ``point`` gives.
    """
    eq = block.equations
    x_groups = layout(eq.states, block.state_slices)
    u_groups = layout(eq.inputs, block.input_slices)
    if point is None:
        t0, x0, u0 = (0.0 if t is None else t), block.initial_state(), block.input_vector()
    elif isinstance(point, OperatingPoint):
        t0, x0, u0 = (point.t if t is None else t), point.x, point.u
    elif isinstance(point, np.ndarray) and point.dtype.names:
        fields = [f"{block.name}.{e}" for e in element_labels(eq.states)]
        t0, x0, u0 = t, sample(point, t, fields, block.name), block.input_vector()
    else:
        raise OperatingPointError(f"{block.name}: operating point must be None, an OperatingPoint "
                                  f"or a simulation result, got {type(point).__name__}")
    x = fill_vector(block.name, "state", x_groups, x0, states)
    u = fill_vector(block.name, "input", u_groups, u0, inputs)
    return OperatingPoint(float(t0), x, u)


# -- parameters as inputs -----------------------------------------------------------------------
_PARAMETER_JACOBIANS: dict[tuple, tuple] = {}


def parameter_jacobians(block, names: Sequence[str], t, x, u):
    """(df/dp, dg/dp) for the named parameters at (t, x, u): a parameter treated as an input
    (e.g. the brush force F_s). Generated once per block structure and parameter list."""
    unknown = [n for n in names if n not in block.parameters]
    if unknown:
        raise OperatingPointError(f"{block.name}: no parameter named {unknown[0]!r}; "
                                  f"parameters: {', '.join(block.parameters)}")
    key = (type(block), block.structure(), tuple(names))
    if key not in _PARAMETER_JACOBIANS:
        eq = block.equations
        syms = sp.Matrix([eq.parameter_symbols[block.parameter_index(n)] for n in names])
        f, g = sp.Matrix(eq.derivative_exprs), sp.Matrix(eq.output_exprs)
        mats = [m.jacobian(syms) if m.shape[0] else sp.zeros(0, len(names)) for m in (f, g)]
        _PARAMETER_JACOBIANS[key] = ([block.compiled.lambdify(list(m)) for m in mats],
                                     [m.shape for m in mats])
    fns, shapes = _PARAMETER_JACOBIANS[key]
    return tuple(np.array(fn(t, x, u, block.parameter_args), dtype=float).reshape(shape)
                 for fn, shape in zip(fns, shapes))


# -- the StateSpace -----------------------------------------------------------------------------
def state_space(name: str, A, B, C, D, states, inputs, outputs):
    """A control.StateSpace with named signals (handles blocks without states or inputs)."""
    import control
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D))
    n, m, p = len(states), len(inputs), len(outputs)
    A, B, C, D = A.reshape(n, n), B.reshape(n, m), C.reshape(p, n), D.reshape(p, m)
    return control.StateSpace(A, B, C, D, states=list(states), inputs=list(inputs),
                              outputs=list(outputs), name=name)


def linearize_block(block, point=None, *, t: Optional[float] = None, states=None, inputs=None,
                    parameters: Sequence[str] = ()):
    """Linearize ``block`` about an operating point (see :func:`block_point`).

    Returns a ``control.StateSpace`` named ``block.name`` with the block's element names as
    signal names (states ``X``, inputs ``tau[1]``, outputs ``position[1]``). ``parameters``
    appends inputs for the named parameters (their sensitivities df/dp, dg/dp), named like the
    parameter. Attributes added: ``operating_point`` (OperatingPoint), ``method``
    ({block name: 'symbolic'}).
    """
    op = block_point(block, point, t, states, inputs)
    A, B, C, D = block.jacobians(op.t, op.x, op.u)
    in_names = element_labels(block.equations.inputs)
    if parameters:
        Bp, Dp = parameter_jacobians(block, list(parameters), op.t, op.x, op.u)
        B, D = np.hstack([B, Bp]), np.hstack([D, Dp])
        in_names += list(parameters)
    sys = state_space(block.name, A, B, C, D, element_labels(block.equations.states),
                      in_names, element_labels(block.equations.outputs))
    sys.operating_point = op
    sys.method = {block.name: "symbolic"}
    return sys


# -- trimming -----------------------------------------------------------------------------------
def solve_trim(owner: str, residual: Callable, z0: np.ndarray, residual_names: Sequence[str],
               tol: float = 1e-9) -> np.ndarray:
    """Least-squares root of ``residual(z)``; TrimError naming the worst residual if
    max |residual| > tol after the solve."""
    from scipy.optimize import least_squares
    if len(z0) == 0:
        raise TrimError(f"{owner}: nothing to trim: give the free states/inputs")
    sol = least_squares(residual, z0, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    r = residual(sol.x)
    worst = int(np.argmax(np.abs(r)))
    if abs(r[worst]) > tol:
        raise TrimError(f"{owner}: trim failed: {residual_names[worst]} is off by {r[worst]:.3g} "
                        f"(tolerance {tol:g}); change the free variables or the guess")
    return sol.x


def trim_block(block, point=None, *, t=None, states=None, inputs=None,
               free: Sequence[str] = (), derivatives: Mapping[str, float] | None = None,
               outputs: Mapping[str, float] | None = None, tol: float = 1e-9) -> OperatingPoint:
    """Solve for the ``free`` states/inputs (element names) so that the named state derivatives
    and outputs take the given values; the rest of the point is as in :func:`block_point` (and
    is the initial guess of the free ones).

    Example, steady straight-line motion of the platform at 0.05 m/s:
    ``trim_block(plant, states=dict(p1=0.05, p2=0, phi=0.785), free=['tau[1]', 'tau[2]'],
    derivatives={'p1': 0, 'p2': 0})``.
    """
    op = block_point(block, point, t, states, inputs)
    eq = block.equations
    x_names, u_names = element_labels(eq.states), element_labels(eq.inputs)
    y_names = element_labels(eq.outputs)
    spots = []
    for name in free:
        if name in x_names:
            spots.append(("x", x_names.index(name)))
        elif name in u_names:
            spots.append(("u", u_names.index(name)))
        else:
            raise OperatingPointError(f"{block.name}: free variable {name!r} is neither a state "
                                      f"({', '.join(x_names)}) nor an input element")
    targets = []
    for kind, spec, names in (("der", derivatives, x_names), ("out", outputs, y_names)):
        for name, value in (spec or {}).items():
            if name not in names:
                what = "state" if kind == "der" else "output"
                raise OperatingPointError(f"{block.name}: no {what} element {name!r} to trim")
            targets.append((kind, names.index(name), float(value), name))

    def unpack(z):
        x, u = op.x.copy(), op.u.copy()
        for (kind, i), value in zip(spots, z):
            (x if kind == "x" else u)[i] = value
        return x, u

    def residual(z):
        x, u = unpack(z)
        dx, y = block.derivatives(op.t, x, u), block.outputs_of(op.t, x, u)
        return np.array([(dx if k == "der" else y)[i] - v for k, i, v, _ in targets])

    z0 = np.array([(op.x if k == "x" else op.u)[i] for k, i in spots])
    z = solve_trim(block.name, residual, z0, [f"{'d/dt ' if k == 'der' else ''}{n}"
                                              for k, _, _, n in targets], tol)
    x, u = unpack(z)
    return OperatingPoint(op.t, x, u, {"trimmed": list(free)})


__all__ = ["OperatingPoint", "OperatingPointError", "TrimError", "linearize_block",
           "trim_block", "block_point", "parameter_jacobians"]
