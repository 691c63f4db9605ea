"""Shared helpers: machine description, timing, deviation, tables."""
from __future__ import annotations

import os
import platform
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

#: recorded by every entry of case 1 (the loop): the platform's states (as outputs) and the
#: motor torque (algebraic)
RECORD = ["platform.position", "platform.heading", "platform.v_body", "motor.tau"]


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> str:
    """One line: CPU, cores, Python and the peer libraries' versions."""
    from importlib.metadata import PackageNotFoundError, version
    versions = []
    for dist in ("numpy", "scipy", "sympy", "control", "pathsim", "fmpy", "libcosimpy"):
        try:
            versions.append(f"{dist} {version(dist)}")
        except PackageNotFoundError:  # pragma: no cover - optional peers
            versions.append(f"{dist} missing")
    return (f"{cpu_model()}, nproc {os.cpu_count()}, {platform.system()} {platform.release()}, "
            f"Python {sys.version.split()[0]}; " + ", ".join(versions))


def best_of(fn: Callable, repeat: int = 1):
    """(best wall time [s], result of the last call) over ``repeat`` calls."""
    best, result = float("inf"), None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


@dataclass
class Figure:
    """One measured entry of a case."""

    name: str
    seconds: Optional[float]            # wall time of the measured run (None: not run)
    data: Optional[np.ndarray] = None   # (n_times, n_signals) trajectory for the deviation
    note: str = ""
    extra: dict = field(default_factory=dict)


def deviation(a: np.ndarray, ref: np.ndarray) -> float:
    """Max absolute deviation over every recorded time and signal (same time grid)."""
    if a is None or ref is None:
        return float("nan")
    n = min(len(a), len(ref))
    if n == 0 or a.shape[1:] != ref.shape[1:]:
        return float("nan")
    d = np.abs(a[:n] - ref[:n])
    return float(np.nanmax(d)) if np.isfinite(d).any() else float("nan")


def fmt_time(s: Optional[float]) -> str:
    if s is None:
        return "-"
    if s >= 1:
        return f"{s:.3f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.3f} ms"
    return f"{s * 1e6:.3f} us"


def table(rows: list[list[str]], header: list[str]) -> str:
    cols = list(zip(*([header] + rows)))
    width = [max(len(str(c)) for c in col) for col in cols]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, width)).rstrip()
    return "\n".join([line(header), line(["-" * w for w in width])] + [line(r) for r in rows])


def verdict(ok: Optional[bool]) -> str:
    return "n/a" if ok is None else ("MET" if ok else "MISSED")
