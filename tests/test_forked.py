"""cosim.forked.ForkedCall: a call made in a child forked early (the main job's figure), its
value or its error brought back, a dead child reported, an abandoned one ended; and the
same answers in-process where forking is not safe.

The forked cases run in a fresh interpreter each (``in_fresh_process``): the test process
itself may run threads left by other tests (tqdm's monitor, Dask's), and then ForkedCall
rightly does not fork."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.forked import ChildEndedError, ForkedCall

ROOT = Path(__file__).resolve().parents[1]
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="ForkedCall forks on Linux only (in-process elsewhere)")


def in_fresh_process(check: str, *args) -> None:
    """Run this module's function ``check(*args)`` in a new interpreter (one thread: it
    forks)."""
    code = (f"import sys; sys.path.insert(0, {str(ROOT / 'tests')!r}); "
            f"import test_forked; test_forked.{check}(*{args!r})")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr


def where(tag):
    """The process a call ran in, and what it was given."""
    return os.getpid(), tag


def fail(message):
    raise ValueError(message)


def prepare_fails():
    raise ImportError("no plotting library here")


def die():
    os.kill(os.getpid(), signal.SIGKILL)


def touch(path):
    Path(path).write_text("called")


def forked(what, prepare=None) -> ForkedCall:
    call = ForkedCall(what, prepare)
    assert call.pid is not None and call.pid != os.getpid(), "did not fork"
    return call


def reaped(pid) -> bool:
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


def check_value_comes_back():
    big = {"big": list(range(100_000))}  # more than a pipe's buffer, both ways
    with forked("a value") as call:
        call.start(where, big)
        assert call.result() == (call.pid, big)
    assert reaped(call.pid)


def check_error_comes_back():
    with forked("figure.png") as call:
        call.start(fail, "no room on the disk")
        with pytest.raises(ValueError, match="no room on the disk") as info:
            call.result()
    assert any("raised in the process making figure.png" in note and "in fail" in note
               for note in info.value.__notes__)


def check_dead_child_is_named():
    with forked("figure8.png") as call:
        call.start(die)
        with pytest.raises(ChildEndedError, match=rf"figure8.png: the process making it \(pid "
                                               rf"{call.pid}\) was ended by signal "
                                               rf"{int(signal.SIGKILL)} without an answer"):
            call.result()


def check_failed_preparation_is_the_error():
    with forked("figure8.png", prepare_fails) as call:
        call.start(where, "x")
        with pytest.raises(ImportError, match="no plotting library here"):
            call.result()


def check_abandoned_child_ends_without_calling(folder):
    marker = Path(folder) / "called"
    with pytest.raises(KeyError):
        with forked("a file") as call:
            raise KeyError("the parent's work failed")
    assert reaped(call.pid) and not marker.exists()
    with forked("a file") as call:  # started: leaving waits for the call to finish
        call.start(touch, marker)
    assert marker.read_text() == "called" and reaped(call.pid)


def check_now_calls_on_the_objects_at_the_fork():
    table = {"rows": [1, 2, 3]}  # not picklable as a closure is not: inherited by the fork

    def total(extra):
        value = sum(table["rows"]) + extra
        table["rows"].append(100)  # the child's copy: this process's table stays as it is
        return os.getpid(), value

    table["rows"].append(4)  # before the fork: the child sees it
    call = ForkedCall.now("a sum", total, 10)
    assert call.pid is not None and call.pid != os.getpid(), "did not fork"
    with call:
        assert call.result() == (call.pid, 20)
    assert table["rows"] == [1, 2, 3, 4] and reaped(call.pid)
    with ForkedCall.now("figure.png", fail, "no room on the disk") as call:
        with pytest.raises(ValueError, match="no room on the disk"):
            call.result()
    with ForkedCall.now("figure8.png", die) as call:
        with pytest.raises(ChildEndedError, match=rf"figure8.png: the process making it "
                                                    rf"\(pid {call.pid}\) was ended by signal"):
            call.result()
    with ForkedCall.now("a file", sleep_then_answer) as call:
        pass  # left without result(): waits for the call, its value dropped
    assert reaped(call.pid)


def sleep_then_answer():
    import time
    time.sleep(0.2)
    return "late"


def check_failed_fork_calls_here():
    import resource
    resource.setrlimit(resource.RLIMIT_NPROC, (1, resource.getrlimit(resource.RLIMIT_NPROC)[1]))
    with ForkedCall("a value") as call:  # fork fails (EAGAIN): the call is made here
        assert call.pid is None
        call.start(where, "x")
        assert call.result() == (os.getpid(), "x")


@linux_only
@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="running as root: a process limit does not stop root's forks")
def test_a_failed_fork_makes_the_call_in_this_process():
    in_fresh_process("check_failed_fork_calls_here")


@linux_only
@pytest.mark.parametrize("check", ["check_value_comes_back", "check_error_comes_back",
                                   "check_dead_child_is_named",
                                   "check_failed_preparation_is_the_error",
                                   "check_now_calls_on_the_objects_at_the_fork"])
def test_forked(check):
    in_fresh_process(check)


@linux_only
def test_an_abandoned_child_ends_without_calling(tmp_path):
    in_fresh_process("check_abandoned_child_ends_without_calling", str(tmp_path))


def test_without_fork_the_call_runs_here_and_its_error_is_raised_by_result():
    call = ForkedCall("a value", fork=False)
    assert call.pid is None
    call.start(where, "x")
    assert call.result() == (os.getpid(), "x")
    call = ForkedCall("figure.png", fork=False)
    call.start(fail, "no room on the disk")
    with pytest.raises(ValueError, match="no room on the disk"):
        call.result()


def test_now_without_fork_calls_here_at_once():
    made = []
    call = ForkedCall.now("a value", lambda tag: made.append(tag) or (os.getpid(), tag), "x",
                          fork=False)
    assert call.pid is None and made == ["x"]  # called at once, here
    assert call.result() == (os.getpid(), "x")
    call = ForkedCall.now("figure.png", fail, "no room on the disk", fork=False)
    with pytest.raises(ValueError, match="no room on the disk"):
        call.result()
    with pytest.raises(RuntimeError, match="already started"):
        call.start(where, 1)


def test_a_call_is_started_once():
    call = ForkedCall("a value", fork=False)
    call.start(where, 1)
    with pytest.raises(RuntimeError, match="already started"):
        call.start(where, 2)
