"""Faults of FMUs, in-process and isolated (``fmu.load(..., isolate=True)``, fmu/isolated.py),
and Ctrl-C during sweeps.

The fault-injection FMUs (tests/fmus/fault, built by the ``test_fmus`` fixture: no C compiler,
no test) integrate x' = u (u = 1: x = t) and y = 2 u until their fault at t = 0.5 s (the
doStep from 0.5 to 0.51 s), in exitInitializationMode or in the instantiate function.
"""
import fcntl
import gc
import json
import math
import os
import pty
import re
import signal
import struct
import subprocess
import sys
import tempfile
import termios
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import fmu
from blocks.ports import ParameterError
from cosim.results import NonFiniteError, SimulationError, read_csv
from fmu.ssp import hold_free_inputs, save_ssp
from cosim.sweeps import sweep
from cosim.system import System
from fmu.import_errors import (FMUCrashedError, FMUDiscardError, FMUError, FMULoadError,
                               FMUProcessError, FMUTerminatedError, FMUTimeoutError)
from helpers import run_cli as cli

ROOT = Path(__file__).resolve().parent.parent
VERSIONS = (2, 3)
STEP_TIMEOUT = 0.3

#: fault -> (error class, what its message says); the call is fmi<v>DoStep for all of them
STEP_FAULTS = {
    "segfault": (FMUCrashedError, "was killed by signal SIGSEGV (Segmentation fault)"),
    "abort": (FMUCrashedError, "was killed by signal SIGABRT"),
    "exit": (FMUCrashedError, "exited with status 0"),
    "sleep": (FMUTimeoutError, f"fmi{{v}}DoStep did not return within step_timeout = "
                               f"{STEP_TIMEOUT:g} s at t = 0.5 s (the step [0.5, 0.51] s); the "
                               f"process of fault_sleep{{v}}.fmu was stopped with SIGTERM"),
    "spin": (FMUTimeoutError, "stopped with SIGTERM"),
    "stubborn": (FMUTimeoutError, "killed with SIGKILL after 1 s (SIGTERM did not end it)"),
    "nan": (NonFiniteError, "fault.x is nan at t = 0.51 s"),
    "discard": (FMUDiscardError, "fmi{v}DoStep returned Discard at t = 0.5 s"),
    "error": (FMUError, "fmi{v}DoStep returned Error at t = 0.5 s"),
    "fatal": (FMUError, "fmi{v}DoStep returned Fatal at t = 0.5 s"),
}
#: the faults only a process of its own survives
PROCESS_FAULTS = ("segfault", "abort", "exit", "sleep", "spin", "stubborn")


def fault_system(path, isolate, **options):
    comp = fmu.load(path, isolate=isolate, **options)
    system = System("faulty")
    system.add(comp)
    system.set_input("fault.u", 1.0)
    return system, comp


def gone(pid) -> bool:
    """The process has ended and been reaped (no zombie left)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] == "X"
    except FileNotFoundError:
        return True


def our_zombies(wait: float = 3.0) -> list:
    """Zombies among this process's children and theirs (the isolation server's) that are
    still there after ``wait`` seconds (a child that has just ended is one for a moment)."""
    deadline = time.monotonic() + wait
    while True:
        found = _zombies()
        if not found or time.monotonic() > deadline:
            return found
        time.sleep(0.05)


def _zombies() -> list:
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        state, ppid = fields[0], int(fields[1])
        if state == "Z" and (ppid == os.getpid() or _parent(ppid) == os.getpid()):
            found.append(int(entry.name))
    return found


def _parent(pid) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError):
        return -1


def check_cleaned_up(pid, folder) -> None:
    deadline = time.monotonic() + 5
    while not gone(pid) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert gone(pid), f"child {pid} still there"
    assert not Path(folder).exists(), f"{folder} left behind"
    assert not our_zombies()


# -- the same component, in a process of its own -----------------------------------------------
def record_all(comp):
    names = [f"{comp.name}.{p}" for p in comp.outputs]
    return names + [f"{comp.name}.{s}" for s in comp.state_names if s not in comp.outputs]


@pytest.mark.parametrize("name, options", [
    ("gain2", {}), ("gain3", {}), ("integrator3", {}), ("vector3", {}),
    ("ball2", {"kind": "me"}), ("ball3", {"kind": "me"}), ("msd2", {"kind": "me"}),
    ("msd3", {"kind": "me", "solver": "cvode"}), ("stairstop2", {"kind": "me"})])
def test_isolated_runs_give_the_in_process_results_exactly(test_fmus, name, options):
    runs = []
    for isolate in (False, True):
        comp = fmu.load(test_fmus[name], isolate=isolate, **options)
        system = System("s")
        system.add(comp)
        hold_free_inputs(system)
        try:
            result = system.simulate(0.0, 4.0, 0.01, record=record_all(comp))
        except FMUTerminatedError as err:  # stairstop: at t = 3 s
            result = err.result
        runs.append((result, comp.event_times, comp.termination, comp))
    (plain, events, ended, a), (isolated, events_iso, ended_iso, b) = runs
    assert isolated.dtype == plain.dtype
    for column in plain.dtype.names:
        assert np.array_equal(isolated[column], plain[column], equal_nan=True), column
    assert events_iso == events and ended_iso == ended
    assert (b.inputs, b.outputs, b.feedthrough, b.input_slices, b.output_slices) == \
        (a.inputs, a.outputs, a.feedthrough, a.input_slices, a.output_slices)
    assert b.parameter_values() == a.parameter_values() and b.state_names == a.state_names
    b.close()
    assert b.pid is None


def test_feedback_loop_of_isolated_fmus_and_their_inputs(test_fmus):
    """Inputs that change every step (x' = -x + 1 through the gain and the integrator), both
    FMUs isolated, against both in-process; and the exact solution x = 1 - (1 - h)^n."""
    results = []
    for isolate in (False, True):
        s = System("loop")
        gain = s.add(fmu.load(test_fmus["gain2"], "gain", isolate=isolate))
        s.add(fmu.load(test_fmus["integrator2"], "integ", isolate=isolate))
        gain.set_parameters(k=-1.0)
        s.connect("integ.x", "gain.u")
        s.connect("gain.y", "integ.u")
        s.set_input("gain.n", 1)
        s.set_input("gain.enable", 1)
        s.set_input("gain.L", 0.0)
        results.append(s.simulate(0.0, 1.0, 0.01, record=["integ.x", "gain.y"]))
    plain, isolated = results
    assert np.array_equal(plain["integ.x"], isolated["integ.x"])
    assert np.array_equal(plain["gain.y"], isolated["gain.y"])
    n = np.arange(len(plain))
    # Gauss-Seidel, integrator first: x_{n+1} = x_n + h (1 - x_n)
    assert np.allclose(isolated["integ.x"], 1 - 0.99 ** n, rtol=0, atol=1e-12)


def test_compiled_engine_and_ssp_writer_say_an_isolated_fmu_is_the_cause(test_fmus, tmp_path):
    """Both need the FMU in this process: the message names the isolated FMU and the fix, not
    only "neither a native block nor an FMU"."""
    s = System("loop")
    s.add(fmu.load(test_fmus["gain2"], "gain", isolate=True))
    for key, value in (("n", 1), ("enable", 1), ("L", 0.0), ("u", 0.0)):
        s.set_input(f"gain.{key}", value)
    hint = r"'gain' is an FMU in a process of its own, fmu\.load\(isolate=True\)"
    with pytest.raises(ValueError, match=hint):
        s.simulate(0.0, 0.1, 0.01, engine="compiled")
    with pytest.raises(Exception, match=hint):
        save_ssp(s, tmp_path / "loop.ssp")
    assert s.simulate(0.0, 0.1, 0.01)["time"][-1] == pytest.approx(0.1)  # cosim still runs


@pytest.mark.parametrize("version", VERSIONS)
def test_jacobians_states_parameters_and_variables_cross_the_process(test_fmus, version):
    plain = fmu.load(test_fmus[f"msd{version}"], kind="me")
    iso = fmu.load(test_fmus[f"msd{version}"], kind="me", isolate=True)
    for comp in (plain, iso):
        comp.set_parameters(k=9.0)
        comp.setup(0.0)
        comp.u[:] = [0.5]
        comp.evaluate(0.0)
        for k in range(5):
            comp.do_step(0.01 * k, 0.01)
    for mine, theirs in zip(iso.jacobians(), plain.jacobians()):
        assert np.array_equal(mine, theirs) if not isinstance(mine, str) else mine == theirs
    assert iso.get_variable("k") == plain.get_variable("k") == 9.0
    probes_iso, probes = iso.probes(), plain.probes()
    assert {n: f() for n, f in probes_iso.items()} == {n: f() for n, f in probes.items()}
    # a state taken, the run continued, the state restored: the same steps again
    state = iso.get_state()
    ahead = []
    for k in range(5, 10):
        iso.do_step(0.01 * k, 0.01)
        iso.evaluate(0.01 * (k + 1))
        ahead.append(list(iso.y))
    iso.set_state(state)
    assert iso.time == pytest.approx(0.05)
    again = []
    for k in range(5, 10):
        iso.do_step(0.01 * k, 0.01)
        iso.evaluate(0.01 * (k + 1))
        again.append(list(iso.y))
    state.free()
    assert again == ahead
    with pytest.raises(ParameterError, match="no parameter or start value 'nope'"):
        iso.set_parameters(nope=1.0)
    with pytest.raises(ParameterError) as theirs:
        plain.set_parameters(k="x")
    with pytest.raises(ParameterError) as mine:
        iso.set_parameters(k="x")
    assert str(mine.value) == str(theirs.value)
    iso.terminate()
    iso.close()


def test_fmu_log_messages_reach_our_loggers(test_fmus, caplog):
    s = System("warn")
    comp = s.add(fmu.load(test_fmus["integrator2"], "int", isolate=True))
    comp.set_parameters(fail_time=0.05, fail_mode=3)  # Warning from the step crossing 0.05 s
    s.set_input("int.u", 1.0)
    with caplog.at_level("WARNING", logger="fmu"):
        s.simulate(0.0, 0.1, 0.01)
    warned = [r for r in caplog.records if r.name == "fmu.importer"]
    assert any("fmi2DoStep returned Warning at t = 0.04 s" in r.getMessage() for r in warned)
    assert any("passing fail_time=0.05" in line for line in comp.fmu_log)


# -- faults ---------------------------------------------------------------------------------
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("fault", ["nan", "discard", "error", "fatal"])
def test_in_process_faults_that_return_are_typed_errors(test_fmus, version, fault):
    cls, text = STEP_FAULTS[fault]
    system, _ = fault_system(test_fmus[f"fault_{fault}{version}"], False)
    with pytest.raises(cls, match=re.escape(text.format(v=version))) as info:
        system.simulate(0.0, 1.0, 0.01)
    result = info.value.result
    assert len(result) == 51 and result["time"][-1] == pytest.approx(0.5)
    assert np.allclose(result["fault.x"], result["time"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("version", VERSIONS)
def test_in_process_faults_at_initialization_and_instantiation(test_fmus, version):
    system, _ = fault_system(test_fmus[f"fault_init_error{version}"], False)
    with pytest.raises(FMUError, match=f"fmi{version}ExitInitializationMode returned Error "
                                       f"at t = 0 s") as info:
        system.simulate(0.0, 1.0, 0.01)
    assert len(info.value.result) == 1
    with pytest.raises(FMULoadError, match=r"fault \(fault_inst_null\d.fmu\): instantiation "
                                           r"failed"):
        fmu.load(test_fmus[f"fault_inst_null{version}"])


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("fault", list(STEP_FAULTS))
def test_isolated_fault_in_do_step_is_its_typed_error_with_the_results_so_far(
        test_fmus, version, fault):
    cls, text = STEP_FAULTS[fault]
    path = test_fmus[f"fault_{fault}{version}"]
    system, comp = fault_system(path, True, step_timeout=STEP_TIMEOUT)
    pid, folder = comp.pid, comp.folder
    with pytest.raises(cls) as info:
        system.simulate(0.0, 1.0, 0.01)
    err = info.value
    assert text.format(v=version) in str(err)
    result = err.result
    assert len(result) == 51 and result["time"][-1] == pytest.approx(0.5)
    assert np.allclose(result["fault.x"], result["time"], rtol=0, atol=1e-12)
    if fault in PROCESS_FAULTS:
        assert isinstance(err, FMUProcessError) and isinstance(err, SimulationError)
        assert err.call == f"fmi{version}DoStep" and err.time == pytest.approx(0.5)
        assert str(err).startswith(f"fault: the process of {path.name} ") or \
            str(err).startswith(f"fault: fmi{version}DoStep did not return within step_timeout")
        assert "at t = 0.5 s (the step [0.5, 0.51] s)" in str(err)
        assert f"fault {fault} in doStep at t=0.5" in str(err)  # the FMU's last log message
        assert err.exit_code is not None and err.exit_code != 70
        check_cleaned_up(pid, folder)
        with pytest.raises(FMUCrashedError, match=r"the FMU's process has ended \(load the "
                                                  r"FMU again\)"):
            system.simulate(0.0, 1.0, 0.01)
    else:  # the same error as in-process, and the child carries on
        plain, _ = fault_system(path, False)
        with pytest.raises(cls) as expected:
            plain.simulate(0.0, 1.0, 0.01)
        assert str(err) == str(expected.value) and err.time == expected.value.time
        assert comp.pid == pid
        comp.close()
        check_cleaned_up(pid, folder)


def test_loading_is_not_held_to_a_short_step_timeout(test_fmus):
    """Extraction and parsing are ours, not a call into the FMU: a step_timeout far shorter
    than a load (1 ms; starting the child alone takes longer) still loads, with LOAD_GRACE."""
    comp = fmu.load(test_fmus["gain2"], "gain", isolate=True, step_timeout=1e-3)
    assert comp.step_timeout == 1e-3 and "y" in comp.outputs
    comp.close()


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("fault, cls, text", [
    ("segfault", FMUCrashedError, "killed by signal SIGSEGV"),
    ("exit", FMUCrashedError, "exited with status 0"),
    ("sleep", FMUTimeoutError, "ExitInitializationMode did not return within step_timeout"),
    ("error", FMUError, "ExitInitializationMode returned Error at t = 0 s")])
def test_isolated_fault_in_exit_initialization_mode(test_fmus, version, fault, cls, text):
    system, comp = fault_system(test_fmus[f"fault_init_{fault}{version}"], True,
                                step_timeout=STEP_TIMEOUT)
    with pytest.raises(cls, match=text) as info:
        system.simulate(0.0, 1.0, 0.01)
    assert len(info.value.result) == 1 and info.value.time == 0.0
    if cls is not FMUError:
        assert info.value.call == f"fmi{version}ExitInitializationMode"


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("fault, cls, text", [
    ("segfault", FMUCrashedError, "killed by signal SIGSEGV"),
    ("sleep", FMUTimeoutError, "Instantiate.* did not return within step_timeout"),
    ("null", FMULoadError, "instantiation failed")])
def test_isolated_fault_in_instantiate(test_fmus, version, fault, cls, text, tmp_path,
                                       monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where the child's folder goes
    # a hung instantiate is found after step_timeout + fmu.isolated.LOAD_GRACE
    monkeypatch.setattr(fmu.isolated, "LOAD_GRACE", 0.5)
    with pytest.raises(cls, match=text) as info:
        fmu.load(test_fmus[f"fault_inst_{fault}{version}"], isolate=True,
                 step_timeout=STEP_TIMEOUT)
    if cls is not FMULoadError:
        assert info.value.call.startswith(f"fmi{version}Instantiate")
        assert info.value.time is None
        assert "fault segfault in the instantiate function" in str(info.value) or \
            fault != "segfault"
    assert not list(tmp_path.iterdir())
    assert not our_zombies()


def test_run_timeout_bounds_the_whole_run(test_fmus):
    system, comp = fault_system(test_fmus["fault_sleep3"], True, run_timeout=1.0)
    t0 = time.monotonic()
    with pytest.raises(FMUTimeoutError, match=r"the run outlasted run_timeout = 1 s") as info:
        system.simulate(0.0, 1.0, 0.01)
    assert info.value.timeout == "run_timeout" and info.value.seconds == 1.0
    assert info.value.call == "fmi3DoStep" and len(info.value.result) == 51
    assert time.monotonic() - t0 < 30  # it did end (not a timing assertion on its length)


def test_ctrl_c_in_a_call_kills_the_child(test_fmus):
    system, comp = fault_system(test_fmus["fault_sleep2"], True)  # no timeout: hangs
    pid, folder = comp.pid, comp.folder

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    signal.setitimer(signal.ITIMER_REAL, 1.0)
    try:
        with pytest.raises(KeyboardInterrupt):
            system.simulate(0.0, 1.0, 0.01)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    check_cleaned_up(pid, folder)
    with pytest.raises(FMUCrashedError, match=r"the call fmi2DoStep at t = 0.5 s was "
                                              r"interrupted"):
        comp.setup(0.0)


def test_child_and_folder_go_when_the_component_is_collected_or_closed(test_fmus):
    comp = fmu.load(test_fmus["gain2"], isolate=True)
    pid, folder = comp.pid, comp.folder
    del comp
    gc.collect()
    check_cleaned_up(pid, folder)
    comp = fmu.load(test_fmus["gain2"], isolate=True)
    pid, folder = comp.pid, comp.folder
    comp.close()
    assert gone(pid) and not folder.exists() and comp.pid is None
    with pytest.raises(FMUProcessError, match="closed"):
        comp.setup(0.0)


def test_child_and_folder_go_when_the_parent_dies(test_fmus, tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(
        "import os, sys, threading, time\n"
        "import fmu\n"
        "from cosim.system import System\n"
        f"comp = fmu.load({str(test_fmus['fault_sleep2'])!r}, isolate=True)\n"
        "s = System('s'); s.add(comp); s.set_input('fault.u', 1.0)\n"
        "threading.Thread(target=s.simulate, args=(0.0, 1.0, 0.01), daemon=True).start()\n"
        "print(comp.pid, comp.folder, flush=True)\n"
        "time.sleep(0.5)\n"
        "os.kill(os.getpid(), 9)\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == -9, proc.stderr
    pid, folder = proc.stdout.split()
    deadline = time.monotonic() + 10
    while not (gone(int(pid)) and not Path(folder).exists()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert gone(int(pid)) and not Path(folder).exists()


def test_isolated_fmus_in_a_sweep_fail_their_runs_only(test_fmus):
    path = test_fmus["fault2"]

    def builder(fault=0):
        comp = fmu.load(path, isolate=True, step_timeout=STEP_TIMEOUT)
        comp.set_parameters(fault=fault)
        s = System("s")
        s.add(comp)
        s.set_input("fault.u", 1.0)
        return s

    table = sweep(builder, grid={"fault": [0, 1, 4, 0]}, stop_time=1.0, step=0.01,
                  metrics=lambda r: {"x_end": float(r["fault.x"][-1])}, executor="serial",
                  progress=False)
    status = [r["status"] for r in table.rows]
    assert status == ["ok", "failed", "failed", "ok"]
    assert table["x_end"][0] == pytest.approx(1.0) and table["x_end"][3] == pytest.approx(1.0)
    assert table.rows[1]["error"].startswith("FMUCrashedError: fault: the process of fault2.fmu "
                                             "was killed by signal SIGSEGV")
    assert table.rows[2]["error"].startswith("FMUTimeoutError: fault: fmi2DoStep did not return "
                                             "within step_timeout = 0.3 s at t = 0.5 s")
    assert not our_zombies()


# -- arguments --------------------------------------------------------------------------------
@pytest.mark.parametrize("isolate", [False, True])
@pytest.mark.parametrize("substeps", [2.7, 2.0, "2", True, 0, -3])
def test_substeps_must_be_a_positive_integer(test_fmus, isolate, substeps):
    with pytest.raises(ValueError, match=r"substeps must be a positive integer, got "
                                         + re.escape(repr(substeps))):
        fmu.load(test_fmus["ball2"], kind="me", substeps=substeps, isolate=isolate)


@pytest.mark.parametrize("options, message", [
    ({"step_timeout": 1.0}, "step_timeout needs isolate=True"),
    ({"step_timeout": 1.0, "run_timeout": 2.0}, "step_timeout and run_timeout need isolate"),
    ({"isolate": True, "step_timeout": 0}, "step_timeout must be a positive number"),
    ({"isolate": True, "run_timeout": math.nan}, "run_timeout must be a positive number"),
    ({"isolate": True, "step_timeout": "1"}, "step_timeout must be a positive number")])
def test_timeouts_are_checked(test_fmus, options, message):
    with pytest.raises(ValueError, match=message):
        fmu.load(test_fmus["gain2"], **options)


# -- the command line -------------------------------------------------------------------------


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("fault", ["segfault", "abort", "exit", "spin"])
def test_cosim_run_isolate_fails_with_the_rows_up_to_the_fault(test_fmus, tmp_path, capsys,
                                                               version, fault):
    path = test_fmus[f"fault_{fault}{version}"]
    code, out, err = cli(capsys, "run", path, "--isolate", "--step-timeout", STEP_TIMEOUT,
                         "--out", tmp_path)
    assert code == 1
    assert "simulation failed: fault: " in err and f"fmi{version}DoStep" in err
    assert "at t = 0.5 s (the step [0.5, 0.51] s)" in err
    rows = read_csv(tmp_path / "results.csv")
    assert len(rows) == 51 and rows["time"][-1] == pytest.approx(0.5)
    assert np.allclose(rows["fault.x"], rows["time"], rtol=0, atol=1e-12)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["end_time"] == pytest.approx(0.5)
    assert f"fmi{version}DoStep" in summary["message"]


def test_cosim_run_isolate_of_good_fmus_and_an_ssp(test_fmus, tmp_path, capsys):
    s = System("pair")
    gain = s.add(fmu.load(test_fmus["gain2"], "gain"))
    s.add(fmu.load(test_fmus["integrator2"], "integ"))
    gain.set_parameters(k=-1.0)
    s.connect("integ.x", "gain.u")
    s.connect("gain.y", "integ.u")
    s.set_input("gain.n", 1)
    ssp = save_ssp(s, tmp_path / "pair.ssp", stop_time=1.0, step=0.01)
    for target in (ssp, test_fmus["stairstop2"]):
        tables = []
        for extra in ([], ["--isolate", "--run-timeout", 60]):
            out_dir = tmp_path / f"{target.stem}{len(extra)}"
            code, _, _ = cli(capsys, "run", target, *extra, "--out", out_dir)
            assert code == 0
            tables.append(((out_dir / "results.csv").read_text(),
                           json.loads((out_dir / "summary.json").read_text())))
        assert tables[0] == tables[1]
    assert tables[0][1]["status"] == "terminated"  # stairstop asks to end at t = 3 s


@pytest.mark.parametrize("argv, message", [
    (["run", "duct-cleaning", "--isolate"], "--isolate: only for an .fmu or .ssp file"),
    (["run", "duct-cleaning", "--step-timeout", "1"], "--step-timeout: only for an .fmu"),
    (["run", "FMU", "--step-timeout", "1"], "--step-timeout needs --isolate"),
    (["run", "FMU", "--run-timeout", "0"], "'0' must be > 0")])
def test_cosim_run_isolation_options_are_checked(test_fmus, capsys, argv, message):
    argv = [str(test_fmus["gain2"]) if a == "FMU" else a for a in argv]
    code, _, err = cli(capsys, *argv)
    assert code == 2 and message in err


# -- Ctrl-C during a sweep --------------------------------------------------------------------
def _interruptible() -> None:
    """In the child before exec: SIGINT and SIGQUIT as at a terminal. A test run started in
    the background by a shell without job control (``pytest ... &`` in a script) inherits
    them ignored, and an ignored signal is dropped: the Ctrl-C would never arrive."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGQUIT, signal.SIG_DFL)


class _Sweeping:
    """``python -m cosim.cli ARGV`` in a session of its own (a Ctrl-C at a terminal goes to
    the whole group: its Dask workers too); stderr a terminal (a pseudo-terminal, 100
    columns: the progress bar is drawn on terminals only), collected as it comes."""

    def __init__(self, argv, out):
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.terminal, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
        self.proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", *map(str, argv),
                                      "--out", str(out)], cwd=ROOT, env=env,
                                     stdout=subprocess.PIPE, stderr=slave,
                                     start_new_session=True, preexec_fn=_interruptible)
        os.close(slave)
        self.chunks = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        while True:
            try:
                data = os.read(self.terminal, 4096)
            except OSError:  # EIO: the process closed the terminal's last writer
                break
            if not data:
                break
            self.chunks.append(data)
        os.close(self.terminal)

    def stderr(self) -> str:
        return b"".join(self.chunks).decode(errors="replace")

    def interrupt_after(self, runs: int, group: bool, timeout: float = 240.0) -> None:
        """SIGINT once the progress bar shows ``runs`` finished runs."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            text = self.stderr()
            assert self.proc.poll() is None, f"ended before the interrupt:\n{text[-2000:]}"
            done = [int(n) for n in re.findall(r"(\d+)/\d+ \[", text)]
            if done and max(done) >= runs:
                (os.killpg if group else os.kill)(self.proc.pid, signal.SIGINT)
                return
            time.sleep(0.05)
        self.proc.kill()
        raise AssertionError(f"no progress in {timeout:g} s:\n{self.stderr()[-2000:]}")

    def finish(self) -> str:
        """stderr, once the process has ended with 130, no traceback, leaving no process."""
        self.proc.wait(timeout=120)
        self.reader.join(timeout=10)
        self.proc.stdout.close()
        err = self.stderr()
        assert self.proc.returncode == 130, err[-3000:]
        assert "Traceback" not in err, err[-3000:]
        deadline = time.monotonic() + 20
        while _session_processes(self.proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _session_processes(self.proc.pid)  # the cluster's workers are gone too
        return err


def _session_processes(sid: int) -> list:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                found.append(int(entry.name))
    return found


def test_ctrl_c_during_a_sweep_keeps_the_finished_runs(tmp_path):
    out = tmp_path / "sweep"
    # enough runs that many are left when the bar appears (after cosim.progress.DELAY): a run
    # takes ~0.1 s, so 48 could all finish first on a quiet machine; the rest are never run
    run = _Sweeping(["sweep", "--grid", "brush.F_s=0:100:400", "--stop", 1, "--transient", 0.5,
                     "--engine", "cosim", "--workers", 2, "--batch-size", 1], out)
    run.interrupt_after(2, group=True)
    err = run.finish()
    assert "cosim sweep: interrupted:" in err
    info = json.loads((out / "sweep.json").read_text())
    rows = (out / "sweep.csv").read_text().splitlines()
    assert info["interrupted"] is True and info["runs_planned"] == 400
    assert 2 <= info["runs"] == len(rows) - 1 < 400
    assert not list(out.glob("*.png"))


@pytest.mark.slow
def test_ctrl_c_during_the_load_sweep_keeps_the_finished_runs(tmp_path):
    out = tmp_path / "job"
    # runs long enough (~1 s each) that the interrupt comes before all 22 are done: with 3 s
    # each took ~0.1 s and the sweep could finish first
    run = _Sweeping(["run", "duct-cleaning", "--load-sweep", "--engine", "cosim", "--stop", 1,
                     "--sweep-stop", 30], out)
    run.interrupt_after(2, group=False)
    err = run.finish()
    assert "cosim run: interrupted in the load sweep" in err
    summary = json.loads((out / "summary.json").read_text())
    entry = summary["load_sweep"]
    assert entry["interrupted"] is True and entry["runs_planned"] == 22
    rows = (out / "load_sweep.csv").read_text().splitlines()
    assert 2 <= entry["runs_finished"] == len(rows) - 1 < 22
    statuses = entry["status_load_known"] + entry["status_load_ignored"]
    assert statuses.count("not run") == 22 - entry["runs_finished"]
    assert (out / "results.csv").exists() and (out / "load_sweep.png").exists()
