"""Progress bars (tqdm, on stderr) for what takes longer than a couple of seconds: a run's
simulated time, a sweep's runs, the stages of a job (equations, C build, simulation,
figures).

One rule for all of them: a bar is drawn only when asked for (``progress=True``; the
command line's default, off with ``--no-progress``) *and* stderr is a terminal, and only
once its task has taken :data:`DELAY` seconds. So nothing reaches a pipe, a log file or a
test's captured output, and a short run draws nothing at all.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Optional

#: a bar appears once its task has run this long [s]
DELAY = 2.0
#: how often a stage's bar redraws its elapsed time while one long call runs (a C build) [s]
TICK = 0.5


def wanted(progress: bool) -> bool:
    """Whether to draw: ``progress`` asked for and stderr is a terminal."""
    stream = sys.stderr
    try:
        return bool(progress) and stream is not None and stream.isatty()
    except (AttributeError, ValueError):  # a closed or foreign stream
        return False


def bar(total: Optional[float], progress: bool, desc: str, unit: str = "it", **options):
    """A tqdm bar over ``total`` units if :func:`wanted`, else a :class:`QuietBar` (tqdm is
    not imported for a bar that is never drawn); a context manager."""
    if not wanted(progress):
        return QuietBar(total)
    from tqdm.auto import tqdm
    return tqdm(total=total, desc=desc, unit=unit, delay=DELAY, file=sys.stderr,
                dynamic_ncols=True, **options)


class QuietBar:
    """A bar that is not drawn: the part of tqdm's interface this project calls, doing
    nothing but count."""

    disable = True

    def __init__(self, total: Optional[float] = None):
        self.total, self.n = total, 0

    def update(self, n: float = 1) -> None:
        """Count ``n`` more units."""
        self.n += n

    def set_description_str(self, desc: str = "", refresh: bool = True) -> None:
        """Nothing to name: not drawn."""

    def refresh(self) -> None:
        """Nothing to redraw."""

    def close(self) -> None:
        """Nothing to close."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def watch(read, progress, every: float = 0.2):
    """Tell ``progress(t)`` the simulated time ``read()`` returns (None: nothing yet) every
    ``every`` s from a thread, and once more at the end, while a long call that releases the
    GIL (a C loop through ctypes) runs: nothing is added to the loop itself. Returns the
    function that stops the thread (call it when the call returns, also on failure)."""
    if progress is None:
        return lambda: None
    done = threading.Event()

    def tell():
        t = read()
        if t is not None:
            progress(t)

    def loop():
        while not done.wait(every):
            tell()

    thread = threading.Thread(target=loop, daemon=True, name="progress-watch")
    thread.start()

    def stop():
        done.set()
        thread.join()
        tell()
    return stop


class RunProgress:
    """One bar for a job: the simulated time of its run [s] (``stop``; None: no run, the
    stage and its time only), named by the current stage.

    ``stage(text)`` names what runs now (building the equations, compiling C...); while a
    stage runs a thread redraws the bar every :data:`TICK` s, so the elapsed time moves
    during one long call. The object is the ``progress`` callback of
    :meth:`cosim.system.System.simulate` (``progress(t)``, t the simulated time [s]; it may be
    called from another thread). Use it as a context manager; closing it ends the thread.
    """

    def __init__(self, title: str, stop: Optional[float], progress: bool = True):
        self.title = title
        # without a stop time (an export: no simulation) the bar shows the stage and its time
        self.bar = bar(stop, progress, title, unit="s",
                       bar_format="{desc} [{elapsed}]" if stop is None else
                       "{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:g} s simulated "
                       "[{elapsed}]")
        self._done = threading.Event()
        self._ticker = None
        if not self.bar.disable:
            self._ticker = threading.Thread(target=self._tick, daemon=True,
                                            name="progress-ticker")
            self._ticker.start()

    def _tick(self) -> None:
        while not self._done.wait(TICK):
            if time.time() - self.bar.start_t >= DELAY:
                self.bar.refresh()
                # tqdm counts only its own prints as shown: so that close ends the line
                self.bar.last_print_t = time.time()

    def stage(self, text: str) -> None:
        """Name the stage that runs now."""
        self.bar.set_description_str(f"{self.title}: {text}", refresh=False)

    def __call__(self, t: float) -> None:
        if t > self.bar.n:
            self.bar.update(t - self.bar.n)

    def close(self) -> None:
        """Stop the ticker thread and close the bar."""
        self._done.set()
        if self._ticker is not None:
            self._ticker.join()
        self.bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["DELAY", "TICK", "QuietBar", "RunProgress", "bar", "wanted", "watch"]
