"""Work-precision of the duct loop: wall time against the maximum position error of the
tracked point, for every engine and peer, against a true reference.

    PYTHONPATH=. python -m benchmarks.precision               # table + docs/figures plot
    PYTHONPATH=. python -m benchmarks.precision --reference   # regenerate the reference
    PYTHONPATH=. python -m benchmarks.run --case precision    # the same, from the runner

The reference: ``duct_cleaning('reproduction')`` integrated piecewise between the brush's
switching instants (theta(t) = (pi/2)(1 - cos(2 pi t / period)) crosses theta_c and
pi - theta_c at instants known in closed form), each piece by scipy's DOP853 at rtol 1e-13
on the loop's right-hand side, so no step straddles a discontinuity of the brush load; the
motor's saturation (a kink, not a jump) is left to the error control. Its own error is
estimated by the same integration at rtol 1e-12. It is stored compactly
(benchmarks/data/precision_reference.npz: the tracked point every 10 ms).

Error of a run: the largest distance [m] between its tracked point and the reference's over
the 10 ms output points. Peers, each on the same generated block functions
(:mod:`benchmarks.peers`): scipy ``solve_ivp`` (RK45 and DOP853) straight through, the same
restarted at the switching instants (switch-aware), SUNDIALS CVODE (BDF, as bundled by fmpy:
``fmpy.simulate_fmu(solver='CVode')`` on the exported model-exchange FMU); ours: the compiled
engine and the Python engines at several fixed RK4 steps, and the compiled engine with its
steps landing on the switching instants (``events='land'``), with RK4 or with Dormand-Prince
5(4) under error control (``solver='dopri5'``, rtol 1e-3 ... 1e-11, atol = rtol / 1000). For every error level 1e-4 ... 1e-8 m
the table gives the fastest configuration of each entry reaching it.
"""
from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import machine, table

HERE = Path(__file__).resolve().parent
REFERENCE = HERE / "data" / "precision_reference.npz"
PLOT = HERE.parent / "docs" / "figures" / "work-precision.png"
STOP, OUTPUT = 20.0, 0.01
LEVELS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
POSITION = "platform.z"  # the tracked point (X, Y) [m]
#: the compiled engine with its steps split at the brush's switching instants
LANDING = "compiled engine, events='land' (RK4)"
#: the compiled engine with Dormand-Prince 5(4), error control, landing on the switches
DOPRI5 = "compiled engine, DOPRI5, events='land'"
REF_RTOL, REF_ATOL = 1e-13, 1e-15
GAP = 1e-12  # [s] kept clear of each switching instant by the pieces (see scipy_run)


def make_system():
    from cosim.duct.scenarios import duct_cleaning
    return duct_cleaning("reproduction")


def switching_instants(system, stop: float) -> list[float]:
    """The instants in (0, stop) [s] at which the brush changes contact (left wall, top, right
    wall): its declared time events (BrushArmLoad, theta(t) = theta_c or pi - theta_c)."""
    brush = system["brush"].block
    out, t = [], brush.next_event(0.0)
    while t < stop:
        out.append(t)
        t = brush.next_event(t)
    return out


def output_times(stop: float) -> np.ndarray:
    return np.linspace(0.0, stop, int(round(stop / OUTPUT)) + 1)


def _positions(rhs, times, states) -> np.ndarray:
    """The tracked point at the output points, from the states (``rhs.recorded``: the
    platform's output function restricted to the point)."""
    return np.array([rhs.recorded(t, states[:, k]) for k, t in enumerate(times)])


def peer_rhs(system):
    """The peers' right-hand side: :class:`benchmarks.peers.FusedRHS` (one generated
    straight-line function of the whole loop, Python floats), recording the tracked point.
    Built once, outside the timed runs, like a peer's own model set-up."""
    from .peers import FusedRHS
    return FusedRHS(system, [POSITION])


def rhs_costs(system, calls: int = 20000) -> str:
    """One line: the cost of one evaluation [us] of the peers' right-hand side
    (:func:`peer_rhs`, FusedRHS) beside LoopRHS (block by block), best of 3 at one state."""
    import time

    from .peers import LoopRHS
    costs = []
    for rhs in (peer_rhs(system), LoopRHS(system, [POSITION])):
        X, best = np.asarray(rhs.x0, dtype=float) + 0.1, math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(calls):
                rhs(1.234, X)
            best = min(best, (time.perf_counter() - t0) / calls)
        costs.append(best * 1e6)
    return (f"peers' right-hand side: FusedRHS {costs[0]:.1f} us per evaluation, LoopRHS "
            f"(block by block) {costs[1]:.1f} us")


def saturation_events(system, rhs):
    """Event functions of the motor saturation's onsets and ends: |tau_cmd / n| - tau_max per
    side (state events: a kink of the torque where the tracker's command meets the limit)."""
    from .peers import signal_index
    motor = system["motor"].block
    n, limit = motor["gear_ratio"], motor["tau_max"]
    where = signal_index(rhs.nodes, ["tracker.tau_cmd"])

    def event(k):
        i, j = where[k]
        return lambda t, X: abs(rhs.outputs(t, X)[0][i][j] / n) - limit
    return [event(k) for k in range(len(where))]


def _piece(solve, rhs, a, b, x, t_out, events):
    """Integrate [a, b] from x, restarting at every root of ``events`` (the restart steps
    over the root's own 1e-9 s without events, so a root is not found twice). Returns
    (output times in [a, b), states there, the state at b, RHS evaluations)."""
    ts, ys, nfev = [], [], 0
    while True:
        inside = t_out[(t_out >= a) & (t_out < b)]
        sol = solve(a, b, x, np.append(inside, b), events)
        sol.t, sol.y = np.asarray(sol.t), np.asarray(sol.y).reshape(len(x), -1)
        nfev += sol.nfev
        if sol.status == 1:  # stopped at an event
            te = min(t[0] for t in sol.t_events if len(t))
            keep = sol.t < te
            ts.append(sol.t[keep])
            ys.append(sol.y[:, keep])
            ye = next(y[0] for t, y in zip(sol.t_events, sol.y_events) if len(t) and t[0] == te)
            hop = min(te + 1e-9, b)
            if hop - te > 1e-12:
                step = solve(te, hop, ye, np.array([hop]), None)  # past the root
                nfev += step.nfev
                ye = step.y[:, -1]
            a, x = hop, ye
            if hop >= b:  # the root is the piece's end (a jump of the brush load)
                return np.concatenate(ts), np.concatenate(ys, axis=1), x, nfev
            continue
        ts.append(sol.t[:-1])
        ys.append(sol.y[:, :-1])
        return np.concatenate(ts), np.concatenate(ys, axis=1), sol.y[:, -1], nfev


def scipy_run(system, stop, method, rtol, atol, restart: bool, state_events: bool = False,
              rhs=None):
    """solve_ivp on the loop's right-hand side (``rhs``, default :func:`peer_rhs`), straight
    through or restarted at every switching instant (then no step straddles a jump of the
    brush load), and with ``state_events`` also at every onset and end of the motor
    saturation. Returns (positions at the output points, RHS evaluations)."""
    from scipy.integrate import solve_ivp

    rhs = peer_rhs(system) if rhs is None else rhs
    t_out = output_times(stop)
    edges = [0.0] + (switching_instants(system, stop) if restart else []) + [stop]
    events = None
    if state_events:
        events = saturation_events(system, rhs)
        for ev in events:
            ev.terminal = True

    def solve(a, b, x, t_eval, evs):
        sol = solve_ivp(rhs, (a, b), x, method=method, rtol=rtol, atol=atol, t_eval=t_eval,
                        events=evs)
        if not sol.success:
            raise RuntimeError(f"solve_ivp {method} on [{a}, {b}]: {sol.message}")
        return sol

    x, nfev, ts, ys = np.asarray(rhs.x0, float), 0, [], []
    for a, b in zip(edges, edges[1:]):
        # theta(t) at a switching instant rounds to either side of theta_c: each piece stops
        # GAP short of it and the next starts GAP after, so every stage of a piece sees the
        # piece's own branch (the 2 GAP skipped move the point by ~1e-13 m)
        a_in = a + GAP if a > 0.0 else a
        b_in = b - GAP if b < stop else b
        t, y, x, n = _piece(solve, rhs, a_in, b_in, x, t_out, events)
        ts.append(t)
        ys.append(y)
        nfev += n
    ts.append(np.array([stop]))  # the last output point
    ys.append(x[:, None])
    times, states = np.concatenate(ts), np.concatenate(ys, axis=1)
    return _positions(rhs, times, states), nfev


def make_reference(stop: float = STOP, path: Path = REFERENCE) -> dict:
    """Integrate the reference (and its rtol 1e-12 check) and store it at ``path``."""
    system = make_system()
    t0 = time.perf_counter()
    z, nfev = scipy_run(system, stop, "DOP853", REF_RTOL, REF_ATOL, restart=True,
                        state_events=True)
    seconds = time.perf_counter() - t0
    z12, _ = scipy_run(system, stop, "DOP853", 1e-12, 1e-14, restart=True, state_events=True)
    own = float(np.max(np.hypot(*(z - z12).T)))
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, t=output_times(stop), z=z, stop=stop, rtol=REF_RTOL,
                        nfev=nfev, seconds=seconds, own_error=own)
    return dict(stop=stop, nfev=nfev, seconds=seconds, own_error=own)


def load_reference(stop: float):
    if not REFERENCE.exists():
        raise FileNotFoundError(f"{REFERENCE} is missing: python -m benchmarks.precision "
                                f"--reference")
    data = np.load(REFERENCE)
    if float(data["stop"]) < stop - 1e-12:
        raise ValueError(f"{REFERENCE} covers {float(data['stop'])} s, not {stop} s: "
                         f"regenerate it with --reference --stop {stop}")
    n = len(output_times(stop))
    return data["z"][:n], float(data["own_error"])


def max_error(z, ref) -> float:
    return float(np.max(np.hypot(*(np.asarray(z) - ref).T)))


def _best(fn, repeat):
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _engine_positions(result) -> np.ndarray:
    return np.column_stack([result[f"{POSITION}[1]"], result[f"{POSITION}[2]"]])


def configurations(stop, quick, skip=()):
    """(entry, setting, callable returning positions at the output points, repeats)."""
    system = make_system()
    steps = [2e-3, 1e-3] if quick else [1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5]
    py_steps = [2e-3] if quick else [2e-3, 1e-3, 5e-4]
    rtols = [1e-6] if quick else [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11]
    out = []

    def engine(name, h, events=None, solver=None):
        def run():
            r = system.simulate(0.0, stop, h, OUTPUT, [POSITION], engine=name, events=events,
                                solver=solver)
            return _engine_positions(r)
        return run

    for h in steps:
        out.append(("compiled engine (RK4)", f"h = {h * 1e3:g} ms", engine("compiled", h), 5))
    for h in steps:
        out.append((LANDING, f"h = {h * 1e3:g} ms", engine("compiled", h, "land"), 5))
    for rtol in rtols:  # macro steps of the output interval, the steps are the solver's
        out.append((DOPRI5, f"rtol {rtol:g}", engine("compiled", OUTPUT, "land", {
            "method": "dopri5", "rtol": rtol, "atol": rtol * 1e-3}), 5))
    for name, label in (("monolithic", "python monolithic (RK4)"),
                        ("cosim", "python co-simulation (RK4)")):
        if any(s in label.lower() for s in skip):
            continue
        for h in py_steps:
            out.append((label, f"h = {h * 1e3:g} ms", engine(name, h), 1))
    rhs = peer_rhs(system)
    for method in ("RK45", "DOP853"):
        for restart in (False, True):
            label = f"scipy {method}" + (", switch-aware" if restart else "")
            if any(s in label.lower() for s in skip):
                continue
            for rtol in rtols:
                out.append((label, f"rtol {rtol:g}", lambda m=method, r=rtol, rs=restart:
                            scipy_run(system, stop, m, r, r * 1e-3, rs, rhs=rhs)[0], 1))
    if "cvode" not in skip:
        out.extend(_cvode_configurations(stop, rtols))
    return out


def _cvode_configurations(stop, rtols):
    try:
        import fmpy

        from fmu.export import export
    except ImportError as err:  # pragma: no cover - fmpy is a dependency
        return [("SUNDIALS CVODE (fmpy, ME FMU)", "unavailable", err, 1)]
    folder = tempfile.mkdtemp(prefix="sk_precision_")
    path = export(make_system(), Path(folder) / "loop.fmu", fmi_version=2, step=1e-3,
                  stop_time=stop, model_exchange=True)
    names = [f"{POSITION}[1]", f"{POSITION}[2]"]
    out = []
    for rtol in rtols:
        def run(r=rtol):
            res = fmpy.simulate_fmu(str(path), start_time=0.0, stop_time=stop,
                                    fmi_type="ModelExchange", solver="CVode",
                                    relative_tolerance=r, output_interval=OUTPUT,
                                    output=names)
            return _fmpy_positions(res, names, stop)
        out.append(("SUNDIALS CVODE (fmpy, ME FMU)", f"rtol {rtol:g}", run, 1))
    return out


def _fmpy_positions(res, names, stop) -> np.ndarray:
    """The fmpy result at the output points (it may add rows at events: the last row of
    each output time is kept)."""
    t = res["time"]
    grid = output_times(stop)
    idx = np.searchsorted(t, grid + 1e-9, side="right") - 1
    if np.any(np.abs(t[idx] - grid) > 1e-9):
        raise RuntimeError("fmpy's result misses output points")
    return np.column_stack([res[n][idx] for n in names])


def run(quick: bool = False, stop: float | None = None, skip=(), plot: Path | None = PLOT,
        out=print) -> dict:
    stop = stop or (0.5 if quick else STOP)
    if quick:  # the reference integrated here (a smoke test, not a measurement)
        system = make_system()
        ref, _ = scipy_run(system, stop, "DOP853", 1e-11, 1e-13, restart=True)
        own = math.nan
    else:
        ref, own = load_reference(stop)
    out(f"case precision: duct_cleaning('reproduction'), {stop:g} s, tracked point every "
        f"{OUTPUT * 1e3:g} ms; reference DOP853 rtol {REF_RTOL:g} piecewise between the "
        f"{len(switching_instants(make_system(), stop))} switching instants (own error "
        f"{own:.1e} m against rtol 1e-12)")
    if not quick:
        out(rhs_costs(make_system()))
    results, warm = [], set()
    if quick:
        skip = tuple(skip) + ("cvode",)  # the FMU build would dominate a smoke test
    for entry, setting, fn, repeat in configurations(stop, quick, skip):
        if isinstance(fn, Exception):
            out(f"  {entry}: failed: {fn}")
            continue
        try:
            if repeat > 1 or entry not in warm:  # builds, caches, imports: not timed
                fn()
                warm.add(entry)
            seconds, z = _best(fn, repeat)
            err = max_error(z, ref)
        except Exception as exc:  # noqa: BLE001 - a peer that fails is reported, not fatal
            out(f"  {entry} {setting}: failed: {exc}")
            continue
        results.append(dict(entry=entry, setting=setting, seconds=seconds, error=err))
        out(f"  {entry:36s} {setting:14s} {seconds * 1e3:10.2f} ms   max error {err:.2e} m")
    rows, summary = work_precision(results)
    out("")
    out(table(rows[1:], rows[0]))
    if plot is not None and not quick:
        write_plot(results, plot, stop)
        out(f"plot: {plot.relative_to(HERE.parent)}")
    return dict(results=results, levels=summary)


def work_precision(results):
    """Per error level, the fastest configuration of each entry reaching it, and the ratio
    of the fastest peer (not ours) to the fastest compiled-engine configuration (fixed steps
    or landing on the switches)."""
    entries = list(dict.fromkeys(r["entry"] for r in results))
    header = ["max error <="] + entries + ["fastest peer / compiled"]
    rows, summary = [header], {}
    ours = ("compiled engine", "python ")
    for level in LEVELS:
        best = {}
        for e in entries:
            ok = [r for r in results if r["entry"] == e and r["error"] <= level]
            best[e] = min(ok, key=lambda r: r["seconds"]) if ok else None
        comps = [best[e] for e in entries if e.startswith("compiled engine") and best[e]]
        comp = min(comps, key=lambda r: r["seconds"]) if comps else None
        peers = [b for e, b in best.items() if b is not None and not e.startswith(ours)]
        fastest = min(peers, key=lambda r: r["seconds"]) if peers else None
        ratio = fastest["seconds"] / comp["seconds"] if comp and fastest else None
        summary[level] = dict(compiled=comp, fastest_peer=fastest, ratio=ratio)
        cells = [f"{b['seconds'] * 1e3:.1f} ms ({b['setting']})" if b else "not reached"
                 for b in best.values()]
        verdict = (f"{ratio:.1f}x ({fastest['entry']}; compiled: {comp['entry']}, "
                   f"{comp['setting']})" if ratio is not None else
                   "no peer reaches it" if comp else "compiled does not reach it")
        rows.append([f"{level:.0e} m"] + cells + [verdict])
    return rows, summary


def write_plot(results, path: Path, stop: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(10, 5.5))
    markers = "os^vD<>ph"
    for k, entry in enumerate(dict.fromkeys(r["entry"] for r in results)):
        rs = [r for r in results if r["entry"] == entry]  # in setting order (step, rtol)
        ax.loglog([r["error"] for r in rs], [r["seconds"] for r in rs], "-" + markers[k % 9],
                  label=entry, ms=4)
    for level in LEVELS:
        ax.axvline(level, color="0.85", lw=0.8, zorder=0)
    ax.set_xlabel("max position error of the tracked point [m]")
    ax.set_ylabel("wall time [s]")
    ax.set_title(f"work-precision, duct loop, {stop:g} s (reference: DOP853 rtol 1e-13, "
                 f"piecewise)", fontsize=10)
    ax.invert_xaxis()
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.precision",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--reference", action="store_true", help="regenerate the reference")
    ap.add_argument("--stop", type=float, default=STOP)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip", action="append", default=[])
    args = ap.parse_args(argv)
    print(f"machine: {machine()}")
    print(f"load average at start: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    if args.reference:
        info = make_reference(args.stop)
        print(f"reference {REFERENCE.relative_to(HERE.parent)}: {info}")
        return 0
    run(quick=args.quick, stop=None if args.quick else args.stop, skip=args.skip)
    print(f"load average at end: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
