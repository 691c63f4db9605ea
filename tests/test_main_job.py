"""The main job end to end on a short horizon: files, summary, presets, command-line errors."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim import read_csv
from cosim.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path, *extra):
    out = tmp_path / "out"
    code = main(["run", "duct-cleaning", "--stop", "2", "--out", str(out), *extra])
    return code, out


def test_default_run_writes_results_figure_and_summary(tmp_path, capsys):
    code, out = _run(tmp_path)
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    # the defaults: the reproduction preset on the engine closest to the converged solution
    assert summary["status"] == "ok" and summary["reasons"] == []
    assert summary["preset"] == "reproduction" and summary["engine_requested"] == "compiled"
    assert summary["engine"] in ("compiled", "monolithic")  # monolithic without a C compiler
    assert summary["error_window_s"] == [1.0, 2.0] and summary["step_s"] == 1e-3
    result = read_csv(out / "results.csv")
    assert result["time"][-1] == pytest.approx(2.0)
    assert np.allclose(np.diff(result["time"]), 0.01)
    for field in ("tracker.error[1]", "motor.tau[2]", "platform.F_lateral[4]", "reference.zd[1]",
                  "platform.traction_use[1]", "platform.tip_margin"):
        assert field in result.dtype.names
    # the error metric is taken from every step; the CSV's 10 ms points are a subset of them
    after = result["time"] >= 1.0
    written = 1e3 * np.abs(result["tracker.error[1]"][after]).max()
    assert written <= summary["max_error_x_mm_after_1s"] <= written * 1.05
    assert summary["wheel_torque_limit_Nm"] == pytest.approx(5.0)
    assert any("side wall's reaction" in a for a in summary["assumptions"])
    assert (out / "figure8.png").stat().st_size > 20_000
    assert "summary.json" in capsys.readouterr().out


def test_paper_preset_stalls_and_says_why(tmp_path):
    code, out = _run(tmp_path, "--preset", "paper")
    assert code == 3  # completed, outside the model's domain
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "stalled"
    assert any("times the 0.5 N.m wheel-side limit" in r for r in summary["reasons"])
    assert summary["time_at_limit_percent"] > 90
    assert summary["peak_torque_Nm"] == pytest.approx(0.5)


def test_tracker_ignoring_the_load_is_reported_as_a_loss_of_control(tmp_path):
    """The slow tests run it for 60 s; 20 s already show the heading leave the path."""
    code, out = _run(tmp_path, "--tracker-ignores-load", "--stop", "20")
    summary = json.loads((out / "summary.json").read_text())
    assert code == 3 and summary["status"] == "lost_control", summary["reasons"]


@pytest.mark.parametrize("args, message", [
    (["run", "duct-cleaning", "--preset", "fast"], "invalid choice: 'fast'"),
    (["run", "duct-cleaning", "--step", "-1"], "must be > 0"),
    (["run", "pipe-cleaning"], "invalid choice: 'pipe-cleaning'"),
])
def test_bad_arguments_are_named(args, message, capsys):
    with pytest.raises(SystemExit) as info:
        main(args)
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_inconsistent_output_interval_is_an_error_not_a_crash(tmp_path, capsys):
    code = main(["run", "duct-cleaning", "--stop", "1", "--output-interval", "0.0015",
                 "--out", str(tmp_path)])
    assert code == 2
    assert "multiple of the step" in capsys.readouterr().err


def test_load_sweep_writes_table_and_figure(tmp_path):
    from cosim.duct.job import run_duct_cleaning
    summary = run_duct_cleaning("reproduction", tmp_path, stop=1.0, load_sweep=True,
                                sweep_forces=[0.0, 100.0], sweep_stop=1.0)
    sweep = summary["load_sweep"]
    assert sweep["F_s_N"] == [0.0, 100.0]
    known, ignored = sweep["max_error_mm_load_known"], sweep["max_error_mm_load_ignored"]
    assert sweep["status_load_known"][0] == "ok"
    # with no load the two trackers are the same law; with load, ignoring it costs accuracy
    assert known[0] == pytest.approx(ignored[0], rel=1e-12)
    assert ignored[1] > known[1]
    assert (tmp_path / "load_sweep.csv").exists() and (tmp_path / "load_sweep.png").exists()


def test_no_figure_writes_the_same_results_without_figure8(tmp_path, capsys):
    code, out = _run(tmp_path, "--no-figure")
    assert code == 0 and not (out / "figure8.png").exists()
    assert "figure8.png" not in capsys.readouterr().out.splitlines()[-1]
    other = tmp_path / "with"
    assert main(["run", "duct-cleaning", "--stop", "2", "--out", str(other)]) == 0
    assert (other / "figure8.png").exists()
    assert (out / "results.csv").read_bytes() == (other / "results.csv").read_bytes()


@pytest.mark.parametrize("own_process", [False, True])
def test_a_figure_that_cannot_be_written_is_an_error_naming_it_after_the_results(
        tmp_path, capsys, own_process):
    """In this process (which may run other tests' threads: the figure is then drawn here)
    and as a command of its own (on Linux drawn by a forked child, cosim.forked)."""
    out = tmp_path / "out"
    (out / "figure8.png").mkdir(parents=True)  # a folder where the figure would go
    args = ["run", "duct-cleaning", "--stop", "1", "--out", str(out)]
    if own_process:
        done = subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=ROOT,
                              capture_output=True, text=True, timeout=600)
        code, err = done.returncode, done.stderr
    else:
        code, err = main(args), capsys.readouterr().err
    assert code == 2
    assert "cosim: error:" in err and "figure8.png" in err and "Traceback" not in err
    # what was computed is kept: the results and the summary were written before
    assert read_csv(out / "results.csv")["time"][-1] == pytest.approx(1.0)
    assert json.loads((out / "summary.json").read_text())["status"] == "ok"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="figure8's process forks on Linux only")
def test_a_figure_process_that_dies_is_an_error_naming_it_after_the_results(tmp_path):
    # the process drawing figure8 is killed (a signal, an out-of-memory kill): `cosim run`
    # says so, exit 2, with results.csv and summary.json written
    out = tmp_path / "out"
    code = ("import os, signal, sys\n"
            "import cosim.duct.report as report\n"
            "def killed(*args, **kwargs):\n"
            "    os.kill(os.getpid(), signal.SIGKILL)\n"
            "report.figure8 = killed\n"
            "from cosim.cli import main\n"
            f"sys.exit(main(['run', 'duct-cleaning', '--stop', '1', '--out', {str(out)!r}]))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 2, done.stderr
    assert "cosim: error: figure8.png: the process making it (pid " in done.stderr
    assert "was ended by signal 9 without an answer" in done.stderr
    assert "Traceback" not in done.stderr
    assert read_csv(out / "results.csv")["time"][-1] == pytest.approx(1.0)
    assert json.loads((out / "summary.json").read_text())["status"] == "ok"
