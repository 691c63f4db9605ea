"""cosim.duct.metrics.summarize on hand-made traces (known answers) and on real short runs."""
import math

import numpy as np
import pytest

from cosim.duct.metrics import SIGNALS, classify, metric_names, summarize, wheel_torque_limit
from cosim.duct.scenarios import RECORD, duct_cleaning

WIDTH = {"error": 2, "torque": 2, "command": 2, "at_limit": 2, "traction": 4, "load": 4,
         "tip": 1, "velocity": 2, "heading": 1, "z": 2, "zd": 2, "zd_dot": 2}


def trace(time, **columns):
    """A result with every signal summarize reads: defaults describe a healthy run along the
    45 deg line at 0.0707 m/s (z on the reference), overridden by ``columns`` (key -> list of
    per-element arrays)."""
    n = len(time)
    speed = 0.05 * np.ones(n)
    base = {"error": [np.zeros(n)] * 2, "torque": [np.ones(n)] * 2, "command": [np.ones(n)] * 2,
            "at_limit": [np.zeros(n)] * 2, "traction": [0.1 * np.ones(n)] * 4,
            "load": [19.0 * np.ones(n)] * 4, "tip": [np.ones(n)],
            "velocity": [np.hypot(speed, speed), np.zeros(n)],
            "heading": [np.full(n, math.pi / 4)], "z": [0.05 * time, 0.05 * time],
            "zd": [0.05 * time, 0.05 * time], "zd_dot": [speed, speed]}
    base.update(columns)
    fields = [("time", float)]
    for key, cols in base.items():
        name = SIGNALS[key]
        fields += [(name if WIDTH[key] == 1 else f"{name}[{i + 1}]", float)
                   for i in range(WIDTH[key])]
    out = np.empty(n, dtype=fields)
    out["time"] = time
    for key, cols in base.items():
        name = SIGNALS[key]
        for i, c in enumerate(cols):
            out[name if WIDTH[key] == 1 else f"{name}[{i + 1}]"] = c
    return out


def test_known_values():
    t = np.arange(0.0, 5.0, 0.5)  # 10 points, 0 .. 4.5 s
    ex = np.where(t < 2.0, 1e-3, 1e-6 * t)            # large start-up error, excluded
    ey = np.where(t < 2.0, -1e-3, -2e-6 * np.cos(t))
    tau_r = np.where(t == 1.0, -3.0, 1.0)
    tau_l = np.where(t >= 4.0, 2.0, 0.5)
    at_r = (t == 1.0).astype(float)
    at_l = (t >= 4.0).astype(float)
    s = summarize(trace(t, error=[ex, ey], torque=[tau_r, tau_l], command=[tau_r, 2 * tau_l],
                        at_limit=[at_r, at_l]), transient=2.0)
    keys = metric_names(2.0)
    assert list(s) == keys + ["status", "reasons"]
    assert keys[0] == "max_error_x_mm_after_2s"
    assert s["max_error_x_mm_after_2s"] == pytest.approx(4.5e-3)
    assert s["max_error_y_mm_after_2s"] == pytest.approx(2e-3 * np.abs(np.cos(t[t >= 2])).max())
    assert s["peak_error_mm"] == pytest.approx(1.0)
    assert s["peak_torque_Nm"] == 3.0 and s["peak_torque_command_Nm"] == 4.0
    assert s["time_at_limit_percent"] == pytest.approx(30.0)  # t = 1.0, 4.0, 4.5
    # a threshold instead of the flags: |tau| >= 2 at the same three points
    s2 = summarize(trace(t, torque=[tau_r, tau_l]), transient=2.0, tau_limit=2.0)
    assert s2["time_at_limit_percent"] == pytest.approx(30.0)
    assert summarize(trace(t, torque=[tau_r, tau_l]), transient=2.0,
                     tau_limit=3.5)["time_at_limit_percent"] == 0.0
    assert s["status"] == "ok" and s["reasons"] == []
    assert s["path_progress_percent"] == pytest.approx(100.0)
    assert s["max_heading_deviation_deg"] == pytest.approx(0.0, abs=1e-9)


def test_transient_point_itself_counts():
    t = np.array([0.0, 1.0, 2.0])
    s = summarize(trace(t, error=[np.array([9, 9, 0.5]) * 1e-3, np.array([9, 9, -0.25]) * 1e-3]),
                  transient=2.0)
    assert (s["max_error_x_mm_after_2s"], s["max_error_y_mm_after_2s"]) == (0.5, 0.25)


@pytest.mark.parametrize("columns, status, text", [
    ({"traction": [np.array([0.1, 1.2, 0.1])] + [np.full(3, 0.1)] * 3}, "infeasible",
     "1.2 times the friction"),
    ({"load": [np.array([19.0, -1.0, 19.0])] + [np.full(3, 19.0)] * 3}, "infeasible",
     "a wheel lifted off"),
    ({"tip": [np.array([1.0, 0.0, 1.0])]}, "infeasible", "tip over"),
    ({"velocity": [np.array([0.07, -0.01, 0.07]), np.zeros(3)]}, "lost_control",
     "drove backwards 33 %"),
    ({"heading": [np.array([0.785, 0.785 + 2.0, 0.785])]}, "lost_control", "by up to 115 deg"),
    ({"z": [np.full(3, 0.01), np.full(3, 0.01)]}, "stalled", "covered 0.0 % of the reference"),
])
def test_status_names_the_reason(columns, status, text):
    s = summarize(trace(np.array([0.0, 1.0, 2.0]), **columns), transient=1.0)
    assert s["status"] == status
    assert any(text in r for r in s["reasons"]), s["reasons"]


def test_the_most_severe_status_wins_and_every_reason_is_kept():
    summary = {"path_progress_percent": 1.0, "max_heading_deviation_deg": 170.0,
               "backward_percent": 0.0, "max_traction_use": 3.0, "min_normal_load_N": 5.0,
               "min_tip_margin": 0.5}
    c = classify(summary)
    assert c["status"] == "stalled" and len(c["reasons"]) == 3


def test_bad_input_is_named():
    t = np.array([0.0, 1.0])
    ok = trace(t)
    with pytest.raises(ValueError, match="before the transient 10 s"):
        summarize(ok)
    with pytest.raises(ValueError, match="'motor.at_limit' was not recorded"):
        summarize(ok[[n for n in ok.dtype.names if "at_limit" not in n]], transient=0.0)
    with pytest.raises(ValueError, match="tau_limit must be a positive number"):
        summarize(ok, transient=0.0, tau_limit=-1.0)
    with pytest.raises(ValueError, match="'tracker.error' was not recorded"):
        summarize(ok[["time", "motor.tau[1]"]], transient=0.0)
    with pytest.raises(ValueError, match="no 'time' field"):
        summarize(np.zeros(3, dtype=[("x", float)]))
    with pytest.raises(TypeError, match="unknown signal keyword"):
        summarize(ok, transient=0.0, erorr="x")
    with pytest.raises(ValueError, match="unknown preset 'nope'"):
        wheel_torque_limit("nope")


def run(preset, **kwargs):
    return duct_cleaning(preset, **kwargs).simulate(0.0, 2.0, 1e-3, output_interval=1e-3,
                                                    record=RECORD, engine="monolithic")


def test_paper_preset_sits_at_the_limit_and_stalls():
    """The literal preset: the wheel torque saturates at 0.5 N.m (model-notes, known
    inconsistency) and the platform does not follow the reference."""
    s = summarize(run("paper"), transient=1.0)
    assert s["peak_torque_Nm"] == pytest.approx(wheel_torque_limit("paper"))
    assert s["time_at_limit_percent"] > 90
    assert s["status"] == "stalled"


def test_flag_and_threshold_agree_on_a_partly_limited_run():
    trace_ = run("reproduction", F_s=100.0)
    s = summarize(trace_, transient=1.0)
    assert 5 < s["time_at_limit_percent"] < 50  # partly limited: the comparison means something
    s2 = summarize(trace_, transient=1.0, tau_limit=wheel_torque_limit("reproduction"))
    assert s2 == s
    # 100 N on the duct top near the wall corner tips the platform (docs/model.md)
    assert s["status"] == "infeasible" and s["min_tip_margin"] < 0


def test_exact_preset_is_never_limited():
    s = summarize(run("exact"), transient=1.0)
    assert s["time_at_limit_percent"] == 0.0
    assert 0 < s["peak_torque_Nm"] < wheel_torque_limit("exact")
    assert s["max_error_x_mm_after_1s"] < 20 and s["max_error_y_mm_after_1s"] < 20
    assert s["status"] == "ok"


def _fed(result, rows: int, block=None, **kwargs) -> dict:
    """summarize through StreamingSummary, ``result`` fed ``rows`` rows at a time."""
    from cosim.duct.metrics import StreamingSummary
    stream = StreamingSummary(**kwargs)
    if block is not None:
        stream.SUM_BLOCK = block
        stream.lengths = {k: type(v)(block) for k, v in stream.lengths.items()}
    for start in range(0, len(result), rows):
        stream.add(result[start:start + rows])
    return stream.summary()


@pytest.mark.parametrize("preset, tau_limit", [("reproduction", None), ("paper", None),
                                               ("paper", 0.5)])
def test_streamed_metrics_equal_the_in_memory_metrics_bit_for_bit(preset, tau_limit):
    # short real runs recorded at every step, transient 1.5 s: one ok, one stalled with the
    # torque at its limit (the motor's flags, or the wheel-side limit)
    result = duct_cleaning(preset).simulate(0.0, 3.0, 1e-3, record=RECORD, engine="cosim")
    whole = summarize(result, 1.5, tau_limit=tau_limit)
    assert (whole["time_at_limit_percent"] > 50) == (preset == "paper")
    for rows in (1, 997, 1500, len(result)):  # chunks cut across the transient, or none
        assert _fed(result, rows, transient=1.5, tau_limit=tau_limit) == whole
    # sums over fixed blocks: the same bits however the rows are split, and the one-array
    # sum of summarize to rounding
    small = [_fed(result, rows, block=64, transient=1.5, tau_limit=tau_limit)
             for rows in (7, 1000, len(result))]
    assert small[0] == small[1] == small[2]
    assert small[0]["path_progress_percent"] == pytest.approx(whole["path_progress_percent"],
                                                              rel=1e-13)
    assert {k: v for k, v in small[0].items() if k != "path_progress_percent"} == \
        {k: v for k, v in whole.items() if k != "path_progress_percent"}


def test_a_stream_that_never_passes_the_transient_is_an_error_naming_it():
    result = trace(np.linspace(0.0, 2.0, 201))
    with pytest.raises(ValueError, match="ends at 2 s, before the transient 5 s"):
        _fed(result, 50, transient=5.0)
    with pytest.raises(ValueError, match="empty"):
        _fed(result[:0], 50, transient=5.0)
