"""Case 3: growth. N copies of the paper's loop (each platform with its own tracker, reference,
brush and motor) in one System, N = 1, 10, 100: time per simulated second against N, with the
fitted exponent of time ~ N^a. And the memory of a 1-hour run at 1 ms recording 10 signals,
measured in a fresh subprocess: its peak RSS increase over the size of its result array.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from cosim.duct.scenarios import duct_cleaning
from cosim.system import System

from .common import best_of, fmt_time, table, verdict

#: the 10 recorded scalar signals of the memory run
MEMORY_RECORD = ["platform.position", "platform.heading", "platform.v_body", "motor.tau",
                 "tracker.error", "brush.theta"]


def fleet(n: int, preset: str = "reproduction") -> System:
    """N independent copies of duct_cleaning(preset) in one System, components suffixed _i."""
    system = System(f"fleet{n}")
    for i in range(n):
        one = duct_cleaning(preset)
        for comp in one.components.values():
            comp.block.name = f"{comp.name}_{i}"
            system.add(comp.block, substeps=comp.substeps)
        for con in one.connections:
            s, d = con.source_ref, con.target_ref
            system.connect(f"{s.component}_{i}.{s.port}" + (f"[{s.index}]" if s.index else ""),
                           f"{d.component}_{i}.{d.port}" + (f"[{d.index}]" if d.index else ""),
                           gain=con.gain, offset=con.offset)
    return system


def fit_exponent(ns, times) -> float:
    """Slope a of log(time) = a log(N) + b (least squares)."""
    return float(np.polyfit(np.log(ns), np.log(times), 1)[0])


def scaling(quick=False, out=print) -> dict:
    """Per engine and N: the wall time of a run over ``stop`` simulated seconds, the fixed cost
    of a call (a 1 ms run) and the marginal cost per simulated second between the two; the
    exponent is fitted on both the marginal and the total time per simulated second."""
    ns = (1, 2, 4) if quick else (1, 10, 100)
    horizon = {"compiled": (lambda n: 0.2 if quick else 20.0),
               "cosim": (lambda n: 0.05 if quick else {1: 5.0, 10: 1.0, 100: 0.2}[n])}
    results = {}
    rows = []
    for engine in ("compiled", "cosim"):
        total, marginal = [], []
        for n in ns:
            system = fleet(n)
            rec = [f"platform_{i}.position" for i in range(n)]
            stop = horizon[engine](n)
            sim = lambda T: system.simulate(0.0, T, 1e-3, 1e-3, rec, engine=engine)
            # first call: the compiled engine generates and builds C, the Python engine its
            # per-group output functions; shown apart, not in the figures
            t_first, _ = best_of(lambda: sim(1e-3), 1)
            t_fixed, _ = best_of(lambda: sim(1e-3), 1 if quick else 2)
            t, _ = best_of(lambda: sim(stop), 1 if engine == "cosim" or quick else 2)
            total.append(t / stop)
            marginal.append(max(t - t_fixed, 1e-12) / (stop - 1e-3))
            rows.append([engine, str(n), f"{stop:g} s", fmt_time(t), fmt_time(t / stop),
                         f"{total[-1] / total[0]:.1f}", fmt_time(t_fixed),
                         fmt_time(marginal[-1]), f"{marginal[-1] / marginal[0]:.1f}",
                         fmt_time(t_first)])
        results[engine] = dict(ns=list(ns), per_simulated_second=total,
                               marginal_per_simulated_second=marginal,
                               exponent=fit_exponent(ns, marginal),
                               exponent_total=fit_exponent(ns, total))
    out("case growth: N copies of the loop in one System, step 1 ms, output 1 ms, "
        "recording each platform's position")
    out(table(rows, ["engine", "N", "simulated", "wall time", "per sim. s", "x N=1",
                     "fixed (1 ms run)", "marginal per sim. s", "x N=1", "first call (untimed)"]))
    targets = {}
    for engine, r in results.items():
        ok = 0.9 <= r["exponent"] <= 1.1
        targets[f"{engine}: time per simulated second linear in N (exponent 0.9..1.1)"] = (
            ok, f"fitted exponent {r['exponent']:.3f} on the marginal cost, "
                f"{r['exponent_total']:.3f} on the total")
    for k, (ok, txt) in targets.items():
        out(f"target {k}: {verdict(ok)} ({txt})")
    return dict(results=results, targets=targets)


# -- memory ---------------------------------------------------------------------------------
_CHILD = r"""
import json, os, sys, time, resource
import numpy as np
import psutil
from cosim.duct.scenarios import duct_cleaning
stop, engine, record, variant = float(sys.argv[1]), sys.argv[2], json.loads(sys.argv[3]), sys.argv[4]
system = duct_cleaning("reproduction")
system.simulate(0.0, 0.01, 1e-3, 1e-3, record, engine=engine)  # warm: codegen, build, caches
proc = psutil.Process()

def reset_peak():
    try:  # Linux: writing 5 to clear_refs resets the peak RSS (VmHWM) to the current RSS
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False

def peak():
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

if variant == "zero-copy":
    # what-if: the compiled engine writing straight into the structured result (see docs)
    import ctypes
    from cosim.clock import Clock
    from fmu.compiled import FLUSH, CompiledEngine, build, tick_words
    eng = CompiledEngine(system, compiler=build.find_compiler())
    names, arrays, indices = eng.record_plan(record)
    def run():
        clock = Clock(0.0, stop, 1e-3, 1e-3)
        cap = clock.n_outputs()
        dtype = np.dtype([("time", np.float64)] + [(n, np.float64) for n in names])
        res = np.empty(cap, dtype=dtype)
        rows, fail_t = ctypes.c_longlong(0), ctypes.c_double(0.0)
        h = eng.lib.sk_engine_new()
        eng.load_values(h)
        a = (ctypes.c_int * len(arrays))(*arrays); i = (ctypes.c_int * len(indices))(*indices)
        st = eng.lib.sk_engine_run(h, tick_words(clock), clock.n_steps, clock.output_every,
                                   int(eng.substeps), int(eng.lean), 0, 0, 1.0, 1.0,
                                   len(names), a, i,
                                   res.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), cap,
                                   ctypes.byref(rows), ctypes.byref(fail_t), FLUSH(),
                                   None, 1)
        eng.lib.sk_engine_free(h)
        assert st == 0
        return res[:rows.value]
else:
    run = lambda: system.simulate(0.0, stop, 1e-3, 1e-3, record, engine=engine)

exact = reset_peak()
before = proc.memory_info().rss
t0 = time.perf_counter()
result = run()
wall = time.perf_counter() - t0
after_peak = peak()
print(json.dumps(dict(before=before, peak=after_peak, nbytes=int(result.nbytes),
                      rows=len(result), columns=len(result.dtype.names), wall=wall,
                      exact_peak_reset=exact)))
"""


def memory_run(stop: float, engine: str, record, variant: str = "engine") -> dict:
    env = dict(os.environ)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(stop), engine, json.dumps(record),
                           variant], capture_output=True, text=True, env=env, cwd=root)
    if proc.returncode != 0:
        raise RuntimeError(f"memory subprocess failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def memory(quick=False, out=print) -> dict:
    stop = 10.0 if quick else 3600.0
    runs = [("compiled", "engine", stop), ("compiled", "zero-copy", stop)]
    if not quick:
        runs.append(("cosim", "engine", 60.0))  # the Python engine: 1 hour would take too long
    rows, res = [], {}
    for engine, variant, horizon in runs:
        try:
            m = memory_run(horizon, engine, MEMORY_RECORD, variant)
        except Exception as err:  # pragma: no cover
            rows.append([engine, variant, f"{horizon:g} s", "-", "-", "-", "-", f"failed: {err}"])
            continue
        inc = m["peak"] - m["before"]
        ratio = inc / m["nbytes"]
        res[(engine, variant)] = dict(m, increase=inc, ratio=ratio, stop=horizon)
        rows.append([engine, "as shipped" if variant == "engine" else
                     "what-if: no final copy", f"{horizon:g} s",
                     f"{m['rows']} x {m['columns']}", f"{m['nbytes'] / 1e6:.1f} MB",
                     f"{inc / 1e6:.1f} MB", f"{ratio:.2f}", fmt_time(m["wall"])])
    out(f"case growth, memory: duct_cleaning('reproduction'), step 1 ms, output 1 ms, "
        f"10 recorded signals {MEMORY_RECORD}; peak RSS increase measured in a subprocess "
        f"(VmHWM reset via /proc/self/clear_refs, else ru_maxrss)")
    out(table(rows, ["engine", "variant", "simulated", "result rows x cols", "result array",
                     "peak RSS increase", "increase / result", "wall time"]))
    targets = {}
    key = ("compiled", "engine")
    if key in res:
        targets[f"{stop:g} s run peaks at <= 1.5x its result array (compiled engine)"] = (
            res[key]["ratio"] <= 1.5, f"{res[key]['ratio']:.2f}x")
    for k, (ok, txt) in targets.items():
        out(f"target {k}: {verdict(ok)} ({txt})")
    return dict(results={f"{e}/{v}": r for (e, v), r in res.items()}, targets=targets)


def run(quick=False, out=print) -> dict:
    return dict(scaling=scaling(quick, out), memory=memory(quick, out))
