"""Accuracy of the portable math functions (fmu/runtime/sk_math.c) in ulps, against mpmath.

    python -m fmu.mathcheck            # the table of docs/fmu-export.md ("Math functions")
    python -m fmu.mathcheck --n 200000 # fewer arguments per range (default 1,000,000)

Each function is evaluated over ranges of arguments (the model's and the whole double range)
by sk_math and by this machine's libm (glibc), compiled together with the C compiler. Where
the two agree bit for bit, sk_math's error is libm's (glibc: below 1 ulp); every argument
where they differ, and a random sample of 2,000 a range, are evaluated with mpmath at 200 bits:
the error in ulps of the correctly rounded result's binade (``|computed - exact| / ulp(exact)``).
"""
from __future__ import annotations

import argparse
import ctypes
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from . import build

#: name, number of arguments, the libm function of the comparison
FUNCTIONS = {"sin": 1, "cos": 1, "tan": 1, "exp": 1, "log": 1, "pow": 2, "sinh": 1,
             "cosh": 1, "tanh": 1, "atan": 1, "atan2": 2, "asin": 1, "acos": 1}

_HARNESS = "#include <math.h>\n#include \"sk_math.h\"\n" + "\n".join(
    f"__attribute__((visibility(\"default\"))) void eval_{name}(long n, const double *x, const double *y, double *sk, double *libm)\n"
    f"{{ for (long i = 0; i < n; i++) {{ sk[i] = sk_{name}(x[i]{', y[i]' if k == 2 else ''}); "
    f"libm[i] = {name}(x[i]{', y[i]' if k == 2 else ''}); }} (void)y; }}"
    for name, k in FUNCTIONS.items()) + "\n"


def compile_harness(folder: Path, compiler: Optional[str] = None) -> ctypes.CDLL:
    """sk_math.c with, per function, ``eval_<name>(n, x, y, sk, libm)``, built with the
    project's flags into ``folder`` and loaded."""
    src = Path(folder) / "sk_math_eval.c"
    src.write_text(_HARNESS)
    lib = build.compile_shared([src, build.RUNTIME_DIR / "sk_math.c"],
                               Path(folder) / f"sk_math_eval{build.shared_library_suffix()}",
                               [build.RUNTIME_DIR], compiler)
    dll = ctypes.CDLL(str(lib))
    ptr = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
    for name in FUNCTIONS:
        getattr(dll, f"eval_{name}").argtypes = [ctypes.c_long, ptr, ptr, ptr, ptr]
    return dll


def evaluate(dll, name: str, x, y=None) -> tuple[np.ndarray, np.ndarray]:
    """(sk_math's, libm's) values of ``name`` at the arguments."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(np.zeros_like(x) if y is None else y, dtype=np.float64)
    sk, lm = np.empty_like(x), np.empty_like(x)
    getattr(dll, f"eval_{name}")(len(x), x, y, sk, lm)
    return sk, lm


def exact(name: str, x: float, y: float = 0.0):
    """The exact value (mpmath, 200 bits) of ``name`` at (x[, y]), an mpf."""
    import mpmath as mp
    with mp.workprec(200):
        a, b = mp.mpf(x), mp.mpf(y)
        if name == "pow":
            return mp.power(a, b)
        if name == "atan2":
            return mp.atan2(a, b)
        return getattr(mp, name)(a)


def ulps(name: str, value: float, x: float, y: float = 0.0) -> float:
    """Error of ``value`` in ulps of the exact result's binade (0 for equal non-finite or
    zero results; inf where a finite exact result was missed)."""
    import mpmath as mp
    ref = exact(name, x, y)
    with mp.workprec(200):
        if not mp.isfinite(ref) or abs(ref) > 1.7976931348623157e308:
            return 0.0 if math.isinf(value) and (value > 0) == (ref > 0) else math.inf
        if not math.isfinite(value):
            return math.inf
        if ref == 0:
            return 0.0 if value == 0 else math.inf
        e = max(int(mp.floor(mp.log(abs(ref), 2))), -1022)
        return float(abs(mp.mpf(value) - ref) / mp.ldexp(1, e - 52))


@dataclass
class Range:
    """A set of arguments of one function."""
    function: str
    label: str
    make: Callable  #: (rng, n) -> x or (x, y)


def _loguniform(rng, n, lo, hi, signed=True):
    v = np.exp(rng.uniform(math.log(lo), math.log(hi), n))
    return v * rng.choice([-1.0, 1.0], n) if signed else v


def _u(lo, hi):
    return lambda rng, n: rng.uniform(lo, hi, n)


def _lu(lo, hi, signed=True):
    return lambda rng, n: _loguniform(rng, n, lo, hi, signed)


def _near_pio2_multiples(rng, n):
    k = rng.integers(-200000, 200000, n).astype(float)
    return k * (math.pi / 2) + rng.uniform(-1e-9, 1e-9, n)


RANGES = [
    Range("sin", "[-pi, pi] (headings)", _u(-math.pi, math.pi)),
    Range("sin", "+-[1e-8, 1e5]", _lu(1e-8, 1e5)),
    Range("sin", "near k pi/2, -2e5 < k < 2e5", _near_pio2_multiples),
    Range("sin", "+-[1e6, 1e308] (Payne-Hanek)", _lu(1e6, 1e308)),
    Range("cos", "[-pi, pi] (headings)", _u(-math.pi, math.pi)),
    Range("cos", "+-[1e-8, 1e5]", _lu(1e-8, 1e5)),
    Range("cos", "near k pi/2, -2e5 < k < 2e5", _near_pio2_multiples),
    Range("cos", "+-[1e6, 1e308] (Payne-Hanek)", _lu(1e6, 1e308)),
    Range("tan", "[-pi/2, pi/2]", _u(-math.pi / 2, math.pi / 2)),
    Range("tan", "+-[1e-8, 1e10]", _lu(1e-8, 1e10)),
    Range("exp", "[-1, 1]", _u(-1, 1)),
    Range("exp", "[-745, 709.7]", _u(-745, 709.7)),
    Range("log", "[0.5, 2]", _u(0.5, 2)),
    Range("log", "[1e-308, 1e308]", _lu(1e-308, 1e308, False)),
    Range("pow", "x in [1e-3, 1e3], y integer in [-8, 8]",
          lambda rng, n: (_loguniform(rng, n, 1e-3, 1e3), rng.integers(-8, 9, n).astype(float))),
    Range("pow", "x in [1e-3, 1e3], y in [-4, 4]",
          lambda rng, n: (_loguniform(rng, n, 1e-3, 1e3, False), rng.uniform(-4, 4, n))),
    Range("pow", "x in [0.5, 2], y in [-500, 500]",
          lambda rng, n: (rng.uniform(0.5, 2, n), rng.uniform(-500, 500, n))),
    Range("sinh", "[-1, 1]", _u(-1, 1)),
    Range("sinh", "[-710, 710]", _u(-710, 710)),
    Range("cosh", "[-710, 710]", _u(-710, 710)),
    Range("tanh", "[-1, 1] (wheel slip)", _u(-1, 1)),
    Range("tanh", "[-25, 25]", _u(-25, 25)),
    Range("atan", "+-[1e-10, 1e10]", _lu(1e-10, 1e10)),
    Range("atan2", "y, x in +-[1e-5, 1e5]",
          lambda rng, n: (_loguniform(rng, n, 1e-5, 1e5), _loguniform(rng, n, 1e-5, 1e5))),
    Range("atan2", "y, x in +-[1e-300, 1e300]",
          lambda rng, n: (_loguniform(rng, n, 1e-300, 1e300), _loguniform(rng, n, 1e-300, 1e300))),
    Range("asin", "[-1, 1]", _u(-1, 1)),
    Range("asin", "1 - abs(x) in [1e-16, 1e-2]",
          lambda rng, n: (1 - _loguniform(rng, n, 1e-16, 1e-2, False)) * rng.choice([-1.0, 1.0], n)),
    Range("acos", "[-1, 1]", _u(-1, 1)),
    Range("acos", "1 - abs(x) in [1e-16, 1e-2]",
          lambda rng, n: (1 - _loguniform(rng, n, 1e-16, 1e-2, False)) * rng.choice([-1.0, 1.0], n)),
]


@dataclass
class Measured:
    """One range's result."""
    function: str
    label: str
    n: int
    differ: int         #: arguments where sk_math and libm differ in any bit
    worst_ulps: float   #: sk_math's largest error (mpmath) over differing + sampled arguments
    worst_at: tuple


def measure(dll, r: Range, n: int, seed: int = 1, sample: int = 2000) -> Measured:
    """Run one range: ``n`` arguments, mpmath at every disagreement and at ``sample`` more
    (the disagreements are capped at 20,000, the largest ones by ulp distance first)."""
    rng = np.random.default_rng(seed)
    args = r.make(rng, n)
    x, y = args if isinstance(args, tuple) else (args, None)
    sk, lm = evaluate(dll, r.function, x, y)
    diff = np.flatnonzero(sk.view(np.int64) != lm.view(np.int64))
    if len(diff) > 20000:
        dist = np.abs(sk.view(np.int64)[diff] - lm.view(np.int64)[diff])
        diff = diff[np.argsort(-dist, kind="stable")[:20000]]
    check = np.union1d(diff, rng.choice(len(x), min(sample, len(x)), replace=False))
    worst, at = 0.0, ()
    for i in check:
        yi = 0.0 if y is None else float(y[i])
        e = ulps(r.function, float(sk[i]), float(x[i]), yi)
        if e > worst:
            worst, at = e, (float(x[i]),) if y is None else (float(x[i]), yi)
    return Measured(r.function, r.label, n, int(np.count_nonzero(sk.view(np.int64) !=
                                                                  lm.view(np.int64))), worst, at)


def main(argv=None) -> int:
    """Print the accuracy table (Markdown) of every range; returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m fmu.mathcheck", description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1_000_000, help="arguments per range")
    ap.add_argument("--only", action="append", help="one function (repeat)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        dll = compile_harness(Path(tmp))
        print(f"`python -m fmu.mathcheck --n {args.n}` (compiler: "
              f"{build.compiler_identity(build.find_compiler())})\n")
        print("| function | arguments | differ from glibc | largest error (ulp, mpmath) |")
        print("|---|---|---|---|")
        for r in RANGES:
            if args.only and r.function not in args.only:
                continue
            m = measure(dll, r, args.n)
            print(f"| `{m.function}` | {m.label} | {m.differ / m.n:.2%} | {m.worst_ulps:.3f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
