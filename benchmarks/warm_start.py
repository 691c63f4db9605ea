"""Warm-machine fixed cost: building the duct-cleaning System and finding its compiled library
in a fresh process, with the disk cache (blocks.cache) filled by an earlier process.

    PYTHONPATH=. python -m benchmarks.warm_start            # 5 fresh processes
    PYTHONPATH=. python -m benchmarks.warm_start --runs 9

The whole CLI process is timed from outside with farm-bench (docs/benchmarks.md, case 5):
    farm-bench -n 5 --vs "python -c pass" -- python -m cosim.cli run duct-cleaning \
        --engine compiled --out /tmp/out
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

_CHILD = """
import json, sys, time
t0 = time.perf_counter()
from cosim.duct.scenarios import duct_cleaning
from cosim.engines import make_engine
t1 = time.perf_counter()
system = duct_cleaning("reproduction")
t2 = time.perf_counter()
make_engine(system, "compiled")
t3 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "build": t2 - t1, "engine": t3 - t2,
                  "imported": [m for m in ("sympy", "scipy") if m in sys.modules]}))
"""


def fresh_process() -> dict:
    """Wall times [s] of one fresh process: imports, System build, compiled engine."""
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args(argv)
    fresh_process()  # fills the cache if it is cold
    runs = [fresh_process() for _ in range(args.runs)]
    for key in ("import", "build", "engine"):
        values = [r[key] for r in runs]
        print(f"{key:8s} median {statistics.median(values) * 1e3:8.1f} ms   "
              f"min {min(values) * 1e3:8.1f} ms   max {max(values) * 1e3:8.1f} ms")
    heavy = sorted({m for r in runs for m in r.get("imported", [])})
    print(f"imported by a warm process: {', '.join(heavy) or 'neither SymPy nor SciPy'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
