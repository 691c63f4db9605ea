"""How the generated C integrates a macro step (the one home of the options' rules): fixed-step
RK4 or Dormand-Prince 5(4), with or without steps landing on the blocks' declared time events.
The compiled engine (:class:`fmu.compiled.CompiledEngine`) and the exported co-simulation FMUs
(:func:`fmu.export.export`) take the same ``events`` and ``solver`` options and step through
the same C function (``sk_step`` in ``fmu/runtime/sk_runtime.c``)."""
from __future__ import annotations

import math

#: the values of ``events``: fixed steps whatever the events, or landing on the time events
#: and the located state events
EVENTS = (None, "land")
#: the keys of ``solver`` as a dict, and their defaults
SOLVER_DEFAULTS = {"method": "rk4", "rtol": 1e-6, "atol": 1e-9}


def check_events(name: str, events):
    """``events`` checked (None or 'land'); ValueError naming ``name`` (the system) if not."""
    if events not in EVENTS:
        raise ValueError(f"{name}: events must be None or 'land' (steps landing on the blocks' "
                         f"time events and located state events), got {events!r}")
    return events


def check_solver(name: str, solver) -> dict:
    """The ``solver`` option as {'method', 'rtol', 'atol'}: None or 'rk4' (fixed-step RK4),
    'dopri5', or a dict with some of those keys (defaults :data:`SOLVER_DEFAULTS`; rtol [1],
    atol [state units]); ValueError naming ``name`` if it is not one of these."""
    if solver is None or isinstance(solver, str):
        solver = {"method": solver or "rk4"}
    if not isinstance(solver, dict) or set(solver) - set(SOLVER_DEFAULTS):
        raise ValueError(f"{name}: solver must be 'rk4', 'dopri5' or a dict with keys "
                         f"method, rtol, atol; got {solver!r}")
    out = dict(SOLVER_DEFAULTS, **solver)
    if out["method"] not in ("rk4", "dopri5"):
        raise ValueError(f"{name}: solver method must be 'rk4' or 'dopri5', got "
                         f"{out['method']!r}")
    for key in ("rtol", "atol"):
        v = out[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: solver {key} must be a positive number, got {v!r}")
        out[key] = float(v)
    return out


def describe(events, solver: dict, step: float) -> str:
    """The stepping in words, for an FMU's description and messages: e.g. 'fixed-step RK4
    (solver_step 0.001 s)' or 'Dormand-Prince 5(4), rtol 1e-06, atol 1e-09, steps landing
    on the blocks' time events and located state events'."""
    if solver["method"] == "dopri5":
        text = f"Dormand-Prince 5(4) with error control, rtol {solver['rtol']:g}, atol " \
               f"{solver['atol']:g}"
    else:
        text = f"fixed-step RK4 (solver_step {step:g} s)"
    return text + (", steps landing on the blocks' time events and located state events"
                   if events == "land" else "")


def c_header(events, solver: dict) -> str:
    """sk_options.h of an exported FMU: the stepping of its doStep as C macros."""
    land, dopri5 = int(events == "land"), int(solver["method"] == "dopri5")
    return ("/* how doStep integrates (fmu.stepping, chosen at export): SK_OPT_LAND 1 lands the\n"
            "   steps on the blocks' time events and located state events; SK_OPT_DOPRI5 1 integrates by Dormand-Prince\n"
            "   5(4) within SK_OPT_RTOL, SK_OPT_ATOL, else RK4 at solver_step */\n"
            f"#define SK_OPT_LAND {land}\n#define SK_OPT_DOPRI5 {dopri5}\n"
            f"#define SK_OPT_RTOL {solver['rtol']!r}\n#define SK_OPT_ATOL {solver['atol']!r}\n")


__all__ = ["EVENTS", "SOLVER_DEFAULTS", "check_events", "check_solver", "describe", "c_header"]
