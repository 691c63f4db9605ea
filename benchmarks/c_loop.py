"""The C-loop limit: the compiled engine's generated C driven by a C main(), no Python.

The generated model (``fmu.codegen.FusedModel.sources()``, exactly what ``engine='compiled'``
compiles) and the runtime's ``sk_runtime.c`` are linked with ``c/loop_driver.c``, built with the
compiled engine's own flags (``fmu.build.CFLAGS``). Parameters and inputs are loaded by the
compiled engine's own loader and handed over in a file; the driver times its loop itself
(clock_gettime), so process start-up and file I/O are outside the figure.
"""
from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def build_driver(model, folder: Path, compiler: str, outputs=()) -> Path:
    """The driver over ``model``'s C, with the stage cut to the recorded ``outputs`` (Y
    indices) at the output points, as the engine runs it."""
    from fmu import build
    from fmu.stage_cut import stage_cut_source
    sources = model.sources()
    sources["sk_stage_cut.c"] = stage_cut_source(sources["sk_model.c"], outputs)
    generated = []
    for name, text in sources.items():
        (folder / name).write_text(text)
        if name.endswith(".c"):
            generated.append(str(folder / name))
    exe = folder / "loop_driver"
    from fmu.compiled import MATH_FLAGS  # the engine's own math (the host's libm)
    cmd = [compiler, *build.CFLAGS, *MATH_FLAGS, f"-I{folder}", f"-I{build.RUNTIME_DIR}",
           *generated, str(build.RUNTIME_DIR / "sk_runtime.c"),
           str(HERE / "c" / "loop_driver.c"), "-o", str(exe), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"building the C loop failed:\n{' '.join(cmd)}\n{proc.stderr}")
    return exe


def run_c_loop(system, record, start, stop, step, output_interval, repeats=3):
    """(best wall time [s], data (rows, n_rec)) of the C loop over the compiled engine's C."""
    from cosim.clock import Clock
    from fmu import build
    from fmu.codegen import ARRAY_CODE, FusedModel
    from fmu.compiled import CompiledEngine
    compiler = build.find_compiler()
    engine = CompiledEngine(system, compiler=compiler)
    names, arrays, indices = engine.record_plan(record)
    handle = engine.lib.sk_engine_new()
    try:
        engine.load_values(handle)
        sizes = engine.compiled
        P = np.ctypeslib.as_array(engine.lib.sk_engine_array(handle, ARRAY_CODE["P"]),
                                  shape=(max(sizes.NP, 1),))[:sizes.NP].copy()
        U = np.ctypeslib.as_array(engine.lib.sk_engine_array(handle, ARRAY_CODE["U"]),
                                  shape=(max(sizes.NU, 1),))[:sizes.NU].copy()
    finally:
        engine.lib.sk_engine_free(handle)
    clock = Clock(start, stop, step, output_interval)
    with tempfile.TemporaryDirectory(prefix="sk_cloop_") as tmp:
        folder = Path(tmp)
        # the C the engine runs: the same FusedModel of the system's plan
        exe = build_driver(FusedModel(system, exposed_inputs=[]), folder, compiler,
                           [i for a, i in zip(arrays, indices) if a == ARRAY_CODE["Y"]])
        np.concatenate([P, U]).astype(np.float64).tofile(folder / "values.bin")
        spec = [clock.start_tick, clock.stop_tick, clock.step_ticks, clock.output_ticks, clock.D,
                int(engine.substeps), int(repeats), len(names)]
        spec += [v for pair in zip(arrays, indices) for v in pair]
        (folder / "spec.txt").write_text(" ".join(str(int(v)) for v in spec) + "\n")
        proc = subprocess.run([str(exe), str(folder / "values.bin"), str(folder / "spec.txt"),
                               str(folder / "out.bin")], capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"C loop failed: {proc.stderr.strip()}")
        best, rows = proc.stdout.split()
        data = np.fromfile(folder / "out.bin").reshape(int(rows), len(names) + 1)
    return float(best), data[:, 1:]
