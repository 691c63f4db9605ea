"""The monolithic engine's fused stages (cosim.fused) against the per-block reference path
(``MonolithicEngine(fused=False)``): bit-identical results, the same failures."""
from __future__ import annotations

import numpy as np
import pytest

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
    errors = []
    for fused in (True, False):
        with pytest.raises(NonFiniteError) as info:
            MonolithicEngine(system, fused=fused).run(0, 2, 1e-3)
        errors.append(info.value)
    assert str(errors[0]) == str(errors[1]) and errors[0].time == errors[1].time
    assert_identical(errors[0].result, errors[1].result)
