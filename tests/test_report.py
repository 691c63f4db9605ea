"""The main job's figure: long signals are drawn as their min/max envelope, which keeps every
extreme of every bucket (no peak is lost), in time order; a streamed run's figure is drawn
from the rows holding those extremes, gathered a chunk at a time."""
from __future__ import annotations

import numpy as np
import pytest

from cosim.duct.report import DRAWN, PLOT_POINTS, FigureRows, envelope, figure8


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
