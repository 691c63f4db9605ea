"""Figures of the duct-cleaning run in the style of the paper's Figure 8, and the load sweep."""
from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from .metrics import metric_names

log = logging.getLogger(__name__)

#: the paper's claim: position errors within about 4 mm
CLAIM_MM = 4.0


def prepare() -> None:
    """Import what :func:`figure8` draws with (matplotlib's Figure and Agg canvas, about 0.4 s):
    what a process that will draw it can do before its data exist (cosim.forked)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401


def _figure(figsize, dpi=None):
    """A matplotlib Figure on its own Agg canvas: no pyplot (its import and figure manager)
    and no display needed; freed with its last reference. ``dpi`` None: rcParams'."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


# figure8's text is plain, no mathtext (building its parser alone costs a warm run about
# 0.07 s): symbols as 'z_d', 'τ_R', decades in Unicode superscripts (decade_label)

#: titles at the top of their axes as given, not moved above decorations found by measuring
#: every tick label (which none of these axes has above it); legends where "best" put them,
#: given, not searched over every plotted point
_STYLE = {"axes.titley": 1.0}


#: points per plotted line: a longer signal is drawn as its min/max envelope over as many
#: buckets (every peak kept, at a fraction of the drawing time; the figure is ~500 px wide)
PLOT_POINTS = 2000


def envelope(t: np.ndarray, y: np.ndarray, n: int = PLOT_POINTS):
    """(t, y) thinned for drawing: per bucket of consecutive samples its minimum and its
    maximum, in time order, so the drawn line covers the same range at every pixel column
    (the peaks a reader looks for stay); signals of at most 2n samples are returned whole."""
    t, y = np.asarray(t), np.asarray(y)
    if len(y) <= 2 * n or not np.isfinite(y).all():
        return t, y
    size = len(y) // n
    m = size * n
    yb, tb = y[:m].reshape(n, size), t[:m].reshape(n, size)
    rows = np.arange(n)
    lo, hi = yb.argmin(axis=1), yb.argmax(axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


#: the signals figure8 draws as envelopes or reads an extreme of (the rest are smooth)
DRAWN = ("platform.heading", "tracker.error[1]", "tracker.error[2]", "motor.tau[1]",
         "motor.tau[2]", "platform.tip_margin") + tuple(
    f"platform.{s}[{i}]" for s in ("F_lateral", "traction_use", "N_required")
    for i in range(1, 5))


class FigureRows:
    """The rows :func:`figure8` draws of a result too long to hold, taken a chunk at a time
    (``add``): per bucket of consecutive rows (``rows_total`` / ``buckets`` each), its first
    row and the rows where a :data:`DRAWN` signal has its minimum or its maximum. The drawn
    envelopes keep every peak and every extreme figure8 prints; memory: at most
    2 len(DRAWN) + 1 rows per bucket, whatever the run's length."""

    def __init__(self, rows_total: int, buckets: int = PLOT_POINTS):
        self.size = max(1, int(rows_total) // max(1, int(buckets)))
        self.kept: list = []
        self.pending = None

    def add(self, rows: np.ndarray) -> None:
        """Take the next rows (a structured array, in time order)."""
        data = rows if self.pending is None else np.concatenate([self.pending, rows])
        whole = len(data) - len(data) % self.size
        if whole:
            self.kept.append(self._extremes(data[:whole]))
        self.pending = data[whole:].copy()  # a copy: the chunk itself is let go

    def _extremes(self, data: np.ndarray) -> np.ndarray:
        n = len(data) // self.size
        base = np.arange(n) * self.size
        keep = [base]
        for name in DRAWN:
            if name in (data.dtype.names or ()):
                y = data[name].reshape(n, self.size)
                if np.isfinite(y).all():
                    keep += [base + y.argmin(axis=1), base + y.argmax(axis=1)]
                else:  # a non-finite value: that signal's rows whole, as envelope() draws it
                    keep.append(np.arange(len(data)))
        return data[np.unique(np.concatenate(keep))]

    def result(self) -> np.ndarray:
        """The rows kept so far, in time order (the last, partial bucket whole)."""
        parts = self.kept + ([self.pending] if self.pending is not None else [])
        if not parts:
            raise ValueError("FigureRows: no rows were added")
        return np.concatenate(parts)


def solver_label(summary: dict) -> str:
    """The solver of a run as its summary gives it: 'RK4', 'DOPRI5 (rtol 1e-06, atol 1e-09)',
    with ', steps landing on time and state events' if they did."""
    solver = summary.get("solver") or {"method": "rk4"}
    text = solver.get("method", "?").upper() + ("" if solver.get("method") == "rk4" else
                                                f" (rtol {solver.get('rtol', float('nan')):g}, "
                                                f"atol {solver.get('atol', float('nan')):g})")
    return text + (", steps landing on time and state events" if summary.get("events") == "land" else "")


def _title(summary: dict) -> str:
    return (f"duct cleaning: preset '{summary.get('preset', '?')}', engine "
            f"{summary.get('engine', '?')}, {solver_label(summary)}, "
            f"step {1e3 * summary.get('step_s', float('nan')):g} ms,"
            f" F_s = {summary.get('F_s_N', float('nan')):g} N, tracker: "
            f"{summary.get('tracker', '?')}")


def figure8(result: np.ndarray, path, tau_limit: float, transient: float = 10.0,
            summary: dict | None = None, in_two: bool = True) -> Path:
    """Write :func:`build_figure8`'s figure to ``path`` (PNG, 1200 x 1300 px); returns the
    path. ``in_two``: its upper and lower halves drawn by two processes at once
    (:func:`draw_in_two`, the same file); False, or a path not ending in .png: drawn whole
    here (matplotlib's savefig, the format from the suffix)."""
    import matplotlib
    from matplotlib.image import imsave
    path = Path(path)
    compress = {"compress_level": 1}  # zlib's fastest level
    with matplotlib.rc_context(_STYLE):
        fig = build_figure8(result, tau_limit, transient, summary)
        if not in_two or path.suffix.lower() != ".png":  # another format: savefig's
            fig.savefig(path, dpi=DPI, **({"pil_kwargs": compress}
                                          if path.suffix.lower() == ".png" else {}))
            return path
        pixels = draw_in_two(fig, *lower_half(fig))
    # as savefig writes it: the same pixels, metadata and file
    imsave(path, pixels, format="png", origin="upper", dpi=DPI, pil_kwargs=compress)
    return path


#: figure8's size [in] and resolution [px/in]: 1200 x 1300 px
FIGSIZE, DPI = (12, 13), 100


def build_figure8(result: np.ndarray, tau_limit: float, transient: float = 10.0,
                  summary: dict | None = None):
    """The figure (a matplotlib Figure on an Agg canvas, not drawn yet): path against
    reference; X/Y tracking errors [mm] with the paper's 4 mm band, the start-up window
    (before ``transient`` [s], not judged) shaded and a zoom of the steady error; side torques
    with the wheel-side limit [N.m]; lateral wheel forces [N]; the feasibility monitors
    (traction use per wheel, tip margin). ``summary`` (the main job's) names the run in the
    title, puts its status and reasons on the figure when not ok, and gives the printed
    extremes (the steady errors' maxima, the lowest tip margin: of every step, which the
    drawn output points may miss); without it they are the drawn points'."""
    import matplotlib
    with matplotlib.rc_context(_STYLE):
        return _figure8(result, tau_limit, transient, summary or {})


def _figure8(result, tau_limit, transient, summary):
    t = result["time"]
    fig = _figure(FIGSIZE, DPI)
    ax = fig.subplots(4, 2)
    a = ax[0, 0]
    every = max(1, len(t) // (2 * PLOT_POINTS))  # smooth paths: every k-th point is exact
    a.plot(result["reference.zd[1]"][::every], result["reference.zd[2]"][::every], "k--", lw=1,
           label="reference z_d")
    a.plot(result["platform.z[1]"][::every], result["platform.z[2]"][::every], "C0", lw=1.2,
           label="tracked point z")
    a.set_xlabel("X [m]"), a.set_ylabel("Y [m]"), a.set_title("(a) path")
    a.legend(loc="upper left")
    a.axis("equal")
    a = ax[0, 1]
    a.plot(*envelope(t, np.degrees(result["platform.heading"])), "C0")
    a.set_ylabel("heading [deg]"), a.set_title("(b) heading")
    steady = t >= transient - 1e-9
    for k, (a, label) in enumerate([(ax[1, 0], "X"), (ax[1, 1], "Y")], start=1):
        e = 1e3 * result[f"tracker.error[{k}]"]
        a.axvspan(t[0], transient, color="0.9", label=f"start-up, not judged (< {transient:g} s)")
        a.axhspan(-CLAIM_MM, CLAIM_MM, color="C2", alpha=0.12, label="paper's claim: 4 mm")
        a.plot(*envelope(t, e), "C3", lw=0.8)
        peak = np.abs(e).max() if len(e) else CLAIM_MM
        a.set_ylim(-1.1 * max(peak, CLAIM_MM), 1.1 * max(peak, CLAIM_MM))
        a.set_ylabel(f"{label} error [mm]"), a.set_title(f"({'cd'[k - 1]}) {label} position error")
        if steady.any() and len(e):
            zoom = a.inset_axes([0.42, 0.56, 0.55, 0.36])
            zoom.plot(*envelope(t[steady], e[steady]), "C3", lw=0.6)
            # the summary's maximum is of every step; the drawn points may miss its sample
            worst = summary.get(metric_names(transient)[k - 1], np.abs(e[steady]).max())
            zoom.text(0.02, 0.95, f"after {transient:g} s: max {worst:.3g} mm",
                      transform=zoom.transAxes, fontsize=7, va="top")
            zoom.tick_params(labelsize=6)
            zoom.grid(True, alpha=0.3)
        a.legend(fontsize=7, loc="lower left")
    a = ax[2, 0]
    a.plot(*envelope(t, result["motor.tau[1]"]), "C0", lw=0.8, label="τ_R")
    a.plot(*envelope(t, result["motor.tau[2]"]), "C1", lw=0.8, label="τ_L")
    for sign in (1, -1):
        a.axhline(sign * tau_limit, color="k", ls=":", lw=1)
    a.set_ylabel("wheel torque [N m]"), a.set_title("(e) side torques, dotted: limit")
    a.legend(loc="lower left")
    a = ax[2, 1]
    wheels = ("FL", "FR", "RR", "RL")
    for i, name in enumerate(wheels, start=1):
        a.plot(*envelope(t, result[f"platform.F_lateral[{i}]"]), lw=0.6, label=name)
    a.set_ylabel("lateral force [N]"), a.set_title("(f) lateral wheel forces")
    a.legend(ncol=4, loc="upper right")
    a = ax[3, 0]
    for i, name in enumerate(wheels, start=1):
        a.plot(*envelope(t, result[f"platform.traction_use[{i}]"]), lw=0.6, label=name)
    a.axhline(1.0, color="C3", ls="--", lw=1, label="friction limit (slip above)")
    a.set_yscale("log")
    # decades as plain text, no minor ticks: matplotlib's 10^k labels are mathtext, and the
    # log axis's minor ticks were a quarter of the figure's ticks (issue 19: the figure's cost)
    a.minorticks_off()
    a.yaxis.set_major_formatter(decade_label)
    a.set_ylabel("traction use [1]"), a.set_title("(g) contact force / friction, per wheel")
    a.legend(ncol=3, fontsize=7, loc="upper right")
    a = ax[3, 1]
    for i, name in enumerate(wheels, start=1):
        a.plot(*envelope(t, result[f"platform.N_required[{i}]"]), lw=0.6, label=f"N {name}")
    a.axhline(0.0, color="C3", ls="--", lw=1, label="lift-off")
    a.set_ylabel("required normal load [N]")
    lowest = summary.get("min_tip_margin", result["platform.tip_margin"].min())  # every step
    a.set_title(f"(h) normal loads; lowest tip margin {lowest:.2f} (0: tips over)")
    a.legend(ncol=3, fontsize=7, loc="upper right")
    for a in ax[1:, :].ravel():
        a.set_xlabel("time [s]")
    for a in ax.ravel():
        a.grid(True, alpha=0.3)
    fig.suptitle(_title(summary) if summary else "duct cleaning")
    status = summary.get("status", "ok")
    if status != "ok":
        text = f"status: {status.upper()}\n" + "\n".join(f"- {r}" for r in summary.get("reasons", []))
        fig.text(0.5, 0.955, _wrap(text), ha="center", va="top", fontsize=8, color="C3",
                 bbox=dict(facecolor="white", edgecolor="C3", alpha=0.9))
    # fixed margins: tight_layout would lay every tick label out once more (a second draw)
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.04,
                        top=0.87 if status != "ok" else 0.94, hspace=0.42, wspace=0.2)
    for a in [*ax.ravel(), *(c for a in ax.ravel() for c in a.child_axes)]:
        for axis in (a.xaxis, a.yaxis):
            if axis.get_scale() == "linear":
                axis.set_major_locator(_in_view_locator())
    return fig


def lower_half(fig):
    """(the subplots in the lower half of the rows of ``fig``'s grid, the pixel row [from the
    top] midway between the halves' axes)."""
    grid = [a for a in fig.axes if a.get_subplotspec() is not None]
    rows = grid[0].get_subplotspec().get_gridspec().nrows
    lower = [a for a in grid if a.get_subplotspec().rowspan.start >= rows // 2]
    upper = [a for a in grid if a.get_subplotspec().rowspan.stop <= rows // 2]
    y = 0.5 * (min(a.get_position().y0 for a in upper) + max(a.get_position().y1 for a in lower))
    return lower, int(round((1.0 - y) * fig.bbox.height))


def draw_in_two(fig, lower, row: int) -> np.ndarray:
    """``fig``'s pixels (RGBA, rows from the top), drawn by two processes at once where
    forking is safe (:mod:`cosim.forked`; figure8's draw is most of a warm run's time): a
    child forked now draws the figure without its other artists, this process without
    ``lower``; the rows above ``row`` are this process's, the rest the child's. Where each
    leaves the other's rows blank (checked: the figure's background only) that is the whole
    figure's drawing, pixel for pixel; otherwise (or not forked, or the child failed) the
    figure is drawn here, whole. Not seen by the check: an artist of one half painting the
    background's colour over the other's (an opaque white box across ``row``); figure8 has
    none, and tests/test_report.py compares its file with the one-process file."""
    from cosim.forked import ForkedCall, fork_is_safe
    if not fork_is_safe():
        return _drawn_without(fig, ())
    blank = _background(fig)
    upper = [a for a in fig.get_children() if a is not fig.patch and all(a is not b for b in lower)]

    def lower_rows():
        pixels = _drawn_without(fig, upper)
        return pixels[row:].copy() if (pixels[:row] == blank).all() else None

    half = ForkedCall.now("the lower half of a figure", lower_rows)
    try:
        pixels = _drawn_without(fig, lower)
    except BaseException:
        half.close()  # waits for the child (its failure logged); this error is the one raised
        raise
    try:
        below = half.result()
    except Exception as err:  # the child failed or died: the figure drawn here, whole
        log.warning("%s; drawn whole here", str(err).splitlines()[0])
        return _drawn_without(fig, ())
    if below is None or not (pixels[row:] == blank).all():
        log.info("the figure's halves overlap at pixel row %d: drawn whole", row)
        return _drawn_without(fig, ())
    pixels[row:] = below
    return pixels


def _drawn_without(fig, hidden) -> np.ndarray:
    """``fig`` drawn on its canvas with the artists ``hidden`` left out: a copy of its
    pixels."""
    shown = [a.get_visible() for a in hidden]
    for a in hidden:
        a.set_visible(False)
    try:
        fig.canvas.draw()
        return np.array(fig.canvas.buffer_rgba())
    finally:
        for a, visible in zip(hidden, shown):
            a.set_visible(visible)


def _background(fig) -> np.ndarray:
    """The RGBA pixel of ``fig``'s background, as Agg draws it."""
    from matplotlib.colors import to_rgba
    return np.round(255 * np.array(to_rgba(fig.get_facecolor()))).astype(np.uint8)


def _in_view_locator():
    """matplotlib's default tick locator, without the ticks outside the view it adds at
    each end (made, laid out and never drawn: a tick costs about 2 ms to draw the figure)."""
    from matplotlib.ticker import AutoLocator

    class InView(AutoLocator):
        def tick_values(self, vmin, vmax):
            ticks = super().tick_values(vmin, vmax)
            low, high = min(vmin, vmax), max(vmin, vmax)
            slack = 1e-10 * (high - low)  # a tick at the view's very end is in it
            return ticks[(ticks >= low - slack) & (ticks <= high + slack)]

    return InView()


_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076"
                                            "\u2077\u2078\u2079")


def decade_label(value: float, pos=None) -> str:
    """A log axis's tick label: '10⁻³' at a power of ten, '' elsewhere (plain text with
    Unicode superscripts: no mathtext to lay out)."""
    k = math.log10(value) if value > 0 and math.isfinite(value) else math.nan
    if not (math.isfinite(k) and abs(k - round(k)) < 1e-9):
        return ""
    return "10" + str(round(k)).translate(_SUPERSCRIPT)


def _wrap(text: str, width: int = 140) -> str:
    import textwrap
    return "\n".join(textwrap.fill(line, width, subsequent_indent="  ")
                     for line in text.splitlines())


def load_sweep_figure(forces, errors_known, errors_unknown, status_known, status_unknown, path,
                      title="") -> Path:
    """Max tracking error after the transient [mm] against brush force [N], for the tracker
    that knows the load and the one that does not; runs whose status is not 'ok' ringed and
    labelled, failed runs (None) left out."""
    fig = _figure((7.5, 4.8))
    a = fig.subplots()
    for errors, statuses, style, label in (
            (errors_known, status_known, "o-", "tracker knows the load (paper)"),
            (errors_unknown, status_unknown, "s-", "tracker ignores the load")):
        y = np.array([np.nan if e is None else e for e in errors], dtype=float)
        line, = a.plot(forces, y, style, label=label)
        odd = [(f, v, s) for f, v, s in zip(forces, y, statuses) if s != "ok" and np.isfinite(v)]
        for f, v, s in odd:
            a.scatter([f], [v], s=90, facecolors="none", edgecolors="C3", zorder=3)
            a.annotate(s.replace("_", " "), (f, v), textcoords="offset points", xytext=(4, 6),
                       fontsize=6, color="C3")
    a.axhline(CLAIM_MM, color="k", ls=":", lw=1, label="paper's claim: 4 mm")
    a.set_xlabel("brush force $F_s$ [N]"), a.set_ylabel("max |error| after transient [mm]")
    a.set_yscale("log"), a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=8, title="ringed: not ok", title_fontsize=7)
    if title:
        a.set_title(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path
