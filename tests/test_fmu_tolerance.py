"""Exported co-simulation FMUs honour FMI's ``tolerance`` (issue 19, item 2): the relative
tolerance an importer passes to ``fmi2SetupExperiment`` / ``fmi3EnterInitializationMode``
(fmpy's ``simulate_fmu(relative_tolerance=...)``) is the rtol of a Dormand-Prince FMU's doStep
for that instance, its atol the exported one scaled alike (``sk_stepping_tolerance``); a
fixed-step RK4 FMU keeps its steps and says once that it ignores it; a tolerance that is not
a positive finite number is an error.

Checked by convergence against the compiled engine's tight reference (a pendulum, no closed
form; the duct loop), by equality with the compiled engine at the same rtol and atol (to 1e-12), by fmpy's
validation, and through fmi2Reset."""
from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
import sympy as sp
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from blocks.block import Block
from cosim.duct.scenarios import duct_cleaning
from cosim.system import System
from fmu.export import export
from helpers import pin_fmi2_printer, simulate_logged
from test_event_landing import square_system

pytestmark = [pytest.mark.needs_cc, pytest.mark.usefixtures("fresh_engine_cache")]

OK = 0  # fmi2OK / fmi3OK
#: the exported tolerances of the Dormand-Prince FMUs below
RTOL, ATOL = 1e-7, 1e-10


class Pendulum(Block):
    """q' = w, w' = -sin q from q = 1.5, w = 0: a nonlinear swing (no closed form)."""

    def declare(self, eq):
        q = eq.state("q", 1, "1", start=1.5)
        w = eq.state("w", 1, "1/s", start=0.0)
        eq.der(q, w)
        eq.der(w, -sp.sin(q))
        eq.output("angle", q, "1")


def pendulum() -> System:
    s = System("pendulum")
    s.add(Pendulum("p"))
    return s


def run(path, stop, h, names, tolerance=None, default_tolerance=True, start_values=None):
    """fmpy's co-simulation of ``path`` (a row every h) at the relative ``tolerance`` (None:
    the DefaultExperiment's, or, default_tolerance False, none: toleranceDefined false), and
    the messages logged as (status, category, text), whatever the FMI version."""
    messages = []
    md = read_model_description(str(path))
    if not default_tolerance:
        md.defaultExperiment.tolerance = None
    result = simulate_logged(path, messages, stop_time=stop, step_size=h, output_interval=h,
                             output=names, debug_logging=False, relative_tolerance=tolerance,
                             model_description=md, start_values=start_values or {})
    return result, messages


def export_dopri5(system, path, version, **kwargs):
    return export(system, path, fmi_version=version,
                  solver={"method": "dopri5", "rtol": RTOL, "atol": ATOL}, **kwargs)


def pendulum_dopri5(tmp_path, version):
    """(the pendulum's Dormand-Prince FMU, 1 s steps over 20 s; the compiled engine's tight
    reference of its angle, every 1 s)."""
    system = pendulum()
    path = export_dopri5(system, tmp_path / "pend.fmu", version, step=1.0, stop_time=20.0)
    ref = system.simulate(0.0, 20.0, 1.0, 1.0, ["p.angle"], engine="compiled",
                          solver={"method": "dopri5", "rtol": 1e-13, "atol": 1e-16})
    return path, ref


def run_loaded(path, tolerance, stop, h):
    """(the angle of ``path`` loaded by fmu.load with ``tolerance``, run alone by the
    co-simulation engine, a row every h; the loaded component)."""
    import fmu
    loaded = fmu.load(path, "pend", tolerance=tolerance, strip_prefix="p.")
    s = System("loaded")
    s.add(loaded)
    return s.simulate(0.0, stop, h, h, ["pend.angle"])["pend.angle"], loaded


@pytest.mark.parametrize("version", [2, 3])
def test_dopri5_fmu_error_shrinks_with_the_importers_tolerance(tmp_path, version):
    # communication steps of 1 s: DOPRI5's own steps are chosen by the error control, not
    # cut short by the communication points
    path, ref = pendulum_dopri5(tmp_path, version)
    errors = {}
    for tol in (1e-4, None, 1e-9):  # None: the DefaultExperiment's, the exported 1e-7
        r, messages = run(path, 20.0, 1.0, ["p.angle"], tolerance=tol)
        assert messages == []
        assert np.max(np.abs(r["time"] - ref["time"])) < 1e-12
        errors[tol] = float(np.max(np.abs(r["p.angle"] - ref["p.angle"])))
    # the global error follows the tolerance down (1e-4 -> 1e-7 -> 1e-9: by 1000 and 100,
    # here by at least 300 and 30) and stays within 100 tolerances over 20 s of swinging
    assert errors[1e-4] > 300 * errors[None] > 9000 * errors[1e-9] > 0, errors
    for tol, err in errors.items():
        assert err < 100 * (RTOL if tol is None else tol), errors


def test_loop_fmu_error_shrinks_with_the_importers_tolerance(tmp_path):
    # the duct loop, 2 s, landing on the brush's switches: the FMI 2.0 FMU's positions
    # against the compiled engine's run at rtol 1e-12, and equal to its run with the
    # exported options when the tolerance is the exported rtol (the DefaultExperiment's)
    system = duct_cleaning("reproduction")
    names = ["platform.position[1]", "platform.position[2]"]
    path = export(system, tmp_path / "loop.fmu", step=1e-3, stop_time=2.0, events="land",
                  solver="dopri5")  # rtol 1e-6, atol 1e-9
    tight = system.simulate(0.0, 2.0, 0.01, engine="compiled", events="land", record=names,
                            solver={"method": "dopri5", "rtol": 1e-12, "atol": 1e-15})
    same = system.simulate(0.0, 2.0, 0.01, engine="compiled", events="land", record=names,
                           solver="dopri5")
    errors = {}
    for tol in (1e-4, None, 1e-9):
        r, messages = run(path, 2.0, 0.01, names, tolerance=tol)
        assert messages == []
        errors[tol] = max(float(np.max(np.abs(r[n] - tight[n]))) for n in names)
        if tol is None:
            for n in names:
                assert np.max(np.abs(r[n] - same[n])) <= 1e-12 * np.max(np.abs(same[n])), n
    # 1e-4 -> 1e-6 -> 1e-9 (by 100 and 1000): the error by at least 30 each time
    assert errors[1e-4] > 30 * errors[None] > 900 * errors[1e-9] > 0, errors


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_at_a_tolerance_equals_the_compiled_engine_with_it(tmp_path, version):
    # rtol = the tolerance, atol = the exported atol scaled by tolerance / the exported rtol
    # (the documented rule): the compiled engine's run with those to 1e-12; no tolerance
    # (toleranceDefined false) or the DefaultExperiment's: the exported rtol and atol
    system = pendulum()
    path = export_dopri5(system, tmp_path / "pend.fmu", version, step=1.0, stop_time=20.0)
    runs = {}
    for tol, default in ((RTOL, True), (None, False), (None, True), (1e-4, True),
                         (3e-11, True)):
        rtol = RTOL if tol is None else tol
        r, messages = run(path, 20.0, 1.0, ["p.angle"], tolerance=tol,
                          default_tolerance=default)
        assert messages == []
        ref = system.simulate(0.0, 20.0, 1.0, 1.0, ["p.angle"], engine="compiled",
                              solver={"method": "dopri5", "rtol": rtol,
                                      "atol": ATOL * (rtol / RTOL)})
        assert len(r) == len(ref) == 21
        assert np.max(np.abs(r["p.angle"] - ref["p.angle"])) < 1e-12, (tol, default)
        runs[tol] = r["p.angle"]
    # the runs differ by far more than that: each tolerance is used
    assert np.max(np.abs(runs[1e-4] - runs[None])) > 1e-4
    assert np.max(np.abs(runs[3e-11] - runs[None])) > 1e-7


@pytest.mark.parametrize("version", [2, 3])
def test_bad_tolerance_is_an_error_naming_the_instance_and_the_value(tmp_path, version):
    fn = "fmi2SetupExperiment" if version == 2 else "fmi3EnterInitializationMode"
    dopri5 = export_dopri5(square_system(), tmp_path / "sq.fmu", version, step=0.025)
    rk4 = export(square_system(), tmp_path / "rk4.fmu", fmi_version=version, step=0.025)
    for path in (dopri5, rk4):
        ident = read_model_description(str(path)).coSimulation.modelIdentifier
        for bad, shown in ((0.0, "0"), (-1e-6, "-1e-06"), (math.nan, "nan"),
                           (math.inf, "inf")):
            messages = []
            with pytest.raises(FMICallException, match=fn):
                simulate_logged(path, messages, stop_time=1.0, step_size=0.025,
                                relative_tolerance=bad)
            assert messages == [
                (3, "logStatusError", f"{fn}: instance '{ident}' of square: tolerance "
                                      f"{shown} is not a positive finite number")], messages
    # a tolerance so small that the scaled atol underflows to 0
    messages = []
    with pytest.raises(FMICallException):
        simulate_logged(dopri5, messages, stop_time=1.0, step_size=0.025,
                        relative_tolerance=5e-324)
    assert [m[2] for m in messages] == [
        f"{fn}: instance '{ident}' of square: tolerance 4.94065646e-324 gives the absolute "
        f"tolerance 0 (exported atol 1e-10 x tolerance / exported rtol 1e-07), not a positive "
        f"finite number"]


def test_a_refused_tolerance_leaves_the_instance_usable(tmp_path):
    # FMI 2.0 from fmpy's slave class: setupExperiment refused, then given a good tolerance;
    # after fmi2Reset a setupExperiment without one is the exported rtol again
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave
    system = pendulum()
    path = export_dopri5(system, tmp_path / "pend.fmu", 2, step=1.0, stop_time=20.0)
    folder = extract(str(path))
    md = read_model_description(folder)
    vr = {v.name: v.valueReference for v in md.modelVariables}["p.angle"]
    s = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s")
    pin_fmi2_printer()  # the refusal is logged through fmpy's default callbacks
    s.instantiate()

    def values():
        s.enterInitializationMode()
        s.exitInitializationMode()
        out = []
        for k in range(20):
            s.doStep(currentCommunicationPoint=float(k), communicationStepSize=1.0)
            out.append(s.getReal([vr])[0])
        return np.array(out)
    with pytest.raises(FMICallException):
        s.setupExperiment(tolerance=-1.0, startTime=0.0)
    s.setupExperiment(tolerance=1e-4, startTime=0.0)
    loose = values()
    s.reset()
    s.setupExperiment(startTime=0.0)
    exported = values()
    s.terminate()
    s.freeInstance()
    for got, rtol in ((loose, 1e-4), (exported, RTOL)):
        ref = system.simulate(0.0, 20.0, 1.0, 1.0, ["p.angle"], engine="compiled",
                              solver={"method": "dopri5", "rtol": rtol,
                                      "atol": ATOL * (rtol / RTOL)})
        assert np.max(np.abs(got - ref["p.angle"][1:])) < 1e-12, rtol
    assert np.max(np.abs(loose - exported)) > 1e-4


@pytest.mark.parametrize("version", [2, 3])
def test_rk4_fmu_ignores_the_tolerance_and_says_so_once(tmp_path, version):
    fn = "fmi2SetupExperiment" if version == 2 else "fmi3EnterInitializationMode"
    path = export(square_system(), tmp_path / "sq.fmu", fmi_version=version, step=0.025,
                  events="land")
    plain, messages = run(path, 1.0, 0.025, ["sq.y"])
    assert messages == []  # no DefaultExperiment tolerance: fmpy passes none
    for tol in (1e-4, 1e-9):
        r, messages = run(path, 1.0, 0.025, ["sq.y"], tolerance=tol)
        assert np.array_equal(r["sq.y"], plain["sq.y"])  # bit for bit
        assert messages == [(OK, "logStatusWarning",
                             f"{fn}: tolerance {tol:g} ignored: square integrates by "
                             f"fixed-step RK4 at solver_step (exported without "
                             f"solver='dopri5')")]


def md_root(path):
    with zipfile.ZipFile(path) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


@pytest.mark.parametrize("version", [2, 3])
def test_model_description_offers_the_exported_rtol(tmp_path, version):
    dopri5 = export_dopri5(square_system(), tmp_path / "d.fmu", version, step=0.025)
    rk4 = export(square_system(), tmp_path / "r.fmu", fmi_version=version, step=0.025)
    for path, tolerance in ((dopri5, "1e-07"), (rk4, None)):
        root = md_root(path)
        assert root.find("DefaultExperiment").get("tolerance") == tolerance
        assert root.get("description").endswith(
            "rtol 1e-07, atol 1e-10; an importer's tolerance replaces rtol, atol scaled by the "
            "same factor" if tolerance else "fixed-step RK4")
        assert "logStatusWarning" in [c.get("name") for c in root.iter("Category")]
        assert validate_fmu(str(path)) == []
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            md = read_model_description(str(path), validate=True)
        assert md.defaultExperiment.tolerance == tolerance


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_load_passes_a_tolerance_to_a_co_simulation_fmu(tmp_path, version):
    # our importer as fmpy: the tolerance given to fmu.load (default: the DefaultExperiment's)
    # reaches the FMU's solver; the same FMU, steps and tolerance give fmpy's values
    import fmu
    path, ref = pendulum_dopri5(tmp_path, version)
    errors = {}
    for tol in (1e-4, None, 1e-9):  # None: the DefaultExperiment's, the exported 1e-7
        angle, loaded = run_loaded(path, tol, 20.0, 1.0)
        assert loaded.kind == "cs" and loaded.tolerance == (RTOL if tol is None else tol)
        assert list(loaded.fmu_log) == []
        theirs, _ = run(path, 20.0, 1.0, ["p.angle"], tolerance=tol)
        assert np.max(np.abs(angle - theirs["p.angle"])) <= 1e-15
        errors[tol] = float(np.max(np.abs(angle - ref["p.angle"])))
    assert errors[1e-4] > 300 * errors[None] > 9000 * errors[1e-9] > 0, errors
    for bad in (-1.0, 0.0, 2.0, math.nan, math.inf):
        with pytest.raises(ValueError, match=r"pend: tolerance must be in \(0, 1\)"):
            fmu.load(path, "pend", tolerance=bad)


def test_fmu_load_without_a_default_tolerance_defines_none(tmp_path):
    # an RK4 FMU (no DefaultExperiment tolerance): no tolerance is passed unless given; given
    # one, the FMU keeps its steps and says once that it ignores it
    path = export(pendulum(), tmp_path / "rk4.fmu", fmi_version=2, step=0.01, stop_time=1.0)
    assert read_model_description(str(path)).defaultExperiment.tolerance is None
    runs = {}
    for tol in (None, 1e-8):
        runs[tol], loaded = run_loaded(path, tol, 1.0, 0.01)
        assert loaded.tolerance == tol
        ignored = [m for m in loaded.fmu_log if "tolerance" in str(m)]
        assert len(ignored) == (0 if tol is None else 1), list(loaded.fmu_log)
    assert np.array_equal(runs[None], runs[1e-8])


@pytest.mark.parametrize("version", [2, 3])
def test_a_nested_fmu_gets_the_tolerance_it_was_loaded_with(tmp_path, version):
    # a DOPRI5 FMU inside a system: the compiled engine and the exported FMU nest it
    # (fmu.nesting) and give it the tolerance its component has, as the Python engine does
    import fmu
    from blocks import Gain
    inner = export_dopri5(pendulum(), tmp_path / "pend.fmu", version, step=1.0, stop_time=20.0)
    runs = {}
    for tol in (1e-4, 1e-9):
        s = System("outer")
        s.add(fmu.load(inner, "pend", tolerance=tol, strip_prefix="p."))
        s.add(Gain("g", k=2.0))
        s.connect("pend.angle", "g.u")
        python = s.simulate(0.0, 20.0, 1.0, 1.0, ["g.y"])
        compiled = s.simulate(0.0, 20.0, 1.0, 1.0, ["g.y"], engine="compiled")
        outer = export(s, tmp_path / f"outer{version}_{tol:g}.fmu", fmi_version=2, step=1.0,
                       stop_time=20.0)
        theirs, messages = run(outer, 20.0, 1.0, ["g.y"])
        assert messages == []
        for other in (compiled["g.y"], theirs["g.y"]):
            assert np.max(np.abs(other - python["g.y"])) <= 1e-15, tol
        runs[tol] = python["g.y"]
    assert np.max(np.abs(runs[1e-4] - runs[1e-9])) > 1e-6  # each tolerance is used


def test_fmu_load_passes_the_default_experiments_tolerance(tmp_path):
    # a DefaultExperiment tolerance (1e-4) other than the exported rtol (1e-7): fmu.load's
    # default passes it, as fmpy's does; a given tolerance replaces it
    import re
    path = export_dopri5(pendulum(), tmp_path / "pend.fmu", 2, step=1.0, stop_time=20.0)
    edited = tmp_path / "pend_1e-4.fmu"
    with zipfile.ZipFile(path) as old, zipfile.ZipFile(edited, "w") as new:
        for item in old.infolist():
            data = old.read(item)
            if item.filename == "modelDescription.xml":
                data, n = re.subn(rb'(<DefaultExperiment[^>]*tolerance=")[^"]*"', rb'\g<1>1e-4"',
                                  data)
                assert n == 1
            new.writestr(item, data)
    runs = {}
    for tol in (None, 1e-4, RTOL):
        runs[tol], loaded = run_loaded(edited, tol, 20.0, 1.0)
        assert loaded.tolerance == (1e-4 if tol is None else tol)
    assert np.array_equal(runs[None], runs[1e-4])
    assert np.max(np.abs(runs[None] - runs[RTOL])) > 1e-6
    theirs, _ = run(edited, 20.0, 1.0, ["p.angle"])  # fmpy, at the DefaultExperiment's
    assert np.max(np.abs(runs[None] - theirs["p.angle"])) <= 1e-15
