"""The monolithic engine's fused stages (cosim.fused) against the per-block reference path
(``MonolithicEngine(fused=False)``): bit-identical results, the same failures."""
from __future__ import annotations

import math

import numpy as np
import pytest

import sympy as sp

from blocks.block import Block
from blocks.library import PI
from blocks.rk4 import rk4_step
from cosim.duct.scenarios import duct_cleaning
from cosim.engines import MonolithicEngine
from cosim.fused import fused_stage
from cosim.results import NonFiniteError
from cosim.system import System
from helpers import Blowup, MassSpringDamper


def both(system, *args, **kwargs):
    return [MonolithicEngine(system, fused=f).run(*args, **kwargs) for f in (True, False)]


def both_fail(system, *args, kind=Exception):
    """The errors of the fused and the reference engine's runs (each must raise ``kind``)."""
    errors = []
    for fused in (True, False):
        with pytest.raises(kind) as info:
            MonolithicEngine(system, fused=fused).run(*args)
        errors.append(info.value)
    return errors


def assert_identical(a, b):
    assert a.dtype == b.dtype and len(a) == len(b)
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name]), name  # bit for bit


def test_duct_loop_bit_identical_to_the_reference_path():
    system = duct_cleaning("reproduction")  # Piecewise brush contact, saturating motors
    record = ["platform.X", "platform.p1", "tracker.kappa"] + \
        [f"{c}.{p}" for c, comp in system.components.items() for p in comp.outputs]
    fused, reference = both(system, 0.0, 1.5, 1e-3, 1e-3, record)
    assert_identical(fused, reference)
    engine = MonolithicEngine(system)
    step = engine.whole_step(engine.everything)  # the RK4 step with every block inlined
    assert step is not None and "tanh(" in step.source and "g(" not in step.source
    # a few outputs recorded: the stages skip the unread groups, still bit for bit
    fused, reference = both(system, 0.0, 1.5, 2e-3, 1e-2, ["tracker.error", "motor.tau"])
    assert_identical(fused, reference)


def test_scaled_connections_and_substeps_bit_identical():
    s = System("pi_loop")
    s.add(PI("pi", unit_in="m", unit_out="N", kp=8.0, ki=5.0), substeps=3)
    s.add(MassSpringDamper("msd"), substeps=3)
    s.set_input("pi.u_s", 0.5)
    s.connect("msd.x", "pi.u_m", gain=0.7, offset=0.01)
    s.connect("pi.y", "msd.F", gain=1.3)
    fused, reference = both(s, 0.0, 4.0, 0.01, 0.01, ["msd.x", "msd.v", "pi.y", "msd.pos"])
    assert np.ptp(fused["msd.x"]) > 0.1  # a real transient
    assert_identical(fused, reference)
    engine = MonolithicEngine(s)
    stage = fused_stage(engine, engine.everything)
    assert "0.7 * " in stage.source and "+ 0.01" in stage.source  # the transfer inlined
    step = engine.whole_step(engine.everything)
    assert step.source.count("0.7 * ") == 4 and step.source.count("1.3 * ") == 4  # per stage


def test_the_whole_step_is_the_reference_step_bit_for_bit():
    """One generated RK4 step against rk4_step over the reference rates, from states off
    the trajectory (the brush in each contact case: t over a whole brush period)."""
    system = duct_cleaning("reproduction")
    engine = MonolithicEngine(system)
    p = engine.bound(engine.plan.connected)
    engine.run(0.0, 0.01, 1e-3, 1e-3)
    step = engine.whole_step(p)
    assert step is not None
    X0 = [v for c in engine.blocks for v in c.x]
    rng = np.random.default_rng(3)
    for t in np.linspace(0.0, 8.0, 41):
        X = [v * (1 + 0.1 * rng.standard_normal()) for v in X0]
        assert step(float(t), X, 1e-3) == rk4_step(engine.rates, float(t), X, 1e-3, (p,))


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_a_non_finite_stage_fails_as_the_reference_path():
    system = System("blowup")
    system.add(Blowup("b"))
    errors = both_fail(system, 0, 2, 1e-3, kind=NonFiniteError)
    assert str(errors[0]) == str(errors[1]) and errors[0].time == errors[1].time
    assert_identical(errors[0].result, errors[1].result)


def test_a_run_steps_by_the_generated_macro_step_bit_for_bit():
    """The run's whole macro step (RK4 step, states, output pass; the parameters' part
    computed once per run) is one generated function; one macro step from states off the
    trajectory equals the reference's step and output pass: states and outputs."""
    system = duct_cleaning("reproduction")
    engine = MonolithicEngine(system)
    p = engine.bound(engine.plan.connected)
    engine.run(0.0, 0.01, 1e-3, 1e-3)
    reference = MonolithicEngine(system, fused=False)
    stepped = engine.stepper(p)
    assert stepped.__name__ == "macro" and "tanh(" in stepped.source
    assert "_k0 = " in stepped.source  # what the parameters alone give: computed in bind
    comps = list(system.components.values())
    X0 = [v for c in engine.blocks for v in c.x]
    rng = np.random.default_rng(5)
    assert "if t_end == _t4:" in stepped.source  # the brush at t + h: from the last stage
    for t, end in [(float(t), float(t) + 1e-3) for t in np.linspace(0.0, 8.0, 21)] + \
            [(0.5, math.nextafter(0.5 + 1e-3, 1.0)), (2.25, math.nextafter(2.25 + 1e-3, 0.0))]:
        X = [v * (1 + 0.1 * rng.standard_normal()) for v in X0]
        results = []
        for e, step in ((engine, stepped), (reference, reference.stepper(p))):
            for c in comps:  # the generated code writes y behind evaluate's memo (as a run)
                c.forget()
            e.set_states(X)
            e.reference_outputs(t, p.segments)  # where the output pass before leaves them
            step(t, 1e-3, end)  # t_end = t + h, and (the last two) an ulp off it
            # (not the inputs: one pulled before its source's group in the pass reads the
            # buffer, which the reference's stages wrote and the generated step does not; no
            # output reads such an input, the derivatives pull it again: p.stale)
            results.append(([list(c.x) for c in comps], [list(c.y) for c in comps]))
        assert results[0] == results[1], t


def test_a_step_that_cannot_run_fails_as_the_reference_path():
    """m = 0: a division by zero in the step (or where the macro step computes what the
    parameters alone give): the same error as the reference path."""
    s = System("msd_zero_mass")
    s.add(MassSpringDamper("msd", m=0.0))
    s.set_input("msd.F", 1.0)
    errors = both_fail(s, 0.0, 0.1, 1e-3)
    assert type(errors[0]) is type(errors[1]) and str(errors[0]) == str(errors[1])


class RootDecay(Block):
    """x' = -sqrt(k) x: sqrt(k) reads the parameter alone (computed once per run by the
    macro step's bind); k < 0 makes it raise there."""

    def declare(self, eq):
        k = eq.parameter("k", 4.0, "1/s^2")
        x = eq.state("x", 1, "1", start=1.0)
        eq.der(x, -sp.sqrt(k) * x)
        eq.output("y", x, "1")


def test_a_parameter_the_run_cannot_bind_fails_as_the_reference_path():
    good = System("root_decay")
    good.add(RootDecay("d"))
    engine = MonolithicEngine(good)
    p = engine.bound(engine.plan.connected | {("d", "y")})
    assert "sqrt(_q0_0)" in engine.macro_step(p).source.split("def macro")[0]  # in bind
    fused, reference = both(good, 0.0, 1.0, 1e-2)
    assert_identical(fused, reference)
    z = -2.0 * 1e-2  # RK4 on x' = -2 x: x_n = R(z)^n, R the method's stability polynomial
    assert fused["d.y"][-1] == pytest.approx((1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) ** 100,
                                             rel=1e-12)
    bad = System("root_decay_negative")
    bad.add(RootDecay("d", k=-1.0))
    errors = both_fail(bad, 0.0, 1.0, 1e-2)
    assert type(errors[0]) is type(errors[1]) and str(errors[0]) == str(errors[1])
    # the reference's report: the block whose derivatives raised, the error and the time
    assert str(errors[0]) == "d: ValueError in its derivatives at t = 0 s: math domain error"
    assert errors[0].component == "d" and errors[0].time == 0.0


def test_finite_checks_sum_each_value_once_and_no_constant():
    from cosim.fused import finite_checks
    lines = ["a = x + 1", "if not isfinite(a + b + a + K0 + K0):\n    raise Fallback",
             "if not isfinite(K1):\n    raise Fallback", "if not isfinite(sum(v)): raise Fallback"]
    out, fixed = finite_checks(lines, {"K0", "K1"})
    assert out == ["a = x + 1", "if not isfinite(a + b): raise Fallback",
                   "if not isfinite(sum(v)): raise Fallback"]  # a call: left as it is
    assert fixed == ["K0", "K1"]  # checked once, where the constants are computed


def test_the_macro_step_of_a_run_does_not_fall_back():
    """Over the first brush contact and saturation episode (0.19 s), every macro step is the
    generated one: neither the engine's step nor the reference's output pass runs (a
    generated step that fell back would still give the reference's bits, only slowly)."""
    system = duct_cleaning("reproduction")
    engine = MonolithicEngine(system)
    engine.run(0.0, 0.01, 1e-3, 1e-3)  # the components at 10 ms, as an output pass left them
    p = engine.bound(engine.plan.connected)
    engine.reference_outputs(0.01, p.segments)
    passes = []

    def reference(t, segments):  # noqa: ARG001 - counted, then the reference's own pass
        passes.append(t)
        MonolithicEngine.reference_outputs(engine, t, segments)

    def fell_back(t, h, t_end):
        raise AssertionError(f"the generated macro step fell back at t = {t} s")

    engine.reference_outputs = reference  # before the macro step is made, which keeps it
    macro = engine.macro_step(p).bind(fell_back)
    for tick in range(10, 300):  # t as the clock has it: ticks of 1 ms
        macro(tick / 1000, 1 / 1000, (tick + 1) / 1000)
    assert passes == []
    assert all(np.isfinite(c.x).all() for c in engine.blocks)
