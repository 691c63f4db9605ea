"""The paper's scenario: the duct-cleaning robot tracking a straight line under brush load.

The presets and the scenario's constants are in :mod:`cosim.duct.presets`.
"""
from __future__ import annotations

import math
import os

from blocks.brush import BrushArmLoad
from blocks.brush_estimator import BELIEFS, BrushLoadEstimator
from blocks.brush_variation import BrushForceVariation
from blocks.motor import MotorSaturation
from blocks.observer import LoadObserver
from blocks.platform import SkidSteerPlatform
from blocks.platform_model import PAPER_PLATFORM
from blocks.reference import StraightLine
from blocks.tracker import DynamicFeedbackTracker

import fmu  # noqa: F401  registers engine='compiled', the scenario's default
from cosim.system import System

from . import metrics
from .presets import DEFAULT_PRESET, DURATION, INITIAL, PRESETS, STEP, TRACKERS, TRANSIENT

OBSERVER_TORQUES = ("command", "applied")  # the first: default (docs/tracker-observer.md)
#: the torque of the residual the adaptive estimator adapts on; the first: default
#: (docs/tracker-adaptive.md)
ADAPTATION_TORQUES = ("applied", "command")
#: the momentum observer's settings in the adaptive tracker, unless ``observer={...}`` says
#: otherwise (docs/tracker-adaptive.md, "Bandwidth", says why)
ADAPTIVE_OBSERVER = {"K": 100.0}


def duct_cleaning(preset: str = DEFAULT_PRESET, *, F_s: float = 50.0, load_model: float = 1.0,
                  motor_lag: bool = False, reference=None, platform: dict | None = None,
                  tracker: str | dict | None = None, brush: dict | None = None,
                  substeps: int = 1, observer: dict | None = None,
                  observer_torque: str = OBSERVER_TORQUES[0],
                  estimator: dict | None = None,
                  adaptation_torque: str = ADAPTATION_TORQUES[0],
                  force_variation: dict | None = None,
                  contact_sensing: bool = False, replace: dict | None = None) -> System:
    """Build the closed loop: reference -> tracker -> motor -> platform, brush loads on both.

    ``platform`` overrides platform parameters for the plant *and* the tracker's model (an
    exact model). ``tracker``: ``"paper"`` (default) the paper's tracker; ``"observer"`` the
    same tracker fed the estimate of a :class:`~blocks.observer.LoadObserver` (component
    ``observer``, parameters ``observer={...}``, e.g. the bandwidth ``K``; its model is the
    platform's and knows the load as the tracker does, ``load_model``; it reads the
    ``observer_torque``: ``"command"``, tracker.tau_cmd clipped to the preset's wheel-side
    limit, or ``"applied"``, motor.tau; docs/tracker-observer.md); ``"adaptive"`` the same
    tracker and observer fed the brush loads of a :class:`~blocks.brush_estimator.
    BrushLoadEstimator` (component ``estimator``, parameters ``estimator={...}``; its beliefs
    about the brush and the duct are the brush's, ``brush={...}`` included, unless overridden
    there) in place of the true ones: never told the load, it needs ``load_model=0``
    (docs/tracker-adaptive.md; ``contact_sensing=True``: the estimator reads where the brush
    touches, brush.contact_case and brush.L_x, instead of deriving it from the believed duct;
    ``adaptation_torque``: the torque the observer whose residual the magnitudes adapt on reads,
    ``"applied"`` (a second observer, component ``adaptation``, on motor.tau) or
    ``"command"`` (the tracker's observer)); a dict: the paper's tracker with these parameter
    overrides (e.g. gains, a mismatched model; with an observer, set them on the built system). The
    tracked point starts on the reference with the heading of the path. ``force_variation``:
    the plant's brush force varies as F_s (1 + depth sin(2 pi frequency t)) (a
    :class:`~blocks.brush_variation.BrushForceVariation`, component ``variation``, with these
    parameters; the trackers told the load are told the varying one).
    ``replace``: ``{component: FMU path or Component}``, each put in place of that component
    with its connections (:func:`replace_components`).
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    overrides = tracker if isinstance(tracker, dict) else {}
    kind = "paper" if tracker is None or isinstance(tracker, dict) else tracker
    if kind not in TRACKERS:
        raise ValueError(f"unknown tracker {tracker!r}; choose from {', '.join(TRACKERS)} "
                         f"(or a dict of the paper tracker's parameters)")
    observed = kind in ("observer", "adaptive")
    if not observed and observer is not None:
        raise ValueError("observer parameters given without tracker='observer' or 'adaptive'")
    if kind != "adaptive" and (estimator is not None or contact_sensing):
        raise ValueError("estimator parameters or contact_sensing given without "
                         "tracker='adaptive'")
    if kind == "adaptive" and load_model != 0:
        raise ValueError(f"tracker='adaptive' estimates the brush load and is never told it: "
                         f"give load_model=0 (cosim run: --tracker-ignores-load), got "
                         f"load_model={load_model!r}")
    if adaptation_torque not in ADAPTATION_TORQUES:
        raise ValueError(f"unknown adaptation_torque {adaptation_torque!r}; choose from "
                         f"{', '.join(ADAPTATION_TORQUES)}")
    if observer_torque not in OBSERVER_TORQUES:
        raise ValueError(f"unknown observer_torque {observer_torque!r}; choose from "
                         f"{', '.join(OBSERVER_TORQUES)}")
    shared = {**PAPER_PLATFORM, **(platform or {})}
    d, phi0 = shared["d"], INITIAL["phi"]
    ref = reference or StraightLine("reference")
    zx0, zy0 = ref.outputs_of(0.0, [], [])[:2]
    plant = SkidSteerPlatform("platform", **shared,
                              X_start=zx0 - d * math.cos(phi0), Y_start=zy0 - d * math.sin(phi0),
                              phi_start=phi0, p1_start=INITIAL["p1"],
                              p2_start=-d * INITIAL["omega"])
    # the adaptive tracker's model takes the estimated brush loads in full
    model_load = 1.0 if kind == "adaptive" else load_model
    law = DynamicFeedbackTracker("tracker", load_estimate=observed,
                                 **{**shared, "load_model": model_load, **overrides})
    arm = BrushArmLoad("brush", W=shared["W"], F_s=F_s, **(brush or {}))
    motor = MotorSaturation("motor", lag=motor_lag, **PRESETS[preset])
    blocks = [ref, arm, law, motor, plant]
    if force_variation is not None:
        blocks.append(BrushForceVariation("variation", **force_variation))
    #: where the true brush loads come from
    true_load = "brush" if force_variation is None else "variation"
    # the estimator adapts on the residual of a second observer reading the applied torque
    residual = "adaptation" if kind == "adaptive" and adaptation_torque == "applied" else \
        "observer"
    if observed:
        wheel_limit = PRESETS[preset]["gear_ratio"] * PRESETS[preset]["tau_max"]
        settings = {**(ADAPTIVE_OBSERVER if kind == "adaptive" else {}), **(observer or {})}
        for name in dict.fromkeys(("observer", residual)):
            blocks.append(LoadObserver(name, **{
                **shared, "load_model": model_load, "tau_max": wheel_limit,
                "p_hat_1_start": INITIAL["p1"], "p_hat_2_start": -d * INITIAL["omega"],
                **settings}))
    if kind == "adaptive":
        beliefs = {n: v for n, v in arm.parameter_values().items() if n in BELIEFS}
        blocks.append(BrushLoadEstimator("estimator", contact_sensing=contact_sensing,
                                         **{**shared, **beliefs, **(estimator or {})}))
    # where the tracker's and the observer's brush loads come from
    load_source = "estimator" if kind == "adaptive" else true_load

    system = System("duct_cleaning")
    for block in blocks:
        system.add(block, substeps=substeps)
    for port in ("zd", "zd_dot", "zd_ddot", "zd_dddot"):
        system.connect(f"{ref.name}.{port}", f"tracker.{port}")
    system.connect("platform.position", "tracker.position")
    system.connect("platform.heading", "tracker.heading")
    system.connect("platform.v_body", "tracker.v_body")
    for port in ("dFz", "dFy"):
        if force_variation is not None:
            system.connect(f"brush.{port}", f"variation.{port}_in")
        system.connect(f"{true_load}.{port}", f"platform.{port}")
        system.connect(f"{load_source}.{port}", f"tracker.{port}")
    system.connect("tracker.tau_cmd", "motor.tau_cmd")
    system.connect("motor.tau", "platform.tau")
    if observed:
        system.connect("platform.v_body", "observer.v_body")
        system.connect("motor.tau" if observer_torque == "applied" else "tracker.tau_cmd",
                       "observer.tau")
        for port in ("dFz", "dFy"):
            system.connect(f"{load_source}.{port}", f"observer.{port}")
        system.connect("observer.load_estimate", "tracker.load_estimate")
    if kind == "adaptive":
        system.connect("platform.v_body", "estimator.v_body")
        if contact_sensing:
            system.connect("brush.contact_case", "estimator.sensed_case")
            system.connect("brush.L_x", "estimator.sensed_L_x")
        if residual != "observer":
            system.connect("platform.v_body", f"{residual}.v_body")
            system.connect("motor.tau", f"{residual}.tau")
            for port in ("dFz", "dFy"):
                system.connect(f"estimator.{port}", f"{residual}.{port}")
        system.connect(f"{residual}.load_estimate", "estimator.residual")
    if replace:
        replace_components(system, replace)
    return system


def replace_components(system: System, replace: dict) -> System:
    """Put each of ``replace`` (``{component: FMU path or Component}``) in place of that
    component of ``system`` (:meth:`cosim.system.System.replace`: its connections kept, ports
    and units checked). A path is loaded with :func:`fmu.load` under the component's name, a
    prefix ``'<name>.'`` stripped from its variable names (``motor.tau_cmd[1]`` of an FMU
    exported from the block ``motor`` becomes the port ``tau_cmd``). The scenario records
    :data:`RECORD`: the new component must have the outputs of it that name it."""
    if not isinstance(replace, dict):
        raise TypeError(f"replace must be a dict {{component: FMU path}}, got {replace!r}")
    for name in replace:
        if name not in system.components:
            raise ValueError(f"cannot replace {name!r}: the {system.name} scenario has no such "
                             f"component; its components: {', '.join(system.components)}")
    for name, new in replace.items():
        if isinstance(new, (str, os.PathLike)):
            from fmu import load  # the application layer: FMUs in the loop
            new = load(new, name=name, strip_prefix=f"{name}.")
        missing = [ref for ref in RECORD if ref.split(".")[0] == name
                   and ref.split(".")[1] not in new.outputs]
        system.replace(name, new)
        if missing:
            raise ValueError(f"cannot replace {name} by {getattr(new, 'path', new.name)}: the "
                             f"scenario records {', '.join(missing)}, which it lacks; its "
                             f"outputs: {', '.join(new.outputs) or 'none'}")
    return system


def straight_line_point(system, t: float):
    """The operating point of steady tracking of the straight line at time t [s], for
    ``System.linearize``: every native state free, every derivative but dX/dt, dY/dt zero, the
    tracking error zero (docs/linear-analysis.md). The adaptive estimator's magnitudes are held
    at their values (their derivative vanishes for any value where nothing is left to adapt:
    they do not determine the point)."""
    from cosim.component import BlockComponent
    from cosim.linearize import trim_system
    names = [f"{c}.{e}" for c, comp in system.components.items()
             if isinstance(comp, BlockComponent) and c != "estimator" for e in comp.state_names]
    moving = {"platform.X", "platform.Y"}
    return trim_system(system, t=t, free=names,
                       derivatives={n: 0.0 for n in names if n not in moving},
                       outputs={"tracker.error[1]": 0.0, "tracker.error[2]": 0.0})


#: what the main job and the sweeps record: cosim.duct.metrics.summarize reads these
RECORD = ["platform.position", "platform.heading", "platform.v_body", "platform.z",
          "platform.N", "platform.F_lateral", "platform.traction_use", "platform.N_required",
          "platform.tip_margin", "reference.zd", "reference.zd_dot", "tracker.error",
          "tracker.tau_cmd", "motor.tau", "motor.at_limit", "brush.theta", "brush.contact_case",
          "brush.lateral_reaction"]


def sweep_defaults() -> dict:
    """What :func:`cosim.sweeps.sweep` uses for this scenario unless told otherwise: the
    ``System.simulate`` settings (60 s, 1 ms, every step recorded: short saturation episodes
    count), the error window and the metrics (:func:`cosim.duct.metrics.summarize`)."""
    return dict(simulate=dict(start_time=0.0, stop_time=DURATION, step=STEP,
                              output_interval=STEP, record=RECORD, engine="compiled"),
                transient=TRANSIENT, metrics=metrics.summarizer,
                metric_names=metrics.metric_names)


duct_cleaning.sweep_defaults = sweep_defaults
