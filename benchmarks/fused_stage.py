"""Case 8: the monolithic engine's generated macro step (cosim.fused: one RK4 step of the
whole loop and the output pass after it, every block's functions inlined) against its
per-block reference path: the duct loop, 60 s at 1 ms, every output recorded every step
(``--record case1``: case 1's record, benchmarks.common.RECORD), each entry warmed up (1 s),
best of ``--repeat`` runs, the entries interleaved; results compared bit for bit.

``--before REV`` also times the monolithic engine of the git revision REV (e.g. ``8b2fb68``:
"the engine before"), exported by ``git archive`` and run in a child process per repeat
(as ``benchmarks.cosim_step --before``).

    python -m benchmarks.fused_stage [--stop 60] [--repeat 3] [--before REV] [--record case1]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from cosim.duct.scenarios import duct_cleaning
from cosim.engines import MonolithicEngine

from .common import RECORD, machine
from .cosim_step import Checkout, load_average


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.fused_stage")
    parser.add_argument("--stop", type=float, default=60.0, help="simulated time [s]")
    parser.add_argument("--repeat", type=int, default=1, help="best of this many runs")
    parser.add_argument("--before", metavar="REV", default=None,
                        help="also time the monolithic engine of this git revision")
    parser.add_argument("--record", choices=("all", "case1"), default="all",
                        help="every output (all) or case 1's signals (case1)")
    args = parser.parse_args(argv)
    record = None if args.record == "all" else list(RECORD)
    print(f"machine: {machine()}")
    print(f"load average at start: {load_average()}; record: {args.record}")
    system = duct_cleaning("reproduction")
    engines = {}
    for fused in (False, True):
        engines[fused] = MonolithicEngine(system, fused=fused)
        engines[fused].run(0.0, 1.0, 1e-3, 1e-3, record)  # warm-up: steps generated
    before = Checkout(args.before, args.stop, "monolithic", record) if args.before else None
    # this tree in a child process too: the comparison with REV on equal terms
    here = Checkout(None, args.stop, "monolithic", record) if args.before else None
    times = {False: float("inf"), True: float("inf"), "before": float("inf"),
             "here": float("inf")}
    results = {}
    try:
        for _ in range(max(1, args.repeat)):
            for fused, engine in engines.items():
                t0 = time.perf_counter()
                results[fused] = engine.run(0.0, args.stop, 1e-3, 1e-3, record)
                times[fused] = min(times[fused], time.perf_counter() - t0)
            if before is not None:
                seconds, results["before"] = before()
                times["before"] = min(times["before"], seconds)
                seconds, results["here"] = here()
                times["here"] = min(times["here"], seconds)
    finally:
        if before is not None:
            before.close()
            here.close()
    same = all(np.array_equal(results[True][n], results[False][n])
               for n in results[False].dtype.names)
    report = {"reference_s": round(times[False], 3), "fused_s": round(times[True], 3),
              "speed-up": round(times[False] / times[True], 2), "bit_identical": same}
    if before is not None:
        old = results["before"]
        moved = max(float(np.max(np.abs(old[n] - results[True][n])))
                    for n in ("platform.position[1]", "platform.position[2]"))
        report.update({f"monolithic of {args.before}_s": round(times["before"], 3),
                       "speed-up vs before": round(times["before"] / times[True], 2),
                       "this tree, child process_s": round(times["here"], 3),
                       "speed-up vs before, both child processes":
                           round(times["before"] / times["here"], 2),
                       "position difference to before_m": moved})
    report["load average at end"] = load_average()
    print(report)
    return report


if __name__ == "__main__":
    main()
