"""``cosim run duct-cleaning --events land --solver dopri5[,rtol=R,atol=A]``: the compiled
engine's options from the command line, the run's results those of System.simulate with the
same options, the solver named in summary.json and the figure; misplaced options are usage
errors before anything runs."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.duct.job import run_duct_cleaning
from cosim.duct.report import solver_label
from cosim.duct.scenarios import RECORD, duct_cleaning
from cosim.results import read_csv


@pytest.mark.needs_cc
def test_dopri5_with_landing_steps_runs_as_system_simulate_does(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", "duct-cleaning", "--stop", "1", "--solver", "dopri5,rtol=1e-7",
                 "--events", "land", "--out", str(out)])
    assert code in (0, 3)  # 3: a 1 s run has not covered the path (stalled), a status
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver"] == {"method": "dopri5", "rtol": 1e-7, "atol": 1e-9}
    assert summary["events"] == "land"
    expected = duct_cleaning("reproduction").simulate(
        0.0, 1.0, 1e-3, 0.01, RECORD, engine="compiled", events="land",
        solver={"method": "dopri5", "rtol": 1e-7})
    got = read_csv(out / "results.csv")
    for name in expected.dtype.names:
        assert np.array_equal(got[name], expected[name]), name
    rk4 = duct_cleaning("reproduction").simulate(0.0, 1.0, 1e-3, 0.01, RECORD,
                                                 engine="compiled")
    assert not np.array_equal(got["platform.z[1]"], rk4["platform.z[1]"])


@pytest.mark.needs_cc
def test_the_default_run_says_rk4_at_fixed_steps(tmp_path, capsys):
    summary = run_duct_cleaning(out=tmp_path, stop=0.2)
    assert summary["solver"]["method"] == "rk4" and summary["events"] == "none"
    assert solver_label(summary) == "RK4"


def test_the_label_names_the_tolerances_and_the_landing():
    label = solver_label({"solver": {"method": "dopri5", "rtol": 1e-8, "atol": 1e-10},
                          "events": "land"})
    assert label == "DOPRI5 (rtol 1e-08, atol 1e-10), steps landing on time and state events"


@pytest.mark.parametrize("args, message", [
    (["--solver", "dopri5", "--engine", "cosim"],
     "--solver dopri5: options of --engine compiled"),
    (["--events", "land", "--engine", "monolithic"],
     "--events land: options of --engine compiled"),
    (["--solver", "cvode"], "--solver cvode: only for a single model-exchange .fmu file"),
    (["--solver", "dopri5,rtol=0"], "rtol: '0' must be > 0"),
    (["--solver", "dopri5,rtol=1e-6,rtol=1e-7"], "expected rtol=R or atol=A, each at most once"),
    (["--solver", "rk4,atol=1e-9"], "only dopri5 takes options"),
    (["--solver", "euler"], "expected rk4 or cvode (a model-exchange FMU), rk4 or dopri5"),
])
def test_misplaced_solver_options_are_usage_errors(args, message, tmp_path, capsys):
    out = tmp_path / "out"
    try:
        code = main(["run", "duct-cleaning", "--out", str(out)] + args)
    except SystemExit as stop:  # argparse's own errors
        code = stop.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_dopri5_is_refused_for_an_fmu_file(tmp_path, capsys):
    fmu = tmp_path / "model.fmu"
    fmu.write_bytes(b"PK\x05\x06" + bytes(18))  # an empty zip: never opened
    code = main(["run", str(fmu), "--solver", "dopri5", "--out", str(tmp_path / "out")])
    assert code == 2
    assert "--solver dopri5: only for the built-in scenario" in capsys.readouterr().err


def test_the_jobs_api_refuses_solver_options_of_another_engine(tmp_path):
    with pytest.raises(ValueError, match="options of engine 'compiled', not of engine 'cosim'"):
        run_duct_cleaning(out=tmp_path / "out", engine="cosim", solver="dopri5")
    assert not (tmp_path / "out").exists()
