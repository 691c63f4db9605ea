"""Static limits of the duct-cleaning scenario, computed from the blocks' own equations.

* :func:`wall_load_limits`: the brush forces at which the side wall's reaction, if the wheels
  had to carry it (``BrushArmLoad(wall_reaction=1)``), would slide the platform sideways and
  tip it over the side away from the wall. The paper's eq 22 leaves the reaction out.
* :func:`steady_torque_demand`: the wheel torque per side needed to hold the reference speed
  against the rolling resistance, with the brush pressing the top (why ``paper`` stalls).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from blocks.brush import BrushArmLoad
from blocks.platform import SkidSteerPlatform


@dataclass(frozen=True)
class WallLoadLimits:
    """Brush forces F_s [N] at which the side-wall phase leaves the model's domain when the
    wall's reaction acts on the platform: sliding (the lateral push exceeds mu_y times the
    total normal load) and tipping (the side near the wall carries no load)."""

    slide_force: float
    tip_force: float


def _wall_state(platform: SkidSteerPlatform, brush: BrushArmLoad, F_s: float):
    """(lateral push [N], lateral friction capacity [N], tip margin) on the left wall (t = 0),
    the platform at rest on its start pose, wall reaction applied."""
    b = BrushArmLoad("brush", **{**brush.parameter_values(), "F_s": F_s, "wall_reaction": 1.0})
    y = b.outputs_of(0.0, [], [])
    dFz, dFy = y[b.output_slices["dFz"]], y[b.output_slices["dFy"]]
    push = float(y[b.output_slices["lateral_reaction"]][0])
    x = platform.initial_state()
    x[3:] = 0.0  # at rest
    out = platform.outputs_of(0.0, x, platform.input_vector({"dFz": dFz, "dFy": dFy}))
    capacity = platform["mu_y"] * float(np.sum(out[platform.output_slices["N"]]))
    return abs(push), capacity, float(out[platform.output_slices["tip_margin"]][0])


def _first_crossing(fn, lo: float, hi: float, xtol: float) -> float:
    """Root of ``fn`` in [lo, hi] with fn(lo) < 0 <= fn(hi), to ``xtol``: regula falsi with the
    Illinois modification (exact in one step for an affine fn, as the slide margin is; the tip
    margin is a ratio of side loads). Not scipy.optimize: importing it costs the command line
    ~0.4 s for two roots."""
    f_lo, f_hi, side = fn(lo), fn(hi), 0
    while hi - lo > xtol:
        mid = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not lo < mid < hi:  # rounding at the bracket's end: bisect instead
            mid = 0.5 * (lo + hi)
        f_mid = fn(mid)
        if f_mid == 0:
            return mid
        if f_mid < 0:
            lo, f_lo = mid, f_mid
            if side == -1:
                f_hi *= 0.5  # the same end kept twice: halve its weight (Illinois)
            side = -1
        else:
            hi, f_hi = mid, f_mid
            if side == 1:
                f_lo *= 0.5
            side = 1
        if side and abs(f_mid) < 1e-15 * (abs(f_lo) + abs(f_hi)):
            return mid
    return 0.5 * (lo + hi)


def wall_load_limits(platform: SkidSteerPlatform, brush: BrushArmLoad) -> WallLoadLimits:
    """:class:`WallLoadLimits` of these blocks (their parameters; F_s is varied), by root
    finding on the blocks' outputs (to 1e-9 N); ``inf`` where no force up to 1e6 N reaches
    the limit, 0 where even no force stays inside."""
    def first(fn):
        if fn(1e6) < 0:
            return math.inf
        if fn(0.0) >= 0:
            return 0.0
        return _first_crossing(fn, 0.0, 1e6, xtol=1e-9)

    slide = first(lambda F: (lambda s: s[0] - s[1])(_wall_state(platform, brush, F)))
    tip = first(lambda F: -_wall_state(platform, brush, F)[2])
    return WallLoadLimits(slide, tip)


def cycle_tip_force(platform: SkidSteerPlatform, brush: BrushArmLoad,
                    samples: int = 4001) -> float:
    """Smallest brush force F_s [N] at which one side's required normal load (the platform
    block's ``N_required``) reaches 0 at some instant of the arm's cycle (``samples`` instants
    of one period), with the brush's loads as modelled (wall reaction as its parameter says);
    ``inf`` if none does. The brush's loads are linear in F_s (V and H are), so one evaluation
    at F_s = 1 N per instant gives the side loads at any force. Near the wall corner the top's
    reaction presses down outside the track, which unloads the far wheels."""
    unit = BrushArmLoad("brush", **{**brush.parameter_values(), "F_s": 1.0})
    x = platform.initial_state()
    sides = []
    for t in np.linspace(0.0, brush["period"], samples):
        y = unit.outputs_of(float(t), [], [])
        required = platform.outputs_of(0.0, x, platform.input_vector(
            {"dFz": y[unit.output_slices["dFz"]]}))[platform.output_slices["N_required"]]
        sides.append([required[0] + required[3], required[1] + required[2]])
    empty = platform.outputs_of(0.0, x, platform.input_vector({}))[
        platform.output_slices["N_required"]]
    base = np.array([empty[0] + empty[3], empty[1] + empty[2]])  # side loads at F_s = 0
    per_newton = np.array(sides) - base  # side load change per N of brush force
    worst = per_newton.min()
    return math.inf if worst >= 0 else float(base.min() / -worst)


def steady_torque_demand(platform: SkidSteerPlatform, F_s: float) -> float:
    """Wheel torque per side [N.m] that holds a constant forward speed against the rolling
    resistance mu_x (m g + F_s) with the brush pressing the top (CASE II): r R_x / 2."""
    return platform["r"] * platform["mu_x"] * (platform["m"] * platform["g"] + F_s) / 2
