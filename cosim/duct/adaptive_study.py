"""The adaptive tracker study (docs/tracker-adaptive.md): every number and figure of that page.

The tracker of ``duct_cleaning(..., tracker="adaptive")``: the paper's tracker and the load
observer fed the brush loads of a :class:`~blocks.brush_estimator.BrushLoadEstimator` (the
load's timing and shape from the arm's motion and the duct, its magnitudes adapted). Each
``*_block`` function returns the Markdown of one generated block of the page, registered with
:mod:`cosim.duct.docs` as ``adaptive-NAME``; runs as in :mod:`cosim.duct.observer_study`
(preset ``reproduction``, 60 s, 1 ms step, compiled engine, errors after the 10 s transient,
feasibility over the whole run) and with its machinery (cached cases, refinements).
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from blocks.brush import BrushArmLoad
from blocks.brush_estimator import BrushLoadEstimator
from blocks.platform_model import PAPER_PLATFORM

from . import observer_study as obs
from .tables import generated
from .metrics import summarize
from .scenarios import (ADAPTIVE_OBSERVER, DURATION, RECORD, TRANSIENT, duct_cleaning,
                        straight_line_point)

PRESET, ENGINE, STEP, F_S, TARGET = obs.PRESET, obs.ENGINE, obs.STEP, obs.F_S, obs.TARGET
QUICK_STOP = obs.QUICK_STOP
#: the design's gains (the scenario's and the block's defaults; the blocks below say why)
K = ADAPTIVE_OBSERVER["K"]
RATE = BrushLoadEstimator().parameters["rate"].default
BIAS_RATE = BrushLoadEstimator().parameters["bias_rate"].default
OBSERVER_K = obs.BANDWIDTH  # the first design's bandwidth
T_MOTOR = 0.02  # s, the motor lag of the tolerance cases
RECORD_ADAPTIVE = obs.STUDY_RECORD + ["estimator.F_s_estimate", "estimator.bias_estimate",
                                      "observer.load_estimate", "adaptation.load_estimate"]
#: the variation of the plant's brush force in the robustness cases: 50 N +- 20 % at 0.1 Hz
VARIATION = (("depth", 0.2), ("frequency", 0.1))
VARIED_FORCE = 40.0  # N: the mean of the rate table's varying force (peak 48 N)

DEFAULTS = dict(tracker="adaptive", F_s=F_S, K=None, rate=None, beliefs=(), variation=(),
                load_model=None, v_eps=None, motor_lag=False, substeps=1, engine=ENGINE,
                step=STEP, stop=DURATION, adaptation_torque="applied", plant=(),
                contact_sensing=False)


# -- runs -----------------------------------------------------------------------------------------
def full_case(case: dict) -> dict:
    """A case with every default filled in: ``tracker`` 'adaptive', 'observer' (the first
    design) or 'paper'; ``K`` [1/s] (None: the tracker's default), ``rate`` [1/s],
    ``beliefs`` ((name, value) pairs of the estimator's), ``variation`` ((name, value) pairs
    of a BrushForceVariation of the plant's load), ``plant`` ((name, value) pairs of the
    plant's parameters only), ``contact_sensing`` (the estimator's option), ``load_model``
    (None: 1 for the paper's tracker, else 0), and the run's ``v_eps``, ``motor_lag``,
    ``substeps``, ``engine``, ``step``, ``stop``."""
    unknown = set(case) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown case keys {', '.join(sorted(unknown))}; known: "
                         f"{', '.join(DEFAULTS)}")
    full = {**DEFAULTS, **case}
    if full["tracker"] not in ("adaptive", "observer", "paper"):
        raise ValueError(f"unknown tracker {full['tracker']!r}")
    if full["load_model"] is None:
        full["load_model"] = 1.0 if full["tracker"] == "paper" else 0.0
    if full["K"] is None and full["tracker"] != "paper":
        full["K"] = K if full["tracker"] == "adaptive" else OBSERVER_K
    if full["tracker"] != "adaptive":
        full.update(rate=None, beliefs=(), adaptation_torque=None, contact_sensing=None)
    elif full["rate"] is None:
        full["rate"] = RATE
    if full["v_eps"] is None:
        full["v_eps"] = PAPER_PLATFORM["v_eps"]
    return full


def case_key(case: dict) -> tuple:
    """A hashable key of a case (this study's: never equal to an observer-study key)."""
    return ("adaptive-study", *sorted(full_case(case).items()))


def build(case: dict):
    """The duct-cleaning loop of a case (:func:`full_case`)."""
    c = full_case(case)
    kind = c["tracker"]
    system = duct_cleaning(
        PRESET, F_s=c["F_s"], load_model=c["load_model"], motor_lag=c["motor_lag"],
        tracker=kind, substeps=c["substeps"], platform={"v_eps": c["v_eps"]},
        observer=None if kind == "paper" else {"K": c["K"]},
        estimator=None if kind != "adaptive" else {**dict(c["beliefs"]), "rate": c["rate"]},
        adaptation_torque=c["adaptation_torque"] or "applied",
        force_variation=dict(c["variation"]) if c["variation"] else None,
        contact_sensing=bool(c["contact_sensing"]))
    if c["plant"]:
        system.set_parameters("platform", **dict(c["plant"]))
    return system


def record_of(system) -> list:
    """What a study run records: STUDY_RECORD and the adaptive loop's signals it has."""
    return obs.STUDY_RECORD + [n for n in RECORD_ADAPTIVE[len(obs.STUDY_RECORD):]
                               if n.split(".")[0] in system.components]


def run_case(case: dict) -> dict:
    """Build, run and evaluate one case (:func:`cosim.duct.observer_study.evaluate`), plus the
    largest traction use before and after the transient and, for the adaptive tracker, the
    magnitudes a = (wall, top) [N] and the bias b = (p1, p2) [N] at the end."""
    c = full_case(case)
    system = build(c)
    result, failed = obs.simulate(system, stop=c["stop"], step=c["step"], engine=c["engine"],
                                  record=record_of(system))
    out = obs.evaluate(system, result, failed)
    if len(result) and not math.isnan(out.get("err_x", math.nan)):
        use = obs.series(result, "platform.traction_use", 4).max(axis=0)
        late = result["time"] >= TRANSIENT - 1e-9
        out["startup_traction"] = float(use[~late].max())
        out["steady_traction"] = float(use[late].max())
        if c["tracker"] == "adaptive":
            out["a_wall"] = float(result["estimator.F_s_estimate[1]"][-1])
            out["a_top"] = float(result["estimator.F_s_estimate[2]"][-1])
            out["bias"] = tuple(float(result[f"estimator.bias_estimate[{i}]"][-1])
                                for i in (1, 2))
    return out


def run_cases(cases, workers=2):
    """:func:`run_case` of each case (cached, on ``workers`` processes)."""
    return obs.run_cases(cases, workers, run_case, case_key)


def run_converged(cases, workers=2):
    """Each case with its refinements (step / 2, v_eps / 2) and the worst changes."""
    return obs.run_converged(cases, workers, run_case, case_key)


def rows(cases, quick, converge=True, workers=2):
    """Run the cases: full, with the refinements; quick: 12 s, no refinement."""
    if quick:
        return run_cases([{**c, "stop": QUICK_STOP} for c in cases], workers=1)
    return run_converged(cases, workers) if converge else run_cases(cases, workers)


# -- Markdown helpers -----------------------------------------------------------------------------
def describe(case: dict) -> str:
    """A short name of a case's tracker."""
    c = full_case(case)
    if c["tracker"] == "paper":
        return f"paper, load {'known' if c['load_model'] else 'unknown'}"
    if c["tracker"] == "observer":
        return f"observer K = {c['K']:g} 1/s (first design), load unknown"
    return f"adaptive K = {c['K']:g} 1/s, rate {c['rate']:g} 1/s, load unknown"


def note(quick: bool, force: bool = True) -> str:
    """What the runs of a table are."""
    stop = QUICK_STOP if quick else DURATION
    return (f"(preset `{PRESET}`, {f'F_s = {F_S:g} N, ' if force else ''}{stop:g} s, step "
            f"{STEP * 1e3:g} ms, {ENGINE} engine{'; quick variant' if quick else ''})")


def err(row) -> float:
    """``max(|e_x|, |e_y|)`` after the transient [mm]."""
    return obs.max_error(row)


def converged_errors(row) -> bool:
    """Both errors moved by less than 5 % under each refinement."""
    return row["worst"]["err_x"] < 1 and row["worst"]["err_y"] < 1


def verdict_cell(row, key="status") -> str:
    """'yes' / '**no**' whether ``key`` (default: the status) survived the refinements;
    '-' for a row without refinements."""
    if "worst" not in row:
        return "-"
    if key == "errors":
        return "yes" if converged_errors(row) else "**no**"
    return "yes" if row["worst"].get(key, math.inf) < 1 else "**no**"


def status_cell(row) -> str:
    """The status, and the refinements' if they differ."""
    text = row.get("status", "-")
    others = {o.get("status") for o in row.get("refined", {}).values()} - {text}
    return text if not others else f"{text} ({', '.join(sorted(others))} refined)"


def always_ok(row) -> bool:
    """Status ok in the run and in each of its refinements."""
    return row["status"] == "ok" and all(o.get("status") == "ok"
                                         for o in row.get("refined", {}).values())


def g2(value) -> str:
    """A number with two decimals, three significant digits from 1000 on ('-' for None or
    NaN): a lifted wheel still driven reads a traction use of order 1e5."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.2f}" if abs(value) < 1000 else f"{value:.3g}"


# -- the quick check ------------------------------------------------------------------------------
def quick_block(quick=True) -> str:
    """One 12 s run of the adaptive loop at 50 N: what the default test suite recomputes."""
    row = run_case({"stop": QUICK_STOP})
    return (f"Quick check (one {QUICK_STOP:g} s run, {describe({})}, {F_S:g} N, {ENGINE} "
            f"engine, step {STEP * 1e3:g} ms): max \\|e_x\\| = {row['err_x']:.3f} mm, max "
            f"\\|e_y\\| = {row['err_y']:.3f} mm between {TRANSIENT:g} and {QUICK_STOP:g} s; "
            f"max traction use {row['traction_max']:.3f} over the run; status "
            f"{row['status']}; magnitudes at the end {row['a_wall']:.2f} N (wall), "
            f"{row['a_top']:.2f} N (top), bias at the end {row['bias'][0]:.4f} N (p1), "
            f"{row['bias'][1]:.4f} N (p2).")


# -- the 50 N target and the comparison -----------------------------------------------------------
HEADLINE = [{}, {"tracker": "observer"}, {"tracker": "paper"},
            {"tracker": "paper", "load_model": 0.0}]
HEADLINE_KEYS = ("err_x", "err_y", "peak_torque", "limit_pct", "min_N", "min_p1",
                 "traction_max", "slip_pct", "status")


def headline_block(quick=False) -> str:
    """The 50 N target: the adaptive tracker next to the first observer and the paper's."""
    found = rows(HEADLINE, quick)
    header = ["tracker", *(obs.COLUMNS[k][0] for k in HEADLINE_KEYS),
              "error change, step / 2 / v_eps / 2 [%]", "numbers that moved > 5 %"]
    body = []
    for case, row in zip(HEADLINE, found):
        cells = [obs.format_value(row.get(k), k) for k in HEADLINE_KEYS[:-1]]
        moved = "-"
        if "worst" in row:
            bad = [obs.COLUMNS[k][0].split(" [")[0] for k in HEADLINE_KEYS
                   if not row["worst"].get(k, math.inf) < 1]
            moved = ", ".join(bad) or "none"
        body.append([describe(case), *cells, status_cell(row),
                     _changes(row), moved])
    a = found[0]
    text = (f"With the load unknown the adaptive tracker's max error is {err(a):.2f} mm "
            f"({'within' if err(a) <= TARGET * 1e3 else 'NOT within'} 4 mm, "
            f"{'within' if err(a) <= 1 else 'NOT within'} the 1 mm aim), its largest traction "
            f"use {a['traction_max']:.2f} (status {a['status']}); the first observer "
            f"{err(found[1]):.2f} mm at a traction use of {found[1]['traction_max']:.2f} "
            f"({found[1]['status']}); the paper's tracker given the load {err(found[2]):.2f} mm, "
            f"{found[2]['traction_max']:.2f} ({found[2]['status']}).")
    return obs.markdown_table(header, body) + "\n\n" + note(quick) + "\n\n" + text


def _changes(row) -> str:
    if "refined" not in row:
        return "-"
    return " / ".join(f"{100 * max(obs.relative(row, o, k) for k in ('err_x', 'err_y')):.1f}"
                      for o in row["refined"].values())


# -- the run figure -------------------------------------------------------------------------------
RUN_CASES = [("adaptive, load unknown", {}),
             ("observer (first design), load unknown", {"tracker": "observer"}),
             ("paper, load known", {"tracker": "paper"})]


def run_figure_block(quick=False, figures=None) -> str:
    """The three trackers on the same 50 N run: error, traction use, the magnitudes' start."""
    stop = QUICK_STOP if quick else DURATION
    runs = {}
    for name, case in RUN_CASES:
        system = build(case)
        runs[name] = obs.simulate(system, stop=stop, record=record_of(system))[0]
    res = runs["adaptive, load unknown"]
    t = res["time"]
    a = obs.series(res, "estimator.F_s_estimate", 2)
    settled = {}
    for i, which in enumerate(("wall", "top")):
        off = np.abs(a[i] - F_S) > 0.01 * F_S
        settled[which] = float(t[np.flatnonzero(off)[-1] + 1]) if off.any() else 0.0
    if figures is not None:
        _run_figure(runs, Path(figures) / "adaptive-run.png", stop)
    uses = {n: float(obs.series(r, "platform.traction_use", 4).max()) for n, r in runs.items()}
    return (f"On the same run {note(quick)} the largest traction use is "
            + ", ".join(f"{u:.2f} ({n})" for n, u in uses.items()) + ". The adaptive "
            f"tracker's magnitudes start at 0 and stay within 1 % of the true {F_S:g} N from "
            f"{settled['wall']:.2f} s (wall) and {settled['top']:.2f} s (top) on; the arm "
            f"first reaches the top at {first_top_contact():.2f} s, with the top's magnitude "
            f"predicted from the wall's.")


def _run_figure(runs, path, stop):
    plt = obs.pyplot()
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    colors = {"adaptive, load unknown": "C1", "observer (first design), load unknown": "C0",
              "paper, load known": "C2"}
    # the adaptive tracker last and dashed: it lies on the paper's tracker given the load
    order = list(runs)[1:] + list(runs)[:1]
    style = {name: ("--" if name.startswith("adaptive") else "-") for name in runs}
    a = ax[0, 0]
    for name in order:
        res = runs[name]
        e = np.maximum(np.abs(res["tracker.error[1]"]), np.abs(res["tracker.error[2]"]))
        a.semilogy(res["time"], np.maximum(e * 1e3, 1e-4), style[name], color=colors[name],
                   lw=0.8, label=name)
    a.axhline(TARGET * 1e3, color="k", ls="--", lw=1, label="4 mm")
    a.axvspan(0, TRANSIENT, color="grey", alpha=0.15, label="start-up (not judged)")
    a.set_xlim(0, stop), a.set_xlabel("time [s]"), a.set_ylabel("max(|e_x|, |e_y|) [mm]")
    a.set_title("(a) tracking error, 50 N brush"), a.legend(fontsize=7)
    a = ax[0, 1]
    t0 = TRANSIENT
    for name in order:
        res = runs[name]
        m = (res["time"] >= t0) & (res["time"] < t0 + 1.0)
        use = obs.series(res, "platform.traction_use", 4).max(axis=0)
        a.plot(res["time"][m], use[m], style[name], color=colors[name], lw=1.0, label=name)
    a.axhline(1.0, color="k", ls="--", lw=1, label="friction limit")
    a.set_xlabel("time [s]"), a.set_ylabel("max traction use over the wheels")
    a.set_title(f"(b) traction use, {t0:g}-{t0 + 1:g} s"), a.legend(fontsize=7)
    res = runs["adaptive, load unknown"]
    m = res["time"] < 2.0
    a = ax[1, 0]
    for i, which in enumerate(("wall (CASE I)", "top (CASE II)")):
        a.plot(res["time"][m], res[f"estimator.F_s_estimate[{i + 1}]"][m], lw=1.2,
               label=f"magnitude a, {which}")
    a.axhline(F_S, color="k", ls=":", lw=1, label=f"true F_s = {F_S:g} N")
    a2 = a.twinx()
    a2.plot(res["time"][m], res["brush.contact_case"][m], color="grey", lw=0.6)
    a2.set_ylabel("contact case (grey)"), a2.set_yticks([1, 2])
    a.set_xlabel("time [s]"), a.set_ylabel("[N]"), a.legend(fontsize=7, loc="lower right")
    a.set_title("(c) the magnitudes adapt (start)")
    a = ax[1, 1]
    m = res["time"] < 2.0
    for i in (1, 2):
        a.plot(res["time"][m], res[f"adaptation.load_estimate[{i}]"][m], lw=0.8,
               label=f"residual along p{i}")
    a.set_xlabel("time [s]"), a.set_ylabel("generalized force [N]")
    a.set_title("(d) what the estimate still misses (adaptation observer)")
    a.legend(fontsize=7)
    obs.save_figure(fig, ax, f"preset '{PRESET}', {ENGINE} engine, F_s = {F_S:g} N: the "
                    f"adaptive tracker next to the first observer and the paper's", path)


# -- linear analysis ------------------------------------------------------------------------------
def linear_loop(case: dict, t=obs.WALL):
    """The loop of a case linearized on the straight line (preset 'exact', no brush load at
    the point, the arm at t [s]); a control.StateSpace to the tracking error."""
    c = full_case(case)
    system = duct_cleaning(
        "exact", F_s=0.0, load_model=c["load_model"], motor_lag=c["motor_lag"],
        tracker=c["tracker"], platform={"v_eps": c["v_eps"]},
        observer=None if c["tracker"] == "paper" else {"K": c["K"]},
        estimator={"rate": c["rate"]} if c["tracker"] == "adaptive" else None)
    return system.linearize(straight_line_point(system, t), outputs=obs.ERROR)


def rightmost(case: dict, t=obs.WALL) -> complex:
    """The linearized loop's pole with the largest real part [1/s], leaving out the adaptive
    loop's exact zeros (the magnitude of the case the arm is not in holds; the active one
    trades with the bias along the regressor: poles_block)."""
    p = obs.poles(linear_loop(case, t))
    if full_case(case)["tracker"] == "adaptive":
        p = np.delete(p, np.argsort(np.abs(p))[:ZERO_POLES])
    return complex(p[np.argmax(p.real)])


def format_pole(z: complex) -> str:
    """A pole as text: '-3.000', or '-0.500 +/- 4.97j' for a conjugate pair [1/s]."""
    return f"{z.real:+.3f} +/- {abs(z.imag):.2f}j" if abs(z.imag) > 1e-9 else f"{z.real:+.3f}"


#: the adaptive loop's poles at 0 linearized at a fixed time: the magnitude of the case the arm
#: is not in, and the active magnitude's trade with the bias along the regressor
ZERO_POLES = 2 if BIAS_RATE > 0 else 1


def adaptation_poles(K_=K, rate=RATE, bias_rate=BIAS_RATE):
    """Roots of s^2 + (K + nu) s + K (lambda + nu): the active magnitude, the residual and the
    bias along the regressor, besides 0 (derivation on the page)."""
    return np.roots([1.0, K_ + bias_rate, K_ * (rate + bias_rate)])


def poles_block(quick=False) -> str:
    """The linearized loops' poles; the exact-model adaptive loop against the analytic set."""
    cases = [("paper, exact model", {"tracker": "paper"}),
             (f"observer K = {OBSERVER_K:g} (first design)", {"tracker": "observer"}),
             (f"adaptive, arm on the wall (t = {obs.WALL:g} s)", {}),
             (f"adaptive, arm on the top (t = {obs.TOP:g} s)", {"_t": obs.TOP})]
    if not quick:
        cases += [("paper, 20 ms motor lag", {"tracker": "paper", "motor_lag": True}),
                  ("observer K = 300, 20 ms motor lag", {"tracker": "observer",
                                                          "motor_lag": True}),
                  (f"adaptive K = {K:g}, 20 ms motor lag", {"motor_lag": True})]
    body, found = [], {}
    for name, case in cases:
        case = dict(case)
        t = case.pop("_t", obs.WALL)
        p = obs.poles(linear_loop(case, t))
        found[name] = p
        body.append([name, obs.format_poles(p)])
    designed = np.roots([1, 4, 28, 75])
    expected = np.concatenate([designed, designed, [-K] * 3, adaptation_poles(),
                               [0.0] * ZERO_POLES, [-BIAS_RATE] if BIAS_RATE > 0 else []])
    gaps = [obs.pole_distance(found[n], expected) for n in list(found)[2:4]]
    z = adaptation_poles()
    return (obs.markdown_table(["loop (linearized on the straight line, preset `exact`, no "
                                "brush load)", "poles [1/s]"], body) + "\n\n"
            f"The adaptive loop with the exact model has the designed poles twice, the two "
            f"observers' at -K = -{K:g} (three of their four: the fourth pairs with the active "
            f"magnitude and the bias along the regressor), the pair s^2 + (K + nu) s + "
            f"K (lambda + nu) = 0 at {z[0].real:.2f} and {z[1].real:.2f} 1/s (K = {K:g}, "
            f"lambda = {RATE:g}, nu = {BIAS_RATE:g} 1/s), -nu = -{BIAS_RATE:g} (the bias "
            f"across the regressor), and 0 twice: the magnitude of the case the arm is not in "
            f"holds, and at a fixed time the active magnitude and the bias trade along the "
            f"regressor (the design section: the regressor's turn between the cases removes "
            f"it). Largest distance from that set: "
            f"{max(gaps):.1e} 1/s (arm on the wall and on the top).")


# -- the bias estimate ----------------------------------------------------------------------------
def regressor(estimator, t: float, v_body, a) -> tuple:
    """The regressor phi(p, t) [N per N] of the active case and its index (0 wall, 1 top),
    read from a BrushLoadEstimator block's own derivatives: with the bias at 0 a unit residual
    e_i moves the active magnitude at w_i = lambda phi_i / ``|phi|^2``, so phi = lambda w / ``|w|^2``
    (needs lambda > 0 and t past the first half period, where one magnitude moves)."""
    rate = estimator.parameter_values()["rate"]
    x = np.array([a[0], a[1], 0.0, 0.0])
    d = np.array([estimator.derivatives(t, x, estimator.input_vector(
        {"v_body": list(v_body), "residual": e}))[:2] for e in ([1.0, 0.0], [0.0, 1.0])])
    active = int(np.argmax(np.abs(d).sum(axis=0)))
    w = d[:, active]
    return rate * w / float(w @ w), active


def error_model(phi, active: int, K_: float, rate: float, bias_rate: float) -> np.ndarray:
    """A of the estimate's error dynamics z' = A z, z = (a*_wall - a_wall, a*_top - a_top, r,
    b) [N], exact model: r' = K (e_c phi - r), e_c' = -lambda phi.(r - b) / ``|phi|^2`` (the other
    magnitude holds), b' = nu (r - b)."""
    A = np.zeros((6, 6))
    A[2:4, active] = K_ * np.asarray(phi)
    A[2:4, 2:4] = -K_ * np.eye(2)
    g = rate * np.asarray(phi) / float(np.dot(phi, phi))
    A[active, 2:4], A[active, 4:6] = -g, g
    A[4:6, 2:4], A[4:6, 4:6] = bias_rate * np.eye(2), -bias_rate * np.eye(2)
    return A


def floquet_exponents(estimator, times, v_body, a, K_=K) -> np.ndarray:
    """Floquet exponents [1/s] of :func:`error_model` over the samples ``times`` (one arm
    period after the transient, the recorded body velocities ``v_body`` (2 x n) and magnitudes
    ``a`` (2 x n)), A held over each sample interval: log|eig(monodromy)| / period, largest
    first."""
    from scipy.linalg import expm
    pars = estimator.parameter_values()
    monodromy = np.eye(6)
    for i in range(len(times)):
        h = (times[i + 1] if i + 1 < len(times) else times[0] + pars["period"]) - times[i]
        phi, active = regressor(estimator, times[i], v_body[:, i], a[:, i])
        monodromy = expm(error_model(phi, active, K_, pars["rate"], pars["bias_rate"]) * h) \
            @ monodromy
    eig = np.linalg.eigvals(monodromy)
    return np.sort(np.log(np.abs(eig)) / pars["period"])[::-1]


def slowest_exponent(bias_rate: float = BIAS_RATE) -> float:
    """The slowest Floquet exponent [1/s] of the exact-model error model at ``bias_rate``,
    over the arm period after the transient of the 50 N run."""
    system, res = exact_bias_run(stop=TRANSIENT + 1.5, beliefs=(("bias_rate", bias_rate),))
    est = system.components["estimator"].block
    t = res["time"]
    one = (t >= TRANSIENT - 1e-9) & (t < TRANSIENT + est.parameter_values()["period"] - 1e-9)
    return float(floquet_exponents(est, t[one], obs.series(res, "platform.v_body", 2)[:, one],
                                   obs.series(res, "estimator.F_s_estimate", 2)[:, one])[0])


def decay_rate(times, values, start: float, stop: float) -> float:
    """The least-squares rate [1/s] of log|values| between ``start`` and ``stop`` [s]."""
    sel = (times >= start) & (times <= stop)
    return float(-np.polyfit(times[sel], np.log(np.abs(values[sel])), 1)[0])


BIAS_STOP = 20.0  # s: the bias table's runs (errors judged after the 10 s transient)
BIAS_FIT = (5.0, 15.0)  # s: where the exact-model bias decay is fitted
BIAS_PLANTS = ((), (("m", 0.8),), (("mu_x", 1.2),), (("mu_y", 0.8),), (("d", 0.8),))


def exact_bias_run(stop=BIAS_STOP, **case):
    """The adaptive loop at 50 N with the plant nominal: (system, result) with the bias and
    magnitudes recorded."""
    system = build({"stop": stop, **case})
    result, failed = obs.simulate(system, stop=stop, record=record_of(system))
    if failed:
        raise RuntimeError(f"the exact-model adaptive run failed: {failed}")
    return system, result


def regressor_directions(estimator, times, v_body, a) -> dict:
    """The regressor's unit vector u in (p1, p2) (sign chosen with u_p1 >= 0), averaged over
    the samples of each contact: 'left wall', 'top', 'right wall' (the wall's sides by the
    sign of u_p2, which the brush's yaw moment flips); values (u, share of the samples)."""
    groups: dict = {}
    for i, ti in enumerate(times):
        phi, active = regressor(estimator, ti, v_body[:, i], a[:, i])
        u = phi / np.linalg.norm(phi)
        u = -u if u[0] < 0 else u
        name = "top" if active else ("left wall" if u[1] > 0 else "right wall")
        groups.setdefault(name, []).append(u)
    return {n: (np.mean(us, axis=0), len(us) / len(times)) for n, us in groups.items()}


def settled_from(times, values, target, tol=0.01) -> float:
    """The time [s] from which ``values`` stay within ``tol`` (relative) of ``target``."""
    off = np.abs(values - target) > tol * abs(target)
    return float(times[np.flatnonzero(off)[-1] + 1]) if off.any() else float(times[0])


def bias_block(quick=False) -> str:
    """The bias estimate: its decay with the plant nominal against the error model's Floquet
    exponents, the regressor's turn that makes it converge, its cost in the start-up, and what
    it takes up with the plant off its model; the Monte Carlo at several bias rates."""
    system, res = exact_bias_run()
    est = system.components["estimator"].block
    t = res["time"]
    b = obs.series(res, "estimator.bias_estimate", 2)
    a = obs.series(res, "estimator.F_s_estimate", 2)
    period = est.parameter_values()["period"]
    one = (t >= TRANSIENT - 1e-9) & (t < TRANSIENT + period - 1e-9)
    v_one = obs.series(res, "platform.v_body", 2)[:, one]
    exps = floquet_exponents(est, t[one], v_one, a[:, one])
    measured = decay_rate(t, np.linalg.norm(b, axis=0), *BIAS_FIT)
    directions = regressor_directions(est, t[one], v_one, a[:, one])
    _, plain = exact_bias_run(beliefs=(("bias_rate", 0.0),))
    start = {name: (settled_from(r["time"], r["estimator.F_s_estimate[1]"], F_S),
                    settled_from(r["time"], r["estimator.F_s_estimate[2]"], F_S),
                    float(obs.series(r, "platform.traction_use", 4)[
                        :, r["time"] < TRANSIENT].max()))
             for name, r in (("with", res), ("without", plain))}
    pair, pair_0 = adaptation_poles(), adaptation_poles(bias_rate=0.0)
    cases = [{"plant": tuple((n, f * PAPER_PLATFORM[n]) for n, f in plant), "rate": RATE,
              "stop": BIAS_STOP, **({"beliefs": (("bias_rate", nu),)} if nu != BIAS_RATE
                                    else {})}
             for plant in BIAS_PLANTS for nu in (0.0, BIAS_RATE)]
    found = run_cases(cases)
    body = []
    for c, r in zip(cases, found):
        plant = ", ".join(f"{n} {v / PAPER_PLATFORM[n] - 1:+.0%}" for n, v in c["plant"]) \
            or "nominal"
        nu = dict(c.get("beliefs", ())).get("bias_rate", BIAS_RATE)
        bias = f"{r['bias'][0]:.2f} / {r['bias'][1]:.2f}" if nu else "-"
        body.append([plant, f"{nu:g}", f"{err(r):.2f}", g2(r["traction_max"]), r["status"],
                     f"{r['a_wall']:.2f} / {r['a_top']:.2f}", bias])
    turn = "; ".join(f"{n} ({u[0]:.2f}, {u[1]:+.2f}), {100 * share:.0f} % of the period"
                     for n, (u, share) in sorted(directions.items()))
    return (f"With the plant nominal ({BIAS_STOP:g} s run, {describe({})}, bias rate nu = "
            f"{BIAS_RATE:g} 1/s, {F_S:g} N) the bias falls from its largest "
            f"{np.abs(b).max():.3f} N to {np.abs(b[:, -1]).max():.1e} N at {t[-1]:g} s and the "
            f"magnitudes end at {a[0, -1]:.4f} N (wall), {a[1, -1]:.4f} N (top): |b| decays at "
            f"{measured:.3f} 1/s (fitted between {BIAS_FIT[0]:g} and {BIAS_FIT[1]:g} s); the "
            f"error model's slowest Floquet exponent over the arm period from {TRANSIENT:g} s "
            f"is {exps[0]:.3f} 1/s (all: " + ", ".join(f"{e:.2f}" for e in exps) + " 1/s). "
            f"The regressor's direction over that period (unit vector in (p1, p2)): {turn}. "
            f"The price in the start-up, with the bias and without it (nu = 0): the wall's "
            f"magnitude within 1 % of {F_S:g} N from {start['with'][0]:.2f} s on against "
            f"{start['without'][0]:.2f} s, the top's from {start['with'][1]:.2f} s against "
            f"{start['without'][1]:.2f} s; the start-up's largest traction use "
            f"{start['with'][2]:.2f} against {start['without'][2]:.2f}; the magnitude's pair "
            f"at a fixed time {pair[0].real:.1f}, {pair[1].real:.1f} 1/s against "
            f"{pair_0[0].real:.1f}, {pair_0[1].real:.1f} 1/s.\n\n"
            + obs.markdown_table(["plant", "bias rate nu [1/s]", "max error [mm]",
                                  "max traction use", "status",
                                  "magnitudes at the end, wall / top [N]",
                                  "bias at the end, p1 / p2 [N]"], body)
            + f"\n\n(preset `{PRESET}`, F_s = {F_S:g} N, {BIAS_STOP:g} s, step "
              f"{STEP * 1e3:g} ms, {ENGINE} engine; errors after {TRANSIENT:g} s; the plant's "
              f"parameter off, the models nominal; nu = 0: no bias estimate.)\n\n"
            + bias_rate_table())


BIAS_RATES = (0.0, 0.2, 0.5, 1.0, 2.0, 5.0)  # 1/s: the Monte Carlo of the bias-rate table


def bias_rate_table() -> str:
    """The Monte Carlo (the robustness section's draws) at each bias rate, with the slowest
    Floquet exponent of the exact-model error model at that rate."""
    body = []
    for nu in BIAS_RATES:
        # the design's is the robustness section's run (generated before this block)
        known = _MC.get(False, {}).get("base") if nu == BIAS_RATE else None
        s = known or mc_summary(monte_carlo(bias_rate=nu))
        slowest = f"{slowest_exponent(nu):.3f}" if nu > 0 else "-"
        body.append([f"{nu:g}" + (" (the design)" if nu == BIAS_RATE else ""),
                     f"{s['within']:.1f}", f"{s['feasible']:.1f}", f"{s['both']:.1f}",
                     f"{s['p95']:.2f}", f"{s['max']:.2f}", slowest])
    return (obs.markdown_table(["bias rate nu [1/s]", "draws within 4 mm [%]",
                                "draws with status ok [%]", "both [%]",
                                "95th percentile of the max error [mm]", "worst [mm]",
                                "slowest Floquet exponent, plant exact [1/s]"], body)
            + f"\n\n({MC_DRAWS} draws, seed {MC_SEED}, as in the robustness section; nu = 0: "
              f"no bias estimate, the design before it.)")


# -- bandwidth and rate ---------------------------------------------------------------------------
BANDWIDTHS = (50.0, 100.0, 150.0, 200.0, 300.0)


def bandwidth_block(quick=False) -> str:
    """The momentum observer's K in the adaptive tracker: without lag, with the 20 ms lag
    (nonlinear and linearized, at v_eps and v_eps / 2), sampled at 1 ms; the torque noise."""
    Ks = (K,) if quick else BANDWIDTHS
    variants = [{}, {"motor_lag": True}, {"engine": "cosim"}]
    found = rows([{"K": k, **v} for k in Ks for v in variants], quick)
    v_eps = PAPER_PLATFORM["v_eps"]
    header = ["K [1/s]", "max error [mm]", "max traction use", "status",
              "20 ms lag: max error [mm]", "with v_eps / 2 [mm]",
              "lag, linearized: rightmost pole [1/s]", "at v_eps / 2 [1/s]",
              "sampled at 1 ms: max error [mm]", "max traction use", "status",
              "torque per 1 mm/s of p1 / p2 error [N m]"]
    body, passing = [], []
    for i, k in enumerate(Ks):
        plain, lag, sampled = found[3 * i:3 * i + 3]
        poles_ = [rightmost({"K": k, "motor_lag": True, "v_eps": w}) for w in
                  ((v_eps,) if quick else (v_eps, v_eps / 2))]
        lag_fine = lag.get("refined", {}).get("v_eps / 2", {})
        g1, g2_ = obs.noise_gain(k)
        body.append([f"{k:g}", g2(err(plain)), g2(plain["traction_max"]), status_cell(plain),
                     g2(err(lag)), g2(err(lag_fine)) if lag_fine else "-",
                     *(format_pole(z) for z in poles_), *(["-"] if quick else []),
                     g2(err(sampled)), g2(sampled["traction_max"]), status_cell(sampled),
                     f"{g1:.3f} / {g2_:.3f}"])
        lag_errors = [err(lag)] + [err(o) for o in lag.get("refined", {}).values()]
        ok = (plain["status"] == "ok" and sampled["status"] == "ok" and err(plain) <= 1.0
              and err(sampled) <= TARGET * 1e3 and max(lag_errors) <= TARGET * 1e3
              and all(z.real < 0 for z in poles_) and not quick
              and converged_errors(plain) and converged_errors(sampled))
        if ok:
            passing.append(k)
    text = ""
    if not quick:
        verdict = ("the smallest that does" if passing and passing[0] == K else
                   "NOT the smallest that does" if K in passing else "one that does NOT")
        text = (f"\n\nBandwidths with status ok and within 1 mm without lag, ok and within "
                f"4 mm sampled (errors converged in both), within 4 mm with the lag also with "
                f"step / 2 and v_eps / 2, and a stable linearized lag loop at v_eps and v_eps "
                f"/ 2: {', '.join(f'{k:g}' for k in passing) or 'none'} 1/s. The chosen "
                f"K = {K:g} 1/s is {verdict}: the torque noise grows in proportion to K.")
    return (obs.markdown_table(header, body) + "\n\n" + note(quick) + "; adaptation rate "
            f"lambda = {RATE:g} 1/s; the lag columns with the compiled engine, the sampled "
            "ones with the co-simulation engine; the linearized lag loop on the straight line "
            "without load (preset `exact`). Torque noise: as on the observer page (the main "
            "observer's direct path r = K V'MV (p_hat - p); the adaptation observer's "
            "residual reaches the torque only through the magnitudes' integrators)." + text)


RATES = (5.0, 10.0, 20.0, 50.0, 100.0)


def rate_block(quick=False) -> str:
    """The adaptation rate lambda: the start-up, the steady state, and a brush force varying
    40 N +- 20 % at 0.1 Hz (its 48 N peak leaves the torque limit out of it)."""
    rates = (RATE,) if quick else RATES
    variants = [{}, {"F_s": VARIED_FORCE, "variation": VARIATION}]
    found = rows([{"rate": r, **v} for r in rates for v in variants], quick)
    header = ["lambda [1/s]", "max error [mm]", "max traction use in the start-up (0-10 s)",
              "after it", "status", "F_s varying: max error [mm]", "max traction use",
              "after the start-up", "status", "magnitudes at the end [N]"]
    body = []
    for i, r in enumerate(rates):
        plain, varied = found[2 * i:2 * i + 2]
        body.append([f"{r:g}", g2(err(plain)), g2(plain["startup_traction"]),
                     g2(plain["steady_traction"]), status_cell(plain), g2(err(varied)),
                     g2(varied["traction_max"]), g2(varied["steady_traction"]),
                     status_cell(varied), f"{plain['a_wall']:.2f} / {plain['a_top']:.2f}"])
    depth, freq = dict(VARIATION)["depth"], dict(VARIATION)["frequency"]
    return (obs.markdown_table(header, body) + "\n\n" + note(quick) + f"; K = {K:g} 1/s. "
            f"F_s varying: the plant's brush force {VARIED_FORCE:g} N (1 + {depth:g} sin(2 pi "
            f"{freq:g} t)); the magnitudes at the end of the 50 N runs.")


# -- load curve -----------------------------------------------------------------------------------
LOAD_FORCES = tuple(float(f) for f in range(0, 101, 10))
LOAD_TRACKERS = [{}, {"tracker": "observer"}, {"tracker": "paper"},
                 {"tracker": "paper", "load_model": 0.0}]


def load_curve_block(quick=False, figures=None) -> str:
    """Max error after the transient and status against the brush force, four trackers."""
    forces = (0.0, F_S) if quick else LOAD_FORCES
    found = rows([{**c, "F_s": f} for f in forces for c in LOAD_TRACKERS], quick)
    n = len(LOAD_TRACKERS)
    header = ["F_s [N]"]
    for c in LOAD_TRACKERS:
        header += [f"{describe(c)}: max error [mm]", "max traction use", "status",
                   "errors converged"]
    body = []
    for i, f in enumerate(forces):
        cells = [f"{f:g}"]
        for r in found[n * i:n * i + n]:
            cells += [g2(err(r)), g2(r["traction_max"]), status_cell(r),
                      verdict_cell(r, "errors")]
        body.append(cells)
    if figures is not None:
        _load_curve_figure(forces, found, Path(figures) / "adaptive-load-curve.png")
    reach = []
    for j, case in enumerate(LOAD_TRACKERS):
        within = [f for i, f in enumerate(forces) if err(found[n * i + j]) <= TARGET * 1e3]
        ok = [f for i, f in enumerate(forces) if err(found[n * i + j]) <= TARGET * 1e3
              and always_ok(found[n * i + j])]
        reach.append(f"{describe(case)}: within 4 mm at {_forces(within)}; within 4 mm and "
                     f"ok (also refined) at {_forces(ok)}")
    return (obs.markdown_table(header, body) + "\n\n" + note(quick, force=False) + "\n\n"
            + "; ".join(reach) + ".")


def _forces(values) -> str:
    return ", ".join(f"{f:g}" for f in values) + " N" if values else "no force"


def _load_curve_figure(forces, found, path):
    plt = obs.pyplot()
    n = len(LOAD_TRACKERS)
    fig, a = plt.subplots(figsize=(7.5, 4.8))
    for j, (case, mark) in enumerate(zip(LOAD_TRACKERS, ("o-", "s-", "^-", "v-"))):
        e = [err(found[n * i + j]) for i in range(len(forces))]
        line, = a.semilogy(forces, e, mark, label=describe(case))
        bad = [i for i in range(len(forces)) if found[n * i + j]["status"] != "ok"]
        a.semilogy([forces[i] for i in bad], [e[i] for i in bad], "x", color="k", ms=9)
    a.plot([], [], "x", color="k", label="status not ok")
    a.axhline(TARGET * 1e3, color="k", ls="--", lw=1, label="4 mm")
    a.set_xlabel("brush force F_s [N]"), a.set_ylabel(f"max error after {TRANSIENT:g} s [mm]")
    a.legend(fontsize=7)
    obs.save_figure(fig, a, f"preset '{PRESET}', {ENGINE} engine, {DURATION:g} s runs", path)


# -- robustness to what the estimator assumes -----------------------------------------------------
#: the brush block's defaults: the true duct and brush
BRUSH = {n: BrushArmLoad().parameters[n].default for n in ("D_X", "D_Y", "mu", "period")}
BRUSH_PERIOD = BRUSH["period"]
BELIEF_CASES = [
    ("beliefs right", {}),
    ("D_X believed +10 %", {"beliefs": (("D_X", 1.1 * BRUSH["D_X"]),)}),
    ("D_X believed -10 %", {"beliefs": (("D_X", 0.9 * BRUSH["D_X"]),)}),
    ("D_Y believed +10 %", {"beliefs": (("D_Y", 1.1 * BRUSH["D_Y"]),)}),
    ("D_Y believed -10 %", {"beliefs": (("D_Y", 0.9 * BRUSH["D_Y"]),)}),
    ("contact sensed, D_X believed +10 %", {"contact_sensing": True,
                                            "beliefs": (("D_X", 1.1 * BRUSH["D_X"]),)}),
    ("contact sensed, D_X believed -10 %", {"contact_sensing": True,
                                            "beliefs": (("D_X", 0.9 * BRUSH["D_X"]),)}),
    ("contact sensed, D_Y believed +10 %", {"contact_sensing": True,
                                            "beliefs": (("D_Y", 1.1 * BRUSH["D_Y"]),)}),
    ("contact sensed, D_Y believed -10 %", {"contact_sensing": True,
                                            "beliefs": (("D_Y", 0.9 * BRUSH["D_Y"]),)}),
    ("mu believed x 2", {"beliefs": (("mu", 2 * BRUSH["mu"]),)}),
    ("mu believed / 2", {"beliefs": (("mu", BRUSH["mu"] / 2),)}),
    ("F_s = 50 N +- 20 % at 0.1 Hz", {"variation": VARIATION}),
    ("F_s = 50 N +- 20 % at 0.1 Hz, paper's tracker given it",
     {"tracker": "paper", "variation": VARIATION}),
    ("F_s = 40 N +- 20 % at 0.1 Hz", {"F_s": 40.0, "variation": VARIATION}),
    ("F_s = 40 N +- 20 % at 0.1 Hz, paper's tracker given it",
     {"tracker": "paper", "F_s": 40.0, "variation": VARIATION}),
]
#: smaller errors of the duct's width, for the limit of the contact timing
GEOMETRY_ERRORS = (0.005, 0.01, 0.02, 0.05)


def beliefs_block(quick=False) -> str:
    """The adaptive tracker with wrong beliefs about the duct and the brush, and a brush force
    that varies; then the duct-width error it tolerates."""
    cases = BELIEF_CASES[:2] if quick else BELIEF_CASES
    found = rows([c for _, c in cases], quick)
    header = ["case", "max error [mm]", "max traction use", "in the start-up", "after it",
              "status", "errors converged", "magnitudes at the end, wall / top [N]"]
    body = []
    for (name, case), r in zip(cases, found):
        mags = f"{r['a_wall']:.1f} / {r['a_top']:.1f}" if "a_wall" in r else "-"
        body.append([name, g2(err(r)), g2(r["traction_max"]), g2(r["startup_traction"]),
                     g2(r["steady_traction"]), status_cell(r), verdict_cell(r, "errors"),
                     mags])
    errors = GEOMETRY_ERRORS[:1] if quick else GEOMETRY_ERRORS
    geo = [{"beliefs": (("D_X", (1 + s * e) * BRUSH["D_X"]),)} for e in errors for s in (1, -1)]
    geo_rows = rows(geo, quick, converge=False)
    header2 = ["D_X believed off by [%]", "first contact switch off by, + / - [ms]",
               "four switches' windows per sweep [% of the time]",
               "+: time with a wheel over 1 [%]", "max traction use", "status",
               "-: time with a wheel over 1 [%]", "max traction use", "status"]
    body2 = []
    for i, e in enumerate(errors):
        plus, minus = geo_rows[2 * i:2 * i + 2]
        shifts = [switch_shift((1 + s * e) * BRUSH["D_X"]) for s in (1, -1)]
        body2.append([f"{100 * e:g}", " / ".join(f"{1e3 * d:+.2f}" for d in shifts),
                      " / ".join(f"{100 * 4 * abs(d) / BRUSH_PERIOD:.2f}" for d in shifts),
                      obs.format_value(plus["slip_pct"], "slip_pct"), g2(plus["traction_max"]),
                      plus["status"], obs.format_value(minus["slip_pct"], "slip_pct"),
                      g2(minus["traction_max"]), minus["status"]])
    return (obs.markdown_table(header, body) + "\n\n" + note(quick) + f"; K = {K:g} 1/s, "
            f"lambda = {RATE:g} 1/s. The true duct: D_X = {BRUSH['D_X']:g} m, D_Y = "
            f"{BRUSH['D_Y']:g} m, mu = {BRUSH['mu']:g}. Contact sensed: the estimator's "
            f"contact_sensing option.\n\n" + obs.markdown_table(header2, body2) + "\n\n"
            f"(The contact believed from the duct; the same runs without refinement. Contact "
            f"switch: the shift of the first wall-to-top contact at {first_top_contact():.2f} s "
            f"the believed duct "
            f"makes, + earlier; the four switches of a sweep, wall-top-wall-top-wall, shift "
            f"alike.) The time over the friction limit is the time the feedforward is in the "
            f"wrong case, resolved to the {STEP * 1e3:g} ms output step: a window shorter than "
            f"a step is caught or missed by where it falls.")


def first_top_contact(D_X: float = BRUSH["D_X"]) -> float:
    """When the arm first reaches the top in a duct of width D_X [m] (the true height) [s]:
    theta(t) = (pi/2)(1 - cos(2 pi t / T)) reaches the corner theta_c = atan2(D_Y, D_X/2)."""
    theta_c = math.atan2(BRUSH["D_Y"], D_X / 2)
    return BRUSH_PERIOD * math.acos(1 - 2 * theta_c / math.pi) / (2 * math.pi)


def switch_shift(D_X_believed: float) -> float:
    """How much earlier (+) the believed duct puts the first wall-to-top contact [s]."""
    return first_top_contact() - first_top_contact(D_X_believed)


# -- tolerance ------------------------------------------------------------------------------------
TOLERANCE = [{"motor_lag": True}, {"engine": "cosim"}, {"motor_lag": True, "engine": "cosim"},
             {"tracker": "observer", "motor_lag": True}, {"tracker": "observer",
                                                          "engine": "cosim"},
             {"tracker": "paper", "motor_lag": True}, {"tracker": "paper", "engine": "cosim"}]


def case_label(case) -> str:
    """The tracker and what is special about the run."""
    extra = []
    if case.get("motor_lag"):
        extra.append(f"{T_MOTOR * 1e3:g} ms motor lag")
    if case.get("engine", ENGINE) != ENGINE:
        extra.append(f"controller sampled at {STEP * 1e3:g} ms ({case['engine']} engine)")
    return describe(case) + (", " + ", ".join(extra) if extra else "")


def load_jumps(stop=2.0) -> np.ndarray:
    """The largest jump of the brush's generalized load delta between two 1 ms samples, along
    p1 and p2 [N] (the contact switches), from a run of the adaptive loop at 50 N."""
    system = build({})
    result = obs.simulate(system, stop=stop, record=RECORD_ADAPTIVE)[0]
    delta = obs.load_residual(result, system["platform"].block.parameter_values())
    return np.abs(np.diff(delta, axis=1)).max(axis=1)


def tolerance_block(quick=False) -> str:
    """The 20 ms motor lag and the controller sampled at 1 ms; why no tracker keeps the
    traction with the lag."""
    cases = TOLERANCE[:2] if quick else TOLERANCE
    found = rows(cases, quick)
    keys = ("err_x", "err_y", "limit_pct", "min_p1", "traction_max", "slip_pct")
    header = ["case", *(obs.COLUMNS[k][0] for k in keys), "status",
              "error change, step / 2 / v_eps / 2 [%]", "errors converged"]
    body = [[case_label(c), *(obs.format_value(r.get(k), k) for k in keys), status_cell(r),
             _changes(r), verdict_cell(r, "errors")] for c, r in zip(cases, found)]
    jumps = load_jumps(QUICK_STOP if quick else 2.0)
    half_name = "mu believed x 2"
    half = rows([dict(BELIEF_CASES)[half_name]], quick)[0]
    return (obs.markdown_table(header, body) + "\n\n" + note(quick) + "\n\n"
            f"With the lag the applied torque is continuous (the motor's 1/(1 + T s)), and the "
            f"brush's generalized load jumps at the contact switches by up to {jumps[1]:.0f} N "
            f"along p2 ({jumps[0]:.0f} N along p1): whatever the command, at a switch the "
            f"applied torque misses at least half of the jump. The case '{half_name}' of the "
            f"robustness table mispredicts the first top contact by half (the wall's apparent "
            f"force is F_s / 2) and reaches a traction use of {half['startup_traction']:.2f} "
            f"there: a miss of half the jump alone "
            + ("exceeds" if half["startup_traction"] > 1 else "stays within")
            + " the friction limit.")


# -- which torque the adaptation reads ------------------------------------------------------------
TORQUE_CASES = [{"adaptation_torque": a, "motor_lag": lag} for lag in (False, True)
                for a in ("applied", "command")]


def torque_block(quick=False) -> str:
    """The residual the magnitudes adapt on: a second observer reading the applied torque, or
    the tracker's observer (reading the command), without and with the motor lag."""
    cases = TORQUE_CASES[:2] if quick else TORQUE_CASES
    found = rows(cases, quick)
    header = ["adaptation reads", "motor lag", "max error [mm]", "max traction use", "status",
              "magnitudes at the end, wall / top [N]", "errors converged"]
    body = [["applied torque (observer `adaptation`)" if c["adaptation_torque"] == "applied"
             else "command (the tracker's observer)",
             f"{T_MOTOR * 1e3:g} ms" if c["motor_lag"] else "none", g2(err(r)),
             g2(r["traction_max"]), status_cell(r), f"{r['a_wall']:.2f} / {r['a_top']:.2f}",
             verdict_cell(r, "errors")] for c, r in zip(cases, found)]
    return (obs.markdown_table(header, body) + "\n\n" + note(quick) + f"; K = {K:g} 1/s, "
            f"lambda = {RATE:g} 1/s; the true magnitude is {F_S:g} N on both cases.")


# -- convergence ----------------------------------------------------------------------------------
CONVERGENCE = [{}, {"engine": "cosim"}, {"motor_lag": True}, {"tracker": "observer"},
               {"tracker": "paper"}]


def convergence_block(quick=False) -> str:
    """The published cases with the step halved and v_eps halved, number by number."""
    cases = CONVERGENCE[:1] if quick else CONVERGENCE
    found = rows(cases, quick) if not quick else [
        obs.run_converged([{**c, "stop": QUICK_STOP}], 1, run_case, case_key)[0] for c in cases]
    keys = HEADLINE_KEYS
    header = ["case", "run", *(obs.COLUMNS[k][0] for k in keys)]
    body = []
    for case, row in zip(cases, found):
        body.append([case_label(case), "base", *(obs.format_value(row.get(k), k) for k in keys)])
        for name, other in row["refined"].items():
            body.append(["", name, *(obs.format_value(other.get(k), k) for k in keys)])
        body.append(["", "converged", *(verdict_cell(row, k) for k in keys)])
    return (obs.markdown_table(header, body) + "\n\n" + note(quick) + ". Converged: each "
            f"refinement moves the number by less than {obs.CONVERGED:.0%} (shares of time: by "
            f"less than {obs.SHARE_POINTS:g} percentage points; the status: the same). Step / 2: "
            f"{STEP * 1e3 / 2:g} ms; with the co-simulation engine two substeps per "
            f"{STEP * 1e3:g} ms macro step, the controller's sampling kept. v_eps / 2: the "
            f"friction width of plant and models halved.")


# -- Monte Carlo ----------------------------------------------------------------------------------
MC_DRAWS, MC_SEED, MC_SPREAD, MC_PARAMETERS = obs.MC_DRAWS, obs.MC_SEED, obs.MC_SPREAD, \
    obs.MC_PARAMETERS


def feasibility_metrics(result) -> dict:
    """A sweep's numbers of one run: :func:`cosim.duct.observer_study.trace_metrics`, the
    largest traction use and the status (:func:`cosim.duct.metrics.summarize`) under the key
    ``verdict`` (not ``status``: the sweep keeps its own for whether the run completed)."""
    out = obs.trace_metrics(result)
    if math.isnan(out["err_x"]):
        return {**out, "traction_max": math.nan, "verdict": "failed"}
    out["traction_max"] = float(obs.series(result, "platform.traction_use", 4).max())
    out["verdict"] = summarize(result, TRANSIENT)["status"]
    return out


def monte_carlo(n=MC_DRAWS, seed=MC_SEED, stop=DURATION, v_eps=None, step=STEP,
                executor="dask", n_workers=None, bias_rate=None):
    """The adaptive loop at 50 N with m, I, mu_x, mu_y, d of the plant only drawn uniformly
    within +-20 % (the same draws as the observer study's), on Dask (cosim.sweeps);
    ``bias_rate`` [1/s]: the estimator's (None: its default)."""
    from cosim.sweeps import Uniform, sweep
    samples = {f"platform.{p}": Uniform((1 - MC_SPREAD) * PAPER_PLATFORM[p],
                                        (1 + MC_SPREAD) * PAPER_PLATFORM[p])
               for p in MC_PARAMETERS}
    fixed = {"preset": PRESET, "F_s": F_S, "load_model": 0.0, "tracker": "adaptive"}
    if v_eps is not None:
        fixed["scenario.platform.v_eps"] = v_eps
    if bias_rate is not None:
        fixed["scenario.estimator.bias_rate"] = bias_rate
    return sweep("cosim.duct.scenarios:duct_cleaning", samples=samples, n_samples=n, seed=seed,
                 fixed=fixed, stop_time=stop, step=step, output_interval=obs.OUTPUT_INTERVAL,
                 engine=ENGINE, record=RECORD, metrics=feasibility_metrics, executor=executor,
                 n_workers=n_workers, progress=False)


def mc_summary(result) -> dict:
    """Shares of the draws [%]: within 4 mm, ok (feasible), both; errors [mm]."""
    done = result.completed
    e = np.maximum(result["err_x"], result["err_y"])
    within = done & (e <= TARGET * 1e3)
    ok = done & (result["verdict"] == "ok")
    return {"draws": len(result), "failed": int((~done).sum()),
            "within": 100 * float(within.mean()), "feasible": 100 * float(ok.mean()),
            "both": 100 * float((within & ok).mean()), "median": float(np.median(e[done])),
            "p95": float(np.percentile(e[done], 95)), "max": float(e[done].max()),
            "traction_max": float(np.nanmax(result["traction_max"][done])),
            "traction_p95": float(np.percentile(result["traction_max"][done], 95))}


MC_COLUMNS = {"within": "draws within 4 mm [%]", "feasible": "draws with status ok [%]",
              "both": "both [%]", "median": "median max error [mm]",
              "p95": "95th percentile [mm]", "max": "worst [mm]",
              "traction_p95": "95th percentile of the max traction use",
              "traction_max": "largest traction use", "failed": "failed runs"}
_MC: dict = {}


def monte_carlo_block(quick=False, figures=None) -> str:
    """The Monte Carlo of the plant (Dask), with the step and v_eps halved."""
    if quick:
        runs = {"base": monte_carlo(n=4, stop=QUICK_STOP, executor="serial")}
    else:
        v_eps = PAPER_PLATFORM["v_eps"]
        runs = {"base": monte_carlo(), "step / 2": monte_carlo(step=STEP / 2),
                "v_eps / 2": monte_carlo(v_eps=v_eps / 2)}
    summaries = {k: mc_summary(r) for k, r in runs.items()}
    _MC[quick] = summaries
    body = [[name, *(f"{s[k]:.2f}" if isinstance(s[k], float) else s[k] for k in MC_COLUMNS)]
            for name, s in summaries.items()]
    base = runs["base"]
    done = base.completed
    e = np.maximum(base["err_x"], base["err_y"])
    not_ok = [r for r in base.rows if r.get("verdict") != "ok"]
    drawn = "; ".join(", ".join(f"{p} {r[f'platform.{p}'] / PAPER_PLATFORM[p] - 1:+.0%}"
                                for p in MC_PARAMETERS)
                      + f" ({max(r['err_x'], r['err_y']):.2f} mm, {r.get('verdict')}, traction "
                        f"{r.get('traction_max', math.nan):.2f})" for r in not_ok[:6])
    corr = {p: float(np.corrcoef(base[f"platform.{p}"][done], base["traction_max"][done])[0, 1])
            for p in MC_PARAMETERS} if done.sum() > 2 else {}
    # the same plants under the paper's tracker given the load (its model nominal too)
    paper = rows([{"tracker": "paper", "plant": tuple((p, r[f"platform.{p}"])
                                                      for p in MC_PARAMETERS)}
                  for r in not_ok], quick, converge=False)
    paper_status = {st: sum(r["status"] == st for r in paper) for st in
                    sorted({r["status"] for r in paper})}
    if figures is not None:
        _monte_carlo_figure(base, Path(figures) / "adaptive-monte-carlo.png")
    s = summaries["base"]
    return (obs.markdown_table(["run", *MC_COLUMNS.values()], body) + "\n\n"
            f"({s['draws']} draws, seed {MC_SEED}, m, I, mu_x, mu_y, d of the plant each uniform "
            f"within +-{MC_SPREAD:.0%} of nominal, the tracker's, observers' and estimator's "
            f"models nominal; {note(quick)[1:-1]}, on Dask via cosim.sweeps.) "
            f"{s['within']:.1f} % of the draws stay within 4 mm (target 95 %), "
            f"{s['feasible']:.1f} % are ok (feasible), {s['both']:.1f} % both. Correlation of "
            f"the largest traction use with each parameter: "
            + ", ".join(f"{p} {c:+.2f}" for p, c in corr.items())
            + f". Draws not ok ({len(not_ok)}"
            + (", the first six" if len(not_ok) > 6 else "") + "): " + (drawn or "none") + "."
            + (" The paper's tracker given the load, its model nominal too, on the same "
               f"{len(not_ok)} plants: " + ", ".join(f"{n} {st}" for st, n in
                                                    paper_status.items()) + "."
               if not_ok else ""))


def _monte_carlo_figure(result, path):
    plt = obs.pyplot()
    done = result.completed
    e = np.maximum(result["err_x"], result["err_y"])[done]
    use = result["traction_max"][done]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].hist(e, bins=30, color="C1")
    ax[0].axvline(TARGET * 1e3, color="k", ls="--", label="4 mm")
    ax[0].set_xlabel("max error after 10 s [mm]"), ax[0].set_ylabel("draws"), ax[0].legend()
    for p in MC_PARAMETERS:
        ax[1].plot(result[f"platform.{p}"][done] / PAPER_PLATFORM[p], use, ".", ms=3, label=p)
    ax[1].axhline(1.0, color="k", ls="--", label="friction limit")
    ax[1].set_xlabel("plant parameter / nominal"), ax[1].set_ylabel("max traction use")
    ax[1].legend(fontsize=8)
    obs.save_figure(fig, ax, f"{len(result)} plant draws (+-{MC_SPREAD:.0%}), adaptive tracker, "
                    f"{F_S:g} N, load unknown", path)


# -- the comparison -------------------------------------------------------------------------------
COMPARED = [{"tracker": "paper"}, {"tracker": "paper", "load_model": 0.0},
            {"tracker": "observer"}, {}]


def comparison_block(quick=False) -> str:
    """Paper's tracker (load known, unknown), the first observer and the adaptive tracker
    against the issue's targets, from the runs of the blocks above (rerun if not done here)."""
    plain = rows(COMPARED, quick)
    lag = rows([{**c, "motor_lag": True} for c in COMPARED], quick)
    sampled = rows([{**c, "engine": "cosim"} for c in COMPARED], quick)
    forces = (0.0, F_S) if quick else LOAD_FORCES
    curve = rows([{**c, "F_s": f} for f in forces for c in COMPARED], quick)
    n = len(COMPARED)

    def both(r):
        return f"{g2(err(r))} mm, {r['status']}"

    def reach(j):
        good = [f for i, f in enumerate(forces) if err(curve[n * i + j]) <= TARGET * 1e3
                and always_ok(curve[n * i + j])]
        return f"{max(good):g} N" if good else "none"

    if quick not in _MC and not quick:
        monte_carlo_block(quick)
    mc = _MC.get(quick, {}).get("base")
    lines = [("50 N: max error after 10 s, status", [both(r) for r in plain]),
             ("50 N: max traction use", [g2(r["traction_max"]) for r in plain]),
             (f"{T_MOTOR * 1e3:g} ms motor lag: max error, status", [both(r) for r in lag]),
             (f"sampled at {STEP * 1e3:g} ms: max error, status", [both(r) for r in sampled]),
             ("largest force run within 4 mm and ok (also refined)",
              [reach(j) for j in range(n)]),
             ("Monte Carlo: within 4 mm / ok [%]",
              ["-"] * (n - 1) + [f"{mc['within']:.1f} / {mc['feasible']:.1f}" if mc else "-"])]
    header = ["target", *(describe(c) for c in COMPARED)]
    return (obs.markdown_table(header, [[name, *cells] for name, cells in lines]) + "\n\n"
            + note(quick) + "; the forces of the load-curve table; the Monte Carlo of the "
            "first observer (errors only) is on its page.")


# -- the targets ----------------------------------------------------------------------------------
def verdict_block(quick=False) -> str:
    """The issue's targets, each met or not, from the runs above (rerun if not done here)."""
    a, lag, sampled = rows([{}, {"motor_lag": True}, {"engine": "cosim"}], quick)
    if quick not in _MC:
        monte_carlo_block(quick)
    mc = _MC[quick]

    def mark(ok):
        return "met" if ok else "**not met**"

    def conv(row):
        if "worst" not in row:
            return ""
        bad = [k for k in ("err_x", "err_y", "status", "traction_max")
               if not row["worst"].get(k, math.inf) < 1]
        return "; converged" if not bad else ("; moved > 5 % under refinement: "
                                              + ", ".join(obs.COLUMNS[k][0].split(" [")[0]
                                                          for k in bad))

    others = rows([{"tracker": t, "motor_lag": True} for t in ("observer", "paper")], quick)
    kept = [describe(c) for c, r in zip(({}, {"tracker": "observer"}, {"tracker": "paper"}),
                                        (lag, *others)) if r["status"] == "ok"]
    forces = (0.0, F_S) if quick else LOAD_FORCES
    curve = rows([{"F_s": f} for f in forces], quick)
    reach = [f for f, r in zip(forces, curve) if err(r) <= TARGET * 1e3 and always_ok(r)]
    contiguous = [f for i, f in enumerate(forces) if forces[:i + 1] == tuple(reach[:i + 1])]
    e = err(a)
    lines = [
        f"* 50 N, load unknown, at most 4 mm: {mark(e <= 4)} ({e:.2f} mm{conv(a)}); the 1 mm "
        f"aim: {mark(e <= 1)}.",
        f"* Feasible: status {a['status']}: {mark(a['status'] == 'ok')} (traction use at most "
        f"{a['traction_max']:.2f}, min normal load {a['min_N']:.2f} N, min forward speed "
        f"{a['min_p1']:.1f} mm/s, at the torque limit {a['limit_pct']:.2f} % of the time).",
        f"* Robust (Monte Carlo, {mc['base']['draws']} draws, 95 % within 4 mm): "
        f"{mark(min(s['within'] for s in mc.values()) >= 95 and mc['base']['draws'] >= 200)} ("
        + ", ".join(f"{s['within']:.1f} % ({n}), {s['feasible']:.1f} % ok"
                    for n, s in mc.items()) + ").",
        f"* Tolerant, within 4 mm: 20 ms motor lag {mark(err(lag) <= 4)} ({err(lag):.2f} mm"
        f"{conv(lag)}; status {lag['status']}; trackers of this page with status ok under the "
        f"lag: {'; '.join(kept) or 'none'}); controller sampled at 1 ms "
        f"{mark(err(sampled) <= 4)} "
        f"({err(sampled):.2f} mm{conv(sampled)}; status {sampled['status']}).",
        f"* Up to {forces[-1]:g} N (the load-curve table): within 4 mm and ok (also refined) "
        f"at every force up to {_forces(contiguous[-1:])}, at none of the "
        f"{len(forces) - len(reach)} forces above "
        f"{_forces(reach[-1:])}." if len(reach) == len(contiguous) else
        f"* Up to {forces[-1]:g} N (the load-curve table): within 4 mm and ok (also refined) "
        f"at {_forces(reach)}.",
        "* Exported as an FMU, the same result in fmpy as in the compiled engine to 1e-9 "
        "relative: tests/test_adaptive.py (`test_exported_adaptive_loop_in_fmpy_equals_the_"
        "compiled_engine`).",
    ]
    return "\n".join(lines) + ("\n\n" + note(quick) if quick else "")


# -- the page -------------------------------------------------------------------------------------
BLOCKS = {
    "quick": lambda quick, figures: quick_block(),
    "headline": lambda quick, figures: headline_block(quick),
    "run": run_figure_block,
    "poles": lambda quick, figures: poles_block(quick),
    "bandwidth": lambda quick, figures: bandwidth_block(quick),
    "rate": lambda quick, figures: rate_block(quick),
    "beliefs": lambda quick, figures: beliefs_block(quick),
    "torque": lambda quick, figures: torque_block(quick),
    "tolerance": lambda quick, figures: tolerance_block(quick),
    "convergence": lambda quick, figures: convergence_block(quick),
    "load-curve": load_curve_block,
    "monte-carlo": monte_carlo_block,
    "bias": lambda quick, figures: bias_block(quick),
    "comparison": lambda quick, figures: comparison_block(quick),
    "verdict": lambda quick, figures: verdict_block(quick),
}
PAGE = "tracker-adaptive.md"


def _page_block(name, make, figures: Path) -> str:
    return (f"_Generated by `python -m cosim.duct.docs --only adaptive-{name}`._\n\n"
            + make(False, figures))


for _name, _make in BLOCKS.items():
    generated(f"adaptive-{_name}", PAGE, fast=_name == "quick")(
        functools.partial(_page_block, _name, _make))
