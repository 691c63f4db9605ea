"""Case 1: the paper's loop, 60 s at a 1 ms step, output every 1 ms, ours against peers."""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from cosim.duct.scenarios import duct_cleaning

from . import peers
from .common import RECORD, Figure, best_of, deviation, fmt_time, table, verdict

#: the hand-written C RK4 of the same ODE (c/duct_rk4.c), the peer at the C limit
HAND = "hand-written C RK4 (c/duct_rk4.c)"
STEP = OUTPUT = 1e-3


def _array(result) -> np.ndarray:
    return np.column_stack([result[n] for n in result.dtype.names[1:]])


def _columns(result, names) -> np.ndarray:
    return np.column_stack([result[n] for n in names])


def run(quick: bool = False, stop: float | None = None, repeat: int | None = None,
        skip=(), out=print) -> dict:
    stop = stop or (0.2 if quick else 60.0)
    repeat = repeat or (1 if quick else 3)
    make = lambda: duct_cleaning("reproduction")
    system = make()
    figs: dict[str, Figure] = {}
    notes = []
    out(f"case loop: duct_cleaning('reproduction'), {stop:g} s, step {STEP * 1e3:g} ms, "
        f"output every {OUTPUT * 1e3:g} ms, {len(_array(system.simulate(0, STEP, STEP, OUTPUT, RECORD)).T)} "
        f"recorded signals {RECORD}")

    def ours(engine):
        return lambda: make().simulate(0.0, stop, STEP, OUTPUT, RECORD, engine=engine)

    # reference: the Python monolithic engine (one run: it is slow)
    t, r = best_of(ours("monolithic"), 1)
    figs["python monolithic (reference)"] = Figure("python monolithic (reference)", t, _array(r))
    ref = figs["python monolithic (reference)"].data
    t, r = best_of(ours("cosim"), 1)
    figs["python co-simulation"] = Figure("python co-simulation", t, _array(r))

    # the compiled engine: the first call of a process generates C (the library is cached on
    # disk); the figure is the steady state, best of `repeat`, as the C loop
    compiled_ok = True
    try:
        t_first, _ = best_of(ours("compiled"), 1)
        t, r = best_of(ours("compiled"), repeat)
        figs["compiled engine"] = Figure("compiled engine", t, _array(r),
                                         note=f"first call in a process {fmt_time(t_first)} "
                                              f"(code generation; library cached on disk)")
        from fmu import build
        from fmu.compiled import CompiledEngine
        engine = CompiledEngine(make(), compiler=build.find_compiler())
        t, r = best_of(lambda: engine.run(0.0, stop, STEP, OUTPUT, RECORD), repeat)
        figs["compiled engine, run() only"] = Figure(
            "compiled engine, run() only", t, _array(r),
            note="engine built once outside the timing (System.simulate builds it per call)")
    except Exception as err:  # pragma: no cover - depends on peers' work
        compiled_ok = False
        figs["compiled engine"] = Figure("compiled engine", None, note=f"unavailable: {err}")

    # the exported FMU run by fmpy.simulate_fmu
    if "fmu" not in skip:
        try:
            import fmpy

            from fmu.export import export
            with tempfile.TemporaryDirectory(prefix="sk_bench_") as tmp:
                path = export(make(), Path(tmp) / "loop.fmu", fmi_version=2, step=STEP,
                              stop_time=stop)
                names = [f"{c}.{e}" for ref_ in RECORD for c, _, p in [ref_.partition(".")]
                         for e in system[c].outputs[p].elements]
                sim = lambda: fmpy.simulate_fmu(str(path), start_time=0.0, stop_time=stop,
                                                step_size=STEP, output_interval=OUTPUT,
                                                output=names)
                t, r = best_of(sim, repeat)
                figs["exported FMU, fmpy.simulate_fmu"] = Figure(
                    "exported FMU, fmpy.simulate_fmu", t, _columns(r, names),
                    note="FMI 2.0 co-simulation, export not timed")
        except Exception as err:  # pragma: no cover
            figs["exported FMU, fmpy.simulate_fmu"] = Figure("exported FMU, fmpy.simulate_fmu",
                                                             None, note=f"unavailable: {err}")

    # peers
    peer_names = []
    for name, fn in [
            ("python-control (nlsys+interconnect, RK45)",
             lambda: peers.run_control(make(), RECORD, stop, OUTPUT)),
            ("scipy solve_ivp (plain RHS, RK45)",
             lambda: peers.run_scipy(make(), RECORD, stop, OUTPUT)),
            ("PathSim (block library, RK4)",
             lambda: peers.run_pathsim(make(), RECORD, stop, OUTPUT, STEP))]:
        if any(s in name.lower() for s in skip):
            continue
        peer_names.append(name)
        try:
            t, (_, data, info) = best_of(fn, 1)
            figs[name] = Figure(name, t, data, extra=dict(nfev=info.get("nfev")))
        except Exception as err:  # pragma: no cover
            figs[name] = Figure(name, None, note=f"failed: {type(err).__name__}: {err}")

    # the limit: the same generated C driven by a C loop
    if compiled_ok:
        try:
            from .c_loop import run_c_loop
            t, data = run_c_loop(make(), RECORD, 0.0, stop, STEP, OUTPUT, repeats=repeat)
            figs["C loop over the generated C (limit)"] = Figure(
                "C loop over the generated C (limit)", t, data, note="timed inside C")
            # re-time the compiled engine right after, so both are measured under the same load
            t2, _ = best_of(ours("compiled"), repeat)
            figs["compiled engine"].seconds = min(figs["compiled engine"].seconds, t2)
            t2, _ = best_of(lambda: engine.run(0.0, stop, STEP, OUTPUT, RECORD), repeat)
            run_only = figs["compiled engine, run() only"]
            run_only.seconds = min(run_only.seconds, t2)
        except Exception as err:  # pragma: no cover
            figs["C loop over the generated C (limit)"] = Figure(
                "C loop over the generated C (limit)", None, note=f"failed: {err}")
        # the peer at the C limit: the same ODE by hand (benchmarks/hand_rk4.py), its states
        try:
            from . import hand_rk4
            t, rows = hand_rk4.run(stop, STEP, int(round(OUTPUT / STEP)), repeat)
            figs[HAND] = Figure(HAND, t, rows[:, 2:4], note="timed inside C; records the states")
        except Exception as err:  # pragma: no cover
            figs[HAND] = Figure(HAND, None, note=f"failed: {err}")

    # accuracy context: the reference's own step error (RK4 at 1 ms against 0.1 ms)
    if compiled_ok:
        fine = _array(make().simulate(0.0, stop, STEP / 10, OUTPUT, RECORD, engine="compiled"))
        notes.append(f"accuracy context: RK4 at 1 ms vs at 0.1 ms (compiled engine), max |dev| "
                     f"position {deviation(ref[:, :2], fine[:, :2]):.2e} m, all signals "
                     f"{deviation(ref, fine):.2e}")

    fixed_nfev = 4 * int(round(stop / STEP))  # RK4 at 1 ms: 4 RHS evaluations per step
    for f in figs.values():
        f.extra.setdefault("nfev", fixed_nfev)
    comp = figs["compiled engine"].seconds
    rows = []
    for f in figs.values():
        ratio = f"{f.seconds / comp:.1f}" if f.seconds and comp else "-"
        per = fmt_time(f.seconds / stop) if f.seconds else "-"
        dpos = deviation(f.data[:, :2], ref[:, :2]) if f.data is not None else float("nan")
        dall = deviation(f.data, ref) if f.data is not None else float("nan")
        nfev = f.extra.get("nfev")
        per_eval = fmt_time(f.seconds / nfev) if f.seconds and nfev else "-"
        rows.append([f.name, fmt_time(f.seconds), per, ratio, str(nfev), per_eval,
                     f"{dpos:.1e}", f"{dall:.1e}", f.note])
    out(table(rows, ["entry", "wall time", "per sim. s", "x compiled", "RHS evals",
                     "per eval", "max|dev| pos [m]", "max|dev| all", "note"]))
    for n in notes:
        out(n)
    out("(RHS evals: right-hand-side evaluations of the whole loop; fixed-step RK4 entries make "
        "4 per 1 ms step, the adaptive peers' count is measured)")
    out("(adaptive peers: RK45, rtol %g, atol %g; x compiled = wall time / compiled engine's)"
        % (peers.RTOL, peers.ATOL))

    # targets
    peer_times = [(figs[n].seconds, n) for n in peer_names if figs[n].seconds]
    targets = {}
    if comp and peer_times:
        fastest, fname = min(peer_times)
        targets["compiled >= 30x faster than the fastest peer"] = (
            fastest / comp >= 30, f"{fastest / comp:.1f}x (fastest peer: {fname})")
    climit = figs.get("C loop over the generated C (limit)")
    if comp and climit and climit.seconds:
        ro = figs["compiled engine, run() only"].seconds
        targets["compiled within 1.2x of the C loop"] = (
            comp / climit.seconds <= 1.2, f"{comp / climit.seconds:.2f}x through System.simulate; "
                                          f"{ro / climit.seconds:.2f}x for run() alone")
    hand = figs.get(HAND)
    if comp and hand and hand.seconds:
        targets["compiled within 1.1x of the hand-written C RK4"] = (
            comp / hand.seconds <= 1.1, f"{comp / hand.seconds:.2f}x through System.simulate")
    ctrl = figs.get("python-control (nlsys+interconnect, RK45)")
    if ctrl and ctrl.seconds:
        for eng in ("python co-simulation", "python monolithic (reference)"):
            mine = figs[eng]
            per_eval = (ctrl.seconds / ctrl.extra["nfev"]) / (mine.seconds / mine.extra["nfev"])
            targets[f"{eng} >= 5x faster than python-control"] = (
                ctrl.seconds / mine.seconds >= 5,
                f"{ctrl.seconds / mine.seconds:.2f}x in wall time; per RHS evaluation "
                f"{per_eval:.1f}x")
    for k, (ok, txt) in targets.items():
        out(f"target {k}: {verdict(ok)} ({txt})")
    return dict(figures=figs, targets=targets, stop=stop)
