"""Streaming results (cosim.results.ResultWriter, ``System.simulate(stream_to=...)``): the
file equals the in-memory result bit for bit for every engine and format, whatever the chunk
size; a run failing part way leaves a valid file of the rows computed so far and says so; bad
paths are refused before the run."""
from __future__ import annotations

import os

import numpy as np
import pytest

from blocks.library import PI
from cosim.results import NonFiniteError, ResultWriter, read_result
from cosim.system import System
from helpers import Blowup, MassSpringDamper

ENGINES = ["cosim", "monolithic",
           pytest.param("compiled", marks=pytest.mark.needs_cc)]


@pytest.fixture(autouse=True)
def _small_chunks(monkeypatch, tmp_path_factory):
    """Chunks of 7 rows (a run of 501 rows: 71 full chunks and a remainder); compiled
    engines in a fresh cache folder."""
    monkeypatch.setattr(ResultWriter, "CHUNK_BYTES", 7 * 8 * 4)
    monkeypatch.setenv("SKIDSTEER_CACHE", str(tmp_path_factory.mktemp("engine_cache")))


def loop() -> System:
    s = System("pi_loop")
    s.add(PI("pi", unit_in="m", unit_out="N", kp=8.0, ki=5.0), substeps=2)
    s.add(MassSpringDamper("msd"), substeps=2)
    s.set_input("pi.u_s", 0.5)
    s.connect("msd.x", "pi.u_m")
    s.connect("pi.y", "msd.F")
    return s


@pytest.mark.parametrize("suffix", [".npy", ".csv"])
@pytest.mark.parametrize("engine", ENGINES)
def test_streamed_file_equals_in_memory_result(tmp_path, engine, suffix):
    system = loop()
    record = ["msd.x", "msd.v", "pi.y"]
    memory = system.simulate(0.0, 5.0, 0.01, record=record, engine=engine)
    path = system.simulate(0.0, 5.0, 0.01, record=record, engine=engine,
                           stream_to=tmp_path / f"r{suffix}")
    assert path == tmp_path / f"r{suffix}"
    streamed = read_result(path)
    assert len(memory) == 501 and streamed.dtype == memory.dtype
    for name in memory.dtype.names:
        assert np.array_equal(streamed[name], memory[name]), name  # exact, not close
    if suffix == ".npy":  # a plain .npy: numpy reads it, memory-mapped too
        assert np.array_equal(np.load(path, mmap_mode="r"), memory)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.parametrize("suffix", [".npy", ".csv"])
@pytest.mark.parametrize("engine", ENGINES)
def test_failing_run_leaves_the_rows_computed_so_far(tmp_path, engine, suffix):
    system = System("blowup")
    system.add(Blowup("b"))  # x = 1/(1 - t): not finite just after t = 1
    with pytest.raises(NonFiniteError) as info:
        system.simulate(0, 2, 1e-3, engine=engine)
    memory = info.value.result
    target = tmp_path / f"part{suffix}"
    with pytest.raises(NonFiniteError) as info:
        system.simulate(0, 2, 1e-3, engine=engine, stream_to=target)
    err = info.value
    assert err.result == target
    assert f"the {len(memory)} row(s) computed before the failure" in str(err)
    assert str(target) in str(err) and err.component == "b"
    streamed = read_result(target)  # a valid file: every row computed before the failure
    assert len(streamed) == len(memory) > 900
    for name in memory.dtype.names:
        assert np.array_equal(streamed[name], memory[name]), name


def test_npy_file_is_valid_after_every_chunk(tmp_path):
    path = tmp_path / "r.npy"
    writer = ResultWriter(path, ["a"])
    block = np.arange(10.0).reshape(5, 2)
    writer.write(block)  # not closed: a crash here leaves these 5 rows readable
    assert np.array_equal(np.load(path)["a"], block[:, 1])
    writer.write(block + 10)
    assert len(np.load(path)) == 10
    writer.close()
    assert np.array_equal(np.load(path)["time"], np.r_[block[:, 0], block[:, 0] + 10])


def test_wide_results_get_a_large_npy_header(tmp_path):
    names = [f"component_{i}.output_with_a_long_name[{i}]" for i in range(3000)]
    writer = ResultWriter(tmp_path / "wide.npy", names)
    writer.close(np.ones((3, 3001)))
    r = read_result(tmp_path / "wide.npy")
    assert r.dtype.names[1:] == tuple(names) and len(r) == 3


@pytest.mark.parametrize("engine", ENGINES)
def test_bad_paths_are_refused_before_the_run(tmp_path, engine):
    system = loop()
    (tmp_path / "a_file").write_text("x")
    cases = [(tmp_path / "r.parquet", "unknown format '.parquet'"),
             (tmp_path / "r", "unknown format '(none)'"),
             (tmp_path / "folder.npy", "is a folder"),
             (tmp_path / "a_file" / "r.npy", "is not a folder"),
             ("", "must be a file path"), (3, "must be a file path")]
    (tmp_path / "folder.npy").mkdir()
    for path, message in cases:
        with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
            system.simulate(0, 1, 0.01, engine=engine, stream_to=path)
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        try:
            with pytest.raises(ValueError, match="cannot write there"):
                system.simulate(0, 1, 0.01, engine=engine, stream_to=locked / "sub" / "r.npy")
        finally:
            locked.chmod(0o700)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "folder.npy", "locked"][
        : 3 if os.geteuid() != 0 else 2]


# -- the command line: cosim run --stream ------------------------------------------------------
@pytest.mark.needs_cc  # save_ssp exports the block's FMU
def test_cli_file_run_streams_instead_of_results_csv(tmp_path, capsys):
    from blocks.motor import MotorSaturation
    from cosim.cli import main
    from fmu.ssp import load_ssp, save_ssp
    s = System("limits")
    s.add(MotorSaturation("motor", tau_max=0.5))
    s.set_input("motor.tau_cmd", [0.3, 0.9])
    ssp = save_ssp(s, tmp_path / "limits.ssp", stop_time=0.2, step=0.01, output_interval=0.01)
    assert main(["run", str(ssp), "--out", str(tmp_path / "out"),
                 "--stream", str(tmp_path / "rows.csv")]) == 0
    assert f"wrote {tmp_path / 'rows.csv'} (21 rows" in capsys.readouterr().out
    assert not (tmp_path / "out" / "results.csv").exists()
    streamed = read_result(tmp_path / "rows.csv")
    expected = load_ssp(ssp).simulate(0.0, 0.2, 0.01, output_interval=0.01)
    assert streamed.dtype == expected.dtype
    for name in expected.dtype.names:
        assert np.array_equal(streamed[name], expected[name]), name


def test_cli_scenario_streams_the_every_step_record(tmp_path, capsys):
    from cosim.cli import main
    from cosim.duct.scenarios import RECORD, duct_cleaning
    out, full = tmp_path / "out", tmp_path / "full.npy"
    assert main(["run", "duct-cleaning", "--stop", "0.5", "--out", str(out),
                 "--stream", str(full)]) == 0
    assert main(["run", "duct-cleaning", "--stop", "0.5", "--out", str(tmp_path / "plain")]) == 0
    # the same output points as a run held in memory, byte for byte
    assert (out / "results.csv").read_bytes() == (tmp_path / "plain" / "results.csv").read_bytes()
    every_step = duct_cleaning("reproduction").simulate(0, 0.5, 1e-3, 1e-3, RECORD,
                                                        engine="compiled")
    assert np.array_equal(read_result(full), every_step)
    import json
    summary = json.loads((out / "summary.json").read_text())
    assert summary["streamed_to"] == str(full) and summary["metrics_sampled_every_s"] == 0.001
    # the metrics of every step, read back from the file: those of the run held in memory
    plain = json.loads((tmp_path / "plain" / "summary.json").read_text())
    assert {k: v for k, v in summary.items() if k != "streamed_to"} == plain


def test_cli_bad_stream_path_fails_before_the_run(tmp_path, capsys):
    from cosim.cli import main
    code = main(["run", "duct-cleaning", "--stop", "0.5", "--out", str(tmp_path / "out"),
                 "--stream", str(tmp_path / "full.parquet")])
    assert code == 2
    err = capsys.readouterr().err
    assert "full.parquet" in err and "unknown format '.parquet'" in err
    assert not (tmp_path / "out").exists()
