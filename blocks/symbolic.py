"""Symbolic primitives for discontinuities: every block writes sign, saturation and case
selection with these, never with a Python ``if`` on a value, so that numeric code, Jacobians,
feedthrough and generated C all see the same expression."""
from __future__ import annotations
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


def smooth_sign(v, width):
    """sgn(v) regularized as tanh(v / width); width [unit of v] > 0.

    Chosen over exact sign with event handling because the wheel velocities cross zero all
    the time (lateral wheel speeds are ~0 on a straight line): an event per crossing would
    chatter. tanh keeps v * sgn(v) >= 0, so friction never does positive work.
    """
    return sp.tanh(v / width)


def saturate(value, lower, upper):
    """value clipped to [lower, upper], as a Piecewise (differentiable away from the corners)."""
    return sp.Piecewise((lower, value < lower), (upper, value > upper), (value, True))


def positive_part(value):
    """max(value, 0) as a Piecewise."""
    return sp.Piecewise((value, value > 0), (0, True))


def select(*cases):
    """Piecewise from (expression, condition) pairs; the last condition may be True."""
    return sp.Piecewise(*cases)
