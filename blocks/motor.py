"""MotorSaturation: the motors' torque limit, gear ratio and optional first-order lag."""
from __future__ import annotations

from .block import Block
from .symbolic import saturate, select
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


class MotorSaturation(Block):
    """Side motors between the tracker's wheel-torque command and the wheels.

    The command ``tau_cmd`` [N.m] is a wheel torque. The motor torque is the command divided
    by ``gear_ratio`` n, clipped to +-``tau_max`` (0.5 N.m in the paper); the wheel gets n times
    the motor torque, so the wheel-side limit is n * tau_max. With ``lag=True`` (structural:
    adds a state per side) the motor torque follows the clipped demand with time constant
    ``T_motor`` [s], the "simple motor model" of section 3; without it the block is a pure
    static saturation with direct feedthrough.
    """

    def __init__(self, name=None, *, lag: bool = False, **parameters):
        self.lag = bool(lag)
        super().__init__(name, **parameters)

    def structure(self):
        return (self.lag,)

    def declare(self, eq):
        tau_max = eq.parameter("tau_max", 0.5, "N.m", "motor torque limit", min=0,
                               min_exclusive=True)
        n = eq.parameter("gear_ratio", 1.0, "1", "wheel torque / motor torque", min=0,
                         min_exclusive=True)
        cmd = eq.input("tau_cmd", 2, "N.m", "commanded wheel torques (right, left)", start=0.0)
        demand = [saturate(c / n, -tau_max, tau_max) for c in cmd]
        if self.lag:
            T = eq.parameter("T_motor", 0.02, "s", "motor torque time constant", min=0,
                             min_exclusive=True)
            tau_m = eq.state("tau_motor", 2, "N.m", "motor torques (right, left)")
            eq.der(tau_m, [(dem - tm) / T for dem, tm in zip(demand, tau_m)])
            motor = tau_m
        else:
            motor = demand
        eq.output("tau", [n * tm for tm in motor], "N.m", "wheel torques (right, left)")
        eq.output("at_limit", [select((1, sp.Abs(c / n) >= tau_max), (0, True)) for c in cmd],
                  "1", "1 where the command reaches the motor limit, else 0",
                  variability="discrete")
