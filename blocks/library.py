"""A small general block library, after Modelica.Blocks: sources, math, continuous, nonlinear.

Every block here is an ordinary symbolic :class:`~blocks.block.Block`, so each gets exact
Jacobians, derived feedthrough, linearization, C code and FMU export like the robot's blocks.

Conventions:

* Signals are ``u`` (input) and ``y`` (output); controllers read ``u_s`` (setpoint) and ``u_m``
  (measurement), as Modelica's LimPID.
* Numbers are parameters (tunable after construction, in sweeps and in exported FMUs), passed
  as keyword arguments (``Gain("g", k=2.0)``). Constructor arguments that change the equations
  (units, signs, orders, sizes, whether limits exist) are structural: they are what
  ``structure()`` returns, and instances differing in them get their own equations.
* Units: ``unit_in`` and ``unit_out`` (strings, structural; ``unit_out`` defaults to
  ``unit_in``) are the ports' units, and gains carry the unit that makes each equation
  consistent (a Gain from ``m`` to ``N`` has k in ``N/m``). Modelica's blocks are unit-less
  Real; with the default ``""`` these are too.
* State names differ from the output names (a block's names share one namespace): the
  integrator's state is ``x`` with its start value in parameter ``x_start``.
"""
from __future__ import annotations

from typing import Optional, Sequence, Union

import numpy as np

from .block import Block
from .ports import ParameterError, PortError
from .symbolic import saturate, select
from .units import UnitError, parse_unit
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


def _checked_unit(owner: str, what: str, unit: str) -> str:
    try:
        parse_unit(unit)
    except UnitError as err:
        raise PortError(f"{owner}: {what}: {err}") from None
    return unit.strip()


def unit_ratio(numerator: Sequence[str], denominator: Sequence[str] = ()) -> str:
    """The unit of prod(numerator) / prod(denominator) as a unit string, e.g.
    ``unit_ratio(["N"], ["m/s"])`` -> ``"N.s/m"``; terms appearing on both sides cancel."""
    top, bottom = [], []
    for units, sign in ((numerator, 1), (denominator, -1)):
        for unit in units:
            upper, _, lower = unit.strip().partition("/")
            up, down = (top, bottom) if sign > 0 else (bottom, top)
            up.extend(t for t in upper.split(".") if t and t != "1")
            down.extend(t for t in lower.split(".") if t and t != "1")
    for term in list(top):
        if term in bottom:
            top.remove(term)
            bottom.remove(term)
    text = ".".join(top) or "1"
    if bottom:
        text += "/" + ".".join(bottom)
    return text


class _SISO(Block):
    """A block with signal units ``unit_in`` -> ``unit_out`` (structural)."""

    def __init__(self, name: Optional[str] = None, *, unit_in: str = "",
                 unit_out: Optional[str] = None, **parameters):
        owner = name or type(self).__name__
        self.unit_in = _checked_unit(owner, "unit_in", unit_in)
        self.unit_out = self.unit_in if unit_out is None else \
            _checked_unit(owner, "unit_out", unit_out)
        super().__init__(name, **parameters)

    def structure(self) -> tuple:
        return (self.unit_in, self.unit_out)


class _OneUnit(Block):
    """A block whose signals all have one unit, ``unit`` (structural)."""

    def __init__(self, name: Optional[str] = None, *, unit: str = "", **parameters):
        self.unit = _checked_unit(name or type(self).__name__, "unit", unit)
        super().__init__(name, **parameters)

    def structure(self) -> tuple:
        return (self.unit,)


def _limits(eq, unit: str):
    """Parameters y_min < y_max [unit] (defaults -1, 1), checked whenever they change."""
    lo = eq.parameter("y_min", -1.0, unit, "lower limit")
    hi = eq.parameter("y_max", 1.0, unit, "upper limit")
    eq.constraint(lambda p: p["y_min"] < p["y_max"], "limits must satisfy y_min < y_max",
                  ("y_min", "y_max"))
    return lo, hi


# -- sources and static math ---------------------------------------------------------------------
class Constant(_OneUnit):
    """y = k [unit] (Modelica.Blocks.Sources.Constant). Parameter k (default 1); ``unit``
    structural."""

    def declare(self, eq):
        k = eq.parameter("k", 1.0, self.unit, "output value")
        eq.output("y", k, self.unit, "the constant k")


class Gain(_SISO):
    """y = k u (Modelica.Blocks.Math.Gain). Parameter k [unit_out/unit_in] (default 1)."""

    def declare(self, eq):
        k = eq.parameter("k", 1.0, unit_ratio([self.unit_out], [self.unit_in]), "gain")
        u = eq.input("u", 1, self.unit_in, "input signal")
        eq.output("y", k * u, self.unit_out, "k u")


def _signs(owner: str, signs) -> tuple[int, ...]:
    if isinstance(signs, str):
        table = {"+": 1, "-": -1}
        if not signs or any(c not in table for c in signs):
            raise PortError(f"{owner}: signs {signs!r} must be a string of '+' and '-'")
        return tuple(table[c] for c in signs)
    try:
        values = tuple(signs)
    except TypeError:
        values = ()
    if not values or any(isinstance(v, bool) or v not in (1, -1) for v in values):
        raise PortError(f"{owner}: signs {signs!r} must be a non-empty sequence of +1 and -1 "
                        f"(or a string like '+-')")
    return tuple(int(v) for v in values)


class Sum(_OneUnit):
    """y = sum_i signs[i] u[i] over the vector input u (Modelica.Blocks.Math.Sum with k = signs).

    ``signs`` (structural): '+' / '-' per input, as a string (``"+-"``: y = u[1] - u[2], a
    feedback junction) or a sequence of +1 / -1; its length is the shape of u. Use a Gain for
    other weights. ``unit`` (structural): the unit of u and y.
    """

    def __init__(self, name: Optional[str] = None, signs: Union[str, Sequence[int]] = "++", *,
                 unit: str = "", **parameters):
        self.signs = _signs(name or type(self).__name__, signs)
        super().__init__(name, unit=unit, **parameters)

    def structure(self) -> tuple:
        return super().structure() + (self.signs,)

    def declare(self, eq):
        n = len(self.signs)
        u = eq.input("u", n, self.unit, "summands (1-based: u[1] ... u[n])")
        u = u if n > 1 else [u]
        eq.output("y", sum(s * ui for s, ui in zip(self.signs, u)), self.unit,
                  "signed sum of u")


class Saturation(_OneUnit):
    """y = u clipped to [y_min, y_max] (Modelica.Blocks.Nonlinear.Limiter). Parameters
    y_min < y_max [unit] (defaults -1, 1); ``unit`` structural. dy/du is 1 inside the limits
    and 0 outside (at a limit itself, 1)."""

    def declare(self, eq):
        lo, hi = _limits(eq, self.unit)
        u = eq.input("u", 1, self.unit, "input signal")
        eq.output("y", saturate(u, lo, hi), self.unit, "u clipped to [y_min, y_max]")


# -- continuous -----------------------------------------------------------------------------------
class Integrator(_SISO):
    """dx/dt = k u, y = x (Modelica.Blocks.Continuous.Integrator). Parameters k
    [unit_out/(unit_in.s)] (default 1) and x_start [unit_out] (default 0)."""

    def declare(self, eq):
        k = eq.parameter("k", 1.0, unit_ratio([self.unit_out], [self.unit_in, "s"]),
                         "integrator gain")
        u = eq.input("u", 1, self.unit_in, "input signal")
        x = eq.state("x", 1, self.unit_out, "integral of k u")
        eq.der(x, k * u)
        eq.output("y", x, self.unit_out, "the state x")


class FirstOrder(_SISO):
    """T dx/dt + x = k u, y = x: the lag k / (T s + 1) (Modelica.Blocks.Continuous.FirstOrder).
    Parameters k [unit_out/unit_in] (default 1), T [s] > 0 (default 1), x_start [unit_out]."""

    def declare(self, eq):
        k = eq.parameter("k", 1.0, unit_ratio([self.unit_out], [self.unit_in]), "gain")
        T = eq.parameter("T", 1.0, "s", "time constant", min=0, min_exclusive=True)
        u = eq.input("u", 1, self.unit_in, "input signal")
        x = eq.state("x", 1, self.unit_out, "the lagged signal")
        eq.der(x, (k * u - x) / T)
        eq.output("y", x, self.unit_out, "the state x")


class PI(_SISO):
    """PI controller y = kp e + ki xi, dxi/dt = e, e = u_s - u_m, with optional output limits.

    Parallel form (Modelica's PI and LimPID use k, Ti: kp = k, ki = k / Ti), so that ki = 0
    is a P controller. Parameters kp [unit_out/unit_in] (default 1), ki [unit_out/(unit_in.s)]
    (default 1); state xi [unit_in.s], the integral of the error (start parameter xi_start).
    Transfer function from e to y: kp + ki / s.

    ``limits=(y_min, y_max)`` (structural: the limits exist; their values are parameters
    y_min < y_max [unit_out]) saturates the output, y = clip(v) with v the unlimited output,
    and stops windup by **clamping** (conditional integration): dxi/dt = 0 while v is beyond
    a limit and the error would drive it further (ki e > 0 above y_max, ki e < 0 below
    y_min), dxi/dt = e otherwise. Clamping needs no tuning parameter and keeps xi bounded;
    integration resumes as soon as the error turns back. Inside the limits the block is
    exactly the unlimited one.
    """

    _derivative = False  # class-level: PID sets it (the class is part of the equations' key)

    def __init__(self, name: Optional[str] = None, *, limits: Optional[Sequence[float]] = None,
                 unit_in: str = "", unit_out: Optional[str] = None, **parameters):
        owner = name or type(self).__name__
        self.limited = limits is not None
        if self.limited:
            try:
                y_min, y_max = (float(v) for v in limits)
            except (TypeError, ValueError):
                raise ParameterError(f"{owner}: limits must be (y_min, y_max), got "
                                     f"{limits!r}") from None
            parameters = {"y_min": y_min, "y_max": y_max, **parameters}
        super().__init__(name, unit_in=unit_in, unit_out=unit_out, **parameters)

    def structure(self) -> tuple:
        return super().structure() + (self.limited,)

    def declare(self, eq):
        gain = unit_ratio([self.unit_out], [self.unit_in])
        kp = eq.parameter("kp", 1.0, gain, "proportional gain")
        ki = eq.parameter("ki", 1.0, unit_ratio([self.unit_out], [self.unit_in, "s"]),
                          "integral gain")
        u_s = eq.input("u_s", 1, self.unit_in, "setpoint")
        u_m = eq.input("u_m", 1, self.unit_in, "measurement")
        xi = eq.state("xi", 1, unit_ratio([self.unit_in, "s"]), "integral of the error")
        e = u_s - u_m
        v = kp * e + ki * xi
        if self._derivative:
            kd = eq.parameter("kd", 0.1, unit_ratio([self.unit_out, "s"], [self.unit_in]),
                              "derivative gain")
            Tf = eq.parameter("Tf", 0.01, "s", "time constant of the derivative filter",
                              min=0, min_exclusive=True)
            xd = eq.state("xd", 1, self.unit_in, "the error low-passed with Tf")
            eq.der(xd, (e - xd) / Tf)
            v = v + kd * (e - xd) / Tf
        if self.limited:
            lo, hi = _limits(eq, self.unit_out)
            eq.der(xi, select((0, (v > hi) & (ki * e > 0)), (0, (v < lo) & (ki * e < 0)),
                              (e, True)))
            eq.output("y", saturate(v, lo, hi), self.unit_out, "controller output, limited")
        else:
            eq.der(xi, e)
            eq.output("y", v, self.unit_out, "controller output")


class PID(PI):
    """PID controller: the PI plus a filtered derivative of the error,
    y = kp e + ki xi + kd (e - xd) / Tf, dxd/dt = (e - xd) / Tf.

    Transfer function from e to y: kp + ki / s + kd s / (Tf s + 1). Parameters as PI, plus
    kd [unit_out.s/unit_in] (default 0.1) and Tf [s] > 0 (default 0.01; Modelica's Td / Nd).
    The derivative acts on the error (setpoint steps kick it; feed a smooth setpoint).
    ``limits`` and anti-windup as PI (clamping, with v including the derivative term).
    """

    _derivative = True


def _coefficients(owner: str, what: str, values) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{owner}: {what} must be numbers, got {values!r}") from None
    if arr.ndim != 1 or arr.size == 0:
        raise ParameterError(f"{owner}: {what} must be a non-empty 1-D sequence, got {values!r}")
    if not np.isfinite(arr).all():
        raise ParameterError(f"{owner}: {what} must be finite, got {values!r}")
    return arr


class TransferFunction(_SISO):
    """y = b(s) / a(s) u, single input, single output (Modelica.Blocks.Continuous.
    TransferFunction), in controllable canonical form.

    ``b``, ``a``: coefficients in descending powers of s, b = (b1, ..., b_nb) for
    b1 s^(nb-1) + ... + b_nb; same for a, with a1 != 0 and nb <= na (proper). Leading zeros of
    b are dropped, so ``b=(0, 1)`` is strictly proper. Structural: the orders (nb, na) and the
    units; the coefficients are parameters ``b1`` ... ``a1`` ... (unit-less, 1-based), set from
    ``b`` and ``a`` and tunable afterwards. States x[1..n], n = na - 1, with x[k+1] = dx[k]/dt
    and x[1] = u / a(s) (normalized by a1); direct feedthrough exists only when nb = na.
    """

    def __init__(self, name: Optional[str] = None, b: Sequence[float] = (1.0,),
                 a: Sequence[float] = (1.0, 1.0), *, unit_in: str = "",
                 unit_out: Optional[str] = None, **parameters):
        owner = name or type(self).__name__
        b_arr, a_arr = _coefficients(owner, "b", b), _coefficients(owner, "a", a)
        nonzero = np.flatnonzero(b_arr)
        b_arr = b_arr[nonzero[0]:] if nonzero.size else b_arr[-1:]
        if a_arr[0] == 0:
            raise ParameterError(f"{owner}: the leading denominator coefficient a1 (the first "
                                 f"entry of a) must not be 0 (a = {a_arr.tolist()})")
        if b_arr.size > a_arr.size:
            raise ParameterError(f"{owner}: b(s)/a(s) is improper: numerator degree "
                                 f"{b_arr.size - 1} > denominator degree {a_arr.size - 1}")
        self.orders = (int(b_arr.size), int(a_arr.size))
        coefficients = {f"b{i + 1}": v for i, v in enumerate(b_arr)}
        coefficients.update({f"a{i + 1}": v for i, v in enumerate(a_arr)})
        super().__init__(name, unit_in=unit_in, unit_out=unit_out,
                         **{**coefficients, **parameters})

    def structure(self) -> tuple:
        return super().structure() + (self.orders,)

    def declare(self, eq):
        nb, na = self.orders
        b = [eq.parameter(f"b{i + 1}", 0.0, "", f"numerator coefficient of s^{nb - 1 - i}")
             for i in range(nb)]
        a = [eq.parameter(f"a{i + 1}", 1.0 if i == 0 else 0.0, "",
                          f"denominator coefficient of s^{na - 1 - i}") for i in range(na)]
        eq.constraint(lambda p: p["a1"] != 0, "the leading denominator coefficient a1 must not "
                      "be 0", ("a1",))
        u = eq.input("u", 1, self.unit_in, "input signal")
        n = na - 1
        beta = [sp.Integer(0)] * (na - nb) + [bi / a[0] for bi in b]  # b / a1, n + 1 entries
        alpha = [ai / a[0] for ai in a[1:]]  # a2 / a1 ... : monic denominator
        direct = beta[0]
        y = direct * u
        if n:
            x = eq.state("x", n, "", "controllable canonical states, x[k+1] = dx[k]/dt")
            x = x if n > 1 else [x]
            eq.der(x, x[1:] + [u - sum(alpha[k] * x[n - 1 - k] for k in range(n))])
            y = y + sum((beta[k + 1] - direct * alpha[k]) * x[n - 1 - k] for k in range(n))
        eq.output("y", y, self.unit_out, "b(s)/a(s) u")


def _matrix(owner: str, what: str, values, rows: Optional[int], cols: Optional[int]):
    try:
        arr = np.atleast_2d(np.asarray(values, dtype=float))
    except (TypeError, ValueError):
        raise ParameterError(f"{owner}: {what} must be a matrix of numbers, got {values!r}") \
            from None
    if arr.ndim != 2 or arr.size == 0:
        raise ParameterError(f"{owner}: {what} must be a non-empty 2-D matrix, got shape "
                             f"{arr.shape}")
    if (rows is not None and arr.shape[0] != rows) or (cols is not None and arr.shape[1] != cols):
        want = f"{rows if rows is not None else 'any'} x {cols if cols is not None else 'any'}"
        raise ParameterError(f"{owner}: {what} is {arr.shape[0]} x {arr.shape[1]}, expected "
                             f"{want}")
    if not np.isfinite(arr).all():
        raise ParameterError(f"{owner}: {what} must be finite")
    return arr


class StateSpace(_SISO):
    """dx/dt = A x + B u, y = C x + D u (Modelica.Blocks.Continuous.StateSpace): n states,
    inputs u[1..m], outputs y[1..p] (a scalar port when m or p is 1).

    Structural: the sizes (n, m, p), whether D exists, and the units (``unit_in`` for every
    input element, ``unit_out`` for every output element; states unit-less). The entries are
    parameters ``A_i_j``, ``B_i_j``, ``C_i_j``, ``D_i_j`` (1-based, unit-less), set from the
    matrices and tunable afterwards. ``D=None`` or an all-zero D leaves D out: no direct
    feedthrough, so the block can close a loop (a D entry that is a parameter would count as
    feedthrough even at 0). Not python-control's StateSpace: ``Block.linearize`` returns that.
    """

    def __init__(self, name: Optional[str] = None, A=((-1.0,),), B=((1.0,),), C=((1.0,),),
                 D=None, *, unit_in: str = "", unit_out: Optional[str] = None, **parameters):
        owner = name or type(self).__name__
        A = _matrix(owner, "A", A, None, None)
        n = A.shape[0]
        A = _matrix(owner, "A", A, n, n)
        B = _matrix(owner, "B", B, n, None)
        m = B.shape[1]
        C = _matrix(owner, "C", C, None, n)
        p = C.shape[0]
        D = None if D is None else _matrix(owner, "D", D, p, m)
        if D is not None and not D.any():
            D = None
        self.sizes = (n, m, p, D is not None)
        entries = {}
        for label, mat in (("A", A), ("B", B), ("C", C), ("D", D)):
            if mat is not None:
                entries.update({f"{label}_{i + 1}_{j + 1}": float(mat[i, j])
                                for i in range(mat.shape[0]) for j in range(mat.shape[1])})
        super().__init__(name, unit_in=unit_in, unit_out=unit_out, **{**entries, **parameters})

    def structure(self) -> tuple:
        return super().structure() + (self.sizes,)

    def declare(self, eq):
        n, m, p, has_d = self.sizes

        def matrix(label, rows, cols):
            return sp.Matrix(rows, cols, lambda i, j: eq.parameter(
                f"{label}_{i + 1}_{j + 1}", 0.0, "", f"{label}[{i + 1},{j + 1}]"))

        A, B, C = matrix("A", n, n), matrix("B", n, m), matrix("C", p, n)
        u = eq.input("u", m, self.unit_in, "inputs")
        x = eq.state("x", n, "", "states")
        u, x = sp.Matrix(u if m > 1 else [u]), sp.Matrix(x if n > 1 else [x])
        eq.der(list(x), A * x + B * u)
        y = C * x
        if has_d:
            y = y + matrix("D", p, m) * u
        eq.output("y", y, self.unit_out, "C x + D u")


__all__ = ["Constant", "Gain", "Sum", "Saturation", "Integrator", "FirstOrder", "PI", "PID",
           "TransferFunction", "StateSpace", "unit_ratio"]
