"""``cosim run FILE`` and ``cosim info FILE``: the command line for system files and FMUs.

``cosim run`` (cosim/cli.py) takes SYSTEM as a built-in scenario or, through
:func:`run_file`, an .ssp file (or a directory holding SystemStructure.ssd, or an .ssd file)
or a single FMU; for files, start, stop, step and output interval default to the file's
default experiment, and the run writes ``--out/results.csv``. ``add_info_parser`` adds
``cosim info``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

class UsageError(ValueError):
    """A command-line argument is wrong; the message names it."""


def system_argument(text: str) -> str:
    """SYSTEM: a built-in scenario or an existing file or directory (checked while parsing)."""
    from .cli import SCENARIOS
    if text in SCENARIOS or Path(text).exists():
        return text
    raise argparse.ArgumentTypeError(
        f"invalid choice: {text!r} is neither a built-in scenario ({', '.join(SCENARIOS)}) "
        f"nor an existing .ssp, .ssd or .fmu file or SSP directory")


# -- running a file ------------------------------------------------------------------------------
def open_system(path):
    """(System, Experiment) of an .ssp / .ssd / SSP directory or a single .fmu."""
    from .info import fmu_experiment
    from .ssp import hold_free_inputs, load_ssp
    from .system import System
    path = Path(path)
    if path.suffix.lower() == ".fmu" and path.is_file():
        from fmu import load
        comp = load(path)
        system = System(comp.name)
        system.add(comp)
        hold_free_inputs(system)
        return system, fmu_experiment(comp.model_description)
    if path.is_dir() or path.suffix.lower() in (".ssp", ".ssd"):
        system = load_ssp(path)
        return system, system.default_experiment
    raise UsageError(f"{path}: unknown file type {path.suffix or '(none)'!r}; SYSTEM must be a "
                     f"built-in scenario, an .ssp (or .ssd) file or an .fmu file")


def timing(args, ex):
    """(start, stop, step, output interval) [s]: the options, else the file's, else defaults."""
    start = args.start if args.start is not None else ex.start_time or 0.0
    stop = args.stop if args.stop is not None else ex.stop_time
    if stop is None:
        stop = start + 1.0
    if not stop > start:
        raise UsageError(f"--stop {stop:g} s must be after the start time {start:g} s")
    step = args.step if args.step is not None else ex.step
    if step is None:
        step = (stop - start) / 1000.0
    interval = args.output_interval
    if interval is None:
        interval = ex.output_interval
        if interval is None or not _multiple(interval, step):
            interval = step
    elif not _multiple(interval, step):
        raise UsageError(f"--output-interval {interval:g} s must be a multiple of the step "
                         f"{step:g} s")
    return start, stop, step, interval


def _multiple(interval, step) -> bool:
    ratio = interval / step
    return ratio >= 1 - 1e-9 and math.isclose(ratio, round(ratio), rel_tol=0, abs_tol=1e-9)


def run_file(args) -> int:
    from .results import SimulationError, write_csv
    path = Path(args.system)
    try:
        system, ex = open_system(path)
    except SimulationError as err:  # an FMU failed while being instantiated
        print(f"cosim run: cannot load {path}: {err}", file=sys.stderr)
        return 1
    start, stop, step, interval = timing(args, ex)
    out = Path(args.out)
    status = 0
    try:
        result = system.simulate(start, stop, step, output_interval=interval)
    except SimulationError as err:
        result, status = err.result, 1
        print(f"cosim run: simulation failed: {err}", file=sys.stderr)
    csv = write_csv(result, out / "results.csv")
    print(f"{path}: {len(system.components)} component(s), {len(system.connections)} "
          f"connection(s); t = {start:g} .. {stop:g} s, step {step:g} s, output every "
          f"{interval:g} s")
    print(f"wrote {csv} ({len(result)} rows, {len(result.dtype.names) - 1} signals)")
    return status


# -- info ----------------------------------------------------------------------------------------
def add_info_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "info", help="show what an FMU or an SSP file contains",
        description="Show the ports (with units and start values), parameters and default "
                    "experiment of an FMU, or the components, connectors, parameter bindings, "
                    "connections and default experiment of an SSP file. No binary is loaded.")
    p.add_argument("file", metavar="FILE",
                   help="an .fmu, an .ssp, a directory with SystemStructure.ssd, or an .ssd")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(handler=_info)


def _info(args) -> int:
    from .info import describe, format_info
    info = describe(args.file)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


__all__ = ["add_info_parser", "open_system", "run_file", "system_argument", "timing", "UsageError"]
