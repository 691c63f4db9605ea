"""The main job's figure: long signals are drawn as their min/max envelope, which keeps every
extreme of every bucket (no peak is lost), in time order; a streamed run's figure is drawn
from the rows holding those extremes, gathered a chunk at a time; drawn by two processes at
once, it is the file one process writes, byte for byte."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.duct.report import (DRAWN, PLOT_POINTS, FigureRows, build_figure8, decade_label,
                               envelope, figure8)

WHEELS = ("FL", "FR", "RR", "RL")
ROOT = Path(__file__).resolve().parents[1]


def test_the_envelope_keeps_each_buckets_extremes_in_time_order():
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 60.0, 60_001)
    y = np.sin(t) + 0.01 * rng.standard_normal(t.size)
    y[12_345], y[40_001], y[-1] = 50.0, -70.0, 3.0  # one-sample spikes, and the last sample
    n = 500
    tt, yy = envelope(t, y, n)
    assert len(tt) < len(t) // 50
    assert np.all(np.diff(tt) >= 0)  # a line drawn through it goes forward in time
    assert yy.max() == 50.0 and yy.min() == -70.0 and (tt[-1], yy[-1]) == (60.0, 3.0)
    # every bucket of consecutive samples keeps its own minimum and maximum, at their times
    size = len(y) // n
    for k in range(n):
        bucket = slice(k * size, (k + 1) * size)
        inside = (tt >= t[bucket][0]) & (tt <= t[bucket][-1])
        assert yy[inside].max() == y[bucket].max() and yy[inside].min() == y[bucket].min()
    points = set(zip(t.tolist(), y.tolist()))
    assert all(p in points for p in zip(tt.tolist(), yy.tolist()))  # samples, not made up


@pytest.mark.parametrize("y", [np.arange(2 * PLOT_POINTS, dtype=float),
                               np.r_[np.ones(9000), np.nan, np.ones(9000)]])
def test_short_or_non_finite_signals_are_drawn_whole(y):
    t = np.arange(len(y), dtype=float)
    tt, yy = envelope(t, y)
    assert np.array_equal(tt, t) and np.array_equal(yy, y, equal_nan=True)


def test_figure8_draws_a_run_that_is_not_ok(tmp_path):
    names = ["time", "reference.zd[1]", "reference.zd[2]", "platform.z[1]", "platform.z[2]",
             "platform.heading", "tracker.error[1]", "tracker.error[2]", "motor.tau[1]",
             "motor.tau[2]", "platform.tip_margin"] + [
        f"platform.{s}[{i}]" for s in ("F_lateral", "traction_use", "N_required")
        for i in range(1, 5)]
    result = np.zeros(6001, dtype=[(n, float) for n in names])
    result["time"] = np.linspace(0.0, 60.0, 6001)
    result["platform.traction_use[1]"] = 0.1 + np.abs(np.sin(result["time"]))
    for i in (2, 3, 4):
        result[f"platform.traction_use[{i}]"] = 0.2
    result["tracker.error[1]"] = 1e-3 * np.sin(result["time"])
    path = figure8(result, tmp_path / "f.png", 5.0, 10.0, {"status": "stalled",
                                                             "reasons": ["a reason"]})
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_figure_rows_of_a_stream_keep_every_buckets_extremes_in_bounded_memory():
    rng = np.random.default_rng(3)
    n, buckets = 360_001, 1000  # a 1 h run's output points at 10 ms
    names = ["time", "platform.z[1]", *DRAWN]
    rows = np.zeros(n, dtype=[(name, float) for name in names])
    rows["time"] = np.arange(n) * 0.01
    for name in names[1:]:
        rows[name] = np.cumsum(rng.standard_normal(n))
    rows["tracker.error[1]"][123_457] = 1e3  # a one-sample peak
    gathered = FigureRows(n, buckets)
    for start in range(0, n, 65_536):  # the chunks of a streamed file
        gathered.add(rows[start:start + 65_536])
    kept = gathered.result()
    size = n // buckets
    assert len(kept) <= buckets * (2 * len(DRAWN) + 1) + size
    assert np.all(np.diff(kept["time"]) > 0)
    assert kept[-1] == rows[-1] and 1e3 in kept["tracker.error[1]"]
    index = np.rint(kept["time"] / 0.01).astype(int)
    assert np.array_equal(kept, rows[index])  # whole rows of the run, none made up
    for name in DRAWN:  # every bucket's minimum and maximum of every drawn signal
        y = rows[name][: buckets * size].reshape(buckets, size)
        inside = index[index < buckets * size] // size
        values = kept[name][index < buckets * size]
        assert np.array_equal(np.maximum.reduceat(values, np.searchsorted(inside,
                                                                          np.arange(buckets))),
                              y.max(axis=1))
        assert np.array_equal(np.minimum.reduceat(values, np.searchsorted(inside,
                                                                          np.arange(buckets))),
                              y.min(axis=1))


def _run_like(n: int = 6001) -> np.ndarray:
    """Output points of a 60 s run in figure8's fields: smooth signals with a one-sample
    spike (up and down) in every signal drawn as an envelope."""
    names = ["time", "reference.zd[1]", "reference.zd[2]", "platform.z[1]", "platform.z[2]",
             *DRAWN]
    result = np.zeros(n, dtype=[(name, float) for name in names])
    t = result["time"] = np.linspace(0.0, 60.0, n)
    result["reference.zd[1]"] = result["reference.zd[2]"] = 0.05 * t
    result["platform.z[1]"], result["platform.z[2]"] = 0.05 * t + 1e-3, 0.05 * t - 1e-3
    for k, name in enumerate(DRAWN):
        result[name] = (1.0 + 0.1 * k) * np.sin(t + k) + (2.0 if "traction" in name else 0.0)
        result[name][1000 + 37 * k] += 5.0 + k  # single-sample peaks the envelope must keep
        result[name][3000 + 41 * k] -= 0.5 if "traction" in name else 4.0 + k
    result["platform.heading"] = np.radians(45.0) + 0.01 * np.sin(t)
    result["platform.heading"][4321] = np.radians(46.0)
    return result


SUMMARY = {"status": "ok", "reasons": [], "preset": "reproduction", "engine": "compiled",
           "step_s": 1e-3, "F_s_N": 50.0, "tracker": "paper, load known"}


def test_figure8_has_every_panel_curve_label_and_legend():
    result = _run_like()
    fig = build_figure8(result, 5.0, 10.0, SUMMARY)
    panels = fig.axes
    titles = ["(a) path", "(b) heading", "(c) X position error", "(d) Y position error",
              "(e) side torques, dotted: limit", "(f) lateral wheel forces",
              "(g) contact force / friction, per wheel",
              f"(h) normal loads; lowest tip margin {result['platform.tip_margin'].min():.2f} "
              f"(0: tips over)"]
    assert [a.get_title() for a in panels] == titles
    assert [a.get_ylabel() for a in panels] == [
        "Y [m]", "heading [deg]", "X error [mm]", "Y error [mm]", "wheel torque [N m]",
        "lateral force [N]", "traction use [1]", "required normal load [N]"]
    assert [a.get_xlabel() for a in panels] == ["X [m]", ""] + ["time [s]"] * 6
    legends = [[t.get_text() for t in a.get_legend().get_texts()] if a.get_legend() else None
               for a in panels]
    band = ["start-up, not judged (< 10 s)", "paper's claim: 4 mm"]
    assert legends == [["reference z_d", "tracked point z"], None, band, band,
                       ["τ_R", "τ_L"], list(WHEELS),
                       [*WHEELS, "friction limit (slip above)"],
                       [f"N {w}" for w in WHEELS] + ["lift-off"]]
    assert fig.get_suptitle() == ("duct cleaning: preset 'reproduction', engine compiled, RK4, "
                                  "step 1 ms, F_s = 50 N, tracker: paper, load known")
    # each curve covers its signal's whole range: the envelope keeps the planted peaks
    curves = {"platform.heading": (panels[1], 0, np.degrees),
              "tracker.error[1]": (panels[2], 0, lambda y: 1e3 * y),
              "tracker.error[2]": (panels[3], 0, lambda y: 1e3 * y),
              "motor.tau[1]": (panels[4], 0, None), "motor.tau[2]": (panels[4], 1, None)}
    for i, quantity in enumerate(("F_lateral", "traction_use", "N_required"), start=1):
        curves.update({f"platform.{quantity}[{w}]": (panels[4 + i], w - 1, None)
                       for w in range(1, 5)})
    for name, (axes, k, scale) in curves.items():
        drawn = axes.get_lines()[k].get_ydata()
        signal = result[name] if scale is None else scale(result[name])
        assert len(drawn) <= 2 * PLOT_POINTS + 1, name
        assert (drawn.max(), drawn.min()) == (signal.max(), signal.min()), name
    assert len(panels[0].get_lines()) == 2 and len(panels[4].get_lines()) == 4  # + 2 limits
    for axes in panels[2:4]:  # the zoom of the steady error, with its maximum written on it
        (zoom,) = axes.child_axes
        assert len(zoom.get_lines()) == 1 and zoom.texts[0].get_text().startswith(
            "after 10 s: max ")
    fig.canvas.draw()  # the tick labels are made when drawn
    texts = [t.get_text() for t in fig.findobj(lambda artist: hasattr(artist, "get_text"))]
    assert len(texts) > 100 and not any("$" in text for text in texts)  # no mathtext
    for axes in [*panels, *panels[2].child_axes]:  # no tick is made outside the view
        for axis in (axes.xaxis, axes.yaxis):
            if axis.get_scale() == "linear":
                low, high = sorted(axis.get_view_interval())
                ticks = [tick.get_loc() for tick in axis.get_major_ticks()]
                assert len(ticks) >= 2 and all(low <= v <= high for v in ticks), ticks
    log_axis = panels[6].yaxis
    assert log_axis.get_scale() == "log"
    assert len(log_axis.get_minor_locator().tick_values(1e-3, 10.0)) == 0
    assert log_axis.get_major_formatter()(1e-3) == "10\u207b\u00b3"


def test_figure8_prints_the_summarys_extremes_of_every_step():
    # the run's summary is of every step; the output points drawn may miss the sample of an
    # extreme (a 1 ms peak between 10 ms points): the figure prints the summary's numbers
    from cosim.duct.metrics import metric_names
    result = _run_like()
    ex, ey = metric_names(10.0)[:2]
    summary = dict(SUMMARY, **{ex: 12.3456, ey: 0.0789, "min_tip_margin": 0.0123})
    panels = build_figure8(result, 5.0, 10.0, summary).axes
    assert [a.child_axes[0].texts[0].get_text() for a in panels[2:4]] == [
        "after 10 s: max 12.3 mm", "after 10 s: max 0.0789 mm"]
    assert panels[7].get_title() == "(h) normal loads; lowest tip margin 0.01 (0: tips over)"
    # without a summary: the drawn points' own extremes
    panels = build_figure8(result, 5.0, 10.0).axes
    steady = result["time"] >= 10.0
    assert panels[2].child_axes[0].texts[0].get_text() == (
        f"after 10 s: max {1e3 * np.abs(result['tracker.error[1]'][steady]).max():.3g} mm")


def test_figure8_writes_the_format_of_its_suffix(tmp_path):
    path = figure8(_run_like(), tmp_path / "figure8.pdf", 5.0, 10.0, SUMMARY)
    assert path.read_bytes()[:5] == b"%PDF-"


def test_decade_labels_are_plain_text_powers_of_ten():
    assert [decade_label(v) for v in (1e-6, 0.1, 1.0, 10.0, 1e12)] == [
        "10\u207b\u2076", "10\u207b\u00b9", "10\u2070", "10\u00b9", "10\u00b9\u00b2"]
    assert [decade_label(v) for v in (2e-3, 0.0, -1.0, float("nan"), float("inf"))] == [""] * 5


def test_figure8_writes_a_png_of_its_size(tmp_path):
    from PIL import Image
    path = figure8(_run_like(), tmp_path / "figure8.png", 5.0, 10.0, SUMMARY)
    with Image.open(path) as image:
        image.verify()
    with Image.open(path) as image:
        assert image.format == "PNG" and image.size == (1200, 1300)
        image.load()  # decodes every row


def check_figure8_drawn_in_two_is_savefig_byte_for_byte(folder, status):
    """Run in a fresh interpreter (one thread: draw_in_two forks). ``status`` 'ok', or a
    failure whose reasons box sits at the figure's top."""
    import logging

    from cosim.duct import report
    from cosim.forked import fork_is_safe
    assert fork_is_safe()
    summary = dict(SUMMARY, status=status,
                   reasons=[] if status == "ok" else ["a reason, written on the figure"])
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    report.log.addHandler(handler)
    report.log.setLevel(logging.INFO)
    folder = Path(folder)
    figure8(_run_like(), folder / "two.png", 5.0, 10.0, summary)
    figure8(_run_like(), folder / "one.png", 5.0, 10.0, summary, in_two=False)  # savefig
    assert (folder / "two.png").read_bytes() == (folder / "one.png").read_bytes()
    assert records == []  # drawn in two: no fallback
    # a split through the upper panels: each half draws into the other's rows, the figure
    # is drawn whole instead
    fig = build_figure8(_run_like(), 5.0, 10.0, summary)
    lower, row = report.lower_half(fig)
    assert [a.get_title()[:3] for a in lower] == ["(e)", "(f)", "(g)", "(h)"]
    wrong = report.draw_in_two(fig, lower, row // 2)
    assert [r.getMessage() for r in records] == [
        f"the figure's halves overlap at pixel row {row // 2}: drawn whole"]
    fig.canvas.draw()
    whole = np.array(fig.canvas.buffer_rgba())
    assert np.array_equal(wrong, whole)
    # the child drawing the lower half dies: the figure is drawn here, whole, and it says so
    import os
    import signal
    parent, drawn_without = os.getpid(), report._drawn_without

    def dying(figure, hidden):
        if os.getpid() != parent:
            os.kill(os.getpid(), signal.SIGKILL)
        return drawn_without(figure, hidden)

    def failing(figure, hidden):
        if os.getpid() != parent:
            raise MemoryError("no room for the lower half")
        return drawn_without(figure, hidden)

    for child, message in ((dying, "was ended by signal 9 without an answer; drawn whole here"),
                           (failing, "no room for the lower half; drawn whole here")):
        report._drawn_without = child
        try:
            records.clear()
            assert np.array_equal(report.draw_in_two(fig, lower, row), whole)
        finally:
            report._drawn_without = drawn_without
        assert len(records) == 1 and records[0].levelname == "WARNING"
        assert message in records[0].getMessage()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="draw_in_two forks on Linux only")
@pytest.mark.parametrize("status", ["ok", "stalled"])
def test_figure8_drawn_in_two_processes_is_the_one_process_file(tmp_path, status):
    code = (f"import sys; sys.path.insert(0, {str(ROOT / 'tests')!r}); import test_report; "
            f"test_report.check_figure8_drawn_in_two_is_savefig_byte_for_byte("
            f"{str(tmp_path)!r}, {status!r})")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
