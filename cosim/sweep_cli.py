"""``cosim sweep``: parameter sweeps and Monte Carlo runs from the command line.

Writes into ``--out``: ``sweep.csv`` (one row per run), ``sweep.json`` (the settings, the seed,
how it ran), one figure per metric (``<metric>.png``) and, with ``--keep-traces``, each run's
recorded signals as ``traces/run_NNNN.csv``. Examples are in docs/sweeps.md. Ctrl-C keeps the
runs finished so far: sweep.csv holds them, sweep.json says ``"interrupted": true`` with the
number of runs planned, no figures are drawn, and the exit code is 130.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .cli_tools import add_progress_option
from .duct.presets import DURATION, STEP, TRANSIENT

# numpy, the sweep machinery and the metrics are imported by the functions that run a sweep,
# not here: building the `cosim` command's parser (every command, `cosim run` too) imports
# this module, and a warm `cosim run duct-cleaning` forks its figure's process before numpy


def parse_value(text: str):
    """'1.5' -> 1.5, 'true'/'false' -> bool, anything else stays a string (e.g. a preset)."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return float(text)
    except ValueError:
        return text.strip()


def parse_values(text: str) -> list:
    """'a,b,c' -> a list; 'start:stop:count' -> ``count`` equally spaced numbers, ends included."""
    if ":" in text and "," not in text:
        parts = text.split(":")
        try:
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
        except (ValueError, IndexError):
            raise ValueError(f"grid values {text!r}: expected 'start:stop:count' "
                             f"(e.g. 0:100:11) or a list 'a,b,c'") from None
        if len(parts) != 3 or count < 1:
            raise ValueError(f"grid values {text!r}: expected 'start:stop:count', count >= 1")
        import numpy as np
        return [float(v) for v in np.linspace(start, stop, count)]
    values = [parse_value(v) for v in text.split(",") if v.strip()]
    if not values:
        raise ValueError(f"grid values {text!r}: empty")
    return values


def parse_distribution(text: str):
    """'uniform:low:high', 'normal:mean:std[:low:high]' or 'choice:a,b,c'."""
    from .sweeps import Choice, Normal, Uniform
    kind, _, rest = text.partition(":")
    kind = kind.strip().lower()
    try:
        if kind == "choice":
            return Choice(tuple(parse_value(v) for v in rest.split(",") if v.strip()))
        numbers = [float(v) for v in rest.split(":")]
        if kind == "uniform" and len(numbers) == 2:
            return Uniform(*numbers)
        if kind == "normal" and len(numbers) in (2, 4):
            return Normal(*numbers)
    except ValueError as err:
        raise ValueError(f"distribution {text!r}: {err}") from None
    raise ValueError(f"distribution {text!r}: expected 'uniform:low:high', "
                     f"'normal:mean:std[:low:high]' or 'choice:a,b,c'")


def _assignments(items, parse, option):
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"{option} {item!r}: expected NAME=VALUE")
        if name.strip() in out:
            raise ValueError(f"{option}: {name.strip()!r} given twice")
        out[name.strip()] = parse(value)
    return out


def _counts(result) -> dict:
    """{status: number of runs}, in the order statuses first appear."""
    counts: dict = {}
    for row in result.rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    return counts


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``sweep`` command to an ``argparse`` subparsers object."""
    p = subparsers.add_parser(
        "sweep", help="run a scenario over a parameter grid or random samples (Dask)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default=None,
                   help="builder of the System, 'package.module.function' (default: "
                        "cosim.sweeps.DEFAULT_SCENARIO, the duct-cleaning scenario)")
    p.add_argument("--grid", action="append", metavar="NAME=VALUES",
                   help="grid axis, e.g. brush.F_s=0:100:11 or tracker.load_model=0,1 "
                        "(repeat; cartesian product)")
    p.add_argument("--sample", action="append", metavar="NAME=DIST",
                   help="random parameter, e.g. platform.mu_x=uniform:0.8:1.0, "
                        "platform.mu_y=normal:0.1:0.02:0:1 (repeat)")
    p.add_argument("--samples", type=int, metavar="N", help="number of random draws")
    p.add_argument("--seed", type=int, help="seed of the draws (default: fresh, saved in sweep.json)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="value for every run, e.g. preset=reproduction (repeat)")
    p.add_argument("--stop-time", "--stop", dest="stop_time", type=float, default=None,
                   help=f"simulated time per run [s] (default: the scenario's; duct cleaning "
                        f"{DURATION:g})")
    p.add_argument("--step", type=float, default=None,
                   help=f"macro step [s] (default: the scenario's; duct cleaning {STEP:g})")
    p.add_argument("--output-interval", type=float, default=None,
                   help="output interval [s] (default: the scenario's; duct cleaning: every "
                        "step)")
    p.add_argument("--engine", default=None, choices=("cosim", "monolithic", "compiled"),
                   help="master engine (default: the scenario's; duct cleaning compiled)")
    p.add_argument("--transient", type=float, default=None,
                   help=f"errors are judged after this time [s] (default: the scenario's; "
                        f"duct cleaning {TRANSIENT:g})")
    p.add_argument("--tau-limit", type=float,
                   help="wheel torque limit [N.m] for the share at the limit "
                        "(default: the motor block's own at_limit flag)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--serial", action="store_true", help="run in this process, no Dask")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster)")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (default: nproc)")
    p.add_argument("--batch-size", type=int, help="runs per Dask task (default: ~8 tasks/worker)")
    p.add_argument("--keep-traces", action="store_true", help="write each run's signals as CSV")
    p.add_argument("--x", metavar="NAME", help="x axis of the figures (default: first varied)")
    p.add_argument("--out", default="sweep_out", help="output folder (default %(default)s)")
    add_progress_option(p)
    p.set_defaults(handler=run)
    return p


def run(args) -> int:
    """Run the sweep described by ``args``. Exit code 0 when it completed (failed runs are
    rows of the table, not errors of the sweep), 1 if every run failed, 2 for bad arguments;
    after Ctrl-C the finished runs are written and SweepInterrupted raised (exit code 130)."""
    import numpy as np

    from .duct.metrics import unit_of
    from .results import write_csv
    from .sweeps import DEFAULT_SCENARIO, SweepInterrupted, plot_sweep, sweep
    if args.scenario is None:
        args.scenario = DEFAULT_SCENARIO
    try:
        grid = _assignments(args.grid, parse_values, "--grid")
        samples = _assignments(args.sample, parse_distribution, "--sample")
        fixed = _assignments(args.set, parse_value, "--set")
    except ValueError as err:
        print(f"cosim sweep: {err}", file=sys.stderr)
        return 2
    if not grid and not samples:
        print("cosim sweep: nothing to vary: give --grid and/or --sample", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"cosim sweep: --out {str(out)!r} exists and is not a folder", file=sys.stderr)
        return 2
    stopped = None
    try:
        result = sweep(args.scenario, grid=grid, samples=samples,
                       n_samples=args.samples if samples else None, seed=args.seed,
                       fixed=fixed, stop_time=args.stop_time, step=args.step,
                       output_interval=args.output_interval, engine=args.engine,
                       transient=args.transient, tau_limit=args.tau_limit,
                       keep_traces=args.keep_traces,
                       executor="serial" if args.serial else "dask",
                       scheduler=args.scheduler, n_workers=args.workers,
                       batch_size=args.batch_size, progress=not args.no_progress)
    except SweepInterrupted as err:  # Ctrl-C: keep the runs that finished
        stopped, result = err, err.result
    csv_path = result.to_csv(out / "sweep.csv")
    for run_index, trace in result.traces.items():
        write_csv(trace, out / "traces" / f"run_{run_index:04d}.csv")
    if stopped is not None:
        _interrupted(args, stopped, csv_path, grid, samples, fixed)
    figures = []
    if result.completed.any():
        for metric in result.metrics:
            path = out / f"{metric}.png"
            plot_sweep(result, metric, x=args.x, path=path, unit=unit_of(metric))
            figures.append(path)
    info = _info(args, result, grid, samples, fixed)
    _write_info(out, info)

    counts = ", ".join(f"{n} {status}" for status, n in _counts(result).items())
    print(f"{len(result)} runs ({counts}), {result.elapsed:.1f} s on "
          f"{result.workers} worker(s) ({result.runs_per_second:.2f} runs/s)")
    for metric in result.metrics:
        values = result[metric][result.completed]
        if len(values):
            print(f"  {metric:12s} min {np.min(values):.6g}  max {np.max(values):.6g} "
                  f"[{unit_of(metric)}]")
    for row in result.failed[:5]:
        print(f"  run {row['run']} failed: {row['error']}")
    if len(result.failed) > 5:
        print(f"  ... {len(result.failed) - 5} more failures in {csv_path}")
    print(f"table: {csv_path}" + (f"; figures: {', '.join(str(f) for f in figures)}"
                                  if figures else ""))
    return 1 if len(result.failed) == len(result) else 0


def _info(args, result, grid, samples, fixed) -> dict:
    """What sweep.json holds."""
    return dict(scenario=args.scenario, grid=grid,
                samples={k: repr(v) for k, v in samples.items()},
                n_samples=args.samples if samples else None, seed=result.seed, fixed=fixed,
                settings=result.settings, executor=result.executor, workers=result.workers,
                elapsed_s=result.elapsed, runs=len(result), statuses=_counts(result))


def _write_info(out: Path, info: dict) -> None:
    (out / "sweep.json").write_text(json.dumps(info, indent=2, default=str) + "\n")


def _interrupted(args, stopped, csv_path, grid, samples, fixed):
    """After Ctrl-C: sweep.json says so (no figures: the user wants out); the interruption
    goes on to cosim.cli.main (exit code 130)."""
    info = _info(args, stopped.result, grid, samples, fixed)
    info.update(interrupted=True, runs_planned=stopped.planned)
    _write_info(csv_path.parent, info)
    print(f"cosim sweep: interrupted: {len(stopped.result)} of {stopped.planned} runs had "
          f"finished; they are in {csv_path} (sweep.json: \"interrupted\": true)",
          file=sys.stderr)
    raise stopped
