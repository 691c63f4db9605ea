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

pytestmark = [pytest.mark.needs_cc, pytest.mark.usefixtures("fresh_engine_cache")]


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


# ---- the stage cut to the recorded outputs at the output points (CompiledModel.stage_cut) ----

BENCHMARK_RECORD = ["platform.position", "platform.heading", "platform.v_body", "motor.tau"]


def test_stage_cut_source_is_the_stage_cut_to_the_recorded_outputs():
    from fmu.stage_cut import STAGE_CUT, stage_cut_source
    source = FusedModel(duct_cleaning("reproduction"), exposed_inputs=[]).sources()["sk_model.c"]
    stage = _function(source, "stage")
    cut = re.search(rf"void {STAGE_CUT}\(.*?\)\n\{{\n.*?\n}}\n", stage_cut_source(source, [29, 33]),
                    re.S)[0]
    assert not re.search(r"\bU\[\d+\] =", cut)
    assert re.findall(r"\bY\[(\d+)\] =", cut) == ["29", "33"]
    assert len(re.findall(r"\bDX\[\d+\] =", cut)) == 6
    stage_lines = {ln.strip() for ln in stage.splitlines()}
    body = [ln.strip() for ln in cut.splitlines() if ln.strip().startswith(("const double",
                                                                            "DX[", "Y["))]
    assert body and all(ln in stage_lines for ln in body)  # the stage's own lines only
    assert "sqrt(" not in cut  # the brush force magnitudes: neither recorded nor needed
    # the motor torques need the derivatives' lines and no more: the cut is those lines
    lean = _function(source, "derivatives_only")
    assert {ln for ln in body if ln.startswith("const")} == \
        {ln.strip() for ln in lean.splitlines() if ln.strip().startswith("const double")}


@pytest.mark.parametrize("every", [1e-3, 7e-3])
def test_cut_outputs_equal_whole_stages_bit_for_bit(every):
    system = duct_cleaning("reproduction")
    engine = CompiledEngine(system)
    names, arrays, indices = engine.record_plan(BENCHMARK_RECORD)
    y = [i for a, i in zip(arrays, indices) if a == 3]
    assert len(y) == 7 and engine.compiled.stage_cut(y) is not None  # the cut is used
    lean, full = both(system, 0.0, 3.0, 1e-3, every, record=BENCHMARK_RECORD)
    assert_bits(lean, full)
    # a record of outputs that feed no derivative (the tracking error, the brush's contact
    # case, a traction monitor) and one state; the steps landing on the brush's switches
    record = ["tracker.error", "brush.contact_case", "platform.traction_use", "platform.X"]
    lean, full = [CompiledEngine(system, lean=lean, events="land").run(
        0.0, 3.0, 1e-3, every, record=record) for lean in (True, False)]
    assert_bits(lean, full)


def test_derivative_time_functions_are_the_time_functions_cut_to_the_derivatives():
    """sk_derivative_time_functions (the lean RK4 stages' time functions): the lines of
    sk_time_functions that the TF elements sk_derivatives_only reads need, stores of exactly
    those; the brush's contact geometry and force magnitudes, which feed outputs alone, are
    left out."""
    source = FusedModel(duct_cleaning("reproduction"), exposed_inputs=[]).sources()["sk_model.c"]
    full, lean = _function(source, "time_functions"), _function(source, "derivative_time_functions")
    read = set(re.findall(r"\bTF\[\d+\]", _function(source, "derivatives_only")))
    stored = re.findall(r"^    (TF\[\d+\]) = ", lean, re.M)
    assert read and sorted(stored) == sorted(read)  # each once, all that the derivatives read
    assert set(re.findall(r"^    (TF\[\d+\]) = ", full, re.M)) > read  # outputs read others
    definitions = dict(re.findall(r"^    const double (\w+) = (.*);$", full, re.M))
    # the time functions' own lines; those one branch alone needs are assigned in it
    sunk = re.findall(r"^    double (\w+); /\* assigned in the branch", lean, re.M)
    assert sunk and all(f"{n} = {definitions[n]}" in lean for n in sunk)
    body = re.findall(r"^    const double (\w+) = (.*);$", lean, re.M)
    for name, value in body:
        for n in sunk:
            value = value.replace(f"{n} = {definitions[n]}, ", "")
        assert definitions[name] == value, name
    assert len(body) + len(sunk) < len(definitions)
    assert lean.count("/") < full.count("/")  # fewer divisions
    # the brush's contact angle: sin and cos of it only in the contact case that needs them
    angle = re.search(r"^    const double c\d+ = .*sk_sin.*$", lean, re.M)[0]
    assert lean.count("sk_sin(") == angle.count("sk_sin(") == 1 and \
        angle.index("sk_sin(") > angle.index(" : ")


def test_values_assigned_in_their_branch_change_no_bit(monkeypatch):
    """The time functions that one branch alone needs are assigned in it (the brush's contact
    angle, the whole stage's contact geometry): the results are those of the C generated
    without, run with whole stages (the loop as it was), bit for bit."""
    from fmu import build, stage
    from fmu.compiled import build_library
    systems = [duct_cleaning("reproduction"),
               duct_cleaning("reproduction", tracker="observer", motor_lag=True)]
    sunk = [CompiledEngine(s).run(0.0, 6.0, 1e-3, record=r) for s in systems
            for r in (None, BENCHMARK_RECORD)]
    monkeypatch.setattr(stage, "_branch_homes", lambda *args: {})
    monkeypatch.setattr(stage, "_TEMPLATES", {})
    for k, system in enumerate(systems):
        model = FusedModel(system, exposed_inputs=[])
        assert "assigned in the branch" not in model.sources()["sk_model.c"]
        reference = CompiledEngine(system, lean=False)
        reference.lib, _ = build_library(model, build.find_compiler())
        for j, record in enumerate((None, BENCHMARK_RECORD)):
            assert_bits(sunk[2 * k + j], reference.run(0.0, 6.0, 1e-3, record=record))


@pytest.mark.parametrize("every", [1e-3, 7e-3])
def test_cut_reading_other_time_functions_bit_for_bit(every):
    """A record of outputs that read time functions the derivatives do not (the brush's
    contact case, the tracking error): the cut says so (all_tf) and the runtime evaluates
    them all for it; fixed steps (no landing, whose located pieces evaluate whole stages)."""
    system = duct_cleaning("reproduction")
    record = ["brush.contact_case", "tracker.error", "platform.X"]
    engine = CompiledEngine(system)
    cut = engine.stage_cut(*engine.record_plan(record)[1:])
    assert cut is not None and cut[1] == 1
    assert engine.stage_cut(*engine.record_plan(BENCHMARK_RECORD)[1:])[1] == 0
    lean, full = both(system, 0.0, 3.0, 1e-3, every, record=record)
    assert_bits(lean, full)
    assert len(np.unique(lean["brush.contact_case"])) > 1  # the case changes in the run


def test_cut_outputs_second_system_bit_for_bit():
    system = duct_cleaning("reproduction", tracker="observer", motor_lag=True, substeps=3)
    assert_bits(*both(system, 0.0, 3.0, 2e-3, record=["platform.z", "observer.load_estimate"]))


def test_record_of_everything_takes_the_whole_stage():
    system = duct_cleaning("reproduction")
    engine = CompiledEngine(system)
    names, arrays, indices = engine.record_plan(None)
    assert len({i for a, i in zip(arrays, indices) if a == 3}) == engine.compiled.NY
    assert engine.stage_cut(arrays, indices) is None
    some = engine.record_plan(BENCHMARK_RECORD)[1:]
    assert engine.stage_cut(*some) is not None
    # the whole stage also for the reference loop and for DOPRI5 (its outputs come after
    # its last stage, which is the derivatives' own)
    assert CompiledEngine(system, lean=False).stage_cut(*some) is None
    assert CompiledEngine(system, solver="dopri5").stage_cut(*some) is None
    assert_bits(*both(system, 0.0, 0.5, 1e-3))


class Root(Block):
    """r = sqrt(t0 - t): NaN after t0 [s]; it feeds nothing."""

    def declare(self, eq):
        import sympy as sp
        t0 = eq.parameter("t0", 0.55, "s")
        x = eq.state("x", 1, "1", start=0.0)
        eq.der(x, 1.0)
        eq.output("r", sp.sqrt(t0 - eq.time) + 0 * x)
        eq.output("position", x)


def _root_system(t0):
    s = System("root")
    s.add(Root("a", t0=t0))
    return s


def test_non_finite_recorded_output_is_named_at_the_output_point():
    errors = []
    for lean in (True, False):
        with pytest.raises(NonFiniteError) as info:
            CompiledEngine(_root_system(0.55), lean=lean).run(0.0, 1.0, 0.1,
                                                              record=["a.r"])
        errors.append(info.value)
    for err in errors:  # the whole stage names it; 0.6 s: the first stage after 0.55 s
        assert re.search(r"a\.r is -?nan at t = 0\.6 s", str(err)), str(err)
        assert err.component == "a"
    assert_bits(errors[0].result, errors[1].result)
    assert len(errors[0].result) == 6  # 0 ... 0.5 s


def test_non_finite_output_neither_recorded_nor_feeding_is_found_by_the_whole_stage():
    # output every step, the state alone recorded: the whole stage runs at the first output
    # point 1000 steps after the start (t = 1 s), which finds the NaN of 0.5005 s on
    with pytest.raises(NonFiniteError) as info:
        CompiledEngine(_root_system(0.5005)).run(0.0, 3.0, 1e-3, record=["a.position"])
    assert re.search(r"a\.r is -?nan at t = 1 s", str(info.value)), str(info.value)
    assert len(info.value.result) == 1000  # 0 ... 0.999 s kept
    # a run shorter than that: found at the stop
    with pytest.raises(NonFiniteError) as info:
        CompiledEngine(_root_system(0.5005)).run(0.0, 0.8, 1e-3, record=["a.position"])
    assert re.search(r"a\.r is -?nan at t = 0\.8 s", str(info.value)), str(info.value)


def test_c_loop_limit_runs_the_engines_code_bit_for_bit():
    """benchmarks case 1b's C loop (c/loop_driver.c over the generated C and the stage cut)
    records what the engine records."""
    from benchmarks.c_loop import run_c_loop
    system = duct_cleaning("reproduction")
    _, data = run_c_loop(system, BENCHMARK_RECORD, 0.0, 2.0, 1e-3, 1e-3, repeats=1)
    result = CompiledEngine(system).run(0.0, 2.0, 1e-3, record=BENCHMARK_RECORD)
    engine = np.column_stack([result[n] for n in result.dtype.names[1:]])
    assert data.shape == engine.shape == (2001, 7)
    assert np.array_equal(data.view(np.uint64), engine.view(np.uint64))


def test_cut_of_several_connected_parts_bit_for_bit():
    """Three unconnected copies of the loop (three parts, each its own block in the cut),
    the second with other gains; outputs of the first two recorded, none of the third's
    (its block: the derivatives alone)."""
    from benchmarks.growth import fleet
    system = fleet(3)
    system.set_parameters("tracker_1", kp=60.0, kv=30.0)
    record = ["motor_0.tau", "tracker_0.error", "platform_1.position", "brush_1.L"]
    lean, full = both(system, 0.0, 1.0, 1e-3, record=record)
    assert_bits(lean, full)
    assert np.max(np.abs(lean["platform_1.position[1]"])) > 0.01


def test_stage_cut_source_refuses_a_text_it_does_not_know():
    from fmu.stage_cut import stage_cut_source
    source = FusedModel(duct_cleaning("reproduction"), exposed_inputs=[]).sources()["sk_model.c"]
    stage = _function(source, "stage")
    changed = source.replace(stage, stage.replace("    DX[0] = ", "    if (t > 0) DX[0] = "))
    with pytest.raises(ValueError, match="part0_stage has a line"):
        stage_cut_source(changed, [29])
    with pytest.raises(ValueError, match="not as stage_source writes them"):
        stage_cut_source(source.replace("static void part0_stage(", "static void p0_stage("),
                         [29])
