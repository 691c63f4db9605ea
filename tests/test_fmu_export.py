"""FMU export (fmu.export): standalone FMI 2.0 / 3.0 co-simulation FMUs from generated C.

References: the in-process Python monolithic engine on the same System (the FMU runs the
same schedule and RK4, so results agree to rounding), fmpy's validator, independent hosts
(fmpy, libcosim, a C host with no Python), the blocks' exact symbolic Jacobians and closed-form
derivatives for the directional derivatives, and valgrind for leaks.
"""
from __future__ import annotations

import ctypes
import math
import os
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from blocks.block import Block
from blocks.motor import MotorSaturation
from blocks.ports import ParameterError
from blocks.platform import SkidSteerPlatform
from blocks.units import parse_unit
from cosim.engines import make_engine
from cosim.duct.scenarios import duct_cleaning
from cosim.system import System
import fmu
from fmu import build
from fmu.codegen import ExportError
from fmu.export import export
from helpers import Blowup


class Decay(Block):
    """x' = -x, y = x: one RK4 step of h multiplies x by R(-h), two substeps by R(-h/2)^2."""

    def declare(self, eq):
        x = eq.state("x", 1, "1", start=1.0)
        eq.der(x, -x)
        eq.output("y", x, "1")


def rk4_factor(z: float) -> float:
    """Growth factor of one classical RK4 step of x' = lambda x, z = lambda h."""
    return 1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24


def host_times(start: float, dt: float, n: int, how: str) -> list[float]:
    """Communication points as hosts compute them: fmpy start + k dt; OMSimulator sums."""
    if how == "fmpy":
        return [start + k * dt for k in range(n + 1)]
    times = [start]
    for _ in range(n):
        times.append(times[-1] + dt)
    return times

pytestmark = pytest.mark.needs_cc

TESTS = Path(__file__).resolve().parent
STOP, STEP = 2.0, 1e-3
ALLOWED_LIBS = {"libc.so.6", "libm.so.6"}


def assert_same(result, reference, names, rtol=1e-9):
    """Columns equal within rtol of each column's largest magnitude, at the same times."""
    assert len(result) == len(reference)
    assert np.max(np.abs(result["time"] - reference["time"])) < 1e-12
    for name in names:
        scale = max(float(np.max(np.abs(reference[name]))), 1e-300)
        err = float(np.max(np.abs(np.asarray(result[name]) - reference[name])))
        assert err <= rtol * scale, f"{name}: max difference {err:.3g}, scale {scale:.3g}"


# -- session fixtures: each FMU and the C host are built once ----------------------------------
@pytest.fixture(scope="session")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("fmu_export")


@pytest.fixture(scope="session")
def loop_fmus(workdir):
    system = duct_cleaning("reproduction")
    return {v: export(system, workdir / f"duct_cleaning_fmi{v}.fmu", fmi_version=v, step=STEP,
                      stop_time=STOP) for v in (2, 3)}


@pytest.fixture(scope="session")
def reference():
    """The in-process monolithic run of the same loop, every output and state."""
    system = duct_cleaning("reproduction")
    record = [f"{c}.{p}" for c, comp in system.components.items() for p in comp.outputs]
    record += ["platform.X", "platform.Y", "platform.phi", "platform.p1", "platform.p2",
               "tracker.kappa"]
    return system.simulate(0, STOP, STEP, engine="monolithic", record=record)


@pytest.fixture(scope="session")
def unpacked(loop_fmus, workdir):
    out = {}
    for v, path in loop_fmus.items():
        folder = workdir / f"unpacked{v}"
        with zipfile.ZipFile(path) as zf:
            zf.extractall(folder)
        out[v] = folder
    return out


@pytest.fixture(scope="session")
def c_host(workdir):
    exe = workdir / "host"
    cc = build.find_compiler()
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", *HOST_INCLUDES,
                    str(TESTS / "c_host" / "host.c"), "-o", str(exe), "-ldl"], check=True,
                   capture_output=True, text=True)
    return exe


HOST_INCLUDES = [f"-I{build.INCLUDE_DIR / 'fmi2'}", f"-I{build.INCLUDE_DIR / 'fmi3'}",
                 f"-I{build.RUNTIME_DIR}"]  # sk_dynlib.h


@pytest.fixture(scope="session")
def blowup_unpacked(workdir):
    """Another model for the C host's misuse: x' = x^2 from 1 (inf just after t = 1 s)."""
    system = System("blowup")
    system.add(Blowup("b"))
    out = {}
    for v in (2, 3):
        path = export(system, workdir / f"blowup_host{v}.fmu", fmi_version=v, step=1e-2)
        with zipfile.ZipFile(path) as zf:
            zf.extractall(workdir / f"blowup_host{v}")
        out[v] = workdir / f"blowup_host{v}"
    return out


def _token(folder):
    md = _description(folder)
    return md.guid if md.fmiVersion.startswith("2") else md.instantiationToken


def _misuse_args(unpacked, blowup_unpacked, version, binary=None, other=None):
    """The C host's misuse (FMI 2.0) or misuse3 (FMI 3.0) command line."""
    folder, md = unpacked[version], _description(unpacked[version])
    binary = binary or _binary(folder, version)
    other = other or (blowup_unpacked[version] / "binaries" / build.fmi_platform(version) /
                      ("blowup" + build.shared_library_suffix()))
    if version == 2:
        return ["misuse", str(binary), md.guid, str(_vr(md, "brush.F_s")),
                str(_vr(md, "platform.position[1]")), str(other), _token(blowup_unpacked[2])]
    return ["misuse3", str(binary), _token(folder), str(_vr(md, "platform.position[1]")),
            str(other), _token(blowup_unpacked[3])]


def _description(folder):
    return fmpy.read_model_description(str(folder / "modelDescription.xml"))


def _vr(md, name):
    return next(v.valueReference for v in md.modelVariables if v.name == name)


def _binary(folder, version):
    return folder / "binaries" / build.fmi_platform(version) / ("duct_cleaning" + build.shared_library_suffix())


#: messages the FMUs logged, newest last. fmpy formats FMI 2.0's variadic messages in a C
#: proxy that calls ONE process-wide Python logger (the last one registered): that logger must
#: live for the whole process, or a later message calls freed memory.
MESSAGES: list[str] = []


def _log(env, instance, status, category, message):
    MESSAGES.append(message.decode(errors="replace"))


_LOGGER2 = fmpy.fmi2.fmi2CallbackLoggerTYPE(_log)


def _log3(env, status, category, message):
    MESSAGES.append(message.decode(errors="replace"))


def fmi2_callbacks():
    from fmpy.logging import addLoggerProxy
    cb = fmpy.fmi2.fmi2CallbackFunctions()
    cb.logger = _LOGGER2
    cb.allocateMemory = fmpy.fmi2.fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    cb.freeMemory = fmpy.fmi2.fmi2CallbackFreeMemoryTYPE(fmpy.free)
    addLoggerProxy(ctypes.byref(cb))  # points the proxy at _LOGGER2 (module lifetime)
    return cb


@pytest.fixture(autouse=True)
def _living_fmi2_logger():
    """Whatever ran before (fmpy.simulate_fmu with a logger, FMU components freed since)
    may have left fmpy's logger proxy pointing at a freed callback: re-point it."""
    fmi2_callbacks()


class Slave:
    """fmpy's FMU2Slave / FMU3Slave behind one small interface for these tests."""

    def __init__(self, folder, name="slave"):
        self.md = _description(folder)
        self.v3 = self.md.fmiVersion.startswith("3")
        kind = FMU3Slave if self.v3 else FMU2Slave
        ident = self.md.coSimulation.modelIdentifier
        self.fmu = kind(guid=self.md.guid if not self.v3 else self.md.instantiationToken,
                        unzipDirectory=str(folder), modelIdentifier=ident, instanceName=name)
        if self.v3:
            self.fmu.instantiate(logMessage=_log3)
        else:
            self.callbacks = fmi2_callbacks()
            self.fmu.instantiate(callbacks=self.callbacks)
        self.t = 0.0

    def vr(self, name):
        return _vr(self.md, name)

    def initialize(self, **values):
        if values:
            self.set(values)
        if self.v3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, values):
        vrs = [self.vr(n) for n in values]
        (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(vrs, list(values.values()))

    def get(self, *names):
        vrs = [self.vr(n) for n in names]
        return list((self.fmu.getFloat64 if self.v3 else self.fmu.getReal)(vrs))

    def step(self, h):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def directional(self, unknowns, knowns, seed):
        u, k = [self.vr(n) for n in unknowns], [self.vr(n) for n in knowns]
        return list(self.fmu.getDirectionalDerivative(u, k, seed))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


# -- the archive --------------------------------------------------------------------------------
@pytest.mark.parametrize("version", [2, 3])
def test_validates_without_problems(loop_fmus, version):
    assert validate_fmu(str(loop_fmus[version])) == []


@pytest.mark.parametrize("version", [2, 3])
def test_contents_and_binary_needs_only_libc_libm(unpacked, version):
    folder = unpacked[version]
    sources = {p.name for p in (folder / "sources").iterdir()}
    assert {"sk_model.c", "sk_start_values.c", "sk_runtime.c", "sk_math.c", "sk_math.h",
            f"fmi{version}_cs.c", f"fmi{version}Functions.h"} <= sources
    assert ("buildDescription.xml" in sources) == (version == 3)
    assert "Python" not in (folder / "sources" / "sk_model.c").read_text()
    libs = set(build.needed_libraries(_binary(folder, version)))
    assert libs <= ALLOWED_LIBS, f"binary links {libs - ALLOWED_LIBS}"


def test_sources_rebuild_with_strict_flags(unpacked, workdir):
    # what a tool does with sources/: compile the listed files, warnings as errors
    folder = unpacked[2]
    root = ET.parse(folder / "modelDescription.xml").getroot()
    files = [folder / "sources" / f.get("name") for f in root.iter("File")]
    assert len(files) == 5
    out = build.compile_shared(files, workdir / "rebuilt.so", [folder / "sources"])
    assert set(build.needed_libraries(out)) <= ALLOWED_LIBS


def test_model_description_units_structure_and_experiment(unpacked):
    md = _description(unpacked[2])
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    torque = units["N.m"]
    assert (torque.kg, torque.m, torque.s) == (1, 2, -2)
    assert units["rad/s"].rad == 1 and units["rad/s"].s == -1
    variables = {v.name: v for v in md.modelVariables}
    assert variables["brush.F_s"].causality == "parameter" and variables["brush.F_s"].start == "50.0"
    assert variables["brush.F_s"].unit == "N" and variables["brush.F_s"].description
    assert variables["platform.X_start"].causality == "parameter"
    assert variables["solver_step"].start == repr(STEP)
    assert variables["platform.position[1]"].causality == "output"
    assert variables["platform.X"].causality == "local"
    outputs = [u.variable.name for u in md.outputs]
    assert outputs == [v.name for v in md.modelVariables if v.causality == "output"]
    assert all(u.dependencies == [] for u in md.outputs)  # no FMU inputs in the closed loop
    assert [u.variable.name for u in md.initialUnknowns] == outputs
    assert md.defaultExperiment.stopTime == str(STOP)
    assert md.defaultExperiment.stepSize == str(STEP)


@pytest.mark.parametrize("version", [2, 3])
def test_declarations_say_what_the_fmu_accepts(unpacked, loop_fmus, version):
    variables = {v.name: v for v in _description(unpacked[version]).modelVariables}
    # FMI bounds are inclusive: an exclusive bound 0 is declared as the smallest double above
    tiny = math.nextafter(0.0, 1.0)
    for name in ("solver_step", "brush.D_X", "brush.W", "motor.tau_max"):
        assert float(variables[name].min) == tiny, name
    # flags that only jump between constants are discrete, the rest continuous
    for name in ("motor.at_limit[1]", "motor.at_limit[2]", "brush.contact_case",
                 "brush.wall_side", "tracker.guard_active"):
        assert variables[name].variability == "discrete", name
    assert variables["platform.position[1]"].variability == "continuous"
    assert variables["brush.F_s"].variability == "fixed"
    # the FMU takes the declared minimum and refuses the bound itself
    comp = fmu.load(loop_fmus[version], "loop")
    comp.set_parameters(solver_step=tiny)
    comp.setup(0.0)  # fmiSetReal/fmi3SetFloat64 of the declared min: no Error
    comp.terminate()
    with pytest.raises(ParameterError, match=r"'solver_step' = 0.0 \[s\] must be >= 5e-324"):
        comp.set_parameters(solver_step=0.0)


def test_derivative_units_use_the_standard_syntax(workdir):
    path = export(SkidSteerPlatform("platform"), workdir / "platform_units.fmu", binary=False,
                  model_exchange=True)
    md = fmpy.read_model_description(str(path))
    units = {v.name: v.unit for v in md.modelVariables}
    for state in ("platform.p1", "platform.p2", "platform.X"):
        der = units[f"der({state})"]
        assert ".s" not in der and "/s" in der, der
        assert parse_unit(der).exponents == (parse_unit(units[state]) * parse_unit("1/s")).exponents
    assert units["der(platform.p1)"] == "m/s2"


@pytest.mark.parametrize("version", [2, 3])
def test_output_dependencies_from_feedthrough(workdir, version):
    # per element: tau[i] = n * sat(tau_cmd[i] / n) depends on tau_cmd[i] only
    path = export(MotorSaturation("motor"), workdir / f"motor{version}.fmu", fmi_version=version)
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert deps["motor.tau[1]"] == ["motor.tau_cmd[1]"]
    assert deps["motor.tau[2]"] == ["motor.tau_cmd[2]"]
    assert deps["motor.at_limit[2]"] == ["motor.tau_cmd[2]"]
    lagged = export(MotorSaturation("motor", lag=True), workdir / f"motor_lag{version}.fmu",
                    fmi_version=version)
    md = fmpy.read_model_description(str(lagged))
    assert all(u.dependencies == [] for u in md.outputs if u.variable.name.startswith("motor.tau["))


def _initial_unknowns(path):
    """{unknown name: [known names] or None where the attribute is absent} from the XML."""
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    ms = root.find("ModelStructure")
    if root.get("fmiVersion").startswith("3"):
        names = {v.get("valueReference"): v.get("name") for v in root.find("ModelVariables")}
        unknowns = [(u.get("valueReference"), u.get("dependencies"))
                    for u in ms.findall("InitialUnknown")]
    else:
        names = {str(k): v.get("name")
                 for k, v in enumerate(root.find("ModelVariables").findall("ScalarVariable"), 1)}
        unknowns = [(u.get("index"), u.get("dependencies"))
                    for u in ms.find("InitialUnknowns").findall("Unknown")]
    return {names[vr]: None if deps is None else [names[d] for d in deps.split()]
            for vr, deps in unknowns}


@pytest.mark.parametrize("version", [2, 3])
def test_initial_unknowns_list_their_true_dependencies(workdir, version):
    # in Initialization Mode the knowns are the inputs and the initial="exact" variables (the
    # parameters, with the states' start parameters): tau[i] = n sat(tau_cmd[i] / n) at start
    path = export(MotorSaturation("motor"), workdir / f"motor_init{version}.fmu",
                  fmi_version=version)
    assert validate_fmu(str(path)) == []
    deps = _initial_unknowns(path)
    assert set(deps) == {f"motor.{p}[{i}]" for p in ("tau", "at_limit") for i in (1, 2)}
    assert deps["motor.tau[1]"] == ["motor.tau_max", "motor.gear_ratio", "motor.tau_cmd[1]"]
    assert deps["motor.at_limit[2]"] == ["motor.tau_max", "motor.gear_ratio", "motor.tau_cmd[2]"]
    lagged = export(MotorSaturation("motor", lag=True), workdir / f"motor_lag_init{version}.fmu",
                    fmi_version=version)
    deps = _initial_unknowns(lagged)  # the lagged torque is a state: its start parameter
    assert deps["motor.tau[1]"] == ["motor.gear_ratio", "motor.tau_motor_1_start"]
    md = fmpy.read_model_description(str(path))  # fmpy reads the same lists
    by_name = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}
    assert by_name["motor.tau[1]"] == ["motor.gear_ratio", "motor.tau_cmd[1]", "motor.tau_max"]


def test_initial_dependencies_make_no_algebraic_loop_of_the_blocks(workdir):
    # each block of the loop exported on its own, as in an SSP: an output whose initial value
    # depended on every input (the attribute absent) would close a loop through the
    # connections (tracker -> motor -> platform -> tracker); the true lists close none
    system = duct_cleaning("reproduction")
    graph: dict[str, set] = {}
    for cname, comp in system.components.items():
        deps = _initial_unknowns(export(comp.block, workdir / f"block_{cname}.fmu",
                                        binary=False))
        assert all(d is not None for d in deps.values()), cname
        for out, knowns in deps.items():
            for known in knowns:
                graph.setdefault(known, set()).add(out)
    def elements(ref, kind):  # the element names a connection end covers
        block = system.components[ref.component].block
        port = getattr(block, kind)[ref.port]
        first = ref.slice.start - getattr(block, kind[:-1] + "_slices")[ref.port].start
        return [f"{ref.component}.{e}" for e in port.elements][first:first + len(
            range(*ref.slice.indices(10 ** 6)))]

    for con in system.connections:
        for a, b in zip(elements(con.source_ref, "outputs"), elements(con.target_ref, "inputs")):
            graph.setdefault(a, set()).add(b)
    tracker_inputs = {f"tracker.{e}" for p in system.components["tracker"].block.inputs.values()
                      for e in p.elements}
    assert tracker_inputs & set(graph), "the connections reach the tracker's inputs"
    state: dict[str, int] = {}

    def visit(node, path):  # depth-first search for a cycle
        state[node] = 1
        for nxt in graph.get(node, ()):
            if state.get(nxt) == 1:
                raise AssertionError(f"algebraic loop: {' -> '.join(path + [nxt])}")
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in list(graph):
        if node not in state:
            visit(node, [node])


#: listed initial dependencies of the loop's continuous outputs that a perturbation at t = 0
#: cannot show: factors that vanish at the start, branches the start does not take
QUIET_AT_START = {
    "tracker.kp": "multiplies the tracking error, zero at the start",
    "reference.vx": "multiplies t = 0 in the reference",
    "reference.vy": "multiplies t = 0 in the reference",
    "brush.period": "divides t = 0 in the arm angle",
    "brush.D_X": "the side wall's reaction, switched off (wall_reaction = 0)",
    "brush.D_Y": "the top case (CASE II), not the start's",
    "brush.dy": "the top case (CASE II), not the start's",
    "tracker.p1_min": "the guard's threshold, not reached at the start speed",
    "motor.tau_max": "the limit, not reached: tau = n sat(cmd / n) = cmd",
    "motor.gear_ratio": "cancels below the limit: tau = n (cmd / n)",
}


@pytest.mark.parametrize("version", [2, 3])
def test_initial_dependencies_are_real_by_perturbation(loop_fmus, unpacked, version):
    # the closed loop has no inputs: its outputs' initial values depend on parameters only.
    # Each parameter in turn, perturbed before initialization: an output that moves lists it
    # (the lists are complete); a continuous one that lists it moves, but for the reasons
    # above (the discrete flags only jump at thresholds)
    folder = unpacked[version]
    deps = _initial_unknowns(loop_fmus[version])
    md = _description(folder)
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert sorted(deps) == sorted(outputs)
    params = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    continuous = {v.name for v in md.modelVariables if v.variability == "continuous"}

    def initial(values):
        s = Slave(folder, "perturbed")
        try:
            s.initialize(**values)
            return dict(zip(outputs, s.get(*outputs)))
        finally:
            s.close()

    base = initial({})
    checked = 0
    for known, value in params.items():
        try:
            moved = initial({known: value * 1.01 + 1e-3 if value >= 0 else value * 1.01})
        except FMICallException:
            continue  # out of the parameter's range (an integer code): refused, as it should
        checked += 1
        for out in outputs:
            listed = known in deps[out]
            if moved[out] != base[out]:
                assert listed, f"{out} moves with {known}, which it does not list"
            elif listed and out in continuous:
                assert known in QUIET_AT_START, f"{out} lists {known} but does not move with it"
    assert checked >= len(params) - 5  # a few integer codes refuse the perturbed value
    assert len(deps["tracker.tau_cmd[1]"]) > 30  # the loop's feedthrough, through the brush


# -- running the FMUs in other hosts -----------------------------------------------------------
@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_equals_monolithic(loop_fmus, reference, version):
    result = fmpy.simulate_fmu(str(loop_fmus[version]), stop_time=STOP, step_size=STEP,
                               output_interval=STEP,
                               output=[n for n in reference.dtype.names[1:]])
    assert_same(result, reference, reference.dtype.names[1:])


def test_parameters_and_solver_step(loop_fmus):
    # a parameter set in the FMU equals the same parameter in the Python system, and a
    # communication step of 10 solver steps equals the monolithic engine with 10 substeps
    system = duct_cleaning("reproduction", F_s=20.0)
    ref = make_engine(system, "monolithic", substeps=10).run(0, 0.5, 1e-2,
                                                             record=["tracker.error"])
    result = fmpy.simulate_fmu(str(loop_fmus[2]), stop_time=0.5, step_size=1e-2,
                               output_interval=1e-2, start_values={"brush.F_s": 20.0},
                               output=["tracker.error[1]", "tracker.error[2]"])
    assert_same(result, ref, ["tracker.error[1]", "tracker.error[2]"])


def test_libcosim_equals_monolithic(loop_fmus, reference):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_step_size(step_size=int(round(STEP * 1e9)))  # ns
    index = execution.add_local_slave(
        local_slave=CosimLocalSlave(fmu_path=str(loop_fmus[2]), instance_name="loop"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    names = ["platform.position[1]", "platform.position[2]", "platform.heading",
             "tracker.error[1]", "tracker.error[2]", "motor.tau[1]"]
    vrs = [refs[n] for n in names]
    n_steps = 500  # 0.5 s
    rows = []
    for _ in range(n_steps):
        execution.step(1)
        rows.append(observer.last_real_values(index, vrs))
    rows = np.array(rows)
    for j, name in enumerate(names):
        expected = reference[name][1:n_steps + 1]
        scale = np.max(np.abs(expected))
        assert np.max(np.abs(rows[:, j] - expected)) <= 1e-9 * scale, name


def test_c_host_without_python_equals_monolithic(unpacked, c_host, reference):
    folder = unpacked[2]
    md = _description(folder)
    names = ["platform.position[1]", "platform.position[2]", "tracker.error[1]",
             "tracker.error[2]", "platform.p1"]
    out = subprocess.run([str(c_host), "run", str(_binary(folder, 2)), md.guid, "0.5",
                          repr(STEP), *[str(_vr(md, n)) for n in names]],
                         capture_output=True, text=True, check=True)
    rows = np.array([[float(x) for x in line.split(",")] for line in out.stdout.splitlines()])
    assert len(rows) == 501
    for j, name in enumerate(names, start=1):
        expected = reference[name][:501]
        assert np.max(np.abs(rows[:, j] - expected)) <= 1e-9 * np.max(np.abs(expected)), name


def test_c_host_call_sequence_misuse_returns_errors(unpacked, blowup_unpacked, c_host):
    # wrong call sequences, NULL pointers, FMU states of another model, damaged or holding
    # inf, and a doStep of 9.99e5 s (1e9 RK4 steps): each an error with a message, no crash
    out = subprocess.run([str(c_host), *_misuse_args(unpacked, blowup_unpacked, 2)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "misuse ok" in out.stdout
    for message in ["is not allowed in state 'instantiated'", "parameter brush.F_s is fixed",
                    "communication point 0.5 s is not the FMU's time 0 s",
                    "fmi2GetDirectionalDerivative: a NULL array (unknowns)",
                    "fmi2SerializedFMUstateSize: size is NULL",
                    "fmi2SerializeFMUstate: a NULL buffer",
                    "its checksum does not match (damaged)",
                    "fmi2SetFMUstate: it belongs to another model (identity differs)",
                    "fmi2SetFMUstate: refused FMU state for blowup: it holds a time or values "
                    "that are not finite",
                    "needs 9.99e+08 RK4 substeps of solver_step = 0.001 s, more than "
                    "max_substeps = 1e+06"]:
        assert message in out.stderr, message


def test_c_host_fmi3_misuse_returns_errors(unpacked, blowup_unpacked, c_host):
    out = subprocess.run([str(c_host), *_misuse_args(unpacked, blowup_unpacked, 3)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "misuse3 ok" in out.stdout
    for message in ["fmi3GetDirectionalDerivative: a NULL array",
                    "fmi3GetNumberOfContinuousStates: nContinuousStates is NULL",
                    "fmi3SerializedFMUStateSize: size is NULL",
                    "its checksum does not match (damaged)",
                    "fmi3SetFMUState: it belongs to another model",
                    "it holds a time or values that are not finite", "max_substeps = 1e+06"]:
        assert message in out.stderr, message


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
def test_c_host_misuse_under_address_and_undefined_behaviour_sanitizers(
        unpacked, blowup_unpacked, workdir, version):
    cc = build.find_compiler()
    flags = ["-std=c99", "-O1", "-g", "-fsanitize=address,undefined",
             "-fno-sanitize-recover=all", "-ffp-contract=off"]
    probe = subprocess.run([cc, *flags, "-x", "c", "-", "-o", str(workdir / "probe")],
                           input="int main(void) { return 0; }\n", capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"{cc} cannot build with -fsanitize=address,undefined: {probe.stderr[-200:]}")
    libs = {}
    for name, folder in (("loop", unpacked[version]), ("blowup", blowup_unpacked[version])):
        sources = sorted((folder / "sources").glob("*.c"))  # what a tool rebuilds from
        libs[name] = build.compile_shared(sources, workdir / f"san_{name}{version}.so",
                                          [folder / "sources"], cc, extra_flags=flags)
    host = workdir / "host_san"
    subprocess.run([cc, *flags, "-Wall", "-Wextra", "-Werror", *HOST_INCLUDES,
                    str(TESTS / "c_host" / "host.c"), "-o", str(host), "-ldl"], check=True,
                   capture_output=True, text=True)
    out = subprocess.run([str(host), *_misuse_args(unpacked, blowup_unpacked, version,
                                                   libs["loop"], libs["blowup"])],
                         capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, HOST_QUIET="1",
                                  ASAN_OPTIONS="detect_leaks=1:abort_on_error=0"))
    assert out.returncode == 0, out.stderr[-3000:]
    assert "ERROR: AddressSanitizer" not in out.stderr and "runtime error" not in out.stderr


def test_c_host_two_instances_do_not_disturb_each_other(unpacked, c_host):
    folder = unpacked[2]
    md = _description(folder)
    out = subprocess.run([str(c_host), "two", str(_binary(folder, 2)), md.guid, "0.3",
                          repr(STEP), str(_vr(md, "tracker.kp")), "40",
                          str(_vr(md, "tracker.error[1]"))],
                         capture_output=True, text=True, env={"HOST_QUIET": "1"})
    assert out.returncode == 0, out.stderr
    first, second = map(float, out.stdout.split()[2:4])
    assert first != second  # different gains really give different runs


@pytest.mark.slow
@pytest.mark.needs_valgrind
def test_valgrind_1000_instances_no_leak(unpacked, c_host):
    folder = unpacked[2]
    out = subprocess.run(["valgrind", "--leak-check=full", "--errors-for-leak-kinds=definite,"
                          "indirect,possible", "--error-exitcode=3", "-q", str(c_host), "loop",
                          str(_binary(folder, 2)), _description(folder).guid, "1000"],
                         capture_output=True, text=True, env={"HOST_QUIET": "1"})
    assert out.returncode == 0, out.stderr
    assert "loop ok 1000" in out.stdout
    assert "definitely lost" not in out.stderr


# -- substeps of a communication step ----------------------------------------------------------
@pytest.mark.parametrize("how", ["fmpy", "omsimulator"])
def test_substeps_do_not_depend_on_the_hosts_rounding_of_h(workdir, how):
    # h = t[k+1] - t[k] misses dt by up to eps |t|; one substep must stay one substep at every
    # t up to 1e4 s. With solver_step 0.2 s, one RK4 step and two differ by 2.5e-6 relative.
    dt = 0.2
    path = export(Decay("d"), workdir / f"decay_{how}.fmu", fmi_version=2, step=dt)
    folder = workdir / f"decay_{how}"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    s = Slave(folder)
    vr = s.vr("d.y")
    slips, off = [], 0
    for start in (0.0, 1.0, 8.5, 16.1, 100.0, 999.7, 4321.0, 9999.9):
        s.fmu.reset()
        s.fmu.setupExperiment(startTime=start)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        times = host_times(start, dt, 40, how)
        x = 1.0
        for t0, t1 in zip(times, times[1:]):
            h = t1 - t0
            off += h != dt  # what is being tested: the host's h is not dt
            s.fmu.doStep(currentCommunicationPoint=t0, communicationStepSize=h)
            y = s.fmu.getReal([vr])[0]
            if abs(y - rk4_factor(-h) * x) > 1e-13 * x:
                slips.append((t0, h, y / x))
            x = y
        for k, n in ((2, 2), (1.5, 2), (3, 3)):  # h near k dt: n substeps of h / n
            t0 = times[-1]
            h = (t0 + k * dt) - t0
            s.fmu.doStep(currentCommunicationPoint=t0, communicationStepSize=h)
            times.append(t0 + h)
            y = s.fmu.getReal([vr])[0]
            assert abs(y - rk4_factor(-h / n) ** n * x) <= 1e-13 * x, (start, k)
            x = y
    assert off > 200 and slips == []
    s.close()


def test_fmu_at_a_step_with_a_long_decimal_equals_compiled_engine(workdir):
    # step 1/600 (0.0016666666666666668): 1.5e20 ticks per minute in the compiled engine's
    # clock; the FMU only sees the host's t and h as doubles, one substep each
    system = System("decay")
    system.add(Decay("d"))
    step = 1 / 600
    path = export(system, workdir / "decay600.fmu", fmi_version=2, step=step, stop_time=10.0)
    result = fmpy.simulate_fmu(str(path), stop_time=10.0, step_size=step, output_interval=step,
                               output=["d.y"])
    reference = system.simulate(0, 10.0, step, engine="compiled")
    assert len(result) == len(reference) == 6001 and reference["time"][-1] == 10.0
    assert np.max(np.abs(result["time"] - reference["time"])) < 1e-13
    assert np.max(np.abs(result["d.y"] - reference["d.y"]) / reference["d.y"]) < 1e-12
    assert abs(reference["d.y"][-1] / math.exp(-10.0) - 1) < 1e-9  # RK4 at h = 1/600


def drive_accumulating(folder, stop, dt, names):
    """OMSimulator's way: time accumulated (t += dt), h = the next point - t. Rows of time
    and ``names`` after every step."""
    s = Slave(folder)
    s.initialize()
    vrs = [s.vr(n) for n in names]
    rows, t = [[0.0, *s.fmu.getReal(vrs)]], 0.0
    while t < stop - dt / 2:
        t_next = t + dt
        s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=t_next - t)
        t = t_next
        rows.append([t, *s.fmu.getReal(vrs)])
    s.close()
    return np.array(rows)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["fmpy", "omsimulator"])
def test_loop_fmu_60_s_in_hosts_equals_compiled_engine(workdir, how):
    # 60 s of 1 ms steps: fmpy's h = (n+1) dt - n dt and OMSimulator's accumulated times
    # both stay at one substep per step, so every output at every step equals the compiled
    # engine's to 1e-9 relative (2.9e-3 apart when rounding made 22,176 of fmpy's steps take
    # two substeps)
    system = duct_cleaning("reproduction")
    path = workdir / "loop60.fmu"
    if not path.exists():
        export(system, path, fmi_version=2, step=STEP, stop_time=60.0)
    names = [f"{c}.{e}" for c, comp in system.components.items() for p in comp.outputs
             for e in comp.outputs[p].elements]
    reference = system.simulate(0, 60.0, STEP, engine="compiled", record=names)
    if how == "fmpy":
        result = fmpy.simulate_fmu(str(path), stop_time=60.0, step_size=STEP,
                                   output_interval=STEP, output=names)
        times, values = result["time"], np.column_stack([result[n] for n in names])
    else:
        folder = workdir / "loop60"
        if not folder.exists():
            with zipfile.ZipFile(path) as zf:
                zf.extractall(folder)
        rows = drive_accumulating(folder, 60.0, STEP, names)
        times, values = rows[:, 0], rows[:, 1:]
    assert len(times) == len(reference) == 60001
    # OMSimulator's accumulated time drifts (-4.9e-11 s at 60 s; fmpy's n dt is within an
    # ulp) and the FMU follows the host's time: a signal then also differs by at most its
    # steepest slope times the drift
    drift = float(np.max(np.abs(times - reference["time"])))
    assert drift < (1e-10 if how == "omsimulator" else 1e-14)
    for j, n in enumerate(names):
        ref = reference[n]
        slope = float(np.max(np.abs(np.diff(ref)))) / STEP
        err = float(np.max(np.abs(values[:, j] - ref)))
        assert err <= 1e-9 * max(float(np.max(np.abs(ref))), 1e-300) + 2 * slope * drift, n


# -- FMI services -------------------------------------------------------------------------------
@pytest.mark.parametrize("version", [2, 3])
def test_fmu_state_get_set_and_serialize(unpacked, version):
    s = Slave(unpacked[version])
    s.initialize()
    for _ in range(100):
        s.step(STEP)
    state = s.fmu.getFMUState() if version == 3 else s.fmu.getFMUstate()
    blob = (s.fmu.serializeFMUState if version == 3 else s.fmu.serializeFMUstate)(state)
    t_saved = s.t
    for _ in range(50):
        s.step(STEP)
    after = s.get("platform.X", "tracker.error[1]")
    restored = (s.fmu.deserializeFMUState if version == 3 else s.fmu.deSerializeFMUstate)(blob)
    (s.fmu.setFMUState if version == 3 else s.fmu.setFMUstate)(restored)
    s.t = t_saved
    for _ in range(50):
        s.step(STEP)
    assert s.get("platform.X", "tracker.error[1]") == after  # bit-identical replay
    s.close()


@pytest.mark.parametrize("version", [2, 3])
def test_directional_derivatives_equal_exact_jacobians(workdir, version):
    block = SkidSteerPlatform("platform")
    path = export(block, workdir / f"platform{version}.fmu", fmi_version=version)
    folder = workdir / f"platform{version}"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    s = Slave(folder)
    u = {"platform.tau[1]": 0.3, "platform.tau[2]": -0.2, "platform.dFz[1]": 4.0,
         "platform.dFz[2]": -1.0, "platform.dFz[3]": 2.0, "platform.dFz[4]": 0.5,
         "platform.dFy[1]": 0.7, "platform.dFy[2]": 0.0, "platform.dFy[3]": -0.4,
         "platform.dFy[4]": 1.1}
    s.initialize(**{"platform.p1_start": 0.2, "platform.p2_start": -0.01})
    s.set(u)
    for _ in range(20):
        s.step(1e-3)
    x = np.array(s.get("platform.X", "platform.Y", "platform.phi", "platform.p1", "platform.p2"))
    A, B, C, D = block.jacobians(s.t, x, np.array(list(u.values())))
    out_names = [f"platform.{e}" for p in block.equations.outputs for e in p.elements]
    state_names = [f"platform.{e}" for s_ in block.equations.states for e in s_.elements]
    for j, known in enumerate(list(u)):
        got = s.directional(out_names, [known], [1.0])
        assert np.allclose(got, D[:, j], rtol=1e-12, atol=1e-12), known
    for j, known in enumerate(state_names):
        got = s.directional(out_names, [known], [1.0])
        assert np.allclose(got, C[:, j], rtol=1e-12, atol=1e-12), known
    assert np.any(D != 0) and np.any(C != 0)
    s.close()


def test_directional_derivative_chain_rule_through_connections(workdir):
    # motor a -> (gain 2) -> motor b: d b.tau / d a.tau_cmd = 2 below both limits, 0 when
    # a saturates (d sat/du = 0 outside the limits)
    system = System("chain")
    system.add(MotorSaturation("a", gear_ratio=2.0, tau_max=1.0))
    system.add(MotorSaturation("b", gear_ratio=1.0, tau_max=10.0))
    system.connect("a.tau", "b.tau_cmd", gain=2.0)
    path = export(system, workdir / "chain.fmu", fmi_version=2)
    assert validate_fmu(str(path)) == []
    folder = workdir / "chain"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    s = Slave(folder)
    s.initialize(**{"a.tau_cmd[1]": 0.5, "a.tau_cmd[2]": 5.0})
    got = s.directional(["b.tau[1]", "b.tau[2]"], ["a.tau_cmd[1]"], [1.0])
    assert got == [2.0, 0.0]
    got = s.directional(["b.tau[1]", "b.tau[2]"], ["a.tau_cmd[2]"], [1.0])
    assert got == [0.0, 0.0]  # a.tau_cmd[2] / 2 = 2.5 > tau_max: saturated
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in s.md.outputs}
    assert deps["b.tau[2]"] == ["a.tau_cmd[2]"]
    s.close()


def test_non_finite_state_stops_with_error(workdir):
    system = System("blowup")
    system.add(Blowup("b"))
    path = export(system, workdir / "blowup.fmu", fmi_version=2, step=1e-2)
    folder = workdir / "blowup"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    s = Slave(folder)
    s.initialize()
    with pytest.raises(FMICallException, match="fmi2DoStep failed"):
        for _ in range(200):
            s.step(1e-2)
    assert 1.0 <= s.t <= 1.2  # x = 1/(1 - t) overflows just after t = 1
    assert MESSAGES[-1] == f"fmi2DoStep: b.y is inf at t = {s.t + 0.005:g} s"  # stage time
    with pytest.raises(FMICallException, match="fmi2DoStep failed"):
        s.step(1e-2)  # the instance is in the error state now
    assert MESSAGES[-1] == "fmi2DoStep is not allowed in state 'error'"
    s.fmu.freeInstance()


def test_bad_parameter_value_is_refused(unpacked):
    s = Slave(unpacked[2])
    with pytest.raises(FMICallException, match="fmi2SetReal failed"):
        s.set({"solver_step": -1.0})
    with pytest.raises(FMICallException, match="fmi2SetReal failed"):
        s.set({"brush.F_s": math.nan})
    s.initialize()
    assert s.get("solver_step") == [STEP]
    s.close()


# -- export errors ------------------------------------------------------------------------------
def test_export_errors_name_the_fault(workdir):
    system = duct_cleaning("reproduction")
    with pytest.raises(ExportError, match="cannot expose input tracker.position\\[1\\]: it is "
                       "connected to platform.position\\[1\\]"):
        export(system, workdir / "bad.fmu", exposed_inputs=["tracker.position"])
    with pytest.raises(ExportError, match="exposed output 'platform.nothing'"):
        export(system, workdir / "bad.fmu", exposed_outputs=["platform.nothing"])
    with pytest.raises(ExportError, match="fmi_version must be 2 or 3"):
        export(system, workdir / "bad.fmu", fmi_version=4)
    with pytest.raises(ExportError, match="must end in .fmu"):
        export(system, workdir / "bad.zip")
    open_loop = System("open")
    open_loop.add(MotorSaturation("m"))
    with pytest.raises(ExportError, match="inputs neither connected, fixed nor exposed: "
                       "m.tau_cmd\\[1\\], m.tau_cmd\\[2\\]"):
        export(open_loop, workdir / "bad.fmu", exposed_inputs=[])
    with pytest.raises(ExportError, match="solver step must be a positive"):
        export(open_loop, workdir / "bad.fmu", step=0.0)


def test_fixed_inputs_become_parameters_and_exposed_subsets(workdir):
    system = System("fixed")
    system.add(MotorSaturation("m", gear_ratio=1.0, tau_max=1.0))
    system.set_input("m.tau_cmd[1]", 0.25)
    path = export(system, workdir / "fixed.fmu", exposed_outputs=["m.tau"])
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    variables = {v.name: v for v in md.modelVariables}
    assert variables["m.tau_cmd[1]"].causality == "parameter"
    assert variables["m.tau_cmd[2]"].causality == "input"
    assert variables["m.at_limit[1]"].causality == "local"
    result = fmpy.simulate_fmu(str(path), stop_time=0.01, step_size=1e-3,
                               start_values={"m.tau_cmd[1]": 0.5, "m.tau_cmd[2]": 3.0})
    assert np.all(result["m.tau[1]"] == 0.5) and np.all(result["m.tau[2]"] == 1.0)


# -- command line -------------------------------------------------------------------------------
def test_cli_export(workdir, capsys):
    from cosim.cli import main
    out = workdir / "cli" / "tracker.fmu"
    assert main(["export", "tracker", "--fmi-version", "3", "--out", str(out)]) == 0
    assert validate_fmu(str(out)) == []
    md = fmpy.read_model_description(str(out))
    assert {v.name for v in md.modelVariables if v.causality == "input"} >= {
        "tracker.position[1]", "tracker.zd_dddot[2]", "tracker.dFz[4]"}
    assert "wrote" in capsys.readouterr().out
    loop = workdir / "cli" / "loop.fmu"
    assert main(["export", "duct-cleaning", "--out", str(loop), "--sources-only",
                 "--outputs", "tracker.error", "platform.position"]) == 0
    md = fmpy.read_model_description(str(loop))
    assert [v.name for v in md.modelVariables if v.causality == "output"] == [
        "tracker.error[1]", "tracker.error[2]", "platform.position[1]", "platform.position[2]"]
    assert md.defaultExperiment.stopTime == "60.0"
    with zipfile.ZipFile(loop) as zf:
        assert not any(n.startswith("binaries/") for n in zf.namelist())
    assert main(["export", "duct-cleaning", "--out", str(loop), "--outputs", "tracker.nope"]) == 2
    assert "tracker has no output 'nope'" in capsys.readouterr().err
    motor = workdir / "cli" / "motor_me.fmu"
    assert main(["export", "motor", "--fmi-version", "3", "--model-exchange",
                 "--out", str(motor)]) == 0
    assert validate_fmu(str(motor)) == []
    assert fmpy.read_model_description(str(motor)).modelExchange is not None


def test_fmi3_two_instances_and_misuse(unpacked, reference):
    # two instances of the FMI 3.0 binary in this process, stepped alternately, one with
    # another gain: the default one still equals the monolithic run
    first, second = Slave(unpacked[3], "first"), Slave(unpacked[3], "second")
    with pytest.raises(FMICallException, match="fmi3DoStep failed"):
        first.step(STEP)  # before initialization
    assert MESSAGES[-1] == "fmi3DoStep is not allowed in state 'instantiated'"
    first.t = 0.0
    with pytest.raises(FMICallException, match="fmi3GetFloat64 failed"):
        first.get("tracker.error[1]")  # in the instantiated state
    first.initialize()
    second.initialize(**{"tracker.kp": 40.0})
    with pytest.raises(FMICallException, match="fmi3SetFloat64 failed"):
        first.set({"tracker.kp": 10.0})  # fixed parameter after initialization
    a, b = [], []
    for _ in range(200):
        second.step(STEP)
        first.step(STEP)
        a.append(first.get("tracker.error[1]", "time"))
        b.append(second.get("tracker.error[1]")[0])
    a = np.array(a)
    expected = reference["tracker.error[1]"][1:201]
    assert np.max(np.abs(a[:, 0] - expected)) <= 1e-9 * np.max(np.abs(expected))
    assert np.allclose(a[:, 1], reference["time"][1:201], rtol=0, atol=1e-12)
    assert np.max(np.abs(np.array(b) - expected)) > 1e-6
    first.close()
    second.close()


# -- model exchange (opt-in) --------------------------------------------------------------------
@pytest.mark.parametrize("version", [2, 3])
def test_model_exchange_with_cvode_follows_exact_error_dynamics(workdir, version):
    from test_compiled_engine import _exact_error
    system = duct_cleaning("exact", F_s=0.0)  # exact model, no load: e''' + 4e'' + 28e' + 75e = 0
    path = export(system, workdir / f"loop_me{version}.fmu", fmi_version=version, step=STEP,
                  stop_time=3.0, model_exchange=True)
    assert validate_fmu(str(path)) == []
    r = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", stop_time=3.0,
                          output_interval=0.1, relative_tolerance=1e-10,
                          output=["tracker.error[1]", "tracker.error[2]"])
    exact = _exact_error(system, r["time"])
    assert np.max(np.abs(exact)) > 1e-3
    for i in range(2):
        assert np.max(np.abs(r[f"tracker.error[{i + 1}]"] - exact[:, i])) < 1e-7


def test_model_exchange_derivatives_and_their_dependencies(workdir):
    from fmpy.fmi2 import FMU2Model
    block = SkidSteerPlatform("platform")
    path = export(block, workdir / "platform_me.fmu", model_exchange=True)
    assert validate_fmu(str(path)) == []
    folder = workdir / "platform_me"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    md = _description(folder)
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.derivatives}
    # X' = p1 cos(phi) - p2 sin(phi), phi' = -p2 / d: structure read off the equations
    assert deps["der(platform.X)"] == ["platform.p1", "platform.p2", "platform.phi"]
    assert deps["der(platform.phi)"] == ["platform.p2"]
    assert "platform.tau[1]" in deps["der(platform.p1)"]
    assert {u.variable.name for u in md.initialUnknowns} >= {"platform.X", "der(platform.X)"}
    model = FMU2Model(guid=md.guid, unzipDirectory=str(folder),
                      modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
    callbacks = fmi2_callbacks()
    model.instantiate(callbacks=callbacks)
    model.setupExperiment(startTime=0.0)
    model.enterInitializationMode()
    model.exitInitializationMode()
    model.newDiscreteStates()
    model.enterContinuousTimeMode()
    x = np.array([0.1, -0.2, 0.7, 0.3, -0.02])
    u = np.array([0.4, -0.1, 1.0, 2.0, 0.5, -0.5, 0.3, 0.0, -0.2, 0.1])
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    model.setTime(0.25)
    model.setContinuousStates(x.ctypes.data_as(fmpy.fmi2.POINTER(fmpy.fmi2.fmi2Real)), len(x))
    model.setReal(inputs, list(u))
    dx = np.zeros(5)
    model.getDerivatives(dx.ctypes.data_as(fmpy.fmi2.POINTER(fmpy.fmi2.fmi2Real)), len(dx))
    assert np.allclose(dx, block.derivatives(0.25, x, u), rtol=1e-13, atol=1e-15)
    der_vr = [v.valueReference for v in md.modelVariables if v.name.startswith("der(")]
    assert np.allclose(model.getReal(der_vr), dx, rtol=0, atol=0)
    model.terminate()
    model.freeInstance()


def test_parameter_exposed_as_input(workdir):
    # the brush force as a time-varying FMU input: torques depend on it, the pose does not
    # (directly), and a constant input equals the Python run with that parameter value
    system = duct_cleaning("reproduction")
    path = export(system, workdir / "brush_input.fmu", exposed_inputs=["brush.F_s"],
                  exposed_outputs=["motor.tau", "platform.position"], stop_time=0.5)
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    variables = {v.name: v for v in md.modelVariables}
    assert variables["brush.F_s"].causality == "input" and variables["brush.F_s"].unit == "N"
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert deps["motor.tau[1]"] == ["brush.F_s"] and deps["platform.position[1]"] == []
    names = ["motor.tau[1]", "motor.tau[2]", "platform.position[1]"]
    signal = np.array([(0.0, 20.0), (0.5, 20.0)], dtype=[("time", float), ("brush.F_s", float)])
    result = fmpy.simulate_fmu(str(path), stop_time=0.5, step_size=STEP, output_interval=STEP,
                               input=signal, output=names)
    ref20 = duct_cleaning("reproduction", F_s=20.0).simulate(0, 0.5, STEP, engine="monolithic",
                                                             record=["motor.tau", "platform.position"])
    assert_same(result, ref20, names)
    switch = np.array([(0.0, 50.0), (0.25, 50.0), (0.25, 20.0), (0.5, 20.0)],
                      dtype=[("time", float), ("brush.F_s", float)])
    result = fmpy.simulate_fmu(str(path), stop_time=0.5, step_size=STEP, output_interval=STEP,
                               input=switch, output=names)
    ref50 = system.simulate(0, 0.5, STEP, engine="monolithic", record=["motor.tau"])
    before, after = result["time"] < 0.25 - 1e-9, result["time"] > 0.25 + 1e-9
    assert np.max(np.abs(result["motor.tau[1]"][before] - ref50["motor.tau[1]"][before])) < 1e-12
    assert np.max(np.abs(result["motor.tau[1]"][after] - ref50["motor.tau[1]"][after])) > 1e-3
    folder = workdir / "brush_input"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    s = Slave(folder)
    s.initialize()
    with pytest.raises(FMICallException, match="fmi2SetReal failed"):
        s.set({"brush.F_s": -1.0})  # an input keeps the parameter's bounds (F_s >= 0)
    assert "parameter brush.F_s = -1 is out of its range [0" in MESSAGES[-1]
    s.set({"brush.F_s": 30.0})  # settable in step mode, unlike a parameter
    with pytest.raises(FMICallException, match="fmi2GetDirectionalDerivative failed"):
        s.directional(["motor.tau[1]"], ["brush.F_s"], [1.0])
    assert "a parameter exposed as an input, are not provided" in MESSAGES[-1]
    s.close()


@pytest.mark.parametrize("version", [2, 3])
def test_round_trip_through_our_importer(workdir, reference, version):
    # an exported loop loaded back as one co-simulation component (fmu.load) runs like the
    # native blocks: export and import agree on names, units and the call sequence
    import fmu
    path = export(duct_cleaning("reproduction"), workdir / f"round_trip{version}.fmu",
                  fmi_version=version, exposed_outputs=["tracker.error", "platform.position"])
    system = System("wrapped")
    component = system.add(fmu.load(path, name="loop"))
    assert component.outputs["platform_position"].unit == "m"
    result = system.simulate(0, 0.5, STEP)
    for i in (1, 2):
        expected = reference[f"tracker.error[{i}]"][:501]
        got = result[f"loop.tracker_error[{i}]"]
        assert np.max(np.abs(got - expected)) <= 1e-9 * np.max(np.abs(expected))
