"""The 'compiled' engine: a System's monolithic equations as generated C, run in-process.

The generated model (:mod:`fmu.codegen`, the system's execution plan translated) and the
runtime are compiled once per distinct source text and cached on disk under a hash of the
sources, the flags and the compiler (``$SKIDSTEER_CACHE``, default
``~/.cache/skidsteer-cosim/compiled``), then loaded with ctypes; the loaded library stays
with the plan (:class:`CompiledModel`), so a repeated run of the structure generates and
loads nothing. Parameters and fixed inputs are passed at run time, so changing them never
rebuilds.
A warm process finds the library without generating any C: an index (``index/`` beside
``compiled/``, :mod:`blocks.cache`) maps a digest of the system's structure (each block's
cache fingerprint, the connections, the generator's source, the runtime, the flags and the
compiler) to the library's folder and the layout the engine needs.
The run loop, the non-finite checks and the recording are in C; the result is the same
structured array as the Python engines, equal to ``engine='monolithic'`` to rounding.
Without a C compiler the engine falls back to the Python monolithic engine and logs why.
"""
from __future__ import annotations

import atexit
import ctypes
import functools
import hashlib
import json
import logging
import math
import os
import shutil
import sys
import tempfile
import weakref
from pathlib import Path

import numpy as np

from blocks import cache
from cosim.clock import Clock
from cosim.component import BlockComponent, check_substeps
from cosim.engines import Engine, MonolithicEngine, register_engine
from cosim.results import (NonFiniteError, ResultWriter, SimulationError, add_stream_note,
                           recorded_variables)
from cosim.progress import watch as progress_watch

from . import build, nesting, stepping
from .codegen import ARRAY_CODE, FusedModel
from .csource import ExportError
from .stage_cut import STAGE_CUT, STAGE_CUT_ALL_TF, stage_cut_source

log = logging.getLogger(__name__)

_RUNTIME_SOURCES = ("sk_runtime.c", "sk_engine.c")
#: the engine runs where it was built: the host's libm for the generated code's math
#: (fmu/runtime/sk_math.h), about 1.5x faster on the duct loop than the portable sk_math.c
#: the exported FMUs carry; the two differ in the last bit of some results (docs/fmu-export.md)
MATH_FLAGS = ("-DSK_HOST_MATH",)


def cache_dir() -> Path:
    """The folder of the cached engine libraries (under :func:`blocks.cache.cache_root`)."""
    return cache.cache_root() / "compiled"


_PRIVATE: list[Path] = []  # this process's fallback cache, if the shared one is not writable


def _private_cache() -> Path:
    if not _PRIVATE:
        _PRIVATE.append(Path(tempfile.mkdtemp(prefix="skidsteer-compiled-")))
        atexit.register(shutil.rmtree, _PRIVATE[0], True)
    return _PRIVATE[0]


def build_library(model: FusedModel, compiler: str) -> tuple[ctypes.CDLL, Path]:
    """Compile (or reuse) the engine library of ``model`` and load it: (library, its path).
    The
    cached library is checked against its recorded SHA-256 before it is loaded (rebuilt if
    it does not match, see :func:`fmu.build.cached_build`); a cache folder that cannot be
    written is replaced by a private temporary one, with a warning."""
    sources = model.sources(values=False)  # values are passed at run time
    runtime = _runtime_sources(bool(model.nested))
    lib_path = _cached_library(model.name, sources, ("sk_model.c", "sk_start_values.c"),
                               runtime, compiler, "engine", cache_dir())
    return _load(lib_path, model.name,
                 [model.NP, model.NX, model.NU, model.NY, len(model.variables)]), lib_path


def _cached_library(name: str, sources: dict, compiled: tuple, runtime: tuple, compiler: str,
                    stem: str, root: Path) -> Path:
    """The path of the library ``stem`` built from the files ``sources`` (file name -> text;
    those named in ``compiled`` are compiled, with the runtime files ``runtime``), cached
    in a folder of ``root`` named by a hash of the sources and the toolchain
    (:func:`fmu.build.cached_build`); a cache folder that cannot be written is replaced by a
    private temporary one, with a warning. ``name``: the model's, for the log."""
    h = hashlib.sha256()
    for fname in sorted(sources):
        h.update(fname.encode() + b"\0" + sources[fname].encode() + b"\0")
    h.update(_toolchain_digest(compiler, runtime).encode())
    key = h.hexdigest()[:24]
    lib_name = stem + build.shared_library_suffix()

    def compile_into(work: Path) -> None:
        for fname, text in sources.items():
            (work / fname).write_text(text)
        build.compile_shared([*(work / f for f in compiled),
                              *[build.RUNTIME_DIR / s for s in runtime]], work / lib_name,
                             [work, build.RUNTIME_DIR, build.INCLUDE_DIR / "fmi2",
                              build.INCLUDE_DIR / "fmi3"], compiler, extra_flags=MATH_FLAGS)

    try:
        lib_path, built = build.cached_build(root / key, lib_name, compile_into)
    except OSError as err:
        private = _private_cache()
        log.warning("%s: the engine cache %s cannot be written (%s); using the private "
                    "temporary cache %s (set SKIDSTEER_CACHE to a writable folder)",
                    name, root, err, private)
        lib_path, built = build.cached_build(private / key, lib_name, compile_into)
    if built:
        log.info("compiled %s into %s", name, lib_path)
    return lib_path


def _runtime_sources(nested: bool) -> tuple:
    return _RUNTIME_SOURCES + ((nesting.NEST_SOURCE,) if nested else ())


_TOOLCHAINS: dict = {}


def _toolchain_digest(compiler: str, runtime) -> str:
    """SHA-256 of what a library depends on besides its generated C: the runtime sources,
    the flags and the compiler's identity (asked once per process)."""
    if compiler not in _TOOLCHAINS:
        _TOOLCHAINS[compiler] = build.compiler_identity(compiler)
    h = hashlib.sha256()
    for name in ("sk_runtime.h", "sk_math.h", "sk_dynlib.h", *runtime):
        h.update((build.RUNTIME_DIR / name).read_bytes())
    h.update(" ".join((*build.CFLAGS, *MATH_FLAGS)).encode() + _TOOLCHAINS[compiler].encode())
    return h.hexdigest()


def _load(lib_path: Path, name: str, expected: list) -> ctypes.CDLL:
    """Load the engine library ``lib_path`` and check its sizes (NP, NX, NU, NY, number of
    variables) against ``expected``."""
    lib = ctypes.CDLL(str(lib_path))
    _declare(lib)
    sizes = (ctypes.c_int * 5)()
    lib.sk_engine_sizes(sizes)
    if list(sizes) != expected:
        raise build.BuildError(f"{lib_path}: library sizes {list(sizes)} do not match "
                               f"{name} {expected}; delete the cache folder "
                               f"{lib_path.parent}")
    return lib


#: the C ``sk_flush_fn``: called with the rows in the full output buffer; 0 to go on
FLUSH = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_longlong)


def _declare(lib):
    P, I, LL = ctypes.c_void_p, ctypes.c_int, ctypes.c_longlong
    dp, ip, llp = (ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int),
                   ctypes.POINTER(ctypes.c_longlong))
    lib.sk_engine_new.restype = P
    lib.sk_engine_sizes.argtypes = [ip]
    lib.sk_engine_sizes.restype = I
    lib.sk_engine_free.argtypes = [P]
    lib.sk_engine_array.argtypes = [P, I]
    lib.sk_engine_array.restype = dp
    lib.sk_engine_message.argtypes = [P]
    lib.sk_engine_message.restype = ctypes.c_char_p
    lib.sk_engine_failure.argtypes = [P, ip, ip, dp, dp]
    D = ctypes.c_double
    lib.sk_engine_run.argtypes = [P, llp, LL, LL, I, I, I, I, D, D, I, ip, ip, dp, LL, llp, dp,
                                  FLUSH, P, I]
    lib.sk_engine_run.restype = I
    lib.sk_engine_tick_bits.restype = I
    lib.sk_engine_nest_open.argtypes = [P, ctypes.c_char_p, I]
    lib.sk_engine_nest_open.restype = I
    lib.sk_engine_nest_log.argtypes = [P, ip]
    lib.sk_engine_nest_log.restype = ctypes.c_char_p


class CompiledModel:
    """What the compiled engine keeps with a system's plan (:meth:`cosim.plan.ExecutionPlan.
    derived`): the loaded library of the plan's generated C and the layout of its arrays, so
    that every later run of the structure (a repeated ``simulate``, a sweep's runs with other
    parameter values) costs no code generation and no build. Values are never part of it:
    each run loads the parameters and fixed inputs of its own system."""

    def __init__(self, system, compiler: str):
        self.compiler = compiler
        self._cuts: dict = {}  # recorded outputs -> (library, SkStageFn address, all_tf) or None
        index = _index_entry(system, compiler)
        if index is not None and self._from_index(index, system.name):
            return
        model = FusedModel(system, exposed_inputs=[])
        self.name = model.name
        self.lib, lib_path = build_library(model, compiler)
        self.lib_path = lib_path
        self.NP, self.NX, self.NU, self.NY = model.NP, model.NX, model.NU, model.NY
        self.n_variables = len(model.variables)
        self.p_step, self.p_max_substeps = model.p_step, model.p_max_substeps
        #: flat U index of a fixed input -> the P element holding its value
        self.fixed_p = dict(model.fixed_p)
        self.output_names = model.output_element_names()
        self.state_names = model.state_element_names()
        #: names of the nested FMU components (fmu.nesting), in component order
        self.nested = tuple(model.nested)
        self.nest_dir = None
        if index is not None:
            self._to_index(index, lib_path)
        if self.nested:  # extracted once, for every run of this plan
            self.nest_dir = tempfile.mkdtemp(prefix="sk_nested_")
            weakref.finalize(self, shutil.rmtree, self.nest_dir, True)
            nesting.extract(model, Path(self.nest_dir))

    _INDEXED = ("NP", "NX", "NU", "NY", "n_variables", "p_step", "p_max_substeps",
                "output_names", "state_names")

    def _to_index(self, index: "cache.Entry", lib_path: Path) -> None:
        """Record the library's path and layout under the structure's index entry."""
        data = {k: getattr(self, k) for k in self._INDEXED}
        data["fixed_p"] = sorted(self.fixed_p.items())
        data["library"] = os.path.relpath(lib_path, cache.cache_root())
        if data["library"].startswith(os.pardir):
            return  # a private temporary cache: gone with this process
        index.write("engine.json", json.dumps(data).encode())

    def _from_index(self, index: "cache.Entry", name: str) -> bool:
        """Take the library and layout from the index entry; False if it has none, or one
        that cannot be used (logged with a warning; the C is then generated again)."""
        text = index.read("engine.json")
        if text is None:
            return False
        try:
            data = json.loads(text)
            lib_path = cache.cache_root() / data["library"]
            if build.library_problem(lib_path) is not None:
                return False  # removed or damaged: generated and built again
            for k in self._INDEXED:
                setattr(self, k, data[k])
            self.fixed_p = {int(j): int(p) for j, p in data["fixed_p"]}
            self.lib = _load(lib_path, name, [self.NP, self.NX, self.NU, self.NY,
                                               self.n_variables])
            self.lib_path = lib_path
        except (ValueError, KeyError, TypeError, OSError, build.BuildError) as err:
            log.warning("%s: the engine index entry %s is unusable (%s); generating the C "
                        "again", name, index.folder, err)
            return False
        self.name, self.nested, self.nest_dir = name, (), None
        return True


    def stage_cut(self, outputs) -> "tuple[int, int] | None":
        """(address, all_tf) of the model's stage cut to the state derivatives and the
        outputs ``outputs`` (Y indices; an SkStageFn, :func:`fmu.stage_cut.stage_cut_source`;
        all_tf 1 if it reads time functions the derivatives do not), built
        once per selection into a library of its own from the engine library's sk_model.c
        (cached on disk in the engine library's folder, under ``cuts/``) and kept with this
        model; None (the
        whole stage at the output points) for a model nesting FMUs or when the source is
        not there (logged)."""
        key = tuple(sorted(set(outputs)))
        if key not in self._cuts:
            self._cuts[key] = None if self.nested else self._build_cut(key)
        cut = self._cuts[key]
        return None if cut is None else cut[1:]

    def _build_cut(self, outputs: tuple):
        folder = self.lib_path.parent
        try:
            model_c = (folder / "sk_model.c").read_text()
            header = (folder / "sk_model.h").read_text()
            sources = {"sk_stage_cut.c": stage_cut_source(model_c, outputs),
                       "sk_model.h": header}
            # beside the engine library whose source it is cut from
            lib_path = _cached_library(self.name, sources, ("sk_stage_cut.c",), (),
                                       self.compiler, "stage_cut", folder / "cuts")
            lib = ctypes.CDLL(str(lib_path))
            all_tf = ctypes.c_int.in_dll(lib, STAGE_CUT_ALL_TF).value
        except (OSError, ValueError, build.BuildError) as err:
            log.warning("%s: no stage cut to the recorded outputs (%s); the whole stage "
                        "is evaluated at the output points", self.name, err)
            return None
        return lib, ctypes.cast(getattr(lib, STAGE_CUT), ctypes.c_void_p).value, all_tf


def _index_entry(system, compiler: str):
    """The index entry (:class:`blocks.cache.Entry`) of ``system``'s compiled library, or
    None if the structure cannot be indexed (a component that is not a block of cacheable
    source, e.g. a nested FMU)."""
    from cosim.plan import structure_key
    key = structure_key(system)
    if key is None:
        return None
    name, comps, cons, fixed = key
    blocks = []
    for comp in comps:
        cname, cls, structure, substeps = comp
        fingerprint = cache.block_fingerprint(cls, structure)
        if fingerprint is None or not isinstance(system.components[cname], BlockComponent):
            return None
        blocks.append((cname, fingerprint, substeps))
    generator = cache.source_digest(sys.modules[__name__])
    if generator is None:
        return None
    text = repr((cache.versions(), name, blocks, cons, fixed, generator,
                 _toolchain_digest(compiler, _runtime_sources(False))))
    return cache.Entry("index", hashlib.sha256(text.encode()).hexdigest()[:32])


class CompiledEngine(Engine):
    """Monolithic RK4 of all native blocks in generated C, ``substeps`` per macro step (a
    system nesting FMUs: the held-input co-simulation of fmu.nesting in C). The C comes from
    the system's plan and stays with it (:class:`CompiledModel`).

    ``lean`` (default True): the RK4 stages evaluate the state derivatives alone
    (``sk_derivatives_only``: the outputs that feed them) and the outputs are evaluated at
    the output points only; with RK4 and a record that leaves some output out, only the
    recorded ones there (the stage cut to the derivatives and them,
    :meth:`CompiledModel.stage_cut`), and all of them at the start, at the stop and at the
    first output point at least 1000 steps after the last such. The states and the recorded
    values are those of ``lean=False`` (the whole stage at every RK4 stage and every step)
    bit for bit. An output that feeds no derivative is checked for non-finite values where
    it is evaluated: at those output points (a recorded one: at every output point).

    ``events``: None (default), fixed steps whatever the blocks' time events; ``'land'``: each
    step is split at the blocks' declared time events (``eq.next_event``, e.g. the brush's
    contact changes) and at the state events located in it (a sign change of a switching
    function of the blocks' Piecewise conditions, e.g. a motor saturation's onset or end:
    found by regula falsi on the step length, re-integrating from the step's start), so that
    no RK4 stage straddles a switch (RK4's order is kept across them); one short step of
    2e-12 s or so crosses each instant. The output points stay those of the clock.

    ``solver``: None or ``'rk4'`` (default), fixed-step RK4; ``'dopri5'`` or a dict
    ``{'method': 'dopri5', 'rtol': 1e-6, 'atol': 1e-9}`` (these defaults): each macro step
    is integrated by Dormand-Prince 5(4) with error control (the local error of the
    embedded 4th-order solution within atol + rtol ``|x|``, RMS over the states; the step tried
    next is carried across macro steps), the macro step being the longest step and the
    communication grid; with ``events='land'`` it restarts at each time event."""

    name = "compiled"

    def __init__(self, system, substeps=None, compiler=None, lean=True, events=None,
                 solver=None, **kwargs):
        stepping.check_events(system.name, events)
        self.solver = stepping.check_solver(system.name, solver)
        if kwargs.get("algebraic_loops") == "iterate":
            raise ValueError(f"{system.name}: the compiled engine does not iterate algebraic "
                             f"loops; use engine='monolithic' or engine='cosim'")
        super().__init__(system, **kwargs)
        self.lean, self.events = bool(lean), events
        self.substeps = self.plan.monolithic_substeps if substeps is None else \
            check_substeps(substeps, f"{system.name} (compiled engine)")
        nested = [self.components[c] for c, lay in self.plan.layouts.items()
                  if not lay.native and nesting.is_fmu(self.components[c])]
        if nested and (events is not None or self.solver["method"] != "rk4"):
            raise ValueError(f"{system.name}: events={events!r}, solver "
                             f"{self.solver['method']!r}: these need a system of native blocks "
                             f"only; it nests FMUs ({', '.join(c.name for c in nested)})")
        if nested and self.order != "gauss-seidel":
            raise ValueError(f"{system.name}: the compiled engine runs a system with FMUs "
                             f"in Gauss-Seidel order only; use engine='cosim' for "
                             f"order={self.order!r}")
        compiler = compiler or build.find_compiler()
        if compiler is None:
            raise build.BuildError(f"{system.name}: no C compiler found for the compiled engine "
                                   f"(set CC, or install cc/gcc/clang)")
        # the start values of nested FMUs are in the generated C (fmu.nesting)
        key = ("compiled", compiler,
               tuple((c.name, tuple(sorted(c.start_values.items()))) for c in nested))
        self.compiled = self.plan.derived(key, lambda: CompiledModel(system, compiler))
        self.lib = self.compiled.lib
        if nested:
            self.substeps = 1  # each native block takes its own substeps (in the generated C)

    def record_plan(self, record):
        """(names, array codes, indices) of the recorded columns, named as the Python engines."""
        layouts = self.plan.layouts
        states: dict = {}  # of the components a state is recorded of

        def state_names(comp):
            if comp.name not in states:
                states[comp.name] = comp.state_names if isinstance(comp, BlockComponent) else []
            return states[comp.name]

        names, arrays, indices = [], [], []
        for cname, name, port, where in recorded_variables(self.system, record, state_names):
            lay = layouts[cname]
            names.append(name)
            if port is not None:
                arrays.append(ARRAY_CODE["Y"])
                indices.append(lay.y_off + where)
            else:
                arrays.append(ARRAY_CODE["X"])
                indices.append(lay.x_off + states[cname].index(where))
        return names, arrays, indices

    def load_values(self, handle):
        """The current parameters of every block, the start values of the inputs and the
        fixed input values of this engine's system into the C instance."""
        cm, comps = self.compiled, self.components
        P = np.ctypeslib.as_array(self.lib.sk_engine_array(handle, ARRAY_CODE["P"]),
                                  shape=(max(cm.NP, 1),))
        U = np.ctypeslib.as_array(self.lib.sk_engine_array(handle, ARRAY_CODE["U"]),
                                  shape=(max(cm.NU, 1),))
        for cname, lay in self.plan.layouts.items():
            comp = comps[cname]
            if lay.n_parameters:
                P[lay.p_off:lay.p_off + lay.n_parameters] = comp.block.parameter_args
            if lay.n_inputs:
                U[lay.u_off:lay.u_off + lay.n_inputs] = comp.u
        for (cname, _), (ref, values) in self.system.fixed_inputs.items():
            j = self.plan.layouts[cname].u_off + ref.slice.start
            for k, v in enumerate(values):
                P[cm.fixed_p[j + k]] = v
        P[cm.p_step] = 1.0  # unused, as max_substeps: the engine passes its substep count
        P[cm.p_max_substeps] = 1.0

    def run(self, start, stop, step, output_interval=None, record=None, progress=None,
            stream_to=None):
        clock = _clock(start, stop, step, output_interval)
        clock.check_width(self.lib.sk_engine_tick_bits(), "compiled")
        names, arrays, indices = self.record_plan(record)
        capacity = clock.n_outputs()
        writer = None if stream_to is None else ResultWriter(stream_to, names)
        if writer is not None:  # C fills a chunk, the writer takes it (sk_flush_fn)
            capacity = min(capacity, writer.chunk_rows)
        # C writes rows straight into the result array (all float64, packed): no second copy
        full = np.empty(capacity, dtype=_result_dtype(names))
        out = full.view(np.float64).reshape(capacity, len(names) + 1)
        flush, flush_error = FLUSH(), []
        if writer is not None:
            def take(n):
                try:
                    writer.write(out[:n])
                    return 0
                except Exception as err:  # reported after the run: C only sees nonzero
                    flush_error.append(err)
                    return 1
            flush = FLUSH(take)
        rows = ctypes.c_longlong(0)
        fail_t = ctypes.c_double(clock.start)
        handle = self.lib.sk_engine_new()
        if not handle:
            raise MemoryError(f"{self.system.name}: cannot allocate the compiled model")
        try:
            self.load_values(handle)
            if self.compiled.nested:
                self._open_nested(handle)
            a = (ctypes.c_int * max(len(arrays), 1))(*arrays)
            i = (ctypes.c_int * max(len(indices), 1))(*indices)
            cut, cut_all_tf = self.stage_cut(arrays, indices) or (None, 1)
            every = clock.output_ticks / clock.D  # the C loop counts its rows in *rows
            stop_watch = progress_watch(lambda: min(clock.start + (rows.value - 1) * every,
                                                    clock.stop) if rows.value else None, progress)
            status = self.lib.sk_engine_run(
                handle, tick_words(clock), clock.n_steps, clock.output_every,
                int(self.substeps), int(self.lean), int(self.events == "land"),
                int(self.solver["method"] == "dopri5"), self.solver["rtol"],
                self.solver["atol"], len(names), a, i,
                out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), capacity,
                ctypes.byref(rows), ctypes.byref(fail_t), flush, cut, cut_all_tf)
            stop_watch()  # the call returns a status, it does not raise
            if writer is not None:
                result = writer.close(out[:rows.value] if not flush_error else None)
            else:
                result = full if rows.value == capacity else full[:rows.value].copy()
            if self.compiled.nested:
                self._report_nested(handle)
            if status != 0:
                err = self._failure(handle, status, result, fail_t.value)
                if flush_error:
                    err = SimulationError(f"{self.system.name} (compiled): writing "
                                          f"{writer.path} failed at t = {fail_t.value:.9g} s: "
                                          f"{type(flush_error[0]).__name__}: {flush_error[0]}",
                                          result=result, time=fail_t.value)
                raise err if writer is None else add_stream_note(err, writer)
            return result
        finally:
            self.lib.sk_engine_free(handle)
            if writer is not None:
                writer.close()  # an early failure: the file stays a valid (empty) result

    def stage_cut(self, arrays, indices):
        """(address, all_tf) of the SkStageFn the C loop evaluates at the output points
        instead of the whole stage (the derivatives and the outputs recorded by ``arrays``
        and ``indices``, as :meth:`record_plan` gives them; :meth:`CompiledModel.stage_cut`),
        or None: RK4 with lean stages only, and only when some output is not recorded."""
        cm = self.compiled
        outputs = {i for a, i in zip(arrays, indices) if a == ARRAY_CODE["Y"]}
        if not self.lean or self.solver["method"] != "rk4" or cm.nested or \
                len(outputs) >= cm.NY:
            return None
        return cm.stage_cut(outputs)

    def _open_nested(self, handle):
        """Load and instantiate the nested FMUs (the instances live as long as the handle)."""
        logging_on = any(getattr(self.components[c], "logging_on", False)
                         for c in self.compiled.nested)
        if self.lib.sk_engine_nest_open(handle, os.fsencode(self.compiled.nest_dir),
                                        int(logging_on)):
            message = self.lib.sk_engine_message(handle).decode(errors="replace")
            raise SimulationError(f"{self.system.name} (compiled): {message}")

    def _report_nested(self, handle):
        warnings = ctypes.c_int(0)
        text = self.lib.sk_engine_nest_log(handle, ctypes.byref(warnings)).decode(errors="replace")
        if warnings.value:
            log.warning("%s (compiled): %d Warning(s) from nested FMUs; latest messages:\n%s",
                        self.system.name, warnings.value, text)
        elif text:
            log.debug("%s (compiled): nested FMU messages:\n%s", self.system.name, text)

    def _failure(self, handle, status, result, step_time):
        message = self.lib.sk_engine_message(handle).decode(errors="replace")
        kind, index = ctypes.c_int(), ctypes.c_int()
        t, value = ctypes.c_double(), ctypes.c_double()
        self.lib.sk_engine_failure(handle, ctypes.byref(kind), ctypes.byref(index),
                                   ctypes.byref(t), ctypes.byref(value))
        if status == 3 and kind.value == 3:  # a nested FMU failed: the message names it
            return SimulationError(f"{self.system.name} (compiled): {message}", result=result,
                                   time=t.value, component=self.compiled.nested[index.value])
        if status == 2:
            names = self.compiled.output_names if kind.value == 1 else self.compiled.state_names
            component = names[index.value].split(".")[0]
            return NonFiniteError(f"{self.system.name} (compiled): {message}", result=result,
                                  time=t.value, component=component)
        return SimulationError(f"{self.system.name} (compiled): {message} at t = "
                               f"{step_time:.9g} s", result=result, time=step_time)


@functools.lru_cache(maxsize=32, typed=True)  # typed: 1 and 1.0 are two keys
def _cached_clock(start, stop, step, output_interval) -> Clock:
    return Clock(start, stop, step, output_interval)


def _clock(start, stop, step, output_interval) -> Clock:
    """The Clock of a run's times, built once per distinct tuple of them (its exact
    fractions cost about as much as 0.2 s of simulated time; nothing changes a Clock)."""
    try:
        return _cached_clock(start, stop, step, output_interval)
    except TypeError:  # an unhashable value: the Clock names what is wrong with it
        return Clock(start, stop, step, output_interval)


def tick_words(clock: Clock):
    """Start, stop and step ticks and D as (low, high) 64-bit words of 128-bit integers: the
    clock argument of the C ``sk_engine_run``."""
    words = []
    for v in (clock.start_tick, clock.stop_tick, clock.step_ticks, clock.D):
        u = v & ((1 << 128) - 1)  # two's complement
        words += [_signed64(u & ((1 << 64) - 1)), _signed64(u >> 64)]
    return (ctypes.c_longlong * 8)(*words)


def _signed64(u: int) -> int:
    return u - (1 << 64) if u >= 1 << 63 else u


def _result_dtype(names) -> np.dtype:
    return np.dtype([("time", np.float64)] + [(n, np.float64) for n in names])


def make_compiled_engine(system, **kwargs) -> Engine:
    """The compiled engine for ``system``, or the Python monolithic engine (logged) when no C
    compiler is available. kwargs: those of :class:`cosim.engines.MonolithicEngine`, plus
    ``compiler`` (path of a C compiler)."""
    compiler = kwargs.pop("compiler", None) or build.find_compiler()
    for option in ("events", "solver"):
        if compiler is None and kwargs.get(option) is not None:
            raise ValueError(f"{system.name}: {option}={kwargs[option]!r} is an option of the "
                             f"compiled engine, which needs a C compiler (none found: set CC "
                             f"or install gcc/clang)")
    if compiler is None:
        log.warning("%s: no C compiler found (set CC or install gcc/clang); the 'compiled' "
                    "engine falls back to the Python monolithic engine", system.name)
        return MonolithicEngine(system, **kwargs)
    try:
        return CompiledEngine(system, compiler=compiler, **kwargs)
    except ExportError as err:
        raise ValueError(f"engine='compiled': {err}") from None


register_engine("compiled", make_compiled_engine)

__all__ = ["CompiledEngine", "CompiledModel", "FLUSH", "make_compiled_engine", "build_library", "cache_dir",
           "tick_words"]
