"""figure8 drawn by two processes at once (cosim.duct.report.draw_in_two) against one process
(matplotlib's savefig), from the main job's output points; and where a warm CLI run spends
its time (the figure's process against the main one).

    PYTHONPATH=. python -m benchmarks.figure_draw              # 5 alternated pairs
    PYTHONPATH=. python -m benchmarks.figure_draw --runs 9 --timeline 3

The output points come from one `cosim run duct-cleaning --no-figure` (compiled engine,
60 s, preset 'reproduction') in a temporary folder. The drawings run in a fresh interpreter
(one thread: draw_in_two forks there); each pair is checked to write the same file, byte for
byte. ``--timeline K``: K warm CLI runs, each printing when (seconds from the process's start)
the figure's process was forked, was ready to draw (matplotlib imported), was sent its
data, when the main process had the figure written, and when the run ended.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from .common import machine

_DRAW = """
import json, sys, time
from pathlib import Path
from cosim.duct import report
from cosim.results import read_csv
folder, runs = Path(sys.argv[1]), int(sys.argv[2])
report.prepare()
result = read_csv(folder / "results.csv")
summary = json.loads((folder / "summary.json").read_text())
args = (result, summary["wheel_torque_limit_Nm"], min(10.0, summary["stop_s"] / 2), summary)
times = {True: [], False: []}
for _ in range(runs):
    for in_two in (True, False):
        t = time.perf_counter()
        report.figure8(args[0], folder / f"{in_two}.png", *args[1:], in_two=in_two)
        times[in_two].append(time.perf_counter() - t)
    assert (folder / "True.png").read_bytes() == (folder / "False.png").read_bytes()
print(json.dumps({"two": times[True], "one": times[False]}))
"""

# the CLI run with its stages marked (written to stderr as 'pid seconds stage')
_TIMELINE = """
import os, sys, time
t0 = time.perf_counter()
def mark(what):
    os.write(2, f"{os.getpid()} {time.perf_counter() - t0:.4f} {what}\\n".encode())
from cosim import forked
init, start, result = forked.ForkedCall.__init__, forked.ForkedCall.start, forked.ForkedCall.result
def marked_init(self, what, prepare=None, *a, **k):
    if what == "figure8.png":
        mark("fork")
        def marked_prepare(prepare=prepare):
            prepare()
            mark("ready to draw")
        init(self, what, marked_prepare, *a, **k)
    else:
        init(self, what, prepare, *a, **k)
def marked_start(self, *a, **k):
    mark("data sent")
    start(self, *a, **k)
def marked_result(self):
    value = result(self)
    mark("figure written")
    return value
forked.ForkedCall.__init__ = marked_init
forked.ForkedCall.start, forked.ForkedCall.result = marked_start, marked_result
from cosim.cli import main
code = main(sys.argv[1:])
mark("end")
sys.exit(code)
"""


def _python(code: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=env,
                          capture_output=True, text=True, check=True)


def timeline(folder: Path) -> dict:
    """One warm CLI run's stages: {stage: seconds from the process's start}."""
    done = _python(_TIMELINE, "run", "duct-cleaning", "--engine", "compiled", "--out",
                   str(folder / "warm"), cwd=folder)
    marks = [line.split(" ", 2) for line in done.stderr.splitlines()
             if line.count(" ") >= 2 and line.split(" ", 1)[0].isdigit()]
    return {what: float(t) for _, t, what in marks}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="alternated pairs of drawings")
    parser.add_argument("--timeline", type=int, default=0, metavar="K",
                        help="K warm CLI runs with their stages (default: none)")
    args = parser.parse_args(argv)
    print(machine())
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        _python("from cosim.cli import main; main(['run', 'duct-cleaning', '--no-figure', "
                "'--out', 'points'])", cwd=folder)
        times = json.loads(_python(_DRAW, str(folder / "points"), str(args.runs),
                                   cwd=folder).stdout.strip().splitlines()[-1])
        for key, label in (("two", "two processes (figure8)"), ("one", "one process (savefig)")):
            values = times[key]
            print(f"{label:26s} median {statistics.median(values):.3f} s   "
                  f"min {min(values):.3f} s   max {max(values):.3f} s")
        print(f"ratio of medians (one / two): "
              f"{statistics.median(times['one']) / statistics.median(times['two']):.2f}; "
              f"the same file every time")
        for k in range(args.timeline):
            _python("from cosim.cli import main; main(['run', 'duct-cleaning', '--out', 'warm'])",
                    cwd=folder)  # the run's own caches warm
            stages = timeline(folder)
            print(f"timeline {k + 1}: " + ", ".join(f"{what} {t:.3f} s"
                                                   for what, t in stages.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
