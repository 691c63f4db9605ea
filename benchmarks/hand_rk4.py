"""The hand-written peer of case 1: the duct loop's ODE as one C function and a plain RK4 loop,
what a careful person writing C by hand gets (``benchmarks/c/duct_rk4.c``).

    PYTHONPATH=. python -m benchmarks.hand_rk4               # time it beside engine='compiled'
    PYTHONPATH=. python -m benchmarks.hand_rk4 --regenerate  # write c/duct_rk4.c again

The C file is checked in. It was produced once from the blocks' SymPy equations (the
reproduction preset of ``duct_cleaning``): every output a derivative needs, in the
schedule's order, substituted into its consumers' inputs as a named intermediate, the state
derivatives, one flat ``sympy.cse`` over all of them, the parameters and fixed inputs as
named ``static const double`` (the C compiler folds what depends on them alone). It has none
of the project's stage machinery (no per-block functions, no constants or time-function
tables, no outputs, no non-finite checks per stage) and records only the states at the
output points. It is compiled with the compiled engine's flags (``fmu.build.CFLAGS``:
``-std=c99 -O2 -ffp-contract=off``) and times its own loop (clock_gettime), so process
start-up and file I/O are outside the figure. tests/test_lean_stages.py checks that it
is the same ODE as the compiled engine's (states agree to 1e-12 over 60 s).
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "c" / "duct_rk4.c"
STOP, STEP = 60.0, 1e-3


def make_system():
    from cosim.duct.scenarios import duct_cleaning
    return duct_cleaning("reproduction")


def _identifier(text: str) -> str:
    return re.sub(r"\W", "_", text).strip("_")


def generate(system) -> str:
    """The C text of the peer for ``system`` (a System of native blocks without algebraic
    loops, every input connected or fixed)."""
    import sympy as sp

    from blocks.block import start_parameter_name
    from fmu.csource import CPrinter, c_float

    plan = system.plan()
    driver = {tr.target: tr for tr in plan.transfers}
    fixed = {}
    for (cname, _), (ref, values) in system.fixed_inputs.items():
        for i, v in enumerate(values):
            fixed[plan.layouts[cname].u_off + ref.slice.start + i] = (
                f"u_{_identifier(cname)}_{_identifier(ref.port)}_{ref.slice.start + i}", float(v))
    t = sp.Symbol("t", real=True)
    names, constants, y, defs = {}, [], {}, {}

    def leaf(text):
        s = sp.Symbol(text, real=True)
        names[s] = text
        return s

    def env_of(cname):
        lay, block = plan.layouts[cname], system[cname].block
        eq = block.equations
        env = {eq.time: t}
        env.update((s, leaf(f"x[{lay.x_off + i}]")) for i, s in enumerate(eq.state_symbols))
        for i, (s, v) in enumerate(zip(eq.parameter_symbols, block.parameter_args)):
            c = f"p_{_identifier(cname)}_{_identifier(eq.parameters[i].name)}"
            env[s] = leaf(c)
            constants.append((c, float(v)))
        for i, s in enumerate(eq.input_symbols):
            j = lay.u_off + i
            if j in fixed:
                env[s] = leaf(fixed[j][0])
            elif j in driver and driver[j].source in y:
                tr = driver[j]
                env[s] = y[tr.source] if tr.copy else \
                    y[tr.source] * sp.Float(tr.gain) + sp.Float(tr.offset)
        return env

    for g in plan.evaluation(None).groups():
        lay, block = plan.layouts[g.component], system[g.component].block
        env = env_of(g.component)
        for o in g.outputs:
            for i in range(block.output_slices[o].start, block.output_slices[o].stop):
                value = block.equations.output_exprs[i].xreplace(env)
                if not value.is_Atom:
                    sym = sp.Symbol(f"{_identifier(g.component)}_{_identifier(o)}_{i}", real=True)
                    defs[sym], value = value, sym
                y[lay.y_off + i] = value
    derivatives, starts = [], []
    for cname, lay in plan.layouts.items():
        block = system[cname].block
        if block.n_states:
            env = env_of(cname)
            derivatives += [e.xreplace(env) for e in block.equations.derivative_exprs]
            starts += [f"p_{_identifier(cname)}_{_identifier(start_parameter_name(e))}"
                       for s in block.equations.states for e in s.elements]
    # only the intermediates the derivatives need, in definition order
    needed, todo = set(), [s for e in derivatives for s in e.free_symbols if s in defs]
    while todo:
        s = todo.pop()
        if s not in needed:
            needed.add(s)
            todo += [f for f in defs[s].free_symbols if f in defs]
    syms = [s for s in defs if s in needed]
    temps, reduced = sp.cse([defs[s] for s in syms] + derivatives,
                            symbols=sp.numbered_symbols("w"))
    printer = CPrinter(names)
    body = [f"    const double {s} = {printer.doprint(e)};" for s, e in temps]
    body += [f"    const double {s} = {printer.doprint(e)};" for s, e in zip(syms, reduced)]
    # a temporary may use an intermediate defined after it: order by first use
    body = _ordered(body)
    body += [f"    dx[{k}] = {printer.doprint(e)};"
             for k, e in enumerate(reduced[len(syms):])]
    seen, consts = set(), []
    for c, v in constants + list(fixed.values()):
        if c not in seen:
            seen.add(c)
            consts.append(f"static const double {c} = {c_float(v)};")
    nx = len(derivatives)
    return _TEMPLATE.format(name=system.name, nx=nx, constants="\n".join(consts),
                            body="\n".join(body),
                            starts=", ".join(starts))


def _ordered(lines: list) -> list:
    """``const double a = ...;`` lines each after the lines defining what it uses."""
    defined = {re.match(r"    const double (\w+) =", ln)[1]: ln for ln in lines}
    uses = {n: [u for u in re.findall(r"\b\w+\b", ln.split("=", 1)[1]) if u in defined and u != n]
            for n, ln in defined.items()}
    out, done = [], set()
    for n in defined:
        stack = [(n, False)]
        while stack:
            k, ready = stack.pop()
            if k in done:
                continue
            if ready:
                done.add(k)
                out.append(defined[k])
            else:
                stack.append((k, True))
                stack.extend((u, False) for u in reversed(uses[k]) if u not in done)
    return out


_TEMPLATE = """/* {name}: the loop's ODE by hand, one right-hand side, plain fixed-step RK4.
   The peer of benchmarks case 1 (benchmarks/hand_rk4.py, which produced this file once from
   the blocks' equations and documents it). Build: cc -std=c99 -O2 -ffp-contract=off.
   usage: duct_rk4 stop step output_every repeats out.bin
   Prints the best wall time of `repeats` runs [s] and the number of rows; writes the rows
   (time, then the {nx} states) at the start and every output_every steps to out.bin. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#ifndef M_PI
#define M_PI 3.141592653589793238462643
#endif

#define NX {nx}

/* the parameters and fixed inputs, named constants: the compiler folds what depends on them
   alone (and merges what their values make equal) */
{constants}

static void rhs(double t, const double *x, double *dx)
{{
{body}
}}

static double now(void)
{{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}}

int main(int argc, char **argv)
{{
    const double x0[NX] = {{{starts}}};
    double x[NX], xs[NX], k1[NX], k2[NX], k3[NX], k4[NX], best = 1e300;
    long long n, every, rows = 0, k;
    int repeats, rep, i;
    double stop, h, *out;
    FILE *fo;
    if (argc != 6) {{
        fprintf(stderr, "usage: %s stop step output_every repeats out.bin\\n", argv[0]);
        return 2;
    }}
    stop = atof(argv[1]);
    h = atof(argv[2]);
    every = atoll(argv[3]);
    repeats = atoi(argv[4]);
    n = (long long)(stop / h + 0.5);
    if (!(h > 0.0) || n < 1 || every < 1 || repeats < 1) {{
        fprintf(stderr, "bad arguments\\n");
        return 2;
    }}
    out = malloc(sizeof(double) * (size_t)((n / every + 1) * (NX + 1)));
    if (!out) {{
        fprintf(stderr, "out of memory\\n");
        return 2;
    }}
    for (rep = 0; rep < repeats; rep++) {{
        double t0 = now(), *row = out;
        for (i = 0; i < NX; i++)
            x[i] = x0[i];
        row[0] = 0.0;
        for (i = 0; i < NX; i++)
            row[i + 1] = x[i];
        rows = 1;
        for (k = 0; k < n; k++) {{
            double t = k * h;
            rhs(t, x, k1);
            for (i = 0; i < NX; i++) xs[i] = x[i] + h / 2 * k1[i];
            rhs(t + h / 2, xs, k2);
            for (i = 0; i < NX; i++) xs[i] = x[i] + h / 2 * k2[i];
            rhs(t + h / 2, xs, k3);
            for (i = 0; i < NX; i++) xs[i] = x[i] + h * k3[i];
            rhs(t + h, xs, k4);
            for (i = 0; i < NX; i++) x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
            if ((k + 1) % every == 0) {{
                row = out + rows++ * (NX + 1);
                row[0] = (k + 1) * h;
                for (i = 0; i < NX; i++)
                    row[i + 1] = x[i];
            }}
        }}
        t0 = now() - t0;
        if (t0 < best)
            best = t0;
        for (i = 0; i < NX; i++)
            if (!isfinite(x[i])) {{
                fprintf(stderr, "state %d is %g at t = %g s\\n", i, x[i], n * h);
                return 1;
            }}
    }}
    fo = fopen(argv[5], "wb");
    if (!fo || fwrite(out, sizeof(double), (size_t)(rows * (NX + 1)), fo) !=
                   (size_t)(rows * (NX + 1))) {{
        fprintf(stderr, "cannot write %s\\n", argv[5]);
        return 2;
    }}
    fclose(fo);
    printf("%.9f %lld\\n", best, rows);
    free(out);
    return 0;
}}
"""


def build(folder: Path, compiler: str, source: Path = SOURCE) -> Path:
    """Compile ``source`` with the compiled engine's flags into ``folder``; the executable."""
    from fmu import build as fbuild
    exe = folder / "duct_rk4"
    cmd = [compiler, *fbuild.CFLAGS, str(source), "-o", str(exe), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"building {source.name} failed:\n{' '.join(cmd)}\n{proc.stderr}")
    return exe


def run(stop: float = STOP, step: float = STEP, output_every: int = 1, repeats: int = 3,
        compiler: str | None = None):
    """(best wall time [s], rows (time, states...)) of the hand-written RK4 (``repeats``
    runs in one process)."""
    from fmu import build as fbuild
    compiler = compiler or fbuild.find_compiler()
    if compiler is None:
        raise RuntimeError("no C compiler found (set CC)")
    with tempfile.TemporaryDirectory(prefix="sk_hand_rk4_") as tmp:
        return run_built(build(Path(tmp), compiler), stop, step, output_every, repeats)


def run_built(exe: Path, stop: float, step: float, output_every: int, repeats: int):
    """(best wall time [s], rows) of the built executable ``exe`` (see :func:`run`)."""
    out = exe.parent / "out.bin"
    proc = subprocess.run([str(exe), repr(stop), repr(step), str(output_every), str(repeats),
                           str(out)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{exe.name} failed: {proc.stderr.strip()}")
    best, rows = proc.stdout.split()
    return float(best), np.fromfile(out).reshape(int(rows), -1)


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    from .c_loop import run_c_loop
    from .common import RECORD, machine
    ap = argparse.ArgumentParser(prog="python -m benchmarks.hand_rk4",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--regenerate", action="store_true", help=f"write {SOURCE.name} again")
    ap.add_argument("--stop", type=float, default=STOP)
    ap.add_argument("--repeat", type=int, default=11, help="best of N (default 11)")
    args = ap.parse_args(argv)
    if args.regenerate:
        SOURCE.write_text(generate(make_system()))
        print(f"wrote {SOURCE.relative_to(HERE.parent)}")
        return 0
    print(f"machine: {machine()}")
    print(f"load average at start: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    system = make_system()
    stop, n = args.stop, args.repeat
    print(f"duct_cleaning('reproduction'), {stop:g} s, RK4 at {STEP * 1e3:g} ms; recorded "
          f"{RECORD} (the hand-written RK4: its states); best of {n} rounds, the entries "
          f"interleaved in each round (the load changes less between them)")
    from fmu import build as fbuild
    from fmu.compiled import CompiledEngine
    engines = {lean: CompiledEngine(system, lean=lean) for lean in (True, False)}
    best: dict = {}
    with tempfile.TemporaryDirectory(prefix="sk_hand_rk4_") as tmp:
        exe = build(Path(tmp), fbuild.find_compiler())
        for every, label in ((1, "output every step"), (1000, "output every 1 s")):
            out = STEP * every
            entries = {
                "hand-written C RK4 (c/duct_rk4.c)":
                    lambda: run_built(exe, stop, STEP, every, 1)[0],
                "System.simulate(engine='compiled')": lambda: _seconds(
                    lambda: system.simulate(0.0, stop, STEP, out, RECORD, engine="compiled")),
                "CompiledEngine(lean=True).run()": lambda: _seconds(
                    lambda: engines[True].run(0.0, stop, STEP, out, RECORD)),
                "CompiledEngine(lean=False).run() (whole stages)": lambda: _seconds(
                    lambda: engines[False].run(0.0, stop, STEP, out, RECORD))}
            for fn in entries.values():  # warm: builds, caches, imports
                fn()
            for _ in range(n):
                for name, fn in entries.items():
                    best[label, name] = min(best.get((label, name), float("inf")), fn())
            names = list(entries)
            if every == 1:  # built once per call: its own best of n, right after the rounds
                names.append("C loop over the generated C (c/loop_driver.c)")
                best[label, names[-1]] = run_c_loop(system, RECORD, 0.0, stop, STEP, out,
                                                    repeats=n)[0]
            hand = best[label, "hand-written C RK4 (c/duct_rk4.c)"]
            print(f" {label}:")
            for name in names:
                seconds = best[label, name]
                print(f"  {name:50s} {seconds * 1e3:8.2f} ms   {seconds / hand:5.2f}x "
                      f"hand-written")
    print(f"load average at end: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
