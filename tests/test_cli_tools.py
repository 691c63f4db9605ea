"""The command line for files: ``cosim run FILE`` and ``cosim info FILE``."""
import json

import numpy as np
import pytest

import fmu
from blocks.motor import MotorSaturation
from cosim.cli import main
from cosim.results import read_csv
from fmu.ssp import load_ssp, save_ssp
from cosim.system import System
from helpers import run_cli as run


@pytest.fixture(scope="module")
def motor_ssp(tmp_path_factory):
    """A native motor block with fixed commands [0.3, 0.9] N.m, limit 0.5 N.m, as an SSP."""
    s = System("limits")
    s.add(MotorSaturation("motor", tau_max=0.5))
    s.set_input("motor.tau_cmd", [0.3, 0.9])
    return save_ssp(s, tmp_path_factory.mktemp("cli") / "limits.ssp", stop_time=0.2, step=0.01,
                    output_interval=0.05)


def test_run_ssp_uses_the_files_experiment_and_writes_results(motor_ssp, tmp_path, capsys):
    code, out, _ = run(capsys, "run", str(motor_ssp), "--out", str(tmp_path))
    assert code == 0
    assert "step 0.01 s, output every 0.05 s" in out
    result = read_csv(tmp_path / "results.csv")
    assert np.allclose(result["time"], [0.0, 0.05, 0.1, 0.15, 0.2])
    tau = [n for n in result.dtype.names if n.startswith("motor.") and "tau" in n
           and "cmd" not in n]
    assert len(tau) == 2
    assert np.allclose(result[tau[0]], 0.3) and np.allclose(result[tau[1]], 0.5)
    expected = load_ssp(motor_ssp).simulate(0.0, 0.2, 0.01, output_interval=0.05)
    for name in expected.dtype.names:
        assert np.array_equal(result[name], expected[name]), name


def test_run_options_override_the_file(motor_ssp, tmp_path, capsys):
    code, out, _ = run(capsys, "run", str(motor_ssp), "--out", str(tmp_path), "--start", "0.1",
                       "--stop", "0.3", "--step", "0.02", "--output-interval", "0.1")
    assert code == 0
    assert np.allclose(read_csv(tmp_path / "results.csv")["time"], [0.1, 0.2, 0.3])


def test_run_single_fmu(test_fmus, tmp_path, capsys):
    code, out, _ = run(capsys, "run", str(test_fmus["msd2"]), "--out", str(tmp_path), "--stop",
                       "1", "--step", "0.01")
    assert code == 0 and "1 component(s)" in out
    result = read_csv(tmp_path / "results.csv")
    assert len(result) == 101
    # x'' = (-k x - c v) / m from x = 0.1: the spring pulls back
    assert result["msd.x"][0] == pytest.approx(0.1) and result["msd.x"][-1] < 0.1
    direct = System("msd")
    direct.add(fmu.load(test_fmus["msd2"]))
    direct.set_input("msd.F", 0.0)
    assert np.array_equal(direct.simulate(0.0, 1.0, 0.01)["msd.x"], result["msd.x"])


@pytest.mark.parametrize("argv, message", [
    (["run", "nothing.ssp"], "argument SYSTEM: invalid choice: 'nothing.ssp' is neither a "
                             "built-in scenario (duct-cleaning) nor an existing"),
    (["run", "{ssp}", "--preset", "exact"], "--preset: only for the built-in scenario"),
    (["run", "{ssp}", "--engine", "monolithic"], "--engine monolithic: only for the built-in"),
    (["run", "{ssp}", "--no-figure"], "--no-figure: only for the built-in scenario"),
    (["run", "{ssp}", "--output-interval", "0.015"],
     "--output-interval 0.015 s must be a multiple of the step 0.01 s"),
    (["run", "{ssp}", "--start", "0.5"], "--stop 0.2 s must be after the start time 0.5 s"),
    (["run", "duct-cleaning", "--start", "1"], "--start 1: the duct-cleaning scenario always"),
    (["run", "{txt}"], "unknown file type '.txt'"),
    (["info", "absent.fmu"], "absent.fmu: no such file or directory"),
    (["info", "{txt}"], "unknown file type '.txt'"),
])
def test_bad_arguments_name_what_is_wrong(motor_ssp, tmp_path, capsys, argv, message):
    txt = tmp_path / "notes.txt"
    txt.write_text("hello")
    argv = [a.format(ssp=motor_ssp, txt=txt) for a in argv]
    code, out, err = run(capsys, *argv, "--out", str(tmp_path)) if argv[0] == "run" else \
        run(capsys, *argv)
    assert code == 2
    assert message in err
    assert not (tmp_path / "results.csv").exists()


def test_failed_file_run_keeps_partial_results(test_fmus, tmp_path, capsys):
    s = System("failing")
    integ = s.add(fmu.load(test_fmus["integrator2"], name="i"))
    integ.set_parameters(fail_time=0.05, fail_mode=2)  # Error from doStep at t >= 0.05 s
    s.set_input("i.u", 1.0)
    path = save_ssp(s, tmp_path / "failing.ssp", stop_time=0.2, step=0.01)
    code, out, err = run(capsys, "run", str(path), "--out", str(tmp_path / "o"))
    assert code == 1
    assert "simulation failed" in err and "i:" in err
    partial = read_csv(tmp_path / "o" / "results.csv")
    assert 1 <= len(partial) < 21 and partial["time"][-1] < 0.2


def test_info_fmu_text_and_json(test_fmus, capsys):
    code, out, _ = run(capsys, "info", str(test_fmus["gain2"]))
    assert code == 0
    assert "FMU 2.0 (co-simulation), model 'gain'" in out
    assert "L: real [mm] start 0" in out and "k = 2 in [-100, 100]" in out
    assert "default experiment: start 0 s, stop 1 s, step 0.01 s" in out
    code, out, _ = run(capsys, "info", str(test_fmus["gain2"]), "--json")
    info = json.loads(out)
    assert [p["name"] for p in info["inputs"]] == ["u", "n", "enable", "L"]
    assert {p["name"]: p["unit"] for p in info["outputs"]}["T"] == "K"


def test_info_ssp_lists_components_connectors_bindings_connections(motor_ssp, capsys):
    code, out, _ = run(capsys, "info", str(motor_ssp))
    assert code == 0
    assert "SSP system 'limits' (1 components, 0 connections)" in out
    assert "default experiment: start 0 s, stop 0.2 s, step 0.01 s, output interval 0.05 s" in out
    assert "component motor: resources/motor.fmu" in out
    assert "output tau[1]: Real [N.m]" in out  # the component carries the block's name once
    assert "tau_max = 0.5" in out and "tau_cmd[2] = 0.9" in out
    info = json.loads(run(capsys, "info", str(motor_ssp), "--json")[1])
    assert info["components"][0]["source"] == "resources/motor.fmu"


def test_info_of_a_broken_ssp_names_the_problem(motor_ssp, tmp_path, capsys):
    import zipfile
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(motor_ssp) as zin, zipfile.ZipFile(broken, "w") as zout:
        zout.writestr("SystemStructure.ssd", zin.read("SystemStructure.ssd"))
    code, _, err = run(capsys, "info", str(broken))
    assert code == 2
    assert "component 'motor': its FMU 'resources/motor.fmu' is missing from the archive" in err


def test_help_texts(capsys):
    for argv, text in ((["run", "--help"], "an .ssp file"), (["info", "--help"], "No binary"),
                       (["--help"], "info")):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 0
        assert text in " ".join(capsys.readouterr().out.split())


def test_duct_cleaning_scenario_still_runs_as_before(tmp_path, capsys):
    from cosim.duct.job import run_duct_cleaning
    code, out, _ = run(capsys, "run", "duct-cleaning", "--stop", "0.5", "--out",
                       str(tmp_path / "cli"))
    assert code == 0 and "wrote" in out
    run_duct_cleaning(out=tmp_path / "direct", stop=0.5)  # the command's defaults
    assert (tmp_path / "cli" / "results.csv").read_text() == \
        (tmp_path / "direct" / "results.csv").read_text()
