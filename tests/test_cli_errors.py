"""Command-line arguments are checked before anything runs or is written (issue: a newcomer's
first hour), messages read cleanly, and logging stays quiet by default."""
import logging
import sys

import pytest

from cosim.cli import configure_logging, main
from cosim.sweeps import sweep


@pytest.mark.parametrize("args, message", [
    (["sweep", "--serial", "--grid", "brush.F_s=0,50", "--stop-time", "1"],
     "transient 10 s is not before the stop time 1 s"),
    (["sweep", "--serial", "--grid", "brush.F_s=0,50", "--set", "preset=reproducton"],
     "unknown preset 'reproducton'"),
    (["sweep", "--serial", "--grid", "brush.F_S=0,50"],
     "component 'brush' has no parameter 'F_S'"),
    (["run", "duct-cleaning", "--sweep-stop", "5"], "give it with --load-sweep"),
    (["run", "duct-cleaning", "--brush-force", "nan"], "brush force F_s [N] must be a number"),
    (["export", "motor", "--out", "motor.zip"], "must end in .fmu"),
])
def test_bad_arguments_fail_at_once_and_write_nothing(args, message, tmp_path, capsys,
                                                      monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "o"
    code = main(args + (["--out", str(out)] if "--out" not in args else []))
    err = capsys.readouterr().err
    assert code == 2 and message in err, err
    assert "\"" not in err.split("error:", 1)[-1][:3]  # no Python quotes around the message
    assert not out.exists() and not (tmp_path / "motor.zip").exists()


def test_bad_engine_in_the_api_is_refused_before_any_run():
    with pytest.raises(ValueError, match="unknown engine 'bogus'"):
        sweep(grid={"brush.F_s": [0.0]}, engine="bogus", executor="serial")


def test_out_that_is_a_file_is_named(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["run", "duct-cleaning", "--stop", "0.1", "--out", str(afile)]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err


def test_default_logging_keeps_third_party_quiet():
    configure_logging(0)
    assert logging.getLogger("distributed.scheduler").getEffectiveLevel() >= logging.WARNING
    assert logging.getLogger("cosim.duct.job").getEffectiveLevel() == logging.WARNING
    configure_logging(1)
    assert logging.getLogger("cosim.duct.job").getEffectiveLevel() == logging.INFO
    assert logging.getLogger("distributed.scheduler").getEffectiveLevel() >= logging.WARNING
    configure_logging(0)


def test_a_closed_pipe_is_not_an_error(capsys, monkeypatch):
    """`cosim info x | head`: the reader leaves early; the command ends quietly, exit 0.
    (capsys first: torn down last, after monkeypatch has put back its stream; the other
    order leaves sys.stdout a closed capture stream for the tests after, under -s.)"""
    from cosim import cli

    class ClosedPipe:
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(cli, "_run", lambda args: print("a long listing") or 0)
    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    assert main(["run", "duct-cleaning"]) == 0
    assert "Broken pipe" not in capsys.readouterr().err
