"""A function called later in a child process forked now, so that its slow preparation (the
imports of a plotting library) runs beside this process's own work on another core.

    with ForkedCall("figure8.png", prepare) as call:   # forks; the child runs prepare()
        ...                                             # this process works meanwhile
        call.start(draw, data, path)                    # the child calls draw(data, path)
        ...                                             # this process works on
        call.result()                                   # waits; draw's value, or its error

The child is forked with this process's modules already imported and ends with ``os._exit``
(no interpreter teardown, no atexit handler of the parent run twice). The arguments go to it
pickled through a pipe (written by a thread: the parent does not wait for the child to read),
the value or the exception comes back the same way; a child that dies without answering (a
signal, a crash) is an error naming ``what`` and how it ended. Leaving the ``with`` block
without :meth:`start` (an error in the parent's work) kills the child, which was only
preparing; after :meth:`start`, leaving it waits for the call to finish.

``ForkedCall.now(what, func, *args)`` calls ``func`` in a child forked at once, on this
process's objects as they are (a figure half drawn here, half there: cosim.duct.report); only
its value comes back.

Where forking is not known to be safe (not Linux; a process with more than one thread, whose
locks a child could inherit held) or fails (a process limit), nothing is forked:
:meth:`start` (or :meth:`now`) calls the function in this process and :meth:`result` returns
its value or raises its error, so callers have one path.
"""
from __future__ import annotations

import gc
import logging
import os
import pickle
import signal
import sys
import threading
import traceback
from typing import Callable, Optional

log = logging.getLogger(__name__)


class ChildEndedError(ChildProcessError):
    """The child making a call ended without an answer (a signal, a crash). An OSError, as
    the command line reports errors of files and processes (cosim.cli: exit 2)."""


def fork_is_safe() -> bool:
    """Whether this process may fork a child that runs Python: Linux (macOS's system
    libraries are not fork-safe, Windows cannot fork) and no thread besides the main one."""
    return sys.platform.startswith("linux") and threading.active_count() == 1


class ForkedCall:
    """A call to be made in a child forked at construction (see the module docstring).
    ``what``: what the call makes, for errors ('figure8.png'); ``prepare``: run by the child
    at once (imports), before it waits for :meth:`start`; ``fork``: False (or
    :func:`fork_is_safe` False) calls in this process instead."""

    def __init__(self, what: str, prepare: Optional[Callable[[], None]] = None,
                 fork: bool = True, _answers: bool = False):
        self.what = what
        self.pid: Optional[int] = None
        self._sent = self._writer = None
        self._local: Optional[tuple] = None  # ('ok', value) or ('error', exception), in-process
        self._done = False
        self._started = _answers  # now(): its call is the one made
        if not (fork and fork_is_safe()):
            if _answers:  # now(): the call is made here, at once
                self._call_here(prepare)
            return
        for stream in (sys.stdout, sys.stderr):  # nothing buffered is written twice
            if stream is not None:
                stream.flush()
        fds: list = []
        try:
            fds += os.pipe()  # the task: read by the child
            fds += os.pipe()  # the answer: written by the child
            pid = os.fork()
        except OSError as err:  # no pipe or process to be had (a limit): the call is made here
            for fd in fds:
                os.close(fd)
            log.info("%s: made in this process (fork failed: %s)", what, err)
            if _answers:
                self._call_here(prepare)
            return
        task_r, self._task_w, self._answer_r, answer_w = fds
        if pid == 0:  # the child: never returns
            os.close(self._task_w)
            os.close(self._answer_r)
            _child(task_r, answer_w, prepare, _answers)
        self.pid = pid
        os.close(task_r)
        os.close(answer_w)
        if _answers:  # now(): nothing to send; the child answers prepare's value
            os.close(self._task_w)
            self._sent = b""

    @classmethod
    def now(cls, what: str, func: Callable, *args, fork: bool = True, **kwargs) -> "ForkedCall":
        """``func(*args, **kwargs)`` called at once in a child forked now, on this process's
        objects as they are at the fork (nothing is pickled but the value: ``func`` may be a
        closure, its arguments anything); :meth:`result` waits for its value. Not forked
        (``fork`` False, or see the module docstring): called here, at once."""
        return cls(what, lambda: func(*args, **kwargs), fork=fork, _answers=True)

    def _call_here(self, func: Callable) -> None:
        try:
            self._local = ("ok", func())
        except Exception as err:  # raised by result(), as the forked call's would be
            self._local = ("error", err)

    def start(self, func: Callable, *args, **kwargs) -> None:
        """Have ``func(*args, **kwargs)`` called (``func`` a module-level function: it is
        pickled by name); returns at once when forked."""
        if self._started:
            raise RuntimeError(f"{self.what}: the call was already started")
        self._started = True
        if self.pid is None:
            self._call_here(lambda: func(*args, **kwargs))
            return
        self._sent = pickle.dumps((func, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL)
        self._writer = threading.Thread(target=self._send, name=f"send-{self.what}", daemon=True)
        self._writer.start()

    def _send(self) -> None:
        try:
            with os.fdopen(self._task_w, "wb") as pipe:
                pipe.write(self._sent)
        except BrokenPipeError:  # the child died: result() says how
            pass

    def result(self):
        """Wait for the call; its value, or the exception it raised (raised here, its
        traceback in the child as a note). RuntimeError if it was never started,
        :class:`ChildEndedError` if the child ended without an answer."""
        if self._local is not None:
            kind, value = self._local
            self._local = None
            if kind == "error":
                raise value
            return value
        if self._sent is None:
            raise RuntimeError(f"{self.what}: the call was never started")
        answer, ended = self._wait()
        if answer is None:
            raise ChildEndedError(f"{self.what}: the process making it (pid {self.pid}) "
                                  f"{ended} without an answer")
        kind, value, text = answer
        if kind == "ok":
            return value
        if value is None:  # the exception could not be pickled: its traceback's last line
            value = RuntimeError(f"{self.what}: {text.strip().splitlines()[-1]}")
        value.add_note(f"raised in the process making {self.what} (pid {self.pid}):\n{text}")
        raise value

    def _wait(self):
        """(the child's answer or None, how the child ended); reaps the child, once."""
        if self._done:
            raise RuntimeError(f"{self.what}: already waited for")
        self._done = True
        data, pipe = b"", None
        try:
            if self._writer is not None:
                self._writer.join()
            pipe = os.fdopen(self._answer_r, "rb")
            data = pipe.read()
        finally:  # reaped even when this wait is interrupted: an answer no longer read
            # fails the child's write (it ends) instead of blocking it
            if pipe is not None:
                pipe.close()
            else:
                os.close(self._answer_r)
            _, status = os.waitpid(self.pid, 0)
        ended = _ended(status)
        try:
            return (pickle.loads(data) if data else None), ended
        except Exception as err:  # a malformed answer is no answer
            return None, f"{ended} (its answer unreadable: {err})"

    def close(self) -> None:
        """End the child: at once if :meth:`start` was not called (it was only preparing),
        else once its call is done (its result dropped, a failure logged)."""
        if self.pid is None or self._done:
            return
        if self._sent is None:
            self._done = True
            os.kill(self.pid, signal.SIGKILL)
            for fd in (self._task_w, self._answer_r):
                os.close(fd)
            os.waitpid(self.pid, 0)
            return
        answer, ended = self._wait()
        if answer is None or answer[0] != "ok":
            log.warning("%s: not made: %s", self.what,
                        ended if answer is None else answer[2].strip().splitlines()[-1])

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _ended(status: int) -> str:
    """How a child ended, from its wait status."""
    if os.WIFSIGNALED(status):
        return f"was ended by signal {os.WTERMSIG(status)}"
    return f"exited with status {os.WEXITSTATUS(status)}"


def _child(task_r: int, answer_w: int, prepare, answers: bool = False) -> None:
    """The forked child: prepare, wait for the call, answer it, end without teardown
    (``answers``: prepare's value is the answer, no call is waited for)."""
    # the objects inherited from the parent are never garbage here: kept out of the
    # collections the child's own allocations trigger (faster, and their pages stay shared)
    gc.freeze()
    code = 0
    try:
        answer = None
        try:
            value = prepare() if prepare is not None else None
            if answers:
                os.close(task_r)
                answer = ("ok", value, "")
            else:
                with os.fdopen(task_r, "rb") as pipe:
                    data = pipe.read()
                if data:  # EOF without a task: the parent gave up; nothing to do
                    func, args, kwargs = pickle.loads(data)
                    answer = ("ok", func(*args, **kwargs), "")
        except BaseException as err:  # Ctrl-C as well: the parent re-raises it
            answer = ("error", err, traceback.format_exc())
        if answer is not None:
            try:
                payload = pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL)
            except Exception:  # an unpicklable value or exception: the traceback's text
                payload = pickle.dumps(("error", None, answer[2] or traceback.format_exc()))
            with os.fdopen(answer_w, "wb") as pipe:
                pipe.write(payload)
    except BaseException:
        code = 1
    finally:
        os._exit(code)
