"""State events (issue 19, item 2): the switching functions of the blocks' Piecewise conditions
(saturations, ``select``) as event indicators, located by the compiled engine's landing mode
(``events='land'``) and by exported co-simulation FMUs exported with it.

Reference: a saturated linear loop whose event instant is known exactly. x' = u,
u = sat(1 - x, -L, L), x(0) = 0: x = L t until 1 - x = L at t* = (1 - L) / L, then
x = 1 - L e^-(t - t*). With the steps landing on t* RK4 is fourth order (h / 2 -> error / 16);
without, a step straddling the kink of u costs an order. The duct loop (brush switches and
motor-saturation episodes) against two independent references that agree to 2e-13 m.
"""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from blocks.block import Block
from blocks.symbolic import saturate, select, switching_functions
from cosim.duct.scenarios import duct_cleaning
from cosim.system import System

pytestmark = [pytest.mark.needs_cc, pytest.mark.usefixtures("fresh_engine_cache")]

L = 0.3
T_STAR = (1 - L) / L  # 2.333... s: off every step grid below


class Plant(Block):
    """x' = u."""

    def declare(self, eq):
        x = eq.state("x", 1, "1", start=0.0)
        u = eq.input("u", 1, "1", start=0.0)
        eq.der(x, u)
        eq.output("y", x)


class Limiter(Block):
    """u = sat(1 - e, -L, L): no state; its switching depends on its input only."""

    def declare(self, eq):
        e = eq.input("e", 1, "1", start=0.0)
        eq.output("u", [saturate(1 - e, -L, L)])


def saturated_loop() -> System:
    s = System("sat")
    s.add(Plant("p"))
    s.add(Limiter("c"))
    s.connect("p.y", "c.e")
    s.connect("c.u", "p.u")
    return s


def exact(t) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    return np.where(t <= T_STAR, L * t, 1 - L * np.exp(-(t - T_STAR)))


def loop_error(h, events) -> float:
    r = saturated_loop().simulate(0.0, 4.0, h, 0.1, ["p.y"], engine="compiled", events=events)
    return float(np.max(np.abs(r["p.y"] - exact(r["time"]))))


def test_switching_functions_of_the_conditions():
    x, t, a = sp.symbols("x t a")
    g = switching_functions([saturate(x, -a, a), select((1, t > a), (0, True))], [t, a])
    # x < -a and x > a: x + a and x - a; t > a depends on time and a parameter only
    assert len(g) == 2 and {sp.expand(e * sp.sign(e.coeff(x))) for e in g} == {x + a, x - a}
    # a condition and its negation give one function
    assert len(switching_functions([select((1, x > a), (2, x <= a))], [a])) == 1


def test_located_saturation_is_fourth_order():
    landed = [loop_error(h, "land") for h in (0.1, 0.05, 0.025)]
    fixed = [loop_error(h, None) for h in (0.1, 0.05, 0.025)]
    for coarse, fine in zip(landed, landed[1:]):
        assert 14 < coarse / fine < 18, landed  # RK4: h / 2 -> error / 16
    assert landed[-1] > 1e-12  # above rounding and the located crossing's width
    for coarse, fine in zip(fixed, fixed[1:]):
        assert coarse / fine < 10, fixed  # a step across the kink: not fourth order
    assert all(f > 10 * g for f, g in zip(fixed, landed)), (fixed, landed)


def test_dopri5_with_located_saturation_is_below_the_tolerance():
    s = saturated_loop()
    errors = {}
    for events in (None, "land"):
        r = s.simulate(0.0, 4.0, 0.1, 0.1, ["p.y"], engine="compiled", events=events,
                       solver={"method": "dopri5", "rtol": 1e-9, "atol": 1e-12})
        errors[events] = float(np.max(np.abs(r["p.y"] - exact(r["time"]))))
    # error control alone steps over the kink at about the tolerance; located, far below it
    assert errors["land"] < 2e-10 and errors[None] > 100 * errors["land"], errors


def test_duct_loop_landing_order_with_located_saturations():
    # the loop's brush switches (time events) and motor saturations (state events) landed:
    # RK4 fourth order again; two independent references (RK4 at 0.125 ms, DOP-RI5 at rtol
    # 1e-12, both landing) agree to rounding
    system = duct_cleaning("reproduction")
    rec = ["platform.X", "platform.Y"]
    dref = system.simulate(0.0, 60.0, 0.02, 0.02, engine="compiled", record=rec,
                           events="land",
                           solver={"method": "dopri5", "rtol": 1e-12, "atol": 1e-14})
    fine = system.simulate(0.0, 60.0, 1.25e-4, 0.02, engine="compiled", record=rec,
                           events="land")
    assert max(np.max(np.abs(fine[n] - dref[n])) for n in rec) < 1e-11

    def err(h, events):
        r = system.simulate(0.0, 60.0, h, 0.02, engine="compiled", record=rec, events=events)
        return max(float(np.max(np.abs(r[n] - dref[n]))) for n in rec)
    coarse, one_ms = err(4e-3, "land"), err(1e-3, "land")
    assert coarse / one_ms > 4 ** 3.3, (coarse, one_ms)  # order above 3.3 over h / 4
    assert one_ms < 1e-8 < err(1e-3, None) / 100  # fixed steps: 3e-6 m at 1 ms


@pytest.mark.parametrize("version", [2, 3])
def test_model_exchange_fmu_exports_the_indicators_for_cvode(tmp_path, version):
    # fmpy's CVode finds the saturation's end from the exported indicators: an event row at
    # t* (an instant off the output grid), the solution within the tolerance of the exact one
    import fmpy
    from fmpy.validation import validate_fmu
    from fmu.export import export
    path = export(saturated_loop(), tmp_path / "sat.fmu", fmi_version=version, step=0.1,
                  stop_time=4.0, model_exchange=True)
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    assert md.numberOfEventIndicators == 2
    names = ["p.y", "c.event_indicator[1]", "c.event_indicator[2]"]
    r = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", solver="CVode", stop_time=4.0,
                          output_interval=0.1, relative_tolerance=1e-10, output=names)
    assert len(r) == 43  # 41 grid rows and the event (fmpy: a row before and after it)
    assert np.min(np.abs(r["time"] - T_STAR)) < 1e-8
    assert np.max(np.abs(r["p.y"] - exact(r["time"]))) < 1e-8
    # the indicators as variables: L - (1 - x) and -L - (1 - x) up to sign, read at each row
    g = np.sort(np.abs(np.column_stack([r[names[1]], r[names[2]]])), axis=1)
    y = r["p.y"]
    assert np.allclose(g, np.sort(np.abs(np.column_stack([1 - y - L, 1 - y + L])), axis=1),
                       rtol=0, atol=1e-14)


def test_co_simulation_only_fmu_declares_no_indicators(tmp_path):
    import fmpy
    from fmu.export import export
    path = export(saturated_loop(), tmp_path / "sat.fmu", step=0.1, binary=False)
    md = fmpy.read_model_description(str(path))
    assert md.numberOfEventIndicators == 0
    assert not [v for v in md.modelVariables if "event_indicator" in v.name]


def test_located_run_does_not_depend_on_lean_stages_or_output_interval():
    # locating evaluates whole stages at the pieces' ends; the states and recorded values are
    # still those of the whole stage at every RK4 stage, and do not depend on the output grid
    from fmu.compiled import CompiledEngine
    system = duct_cleaning("reproduction")
    rec = ["platform.X", "platform.Y", "motor.tau", "tracker.error"]
    lean = CompiledEngine(system, events="land").run(0, 5, 1e-3, record=rec)
    whole = CompiledEngine(system, lean=False, events="land").run(0, 5, 1e-3, record=rec)
    sparse = CompiledEngine(system, events="land").run(0, 5, 1e-3, 0.1, record=rec)
    for n in lean.dtype.names:
        assert np.array_equal(lean[n], whole[n]), n
        assert np.array_equal(lean[n][::100], sparse[n]), n
