"""Declared time events (issue 16, issue 19 item 2): the brush's contact changes, known in
closed form from time and parameters, declared on the block (``eq.next_event``) and announced
by exported model-exchange FMUs as their next time event (FMI 2.0 fmi2NewDiscreteStates'
eventInfo, FMI 3.0 fmi3UpdateDiscreteStates), from the first call after initialization on."""
from __future__ import annotations

import math
import zipfile

import fmpy
import pytest
import sympy as sp
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model
from fmpy.validation import validate_fmu

import fmu
from blocks.block import Block
from blocks.brush import BrushArmLoad
from blocks.platform import SkidSteerPlatform
from blocks.ports import PortError
from cosim.duct.scenarios import duct_cleaning
from cosim.system import System
from fmu.export import export

STOP = 2.0


def closed_form(period: float, D_X: float, D_Y: float, stop: float) -> list[float]:
    """The instants in (0, stop) [s] where theta(t) = (pi/2)(1 - cos(2 pi t / period)) equals
    theta_c = atan2(D_Y, D_X/2) or pi - theta_c: cos(2 pi t / period) = +-(1 - 2 theta_c / pi)."""
    c = 1 - 2 * math.atan2(D_Y, D_X / 2) / math.pi
    w = 2 * math.pi / period
    out = []
    for k in range(int(stop / period) + 2):
        for v in (c, -c):
            out += [k * period + math.acos(v) / w, (k + 1) * period - math.acos(v) / w]
    return sorted(t for t in out if 0 < t < stop)


def brush_instants(block, stop):
    return closed_form(block["period"], block["D_X"], block["D_Y"], stop)


@pytest.mark.parametrize("parameters", [{}, dict(period=0.7, D_X=0.5, D_Y=0.12)])
def test_brush_declares_its_switching_instants(parameters):
    brush = BrushArmLoad("brush", **parameters)
    expected = brush_instants(brush, 5.0)
    got, t = [], 0.0
    while True:
        t = brush.next_event(t)
        if t >= 5.0:
            break
        got.append(t)
    assert len(got) == len(expected) > 0
    assert max(abs(a - b) for a, b in zip(got, expected)) < 1e-12
    # strictly after t: from an instant itself the next one, from just before it that one
    for t in got:
        assert brush.next_event(t - 1e-9) == t
        assert brush.next_event(t) > t + 1e-3


def test_block_without_time_events_has_none():
    assert SkidSteerPlatform("platform").next_event(0.3) == math.inf


def test_time_events_depend_on_time_and_parameters_only():
    class Bad(Block):
        def declare(self, eq):
            x = eq.state("x", 1, "1")
            eq.der(x, -x)
            eq.next_event(eq.time + x)

    class Twice(Block):
        def declare(self, eq):
            eq.output("y", 1.0)
            eq.next_event(sp.oo)
            eq.next_event(sp.oo)

    with pytest.raises(PortError, match=r"Bad: the next time event uses x: time events"):
        Bad("b").equations
    with pytest.raises(PortError, match=r"Twice: the next time event is declared twice"):
        Twice("t").equations


# -- exported model-exchange FMUs (need a C compiler) --------------------------------------------
@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("time_events")


@pytest.fixture(scope="module")
def loop_me(workdir):
    system = duct_cleaning("reproduction")
    return system, {v: export(system, workdir / f"loop_me{v}.fmu", fmi_version=v, step=1e-3,
                              stop_time=STOP, model_exchange=True) for v in (2, 3)}


def announced(path, version, stop):
    """(nextEventTimeDefined, nextEventTime) of every event iteration: the first right after
    exitInitializationMode, then one at each announced instant before ``stop`` [s]."""
    md = fmpy.read_model_description(str(path))
    folder = path.with_suffix("")
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    if version == 2:
        model = FMU2Model(guid=md.guid, unzipDirectory=str(folder),
                          modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
        model.instantiate()
        model.setupExperiment(startTime=0.0)
        model.enterInitializationMode()
    else:
        model = FMU3Model(guid=md.guid, unzipDirectory=str(folder),
                          modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
        model.instantiate()
        model.enterInitializationMode(startTime=0.0)
    model.exitInitializationMode()
    update = model.newDiscreteStates if version == 2 else model.updateDiscreteStates
    out = []
    while True:
        *_, defined, t_next = update()
        out.append((bool(defined), t_next))
        if not defined or t_next >= stop:
            break
        model.enterContinuousTimeMode()
        model.setTime(t_next)
        model.enterEventMode()
    model.terminate()
    model.freeInstance()
    return out


@pytest.mark.needs_cc
@pytest.mark.parametrize("version", [2, 3])
def test_me_fmu_announces_the_brush_instants(loop_me, version):
    system, paths = loop_me
    assert validate_fmu(str(paths[version])) == []
    events = announced(paths[version], version, STOP)
    expected = brush_instants(system["brush"].block, STOP)
    assert all(defined for defined, _ in events)
    times = [t for _, t in events][:-1]  # the last one is at or after STOP
    assert len(times) == len(expected) == 8 and events[-1][1] >= STOP
    assert max(abs(a - b) for a, b in zip(times, expected)) < 1e-12


@pytest.mark.needs_cc
@pytest.mark.parametrize("version", [2, 3])
def test_me_fmu_without_brush_announces_no_time_event(workdir, version):
    path = export(SkidSteerPlatform("platform"), workdir / f"platform_me{version}.fmu",
                  fmi_version=version, model_exchange=True)
    assert announced(path, version, STOP) == [(False, 0.0)]


@pytest.mark.needs_cc
@pytest.mark.parametrize("version", [2, 3])
def test_importer_lands_steps_on_the_instants(loop_me, version):
    system, paths = loop_me
    comp = fmu.load(paths[version], "loop", kind="me")
    host = System("host")
    host.add(comp)
    host.simulate(0.0, STOP, 0.01)
    expected = brush_instants(system["brush"].block, STOP)
    assert_instants_among(expected, comp.event_times)


@pytest.mark.needs_cc
@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_cvode_stops_at_the_instants(loop_me, version):
    """fmpy's model-exchange run records the event rows (a repeated time) at the instants."""
    system, paths = loop_me
    r = fmpy.simulate_fmu(str(paths[version]), fmi_type="ModelExchange", stop_time=STOP,
                          output_interval=0.01, output=["brush.contact_case"])
    repeated = [float(b) for a, b in zip(r["time"], r["time"][1:]) if a == b]
    expected = brush_instants(system["brush"].block, STOP)
    assert_instants_among(expected, repeated)


def assert_instants_among(expected, events):
    """Every brush instant is an event (to 1e-12 s); the other events are state events
    (the motor saturation's onsets and ends, located from the exported event indicators:
    tests/test_state_events.py), so there are more events than instants."""
    assert all(min(abs(e - t) for e in events) < 1e-12 for t in expected), (expected, events)
    assert len(events) > len(expected)
