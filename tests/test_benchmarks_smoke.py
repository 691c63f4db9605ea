"""Smoke test: the benchmark command runs end to end at tiny sizes (no timing assertions)."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.needs_cc  # the compiled engine and the C loop are among the entries
def test_benchmark_command_runs_quick(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "figures.json"
    proc = subprocess.run([sys.executable, "-m", "benchmarks.run", "--quick", "--json", str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = proc.stdout
    for heading in ("case loop", "case coupling", "case growth", "case precision", "machine:"):
        assert heading in text
    for entry in ("compiled engine", "python-control", "scipy solve_ivp", "PathSim",
                  "C loop", "plain fmpy", "libcosimpy", "fitted exponent", "peak RSS",
                  "scipy DOP853, switch-aware", "fastest peer / compiled"):
        assert entry in text, entry
    assert "failed:" not in text
    assert out.exists()


def test_fixed_cost_script_runs(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "benchmarks.fixed_cost", "--n", "1",
                           "--repeats", "1"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [line.split() for line in proc.stdout.splitlines()]
    assert [row[:2] for row in lines if row and row[0] in ("compiled", "cosim")] == [
        ["compiled", "1"], ["cosim", "1"]]
    assert "60 s on the compiled engine" in proc.stdout


def test_precision_switching_instants_are_the_brush_contact_changes():
    """The reference's pieces end where theta(t) meets theta_c or pi - theta_c: the brush's
    own theta output there, and its contact case changes exactly between the pieces."""
    import math

    import numpy as np

    from benchmarks.precision import make_system, switching_instants
    system = make_system()
    brush = system["brush"].block
    theta_c = math.atan2(brush["D_Y"], brush["D_X"] / 2)
    instants = switching_instants(system, 3.0)
    assert len(instants) == 12 and instants == sorted(instants)
    i_theta = brush.output_slices["theta"].start
    i_case = brush.output_slices["contact_case"].start
    u = brush.input_vector()
    for k, t in enumerate(instants):
        theta = brush.outputs_of(t, [], u)[i_theta]
        assert min(abs(theta - theta_c), abs(theta - (math.pi - theta_c))) < 1e-12
        before = brush.outputs_of(t - 1e-9, [], u)[i_case]
        after = brush.outputs_of(t + 1e-9, [], u)[i_case]
        assert {before, after} == {1.0, 2.0}
    # no change of contact between two instants
    for a, b in zip(instants, instants[1:]):
        cases = {brush.outputs_of(t, [], u)[i_case] for t in np.linspace(a + 1e-6, b - 1e-6, 50)}
        assert len(cases) == 1


def test_cosim_step_benchmark_runs_and_its_paths_agree(capsys):
    from benchmarks import cosim_step
    report = cosim_step.main(["--stop", "0.05", "--repeat", "1", "--skip-slow"])
    assert report["bit_identical"] is True
    assert "generated / reference path" in capsys.readouterr().out


def test_the_fused_nlsys_peer_evaluates_the_per_block_right_hand_side():
    """LoopRHS (one update function, connected outputs only) and FusedRHS (one generated
    straight-line function) give PlainRHS's derivatives, and LoopRHS the recorded outputs, at
    states along a run of the loop."""
    import numpy as np

    from benchmarks.loop import RECORD
    from benchmarks.peers import FusedRHS, LoopRHS, PlainRHS
    from cosim.duct.scenarios import duct_cleaning
    system = duct_cleaning("reproduction")
    lean, plain = LoopRHS(system, RECORD), PlainRHS(system)
    fused = FusedRHS(system, RECORD)  # one generated function, its own state order inside
    states = [f"{nd.name}.{s}" for nd in lean.nodes for s in nd.comp.state_names]
    run = system.simulate(0.0, 3.0, 1e-3, 0.5, states)  # in the right-hand side's order
    assert len(run) == 7 and len(states) == len(lean.x0)
    for row in run:
        t, X = float(row["time"]), np.array([row[n] for n in states])
        np.testing.assert_allclose(lean(t, X), plain(t, X), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fused(t, X), plain(t, X), rtol=1e-12, atol=1e-12)
        ys, _ = plain.outputs(t, X)
        assert lean.recorded(t, X) == pytest.approx([ys[i][j] for i, j in lean.where],
                                                     rel=1e-12, abs=1e-12)
