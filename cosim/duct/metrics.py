"""Summary metrics of a tracking run: the numbers the paper's claims are judged by, and whether
the run stayed inside the model's domain.

One function, :func:`summarize`, used by the main job and by every sweep, so a metric means the
same thing wherever it is printed. Its keys carry their unit and, for the tracking errors, the
window they cover (``max_error_x_mm_after_10s``); docs/model.md explains each.

Status of a run, most severe first (docs/model.md, "Feasibility"):

* ``stalled``: after the start-up the tracked point covered less than half of the path the
  reference covered;
* ``lost_control``: the heading left the path's direction by more than 90 deg, or the platform
  drove backwards;
* ``infeasible``: the model left its own assumptions: a wheel's contact force exceeded friction
  (traction use > 1: it would slip), a wheel lifted off (required normal load <= 0), or the
  platform would tip over a side (tip margin <= 0);
* ``ok``: none of these.

``reasons`` says which, with the numbers. A failed simulation is ``failed`` (set by the caller).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from .presets import PRESETS, TRANSIENT

#: the signals summarize reads (:data:`cosim.duct.scenarios.RECORD` records them all)
SIGNALS = dict(error="tracker.error", torque="motor.tau", command="tracker.tau_cmd",
               at_limit="motor.at_limit", traction="platform.traction_use",
               load="platform.N_required", tip="platform.tip_margin", velocity="platform.v_body",
               heading="platform.heading", z="platform.z", zd="reference.zd",
               zd_dot="reference.zd_dot")
#: statuses, most severe first; ``failed`` is a simulation that raised
STATUSES = ("failed", "stalled", "lost_control", "infeasible", "ok")
#: thresholds of the status (docs/model.md)
STALL_PROGRESS = 0.5        # share of the reference path the tracked point must cover
LOST_HEADING_DEG = 90.0     # heading deviation from the path's direction [deg]


def metric_names(transient: float = TRANSIENT) -> list[str]:
    """Keys of :func:`summarize` (numbers), in table order; the error window is in the name."""
    after = f"after_{transient:g}s".replace(".", "p")
    return [f"max_error_x_mm_{after}", f"max_error_y_mm_{after}", "peak_error_mm",
            "peak_torque_Nm", "peak_torque_command_Nm", "time_at_limit_percent",
            "max_traction_use", "min_normal_load_N", "min_tip_margin", "backward_percent",
            "max_heading_deviation_deg", "path_progress_percent"]


#: units of the metrics (for tables and axes), by key prefix
UNITS = {"max_error": "mm", "peak_error": "mm", "peak_torque": "N.m", "time_at_limit": "%",
         "max_traction_use": "1", "min_normal_load": "N", "min_tip_margin": "1",
         "backward": "%", "max_heading": "deg", "path_progress": "%"}


def unit_of(metric: str) -> str:
    """Unit of a metric key of :func:`summarize` ('' if unknown)."""
    return next((u for prefix, u in UNITS.items() if metric.startswith(prefix)), "")


def wheel_torque_limit(preset: str) -> float:
    """Wheel-side torque limit of a preset [N.m]: gear ratio times the motor limit."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    return PRESETS[preset]["gear_ratio"] * PRESETS[preset]["tau_max"]


def summarize(result: np.ndarray, transient: float = TRANSIENT,
              tau_limit: float | None = None, **signals) -> dict:
    """Summary of one run (a structured array from ``System.simulate``), with its status.

    Numbers (:func:`metric_names`):

    * ``max_error_{x,y}_mm_after_<T>s`` [mm]: max ``|z_d - z|`` per axis over the output points at
      ``time >= transient`` [s] (the paper judges steady tracking; the start-up is excluded);
      ``peak_error_mm``: the same over the whole run, both axes;
    * ``peak_torque_Nm`` [N.m]: max applied wheel torque, both sides, whole run;
      ``peak_torque_command_Nm``: max commanded torque (above the limit: the limit was hit);
    * ``time_at_limit_percent`` [%]: share of output points at which either side is at the
      limit: ``|torque| >= tau_limit`` [N.m, wheel side] if given, else the motor's own
      ``at_limit`` flags. Output points are equally spaced, so it is a share of time, resolved
      to the output interval (record every step for short saturation episodes);
    * feasibility, whole run: ``max_traction_use``, ``min_normal_load_N`` (before the
      zero-traction rule), ``min_tip_margin``, ``backward_percent`` (time with p1 < 0),
      ``max_heading_deviation_deg`` (from the reference's direction of travel),
      ``path_progress_percent`` (the tracked point's path length over the reference's, over
      the error window: after the start-up the platform must keep up).

    Plus ``status`` and ``reasons`` (module docstring). ``signals`` overrides the recorded
    names of :data:`SIGNALS` (e.g. ``error='loop.e'``). A result too long to hold: feed it a
    chunk at a time to :class:`StreamingSummary` (the same numbers, bit for bit).
    """
    stream = StreamingSummary(transient, tau_limit, **signals)
    stream.add(result)
    return stream.summary()


class StreamingSummary:
    """:func:`summarize` of a result fed as consecutive chunks of rows (``add``), e.g. read
    from a streamed file: memory is one chunk, whatever the run's length. Every number is a
    maximum, a minimum, a count or a sum of path segments; the sums are taken over blocks of
    :data:`SUM_BLOCK` segments at fixed positions, so the summary is the same bit for bit
    however the rows are split (and that of :func:`summarize`, which feeds one chunk)."""

    #: path segments per partial sum (a run of up to this many output points sums as one array)
    SUM_BLOCK = 1 << 16

    def __init__(self, transient: float = TRANSIENT, tau_limit: float | None = None,
                 **signals):
        unknown = set(signals) - set(SIGNALS)
        if unknown:
            raise TypeError(f"summarize: unknown signal keyword(s) {', '.join(sorted(unknown))}; "
                            f"known: {', '.join(SIGNALS)}")
        if not (isinstance(transient, (int, float)) and math.isfinite(transient)):
            raise ValueError(f"summarize: transient must be a number of seconds, got {transient!r}")
        if tau_limit is not None and not (isinstance(tau_limit, (int, float)) and tau_limit > 0
                                          and math.isfinite(tau_limit)):
            raise ValueError(f"summarize: tau_limit must be a positive number [N.m], "
                             f"got {tau_limit!r}")
        self.transient, self.tau_limit = transient, tau_limit
        self.names = {**SIGNALS, **signals}
        self.col = None  # the field names per signal, from the first chunk
        self.fields = None  # the first chunk's fields: every chunk has them
        self.rows = self.rows_after = self.limited = self.backward = 0
        self.last_time = None
        self.extremes: dict = {}
        self.previous_after = None  # (z, zd) of the last row after the transient
        self.lengths = {"z": _BlockSum(self.SUM_BLOCK), "zd": _BlockSum(self.SUM_BLOCK)}

    def _columns(self, result) -> dict:
        fields = result.dtype.names or ()
        if "time" not in fields:
            raise ValueError("summarize: the result has no 'time' field (not a simulation "
                             "result?)")
        col = {key: _elements(result, name) for key, name in self.names.items()
               if key != "at_limit" or self.tau_limit is None}
        if len(col["error"]) != 2:
            raise ValueError(f"summarize: expected 2 elements of {self.names['error']!r} (x, y), "
                             f"found {len(col['error'])}")
        return col

    def _extreme(self, key: str, value, largest: bool = True) -> None:
        if value is None:
            return
        old = self.extremes.get(key)
        self.extremes[key] = value if old is None else (max(old, value) if largest
                                                        else min(old, value))

    def add(self, result: np.ndarray) -> None:
        """Take the next rows (a structured array of the run's fields, in time order)."""
        if self.col is None:
            self.col = self._columns(result)
            self.fields = tuple(result.dtype.names)
        elif tuple(result.dtype.names or ()) != self.fields:
            raise ValueError("summarize: a chunk with other fields than the first")
        time = result["time"]
        if len(time) == 0:
            return
        transient = self.transient
        after = time >= transient - 1e-9 * max(1.0, abs(transient))

        def stack(key):
            return np.vstack([result[n] for n in self.col[key]])

        err = np.abs(stack("error"))
        tau = np.abs(stack("torque"))
        if self.tau_limit is None:
            limited = stack("at_limit").max(axis=0) > 0.5
        else:  # the saturated torque equals the limit up to rounding of n * (c / n)
            limited = tau.max(axis=0) >= self.tau_limit * (1 - 1e-9)
        p1 = stack("velocity")[0]
        if after.any():
            self._extreme("error_x", err[0][after].max())
            self._extreme("error_y", err[1][after].max())
            z, zd = stack("z")[:, after], stack("zd")[:, after]
            if self.previous_after is not None:  # the segment across the chunks' boundary
                z = np.hstack([self.previous_after[0], z])
                zd = np.hstack([self.previous_after[1], zd])
            self.lengths["z"].add(np.hypot(*np.diff(z, axis=1)))
            self.lengths["zd"].add(np.hypot(*np.diff(zd, axis=1)))
            self.previous_after = (z[:, -1:], zd[:, -1:])
            self.rows_after += int(after.sum())
        self._extreme("peak_error", err.max())
        self._extreme("peak_torque", tau.max())
        self._extreme("peak_command", np.abs(stack("command")).max())
        self._extreme("traction", stack("traction").max())
        self._extreme("load", stack("load").min(), largest=False)
        self._extreme("tip", stack("tip").min(), largest=False)
        self._extreme("deviation", _heading_deviation(stack("heading")[0], stack("zd_dot"),
                                                      none=None))
        self.limited += int(limited.sum())
        self.backward += int((p1 < 0).sum())
        self.rows += len(time)
        self.last_time = float(time[-1])

    def summary(self) -> dict:
        """The summary of the rows taken so far (:func:`summarize`'s keys and status)."""
        if self.col is None or self.rows == 0:
            raise ValueError("summarize: the result is empty")
        if self.rows_after == 0:
            raise ValueError(f"summarize: the run ends at {self.last_time:g} s, before the "
                             f"transient {self.transient:g} s after which errors are judged; "
                             f"give a shorter transient or simulate longer")
        x = self.extremes
        reference = self.lengths["zd"].total()
        progress = 1.0 if reference < 1e-12 else self.lengths["z"].total() / reference
        share = self.limited / self.rows
        values = [1e3 * x["error_x"], 1e3 * x["error_y"], 1e3 * x["peak_error"],
                  x["peak_torque"], x["peak_command"], 100 * share, x["traction"], x["load"],
                  x["tip"], 100 * (self.backward / self.rows), x.get("deviation", 0.0),
                  100 * progress]
        summary = {k: float(v) for k, v in zip(metric_names(self.transient), values)}
        summary.update(classify(summary, share))
        return summary


class _BlockSum:
    """A sum of values fed in pieces, taken as numpy sums over blocks of ``block`` values at
    fixed positions, added in order: the same bits however the values are split."""

    def __init__(self, block: int):
        self.block, self.pending, self.done = block, [], 0.0
        self.count = 0

    def add(self, values: np.ndarray) -> None:
        self.pending.append(values)
        self.count += len(values)
        if self.count >= self.block:
            values = np.concatenate(self.pending)
            full = len(values) - len(values) % self.block
            for start in range(0, full, self.block):
                self.done += float(values[start:start + self.block].sum())
            self.pending, self.count = [values[full:]], len(values) - full

    def total(self) -> float:
        rest = np.concatenate(self.pending) if self.pending else np.empty(0)
        return self.done + float(rest.sum()) if len(rest) else self.done


def summarizer(transient: float = TRANSIENT, tau_limit: float | None = None):
    """``result -> summarize(result, transient, tau_limit)``, picklable (for sweep workers)."""
    return functools.partial(summarize, transient=transient, tau_limit=tau_limit)


def classify(summary: dict, limit_share: float = 0.0) -> dict:
    """``{'status', 'reasons'}`` of a summary (module docstring), reasons with numbers."""
    reasons = {s: [] for s in STATUSES}
    progress = summary["path_progress_percent"]
    if progress < 100 * STALL_PROGRESS:
        reasons["stalled"].append(
            f"the tracked point covered {progress:.1f} % of the reference path (the wheel "
            f"torque was at its limit {100 * limit_share:.0f} % of the time)")
    if summary["max_heading_deviation_deg"] > LOST_HEADING_DEG:
        reasons["lost_control"].append(
            f"the heading left the path's direction by up to "
            f"{summary['max_heading_deviation_deg']:.0f} deg")
    if summary["backward_percent"] > 0:
        reasons["lost_control"].append(
            f"the platform drove backwards {summary['backward_percent']:.2g} % of the time "
            f"(it stopped: the tracker's law is singular at p1 = 0)")
    if summary["max_traction_use"] > 1:
        use = summary["max_traction_use"]
        reasons["infeasible"].append(
            f"a wheel needed {use:.3g} times the friction it can carry (traction use > 1: it "
            f"would slip)" if summary["min_normal_load_N"] > 0 else
            f"a lifted wheel was still driven (traction use {use:.3g}: it would spin)")
    if summary["min_normal_load_N"] <= 0:
        reasons["infeasible"].append(
            f"a wheel lifted off (required normal load {summary['min_normal_load_N']:.1f} N)")
    if summary["min_tip_margin"] <= 0:
        reasons["infeasible"].append(
            f"the platform would tip over a side (tip margin {summary['min_tip_margin']:.2f})")
    status = next((s for s in STATUSES if reasons[s]), "ok")
    return {"status": status, "reasons": [r for s in STATUSES for r in reasons[s]]}


def _heading_deviation(heading: np.ndarray, zd_dot: np.ndarray, none=0.0):
    """Max ``|heading - direction of the reference's velocity|`` [deg], wrapped to [0, 180];
    ``none`` where the reference never moves."""
    moving = np.hypot(zd_dot[0], zd_dot[1]) > 1e-12
    if not moving.any():
        return none
    path = np.arctan2(zd_dot[1][moving], zd_dot[0][moving])
    diff = np.angle(np.exp(1j * (heading[moving] - path)))
    return float(np.degrees(np.abs(diff)).max())


def _elements(result, port: str) -> list[str]:
    """Field names of a recorded port: 'p' itself or 'p[1]', 'p[2]', ..."""
    names = result.dtype.names
    if port in names:
        return [port]
    found = [n for n in names if n.startswith(port + "[")]
    if not found:
        raise ValueError(f"summarize: {port!r} was not recorded (record "
                         f"cosim.duct.scenarios.RECORD); recorded: "
                         f"{', '.join(names[1:]) or 'nothing'}")
    return sorted(found, key=lambda n: int(n[len(port) + 1:-1]))
