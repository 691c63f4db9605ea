"""Simulation time in integer ticks: t_n = (n0 + n) / D exactly, one rounding per read, so
a million steps of 1 ms end at 1000 s to the last bit instead of drifting as a float sum does."""
from __future__ import annotations

import math
from fractions import Fraction


class ClockError(ValueError):
    """Start, stop, step or output interval are inconsistent."""


def exact(value, what: str) -> Fraction:
    """A time given as float, int, str or Fraction, as the exact decimal it was written as."""
    try:
        frac = Fraction(str(value)) if isinstance(value, float) else Fraction(value)
    except (TypeError, ValueError, ZeroDivisionError):
        raise ClockError(f"{what} must be a number of seconds, got {value!r}") from None
    if not math.isfinite(float(frac)):
        raise ClockError(f"{what} must be finite, got {value!r}")
    return frac


class Clock:
    """Ticks of 1/D s. ``step_ticks`` per macro step, ``output_ticks`` per output interval."""

    def __init__(self, start, stop, step, output_interval=None):
        start_f, stop_f, step_f = exact(start, "start time"), exact(stop, "stop time"), exact(step, "step")
        out_f = step_f if output_interval is None else exact(output_interval, "output interval")
        if step_f <= 0:
            raise ClockError(f"step must be > 0 s, got {float(step_f)}")
        if stop_f < start_f:
            raise ClockError(f"stop time {float(stop_f)} s is before start time {float(start_f)} s")
        if out_f <= 0 or (out_f / step_f).denominator != 1:
            raise ClockError(f"output interval {float(out_f)} s must be a positive multiple of the "
                             f"step {float(step_f)} s")
        denominators = [f.denominator for f in (start_f, stop_f, step_f, out_f)]
        self.D = math.lcm(*denominators)
        self.start_tick = int(start_f * self.D)
        self.stop_tick = int(stop_f * self.D)
        self.step_ticks = int(step_f * self.D)
        self.output_ticks = int(out_f * self.D)
        self.start, self.stop, self.step = float(start_f), float(stop_f), float(step_f)

    def time(self, tick: int) -> float:
        """Seconds at absolute tick ``tick``."""
        return tick / self.D

    def macro_steps(self):
        """(tick, h_ticks) of each macro step; the last one is shorter if the span demands."""
        tick = self.start_tick
        while tick < self.stop_tick:
            h = min(self.step_ticks, self.stop_tick - tick)
            yield tick, h
            tick += h

    def is_output_tick(self, tick: int) -> bool:
        return (tick - self.start_tick) % self.output_ticks == 0 or tick == self.stop_tick

    def n_outputs(self) -> int:
        span = self.stop_tick - self.start_tick
        return span // self.output_ticks + 1 + (1 if span % self.output_ticks else 0)
