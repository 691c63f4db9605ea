"""The co-simulation engine's generated Gauss-Seidel macro step (cosim.fused.fused_macro_step)
against its per-block reference path (``CosimEngine(fused=False)``): bit-identical results,
the same failures with the same partial results."""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import fmu
from blocks.block import Block
from blocks.library import PI, Integrator
from cosim.duct.scenarios import duct_cleaning
from cosim.engines import CosimEngine, LoopConvergenceError
from cosim.results import NonFiniteError, SimulationError
from cosim.system import System
from helpers import Blowup, MassSpringDamper


def both(system, *args, options=None, **kwargs):
    """(generated path, reference path) results of one run (``options``: of the engines), the
    generated one checked to run its macro step."""
    fast = CosimEngine(system, **(options or {}))
    assert fast.stepper(fast.everything) is fast.macro_step(fast.everything) is not None
    return [fast.run(*args, **kwargs),
            CosimEngine(system, fused=False, **(options or {})).run(*args, **kwargs)]


def failures(system, error, *args, options=None, **kwargs):
    """The errors of the generated and the reference path's runs, which must both raise."""
    found = []
    for fused in (True, False):
        with pytest.raises(error) as info:
            CosimEngine(system, fused=fused, **(options or {})).run(*args, **kwargs)
        found.append(info.value)
    return found


def pi_loop():
    """A PI controller on a mass-spring-damper, in feedback."""
    s = System("pi_loop")
    s.add(PI("pi", unit_in="m", unit_out="N", kp=8.0, ki=5.0))
    s.add(MassSpringDamper("msd"))
    s.set_input("pi.u_s", 0.5)
    s.connect("msd.x", "pi.u_m")
    s.connect("pi.y", "msd.F")
    return s


def assert_identical(a, b):
    assert a.dtype == b.dtype and len(a) == len(b)
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name]), name  # bit for bit


def assert_same_failure(errors):
    fast, reference = errors
    assert str(fast) == str(reference)
    assert fast.time == reference.time and fast.component == reference.component
    assert_identical(fast.result, reference.result)


def test_duct_loop_bit_identical_to_the_reference_path():
    system = duct_cleaning("reproduction")  # Piecewise brush contact, saturating motors
    fast, reference = both(system, 0.0, 1.5, 1e-3, 1e-3,
                           ["platform.position", "platform.heading", "platform.v_body",
                            "motor.tau", "platform.X"])
    assert np.ptp(fast["platform.position[1]"]) > 0.01  # the platform moves
    assert_identical(fast, reference)
    fast, reference = both(system, 0.0, 0.5, 2e-3, 1e-2)  # every output, every 5th step
    assert_identical(fast, reference)


@pytest.mark.slow
def test_duct_loop_bit_identical_over_30_s():
    """Over the brush's contact changes of 30 s."""
    system = duct_cleaning("reproduction")
    fast, reference = both(system, 0.0, 30.0, 1e-3, 1e-3,
                           ["platform.position", "platform.heading", "motor.tau",
                            "brush.contact_case"])
    assert len(np.unique(fast["brush.contact_case"])) > 1  # the contact changes
    assert_identical(fast, reference)


def test_scaled_connections_substeps_and_a_second_run_bit_identical():
    s = System("pi_loop")
    s.add(PI("pi", unit_in="m", unit_out="N", kp=8.0, ki=5.0), substeps=3)
    s.add(MassSpringDamper("msd"), substeps=2)
    s.set_input("pi.u_s", 0.5)
    s.connect("msd.x", "pi.u_m", gain=0.7, offset=0.01)
    s.connect("pi.y", "msd.F", gain=1.3)
    record = ["msd.x", "msd.v", "pi.y", "msd.pos"]
    engine = CosimEngine(s)
    fast = engine.run(0.0, 4.0, 0.01, 0.01, record)
    reference = CosimEngine(s, fused=False).run(0.0, 4.0, 0.01, 0.01, record)
    assert np.ptp(fast["msd.x"]) > 0.1  # a real transient
    assert_identical(fast, reference)
    macro = engine.macro_step(engine.everything)
    assert "0.7 * " in macro.source and "+ 0.01" in macro.source  # the transfer inlined
    assert "h / 3" in macro.source and "t + 2 * " in macro.source  # the PI's 3 substeps
    s["msd"].set_parameters(k=9.0)  # a second run of the same engine, new parameters
    assert_identical(engine.run(0.0, 4.0, 0.01, 0.01, record),
                     CosimEngine(s, fused=False).run(0.0, 4.0, 0.01, 0.01, record))


def test_jacobi_and_fused_false_take_the_reference_path():
    s = pi_loop()
    for options in ({"order": "jacobi"}, {"fused": False}):
        engine = CosimEngine(s, **options)
        engine.run(0.0, 0.1, 0.01)
        assert engine.macro_step(engine.everything) is None


def test_an_algebraic_loop_is_iterated_by_the_reference_inside_the_macro_step():
    class Half(Block):
        def declare(self, eq):
            u = eq.input("u")
            eq.output("y", 0.5 * u + 1.0)

    class Growing(Block):  # with Half in the loop: a contraction while 0.5 t < 1
        def declare(self, eq):
            u = eq.input("u")
            eq.output("y", eq.time * u + 1.0)

    def system(first=Half):
        s = System("loop")
        s.add(first("a"))
        s.add(Half("b"))
        s.add(Integrator("i"))
        s.connect("a.y", "b.u")
        s.connect("b.y", "a.u")
        s.connect("a.y", "i.u")
        return s

    def run(fused, first=Half, stop=1.0):
        engine = CosimEngine(system(first), algebraic_loops="iterate", fused=fused)
        assert (engine.macro_step(engine.everything) is not None) == fused
        return engine.run(0.0, stop, 0.1, record=["a.y", "i.y"])

    fast, reference = run(True), run(False)
    assert fast["a.y"][-1] == pytest.approx(2.0)  # a = 0.5 (0.5 a + 1) + 1
    assert_identical(fast, reference)
    errors = []
    for fused in (True, False):
        with pytest.raises(LoopConvergenceError, match="did not converge") as info:
            run(fused, Growing, 3.0)
        errors.append(info.value)
    assert 1.5 < errors[0].time < 3.0  # in a macro step, not at the start
    assert_same_failure(errors)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_a_non_finite_state_fails_as_on_the_reference_path():
    s = System("blowup")
    s.add(Blowup("b"))
    s.add(Integrator("i"))
    s.connect("b.y", "i.u")
    errors = failures(s, NonFiniteError, 0.0, 2.0, 1e-2)
    assert "b: state x is" in str(errors[0])
    assert_same_failure(errors)
    assert 0.9 < errors[0].result["time"][-1] < 2.0  # the steps before it kept


def test_a_raising_or_non_finite_output_fails_as_on_the_reference_path():
    class SqrtOfTime(Block):  # math.sqrt of a negative number raises from t = 0.6 s
        def declare(self, eq):
            x = eq.state("x", start=0.0)
            eq.der(x, 1.0)
            eq.output("y", sp.sqrt(0.5 - eq.time) + x)

    class Reciprocal(Block):  # 1 / (u - 0.3): inf where the integrator's output is 0.3
        def declare(self, eq):
            u = eq.input("u")
            eq.output("y", 1 / (u - 0.3))

    s = System("raising")
    s.add(SqrtOfTime("q"))
    errors = failures(s, SimulationError, 0.0, 1.0, 0.1)
    assert str(errors[0]).startswith("q: ValueError evaluating y at t = 0.6 s")
    assert_same_failure(errors)
    assert len(errors[0].result) == 6

    s = System("reciprocal")
    s.add(Integrator("i"))
    s.add(Reciprocal("r"))
    s.set_input("i.u", 1.0)
    s.connect("i.y", "r.u")
    errors = failures(s, NonFiniteError, 0.0, 1.0, 0.05, record=["r.y", "i.y"])
    assert str(errors[0]).startswith("r.y is inf at t = 0.3 s (inputs: u=0.3)")
    assert_same_failure(errors)


@pytest.mark.needs_cc
def test_native_blocks_and_an_fmu_bit_identical(test_fmus):
    def system():
        s = System("pi_fmu")
        s.add(PI("pi", unit_in="m", unit_out="N", kp=8.0, ki=5.0), substeps=2)
        s.add(fmu.load(test_fmus["msd2"], name="msd"))
        s.set_input("pi.u_s", 0.5)
        s.connect("msd.x", "pi.u_m", gain=0.9)
        s.connect("pi.y", "msd.F")
        return s

    record = ["msd.x", "msd.v", "pi.y"]
    fast_engine = CosimEngine(system())
    fast = fast_engine.run(0.0, 3.0, 0.01, 0.01, record)
    reference = CosimEngine(system(), fused=False).run(0.0, 3.0, 0.01, 0.01, record)
    assert np.ptp(fast["msd.x"]) > 0.1
    assert_identical(fast, reference)
    source = fast_engine.macro_step(fast_engine.everything).source
    assert "\n        pull(c1); step(c1, t, h)\n" in source  # the FMU: reference operations
    assert "\n            _u1 = 0.9 * y1[0] + 0.0\n            u0[1] = _u1" in source


def test_recorded_slices_and_probes_land_in_their_columns():
    s = pi_loop()
    # outputs x, v of msd are consecutive (one slice), the states between and after them
    r = s.simulate(0.0, 1.0, 0.01, record=["msd.x", "msd.vel", "msd.v", "pi.y", "msd.pos"])
    assert r.dtype.names == ("time", "msd.x", "msd.vel", "msd.v", "pi.y", "msd.pos")
    assert np.ptp(r["msd.x"]) > 0.01 and np.ptp(r["msd.v"]) > 0.01
    assert np.array_equal(r["msd.x"], r["msd.pos"]) and np.array_equal(r["msd.v"], r["msd.vel"])
    assert np.array_equal(r["time"], np.arange(101) / 100)


def test_a_block_reading_its_own_refreshed_output_bit_identical():
    """x' = u + 1 with u = -x through its own output (a connection back into itself), held
    over each step: x_n = 1 - (1 - h)^n exactly; i's refresh at t + h feeds j and, in the
    output pass, its own input."""
    class Lag(Block):
        def declare(self, eq):
            x = eq.state("x", start=0.0)
            u = eq.input("u")
            eq.der(x, u + 1.0)
            eq.output("y", x)
            eq.output("uy", u + x)  # reads its input: computed again when u changes

    s = System("self")
    s.add(Lag("i"))
    s.add(Integrator("j"))
    s.connect("i.y", "i.u", gain=-1.0)
    s.connect("i.uy", "j.u")
    fast, reference = both(s, 0.0, 2.0, 0.1, record=["i.y", "i.uy", "j.y"])
    assert fast["i.y"] == pytest.approx(1.0 - 0.9 ** np.arange(21), rel=1e-12, abs=1e-15)
    assert fast["i.uy"][-1] == 0.0  # u = -y in the output pass too
    assert_identical(fast, reference)


def test_inputs_pulled_in_the_output_pass_as_on_the_reference_path():
    """A block whose state-only output feeds itself and a later block: its refresh rewrites
    what its own input reads, so the output pass pulls it again (the inputs left after the
    run are the reference path's)."""
    class Leak(Block):
        def declare(self, eq):
            x = eq.state("x", start=1.0)
            u = eq.input("u")
            eq.der(x, u)
            eq.output("y", x)

    def run(fused):
        s = System("leak")
        s.add(Leak("i"))
        s.add(Integrator("j"))
        s.connect("i.y", "i.u", gain=-0.5)
        s.connect("i.y", "j.u")
        return s, CosimEngine(s, fused=fused).run(0.0, 1.0, 0.1, record=["i.y", "j.y"])

    (fast_system, fast), (reference_system, reference) = run(True), run(False)
    assert_identical(fast, reference)
    assert fast_system["i"].u == reference_system["i"].u == [-0.5 * fast["i.y"][-1]]


@pytest.mark.needs_cc
@pytest.mark.parametrize("fault", ["nan", "error"])
def test_a_failing_fmu_between_native_blocks_fails_as_on_the_reference_path(test_fmus, fault):
    """The fault FMU (x' = u, y = 2 u) returns NaN or fmi2Error from its doStep at t = 0.5 s,
    fed by a native block and feeding one: the same error, time and partial result."""
    def system():
        s = System("faulty")
        s.add(Integrator("a"))
        s.add(fmu.load(test_fmus[f"fault_{fault}2"], name="f"))
        s.add(Integrator("b"))
        s.set_input("a.u", 1.0)
        s.connect("a.y", "f.u")
        s.connect("f.x", "b.u")
        return s

    errors = []
    for fused in (True, False):
        engine = CosimEngine(system(), fused=fused)
        assert (engine.macro_step(engine.everything) is not None) == fused
        with pytest.raises(SimulationError) as info:
            engine.run(0.0, 1.0, 0.1, record=["a.y", "f.x", "b.y"])
        errors.append(info.value)
    assert "f" in str(errors[0]) and 0.4 <= errors[0].time <= 0.6
    assert_same_failure(errors)


def test_a_second_run_of_the_same_system_repeats_the_first_bit_for_bit():
    """An iterated algebraic loop stops within its tolerance, so where it starts matters: every
    run starts from zero outputs, not from those the previous run left."""
    class Half(Block):
        def declare(self, eq):
            u = eq.input("u")
            eq.output("y", 0.5 * u + 1.0)

    s = System("loop")
    s.add(Half("a"))
    s.add(Half("b"))
    s.add(Integrator("i"))
    s.connect("a.y", "b.u")
    s.connect("b.y", "a.u")
    s.connect("a.y", "i.u")
    for fused in (True, False):
        engine = CosimEngine(s, algebraic_loops="iterate", fused=fused)
        first = engine.run(0.0, 0.5, 0.1, record=["a.y", "i.y"])
        second = engine.run(0.0, 0.5, 0.1, record=["a.y", "i.y"])
        assert_identical(first, second)


def test_a_parameter_expression_that_raises_runs_the_reference_path():
    """What the macro step computes of the parameters alone is computed once per run; a
    division by zero there leaves the run to the reference path, which reports it."""
    class Ratio(Block):
        def declare(self, eq):
            a = eq.parameter("a", 2.0)
            b = eq.parameter("b", 1.0)
            x = eq.state("x", 1, "1", start=1.0)
            eq.der(x, -x / (a - b) - x ** 2 / (a - b))
            eq.output("y", x / (a - b), "1")

    s = System("ratio")
    s.add(Ratio("r"))
    s.add(Integrator("i"))
    s.connect("r.y", "i.u")
    engine = CosimEngine(s)
    fast, reference = both(s, 0.0, 0.5, 0.01, record=["r.y", "i.y"])
    assert_identical(fast, reference)
    assert "_k" in engine.macro_step(engine.everything).source  # 1 / (a - b) moved out
    s["r"].set_parameters(a=1.0)
    with pytest.raises(ZeroDivisionError):
        engine.macro_step(engine.everything).bind()
    errors = failures(s, NonFiniteError, 0.0, 0.5, 0.01)
    assert_same_failure(errors)
