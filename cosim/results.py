"""Results in fmpy's convention: a numpy structured array with a 'time' field, then one field
per recorded variable named 'component.port' (vector elements 'component.port[i]', i from 1)."""
from __future__ import annotations

import csv
import os
import struct
from pathlib import Path
from typing import Optional

import numpy as np


class SimulationError(RuntimeError):
    """A run failed part way. ``result`` holds every output point computed before the failure,
    ``time`` [s] where it failed, ``component`` the component at fault (if known)."""

    def __init__(self, message: str, result=None, time: Optional[float] = None,
                 component: Optional[str] = None):
        super().__init__(message)
        self.result = result
        self.time = time
        self.component = component


class NonFiniteError(SimulationError):
    """A NaN or infinity appeared in an output or a state."""


def recorded_variables(system, record, probe_names) -> list[tuple]:
    """What ``record`` names, in order: ``(component, column name, port, index into y)`` per
    output element and ``(component, column name, None, probe name)`` per other variable.
    ``record``: 'component.port', 'component.port[i]' or 'component.variable' references
    (None: every output); ``probe_names(component) -> names``: what else it can record (states).
    Unknown references and elements out of range raise KeyError naming the component's
    outputs and variables; a column named twice raises ValueError."""
    if record is None:
        record = [f"{c}.{p}" for c, comp in system.components.items() for p in comp.outputs]
    elif isinstance(record, str):
        record = [record]
    found, source = [], {}
    for ref in record:
        if not isinstance(ref, str):
            raise KeyError(f"cannot record {ref!r}: not a 'component.variable' reference")
        cname, _, var = ref.partition(".")
        comp = system[cname]
        base = var.split("[")[0]
        if base in comp.outputs:
            elements = comp.outputs[base].elements
            start = comp.output_slices[base].start
            hits = [(cname, f"{cname}.{elem}", base, start + k)
                    for k, elem in enumerate(elements) if var in (base, elem)]
            if not hits:
                raise KeyError(f"cannot record {ref!r}: {cname}.{base} has "
                               f"{len(elements)} element(s): {', '.join(elements)}")
        else:
            names = list(probe_names(comp))
            hits = [(cname, f"{cname}.{n}", None, n) for n in names
                    if n == var or n.split("[")[0] == var]
            if not hits:
                raise KeyError(f"cannot record {ref!r}: {cname} has no output or state "
                               f"{var!r}; outputs: {', '.join(comp.outputs)}; "
                               f"states: {', '.join(names) or 'none'}")
        for hit in hits:
            if hit[1] in source:
                raise ValueError(f"record names {hit[1]} twice (in {source[hit[1]]!r} and "
                                 f"{ref!r})")
            source[hit[1]] = ref
        found += hits
    return found


class Recorder:
    """Chosen variables at the output points, written straight into the result array.

    The structured result (all float64 fields) is allocated once and filled through a 2-D
    float view, so a long run's peak memory is the result itself, not a buffer plus a copy.
    ``parts`` give the values of a row in order: a callable gives one value, a triple
    ``(values, start, stop)`` the slice ``values[start:stop]`` of a list read at every sample
    (a component's ``y``); a row is one generated call packing the slices and the callables'
    values into the result, whatever the number of columns.
    """

    def __init__(self, names: list[str], parts: list, capacity: int, stream_to=None):
        self.names = names
        width = sum(1 if callable(part) else part[2] - part[1] for part in parts)
        if width != len(names):
            raise ValueError(f"recorder: {len(names)} names for {width} recorded values")
        self._write = _row_writer(parts)
        self._dtype = np.dtype([("time", np.float64)] + [(n, np.float64) for n in names])
        self._width = len(names) + 1
        #: with ``stream_to``, the rows go to a :class:`ResultWriter` a chunk at a time
        self.writer = None if stream_to is None else ResultWriter(stream_to, names)
        if self.writer is not None:
            capacity = min(capacity, self.writer.chunk_rows)
        self._allocate(max(int(capacity), 1))
        self._n = 0

    def _allocate(self, capacity: int) -> None:
        self._result = np.empty(capacity, dtype=self._dtype)
        self._capacity = capacity
        # a flat float view: item assignment on a memoryview is the cheapest way in
        self._flat = memoryview(self._result.view(np.float64))

    def record(self, t: float) -> None:
        """Record the probed values at time ``t`` [s] as the next row."""
        n = self._n
        if n == self._capacity:  # streaming: a full chunk; else the clock's estimate was short
            if self.writer is not None:
                self.writer.write(self._result.view(np.float64).reshape(n, self._width))
                n = self._n = 0
            else:
                old = self._result
                self._allocate(2 * len(old))
                self._result[: len(old)] = old
        self._write(self._flat, 8 * n * self._width, t)
        self._n = n + 1

    def result(self):
        """The recorded rows; streaming: the rest written, the file closed, its Path."""
        if self.writer is not None:
            if not self.writer.closed:
                block = self._result.view(np.float64).reshape(-1, self._width)[: self._n]
                self._n = 0
                self.writer.close(block)
            return self.writer.path
        if self._n == len(self._result):
            return self._result
        return self._result[: self._n].copy()


def _row_writer(parts: list):
    """``write(buffer, offset, t)``: t and the values of ``parts`` (see :class:`Recorder`) as
    float64 at byte ``offset`` of ``buffer``, in one ``struct`` call."""
    env = {"pack": struct.Struct(f"={1 + sum(1 if callable(p) else p[2] - p[1] for p in parts)}d")
           .pack_into}
    values = []
    for k, part in enumerate(parts):
        env[f"p{k}"] = part if callable(part) else part[0]
        values.append(f"p{k}()" if callable(part) else f"*p{k}[{part[1]}:{part[2]}]")
    source = f"def write(buffer, offset, t):\n    pack(buffer, offset, t, {', '.join(values)})\n"
    exec(compile(source, "<recorder row>", "exec"), env)
    return env["write"]


def write_csv(result: np.ndarray, path) -> Path:
    """Write a result to CSV: a header of field names, then one row per output point."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerow(result.dtype.names)
        columns = [np.asarray(result[n], dtype=float) for n in result.dtype.names]
        for start in range(0, len(result), 4096):
            _write_csv_rows(fh, np.column_stack([c[start:start + 4096] for c in columns]))
    return path


def _write_csv_rows(fh, block: np.ndarray) -> None:
    """The rows csv.writer would write (repr of each float: exact; its \\r\\n line ends),
    joined in bulk: numbers need no quoting."""
    fh.write("".join(",".join(map(repr, r)) + "\r\n" for r in block.tolist()))


#: the formats a result can be streamed to, by file suffix
STREAM_FORMATS = {".npy": "NumPy .npy (binary, exact; np.load(path, mmap_mode='r'))",
                  ".csv": "CSV (write_csv's format; repr of each float, exact)"}


def check_stream_path(path) -> Path:
    """``path`` as a Path a result can be streamed to, checked before any run: a known suffix
    (:data:`STREAM_FORMATS`), not a folder, in a folder that exists (or can be made) and can
    be written. ValueError naming the path and what is wrong."""
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise ValueError(f"stream_to must be a file path, got {path!r}")
    path = Path(path)
    if path.suffix.lower() not in STREAM_FORMATS:
        raise ValueError(f"stream_to {str(path)!r}: unknown format {path.suffix or '(none)'!r}; "
                         f"use " + ", ".join(f"{k} ({v})" for k, v in STREAM_FORMATS.items()))
    if path.is_dir():
        raise ValueError(f"stream_to {str(path)!r} is a folder, not a file")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent  # the nearest existing ancestor: the one that must be writable
    if not folder.is_dir():
        raise ValueError(f"stream_to {str(path)!r}: {str(folder)!r} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"stream_to {str(path)!r}: cannot write there (permission denied)")
    return path


class ResultWriter:
    """A result written to a file a chunk of rows at a time, so that memory stays bounded
    whatever the run's length: ``.npy`` (a structured array of float64 fields, the header's
    row count rewritten after every chunk, so the file is a valid array of the rows written
    so far at any moment) or ``.csv`` (the format of :func:`write_csv`). Fields: 'time', then
    ``names``."""

    #: rows per chunk: about 4 MB
    CHUNK_BYTES = 1 << 22

    def __init__(self, path, names: list[str]):
        self.path = check_stream_path(path)
        self.dtype = np.dtype([("time", np.float64)] + [(n, np.float64) for n in names])
        self.chunk_rows = max(1, self.CHUNK_BYTES // self.dtype.itemsize)
        self.rows = 0
        self.last_time = None
        self.closed = False
        self.npy = self.path.suffix.lower() == ".npy"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("wb")
        if self.npy:
            self._header_size = len(self._npy_header(0, None))
            self._fh.write(self._npy_header(0, self._header_size))
        else:
            self._fh.write((",".join(self.dtype.names) + "\r\n").encode())
        self._fh.flush()

    def _npy_header(self, n: int, size) -> bytes:
        """The .npy header of ``n`` rows, padded to ``size`` bytes (None: room for any n)."""
        text = "{'descr': %r, 'fortran_order': False, 'shape': (%d,), }" % (
            np.lib.format.dtype_to_descr(self.dtype), n)
        if size is None:
            text += " " * 21  # the widest row count
            prefix = 10 if len(text) < 65000 else 12
            size = -(-(prefix + len(text) + 1) // 64) * 64
        prefix = 10 if size - 10 < 65536 else 12
        body = text.ljust(size - prefix - 1).encode("latin1") + b"\n"
        version = b"\x01\x00" + (size - 10).to_bytes(2, "little") if prefix == 10 else \
            b"\x02\x00" + (size - 12).to_bytes(4, "little")
        return b"\x93NUMPY" + version + body

    def write(self, block: np.ndarray) -> None:
        """Append ``block`` (rows x fields, float64) and make the file valid up to it."""
        if self.closed:
            raise ValueError(f"{self.path}: the result writer is closed")
        if not len(block):
            return
        if self.npy:
            self._fh.write(np.ascontiguousarray(block, dtype=np.float64).tobytes())
            self._fh.seek(0)
            self._fh.write(self._npy_header(self.rows + len(block), self._header_size))
            self._fh.seek(0, os.SEEK_END)
        else:
            text = _TextSink()
            _write_csv_rows(text, block)
            self._fh.write("".join(text.parts).encode())
        self._fh.flush()
        self.rows += len(block)
        self.last_time = float(block[-1, 0])

    def close(self, block=None) -> Path:
        """Write ``block`` (the last rows, if any) and close the file; its Path."""
        if not self.closed:
            try:
                if block is not None:
                    self.write(block)
            finally:
                self.closed = True
                self._fh.close()
        return self.path

    def note(self) -> str:
        """What the file holds: for an error message of a run that failed part way."""
        upto = "" if self.last_time is None else f", up to t = {self.last_time:.9g} s"
        return f"the {self.rows} row(s) computed before the failure{upto} are in {self.path}"


class _TextSink:
    def __init__(self):
        self.parts = []

    def write(self, text):
        self.parts.append(text)


def add_stream_note(err: SimulationError, writer: "ResultWriter") -> SimulationError:
    """``err`` with the streamed file's rows named in its message and ``err.result`` the
    file's Path."""
    err.result = writer.close()
    err.args = (f"{err.args[0] if err.args else err}; {writer.note()}",) + tuple(err.args[1:])
    return err


def iter_result_chunks(path, rows: int = 65536):
    """A result file (.npy or .csv) as structured arrays of at most ``rows`` rows each, read
    a chunk at a time (no memory map: memory stays bounded by one chunk)."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        with path.open("rb") as fh:
            version = np.lib.format.read_magic(fh)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                np.lib.format.read_array_header_2_0
            shape, _, dtype = read(fh, max_header_size=1 << 20)
            left = shape[0]
            while left > 0:
                chunk = np.fromfile(fh, dtype=dtype, count=min(rows, left))
                if not len(chunk):
                    raise ValueError(f"{path}: {left} row(s) missing (a truncated file)")
                left -= len(chunk)
                yield chunk
        return
    with path.open() as fh:
        reader = csv.reader(fh)
        dtype = np.dtype([(n, np.float64) for n in next(reader)])
        block = []
        for row in reader:
            block.append(tuple(float(v) for v in row))
            if len(block) == rows:
                yield np.array(block, dtype=dtype)
                block = []
        if block:
            yield np.array(block, dtype=dtype)


def result_extent(path) -> tuple[int, tuple, Optional[float]]:
    """(rows, field names, last time [s] or None) of a result file, read a chunk at a time."""
    rows, names, last = 0, (), None
    for chunk in iter_result_chunks(path):
        rows, names, last = rows + len(chunk), chunk.dtype.names, float(chunk["time"][-1])
    if not names:  # no rows: the names from the header alone
        names = read_result(path, mmap=True).dtype.names if Path(path).suffix.lower() == \
            ".npy" else tuple(Path(path).open().readline().strip().split(","))
    return rows, names, last


def read_result(path, mmap: bool = False) -> np.ndarray:
    """A result file (.npy or .csv, e.g. streamed with ``simulate(stream_to=...)``) as the
    structured array ``simulate`` returns; ``mmap``: a .npy file memory-mapped, read-only."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        return np.load(path, mmap_mode="r" if mmap else None, max_header_size=1 << 20)
    return read_csv(path)


def read_csv(path) -> np.ndarray:
    """Read a CSV written by write_csv back into a structured array."""
    with Path(path).open() as fh:
        reader = csv.reader(fh)
        names = next(reader)
        rows = [tuple(float(v) for v in row) for row in reader]
    return np.array(rows, dtype=[(n, np.float64) for n in names])


def plot_result(result: np.ndarray, names=None, path=None, title=None):
    """Plot recorded variables against time, one axis per variable; save if ``path`` given."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    names = list(names or result.dtype.names[1:])
    fig, axes = plt.subplots(len(names), 1, sharex=True, figsize=(8, 1.8 * len(names) + 0.6),
                             squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        ax.plot(result["time"], result[name])
        ax.set_ylabel(name, rotation=0, ha="right", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig
