"""The main job's figure: long signals are drawn as their min/max envelope, which keeps every
extreme of every bucket (no peak is lost), in time order."""
from __future__ import annotations

import numpy as np
import pytest

from cosim.duct.report import PLOT_POINTS, envelope, figure8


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
