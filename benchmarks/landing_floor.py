"""Where RK4 landing's error comes from at steps of 2 ms and more (docs/benchmarks.md, case 6).

The duct loop's first brush switch (t_e, a time event) makes motor 2 saturate at once (the
torque command jumps past the limit); the episode ends at a located state event about
2.65 ms later. With ``events='land'`` the steps are split at both, so what is left is RK4's
truncation error on the pieces inside the episode, where the loop's transient is fast. Those
pieces depend on where the step grid falls: every grid that has 190 ms on it (h = 2, 2.5, 5,
10 ms) leaves the same pieces, [t_e, 190 ms] and [190 ms, the episode's end], hence the same
error: a plateau in h, not a location fault. This prints, per step h, the error at 0.4 s
against a run at 62.5 us and the pieces inside the episode; grids with the same pieces give
the same error, and the error grows with the longest piece at about RK4's order.

    PYTHONPATH=. python -m benchmarks.landing_floor
"""
from __future__ import annotations

import math

import numpy as np

from .common import machine
from .precision import POSITION, make_system, switching_instants

STOP = 0.4  # [s] past the first saturation episode (about 0.1889-0.1916 s)
FINE = 6.25e-5  # [s] the reference step (landing too)


def episode(system) -> tuple[float, float]:
    """(t_e, its end) [s]: the first brush switch and the end of the saturation it starts,
    from a fine run's motor.at_limit (to the fine run's output step)."""
    te = switching_instants(system, STOP)[0]
    r = system.simulate(0.0, STOP, FINE, FINE, ["motor.at_limit"], engine="compiled",
                        events="land")
    t = r["time"]
    flag = np.maximum(r["motor.at_limit[1]"], r["motor.at_limit[2]"])
    after = np.nonzero((t > te) & (flag == 0))[0]
    return te, float(t[after[0]]) if len(after) else math.nan


def final_position(system, h: float) -> np.ndarray:
    r = system.simulate(0.0, STOP, h, h, [POSITION], engine="compiled", events="land")
    return np.array([r[f"{POSITION}[1]"][-1], r[f"{POSITION}[2]"][-1]])


def pieces(te: float, end: float, h: float) -> list[float]:
    """The lengths [s] of the steps' pieces inside [te, end] on the grid of h from 0."""
    cuts = [te] + [k * h for k in range(math.floor(te / h) + 1, math.ceil(end / h))] + [end]
    return [b - a for a, b in zip(cuts, cuts[1:])]


def main() -> None:
    system = make_system()
    print(f"machine: {machine()}")
    te, end = episode(system)
    print(f"first brush switch t_e = {te:.10f} s; saturation until {end:.5f} s "
          f"(to {FINE * 1e6:g} us)")
    ref = final_position(system, FINE)
    print("| h [ms] | error at 0.4 s [m] | pieces inside the episode [ms] |")
    print("|---|---|---|")
    for h in (1e-3, 1.25e-3, 1.5e-3, 2e-3, 2.5e-3, 3e-3, 3.25e-3, 4e-3, 5e-3, 1e-2):
        err = float(np.hypot(*(final_position(system, h) - ref)))
        print(f"| {h * 1e3:g} | {err:.3g} | "
              f"{', '.join(f'{p * 1e3:.2f}' for p in pieces(te, end, h))} |")


if __name__ == "__main__":
    main()
