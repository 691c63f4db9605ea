"""The master: wiring checks, units, scheduling, loops, ticks, engines, failures."""
import math
import re
from fractions import Fraction

import numpy as np
import pytest
import sympy as sp

from blocks import Block, Constant, Gain, Integrator, Sum
from cosim import (AlgebraicLoopError, Clock, ClockError, LoopConvergenceError, NonFiniteError,
                   SimulationError, System, WiringError)
from cosim.component import BlockComponent
from cosim.schedule import build_schedule
from helpers import Blowup


class Vector(Block):
    def declare(self, eq):
        u = eq.input("u", 2, "mm")
        eq.output("y", [2 * u[0], 3 * u[1]], "mm")
        eq.output("flag", sp.Integer(1), type="integer")


# -- wiring ---------------------------------------------------------------------------------------
def test_units_are_converted_on_connections():
    s = System()
    s.add(Constant("src", unit="mm", k=5.0))
    s.add(Gain("dst", unit_in="m", unit_out="m"))
    s.connect("src.y", "dst.u")
    result = s.simulate(0, 0.01, 0.01, record=["dst.y"])
    assert result["dst.y"][0] == pytest.approx(5e-3)


def test_linear_transform_applies_after_unit_conversion():
    s = System()
    s.add(Constant("src", unit="mm", k=5.0))
    s.add(Gain("dst", unit_in="m", unit_out="m"))
    s.connect("src.y", "dst.u", gain=2.0, offset=1.0)
    assert s.simulate(0, 0.01, 0.01)["dst.y"][0] == pytest.approx(2 * 5e-3 + 1)


@pytest.mark.parametrize("source, target, match", [
    ("a.y", "b.y", r"b has no input 'y' \('y' is an output\)"),
    ("a.u", "b.u", r"a has no output 'u'"),
    ("a.y", "nobody.u", r"no component named 'nobody'"),
    ("a.y", "b", r"not of the form"),
    ("a.y", "n.u", r"'N' \(.*\) is not compatible with 'm'"),
    ("v.y", "b.u", r"shape mismatch, 2 values into 1"),
    ("v.y[3]", "b.u", r"index 3 of v.y is out of range 1..2"),
])
def test_bad_connections_name_the_ports(source, target, match):
    s = System()
    s.add(Gain("a", unit_out="m"))
    s.add(Gain("b", unit_in="m"))
    s.add(Gain("n", unit_in="m", unit_out="m"))
    s.add(Gain("f", unit_out="N"))
    s.add(Vector("v"))
    if source == "a.y" and target == "n.u":
        source = "f.y"
    with pytest.raises(WiringError, match=match):
        s.connect(source, target)


def test_vector_elements_connect_with_unit_scaling():
    s = System()
    s.add(Vector("v"))
    s.add(Gain("g", unit_in="m", unit_out="m"))
    s.set_input("v.u", [1.0, 2.0])
    s.connect("v.y[2]", "g.u")
    assert s.simulate(0, 0.1, 0.1)["g.y"][0] == pytest.approx(6e-3)


def test_one_driver_per_input_and_no_fixed_value_on_a_driven_input():
    s = System()
    for n in ("a", "b", "c"):
        s.add(Gain(n))
    s.connect("a.y", "c.u")
    with pytest.raises(WiringError, match="c.u is already driven by a.y"):
        s.connect("b.y", "c.u")
    with pytest.raises(WiringError, match="driven by a.y"):
        s.set_input("c.u", 1.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "2", None, True, [1.0]])
@pytest.mark.parametrize("what", ["gain", "offset"])
def test_gain_and_offset_must_be_finite_numbers(what, bad):
    s = System()
    s.add(Gain("a"))
    s.add(Gain("b"))
    with pytest.raises(WiringError, match=f"connect a.y -> b.u: {what} must be a finite number, "
                                          f"got {re.escape(repr(bad))}"):
        s.connect("a.y", "b.u", **{what: bad})
    assert s.connections == []
    s.connect("a.y", "b.u", **{what: np.float64(2.0)})  # numpy numbers are numbers


@pytest.mark.parametrize("bad", [[1.0, 2.0, 3.0], [[1.0, 2.0]], [], "1", "abc", [1.0, "x"]])
def test_fixed_value_of_the_wrong_size_or_type_names_the_input(bad):
    s = System()
    s.add(Vector("v"))
    with pytest.raises(WiringError, match=r"value for v.u must be a number or 2 numbers \(its "
                                          r"size\), got"):
        s.set_input("v.u", bad)
    assert s.fixed_inputs == {}
    s.set_input("v.u", 1.5)  # one value for every element
    s.set_input("v.u[2]", [2.5])
    assert s.fixed_inputs[("v", "v.u")][1].tolist() == [1.5, 1.5]


def test_substeps_of_a_component_belong_to_the_component():
    s = System()
    with pytest.raises(ValueError, match="i: substeps=3 applies to blocks only"):
        s.add(BlockComponent(Integrator("i")), substeps=3)
    assert s.add(BlockComponent(Integrator("i"), substeps=3)).substeps == 3


@pytest.mark.parametrize("engine", ["cosim", "monolithic", "compiled"])
def test_record_references_are_checked(engine):
    s = System()
    s.add(Vector("v"))
    s.set_input("v.u", [1.0, 2.0])
    with pytest.raises(KeyError, match=r"cannot record 'v.y\[3\]': v.y has 2 element\(s\): "
                                       r"y\[1\], y\[2\]"):
        s.simulate(0, 0.1, 0.1, engine=engine, record=["v.y[3]"])
    with pytest.raises(KeyError, match=r"cannot record 'v.y\[0\]'"):
        s.simulate(0, 0.1, 0.1, engine=engine, record=["v.y[0]"])
    with pytest.raises(KeyError, match=r"cannot record 'v.flag\[1\]': v.flag has 1 element"):
        s.simulate(0, 0.1, 0.1, engine=engine, record=["v.flag[1]"])
    with pytest.raises(ValueError, match=r"record names v.y\[2\] twice \(in 'v.y' and "
                                         r"'v.y\[2\]'\)"):
        s.simulate(0, 0.1, 0.1, engine=engine, record=["v.y", "v.y[2]"])
    r = s.simulate(0, 0.1, 0.1, engine=engine, record="v.y[2]")
    assert r.dtype.names == ("time", "v.y[2]") and r["v.y[2]"][0] == 6.0  # 3 u[2], mm


def test_unconnected_input_is_an_error_naming_it():
    s = System()
    s.add(Gain("a"))
    s.add(Gain("b"))
    s.connect("a.y", "b.u")
    with pytest.raises(WiringError, match=r"unconnected inputs with no value: a.u"):
        s.simulate(0, 1, 0.1)


class Counter(Block):
    """An integer input, passed through."""

    def declare(self, eq):
        n = eq.input("n", type="integer")
        eq.output("y", n)


def test_type_check_integer_into_real_is_allowed_real_into_integer_is_not():
    s = System()
    s.add(Vector("v"))
    s.add(Gain("g"))
    s.add(Counter("c"))
    s.connect("v.flag", "g.u")  # integer -> real: fine
    with pytest.raises(WiringError, match="type real cannot drive type integer"):
        s.connect("g.y", "c.n")


# -- scheduling -----------------------------------------------------------------------------------
def _chain_with_loop():
    s = System()
    s.add(Gain("a", k=0.5))
    s.add(Sum("b", "++"))  # y_b = u_b[1] + 1
    s.set_input("b.u[2]", 1.0)
    s.connect("a.y", "b.u[1]")
    s.connect("b.y", "a.u")
    return s


def test_algebraic_loop_is_reported_with_every_port():
    s = _chain_with_loop()
    with pytest.raises(AlgebraicLoopError) as info:
        s.simulate(0, 0.1, 0.1)
    text = str(info.value)
    for port in ("a.u", "a.y", "b.u", "b.y"):
        assert port in text


def test_algebraic_loop_solved_by_fixed_point_iteration():
    # y_b = y_a + 1, y_a = 0.5 y_b  ->  y_b = 2
    result = _chain_with_loop().simulate(0, 0.1, 0.1, algebraic_loops="iterate")
    assert result["b.y"][-1] == pytest.approx(2.0, rel=1e-9)


def test_diverging_loop_raises_with_partial_results():
    s = _chain_with_loop()
    s["a"].set_parameters(k=2.0)
    with pytest.raises(LoopConvergenceError, match="did not converge") as info:
        s.simulate(0, 0.1, 0.1, algebraic_loops="iterate", loop_max_iterations=30)
    assert info.value.result is not None


def test_gauss_seidel_order_follows_feedthrough():
    s = System()
    s.add(Gain("ctrl"))
    s.add(Integrator("plant"))
    s.add(Gain("sensor"))
    s.connect("plant.y", "sensor.u")
    s.connect("sensor.y", "ctrl.u")
    s.connect("ctrl.y", "plant.u")
    sched = build_schedule(s.components, s.connections)
    assert sched.step_order == ["plant", "sensor", "ctrl"]
    assert [g.component for g in sched.groups] == ["plant", "sensor", "ctrl"]


# -- time -----------------------------------------------------------------------------------------
def test_a_million_ticks_do_not_drift():
    clock = Clock(0.0, 1000.0, 1e-3)
    naive, last = 0.0, None
    for tick, h in clock.macro_steps():
        naive += 1e-3
        last = tick + h
    assert clock.time(last) == 1000.0
    assert abs(naive - 1000.0) > 1e-9  # what a float accumulator would have given
    assert clock.time(clock.start_tick + 123456 * clock.step_ticks) == 123.456


def test_clock_handles_short_last_step_and_rejects_bad_intervals():
    clock = Clock(0.0, 1.05, 0.1)
    steps = list(clock.macro_steps())
    assert steps[-1][1] * 2 == clock.step_ticks
    with pytest.raises(ClockError, match="multiple of the step"):
        Clock(0, 1, 0.1, output_interval=0.15)
    with pytest.raises(ClockError, match="before start"):
        Clock(1, 0, 0.1)
    assert Clock(0, 1, Fraction(1, 3)).step_ticks == 1


#: steps whose exact decimals (str of the float) need ticks of 1e-16..1e-19 s: (step, stop,
#: macro steps the span holds, N = stop / step to within the floats' rounding, else ceil)
LONG_DECIMALS = [(1 / 600, 60.0, 36000), (1 / 60, 60.0, 3600), (1 / 3000, 60.0, 180000),
                 (2e-3 / 3, 60.0, 90000), (0.1 + 0.2, 1000.0, 3334)]


@pytest.mark.parametrize("step, stop, n", LONG_DECIMALS)
def test_clock_ends_at_stop_after_the_steps_the_span_holds(step, stop, n):
    clock = Clock(0.0, stop, step)
    steps = list(clock.macro_steps())
    assert len(steps) == clock.n_steps == n and clock.n_outputs() == n + 1
    assert all(h == clock.step_ticks for _, h in steps[:-1])
    tick, h = steps[-1]
    assert tick + h == clock.stop_tick and clock.time(tick + h) == stop
    times = [clock.time(t) for t, _ in steps] + [stop]
    assert all(a < b for a, b in zip(times, times[1:]))  # no step shorter than a float's ulp
    assert abs(clock.time(steps[1][0]) - step) == 0.0  # the step is the float given


def test_clock_output_interval_within_rounding_of_a_multiple():
    clock = Clock(0, 60, 1 / 600, output_interval=1 / 60)  # 9.999999999999998 steps: 10
    assert clock.output_every == 10 and clock.n_outputs() == 3601
    with pytest.raises(ClockError, match="multiple of the step"):
        Clock(0, 1, 1 / 600, output_interval=1 / 60 + 1e-12)
    with pytest.raises(ClockError, match="stop time must be a number"):
        Clock(0, "soon", 0.1)
    with pytest.raises(ClockError, match="step must be a number"):
        Clock(0, 1, True)
    with pytest.raises(ClockError, match="stop time must be finite"):
        Clock(0, math.inf, 0.1)


def _ramp():
    s = System("ramp")
    s.add(Integrator("i"))
    s.set_input("i.u", 1.0)  # x = t
    return s


@pytest.mark.parametrize("engine", ["cosim", "monolithic"])
@pytest.mark.parametrize("step, stop, n", [
    c if c[2] < 20000 else pytest.param(*c, marks=pytest.mark.slow) for c in LONG_DECIMALS])
def test_python_engines_end_at_stop_with_long_decimal_steps(engine, step, stop, n):
    r = _ramp().simulate(0, stop, step, engine=engine, record=["i.y"])
    assert len(r) == n + 1 and r["time"][-1] == stop
    assert np.all(np.diff(r["time"]) > 0)
    assert abs(r["i.y"][-1] - stop) < 1e-9 * stop  # x' = 1 integrated over the whole span


@pytest.mark.parametrize("engine", ["cosim", "monolithic"])
@pytest.mark.parametrize("step, stop, n", [(c[0], min(c[1], 2.0), None) for c in LONG_DECIMALS])
def test_python_engines_long_decimal_steps_short_runs(engine, step, stop, n):
    clock = Clock(0, stop, step)
    r = _ramp().simulate(0, stop, step, engine=engine, record=["i.y"])
    expected = [clock.start] + [clock.time(t + h) for t, h in clock.macro_steps()]
    assert r["time"].tolist() == expected and expected[-1] == stop
    assert np.all(np.diff(r["time"]) > 0)
    assert abs(r["i.y"][-1] - stop) < 1e-12


def test_output_interval_records_every_nth_step():
    s = System()
    s.add(Integrator("i"))
    s.set_input("i.u", 1.0)
    r = s.simulate(0, 1.0, 0.01, output_interval=0.1, record=["i.y", "i.x"])
    np.testing.assert_allclose(r["time"], np.arange(11) / 10)
    np.testing.assert_allclose(r["i.x"], r["time"], atol=1e-12)
    assert r.dtype.names == ("time", "i.y", "i.x")


# -- engines --------------------------------------------------------------------------------------
def _ring():
    """x1' = w x2, x2' = -w x1 split over two components: x1 = cos(w t), w = 2 rad/s."""
    s = System("ring")
    s.add(Integrator("a", k=2.0, x_start=1.0))
    s.add(Integrator("b", k=2.0, x_start=1.0))
    s["b"].block.set_parameters(x_start=0.0)
    s.connect("b.y", "a.u", gain=-1.0)
    s.connect("a.y", "b.u")
    return s


def test_monolithic_engine_matches_the_exact_solution():
    r = _ring().simulate(0, 2.0, 1e-2, engine="monolithic")
    np.testing.assert_allclose(r["a.y"], np.cos(2 * r["time"]), atol=1e-8)


@pytest.mark.parametrize("order", ["gauss-seidel", "jacobi"])
def test_cosimulation_converges_to_monolithic_at_first_order(order):
    reference = _ring().simulate(0, 2.0, 1e-3, engine="monolithic")
    errors = []
    steps = (0.02, 0.01, 0.005)
    for h in steps:
        r = _ring().simulate(0, 2.0, h, output_interval=0.02, order=order)
        ref = np.interp(r["time"], reference["time"], reference["a.y"])
        errors.append(np.max(np.abs(r["a.y"] - ref)))
    orders = [math.log2(errors[k] / errors[k + 1]) for k in range(2)]
    assert all(0.8 < p < 1.3 for p in orders), orders


def test_cosimulated_duct_loop_converges_to_monolithic():
    from cosim.duct.scenarios import duct_cleaning
    ref = duct_cleaning("exact", F_s=50.0).simulate(0, 1.0, 5e-4, output_interval=0.02,
                                                    record=["tracker.error"], engine="monolithic")
    errors = []
    for h in (4e-3, 2e-3, 1e-3):
        r = duct_cleaning("exact", F_s=50.0).simulate(0, 1.0, h, output_interval=0.02,
                                                      record=["tracker.error"])
        errors.append(np.max(np.abs(r["tracker.error[1]"] - ref["tracker.error[1]"])))
    assert errors[2] < errors[1] < errors[0]
    assert math.log2(errors[0] / errors[2]) / 2 > 0.7  # about first order


def test_failure_keeps_partial_results_and_names_the_culprit():
    s = System("blow")
    s.add(Blowup("b"))
    with pytest.raises(NonFiniteError, match=r"b: state x is .* at t = ") as info:
        s.simulate(0, 2.0, 1e-2, engine="cosim")
    partial = info.value.result
    assert partial is not None and 0.9 < partial["time"][-1] < 2.0
    np.testing.assert_allclose(partial["b.y"][:50], 1 / (1 - partial["time"][:50]), rtol=1e-6)
    assert info.value.component == "b"


def test_any_exception_becomes_simulation_error_with_results():
    class SqrtOfTime(Block):
        def declare(self, eq):
            eq.output("y", sp.sqrt(0.5 - eq.time))

    s = System()
    s.add(SqrtOfTime("q"))
    with pytest.raises(SimulationError, match=r"q: ValueError evaluating y at t = 0.6 s") as info:
        s.simulate(0, 1.0, 0.1)
    assert len(info.value.result) == 6  # 0.0 .. 0.5
    assert info.value.time == pytest.approx(0.6) and info.value.component == "q"


def test_unknown_engine_and_order_are_rejected():
    s = System()
    s.add(Integrator("i"))
    s.set_input("i.u", 0.0)
    with pytest.raises(ValueError, match="unknown engine 'fast'"):
        s.simulate(0, 1, 0.1, engine="fast")
    with pytest.raises(ValueError, match="order must be"):
        s.simulate(0, 1, 0.1, order="random")


def test_gauss_seidel_order_ignores_unconnected_outputs():
    class Probe(Block):
        """y = -u, with a diagnostic output that needs no input (it would come first)."""

        def declare(self, eq):
            u = eq.input("u")
            eq.output("clock", eq.time, "s")
            eq.output("y", -u)

    s = System()
    s.add(Probe("gain"))
    s.add(Integrator("plant"))
    s.connect("plant.y", "gain.u")
    s.connect("gain.y", "plant.u")
    assert build_schedule(s.components, s.connections).step_order == ["plant", "gain"]


def test_unread_outputs_are_not_evaluated_but_recorded_ones_are():
    class HalfBroken(Block):
        """A good output and one that fails from t = 0.5 s on."""

        def declare(self, eq):
            eq.output("good", eq.time)
            eq.output("bad", sp.sqrt(0.45 - eq.time))

    def system():
        s = System()
        s.add(HalfBroken("h"))
        return s

    r = system().simulate(0, 1.0, 0.1, record=["h.good"])
    assert len(r) == 11  # 'bad' feeds nothing and is not recorded: never evaluated
    with pytest.raises(SimulationError, match=r"h: ValueError evaluating good, bad at t = 0.5 s"):
        system().simulate(0, 1.0, 0.1, record=["h.good", "h.bad"])


def test_block_outputs_are_not_recomputed_for_the_same_arguments():
    s = System()
    s.add(Gain("g", k=2.0))
    comp = s["g"]
    comp.u[:] = [1.5]
    assert comp.evaluate(0.0, ("y",)) is True and comp.y == [3.0]
    assert comp.evaluate(0.0, ("y",)) is False  # same t, x, u, p
    comp.u[:] = [2.0]
    assert comp.evaluate(0.0, ("y",)) is True and comp.y == [4.0]
    comp.set_parameters(k=3.0)
    assert comp.evaluate(0.0, ("y",)) is True and comp.y == [6.0]
    assert comp.evaluate(0.1, ("y",)) is True  # another time


def test_overlapping_output_subsets_never_serve_stale_values():
    s = System()
    s.add(Vector("v"))
    comp = s["v"]
    comp.u[:] = [1.0, 1.0]
    comp.evaluate(0.0)  # all outputs at u = (1, 1)
    comp.u[:] = [5.0, 5.0]
    comp.evaluate(0.0, ("y",))  # y rewritten at u = (5, 5)
    comp.u[:] = [1.0, 1.0]
    assert comp.evaluate(0.0) is True  # back at u = (1, 1): y must be rewritten
    assert comp.y[:2] == [2.0, 3.0]


def test_a_non_finite_output_is_reported_again_on_a_rerun():
    class Reciprocal(Block):
        def declare(self, eq):
            u = eq.input("u")
            eq.output("y", 1 / (u + eq.time))

    s = System()
    s.add(Reciprocal("r"))
    s.set_input("r.u", 0.0)
    for _ in range(2):  # the memo must not serve the inf of the first run
        with pytest.raises(NonFiniteError, match=r"r.y is inf at t = 0 s"):
            s.simulate(0, 0.3, 0.1)


@pytest.mark.needs_cc
def test_compiled_engine_checks_every_output_the_python_engines_only_read_ones():
    class HalfBroken(Block):
        def declare(self, eq):
            x = eq.state("x", start=0.0)
            eq.der(x, 1.0)
            eq.output("good", x)
            eq.output("bad", sp.sqrt(0.45 - eq.time))

    s = System()
    s.add(HalfBroken("h"))
    for engine in ("cosim", "monolithic"):
        assert len(s.simulate(0, 1.0, 0.1, record=["h.good"], engine=engine)) == 11
    # unrecorded: checked where the compiled engine evaluates every output (the start, the
    # stop, an output point once per 1000 steps), here at the stop; recorded: at 0.5 s
    with pytest.raises(NonFiniteError, match=r"h.bad is -?nan at t = 1 s") as info:
        s.simulate(0, 1.0, 0.1, record=["h.good"], engine="compiled")
    assert len(info.value.result) == 10  # 0 ... 0.9 s kept
    with pytest.raises(NonFiniteError, match=r"h.bad is -?nan at t = 0.5"):
        s.simulate(0, 1.0, 0.1, record=["h.good", "h.bad"], engine="compiled")
