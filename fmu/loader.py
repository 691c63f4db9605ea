"""``fmu.load``: an FMU as a co-simulation component, in this process
(:class:`fmu.importer.FMUComponent`) or in a process of its own
(:class:`fmu.isolated.IsolatedFMU`, which runs an FMUComponent in the child): the one choice
above both modules."""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

from cosim.component import Component

from .archive import ArchiveLimits
from .importer import FMUComponent
from .isolated import IsolatedFMU


def load(path, name: Optional[str] = None, *, kind: Optional[str] = None, substeps: int = 1,
         max_discard_retries: int = 0, event_tolerance: float = 1e-12,
         logging_on: bool = False, validate: bool = True, strip_prefix: str = "",
         solver: str = "rk4", tolerance: Optional[float] = None, event_mode: bool = False,
         limits: Optional[ArchiveLimits] = None, isolate: bool = False,
         step_timeout: Optional[float] = None,
         run_timeout: Optional[float] = None) -> Union["FMUComponent", Component]:
    """Load an FMU as a component.

    name: instance name (default: the model name, made an identifier: 'Van der Pol' ->
    'Van_der_Pol'). kind: 'cs' or 'me' (default: co-simulation if the FMU supports it).
    substeps: RK4 steps per macro step (model exchange, solver='rk4').
    max_discard_retries: halvings of the step after a Discard (0: a Discard is an error).
    event_tolerance [s]: width of the final bracket of a state event located by bisection.
    solver: model exchange, 'rk4' (fixed step) or 'cvode' (SUNDIALS CVode, BDF, variable
    step). tolerance: model exchange, CVode's relative tolerance (default: the
    DefaultExperiment's, else 1e-6; absolute tolerance: tolerance x the state's nominal
    value); co-simulation, the relative tolerance the FMU's own solver is given
    (``fmi2SetupExperiment`` / ``fmi3EnterInitializationMode``; default: the
    DefaultExperiment's, as fmpy passes it, else none: toleranceDefined false). event_mode: FMI 3.0
    co-simulation in Event Mode at the FMU's events (needs hasEventMode). logging_on: ask the
    FMU for debug logging. strip_prefix: removed from input/output variable names before they
    become port names (``load(p, strip_prefix="motor.")`` turns ``motor.tau_cmd[1..2]`` into
    port ``tau_cmd``). limits: what reading the archive may cost (fmu.archive.ArchiveLimits).

    isolate: run the FMU in a child process of its own (:class:`fmu.isolated.IsolatedFMU`,
    the same component interface): a segfault, abort or exit() in the FMU becomes an
    FMUCrashedError, the results so far kept. step_timeout [s]: the longest any one call
    into the FMU may take; run_timeout [s]: the longest a run may take from setup(), wall
    clock; beyond either the FMU's process is stopped and FMUTimeoutError raised. The
    timeouts need isolate=True (a hung FMU can only be stopped in a process of its own).
    """
    options = dict(kind=kind, substeps=substeps, max_discard_retries=max_discard_retries,
                   event_tolerance=event_tolerance, logging_on=logging_on, validate=validate,
                   strip_prefix=strip_prefix, solver=solver, tolerance=tolerance,
                   event_mode=event_mode, limits=limits)
    if isolate:
        return IsolatedFMU(path, name, step_timeout=step_timeout, run_timeout=run_timeout,
                           **options)
    given = [k for k, v in (("step_timeout", step_timeout), ("run_timeout", run_timeout))
             if v is not None]
    if given:
        raise ValueError(f"{Path(path).name}: {' and '.join(given)} "
                         f"need{'s' if len(given) == 1 else ''} isolate=True (a hung FMU can "
                         f"only be stopped in a process of its own)")
    return FMUComponent(path, name, **options)


__all__ = ["load"]
