"""The compiled engine (fmu.compiled): generated C run in-process.

References: the Python monolithic engine on the same system (same schedule, same RK4: must
agree to rounding), the exact closed-form tracking-error dynamics of the paper's loop with an
exact model (e''' + ka e'' + kv e' + kp e = 0), RK4's fourth order, and the exact blow-up
x = 1/(1 - t) of x' = x^2.
"""
from __future__ import annotations

import logging
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import sympy as sp

from blocks.block import Block
from blocks.library import Gain
from blocks.platform_model import PAPER_PLATFORM
from blocks.reference import Circle
from cosim.clock import Clock, ClockError
from cosim.engines import MonolithicEngine, make_engine
from cosim.results import NonFiniteError
from cosim.duct.scenarios import duct_cleaning
from cosim.system import System
from fmu import build
from fmu.compiled import CompiledEngine, cache_dir, make_compiled_engine
from helpers import Blowup

pytestmark = [pytest.mark.needs_cc, pytest.mark.usefixtures("fresh_engine_cache")]


def assert_same(result, reference, rtol=1e-9):
    """Every column equal to ``reference`` within rtol of that column's largest magnitude."""
    assert result.dtype.names == reference.dtype.names
    assert len(result) == len(reference)
    for name in reference.dtype.names:
        scale = max(float(np.max(np.abs(reference[name]))), 1e-300)
        err = float(np.max(np.abs(result[name] - reference[name])))
        assert err <= rtol * scale, f"{name}: max difference {err:.3g}, scale {scale:.3g}"


def test_duct_cleaning_equals_monolithic():
    system = duct_cleaning("reproduction")
    record = ["platform.X", "platform.p1", "tracker.kappa"] + \
        [f"{c}.{p}" for c, comp in system.components.items() for p in comp.outputs]
    compiled = system.simulate(0, 2, 1e-3, engine="compiled", record=record)
    reference = system.simulate(0, 2, 1e-3, engine="monolithic", record=record)
    assert_same(compiled, reference)


def test_motor_lag_saturated_paper_preset_equals_monolithic():
    # the paper preset saturates the motors: Piecewise branches switch during the run
    system = duct_cleaning("paper", motor_lag=True)
    compiled = system.simulate(0, 1, 2e-3, output_interval=1e-2, engine="compiled",
                               record=["motor.tau_motor", "motor.at_limit", "tracker.error"])
    reference = system.simulate(0, 1, 2e-3, output_interval=1e-2, engine="monolithic",
                                record=["motor.tau_motor", "motor.at_limit", "tracker.error"])
    assert compiled["motor.at_limit[1]"].max() == 1.0  # the limit was reached
    assert_same(compiled, reference)


def _exact_error(system, times):
    """Closed-form tracking error of the exact-model loop (paper eqs 17-19): per axis
    e''' + ka e'' + kv e' + kp e = 0 from e, e', e'' at t = 0 given by the initial states."""
    P, T, R = (system[n].block for n in ("platform", "tracker", "reference"))
    d = PAPER_PLATFORM["d"]
    phi, p1, p2, kappa = P["phi_start"], P["p1_start"], P["p2_start"], T["kappa_start"]
    c, s = math.cos(phi), math.sin(phi)
    z = np.array([P["X_start"] + d * c, P["Y_start"] + d * s])
    e0 = np.array([R["x0"], R["y0"]]) - z
    e1 = np.array([R["vx"], R["vy"]]) - p1 * np.array([c, s])
    e2 = -(kappa * np.array([c, s]) + p1 * p2 / d * np.array([s, -c]))
    A = np.array([[0, 1, 0], [0, 0, 1], [-T["kp"], -T["kv"], -T["ka"]]])
    return np.array([[(scipy.linalg.expm(A * t) @ [e0[i], e1[i], e2[i]])[0] for i in range(2)]
                     for t in times])


def test_exact_tracking_error_dynamics_and_fourth_order():
    system = duct_cleaning("exact", F_s=0.0)  # no brush load, no saturation, exact model
    errors = []
    for h in (1e-2, 5e-3):
        r = system.simulate(0, 3, h, output_interval=0.1, engine="compiled",
                            record=["tracker.error"])
        exact = _exact_error(system, r["time"])
        assert np.max(np.abs(exact)) > 1e-3  # a real transient, not a trivial zero
        errors.append(max(np.max(np.abs(r[f"tracker.error[{i + 1}]"] - exact[:, i]))
                          for i in range(2)))
    assert errors[1] < 1e-9
    assert 13 < errors[0] / errors[1] < 19  # RK4: halving h divides the error by 16


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # the Python run
def test_nonfinite_state_raises_with_partial_results():
    system = System("blowup")
    system.add(Blowup("b"))
    with pytest.raises(NonFiniteError) as info:
        system.simulate(0, 2, 1e-3, engine="compiled")
    err = info.value
    assert "b.x" in str(err) or "b.y" in str(err)
    assert err.component == "b"
    assert 1.0 < err.time < 1.1  # x = 1/(1 - t) overflows just after t = 1
    r = err.result
    assert len(r) > 900 and r["time"][-1] < err.time
    early = r["time"] < 0.9
    exact = 1 / (1 - r["time"][early])
    assert np.max(np.abs(r["b.y"][early] - exact) / exact) < 1e-6
    with pytest.raises(NonFiniteError) as py_info:  # the Python engine fails the same way
        system.simulate(0, 2, 1e-3, engine="monolithic")
    assert len(py_info.value.result) == len(r)


def test_parameters_change_without_rebuild():
    system = duct_cleaning("reproduction")
    first = CompiledEngine(system)
    system.set_parameters("tracker", kp=60.0, kv=30.0)
    second = CompiledEngine(system)
    assert second.lib is first.lib  # same generated C: one library per process
    compiled = second.run(0, 1, 1e-3, record=["tracker.error"])
    reference = MonolithicEngine(system).run(0, 1, 1e-3, record=["tracker.error"])
    assert_same(compiled, reference)
    default = duct_cleaning("reproduction").simulate(0, 1, 1e-3, engine="compiled",
                                                     record=["tracker.error"])
    assert np.max(np.abs(default["tracker.error[1]"] - compiled["tracker.error[1]"])) > 1e-6


def test_copies_of_a_loop_share_one_stage_code_reindexed():
    from benchmarks.growth import fleet
    from fmu.codegen import FusedModel
    system = fleet(3)  # three unconnected copies of the loop, components suffixed _0.._2
    system.set_parameters("tracker_1", kp=60.0, kv=30.0)  # the copies differ in values only
    system.set_parameters("brush_2", F_s=20.0)
    source = FusedModel(system).sources()["sk_model.c"]
    parts = [source[source.index(f"static void part{n}_stage("):] for n in range(3)]
    bodies = [p[p.index("{"):p.index("\n}\n")] for p in parts]
    assert bodies[0] != bodies[1]  # the same code at other indices
    assert len({re.sub(r"\[\d+\]", "[]", b) for b in bodies}) == 1
    record = [f"{c}_{i}.{v}" for i in range(3)
              for c, v in (("platform", "position"), ("motor", "tau"), ("tracker", "error"))]
    compiled = system.simulate(0, 0.5, 1e-3, engine="compiled", record=record)
    assert_same(compiled, system.simulate(0, 0.5, 1e-3, engine="monolithic", record=record))
    assert np.max(np.abs(compiled["tracker_0.error[1]"] - compiled["tracker_1.error[1]"])) > 1e-6


def test_cache_on_disk_keyed_by_sources():
    system = duct_cleaning("reproduction")
    CompiledEngine(system)
    folders = list(cache_dir().iterdir())
    assert folders and all((f / "sk_model.c").exists() for f in folders)
    CompiledEngine(duct_cleaning("reproduction", F_s=20.0))  # other values, same C
    assert len(list(cache_dir().iterdir())) == len(folders)
    CompiledEngine(duct_cleaning("reproduction", reference=Circle("reference")))  # other C
    assert len(list(cache_dir().iterdir())) == len(folders) + 1


def test_substeps_and_fixed_inputs_equal_monolithic():
    system = System("gained")
    system.add(Blowup("b", x_start=0.5))
    system.add(Gain("g", k=3.0))
    system.add(Gain("h", k=-1.5))
    system.connect("b.y", "g.u", gain=2.0, offset=0.25)
    system.set_input("h.u", 4.0)
    kwargs = dict(record=["g.y", "h.y", "b.x"])
    compiled = make_engine(system, "compiled", substeps=4).run(0, 1, 1e-2, **kwargs)
    reference = make_engine(system, "monolithic", substeps=4).run(0, 1, 1e-2, **kwargs)
    assert_same(compiled, reference)
    assert np.allclose(compiled["h.y"], -6.0)
    exact = 0.5 / (1 - 0.5 * compiled["time"])
    assert np.allclose(compiled["g.y"], 3.0 * (2.0 * exact + 0.25), rtol=1e-8)


def test_record_errors_and_names():
    system = duct_cleaning("reproduction")
    r = system.simulate(0, 0.01, 1e-3, engine="compiled",
                        record=["platform.position[2]", "platform.phi", "motor.tau"])
    assert r.dtype.names == ("time", "platform.position[2]", "platform.phi", "motor.tau[1]",
                             "motor.tau[2]")
    with pytest.raises(KeyError, match="platform has no output or state 'nothing'"):
        system.simulate(0, 0.01, 1e-3, engine="compiled", record=["platform.nothing"])


def test_algebraic_loop_iteration_is_refused():
    system = System("loop")
    system.add(Gain("a", k=0.5))
    system.add(Gain("b", k=0.5))
    system.connect("a.y", "b.u")
    system.connect("b.y", "a.u")
    with pytest.raises(ValueError, match="does not iterate algebraic loops"):
        system.simulate(0, 1, 0.1, engine="compiled", algebraic_loops="iterate")


def test_without_compiler_falls_back_to_monolithic(monkeypatch, caplog):
    monkeypatch.setenv("CC", os.path.join(os.sep, "nonexistent", "cc"))
    system = duct_cleaning("reproduction")
    with caplog.at_level(logging.WARNING, logger="fmu.compiled"):
        engine = make_compiled_engine(system)
    assert type(engine) is MonolithicEngine
    assert "no C compiler found" in caplog.text and "falls back" in caplog.text


def test_generated_c_comes_from_the_symbolic_equations():
    from fmu.codegen import FusedModel
    system = System("one")

    class Sat(Block):
        def declare(self, eq):
            u = eq.input("u", 1, "1")
            eq.output("y", sp.Piecewise((-1, u < -1), (1, u > 1), (u, True)), "1")

    system.add(Sat("s"))
    source = FusedModel(system).sources()["sk_model.c"]
    assert "?" in source and ":" in source  # Piecewise became a conditional expression
    assert "y0 = ((U[0] < -1.0) ? (-1.0)" in source and "void sk_stage(" in source
    assert "c0_jac" in source  # the block's output Jacobians, for directional derivatives


class Ramp(Block):
    """x' = 1, y = x: x is the time integrated over the run."""

    def declare(self, eq):
        x = eq.state("x", 1, "s", start=0.0)
        eq.der(x, sp.Integer(1))
        eq.output("y", x, "s")


@pytest.mark.parametrize("step, stop, n", [(1 / 600, 60.0, 36000), (1 / 60, 60.0, 3600),
                                           (1 / 3000, 60.0, 180000), (2e-3 / 3, 60.0, 90000),
                                           (0.1 + 0.2, 1000.0, 3334)])
def test_long_decimal_steps_run_to_the_stop_time(step, stop, n):
    # 1/600 is the decimal 0.0016666666666666668: ticks of 4e-19 s, 1.5e20 of them in 60 s
    # (more than 64 bits); every time the C loop reports is the Python clock's, bit for bit
    system = System("ramp")
    system.add(Ramp("r"))
    r = system.simulate(0, stop, step, engine="compiled")
    clock = Clock(0, stop, step)
    assert len(r) == n + 1
    assert r["time"].tolist() == [0.0] + [clock.time(t + h) for t, h in clock.macro_steps()]
    assert r["time"][-1] == stop
    assert abs(r["r.y"][-1] - stop) < 1e-9 * stop
    every = system.simulate(0, stop, step, output_interval=10 * step, engine="compiled")
    assert len(every) == n // 10 + 1 + (1 if n % 10 else 0) and every["time"][-1] == stop
    assert every["time"].tolist() == r["time"][::10].tolist() + ([stop] if n % 10 else [])


def test_ticks_beyond_128_bits_are_refused_before_the_run():
    system = System("ramp")
    system.add(Ramp("r"))
    engine = CompiledEngine(system)
    with pytest.raises(ClockError, match="128-bit ticks.*denominator D"):
        engine.run(0, 3e-38, 1e-38)  # ticks of 1e-38 s: D = 1e38 > 2**126
    assert len(system.simulate(0, 3e-38, 1e-38, engine="monolithic")) == 4  # Python's ints


@pytest.mark.parametrize("bad", [0, -3, 2.7, True, "2"])
def test_substeps_must_be_a_positive_integer(bad):
    system = System("ramp")
    with pytest.raises(ValueError, match=f"r: substeps must be a positive integer, got {bad!r}"):
        system.add(Ramp("r"), substeps=bad)
    system.add(Ramp("r"))
    for engine in ("monolithic", "compiled"):
        with pytest.raises(ValueError, match=f"ramp \\({engine} engine\\): substeps must be a "
                                             f"positive integer, got {bad!r}"):
            make_engine(system, engine, substeps=bad)
    assert make_engine(system, "compiled", substeps=np.int64(3)).substeps == 3


# -- the on-disk cache of compiled engines -------------------------------------------------------
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: a fresh process running y' = RATE for 1 s in system NAME with the compiled engine (argv:
#: NAME RATE [GO: wait for this file first, so that several processes build at once)
ENGINE_SCRIPT = """
import logging, os, sys, time
import sympy as sp
from blocks.block import Block
from cosim.system import System
import fmu  # registers engine='compiled' (an installed project finds it by its entry point)
logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

class Rate(Block):
    def declare(self, eq):
        x = eq.state("x", 1, "1", start=0.0)
        eq.der(x, sp.Integer(int(sys.argv[2])))
        eq.output("y", x, "1")

s = System(sys.argv[1])
s.add(Rate("r"))
while len(sys.argv) > 3 and not os.path.exists(sys.argv[3]):
    time.sleep(0.01)
print("y(1) =", s.simulate(0, 1, 0.25, engine="compiled")["r.y"][-1])
"""


def _engine_process(cache, name, rate, go=None):
    env = dict(os.environ, SKIDSTEER_CACHE=str(cache), PYTHONPATH=ROOT)
    return subprocess.Popen([sys.executable, "-c", ENGINE_SCRIPT, name, str(rate),
                             *([str(go)] if go else [])], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _run_engine(cache, name, rate):
    proc = _engine_process(cache, name, rate)
    out = proc.communicate(timeout=300)[0]
    assert proc.returncode == 0, out  # a truncated library loaded would be SIGBUS (-7)
    return out


def _library(cache):
    (folder,) = (Path(cache) / "compiled").iterdir()
    return folder / ("engine" + build.shared_library_suffix())


def test_cached_library_is_checked_before_it_is_loaded(tmp_path):
    first = _run_engine(tmp_path / "a", "cached", 1)
    assert "y(1) = 1.0" in first and "compiled cached into" in first
    lib = _library(tmp_path / "a")
    assert "compiled" not in _run_engine(tmp_path / "a", "cached", 1)  # reused as it is
    with open(lib, "r+b") as fh:  # truncated, as a full disk or a killed copy leaves it
        fh.truncate(lib.stat().st_size // 2)
    stale = lib.parent / ".build-killed"  # what a build killed half way leaves
    stale.mkdir()
    (stale / "sk_model.c").write_text("/* half written */")
    out = _run_engine(tmp_path / "a", "cached", 1)
    assert "does not match its recorded SHA-256" in out and "y(1) = 1.0" in out
    assert not stale.exists()
    # another model with the same sizes (y' = 2): its library in this one's place
    assert "y(1) = 2.0" in _run_engine(tmp_path / "b", "cached", 2)
    shutil.copy(_library(tmp_path / "b"), lib)
    out = _run_engine(tmp_path / "a", "cached", 1)
    assert "does not match its recorded SHA-256" in out and "y(1) = 1.0" in out


def test_stale_build_folders_are_removed_when_the_library_is_intact(tmp_path):
    _run_engine(tmp_path, "stale", 1)
    stale = _library(tmp_path).parent / ".build-gone"
    stale.mkdir()
    assert "y(1) = 1.0" in _run_engine(tmp_path, "stale", 1)
    assert not stale.exists()


def test_concurrent_cold_builds_compile_once(tmp_path):
    go = tmp_path / "go"
    procs = [_engine_process(tmp_path / "cache", "concurrent", 3, go) for _ in range(2)]
    time.sleep(1.0)  # both imported and waiting (not a timing assertion: a head start)
    go.write_text("")
    outs = [p.communicate(timeout=300)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert all("y(1) = 3.0" in out for out in outs)
    assert sum(out.count("compiled concurrent into") for out in outs) == 1, outs


def test_unwritable_cache_falls_back_to_a_private_one(tmp_path, monkeypatch, caplog):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("SKIDSTEER_CACHE", str(blocker / "cache"))  # under a file: never a folder
    system = System("unwritable")
    system.add(Ramp("r"))
    with caplog.at_level(logging.WARNING, logger="fmu.compiled"):
        r = system.simulate(0, 1, 0.1, engine="compiled")
    assert r["r.y"][-1] == pytest.approx(1.0)
    assert "cannot be written" in caplog.text and "private temporary cache" in caplog.text


def test_read_only_cache_folder_falls_back_to_a_private_one(tmp_path, monkeypatch, caplog):
    cache = tmp_path / "ro"
    (cache / "compiled").mkdir(parents=True)
    os.chmod(cache / "compiled", 0o555)
    try:
        if os.access(cache / "compiled", os.W_OK):
            pytest.skip("running as root: chmod does not make a folder read-only")
        monkeypatch.setenv("SKIDSTEER_CACHE", str(cache))
        system = System("read_only")
        system.add(Ramp("r"))
        with caplog.at_level(logging.WARNING, logger="fmu.compiled"):
            r = system.simulate(0, 1, 0.1, engine="compiled")
        assert r["r.y"][-1] == pytest.approx(1.0) and "private temporary cache" in caplog.text
    finally:
        os.chmod(cache / "compiled", 0o755)


def test_compiler_search_follows_cc_and_path(tmp_path, monkeypatch):
    """find_compiler is searched once per value of $CC and $PATH: a change of either is
    seen at the next call."""
    fake = tmp_path / "my-cc"
    fake.write_text("#!/bin/sh\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    assert build.find_compiler() == str(fake)
    monkeypatch.setenv("CC", "no-such-compiler-here")
    assert build.find_compiler() is None
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, gcc or clang there
    assert build.find_compiler() is None
    (tmp_path / "gcc").symlink_to(fake)
    monkeypatch.setenv("PATH", str(tmp_path) + os.pathsep)  # another value: searched again
    assert build.find_compiler() == str(tmp_path / "gcc")


def test_repeated_runs_with_other_times_and_bad_times():
    """The engine's clock per distinct (start, stop, step, output interval): other times give
    other rows; bad ones (unhashable too) the clock's own error, before the run."""
    engine = CompiledEngine(duct_cleaning("reproduction"))
    a = engine.run(0.0, 0.1, 1e-3, record=["platform.X"])
    b = engine.run(0.0, 0.1, 1e-3, 2e-3, record=["platform.X"])
    c = engine.run(0, 0.1, 1e-3, record=["platform.X"])  # int start: the same clock's times
    assert len(a) == 101 and len(b) == 51
    assert np.array_equal(a["time"], c["time"]) and np.array_equal(a["time"][::2], b["time"])
    with pytest.raises(ClockError, match="multiple of the step"):
        engine.run(0.0, 0.1, 1e-3, 1.5e-3)
    with pytest.raises(ClockError, match="stop time must be a number"):
        engine.run(0.0, [0.1], 1e-3)
