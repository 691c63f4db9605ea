"""Steps landing on time events in the compiled engine (issue 19, item 2):
``System.simulate(engine='compiled', events='land')`` splits each RK4 step at the blocks'
declared time events (``eq.next_event``).

Reference: the exact solution of x' = -x + s(t), s a square wave switching at instants off
the step grid (piecewise exponential): with the steps landing on the switches RK4 is fourth
order (halving h divides the error by 16); without, a step straddling a jump makes it first
order.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from blocks.block import Block
from blocks.symbolic import select
from cosim.duct.scenarios import duct_cleaning
from cosim.system import System

pytestmark = pytest.mark.needs_cc

#: the instants [s] at which Square's s(t) switches (off any step grid used below)
SWITCHES = (0.1234567, 0.3580245, 0.5925923, 0.8271601)


@pytest.fixture(scope="module", autouse=True)
def _engine_cache(tmp_path_factory):
    """Compiled engines of this module go to a fresh cache folder."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SKIDSTEER_CACHE", str(tmp_path_factory.mktemp("engine_cache")))
        yield


class Square(Block):
    """x' = -x + s(t), s = 1 before the first switch, then -1, 1, -1, 1 (SWITCHES)."""

    def declare(self, eq):
        x = eq.state("x", 1, "1", start=0.0)
        t = eq.time
        signs = [(1 if k % 2 == 0 else -1, t < e) for k, e in enumerate(SWITCHES)]
        s = select(*signs, (1 if len(SWITCHES) % 2 == 0 else -1, True))
        eq.der(x, -x + s)
        eq.output("y", x)
        eq.next_event(select(*((e, e > t) for e in SWITCHES), (sp.oo, True)))


def exact(times) -> np.ndarray:
    """x(t) of Square from x(0) = 0: on each piece of constant s, s + (x_i - s) e^-(t - t_i)."""
    edges = [0.0, *SWITCHES, math.inf]
    out = []
    for t in times:
        x, sign = 0.0, 1.0
        for a, b in zip(edges, edges[1:]):
            if t <= b:
                out.append(sign + (x - sign) * math.exp(-(t - a)))
                break
            x = sign + (x - sign) * math.exp(-(b - a))
            sign = -sign
    return np.array(out)


def square_system(substeps: int = 1) -> System:
    s = System("square")
    s.add(Square("sq"), substeps=substeps)
    return s


def error(h, events, substeps: int = 1) -> float:
    out = max(h, 0.05)  # a multiple of h
    r = square_system(substeps).simulate(0.0, 1.0, h, out, ["sq.y"], engine="compiled",
                                         events=events)
    assert np.allclose(r["time"], np.linspace(0.0, 1.0, round(1 / out) + 1), rtol=0,
                       atol=1e-15)
    return float(np.max(np.abs(r["sq.y"] - exact(r["time"]))))


def test_landing_restores_fourth_order_across_switches():
    landed = [error(h, "land") for h in (0.05, 0.025, 0.0125)]
    fixed = [error(h, None) for h in (0.05, 0.025, 0.0125)]
    assert landed[-1] > 1e-11  # above rounding and the O(1e-12) crossing steps
    for coarse, fine in zip(landed, landed[1:]):
        assert 13 < coarse / fine < 19, landed  # RK4: h / 2 -> error / 16
    # straddling the jumps: first order, far larger
    assert all(f > 100 * g for f, g in zip(fixed, landed)), (fixed, landed)
    assert fixed[0] / fixed[-1] < 8


def test_landing_with_substeps_splits_each_piece():
    # 4 RK4 substeps per 0.2 s step: the pieces between the switches keep substeps of about
    # 0.05 s, so the error is about that of landing steps of 0.05 s, fourth order
    errors = [error(h, "land", substeps=4) for h in (0.2, 0.1)]
    assert 12 < errors[0] / errors[1] < 22, errors  # order 3.6 ... 4.5 (uneven pieces)
    assert 0.5 < errors[0] / error(0.05, "land") < 2


def test_landing_without_events_changes_nothing():
    system = duct_cleaning("reproduction", F_s=0.0)  # the brush still declares its instants
    a = system.simulate(0.0, 2.0, 1e-3, engine="compiled", record=["platform.z"])
    b = system.simulate(0.0, 2.0, 1e-3, engine="compiled", record=["platform.z"],
                        events="land")
    assert np.array_equal(a["time"], b["time"])
    # without the brush force the switches change nothing the states feel: the same to
    # rounding and O(1e-12 s) crossing steps
    assert np.max(np.abs(a["platform.z[1]"] - b["platform.z[1]"])) < 1e-12


def test_events_option_is_checked():
    s = square_system()
    with pytest.raises(ValueError, match=r"square: events must be None or 'land'.*'always'"):
        s.simulate(0.0, 1.0, 0.1, engine="compiled", events="always")
    with pytest.raises(ValueError, match=r"events='land'.*engine='compiled', not of "
                                         r"engine='monolithic'"):
        s.simulate(0.0, 1.0, 0.1, engine="monolithic", events="land")


class Stuck(Block):
    """A wrong declaration: the next event is always 0.5 s, also after 0.5 s."""

    def declare(self, eq):
        x = eq.state("x", 1, "1", start=0.0)
        eq.der(x, 1.0)
        eq.output("y", x)
        eq.next_event(0.5 + 0 * eq.time)


def test_a_next_event_not_after_the_time_is_an_error_with_the_results_so_far():
    from cosim.results import SimulationError
    s = System("stuck")
    s.add(Stuck("b"))
    with pytest.raises(SimulationError, match=r"stuck \(compiled\): the blocks' next time "
                                              r"event after t = 0\.5\d* s is 0\.5 s, not "
                                              r"after it") as info:
        s.simulate(0.0, 1.0, 0.1, engine="compiled", events="land")
    assert len(info.value.result) == 6  # 0 ... 0.5 s: the step after 0.5 s asks again
    assert s.simulate(0.0, 1.0, 0.1, engine="compiled")["b.y"][-1] == pytest.approx(1.0)
