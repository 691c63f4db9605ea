"""The ``cosim`` command: run a scenario, an SSP file or an FMU; inspect files; export FMUs;
run parameter sweeps."""
from __future__ import annotations

import argparse
import json
import logging
import sys

SCENARIOS = ("duct-cleaning",)


def positive_float(text):
    """argparse type: a number > 0 (times and steps in seconds)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def _add_run(subparsers):
    from .scenarios import DURATION, PRESETS
    p = subparsers.add_parser("run", help="run a scenario and write results, figure and summary",
                              description="Run the paper's duct-cleaning scenario end to end.")
    p.add_argument("system", choices=SCENARIOS, help="scenario to run")
    p.add_argument("--preset", choices=[k for k in PRESETS], default="paper",
                   help="parameter preset (docs/presets.md); default: paper")
    p.add_argument("--out", default="out", help="output folder (default: ./out)")
    p.add_argument("--stop", type=positive_float, default=DURATION, help="stop time [s]")
    p.add_argument("--step", type=positive_float, default=1e-3, help="macro step [s]")
    p.add_argument("--output-interval", type=positive_float, default=0.01,
                   help="output interval [s], a multiple of the step")
    p.add_argument("--engine", choices=("cosim", "monolithic", "compiled"), default="cosim")
    p.add_argument("--brush-force", type=float, default=50.0, help="brush force F_s [N]")
    p.add_argument("--tracker-ignores-load", action="store_true",
                   help="tracker model without the brush load (default: the paper's scheme)")
    p.add_argument("--load-sweep", action="store_true",
                   help="also sweep the brush force 0..100 N, tracker knowing/ignoring the load")
    p.add_argument("--sweep-stop", type=positive_float, default=None,
                   help="stop time of each sweep run [s] (default: --stop)")
    p.set_defaults(handler=_run)


def _run(args):
    from .duct_job import run_duct_cleaning
    summary = run_duct_cleaning(args.preset, args.out, args.stop, args.step, args.output_interval,
                                args.engine, F_s=args.brush_force,
                                load_model=0.0 if args.tracker_ignores_load else 1.0,
                                load_sweep=args.load_sweep, sweep_stop=args.sweep_stop)
    print(json.dumps({k: v for k, v in summary.items() if k != "load_sweep"}, indent=2))
    print(f"wrote {args.out}/results.csv, figure8.png, summary.json"
          + (", load_sweep.csv, load_sweep.png" if args.load_sweep else ""))
    return 0 if summary["status"] == "ok" else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cosim", description="Co-simulate the duct-cleaning robot's tracking loop: run a scenario, "
        "an SSP file or an FMU; inspect files; export FMUs; run parameter sweeps.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    from fmu import export_cli

    from . import cli_tools, sweep_cli
    cli_tools.add_parsers(sub)  # run SYSTEM as a file too, and info
    export_cli.add_parser(sub)
    sweep_cli.add_parser(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.handler(args) if hasattr(args, "handler") else args.run(args)
    except (ValueError, KeyError, OSError) as err:
        print(f"cosim: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
