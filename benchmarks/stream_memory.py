"""Case 7: memory of a long run at full record. The duct loop for ``--stop`` seconds (default
1 h) at a 1 ms step, every output recorded at every step (``record=None``), held in memory or
streamed to a file (``System.simulate(stream_to=...)``, :class:`cosim.results.ResultWriter`):
the process's peak RSS (``resource.getrusage``), the wall time and the rows.

    python -m benchmarks.stream_memory --engine compiled [--stream out.npy] [--stop 3600]
    python -m benchmarks.stream_memory --cli --stream out.npy [--stop 3600] [--out folder]

prints one JSON line; each configuration runs in a process of its own (peak RSS is per
process). ``--cli``: the main job instead (``cosim run duct-cleaning --stop S --stream FILE``:
the run, then the file read back for the metrics, results.csv and the figure).
"""
from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

from cosim.duct.scenarios import duct_cleaning


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.stream_memory")
    parser.add_argument("--engine", default="compiled", choices=("compiled", "monolithic",
                                                                  "cosim"))
    parser.add_argument("--stop", type=float, default=3600.0, help="simulated time [s]")
    parser.add_argument("--step", type=float, default=1e-3, help="step and record interval [s]")
    parser.add_argument("--stream", default=None, help="a .npy or .csv file to stream to")
    parser.add_argument("--cli", action="store_true",
                        help="run the CLI's main job (its record, its 1 ms step) instead")
    parser.add_argument("--out", default="stream_memory_out", help="--cli: its output folder")
    args = parser.parse_args(argv)
    if args.cli:
        return _cli_job(args)
    system = duct_cleaning("reproduction")
    t0 = time.perf_counter()
    result = system.simulate(0.0, args.stop, args.step, args.step, None, engine=args.engine,
                             stream_to=args.stream)
    seconds = time.perf_counter() - t0
    if args.stream:
        rows, columns = _rows_of(Path(result))
        size = Path(result).stat().st_size
    else:
        rows, columns, size = len(result), len(result.dtype.names), result.nbytes
    report = {"engine": args.engine, "stop_s": args.stop, "stream": args.stream,
              "rows": rows, "columns": columns, "result_MB": round(size / 1e6, 1),
              "peak_rss_MB": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
              "seconds": round(seconds, 2)}
    print(json.dumps(report))
    return report


def _cli_job(args) -> dict:
    """The main job, streamed or not, in this process: its peak RSS and wall time."""
    from cosim.cli import main as cosim
    t0 = time.perf_counter()
    code = cosim(["run", "duct-cleaning", "--stop", f"{args.stop:g}", "--out", args.out,
                  "--engine", args.engine, "--no-progress"]
                 + (["--stream", args.stream] if args.stream else []))
    report = {"cli": True, "engine": args.engine, "stop_s": args.stop, "stream": args.stream,
              "exit_code": code,
              "peak_rss_MB": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
              "seconds": round(time.perf_counter() - t0, 2)}
    print(json.dumps(report))
    return report


def _rows_of(path: Path) -> tuple[int, int]:
    """(rows, fields) of a streamed file, from its header (nothing else read)."""
    import numpy as np
    if path.suffix == ".npy":
        with path.open("rb") as fh:
            version = np.lib.format.read_magic(fh)
            shape, _, dtype = _header(fh, version)
        return shape[0], len(dtype.names)
    with path.open() as fh:
        columns = len(fh.readline().split(","))
        return sum(1 for _ in fh), columns


def _header(fh, version):
    import numpy as np
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
        np.lib.format.read_array_header_2_0
    return read(fh)


if __name__ == "__main__":
    main()
