"""Exported co-simulation FMUs that land their steps on the blocks' time events and/or
integrate with Dormand-Prince 5(4) (issue 19, item 2): ``fmu.export(..., events='land',
solver='dopri5')``, the compiled engine's options, through the same C (``sk_step``).

Checked in fmpy against the compiled engine with the same options (to 1e-12), against exact
solutions (the square wave of tests/test_event_landing.py: fourth order restored across its
switches; x' = -x + 1: the DOPRI5 error follows rtol), by fmpy's validation, and through FMU
state get/set (the stepping carried between doSteps is part of the state)."""
from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu

import fmu
from cosim.duct.scenarios import duct_cleaning
from cosim.system import System
from fmu.codegen import ExportError
from fmu.export import export
from helpers import run_cli, simulate_logged
from test_event_landing import Decay, exact, square_system

pytestmark = [pytest.mark.needs_cc, pytest.mark.usefixtures("fresh_engine_cache")]

OPTIONS = {"land": ("land", None), "dopri5": (None, "dopri5"),
           "land+dopri5": ("land", {"method": "dopri5", "rtol": 1e-8, "atol": 1e-11})}


def run_fmu(path, stop, h, names, **kwargs):
    """fmpy's co-simulation of ``path``, a row every h; fails on a message logged (FMI 2.0
    and 3.0)."""
    messages = []
    result = simulate_logged(path, messages, stop_time=stop, step_size=h, output_interval=h,
                             output=names, debug_logging=False, **kwargs)
    assert messages == []
    return result


def md_root(path):
    with zipfile.ZipFile(path) as zf:
        return ET.fromstring(zf.read("modelDescription.xml")), \
            zf.read("sources/sk_options.h").decode()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("option", list(OPTIONS))
def test_fmu_equals_compiled_engine_with_the_same_options(tmp_path, version, option):
    events, solver = OPTIONS[option]
    system = square_system()
    path = export(system, tmp_path / "sq.fmu", fmi_version=version, step=0.025,
                  events=events, solver=solver)
    assert validate_fmu(str(path)) == []
    result = run_fmu(path, 1.0, 0.025, ["sq.y"])
    ref = system.simulate(0.0, 1.0, 0.025, 0.025, ["sq.y"], engine="compiled", events=events,
                          solver=solver)
    assert len(result) == len(ref) == 41
    assert np.max(np.abs(result["time"] - ref["time"])) < 1e-15
    assert np.max(np.abs(result["sq.y"] - ref["sq.y"])) < 1e-12
    # and either option is far closer to the exact solution than fixed RK4 steps
    plain = system.simulate(0.0, 1.0, 0.025, 0.025, ["sq.y"], engine="compiled")
    err = np.max(np.abs(result["sq.y"] - exact(result["time"])))
    assert err < np.max(np.abs(plain["sq.y"] - exact(plain["time"]))) / 100


def test_landing_fmu_is_fourth_order_across_the_switches(tmp_path):
    # one FMU, communication steps h = 0.05, 0.025, 0.0125 s of one substep each
    # (solver_step set to h): with landing, h / 2 -> error / 16; without, first order
    system = square_system()
    landed_fmu = export(system, tmp_path / "land.fmu", step=0.05, events="land")
    plain_fmu = export(system, tmp_path / "plain.fmu", step=0.05)
    landed, plain = [], []
    for h in (0.05, 0.025, 0.0125):
        for path, errors in ((landed_fmu, landed), (plain_fmu, plain)):
            r = run_fmu(path, 1.0, h, ["sq.y"], start_values={"solver_step": h})
            errors.append(float(np.max(np.abs(r["sq.y"] - exact(r["time"])))))
    assert landed[-1] > 1e-11  # above rounding and the O(1e-12) crossing steps
    for coarse, fine in zip(landed, landed[1:]):
        assert 13 < coarse / fine < 19, landed
    assert all(p > 100 * q for p, q in zip(plain, landed)), (plain, landed)
    assert plain[0] / plain[-1] < 8


def test_landing_fmu_with_substeps_equals_the_compiled_engine(tmp_path):
    # communication steps of 0.1 s, solver_step 0.025 s: 4 RK4 substeps per step, each piece
    # between switches split as the compiled engine with substeps=4 splits it
    system = square_system(substeps=4)
    path = export(system, tmp_path / "sq4.fmu", step=0.025, events="land")
    result = run_fmu(path, 1.0, 0.1, ["sq.y"])
    ref = system.simulate(0.0, 1.0, 0.1, 0.1, ["sq.y"], engine="compiled", events="land")
    assert np.max(np.abs(result["sq.y"] - ref["sq.y"])) < 1e-12
    assert np.max(np.abs(ref["sq.y"] - exact(ref["time"]))) < 1e-6


def test_dopri5_fmu_error_follows_rtol(tmp_path):
    system = System("decay")
    system.add(Decay("d"))
    errors = []
    for rtol in (1e-4, 1e-7, 1e-10):
        path = export(system, tmp_path / f"decay{rtol:g}.fmu", fmi_version=3, step=0.5,
                      stop_time=5.0, solver={"method": "dopri5", "rtol": rtol,
                                             "atol": rtol * 1e-3})
        r = run_fmu(path, 5.0, 0.5, ["d.y"])
        errors.append(float(np.max(np.abs(r["d.y"] - (1 - np.exp(-r["time"]))))))
        assert errors[-1] < 10 * rtol
    assert errors[0] > 100 * errors[1] > 1e4 * errors[2] > 0


def test_options_are_declared_in_the_model_description(tmp_path):
    system = square_system()
    default = export(system, tmp_path / "d.fmu", fmi_version=3, step=0.025, binary=False)
    chosen = export(system, tmp_path / "c.fmu", fmi_version=3, step=0.025, binary=False,
                    events="land", solver={"method": "dopri5", "rtol": 1e-7})
    root, header = md_root(default)
    assert root.get("description").endswith("fixed-step RK4")
    assert root.find("CoSimulation").get("fixedInternalStepSize") == "0.025"
    assert "#define SK_OPT_LAND 0" in header and "#define SK_OPT_DOPRI5 0" in header
    root2, header2 = md_root(chosen)
    assert "Dormand-Prince 5(4) with error control, rtol 1e-07, atol 1e-09, steps landing " \
           "on the blocks' time events" in root2.get("description")
    assert root2.find("CoSimulation").get("fixedInternalStepSize") is None
    assert "#define SK_OPT_LAND 1" in header2 and "#define SK_OPT_RTOL 1e-07" in header2
    assert root.get("instantiationToken") != root2.get("instantiationToken")
    assert validate_fmu(str(chosen)) == []


def test_fmu_state_carries_the_stepping(tmp_path):
    # the DOPRI5 step to try next and the next time event are part of the FMU state: going
    # back to a saved state and stepping again gives the same values bit for bit
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    events, solver = OPTIONS["land+dopri5"]
    path = export(square_system(), tmp_path / "sq.fmu", step=0.025, events=events,
                  solver=solver)
    folder = extract(str(path))
    md = read_model_description(folder)
    vr = {v.name: v.valueReference for v in md.modelVariables}["sq.y"]
    s = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    h, t = 0.025, 0.0
    for k in range(10):
        s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    saved = s.getFMUstate()
    blob = s.serializeFMUstate(saved)
    first = []
    for k in range(10, 30):
        s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        first.append(s.getReal([vr])[0])
    for restore in (lambda: s.setFMUstate(saved),
                    lambda: s.setFMUstate(s.deSerializeFMUstate(blob))):
        restore()
        again = []
        for k in range(10, 30):
            s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            again.append(s.getReal([vr])[0])
        assert again == first
    s.terminate()
    s.freeInstance()
    t = 30 * h
    assert abs(first[-1] - exact([t])[0]) < 1e-8


def test_loop_fmu_with_landing_equals_the_compiled_engine(tmp_path):
    # the duct loop, 2 s: the brush's contact changes landed in the FMU as in the engine
    system = duct_cleaning("reproduction")
    names = ["platform.position[1]", "platform.position[2]", "tracker.error[1]",
             "motor.tau[1]"]
    path = export(system, tmp_path / "loop.fmu", step=1e-3, stop_time=2.0, events="land")
    assert validate_fmu(str(path)) == []
    result = run_fmu(path, 2.0, 1e-3, names)
    ref = system.simulate(0.0, 2.0, 1e-3, engine="compiled", events="land", record=names)
    plain = system.simulate(0.0, 2.0, 1e-3, engine="compiled", record=names)
    for n in names:
        scale = float(np.max(np.abs(ref[n])))
        assert np.max(np.abs(result[n] - ref[n])) <= 1e-12 * scale, n
    # the landing changes the loop (it is not the fixed-step run again)
    assert np.max(np.abs(ref[names[0]] - plain[names[0]])) > 1e-9


def test_bad_options_are_refused_before_any_build(tmp_path):
    system = square_system()
    with pytest.raises(ValueError, match=r"square: events must be None or 'land'.*'always'"):
        export(system, tmp_path / "x.fmu", events="always")
    with pytest.raises(ValueError, match=r"square: solver rtol must be a positive number"):
        export(system, tmp_path / "x.fmu", solver={"method": "dopri5", "rtol": -1.0})
    assert not (tmp_path / "x.fmu").exists()


def test_options_with_nested_fmus_are_refused(tmp_path, test_fmus):
    from blocks import FirstOrder
    s = System("nested")
    s.add(FirstOrder("lag", unit_in="1", T=0.5, x_start=1.0))
    s.add(fmu.load(test_fmus["integrator2"], "integ"))
    s.connect("integ.x", "lag.u")
    s.connect("lag.y", "integ.u")
    with pytest.raises(ExportError, match=r"nested: events='land', solver 'rk4': these need a "
                                          r"model of native blocks only; it nests FMUs "
                                          r"\(integ\)"):
        export(s, tmp_path / "n.fmu", events="land")


def test_cli_export_options(tmp_path, capsys):
    out = tmp_path / "brush.fmu"
    code, text, err = run_cli(capsys, "export", "brush", "--out", out, "--events", "land",
                              "--solver", "dopri5", "--rtol", "1e-8", "--sources-only",
                              "--no-progress")
    assert code == 0, err
    assert "doStep by Dormand-Prince 5(4) with error control, rtol 1e-08, atol 1e-09, " \
           "steps landing on the blocks' time events" in text
    _, header = md_root(out)
    assert "#define SK_OPT_LAND 1" in header and "#define SK_OPT_RTOL 1e-08" in header
    code, _, err = run_cli(capsys, "export", "brush", "--out", out, "--atol", "1e-8",
                           "--no-progress")
    assert code == 2 and "--atol need --solver dopri5" in err


def test_landing_fmu_locates_state_events(tmp_path):
    # the saturated loop of tests/test_state_events.py: the FMU's doStep locates the
    # saturation's end as the compiled engine does, fourth order on the exact solution
    from test_state_events import exact as saturated_exact, saturated_loop
    system = saturated_loop()
    path = export(system, tmp_path / "sat.fmu", fmi_version=3, step=0.05, stop_time=4.0,
                  events="land")
    errors = []
    for h in (0.05, 0.025):
        r = run_fmu(path, 4.0, h, ["p.y"], start_values={"solver_step": h})
        ref = system.simulate(0.0, 4.0, h, engine="compiled", events="land", record=["p.y"])
        assert np.max(np.abs(r["p.y"] - ref["p.y"])) < 1e-12
        errors.append(float(np.max(np.abs(r["p.y"] - saturated_exact(r["time"])))))
    assert 14 < errors[0] / errors[1] < 18, errors
