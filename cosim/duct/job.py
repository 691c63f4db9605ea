"""The main job: the paper's 60 s duct-cleaning scenario end to end, files into an output folder.

``results.csv`` (the recorded signals at the output interval), ``figure8.png`` (in the style of
the paper's Figure 8) and ``summary.json`` (:func:`run_duct_cleaning` says what is in it); with
the load sweep also ``load_sweep.csv`` and ``load_sweep.png``.
"""
from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np

from cosim.clock import Clock
from cosim.engines import make_engine
from cosim.forked import ForkedCall
from cosim.progress import RunProgress
from cosim.results import (ResultWriter, SimulationError, check_stream_path,
                           iter_result_chunks, write_csv)

from .limits import steady_torque_demand, wall_load_limits
from .metrics import StreamingSummary, metric_names, wheel_torque_limit
from .presets import DEFAULT_PRESET, DURATION, PRESETS, STEP, TRACKERS, TRANSIENT
from .report import FigureRows, figure8, load_sweep_figure
from .report import prepare as prepare_figure
from .scenarios import RECORD, duct_cleaning

log = logging.getLogger(__name__)

ENGINES = ("compiled", "monolithic", "cosim")
#: the main job's engine: the monolithic equations in C, the closest to the converged solution
#: (docs/model.md, convergence); without a C compiler it runs as the Python monolithic engine
DEFAULT_ENGINE = "compiled"


def check_arguments(preset, stop, step, output_interval, engine, F_s, load_model,
                    wall_reaction=0.0, tracker="paper", events=None, solver=None) -> Clock:
    """Validate the job's arguments before anything runs or is written; returns the clock.
    (``solver``'s own values are checked by the compiled engine, before it runs.)"""
    options = {k: v for k, v in (("events", events), ("solver", solver)) if v is not None}
    if options and engine != "compiled":
        raise ValueError(f"{', '.join(f'{k}={v!r}' for k, v in options.items())}: options of "
                         f"engine 'compiled', not of engine {engine!r}")
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    if tracker not in TRACKERS:
        raise ValueError(f"unknown tracker {tracker!r}; choose from {', '.join(TRACKERS)}")
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose from {', '.join(ENGINES)}")
    for name, value, low, high in (("brush force F_s [N]", F_s, 0.0, math.inf),
                                   ("load_model", load_model, 0.0, 1.0),
                                   ("wall_reaction", wall_reaction, 0.0, 1.0)):
        if not (isinstance(value, (int, float)) and math.isfinite(value)
                and low <= value <= high):
            raise ValueError(f"{name} must be a number in [{low:g}, {high:g}], got {value!r}")
    return Clock(0.0, stop, step, output_interval)


def run_duct_cleaning(preset=DEFAULT_PRESET, out="out", stop=DURATION, step=STEP,
                      output_interval=0.01, engine=DEFAULT_ENGINE, F_s=50.0, load_model=1.0,
                      load_sweep=False, sweep_forces=None, sweep_stop=None,
                      wall_reaction=0.0, tracker="paper", replace=None, stream_to=None,
                      progress=False, events=None, solver=None, figure=True) -> dict:
    """Run the scenario; write results.csv, figure8.png, summary.json (and the load sweep).

    Every step is recorded for the metrics (a saturation episode of a few steps counts); the
    CSV and the figure hold the output points (``output_interval`` [s]). The tracking errors are
    judged after ``min(10 s, stop / 2)``. ``summary.json``: the settings that ran (preset, the
    engine that actually ran, step, window), the metrics of :func:`cosim.duct.metrics.summarize`
    (keys carry their unit), ``status`` and ``reasons``, and the ``assumptions`` the run rests
    on, with the limits where they would fail. ``tracker``: 'paper' or 'observer' (the
    paper's tracker fed a load observer's estimate: docs/tracker-observer.md).
    ``stream_to``: a .npy or .csv file the every-step record is streamed to (memory bounded
    however long the run, :class:`cosim.results.ResultWriter`), then read back once a chunk
    at a time: the metrics of every step (:class:`cosim.duct.metrics.StreamingSummary`, the
    numbers of the in-memory run), results.csv's output points written as they come, the
    figure drawn from their per-bucket extremes (:class:`cosim.duct.report.FigureRows`).
    ``replace``: ``{component: FMU path}``, FMUs in place of the scenario's blocks
    (:func:`cosim.duct.scenarios.replace_components`; the load sweep's runs too).
    ``progress``: progress bars on stderr when it is a terminal (:mod:`cosim.progress`).
    ``events`` ('land') and ``solver`` ('dopri5' or ``{'method': 'dopri5', 'rtol': ...,
    'atol': ...}``): options of the compiled engine (:class:`fmu.compiled.CompiledEngine`),
    the load sweep's runs too; the summary's ``solver`` and ``events`` say what ran (RK4 at
    fixed steps by default), and the figure's title. ``figure`` False: no figure8.png (its
    drawing is most of a warm run's time; the load sweep's figure is still drawn). On Linux
    figure8.png is drawn by a child process forked before the run (:mod:`cosim.forked`: it
    imports matplotlib meanwhile), or by the :class:`~cosim.forked.ForkedCall` given as
    ``figure`` (forked earlier by its caller: ``cosim run`` forks before importing this
    module); this call returns once it is written, and raises its error after results.csv and
    summary.json are written.
    """
    clock = check_arguments(preset, stop, step, output_interval, engine, F_s, load_model,
                            wall_reaction, tracker, events, solver)
    options = {k: v for k, v in (("events", events), ("solver", solver)) if v is not None}
    if stream_to is not None:
        stream_to = check_stream_path(stream_to)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output folder {str(out)!r} exists and is not a folder")
    # figure8 is drawn by a child forked now: it imports matplotlib while this process builds
    # and runs the system, and draws while this one writes results.csv (cosim.forked)
    drawing = (figure if isinstance(figure, ForkedCall) else
               ForkedCall("figure8.png", prepare_figure) if figure else None)
    try:
        with RunProgress(f"duct-cleaning {preset}", stop, progress) as bar:
            bar.stage("building the equations" + (" and the C" if engine == "compiled" else ""))
            system = duct_cleaning(preset, F_s=F_s, load_model=load_model,
                                   brush={"wall_reaction": wall_reaction}, tracker=tracker,
                                   replace=replace)
            runner = make_engine(system, engine, **options)
            bar.stage(f"simulating ({runner.name})")
            out.mkdir(parents=True, exist_ok=True)
            tau_limit = wheel_torque_limit(preset)
            transient = min(TRANSIENT, stop / 2)
            load = ("load known" if load_model == 1 else "load unknown" if load_model == 0
                    else f"load_model {load_model:g}")
            summary = {"status": "ok", "reasons": [], "preset": preset, "engine": runner.name,
                       "engine_requested": engine, "tracker": f"{tracker}, {load}",
                       "F_s_N": F_s, "wall_reaction": wall_reaction,
                       "solver": _solver_of(runner),
                       "events": events or "none", "stop_s": stop, "step_s": step,
                       "metrics_sampled_every_s": step,
                       "csv_output_interval_s": clock.output_ticks / clock.D,
                       "error_window_s": [transient, stop], "wheel_torque_limit_Nm": tau_limit}
            if replace:
                summary["replaced"] = {name: str(getattr(system[name], "path", new))
                                       for name, new in replace.items()}
            if runner.name != engine:
                log.warning("engine %r ran as %r (no C compiler)", engine, runner.name)
            error = None
            try:
                full = runner.run(0.0, stop, step, step, RECORD, progress=bar,
                                  **({} if stream_to is None else {"stream_to": stream_to}))
            except SimulationError as err:  # keep and report what was computed before it
                full, error = err.result, err
                log.error("run failed: %s", err)
            bar.stage("writing results and figure")
            if stream_to is not None:  # the file read once, a chunk at a time
                result, metrics = _from_stream(stream_to, clock, out / "results.csv",
                                               StreamingSummary(transient, tau_limit))
                summary["streamed_to"] = str(stream_to)
            else:
                result = _output_points(full, clock)
                metrics = StreamingSummary(transient, tau_limit)
                metrics.add(full)
            try:
                summary.update(metrics.summary())
            except ValueError as err:  # a run that failed early has nothing after the transient
                summary["metrics"] = f"not available: {err}"
            if error is not None:
                summary.update(status="failed", error=str(error))
                summary["reasons"] = [f"the simulation failed at t = {error.time:.6g} s: "
                                      f"{error}"] + summary.get("reasons", [])
            summary["assumptions"] = _assumptions(system, preset, F_s, wall_reaction, summary)
            if drawing is not None:
                drawing.start(figure8, result, out / "figure8.png", tau_limit, transient=transient,
                              summary=summary)
            if stream_to is None:  # the streamed run's CSV was written as its file was read
                write_csv(result, out / "results.csv")
        stopped = None
        if load_sweep:
            summary["load_sweep"], stopped = _load_sweep(
                preset, out, sweep_forces, sweep_stop or stop, step, engine,
                min(TRANSIENT, (sweep_stop or stop) / 2), tracker, replace, progress, options)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if drawing is not None:  # figure8.png complete, or its error raised: the rest is written
            drawing.result()
        if stopped is not None:  # Ctrl-C in the load sweep: raised once its runs are written
            raise stopped
    finally:
        if drawing is not None:
            drawing.close()  # the child ended (nothing drawn if the run failed before it)
    return summary


def _solver_of(runner) -> dict:
    """What integrated the run: {'method': 'rk4'} (fixed steps: every engine's default), or the
    compiled engine's DOPRI5 with its tolerances."""
    solver = getattr(runner, "solver", None) or {}
    return dict(solver) if solver.get("method", "rk4") != "rk4" else {"method": "rk4"}


def _from_stream(path, clock: Clock, csv_path: Path, metrics: StreamingSummary):
    """One pass over an every-step record streamed to ``path``, a chunk at a time: every row
    into ``metrics`` (the summary of every step, as in memory), the output points appended
    to ``csv_path``; returns (the rows the figure draws, :class:`FigureRows`; ``metrics``).
    Memory: a chunk and the figure's rows, whatever the run's length."""
    writer, rows, first = None, FigureRows(clock.n_outputs()), 0
    try:
        for chunk in iter_result_chunks(path):
            if writer is None:
                writer = ResultWriter(csv_path, list(chunk.dtype.names[1:]))
            metrics.add(chunk)
            points = _output_points(chunk, clock, first)
            writer.write(points.view(np.float64).reshape(len(points), -1))
            rows.add(points)
            first += len(chunk)
    finally:
        if writer is not None:
            writer.close()
    if writer is None:
        raise ValueError(f"{path}: no rows were written")
    return rows.result(), metrics


def _output_points(full: np.ndarray, clock: Clock, first: int = 0) -> np.ndarray:
    """The rows of a run recorded at every step that fall on the clock's output points
    (``first``: the step number of ``full``'s first row)."""
    ticks = np.minimum(np.arange(first, first + len(full)) * clock.step_ticks,
                       clock.stop_tick - clock.start_tick)
    keep = (ticks % clock.output_ticks == 0) | (ticks == clock.stop_tick - clock.start_tick)
    return full[keep]


def _assumptions(system, preset, F_s, wall_reaction, summary) -> list[str]:
    """What the run takes for granted, with the numbers at which it would stop holding; adds the
    arithmetic of a stall to the summary's reasons."""
    platform, brush = system["platform"].block, system["brush"].block
    notes = []
    if F_s > 0 and wall_reaction == 0:
        limits = wall_load_limits(platform, brush)
        notes.append(f"the side wall's reaction F_s = {F_s:g} N is left out (the paper's eq 22): "
                     f"the duct is taken to carry it; carried by the wheels it would slide the "
                     f"platform sideways above F_s = {limits.slide_force:.1f} N and tip it over "
                     f"above {limits.tip_force:.1f} N (brush wall_reaction = 1)")
    if summary.get("status") == "stalled":
        demand = steady_torque_demand(platform, F_s)
        limit = summary["wheel_torque_limit_Nm"]
        if demand > limit:
            summary["reasons"].append(
                f"holding the reference speed needs {demand:.2f} N.m per side against the "
                f"rolling resistance r mu_x (m g + F_s) / 2, {demand / limit:.1f} times the "
                f"{limit:g} N.m wheel-side limit of preset '{preset}' (docs/presets.md)")
    notes.append("the wheels roll without longitudinal slip and the ICR stays at d = "
                 f"{platform['d']:g} m (eq 7): checked by traction_use <= 1 at every step")
    return notes


def _load_sweep(preset, out, forces, stop, step, engine, transient, tracker="paper",
                replace=None, progress=False, options=None):
    """Max error after the transient against brush force, tracker knowing / ignoring the load:
    (the summary's entry, the SweepInterrupted of a Ctrl-C or None). After Ctrl-C the
    finished runs are written, the others are 'not run'."""
    from cosim.sweeps import SweepInterrupted, sweep
    forces = [float(f) for f in (np.linspace(0.0, 100.0, 11) if forces is None else forces)]
    stopped = None
    try:
        table = sweep("cosim.duct.scenarios:duct_cleaning",
                      grid={"F_s": forces, "load_model": [1.0, 0.0]},
                      fixed={"preset": preset, "tracker": tracker,
                             **({"replace": replace} if replace else {})},
                      stop_time=stop, step=step, engine=engine, transient=transient,
                      tau_limit=wheel_torque_limit(preset), progress=progress,
                      simulate=options or None)
    except SweepInterrupted as err:
        stopped, table = err, err.result
    table.to_csv(out / "load_sweep.csv")
    ex, ey = metric_names(transient)[:2]
    curves, statuses = {}, {}
    for known in (1.0, 0.0):
        done = {r["F_s"]: r for r in table.rows if r["load_model"] == known}
        rows = [done.get(f) for f in forces]
        # a failed run has no metrics: None in the summary, a gap in the figure
        curves[known] = [None if r is None or r["status"] == "failed" else max(r[ex], r[ey])
                         for r in rows]
        statuses[known] = ["not run" if r is None else r["status"] for r in rows]
        for r in rows:
            if r is not None and r["status"] == "failed":
                log.warning("load sweep: run F_s=%g, load_model=%g failed: %s", r["F_s"],
                            known, r.get("error", ""))
    load_sweep_figure(forces, curves[1.0], curves[0.0], statuses[1.0], statuses[0.0],
                      out / "load_sweep.png", title=f"preset '{preset}', engine {engine}, "
                      f"{stop:g} s per run, errors after {transient:g} s")
    entry = {"F_s_N": forces, "max_error_mm_load_known": curves[1.0],
             "status_load_known": statuses[1.0], "max_error_mm_load_ignored": curves[0.0],
             "status_load_ignored": statuses[0.0]}
    if stopped is not None:
        entry.update(interrupted=True, runs_finished=len(table), runs_planned=stopped.planned)
    return entry, stopped
