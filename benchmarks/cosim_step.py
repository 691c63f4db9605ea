"""Case 9: the co-simulation engine's generated Gauss-Seidel macro step (cosim.fused) against
its per-block reference path and python-control with ONE fused nlsys for the whole loop.

The duct loop (``duct_cleaning('reproduction')``), 60 s at 1 ms, output every 1 ms, case 1's
record (7 signals); each entry warmed up once (0.5 s) in this process, then best of
``--repeat`` runs, the entries interleaved (a load change hits all alike). Results of the two
cosim paths compared bit for bit; every entry's largest position error against the compiled
engine (RK4 at 1 ms over the monolithic equations; 2.4e-6 m from the true solution, case 1),
or the monolithic Python engine without a C compiler. A second cosim pair records every
output (62 columns) to show the recorder's one-slice-per-sample rows.

``--before REV`` also times the cosim engine of the git revision REV (e.g. ``main``: "the
engine before"), exported by ``git archive`` into a temporary folder and run in a child
process per repeat (warm-up and one timed run each), between the in-process entries.

    python -m benchmarks.cosim_step [--stop 60] [--repeat 3] [--skip-slow] [--before main]
"""
from __future__ import annotations

import argparse
import io
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim.duct.scenarios import duct_cleaning
from cosim.engines import CosimEngine

from . import peers
from .common import fmt_time, machine, table

RECORD = ["platform.position", "platform.heading", "platform.v_body", "motor.tau"]
STEP = 1e-3
#: python-control's default solve_ivp tolerances, and case 1's (RTOL, ATOL of the peers)
TOLERANCES = {"default (rtol 1e-3)": (1e-3, 1e-6), "rtol 1e-10": (peers.RTOL, peers.ATOL)}


def load_average() -> str:
    """The load averages over 1, 5 and 15 min, as text."""
    try:
        return ", ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


#: run in the child process of --before, in the exported tree: warm-up, one timed run
#: (arguments: stop, step, result file, engine, the recorded variables; none: every output)
_CHILD = """
import sys, time
import numpy as np
from cosim.duct.scenarios import duct_cleaning
stop, step, out, engine = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3], sys.argv[4]
record = sys.argv[5:] or None
system = duct_cleaning("reproduction")
system.simulate(0.0, 0.5, step, step, record, engine=engine)
t0 = time.perf_counter()
r = system.simulate(0.0, stop, step, step, record, engine=engine)
seconds = time.perf_counter() - t0
np.save(out, r)
print(seconds)
"""


class Checkout:
    """The tree of git revision ``rev`` (``git archive``) in a temporary folder (None: this
    working tree); ``run()`` times its ``engine`` on the duct loop in a child process,
    recording ``record`` (None: every output): (seconds, result)."""

    def __init__(self, rev: str | None, stop: float, engine: str = "cosim",
                 record=tuple(RECORD)):
        root = Path(__file__).resolve().parent.parent
        self._tmp = tempfile.TemporaryDirectory(prefix="sk_before_")
        self.folder, self.stop = Path(self._tmp.name), stop
        self.engine, self.record = engine, list(record or ())
        if rev is None:  # this working tree, timed in a child process as the other
            self.folder = root
            return
        archive = subprocess.run(["git", "-C", str(root), "archive", rev], capture_output=True,
                                 check=True).stdout
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(self.folder, filter="data")

    def __call__(self):
        out = Path(self._tmp.name) / "result.npy"  # not in the tree timed
        env = dict(os.environ, PYTHONPATH=str(self.folder))
        proc = subprocess.run([sys.executable, "-B", "-c", _CHILD, repr(self.stop), repr(STEP),
                               str(out), self.engine, *self.record], cwd=self.folder, env=env,
                              capture_output=True, text=True, check=True)
        return float(proc.stdout.split()[-1]), np.load(out)

    def close(self):
        self._tmp.cleanup()


def _positions(result) -> np.ndarray:
    return np.column_stack([result["platform.position[1]"], result["platform.position[2]"]])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.cosim_step")
    ap.add_argument("--stop", type=float, default=60.0, help="simulated time [s]")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument("--skip-slow", action="store_true",
                    help="leave out python-control at rtol 1e-10 (about 10x the others)")
    ap.add_argument("--before", metavar="REV", default=None,
                    help="also time the cosim engine of this git revision (e.g. main)")
    args = ap.parse_args(argv)
    stop, repeat = args.stop, max(1, args.repeat)
    print(f"machine: {machine()}")
    print(f"load average at start: {load_average()}")
    system = duct_cleaning("reproduction")

    def cosim(fused, record=RECORD):
        engine = CosimEngine(system, fused=fused)
        engine.run(0.0, 0.5, STEP, STEP, record)  # warm-up: the pass bound, the step generated
        return lambda: engine.run(0.0, stop, STEP, STEP, record)

    def control(rtol, atol):
        peers.run_control_fused(duct_cleaning("reproduction"), RECORD, 0.5, STEP, rtol, atol)
        return lambda: peers.run_control_fused(duct_cleaning("reproduction"), RECORD, stop,
                                               STEP, rtol, atol)

    entries = {"cosim, per-block reference path (fused=False: the engine before)": cosim(False),
               "cosim, generated macro step (default)": cosim(True),
               "cosim, every output recorded, reference path": cosim(False, None),
               "cosim, every output recorded, generated step": cosim(True, None)}
    for label, (rtol, atol) in TOLERANCES.items():
        if args.skip_slow and rtol < 1e-3:
            continue
        entries[f"python-control, one fused nlsys, RK45 {label}"] = control(rtol, atol)
    before = Checkout(args.before, stop) if args.before else None
    best = {name: float("inf") for name in entries}
    results = {}
    try:
        for _ in range(repeat):
            for name, fn in entries.items():
                if name.startswith("python-control") and "1e-10" in name and name in results:
                    continue  # the slow one: once
                t0 = time.perf_counter()
                results[name] = fn()
                best[name] = min(best[name], time.perf_counter() - t0)
            if before is not None:
                seconds, results["before"] = before()
                best["before"] = min(best.get("before", float("inf")), seconds)
    finally:
        if before is not None:
            before.close()

    try:
        truth = system.simulate(0.0, stop, STEP, STEP, RECORD, engine="compiled")
        truth_name = "compiled engine"
    except Exception:  # pragma: no cover - no C compiler: the monolithic Python engine
        truth = system.simulate(0.0, stop, STEP, STEP, RECORD, engine="monolithic")
        truth_name = "monolithic engine"
    names = list(entries)
    ref, fast, ref_all, fast_all = (results[n] for n in names[:4])
    identical = all(np.array_equal(ref[n], fast[n]) for n in ref.dtype.names) and \
        all(np.array_equal(ref_all[n], fast_all[n]) for n in ref_all.dtype.names)
    rows, report = [], {"stop_s": stop, "repeat": repeat, "bit_identical": identical}
    for name in names:
        r = results[name]
        if name.startswith("python-control"):
            data, evals = r[1][:, :2], f"{r[2]['nfev']:,}"
        else:
            data, evals = _positions(r), f"{4 * (len(r) - 1):,} (RK4)"
        error = float(np.max(np.abs(data - _positions(truth))))
        ratio = best[names[0]] / best[name] if "every output" not in name else \
            best[names[2]] / best[name]
        rows.append([name, fmt_time(best[name]), f"{ratio:.2f}", evals, f"{error:.1e}"])
        report[name] = {"seconds": round(best[name], 3), "position_error_m": error}
    print(f"duct loop, {stop:g} s at {STEP * 1e3:g} ms, output every step, record {RECORD}; "
          f"best of {repeat} (python-control at rtol 1e-10: one run); position error against "
          f"the {truth_name}")
    print(table(rows, ["entry", "wall time", "x reference path", "RHS evals",
                       "max position error [m]"]))
    gen = best[names[1]]
    pc = best[next(n for n in names if n.startswith("python-control") and "default" in n)]
    print(f"generated / reference path: {best[names[0]] / gen:.2f}x faster; every output "
          f"recorded: {best[names[2]] / best[names[3]]:.2f}x; bit-identical: {identical}")
    print(f"generated step against python-control (one fused nlsys, default tolerance): "
          f"{pc / gen:.2f}x")
    if before is not None:
        moved = float(np.max(np.abs(_positions(results["before"]) - _positions(fast))))
        print(f"cosim engine of {args.before} (child process, warm): "
              f"{fmt_time(best['before'])}; generated step {best['before'] / gen:.2f}x faster; "
              f"largest position difference to it {moved:.1e} m")
        report[f"cosim engine of {args.before}"] = {"seconds": round(best["before"], 3),
                                                   "position_difference_m": moved}
        report["speed-up vs before"] = round(best["before"] / gen, 2)
    print(f"load average at end: {load_average()}")
    report["speed-up"] = round(best[names[0]] / gen, 2)
    report["vs python-control fused nlsys"] = round(pc / gen, 2)
    return report


if __name__ == "__main__":
    main()
