"""Steps landing on time events in the compiled engine (issue 19, item 2):
``System.simulate(engine='compiled', events='land')`` splits each RK4 step at the blocks'
declared time events (``eq.next_event``); ``solver='dopri5'``, Dormand-Prince 5(4) with error
control (checked against the exact solutions of x' = -x + 1 and of the square wave below).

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

pytestmark = [pytest.mark.needs_cc, pytest.mark.usefixtures("fresh_engine_cache")]

#: the instants [s] at which Square's s(t) switches (off any step grid used below)
SWITCHES = (0.1234567, 0.3580245, 0.5925923, 0.8271601)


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
    with pytest.raises(ValueError, match=r"events='land': an option of engine='compiled', not of "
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


# ---- Dormand-Prince 5(4) with error control (solver='dopri5') ------------------------------

def dopri5_error(rtol, events, system=None) -> float:
    r = (system or square_system()).simulate(
        0.0, 1.0, 0.05, 0.05, ["sq.y"], engine="compiled", events=events,
        solver={"method": "dopri5", "rtol": rtol, "atol": rtol * 1e-3})
    return float(np.max(np.abs(r["sq.y"] - exact(r["time"]))))


class Decay(Block):
    """x' = -x + 1, x(0) = 0: x = 1 - e^-t, smooth."""

    def declare(self, eq):
        x = eq.state("x", 1, "1", start=0.0)
        eq.der(x, -x + 1)
        eq.output("y", x)


def test_dopri5_error_follows_the_tolerance():
    s = System("decay")
    s.add(Decay("d"))
    errors = []
    for rtol in (1e-4, 1e-7, 1e-10):
        r = s.simulate(0.0, 5.0, 0.5, 0.5, ["d.y"], engine="compiled",
                       solver={"method": "dopri5", "rtol": rtol, "atol": rtol * 1e-3})
        errors.append(float(np.max(np.abs(r["d.y"] - (1 - np.exp(-r["time"]))))))
        assert errors[-1] < 10 * rtol  # local control: the global error near the tolerance
    assert errors[0] > 100 * errors[1] > 1e4 * errors[2] > 0  # it follows rtol down
    # the 0.5 s macro steps are not the steps: RK4 at 0.5 s is 1e-4 off
    rk4 = s.simulate(0.0, 5.0, 0.5, 0.5, ["d.y"], engine="compiled")
    assert np.max(np.abs(rk4["d.y"] - (1 - np.exp(-rk4["time"])))) > 1e-5


def test_dopri5_with_landing_across_the_switches():
    # error control alone shortens the steps at each jump (error near the tolerance); with the
    # steps landing on the switches the pieces are smooth and the error far below it
    for rtol in (1e-5, 1e-8):
        landed, plain = dopri5_error(rtol, "land"), dopri5_error(rtol, None)
        assert landed < rtol / 100 and plain > 10 * landed, (rtol, landed, plain)


def test_dopri5_at_a_blow_up_stops_with_the_rows():
    from cosim.results import SimulationError
    from helpers import Blowup
    s = System("blowup")
    s.add(Blowup("b"))  # x = 1 / (1 - t): the error control shortens the steps towards t = 1
    with pytest.raises(SimulationError, match=r"blowup \(compiled\): the Dormand-Prince step "
                                              r"fell to .* s at t = 1\.0000\d* s") as info:
        s.simulate(0, 2, 1e-2, engine="compiled", solver="dopri5")
    r = info.value.result
    assert 0.98 < r["time"][-1] <= 1.0 and info.value.time == pytest.approx(1.0, abs=0.011)
    early = r["time"] < 0.9
    assert np.max(np.abs(r["b.y"][early] * (1 - r["time"][early]) - 1)) < 1e-4


def test_solver_option_is_checked():
    s = square_system()
    for bad, text in (("rk5", r"solver method must be 'rk4' or 'dopri5', got 'rk5'"),
                      ({"method": "dopri5", "rtol": 0.0}, r"solver rtol must be a positive"),
                      ({"method": "dopri5", "tol": 1e-6}, r"solver must be 'rk4', 'dopri5' or "
                                                          r"a dict")):
        with pytest.raises(ValueError, match=r"square: " + text):
            s.simulate(0.0, 1.0, 0.1, engine="compiled", solver=bad)
    with pytest.raises(ValueError, match=r"solver='dopri5': an option of engine='compiled'"):
        s.simulate(0.0, 1.0, 0.1, engine="cosim", solver="dopri5")
