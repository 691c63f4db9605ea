"""``cosim export SYSTEM --fmi-version 2|3 --out PATH.fmu``: write a standalone FMU;
``cosim save duct-cleaning --out PATH.ssp``: write the loop as an SSP system of FMUs.

SYSTEM is ``duct-cleaning`` (the whole closed loop of :func:`cosim.duct.scenarios.duct_cleaning`)
or the name of one block (platform, tracker, brush, motor, reference): that block as the
scenario of ``--preset`` configures it (gear ratio, start pose...). ``cosim save`` exports each
block of the loop as an FMU and writes them with the connections (:func:`fmu.save_ssp`), for
``cosim run PATH.ssp`` or another SSP tool.
"""
from __future__ import annotations

import argparse
import sys

from .cli_tools import add_progress_option, positive_float


SYSTEMS = ("duct-cleaning", "platform", "tracker", "brush", "motor", "reference")


def add_parser(subparsers):
    """Add ``cosim export`` to ``subparsers``."""
    from .duct.presets import DURATION, PRESETS
    p = subparsers.add_parser(
        "export", help="export the loop or a block as an FMI 2.0/3.0 co-simulation FMU",
        description="Write a standalone co-simulation FMU: C generated from the blocks' "
                    "equations, our FMI runtime and a binary for this platform needing only "
                    "libc and libm (docs/fmu-export.md).")
    p.add_argument("system", choices=SYSTEMS, help="the whole loop, or one block")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, help="default: 2")
    p.add_argument("--out", required=True, help="path of the .fmu to write")
    p.add_argument("--preset", choices=list(PRESETS), default="reproduction",
                   help="duct-cleaning parameter preset of the loop or of the block "
                        "(default: reproduction)")
    p.add_argument("--motor-lag", action="store_true", help="motor lag states (the loop, motor)")
    p.add_argument("--step", type=positive_float, default=1e-3,
                   help="fixed internal RK4 step [s] (parameter solver_step); default 1e-3")
    p.add_argument("--stop-time", "--stop", dest="stop_time", type=positive_float, default=None,
                   help=f"DefaultExperiment stop time [s] (default: {DURATION:g} for the loop, 1)")
    p.add_argument("--inputs", nargs="*", default=None, metavar="COMP.PORT",
                   help="inputs to expose (default: every input neither connected nor fixed); "
                        "COMP.PARAMETER turns a parameter into an input, e.g. brush.F_s")
    p.add_argument("--outputs", nargs="*", default=None, metavar="COMP.PORT",
                   help="outputs to expose (default: the loop's recorded signals, or all "
                        "outputs of a block); the others stay readable as locals")
    p.add_argument("--events", choices=("land",), default=None,
                   help="land the co-simulation steps on the blocks' time events (the brush's "
                        "contact changes); default: fixed steps")
    p.add_argument("--solver", choices=("rk4", "dopri5"), default="rk4",
                   help="doStep's integrator: fixed-step RK4 at --step (default) or "
                        "Dormand-Prince 5(4) with error control (--rtol, --atol)")
    p.add_argument("--rtol", type=positive_float, default=None,
                   help="relative tolerance of --solver dopri5 (default 1e-6)")
    p.add_argument("--atol", type=positive_float, default=None,
                   help="absolute tolerance of --solver dopri5 (default 1e-9)")
    p.add_argument("--model-exchange", action="store_true",
                   help="also provide the model-exchange interface")
    p.add_argument("--platform", default=None, metavar="P,P,...",
                   help="binaries to build, comma-separated: linux64 (x86_64-linux), win64 "
                        "(x86_64-windows), aarch64-linux; cross-compiled with Debian's GCC "
                        "cross compilers (default: this machine's)")
    p.add_argument("--sources-only", action="store_true",
                   help="write sources and modelDescription.xml but no binary (no compiler)")
    add_progress_option(p)
    p.set_defaults(handler=run)
    return p


def add_save_parser(subparsers):
    """Add ``cosim save`` to ``subparsers``."""
    from .duct.presets import DURATION, PRESETS, STEP
    p = subparsers.add_parser(
        "save", help="save the loop as an SSP system (each block an FMU)",
        description="Write the duct-cleaning loop as an SSP 1.0 archive: each block exported as "
                    "an FMI 2.0 co-simulation FMU (a C build each), with the connections, "
                    "parameter values and default experiment; run it with `cosim run "
                    "PATH.ssp` (docs/ssp.md).")
    p.add_argument("system", choices=("duct-cleaning",), help="the loop to save")
    p.add_argument("--out", required=True, help="path of the .ssp to write")
    p.add_argument("--preset", choices=list(PRESETS), default="reproduction",
                   help="parameter preset (default: reproduction)")
    p.add_argument("--motor-lag", action="store_true", help="motor lag states")
    p.add_argument("--step", type=positive_float, default=STEP,
                   help=f"macro step of the default experiment [s] (the blocks' FMUs "
                        f"integrate at it); default {STEP:g}")
    p.add_argument("--stop-time", "--stop", dest="stop_time", type=positive_float,
                   default=DURATION, help=f"default experiment's stop time [s]; default "
                                          f"{DURATION:g}")
    add_progress_option(p)
    p.set_defaults(handler=save)
    return p


def save(args) -> int:
    """``cosim save``: write the loop as an SSP archive; returns the exit code."""
    from .duct.scenarios import duct_cleaning

    from fmu.build import BuildError
    from fmu.ssp import SSPError, save_ssp
    if not str(args.out).lower().endswith(".ssp"):  # before any build
        print(f"cosim save: --out {args.out!r} must end in .ssp", file=sys.stderr)
        return 2
    loop = duct_cleaning(args.preset, motor_lag=args.motor_lag)
    from .progress import RunProgress
    try:
        with RunProgress(f"save {args.system}", None, not args.no_progress) as bar:
            bar.stage(f"exporting {len(loop.components)} blocks as FMUs (C builds)")
            path = save_ssp(loop, args.out, stop_time=args.stop_time, step=args.step)
    except (BuildError, SSPError) as err:
        print(f"cosim save: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path} (SSP 1.0: {', '.join(loop.components)} as FMI 2.0 co-simulation "
          f"FMUs; run it with: cosim run {path})")
    return 0


def run(args) -> int:
    """``cosim export``: write the loop or a block as an FMU; returns the exit code."""
    from .duct.scenarios import DURATION, RECORD, duct_cleaning

    from fmu.build import BuildError
    from fmu.export import export
    from fmu.stepping import check_solver, describe
    if not str(args.out).lower().endswith(".fmu"):  # before any build
        print(f"cosim export: --out {args.out!r} must end in .fmu", file=sys.stderr)
        return 2
    tolerances = {k: v for k, v in (("rtol", args.rtol), ("atol", args.atol)) if v is not None}
    if tolerances and args.solver != "dopri5":  # before any build
        print(f"cosim export: --{' and --'.join(tolerances)} need --solver dopri5",
              file=sys.stderr)
        return 2
    solver = {"method": args.solver, **tolerances}
    loop = duct_cleaning(args.preset, motor_lag=args.motor_lag)
    if args.system == "duct-cleaning":
        target = loop
        outputs = RECORD if args.outputs is None else args.outputs
        stop = args.stop_time or DURATION
    else:
        target = loop[args.system].block  # the block as the scenario configures it
        outputs = args.outputs
        stop = args.stop_time or 1.0
    from .progress import RunProgress
    try:
        with RunProgress(f"export {args.system}", None, not args.no_progress) as bar:
            bar.stage("generating C" + ("" if args.sources_only else " and building the binary"))
            path = export(target, args.out, fmi_version=args.fmi_version,
                          exposed_inputs=args.inputs, exposed_outputs=outputs, step=args.step,
                          stop_time=stop, binary=not args.sources_only,
                          model_exchange=args.model_exchange,
                          platforms=args.platform.split(",") if args.platform else None,
                          events=args.events, solver=solver)
    except BuildError as err:
        print(f"cosim export: {err}", file=sys.stderr)
        return 2
    kind = "co-simulation and model exchange" if args.model_exchange else "co-simulation"
    how = describe(args.events, check_solver(args.system, solver), args.step)
    print(f"wrote {path} (FMI {args.fmi_version}.0 {kind}, doStep by {how}, "
          f"{'sources only' if args.sources_only else 'sources and binary'}"
          f"{' for ' + args.platform if args.platform and not args.sources_only else ''})")
    return 0
