"""The ``cosim`` command: run a scenario, an SSP file or an FMU; inspect files; export FMUs;
run parameter sweeps."""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys

from .cli_tools import SCENARIOS, add_progress_option, positive_float, positive_int  # noqa: F401

#: options of the built-in scenario only: dest -> option string
SCENARIO_ONLY = {"preset": "--preset", "brush_force": "--brush-force",
                 "tracker_ignores_load": "--tracker-ignores-load", "load_sweep": "--load-sweep",
                 "sweep_stop": "--sweep-stop", "engine": "--engine",
                 "wall_reaction": "--wall-reaction", "tracker": "--tracker",
                 "replace": "--replace", "events": "--events",
                 "no_figure": "--no-figure"}
#: their defaults (a file run refuses any of them set otherwise)
_RUN_DEFAULTS = {"preset": "reproduction", "brush_force": 50.0, "tracker_ignores_load": False,
                 "load_sweep": False, "sweep_stop": None, "engine": "compiled",
                 "wall_reaction": False, "tracker": "paper", "replace": None, "events": None,
                 "no_figure": False}
#: --solver: a model-exchange FMU's (fmu.load) and the scenario's (the compiled engine's)
FMU_SOLVERS, SCENARIO_SOLVERS = ("rk4", "cvode"), ("rk4", "dopri5")


def solver_argument(text: str):
    """``--solver``: 'rk4', 'cvode', or 'dopri5[,rtol=R][,atol=A]' (a dict
    ``{'method': 'dopri5', 'rtol': R, 'atol': A}``, the keys given); which applies where is
    checked against the run (:func:`_run`)."""
    method, *options = [part.strip() for part in text.split(",")]
    if method not in FMU_SOLVERS + SCENARIO_SOLVERS:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected rk4 or cvode (a model-exchange FMU), rk4 or "
            f"dopri5[,rtol=R,atol=A] (the scenario)")
    if not options:
        return method
    if method != "dopri5":
        raise argparse.ArgumentTypeError(f"{text!r}: only dopri5 takes options (rtol=, atol=)")
    solver = {"method": method}
    for option in options:
        key, sep, value = option.partition("=")
        if key not in ("rtol", "atol") or not sep or key in solver:
            raise argparse.ArgumentTypeError(f"{text!r}: {option!r}: expected rtol=R or atol=A, "
                                             f"each at most once")
        try:
            solver[key] = positive_float(value)
        except argparse.ArgumentTypeError as err:
            raise argparse.ArgumentTypeError(f"{text!r}: {key}: {err}") from None
    return solver


def _solver_text(solver) -> str:
    return solver if isinstance(solver, str) else ",".join(
        [solver["method"]] + [f"{k}={v:g}" for k, v in solver.items() if k != "method"])


def replacement(text: str):
    """``COMPONENT=FMU`` of ``--replace``: (component, absolute FMU path), the file checked."""
    from pathlib import Path
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"{text!r}: expected COMPONENT=FMU, e.g. "
                                         f"motor=my_motor.fmu")
    if not Path(path).is_file():
        raise argparse.ArgumentTypeError(f"{text!r}: no FMU file {path!r}")
    return name, str(Path(path).resolve())


def _scenario_timing():
    from .duct.presets import DURATION, STEP
    return {"stop": DURATION, "step": STEP, "output_interval": 0.01}


def _add_run(subparsers):
    from .cli_tools import system_argument
    from .duct.presets import PRESETS
    from .duct.presets import TRACKERS
    timing = _scenario_timing()
    p = subparsers.add_parser(
        "run", help="run the scenario, an SSP system or an FMU; write results",
        description="Run the paper's duct-cleaning scenario end to end (results.csv, "
                    "figure8.png, summary.json), or simulate an SSP system or a single FMU "
                    "(results.csv).")
    p.add_argument("system", metavar="SYSTEM", type=system_argument,
                   help=f"a built-in scenario ({', '.join(SCENARIOS)}), an .ssp file (or a "
                        f"directory with SystemStructure.ssd, or an .ssd file) or an .fmu file")
    p.add_argument("--out", default="out", help="output folder (default: ./out)")
    add_progress_option(p)
    p.add_argument("--start", type=float, default=None,
                   help="start time [s] of a file run (default: the file's, else 0)")
    p.add_argument("--stop", "--stop-time", dest="stop", type=positive_float, default=None,
                   help=f"stop time [s] (default: {timing['stop']:g} for the scenario, the "
                        f"file's default experiment otherwise)")
    p.add_argument("--step", type=positive_float, default=None,
                   help=f"macro step [s] (default: {timing['step']:g} for the scenario, the "
                        f"file's otherwise)")
    p.add_argument("--stream", metavar="FILE", default=None,
                   help="stream the rows to FILE (.npy or .csv) a chunk at a time, so memory "
                        "stays bounded however long the run: a file run writes them there "
                        "instead of results.csv; the scenario streams its every-step record "
                        "there and reads it back once: the metrics of every step (as without "
                        "--stream), results.csv's output points, the figure from their "
                        "extremes")
    p.add_argument("--output-interval", type=positive_float, default=None,
                   help=f"output interval [s], a multiple of the step (default: "
                        f"{timing['output_interval']:g} for the scenario, the file's otherwise)")
    one = p.add_argument_group("single FMU only")
    one.add_argument("--input", metavar="CSV", default=None,
                     help="input signals: a CSV with a 'time' column, then one column per FMU "
                          "input variable (fmpy's convention; continuous inputs interpolated, "
                          "discrete ones step)")
    one.add_argument("--kind", choices=("cs", "me"), default=None,
                     help="interface: co-simulation or model exchange (default: co-simulation "
                          "if the FMU has it)")
    p.add_argument("--solver", type=solver_argument, default=None,
                   metavar="{rk4,cvode,dopri5[,rtol=R,atol=A]}",
                   help="a model-exchange FMU: fixed-step RK4 (default) or SUNDIALS CVode "
                        "(BDF, variable step); the built-in scenario (engine compiled): "
                        "fixed-step RK4 (default) or Dormand-Prince 5(4) with error control, "
                        "each macro step its longest step (rtol default 1e-6, atol 1e-9); "
                        "summary.json and the figure name the solver")
    one.add_argument("--tolerance", type=positive_float, default=None,
                     help="model exchange: CVode's relative tolerance (default: the FMU's "
                          "default experiment, else 1e-6); co-simulation: the relative "
                          "tolerance given to the FMU's own solver (default: the FMU's "
                          "default experiment, else none)")
    one.add_argument("--substeps", type=positive_int, default=None,
                     help="model exchange with RK4: steps per macro step (default 1)")
    files = p.add_argument_group("FMUs of a file run (a single FMU or an SSP system)")
    files.add_argument("--isolate", action="store_true",
                       help="run each FMU in a process of its own: a crash (segfault, abort, "
                            "exit) or a timeout of the FMU ends the run with an error naming "
                            "the FMU, the FMI call and the time, results.csv holding the rows "
                            "up to it")
    files.add_argument("--step-timeout", type=positive_float, default=None, metavar="S",
                       help="with --isolate: the longest any one call into an FMU may take [s]")
    files.add_argument("--run-timeout", type=positive_float, default=None, metavar="S",
                       help="with --isolate: the longest the run may take, wall clock [s]")
    scenario = p.add_argument_group("built-in scenario only")
    scenario.add_argument("--no-figure", action="store_true",
                          help="write no figure8.png (drawing it is most of a warm run's time)")
    scenario.add_argument("--preset", choices=list(PRESETS), default=_RUN_DEFAULTS["preset"],
                          help="parameter preset (docs/presets.md); default: reproduction "
                               "('paper' stalls)")
    scenario.add_argument("--engine", choices=("compiled", "monolithic", "cosim"),
                          default=_RUN_DEFAULTS["engine"],
                          help="master engine; default: compiled (the monolithic equations in "
                               "C, the closest to the converged solution; the Python monolithic "
                               "engine without a C compiler). Files run with 'cosim'")
    scenario.add_argument("--brush-force", type=float, default=_RUN_DEFAULTS["brush_force"],
                          help="brush force F_s [N]")
    scenario.add_argument("--tracker-ignores-load", action="store_true",
                          help="tracker model without the brush load (default: the paper's "
                               "scheme)")
    scenario.add_argument("--wall-reaction", action="store_true",
                          help="apply the side wall's reaction and its roll moment to the "
                               "platform (left out by the paper's eq 22; docs/model.md)")
    scenario.add_argument("--tracker", choices=list(TRACKERS), default=_RUN_DEFAULTS["tracker"],
                          help="paper: the paper's tracker; observer: the same fed a load "
                               "observer's estimate (docs/tracker-observer.md); adaptive: the "
                               "same fed the brush loads estimated from the arm's motion with "
                               "adapted magnitudes, never told the load: give "
                               "--tracker-ignores-load (docs/tracker-adaptive.md); default: "
                               "paper")
    scenario.add_argument("--load-sweep", action="store_true",
                          help="also sweep the brush force 0..100 N, tracker knowing/ignoring "
                               "the load")
    scenario.add_argument("--sweep-stop", type=positive_float, default=None,
                          help="stop time of each sweep run [s] (default: --stop)")
    scenario.add_argument("--events", choices=("land",), default=_RUN_DEFAULTS["events"],
                          help="land: split the steps at the blocks' time events (the brush's "
                               "contact changes), so no step straddles one (engine compiled; "
                               "default: fixed steps)")
    scenario.add_argument("--replace", action="append", type=replacement, default=None,
                          metavar="COMPONENT=FMU",
                          help="run with this FMU in place of the loop's component (reference, "
                               "tracker, motor, platform, brush), its connections kept and its "
                               "ports and units checked (System.replace; docs/master.md); "
                               "repeatable")
    p.set_defaults(handler=_run)


def _run(args):
    from .cli_tools import UsageError, run_file
    if args.stream is not None:  # a bad path: an error before anything runs
        from .results import check_stream_path
        args.stream = check_stream_path(args.stream)
    if args.system not in SCENARIOS:
        given = [opt if dest != "engine" else f"{opt} {args.engine}"
                 for dest, opt in SCENARIO_ONLY.items()
                 if getattr(args, dest) != _RUN_DEFAULTS[dest]]
        if given:
            raise UsageError(f"{', '.join(given)}: only for the built-in scenario "
                             f"({', '.join(SCENARIOS)}), not for the file {args.system}")
        if args.solver is not None and _solver_text(args.solver).split(",")[0] not in FMU_SOLVERS:
            raise UsageError(f"--solver {_solver_text(args.solver)}: only for the built-in "
                             f"scenario ({', '.join(SCENARIOS)}); a model-exchange FMU takes "
                             f"{' or '.join(FMU_SOLVERS)}")
        return run_file(args)
    from .cli_tools import FILE_ONLY, FMU_ONLY
    for options, files in ((FMU_ONLY, "a single .fmu file"), (FILE_ONLY, "an .fmu or .ssp file")):
        given = [opt for dest, opt in options.items()
                 if dest != "solver" and getattr(args, dest) not in (None, False)]
        if given:
            raise UsageError(f"{', '.join(given)}: only for {files}, not for the "
                             f"{args.system} scenario (its components are native blocks)")
    if args.solver is not None and _solver_text(args.solver).split(",")[0] not in \
            SCENARIO_SOLVERS:
        raise UsageError(f"--solver {args.solver}: only for a single model-exchange .fmu file; "
                         f"the {args.system} scenario takes rk4 or dopri5[,rtol=R,atol=A]")
    options = ([f"--events {args.events}"] if args.events is not None else []) + \
        ([f"--solver {_solver_text(args.solver)}"] if args.solver not in (None, "rk4") else [])
    if options and args.engine != "compiled":
        raise UsageError(f"{', '.join(options)}: options of --engine compiled (the loop's "
                         f"equations in C), not of --engine {args.engine}")
    if args.start not in (None, 0.0):
        raise UsageError(f"--start {args.start:g}: the {args.system} scenario always starts at 0 s")
    if args.sweep_stop is not None and not args.load_sweep:
        raise UsageError("--sweep-stop is the stop time of the load sweep's runs: give it with "
                         "--load-sweep")
    for dest, value in _scenario_timing().items():
        if getattr(args, dest) is None:
            setattr(args, dest, value)
    return _run_scenario(args)


def _prepare_figure() -> None:
    from .duct.report import prepare
    prepare()


def _run_scenario(args):
    from .forked import ForkedCall
    # figure8.png's process is forked first, before this one imports numpy and the scenario:
    # importing matplotlib, the longest part of a warm run's path, starts at once
    drawing = None if args.no_figure else ForkedCall("figure8.png", _prepare_figure)
    try:
        return _run_job(args, drawing)
    finally:
        if drawing is not None:
            drawing.close()  # only preparing if the job failed before it started the drawing


def _run_job(args, drawing):
    from .duct.job import run_duct_cleaning
    from .sweeps import SweepInterrupted
    try:
        summary = run_duct_cleaning(args.preset, args.out, args.stop, args.step,
                                    args.output_interval, args.engine, F_s=args.brush_force,
                                    load_model=0.0 if args.tracker_ignores_load else 1.0,
                                    load_sweep=args.load_sweep, sweep_stop=args.sweep_stop,
                                    wall_reaction=1.0 if args.wall_reaction else 0.0,
                                    tracker=args.tracker, replace=dict(args.replace or ()),
                                    stream_to=args.stream, progress=not args.no_progress,
                                    events=args.events,
                                    solver=None if args.solver == "rk4" else args.solver,
                                    figure=drawing or False)
    except SweepInterrupted as err:  # Ctrl-C in the load sweep: what finished is written
        print(f"cosim run: interrupted in the load sweep ({err.args[0]}); wrote {args.out}/"
              f"results.csv, summary.json (\"interrupted\": true), load_sweep.csv with the "
              f"finished runs", file=sys.stderr)
        raise
    print(json.dumps({k: v for k, v in summary.items() if k != "load_sweep"}, indent=2))
    print(f"wrote {args.out}/results.csv, " + ("" if args.no_figure else "figure8.png, ")
          + "summary.json"
          + (f", {args.stream}" if args.stream else "") + (", load_sweep.csv, load_sweep.png" if args.load_sweep else ""))
    return EXIT_CODES.get(summary["status"], 3)


#: exit codes of ``cosim run duct-cleaning``: 0 ok, 1 the simulation failed, 2 bad arguments,
#: 3 the run completed but left the model's domain (stalled, lost control, infeasible),
#: 130 interrupted (Ctrl-C; the load sweep's finished runs are written)
EXIT_CODES = {"ok": 0, "failed": 1}
#: the exit code after Ctrl-C (128 + SIGINT, as shells report it), for every command
EXIT_INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``cosim`` command and its subcommands."""
    parser = argparse.ArgumentParser(
        prog="cosim", description="Co-simulate the duct-cleaning robot's tracking loop: run a "
        "scenario, an SSP file or an FMU; inspect files; export FMUs, save SSP systems; run "
        "parameter sweeps.")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="-v: our progress at INFO; -vv: also third-party libraries "
                             "(Dask, fmpy) at INFO")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    from . import cli_export

    from . import cli_tools, sweep_cli
    cli_tools.add_info_parser(sub)
    cli_export.add_parser(sub)
    cli_export.add_save_parser(sub)
    sweep_cli.add_parser(sub)
    return parser


#: the project's loggers: INFO with -v; everything else (Dask, fmpy...) stays at WARNING unless -vv
OUR_LOGGERS = ("cosim", "fmu", "blocks")


def configure_logging(verbosity: int) -> None:
    """Our loggers at INFO from -v, third-party loggers at WARNING unless -vv."""
    logging.basicConfig(level=logging.INFO if verbosity >= 2 else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    for name in OUR_LOGGERS:
        logging.getLogger(name).setLevel(logging.INFO if verbosity >= 1 else logging.WARNING)
    if verbosity < 2:  # the sweep's LocalCluster logs its bootstrap at INFO
        for name in ("distributed", "dask", "tornado", "bokeh"):
            logging.getLogger(name).setLevel(logging.WARNING)
        # importing distributed sets its loggers from Dask's config (INFO), after this; the
        # environment variable is its config, read by this process and the workers alike
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")


def main(argv=None) -> int:
    """Run ``cosim`` with ``argv`` (default: the command line); returns the exit code (0 ok, 1 a
    failed simulation, 2 bad arguments or files, 3 the scenario left its model's domain, 130
    Ctrl-C)."""
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose)
    try:
        code = args.handler(args) if hasattr(args, "handler") else args.run(args)
        sys.stdout.flush()  # here, not at exit, so a closed pipe is caught below
        return code
    except KeyboardInterrupt:  # Ctrl-C (a sweep has written its finished runs: sweep_cli, job)
        print("cosim: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `cosim info x | head`: the reader left; not an error of ours
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except (ValueError, KeyError, OSError) as err:
        text = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"cosim: error: {text}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
