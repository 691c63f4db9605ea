"""The adaptive tracker (docs/tracker-adaptive.md): BrushLoadEstimator's shapes against the
brush, its magnitude's convergence on a constant load against the exact solution, the
linearized loop's poles, the paper's tracker unchanged, the 50 N target with the feasibility
status, the scenario switch, the force variation, the FMU export and the documented numbers."""
from __future__ import annotations

import json

import numpy as np
import pytest

from blocks import DynamicFeedbackTracker
from blocks.brush import BrushArmLoad
from blocks.brush_estimator import BrushLoadEstimator
from blocks.brush_variation import BrushForceVariation
from blocks.observer import LoadObserver
from blocks.platform_model import PAPER_PLATFORM
from cosim.duct import adaptive_study as study
from cosim.duct import observer_study
from cosim.duct.metrics import summarize
from cosim.duct.scenarios import RECORD, TRANSIENT, duct_cleaning, straight_line_point
from cosim.system import System
from helpers import fmpy_run_of_the_exported_loop_matches_compiled

TIMES = np.linspace(0.0, 2.0, 401)  # s: two arm sweeps, every contact case and switch


def _x(a_wall, a_top, bias=(0.0, 0.0)):
    """The estimator's state: magnitudes (wall, top), bias (p1, p2) [N]."""
    return [a_wall, a_top, *bias]


def _loads(block, t, x, u):
    y = block.outputs_of(t, x, u)
    return y[block.output_slices["dFz"]], y[block.output_slices["dFy"]]


@pytest.mark.parametrize("sensing", [False, True])
def test_estimated_loads_at_the_true_magnitude_are_the_brushs(sensing):
    """a = F_s on both cases reproduces the brush's wheel loads at every arm angle (the shape is
    the brush's own equations at F_s = 1 N); with the contact sensed, whatever the believed
    duct width."""
    brush = BrushArmLoad(F_s=37.0)
    est = BrushLoadEstimator(contact_sensing=sensing, **({"D_X": 0.47} if sensing else {}))
    for t in TIMES:
        y = brush.outputs_of(t, [], [])
        u = est.input_vector({"v_body": [0.07, 0.0]} if not sensing else {
            "v_body": [0.07, 0.0], "sensed_case": y[brush.output_slices["contact_case"]],
            "sensed_L_x": y[brush.output_slices["L_x"]]})
        dFz, dFy = _loads(est, t, _x(37.0, 37.0), u)
        np.testing.assert_allclose(dFz, y[brush.output_slices["dFz"]], rtol=0, atol=1e-12)
        np.testing.assert_allclose(dFy, y[brush.output_slices["dFy"]], rtol=0, atol=1e-12)


def test_each_case_uses_its_own_magnitude_and_a_wrong_duct_moves_the_switch():
    est = BrushLoadEstimator()
    brush = BrushArmLoad(F_s=1.0)
    u = est.input_vector()
    case = [est.outputs_of(t, _x(3.0, 5.0), u)[est.output_slices["contact_case"]][0]
            for t in TIMES]
    for t, c in zip(TIMES, case):
        scale = 3.0 if c == 1 else 5.0
        np.testing.assert_allclose(_loads(est, t, _x(3.0, 5.0), u)[0],
                                   scale * brush.outputs_of(t, [], [])[brush.output_slices["dFz"]],
                                   atol=1e-12)
    assert set(case) == {1.0, 2.0}
    # a wider believed duct puts the corner lower: the top contact starts earlier
    wide = BrushLoadEstimator(D_X=0.44)
    first = [next(t for t in TIMES if b.outputs_of(t, _x(1, 1), u)[
        b.output_slices["contact_case"]][0] == 2) for b in (est, wide)]
    assert first[1] < first[0]


@pytest.mark.parametrize("D_X", [0.4, 0.44, 0.36])
def test_first_top_contact_is_where_the_brush_switches(D_X):
    """The study's closed form of the first wall-to-top switch against the brush block."""
    brush = BrushArmLoad(D_X=D_X)
    t_c = study.first_top_contact(D_X)
    case = [brush.outputs_of(t, [], [])[brush.output_slices["contact_case"]][0]
            for t in (t_c - 1e-7, t_c + 1e-7)]
    assert case == [1.0, 2.0]


def test_estimator_is_finite_with_the_arm_on_the_wall_at_t_0():
    """Python's generated code used to divide by sin(theta) = 0 at t = 0 (ZeroDivisionError in
    the co-simulation engine's first step)."""
    est = BrushLoadEstimator()
    for v in ([0.0, 0.0], [0.01, 0.0]):
        u = est.input_vector({"v_body": v, "residual": [1.0, -2.0]})
        assert np.all(np.isfinite(est.derivatives(0.0, _x(10.0, 10.0), u)))
        assert np.all(np.isfinite(est.outputs_of(0.0, _x(10.0, 10.0), u)))
    assert est.feedthrough["dFz"] == set() and est.feedthrough["dFy"] == set()


def _constant_load_loop(K, rate, a_true, p=(0.07, 0.002), bias_rate=0.0):
    """Observer + estimator with the velocity held at p and the torque that holds it against
    the load a_true times the wall shape (the arm frozen on the left wall: period 1e6 s): then
    the residual r along the regressor phi, r = s phi, and the bias b = beta phi obey
    s' = K (a_true - a - s), a' = rate (s - beta), beta' = bias_rate (s - beta)."""
    est = BrushLoadEstimator("estimator", period=1e6, rate=rate, bias_rate=bias_rate)
    obs = LoadObserver("observer", K=K, load_model=1.0, p_hat_1_start=p[0], p_hat_2_start=p[1])
    u0 = obs.input_vector({"v_body": list(p), "tau": [0.0, 0.0]})
    start = np.array(p)

    def r_steady(tau, a):  # V'MV p_hat_dot at p_hat = p (r = 0): V'E tau - V'MVdp - V'c_model
        dFz, dFy = _loads(est, 0.0, _x(a, a), est.input_vector({"v_body": list(p)}))
        u = u0.copy()
        u[obs.input_slices["tau"]] = tau
        u[obs.input_slices["dFz"]], u[obs.input_slices["dFy"]] = dFz, dFy
        VtMV = np.diag([PAPER_PLATFORM["m"],
                        PAPER_PLATFORM["m"] + PAPER_PLATFORM["I"] / PAPER_PLATFORM["d"] ** 2])
        return VtMV @ obs.derivatives(0.0, start, u)

    phi = r_steady([0, 0], 0.0) - r_steady([0, 0], 1.0)
    t, rad, d = PAPER_PLATFORM["W"] / 2, PAPER_PLATFORM["r"], PAPER_PLATFORM["d"]
    VtE = np.array([[1, 1], [-t / d, t / d]]) / rad
    tau = np.linalg.solve(VtE, a_true * phi - r_steady([0, 0], 0.0))  # holds p against a_true
    system = System("constant_load")
    system.add(est)
    system.add(obs)
    system.set_input("observer.v_body", list(p))
    system.set_input("estimator.v_body", list(p))
    system.set_input("observer.tau", list(tau))
    for port in ("dFz", "dFy"):
        system.connect(f"estimator.{port}", f"observer.{port}")
    system.connect("observer.load_estimate", "estimator.residual")
    return system, phi


def test_magnitude_converges_to_a_constant_load_as_the_exact_second_order_response():
    """Without the bias (bias_rate 0): a'' + K a' + K lambda a = K lambda a_true, a(0) = a'(0)
    = 0: the exact solution, to a deviation that falls with the step as RK4's; the residual
    goes to zero."""
    K, rate, a_true = 100.0, 20.0, 42.0
    s1, s2 = np.roots([1.0, K, K * rate])
    deviations = []
    for step in (4e-3, 2e-3, 1e-3):
        system, phi = _constant_load_loop(K, rate, a_true)
        result = system.simulate(0.0, 0.5, step, output_interval=0.02, engine="monolithic",
                                 record=["estimator.F_s_estimate", "observer.load_estimate"])
        t = result["time"]
        exact = a_true * (1 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))
        deviations.append(np.max(np.abs(result["estimator.F_s_estimate[1]"] - exact)))
        # before the arm's first top contact the top's magnitude moves with the wall's
        np.testing.assert_allclose(result["estimator.F_s_estimate[2]"],
                                   result["estimator.F_s_estimate[1]"], rtol=1e-12, atol=1e-12)
    assert abs(exact[-1] - a_true) < 1e-3 * a_true  # converged by 0.5 s
    assert deviations[-1] < 1e-5 * a_true
    assert deviations[1] < deviations[0] / 8 and deviations[2] < deviations[1] / 8
    r = [result[f"observer.load_estimate[{i}]"][-1] for i in (1, 2)]
    assert np.max(np.abs(r)) < 1e-3 * np.linalg.norm(a_true * phi)


def test_with_a_fixed_regressor_magnitude_and_bias_trade_along_it_as_the_exact_solution():
    """bias_rate nu > 0, the regressor phi fixed: the linear system of _constant_load_loop's
    docstring, z = (a, s, beta), exactly; the invariant a - (lambda / nu) beta = 0 holds and a
    ends at a_true lambda / (lambda + nu), the bias at (a_true - a) phi: with one direction of
    phi, a bias along it cannot be told from the brush (the zero pole of the page)."""
    from scipy.linalg import expm
    K, rate, nu, a_true = 100.0, 20.0, 5.0, 42.0
    A = np.array([[0.0, rate, -rate], [-K, -K, 0.0], [0.0, nu, -nu]])
    forcing = np.array([0.0, K * a_true, 0.0])
    deviations = []
    for step in (4e-3, 2e-3, 1e-3):
        system, phi = _constant_load_loop(K, rate, a_true, bias_rate=nu)
        result = system.simulate(0.0, 2.0, step, output_interval=0.02, engine="monolithic",
                                 record=["estimator.F_s_estimate", "estimator.bias_estimate"])
        t = result["time"]
        # z' = A z + f, z(0) = 0: z(t) = A^-1 (e^{At} - I) f in the augmented form
        aug = np.zeros((4, 4))
        aug[:3, :3], aug[:3, 3] = A, forcing
        exact = np.array([expm(aug * ti)[:3, 3] for ti in t])
        a = result["estimator.F_s_estimate[1]"]
        b = np.array([result[f"estimator.bias_estimate[{i}]"] for i in (1, 2)])
        beta = phi @ b / (phi @ phi)
        deviations.append(np.max(np.abs(a - exact[:, 0])) + np.max(np.abs(beta - exact[:, 2])))
        # b stays along phi (the residual has no other component)
        np.testing.assert_allclose(b, np.outer(phi, beta), atol=1e-9 * a_true)
        np.testing.assert_allclose(a, rate / nu * beta, atol=1e-9 * a_true)
    assert deviations[-1] < 1e-5 * a_true
    assert deviations[1] < deviations[0] / 8 and deviations[2] < deviations[1] / 8
    assert abs(exact[-1, 0] - a_true * rate / (rate + nu)) < 1e-4 * a_true
    assert abs(a[-1] - a_true * rate / (rate + nu)) < 1e-4 * a_true


def test_exact_plant_bias_decays_at_the_error_models_floquet_rate():
    """Plant nominal (the estimator's models exact), 50 N: the bias tends to 0 and the
    magnitudes to the true force; |b| decays at the slowest Floquet exponent of the estimate's
    linear error model (cosim.duct.adaptive_study.error_model) over one arm period, whose
    regressor turns between the contact cases (left wall, top, right wall)."""
    system, res = study.exact_bias_run()
    est = system.components["estimator"].block
    t = res["time"]
    b = observer_study.series(res, "estimator.bias_estimate", 2)
    a = observer_study.series(res, "estimator.F_s_estimate", 2)
    one = (t >= 10.0 - 1e-9) & (t < 11.0 - 1e-9)
    exps = study.floquet_exponents(est, t[one], observer_study.series(
        res, "platform.v_body", 2)[:, one], a[:, one])
    assert np.all(exps < 0)
    # |b| and each magnitude's error a - 50 N decay at the slowest exponent
    for decaying in (np.linalg.norm(b, axis=0), a[0] - 50.0, a[1] - 50.0):
        measured = study.decay_rate(t, decaying, 5.0, 15.0)
        assert abs(measured + exps[0]) < 0.01 * abs(exps[0])
    assert np.abs(b).max() > 0.1  # it moved (the start-up's residual)
    assert np.abs(b[:, -1]).max() < np.abs(b).max() * np.exp(exps[0] * 15.0)
    np.testing.assert_allclose(a[:, -1], 50.0, rtol=1e-4)


def test_a_residual_along_the_regressor_moves_the_magnitude_across_it_only_the_bias():
    """The regressor read back from the block's derivatives (study.regressor) is the brush's
    phi: a residual along it moves the magnitude, one across it the bias only."""
    est = BrushLoadEstimator()
    v = [0.01, 0.0]
    phi, active = study.regressor(est, 5.0, v, [50.0, 50.0])
    assert active == 0  # on the left wall at 5 s
    across = np.array([-phi[1], phi[0]])
    for r, moves in ((phi, True), (across, False)):
        d = est.derivatives(5.0, _x(50.0, 50.0), est.input_vector({"v_body": v,
                                                                  "residual": list(r)}))
        assert (abs(d[0]) > 1e-3) == moves
        np.testing.assert_allclose(d[2:], est.parameter_values()["bias_rate"] * r,
                                   rtol=1e-12)


@pytest.mark.parametrize("bias_rate", [0.0, 2.0])
def test_projection_keeps_the_magnitude_at_zero_against_a_negative_load(bias_rate):
    system, _ = _constant_load_loop(100.0, 20.0, -30.0, bias_rate=bias_rate)
    result = system.simulate(0.0, 1.0, 1e-3, output_interval=0.01, engine="monolithic",
                             record=["estimator.F_s_estimate"])
    a = result["estimator.F_s_estimate[1]"]
    assert a.min() == 0.0 and a[-1] == 0.0


@pytest.mark.slow  # about a minute: the Jacobians of the whole adaptive loop
@pytest.mark.parametrize("nu", [0.0, 3.0])
def test_linearized_exact_loop_has_the_designed_the_observers_and_the_adaptations_poles(nu):
    """Exact model, no load: (s^3 + 4 s^2 + 28 s + 75)^2, (s + K)^3, the held magnitude's 0;
    without the bias (nu = 0) s^2 + K s + K lambda (and 0 for the bias states); with it
    s (s^2 + (K + nu) s + K (lambda + nu)) and -nu."""
    K, rate = 80.0, 12.0
    loop = duct_cleaning("exact", F_s=0.0, load_model=0.0, tracker="adaptive",
                         observer={"K": K}, estimator={"rate": rate, "bias_rate": nu})
    lin = loop.linearize(straight_line_point(loop, 5.0), outputs=["tracker.error"])
    designed = np.roots([1, 4, 28, 75])
    expected = np.concatenate([designed, designed, [-K] * 3,
                               np.roots([1, K + nu, K * (rate + nu)]), [0, 0, -nu]])
    assert observer_study.pole_distance(np.linalg.eigvals(lin.A), expected) < 1e-6


def test_paper_tracker_unchanged_by_the_adaptive_option():
    paper = duct_cleaning("reproduction")
    assert set(paper.components) == {"reference", "brush", "tracker", "motor", "platform"}
    sources = {c.target: c.source for c in paper.connections}
    assert sources[("tracker", "dFz")] == ("brush", "dFz")
    assert "load_estimate" not in paper["tracker"].block.inputs
    assert paper["tracker"].block.equations is DynamicFeedbackTracker().equations


def _max_error(result):
    late = result["time"] >= TRANSIENT
    return max(np.abs(result[f"tracker.error[{k}]"][late]).max() for k in (1, 2))


@pytest.mark.parametrize("stop", [20.0, pytest.param(60.0, marks=pytest.mark.slow)])
def test_50_N_unknown_load_within_1_mm_and_feasible(stop):
    """The issue's targets, reproduction preset, compiled engine, every step recorded: the
    adaptive tracker within the 1 mm aim and ok; the first observer on the same run meets the
    error but not the traction (the test can fail)."""
    out = {}
    for tracker in ("adaptive", "observer"):
        loop = duct_cleaning("reproduction", F_s=50.0, load_model=0.0, tracker=tracker)
        result = loop.simulate(0.0, stop, 1e-3, output_interval=1e-3, record=RECORD,
                               engine="compiled")
        out[tracker] = (_max_error(result), summarize(result, TRANSIENT))
    error, summary = out["adaptive"]
    assert error <= 1e-3 and summary["status"] == "ok", summary["reasons"]
    assert summary["max_traction_use"] < 0.5 and summary["time_at_limit_percent"] <= 5
    assert out["observer"][0] <= 4e-3 and out["observer"][1]["status"] == "infeasible"


def test_scenario_switch_errors_name_the_fault():
    with pytest.raises(ValueError, match="never told it: give load_model=0"):
        duct_cleaning("reproduction", tracker="adaptive")
    with pytest.raises(ValueError, match="without tracker='adaptive'"):
        duct_cleaning("reproduction", tracker="observer", load_model=0.0, estimator={"rate": 1})
    with pytest.raises(ValueError, match="without tracker='adaptive'"):
        duct_cleaning("reproduction", contact_sensing=True)
    with pytest.raises(ValueError, match="unknown adaptation_torque 'measured'"):
        duct_cleaning("reproduction", tracker="adaptive", load_model=0.0,
                      adaptation_torque="measured")
    with pytest.raises(Exception, match="estimator: unknown parameter 'gamma'"):
        duct_cleaning("reproduction", tracker="adaptive", load_model=0.0,
                      estimator={"gamma": 3.0})
    with pytest.raises(Exception, match="estimator: parameter 'rate' = -1.0"):
        duct_cleaning("reproduction", tracker="adaptive", load_model=0.0,
                      estimator={"rate": -1.0})


def test_scenario_wiring_shares_the_beliefs_and_the_platform():
    loop = duct_cleaning("reproduction", tracker="adaptive", load_model=0.0,
                         brush={"dw": 0.01}, platform={"v_eps": 0.004},
                         estimator={"D_Y": 0.33})
    est = loop["estimator"].block
    assert est["dw"] == 0.01 and est["D_Y"] == 0.33 and est["v_eps"] == 0.004
    assert loop["observer"].block["K"] == loop["adaptation"].block["K"] == study.K
    sources = {c.target: c.source for c in loop.connections}
    assert sources[("platform", "dFz")] == ("brush", "dFz")
    for comp in ("tracker", "observer", "adaptation"):
        assert sources[(comp, "dFz")] == ("estimator", "dFz")
    assert sources[("observer", "tau")] == ("tracker", "tau_cmd")
    assert sources[("adaptation", "tau")] == ("motor", "tau")
    assert sources[("estimator", "residual")] == ("adaptation", "load_estimate")
    assert loop["tracker"].block["load_model"] == 1.0 == loop["observer"].block["load_model"]
    one = duct_cleaning("reproduction", tracker="adaptive", load_model=0.0,
                        adaptation_torque="command", contact_sensing=True)
    sources = {c.target: c.source for c in one.connections}
    assert "adaptation" not in one.components
    assert sources[("estimator", "residual")] == ("observer", "load_estimate")
    assert sources[("estimator", "sensed_case")] == ("brush", "contact_case")
    assert sources[("estimator", "sensed_L_x")] == ("brush", "L_x")


def test_force_variation_scales_the_loads_exactly():
    var = BrushForceVariation(depth=0.2, frequency=0.1)
    u = var.input_vector({"dFz_in": [1.0, -2.0, 3.0, 4.0], "dFy_in": [0.5, 0.0, -1.0, 2.0]})
    for t in (0.0, 2.5, 7.5):
        y = var.outputs_of(t, [], u)
        scale = 1 + 0.2 * np.sin(2 * np.pi * 0.1 * t)
        np.testing.assert_allclose(y[var.output_slices["dFz"]], scale * u[:4], rtol=1e-15)
        np.testing.assert_allclose(y[var.output_slices["dFy"]], scale * u[4:], rtol=1e-15)
    loop = duct_cleaning("reproduction", tracker="paper", force_variation={"depth": 0.1})
    sources = {c.target: c.source for c in loop.connections}
    assert sources[("platform", "dFz")] == ("variation", "dFz")
    assert sources[("tracker", "dFz")] == ("variation", "dFz")  # told the varying load
    with pytest.raises(Exception, match="variation: parameter 'depth' = 1.0"):
        duct_cleaning("reproduction", force_variation={"depth": 1.0})


def test_cli_runs_the_adaptive_tracker(tmp_path, capsys):
    from cosim.cli import main
    code = main(["run", "duct-cleaning", "--tracker", "adaptive", "--tracker-ignores-load",
                 "--stop", "20", "--out", str(tmp_path)])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["tracker"] == "adaptive, load unknown"
    assert code == 0 and summary["status"] == "ok", summary["reasons"]
    assert max(summary["max_error_x_mm_after_10s"], summary["max_error_y_mm_after_10s"]) < 1
    capsys.readouterr()
    assert main(["run", "duct-cleaning", "--tracker", "adaptive", "--stop", "1",
                 "--out", str(tmp_path / "b")]) == 2
    assert "--tracker-ignores-load" in capsys.readouterr().err


@pytest.mark.slow
def test_monte_carlo_meets_the_robustness_target():
    """200 draws of the plant's m, I, mu_x, mu_y, d (+-20 %) on Dask: 95 % within 4 mm."""
    summary = study.mc_summary(study.monte_carlo())
    assert summary["draws"] == 200 and summary["failed"] == 0
    assert summary["within"] >= 95.0


@pytest.mark.needs_cc
def test_exported_adaptive_loop_in_fmpy_equals_the_compiled_engine(tmp_path):
    loop = duct_cleaning("reproduction", F_s=50.0, load_model=0.0, tracker="adaptive")
    names = ["tracker.error", "estimator.F_s_estimate", "observer.load_estimate",
             "platform.position", "motor.tau", "platform.traction_use"]
    reference = fmpy_run_of_the_exported_loop_matches_compiled(loop, names,
                                                                tmp_path / "adaptive_loop.fmu")
    assert reference["estimator.F_s_estimate[2]"][-1] > 45.0  # it did adapt
