"""The compiled engine's lean inner loop (issue 19, item 3): RK4 stages that evaluate the state
derivatives alone (``sk_derivatives_only``), outputs at the output points only.

References: the whole stage at every RK4 stage and every step (``CompiledEngine(lean=False)``,
the loop as it was), which the lean loop must equal bit for bit; and the hand-written C RK4
of benchmarks case 1 (``benchmarks/c/duct_rk4.c``), which must be the same ODE.
"""
from __future__ import annotations

import re

import numpy as np
import pytest

from blocks.block import Block
from cosim.duct.scenarios import duct_cleaning
from cosim.results import NonFiniteError
from cosim.system import System
from fmu.codegen import FusedModel
from fmu.compiled import CompiledEngine

pytestmark = pytest.mark.needs_cc


@pytest.fixture(scope="module", autouse=True)
def _engine_cache(tmp_path_factory):
    """Compiled engines of this module go to a fresh cache folder."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SKIDSTEER_CACHE", str(tmp_path_factory.mktemp("engine_cache")))
        yield


def assert_bits(a, b):
    assert a.dtype.names == b.dtype.names and len(a) == len(b)
    for name in a.dtype.names:
        assert np.array_equal(a[name].view(np.uint64), b[name].view(np.uint64)), name


def both(system, *args, **kwargs):
    return [CompiledEngine(system, lean=lean).run(*args, **kwargs) for lean in (True, False)]


def test_duct_loop_lean_equals_whole_stages_bit_for_bit():
    system = duct_cleaning("reproduction")
    # every output and state at every step, and the states only at every 7th step (the steps
    # between output points evaluate no output at all)
    assert_bits(*both(system, 0.0, 12.0, 1e-3))
    lean, full = both(system, 0.0, 12.0, 1e-3, 7e-3,
                      record=["platform.position", "motor.tau"])
    assert_bits(lean, full)
    assert len(lean) == 1 + 12000 // 7 + 1  # the stop is an output point


def test_second_system_lean_equals_whole_stages_bit_for_bit():
    # another structure: an observer in the loop, a lagged motor, 3 RK4 substeps per step
    system = duct_cleaning("reproduction", tracker="observer", motor_lag=True, substeps=3)
    assert system.plan().monolithic_substeps == 3
    assert_bits(*both(system, 0.0, 5.0, 2e-3))
    assert_bits(*both(system, 0.0, 5.0, 2e-3, 0.05,
                      record=["platform.z", "observer.load_estimate"]))


def _function(source: str, name: str) -> str:
    return re.search(rf"static void part0_{name}\(.*?\n}}\n", source, re.S)[0]


def test_derivatives_only_is_the_stage_cut_to_the_derivatives():
    source = FusedModel(duct_cleaning("reproduction"), exposed_inputs=[]).sources()["sk_model.c"]
    stage, lean = _function(source, "stage"), _function(source, "derivatives_only")
    assert not re.search(r"\b[YU]\[\d+\] =", lean)  # no stores but DX
    assert len(re.findall(r"\bDX\[\d+\] =", lean)) == len(re.findall(r"\bDX\[\d+\] =", stage)) == 6
    lines = [ln.strip() for ln in lean.splitlines() if ln.strip().startswith("const double")]
    stage_lines = {ln.strip() for ln in stage.splitlines()}
    assert lines and all(ln in stage_lines for ln in lines)  # the stage's own lines
    # the brush force magnitudes (two square roots) feed only outputs: not evaluated
    assert stage.count("sqrt(") == 2 and "sqrt(" not in lean
    assert len(lines) < len([ln for ln in stage.splitlines() if "const double" in ln])


class Pole(Block):
    """q = 1 / (0.55 - t): infinite at t = 0.55 s, the midpoint of the step from 0.5 s."""

    def declare(self, eq):
        x = eq.state("x", 1, "1", start=0.0)
        eq.der(x, 1.0)
        eq.output("q", 1 / (0.55 - eq.time) + 0 * x)
        eq.output("monitor", x)


class Sink(Block):
    """x' = u: the derivative needs its input."""

    def declare(self, eq):
        x = eq.state("x", 1, "1", start=0.0)
        u = eq.input("u", 1, "1")
        eq.der(x, u)
        eq.output("y", x)


def test_non_finite_output_feeding_a_derivative_is_named_at_its_stage():
    s = System("pole")
    s.add(Pole("a"))
    s.add(Sink("b"))
    s.connect("a.q", "b.u")
    errors = []
    for lean in (True, False):
        with pytest.raises(NonFiniteError) as info:
            CompiledEngine(s, lean=lean).run(0.0, 1.0, 0.1, record=["a.monitor", "b.y"])
        errors.append(info.value)
    for err in errors:  # found at the RK4 midpoint stage, not at the end of the step
        assert re.search(r"a\.q is -?inf at t = 0\.55 s", str(err)), str(err)
        assert err.component == "a" and err.time == 0.55
    assert_bits(errors[0].result, errors[1].result)
    assert len(errors[0].result) == 6  # 0 ... 0.5 s


def test_hand_written_rk4_is_the_same_ode():
    from benchmarks import hand_rk4
    _, hand = hand_rk4.run(stop=60.0, step=1e-3, output_every=100, repeats=1)
    system = duct_cleaning("reproduction")
    r = system.simulate(0.0, 60.0, 1e-3, 0.1, engine="compiled",
                        record=["tracker.kappa", "platform.X", "platform.Y", "platform.phi",
                                "platform.p1", "platform.p2"])
    assert hand.shape == (601, 7)
    assert np.max(np.abs(hand[:, 0] - r["time"])) < 1e-12
    states = np.column_stack([r[n] for n in r.dtype.names[1:]])
    assert np.max(np.abs(states[-1])) > 0.1  # a real trajectory
    for k in range(6):
        scale = max(1.0, float(np.max(np.abs(states[:, k]))))
        assert np.max(np.abs(hand[:, k + 1] - states[:, k])) < 1e-12 * scale, k


def test_shared_calls_change_no_bit(monkeypatch):
    """The tracker's model of the platform has the platform's parameter values: its wheel
    tanh calls take the platform's values (sk_same), and the results are those of the C
    generated without sharing, run with whole stages (the loop as it was), bit for bit."""
    from fmu import build, stage
    from fmu.compiled import build_library
    systems = [duct_cleaning("reproduction"),
               duct_cleaning("reproduction", tracker="observer", motor_lag=True)]
    lean = _function(FusedModel(systems[0], exposed_inputs=[]).sources()["sk_model.c"],
                     "derivatives_only")
    assert lean.count("tanh(") == 8 and lean.count("sk_same(") == 12
    shared = [CompiledEngine(s).run(0.0, 6.0, 1e-3) for s in systems]
    monkeypatch.setattr(stage, "_SHARED_CALLS", ())
    monkeypatch.setattr(stage, "_TEMPLATES", {})
    for system, result in zip(systems, shared):
        model = FusedModel(system, exposed_inputs=[])
        assert "sk_same(" not in model.sources()["sk_model.c"]
        reference = CompiledEngine(system, lean=False)
        reference.lib, _ = build_library(model, build.find_compiler())
        assert_bits(result, reference.run(0.0, 6.0, 1e-3))
