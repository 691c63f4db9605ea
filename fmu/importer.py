"""External FMUs (FMI 2.0 and 3.0, co-simulation or model exchange) as co-simulation components.

``fmu.load(path, name)`` (:mod:`fmu.loader`) reads the modelDescription with fmpy, checks the
FMU, loads its binary through fmpy's FMU classes and returns an :class:`FMUComponent`: ports,
parameters, units and feedthrough as a native block has them, so the master wires, checks and
schedules it alike.

* Co-simulation FMUs step over the master's macro step (``doStep``). A Discard stops the run
  with :class:`FMUDiscardError`; with ``max_discard_retries`` > 0 it is retried from the FMU
  state saved before the step with 2, 4, ... substeps. Saving that state costs a
  get/free-FMUstate pair on every step, so retrying is asked for, not the default.
* Inputs, outputs and doStep go through :mod:`fmu.fmi_calls` (buffers built once). An input
  is written only when its value changed, and a co-simulation FMU's outputs are read again
  only after a step or a new input: in between they cannot change.
* Model-exchange FMUs are integrated here over the macro step, the inputs held as for native
  blocks: classical RK4 on ``substeps`` equal steps (``solver='rk4'``, the default), or
  SUNDIALS CVode (BDF, variable step, ``solver='cvode'`` with a relative ``tolerance``). State
  events are located on the sign change of the event indicators (RK4: bisection to
  ``event_tolerance`` seconds; CVode: its rootfinding), time events are stepped to exactly,
  ``completedIntegratorStep`` is called after every accepted step, and events are iterated
  until no discrete state needs an update. After every step the FMU holds the step's end
  point, with or without states and event indicators.
* A termination request of the FMU (FMI 2.0 Discard with fmi2Terminated, FMI 3.0
  terminateSimulation, or terminateSimulation in event iteration) at the end of a macro step
  completes that step, so its outputs are recorded; the next step raises
  :class:`FMUTerminatedError` with the time the FMU reached. A request inside a step raises
  at once with that time.
* FMI 3.0 co-simulation with ``event_mode=True`` (``hasEventMode``): the FMU is instantiated
  with eventModeUsed; when doStep asks for event handling the component iterates the
  discrete states in Event Mode, and changed Integer/Boolean inputs are set in Event Mode.
  Scheduled execution (clocks and model partitions) is not supported and is refused by name.
* FMI 3.0 array variables are ports of all their elements (row-major).
* The archive is checked and only what a run needs is extracted (``fmu.archive``): the
  binaries of this platform and ``resources/``, within ``limits``.
* Warnings are logged with the FMU's own messages (logger ``fmu.importer``); Error and Fatal
  raise :class:`FMUError` naming the instance, the call and the time, with the FMU's log.
"""
from __future__ import annotations

import collections
import itertools
import logging
import math
import re
import shutil
import weakref
import zipfile
from ctypes import POINTER, byref, c_double
from operator import itemgetter
from pathlib import Path
from typing import Callable, NamedTuple, Optional, Union

import numpy as np

import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.model_description import ValidationError

from blocks.ports import REAL, ParameterError, PortError
from blocks.rk4 import rk4_step
from cosim.component import Component, as_slice, check_substeps, first_non_finite
from cosim.results import NonFiniteError, SimulationError

from .archive import DEFAULT_LIMITS, Archive, ArchiveError, ArchiveLimits
from .fmi_calls import ValueChannel, do_step, type_name, value_range
from .import_errors import (EventIterationError, FMUDiscardError, FMUError, FMUFileNotFoundError,
                            FMUInputError, FMULoadError, FMUTerminatedError, status_name)
from .import_variables import (KINDS, build_feedthrough, build_parameters, build_ports,
                               channel_refs, check_variables, element_labels, instance_name,
                               parameter_targets, size)

log = logging.getLogger(__name__)

_WARNING, _DISCARD, _ERROR, _FATAL = 1, 2, 3, 4
_NOT_RETRIED = ("not retried: load the FMU with max_discard_retries > 0 to retry it from its "
                "saved state with smaller substeps")
_LEVELS = {0: logging.DEBUG, 1: logging.WARNING, 2: logging.INFO, 3: logging.ERROR,
           4: logging.CRITICAL}
SOLVERS = ("rk4", "cvode")
_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: CVode: internal steps allowed in one macro step (beyond it the run stops with an error)
MAX_SOLVER_STEPS = 1_000_000


def check_fmu_file(path) -> Path:
    """``path`` as a Path if it is an existing zip archive; FMUFileNotFoundError or
    FMULoadError naming it otherwise."""
    path = Path(path)
    if not path.exists():
        raise FMUFileNotFoundError(f"FMU file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise FMULoadError(f"{path}: not an FMU (not a zip archive)")
    return path


def read_description(path: Path, validate: bool = True,
                     limits: Optional[ArchiveLimits] = None):
    """The modelDescription of ``path`` via fmpy, with errors that name the FMU. The archive's
    member names and the modelDescription's size are checked first (``limits``), and the
    declarations fmu.import_variables.check_variables refuses are refused."""
    path = check_fmu_file(path)
    try:
        with Archive(path, limits, "FMU") as archive:
            if "modelDescription.xml" not in archive:
                raise FMULoadError(f"{path}: the archive has no modelDescription.xml")
            archive.read_xml("modelDescription.xml", "modelDescription.xml")
    except ArchiveError as err:
        raise FMULoadError(str(err)) from None
    try:
        md = fmpy.read_model_description(str(path), validate=validate)
    except ValidationError as err:
        version = declared_version(path)
        if version is not None and version.split(".")[0] not in ("2", "3"):
            raise FMULoadError(f"{path}: FMI version {version} is not supported "
                               f"(supported: 2.0 and 3.0)") from None
        raise FMULoadError(f"{path}: modelDescription.xml is not valid: {err}") from None
    except Exception as err:  # lxml's XMLSyntaxError and fmpy's plain Exceptions
        raise FMULoadError(f"{path}: cannot read modelDescription.xml: "
                           f"{type(err).__name__}: {err}") from None
    if md.fmiMajorVersion not in (2, 3):
        raise FMULoadError(f"{path}: FMI version {md.fmiVersion} is not supported "
                           f"(supported: 2.0 and 3.0)")
    check_variables(md, str(path))
    return md


def _fmi3_attribute(path: Path, iface, attribute: str) -> bool:
    """A boolean attribute of the FMI 3.0 interface element that fmpy does not keep."""
    import xml.etree.ElementTree as ET
    tag = "CoSimulation" if iface.__class__.__name__ == "CoSimulation" else "ModelExchange"
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    element = root.find(tag)
    return element is not None and element.get(attribute) in ("true", "1")


def declared_version(path: Path) -> Optional[str]:
    """The fmiVersion attribute of the FMU's modelDescription.xml (its first element only), or
    None when it cannot be read."""
    import xml.etree.ElementTree as ET
    try:
        with zipfile.ZipFile(path) as zf, zf.open("modelDescription.xml") as fh:
            for _, element in ET.iterparse(fh, events=("start",)):
                return element.get("fmiVersion")
    except Exception:  # unreadable XML: the schema error is the better message
        return None


def _tracked(cls):
    """An fmpy FMU class that reports every Warning status to ``on_warning`` (fmpy raises
    for worse statuses and returns the others silently). The class name must keep fmpy's
    ``FMU2``/``FMU3`` prefix: fmpy picks the function prefix from it."""

    def _call(self, fname, *args):
        res = cls._call(self, fname, *args)
        if type(res) is int and res == _WARNING and "Instantiate" not in fname:
            self.on_warning(fname)
        return res

    return type(f"{cls.__name__}Tracked", (cls,), {"_call": _call})


# fmpy's C logger proxy (fmpy.logging.addLoggerProxy) keeps ONE process-wide pointer to the
# Python logger registered last. Registering a logger per FMU would leave that pointer dangling
# once the FMU is freed (a segfault at the next FMI 2.0 log message) and send every message to
# the newest FMU. So one dispatcher lives for the whole process, and each instance's
# componentEnvironment is a key that routes its messages to its own sink.
_SINKS: "weakref.WeakValueDictionary[int, _LogSink]" = weakref.WeakValueDictionary()
_SINK_KEYS = itertools.count(1)
_FMI2_DISPATCHER = None


def _fmi2_dispatcher(logger_type):
    global _FMI2_DISPATCHER
    if _FMI2_DISPATCHER is None:
        def dispatch(env, instance, status, category, message):
            sink = _SINKS.get(env or 0)
            if sink is not None:
                sink.fmi2(env, instance, status, category, message)
            else:  # an instance whose component is gone: still say what it said
                log.log(_LEVELS.get(status, logging.ERROR), "%s: %s",
                        (instance or b"?").decode(errors="replace"),
                        (message or b"").decode(errors="replace"))
        _FMI2_DISPATCHER = logger_type(dispatch)
    return _FMI2_DISPATCHER


class _LogSink:
    """Receives the FMU's log messages and Warning statuses. It holds the component only
    weakly: the fmpy object and its C callbacks point here, and the finalizer that frees
    them must not keep the component alive."""

    def __init__(self, component: "FMUComponent"):
        self.name = component.name
        self.messages: collections.deque = collections.deque(maxlen=50)
        self._component = weakref.ref(component)
        self.key = next(_SINK_KEYS)
        _SINKS[self.key] = self

    def record(self, status, category, message):
        text = f"[{status_name(status)}] {category}: {message}"
        self.messages.append(text)
        log.log(_LEVELS.get(status, logging.ERROR), "%s: %s", self.name, text)

    def fmi2(self, env, instance, status, category, message):
        self.record(status, (category or b"").decode(errors="replace"),
                    (message or b"").decode(errors="replace"))

    def fmi3(self, env, status, category, message):
        self.record(status, (category or b"").decode(errors="replace"),
                    (message or b"").decode(errors="replace"))

    def on_warning(self, call):
        comp = self._component()
        t = comp.time if comp is not None else None
        at = f" at t = {t:.9g} s" if t is not None else ""
        recent = "; ".join(list(self.messages)[-3:]) or "no message from the FMU"
        log.warning("%s: %s returned Warning%s (FMU log: %s)", self.name, call, at, recent)


class _InputGroup(NamedTuple):
    """The inputs of one FMI type, written with one Set call."""
    real: bool
    pick: Callable  # u -> the group's values: a list (a slice of u) or a tuple
    scale: Optional[list]  # unit scales (FMU value = (u - offset) / scale); None: identity
    offset: list
    convert: type  # float, int or bool: the Python type of the FMI type
    channel: ValueChannel
    signals: list


class _OutputRead(NamedTuple):
    """Outputs of one FMI type, read with one Get call."""
    channel: ValueChannel
    index: Union[slice, list]  # where in y (a slice: real values, no unit change)
    scale: Optional[list]  # y = scale * value + offset; None: identity
    offset: list
    real: bool


class FMUComponent(Component):
    """An FMU instance driven by the master. See :func:`load`."""

    def __init__(self, path, name=None, *, kind=None, substeps=1, max_discard_retries=0,
                 event_tolerance=1e-12, logging_on=False, validate=True, strip_prefix="",
                 solver="rk4", tolerance=None, event_mode=False, limits=None):
        self.path = Path(path)
        self.limits = limits or DEFAULT_LIMITS
        if not isinstance(self.limits, ArchiveLimits):
            raise TypeError(f"limits must be a fmu.archive.ArchiveLimits, got {limits!r}")
        md = read_description(self.path, validate, self.limits)
        self.model_description = md
        self.fmi_version = md.fmiMajorVersion
        self.name = name or instance_name(md.modelName)
        kind = self._choose_kind(md, kind)
        self.kind = kind
        iface = md.coSimulation if kind == "cs" else md.modelExchange
        self._interface = iface
        self._check_identifier(iface.modelIdentifier)
        self.can_get_set_state = bool(iface.canGetAndSetFMUstate)
        self.provides_directional = bool(iface.providesDirectionalDerivative) or (
            self.fmi_version == 3 and _fmi3_attribute(self.path, iface, "providesDirectionalDerivatives"))
        self.substeps = check_substeps(substeps, self.name)
        self.max_discard_retries = int(max_discard_retries)
        self.event_tolerance = float(event_tolerance)
        self.logging_on = bool(logging_on)
        self.solver, self.tolerance = self._choose_solver(md, solver, tolerance)
        self.event_mode = self._choose_event_mode(event_mode)
        owner = f"{self.name} ({self.path.name})"

        units = {u.name: u for u in md.unitDefinitions}
        self.inputs, self._in_signals, self.input_slices = build_ports(
            md.modelVariables, "input", units, owner, strip_prefix)
        self.outputs, self._out_signals, self.output_slices = build_ports(
            md.modelVariables, "output", units, owner, strip_prefix)
        self.parameters = build_parameters(md.modelVariables, owner)
        self._targets = parameter_targets(md.modelVariables, owner)  # name -> (var, element, start)
        self.feedthrough = build_feedthrough(md, self.outputs, self._out_signals,
                                             self._in_signals, owner)
        self.variables = {v.name: v for v in md.modelVariables}
        self._elements = {label: (v, k) for v in md.modelVariables if v.dimensions
                          for k, label in enumerate(element_labels(v))}
        self.u = [0.0] * sum(p.shape for p in self.inputs.values())
        for pname, port in self.inputs.items():
            if port.start is not None:
                self.u[self.input_slices[pname]] = [float(v) for v in port.start]
        self.y = [0.0] * sum(p.shape for p in self.outputs.values())
        self._step = None  # the direct doStep call (fmu.fmi_calls.do_step)
        self._u_sent = None  # the inputs as last written to the FMU (None: unknown)
        self._in_plan, self._in_last = None, []
        self._out_plans: dict = {}  # ports (None: all) -> [(channel, signals)], built on use
        self._fresh_outputs: set = set()  # output ports read since the FMU last changed
        self.display_units = {s.port: s.unit.display_units for s in
                              self._in_signals + self._out_signals if s.unit.display_units}
        self._start_values: dict[str, float] = {}

        if kind == "me":  # (state variable, element) per continuous state
            self._states = [(d.variable.derivative, k) for d in md.derivatives
                            for k in range(size(d.variable))]
            self.nx = len(self._states)
            self.nz = md.numberOfEventIndicators
        else:
            self._states, self.nx, self.nz = [], 0, 0
        self.state_names = [element_labels(v)[k] if v.dimensions else v.name
                            for v, k in self._states]
        self._x = np.zeros(self.nx)
        self._dx = np.zeros(self.nx)
        self._z = np.zeros(self.nz)
        self._xbuf = np.zeros(self.nx)
        self._p_x, self._p_dx, self._p_z = (a.ctypes.data_as(POINTER(c_double))
                                            for a in (self._xbuf, self._dx, self._z))
        self.event_times: list[float] = []
        self.time: Optional[float] = None
        #: (time [s], FMI call) of the FMU's termination request in the last run, else None
        self.termination: Optional[tuple[float, str]] = None
        self._ended_u: Optional[list] = None  # the inputs held over the final step
        self._cvode = None  # fmu.cvode.CVode while a CVode run goes on
        self._cvode_t: Optional[float] = None  # where it stands [s]
        self._cvode_u: Optional[list] = None  # the inputs its history was built with
        self._mode = "new"
        self._next_event: Optional[float] = None
        self._last_discrete: list = []
        self._sink = _LogSink(self)
        self.fmu_log = self._sink.messages  # the FMU's latest log messages
        self._io = self._io_plan()
        self._unzipdir = self._extract(md)
        self._fmu = self._open_binary(md)
        self._finalizer = weakref.finalize(self, _release, self._fmu, self._unzipdir)
        self._instantiate()
        self._input_plan()  # its channels need the instance
        if self.kind == "cs":  # with retries, a state saved before a substep may come back
            self._step = do_step(self._fmu, self.fmi_version,
                                 keep_history=self.max_discard_retries > 0)

    # -- loading ---------------------------------------------------------------------------------
    def _choose_kind(self, md, kind):
        available = [k for k, i in (("cs", md.coSimulation), ("me", md.modelExchange)) if i]
        supported = [{"cs": "co-simulation", "me": "model exchange"}[k] for k in available]
        if getattr(md, "scheduledExecution", None) is not None:
            supported.append("scheduled execution")
        if kind is not None and kind not in ("cs", "me"):
            raise ValueError(f"{self.name}: kind must be 'cs' or 'me', got {kind!r}")
        if kind is None and available:
            return available[0]
        if kind in available:
            return kind
        if not available and getattr(md, "scheduledExecution", None) is not None:
            clocks = [v.name for v in md.modelVariables if v.type == "Clock"]
            raise FMULoadError(
                f"{self.path}: the FMU has FMI 3.0 scheduled execution only (model partitions "
                f"activated by the clocks {', '.join(clocks) or '(none declared)'}); the "
                f"importer runs co-simulation and model-exchange FMUs and does not support "
                f"scheduled execution")
        if kind is None:
            raise FMULoadError(f"{self.path}: the FMU supports neither co-simulation nor "
                               f"model exchange")
        raise FMULoadError(f"{self.path}: the FMU does not support "
                           f"{'co-simulation' if kind == 'cs' else 'model exchange'} "
                           f"(it supports: {', '.join(supported) or 'nothing'})")

    def _check_identifier(self, ident) -> None:
        """The modelIdentifier names the binary: FMI requires a C identifier, so that it can
        name no file outside binaries/<platform>/ ('../x' would)."""
        if not isinstance(ident, str) or not _C_IDENTIFIER.fullmatch(ident):
            raise FMULoadError(f"{self.path}: modelIdentifier {ident!r} is not a C identifier "
                               f"(FMI requires one; it names the binary "
                               f"binaries/<platform>/<modelIdentifier>"
                               f"{fmpy.sharedLibraryExtension})")

    def _choose_solver(self, md, solver, tolerance):
        if solver not in SOLVERS:
            raise ValueError(f"{self.name}: solver must be one of {', '.join(SOLVERS)}, got "
                             f"{solver!r}")
        if self.kind != "me" and solver != "rk4":
            raise ValueError(f"{self.name}: solver {solver!r} is for model exchange; "
                             f"{self.path.name} is loaded for co-simulation (kind='me' to "
                             f"integrate it here)")
        source = "tolerance"
        if tolerance is None:
            de = md.defaultExperiment
            if de is not None and de.tolerance:
                tolerance, source = de.tolerance, f"{self.path.name}: DefaultExperiment tolerance"
            elif self.kind == "cs":  # none: toleranceDefined false
                return solver, None
            else:
                tolerance = 1e-6
        elif self.kind != "cs" and solver != "cvode":
            raise ValueError(f"{self.name}: tolerance is CVode's; give solver='cvode' with it "
                             f"(RK4 has a fixed step: substeps)")
        # a co-simulation FMU's is passed to its own solver, as fmpy does
        try:
            value = float(tolerance)
        except (TypeError, ValueError):
            value = math.nan
        if not (math.isfinite(value) and 0 < value < 1):
            raise ValueError(f"{self.name}: {source} must be in (0, 1), got {tolerance!r}")
        return solver, value

    def _choose_event_mode(self, event_mode) -> bool:
        if not event_mode:
            return False
        if self.fmi_version != 3 or self.kind != "cs":
            raise ValueError(f"{self.name}: event_mode is for FMI 3.0 co-simulation; "
                             f"{self.path.name} is loaded as FMI {self.fmi_version} "
                             f"{'co-simulation' if self.kind == 'cs' else 'model exchange'}")
        if not (getattr(self._interface, "hasEventMode", False)
                or _fmi3_attribute(self.path, self._interface, "hasEventMode")):
            raise FMULoadError(f"{self.path}: event_mode needs hasEventMode=\"true\" in the "
                               f"FMU's <CoSimulation> element; it does not declare it")
        return True

    def _library_path(self, md) -> str:
        return f"{self._binary_dir()}{self._interface.modelIdentifier}{fmpy.sharedLibraryExtension}"

    def _binary_dir(self) -> str:
        plat = fmpy.platform if self.fmi_version == 2 else fmpy.platform_tuple
        return f"binaries/{plat}/"

    def _extract(self, md) -> str:
        """A temporary folder with what a run needs: modelDescription.xml, this platform's
        binaries and resources/ (not sources/, documentation/, extra/, other platforms)."""
        wanted = self._library_path(md)
        binaries = self._binary_dir()
        try:
            with Archive(self.path, self.limits, "FMU") as archive:
                if wanted not in archive:
                    names = archive.names()
                    found = sorted({n.split("/")[1] for n in names if n.startswith("binaries/")
                                    and n.count("/") >= 2 and n.split("/")[1]})
                    raise FMULoadError(f"{self.path}: no binary for this platform ({wanted} is "
                                       f"missing); binaries in the FMU: "
                                       f"{', '.join(found) or 'none'}")
                root = archive.extract(lambda n: n == "modelDescription.xml"
                                       or n.startswith(binaries) or n.startswith("resources/"),
                                       prefix="sk_fmu_")
        except ArchiveError as err:
            raise FMULoadError(str(err)) from None
        (root / "resources").mkdir(exist_ok=True)  # FMUs get a resource location regardless
        return str(root)

    def _open_binary(self, md):
        from fmpy.fmi2 import FMU2Model, FMU2Slave
        from fmpy.fmi3 import FMU3Model, FMU3Slave
        classes = {(2, "cs"): FMU2Slave, (2, "me"): FMU2Model, (3, "cs"): FMU3Slave,
                   (3, "me"): FMU3Model}
        cls = _tracked(classes[(self.fmi_version, self.kind)])
        try:
            fmu = cls(guid=md.guid, unzipDirectory=self._unzipdir,
                      modelIdentifier=self._interface.modelIdentifier, instanceName=self.name)
        except Exception as err:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            raise FMULoadError(f"{self.path}: cannot load the binary "
                               f"{self._library_path(md)}: {err}") from None
        fmu.on_warning = self._sink.on_warning
        return fmu

    def _instantiate(self):
        fmu = self._fmu
        try:
            if self.fmi_version == 2:
                from fmpy import calloc, free
                from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
                from fmpy.logging import addLoggerProxy
                cb = fmi2CallbackFunctions()
                cb.logger = _fmi2_dispatcher(fmi2CallbackLoggerTYPE)
                cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
                cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
                cb.componentEnvironment = self._sink.key  # routes this instance's messages
                addLoggerProxy(byref(cb))  # formats the variadic message in C
                fmu.instantiate(callbacks=cb, loggingOn=self.logging_on)  # fmu keeps cb
            elif self.kind == "cs":
                fmu.instantiate(loggingOn=self.logging_on, logMessage=self._sink.fmi3,
                                eventModeUsed=self.event_mode)
            else:
                fmu.instantiate(loggingOn=self.logging_on, logMessage=self._sink.fmi3)
        except FMICallException as err:
            raise self._failure(err.function, err.status, None) from None
        except Exception as err:
            raise FMULoadError(f"{self.name} ({self.path.name}): instantiation failed: {err}"
                               + self._log_text()) from None
        self._mode = "instantiated"

    # -- errors ----------------------------------------------------------------------------------
    def _log_text(self) -> str:
        return ("\nFMU log (latest last):\n  " + "\n  ".join(self.fmu_log)) if self.fmu_log else ""

    def _failure(self, call, status, t, detail=""):
        if status == _FATAL:
            self._mode = "fatal"
        elif status == _ERROR:
            self._mode = "error"
        cls = FMUDiscardError if status == _DISCARD else FMUError
        return cls(self.name, call, status, t, list(self.fmu_log), detail)

    def _call(self, t, fn, *args):
        """Run an fmpy call; Error/Fatal/Discard become typed errors naming the call and t."""
        try:
            return fn(*args)
        except FMICallException as err:
            raise self._failure(err.function, err.status, t) from None

    # -- parameters ------------------------------------------------------------------------------
    def set_parameters(self, **values) -> None:
        """Set parameters and start values by FMU variable name (in the FMU's own unit); an
        FMI 3.0 array by its name (all elements, row-major) or element by element
        (``**{"A[1,2]": 0.5}``). They take effect at the next setup()."""
        expanded = {}
        for vname, value in values.items():
            var = self.variables.get(vname)
            if var is not None and var.dimensions and element_labels(var)[0] in self._targets:
                labels = element_labels(var)
                flat = np.ravel(np.asarray(value, dtype=object)).tolist()
                if len(flat) != len(labels):
                    raise ParameterError(f"{self.name}: array parameter {vname!r} has "
                                         f"{len(labels)} elements, got {len(flat)} values")
                expanded.update(zip(labels, flat))
            else:
                expanded[vname] = value
        new = {}
        for vname, value in expanded.items():
            if vname not in self.parameters:
                hint = ""
                if vname in self.variables:
                    v = self.variables[vname]
                    causality = v.causality or "local"
                    article = "an" if causality[0] in "aeiou" else "a"
                    hint = f" ({vname!r} is {article} {causality} {v.variability} variable)"
                raise ParameterError(f"{self.name}: no parameter or start value {vname!r} in "
                                     f"{self.path.name}{hint}; settable: "
                                     f"{', '.join(self.parameters) or 'none'}")
            number = self.parameters[vname].validate(value, self.name)
            vtype = self._targets[vname][0].type
            if vtype not in ("Real", "Float64", "Float32") and number != round(number):
                raise ParameterError(f"{self.name}: parameter {vname!r} is {vtype}, got {value!r}")
            bounds = value_range(self.fmi_version, vtype)
            if bounds is not None and not bounds[0] <= number <= bounds[1]:
                raise ParameterError(f"{self.name}: parameter {vname!r} = {value!r} is outside "
                                     f"the range {bounds[0]}..{bounds[1]} of {vtype}")
            new[vname] = number
        self._start_values.update(new)

    def parameter_values(self) -> dict[str, float]:
        """The parameters' current values by name (those set, else the start values)."""
        return {n: self._start_values.get(n, p.default) for n, p in self.parameters.items()}

    # -- variable access -------------------------------------------------------------------------
    def _accessors(self, fmi_type):
        """fmpy's getter and setter of one FMI type, and the Python type of its values."""
        name = type_name(self.fmi_version, fmi_type)
        conv = float if name in ("Real", "Float64", "Float32") else \
            (bool if name == "Boolean" else int)
        return getattr(self._fmu, f"get{name}"), getattr(self._fmu, f"set{name}"), conv

    def _io_plan(self):
        """Signals grouped by FMI type: one get/set call per type and port group."""
        def group(signals):
            by_type = {}
            for s in signals:
                by_type.setdefault(s.fmi_type, []).append(s)
            return by_type
        return group(self._in_signals), group(self._out_signals)

    def _input_plan(self):
        """An _InputGroup per FMI type, built after instantiation (the channels need the
        instance)."""
        if self._in_plan is None:
            plan = []
            for fmi_type, signals in self._io[0].items():
                _, _, conv = self._accessors(fmi_type)
                index = [s.index for s in signals]
                scale = [s.unit.scale for s in signals]
                offset = [s.unit.offset for s in signals]
                identity = all(o == 0 for o in offset) and all(k == 1 for k in scale)
                sl = as_slice(index)
                pick = itemgetter(sl) if sl is not None else itemgetter(*index)
                channel = ValueChannel(self._fmu, self.fmi_version, "Set", fmi_type,
                                       *channel_refs(signals))
                plan.append(_InputGroup(signals[0].kind == REAL, pick,
                                        None if identity else scale, offset, conv, channel,
                                        signals))
            self._in_plan = plan
            self._in_last = [None] * len(plan)  # values last written per group (None: unknown)
        return self._in_plan

    def _forget_written_inputs(self):
        """After reset or a restored FMU state the FMU's inputs are no longer what we wrote."""
        self._in_last = [None] * len(self._in_plan or ())
        self._u_sent = None
        self._fresh_outputs.clear()

    def _write_inputs(self, t, discrete=True):
        """Inputs u to the FMU; ``discrete=False`` skips Integer/Boolean inputs (a model-exchange
        FMU takes those only in event mode). A group whose values did not change since the last
        write is not sent again: the FMU keeps its inputs (FMI 2.0 3.2.3 / FMI 3.0 2.2.6)."""
        u = self.u
        if discrete and u == self._u_sent:  # the common case, one comparison of two lists
            return
        last = self._in_last
        for k, (real, pick, *_) in enumerate(self._in_plan):
            picked = pick(u)
            if picked == last[k] or not (discrete or real):
                continue
            self._fresh_outputs.clear()  # before the call: it may fail half way
            self._send(t, self._in_plan[k], picked)
            last[k] = picked
        # u as the FMU now has it; after a real-only write the discrete part may differ
        self._u_sent = u[:] if discrete else None

    def _send(self, t, group, picked) -> None:
        """One input group's values (as ``pick`` took them from u) to the FMU."""
        _, _, scale, offset, conv, channel, signals = group
        values = picked if picked.__class__ is list else list(picked)  # a tuple
        if scale is not None:
            values = [(v - o) / c for v, o, c in zip(values, offset, scale)]
        if not math.isfinite(sum(values)):
            s = signals[first_non_finite(values)]
            raise NonFiniteError(f"{self.name}: input {s.port} (FMU variable "
                                 f"{s.variable.name!r}) is {self.u[s.index]} at "
                                 f"t = {t:.9g} s", time=t, component=self.name)
        channel.values[:] = values if conv is float else self._discrete_values(t, group, values)
        status = channel.call()
        if status:
            self._check(t, channel.function, status)

    def _discrete_values(self, t, group, values) -> list:
        """Integer/Boolean input values as the FMU takes them; a value that is not integral,
        outside the FMI type's range, or a Boolean other than 0/1 is an FMUInputError naming
        the port (ctypes would wrap or truncate it without a word)."""
        _, _, _, _, conv, _, signals = group
        out = []
        for v, s in zip(values, signals):
            integral = v.__class__ is int or float(v).is_integer()
            if conv is bool:
                if not integral or v not in (0, 1):
                    raise self._input_error(t, s, v, "a Boolean input takes 0 or 1")
                out.append(bool(v))
                continue
            if not integral:
                raise self._input_error(t, s, v, f"{s.fmi_type} takes integers")
            number = int(v)
            lo, hi = value_range(self.fmi_version, s.fmi_type)
            if not lo <= number <= hi:
                raise self._input_error(t, s, v, f"outside the range {lo}..{hi} of "
                                                 f"{s.fmi_type}")
            out.append(number)
        return out

    def _input_error(self, t, s, value, why) -> FMUInputError:
        element = "" if self.inputs[s.port].shape == 1 else \
            f"[{s.index - self.input_slices[s.port].start + 1}]"
        return FMUInputError(f"{self.name}: input {self.name}.{s.port}{element} (FMU variable "
                             f"{s.label!r}) is {value!r} at t = {t:.9g} s: {why}",
                             time=t, component=self.name)

    def _output_plan(self, ports) -> list:
        """An _OutputRead per FMI type for ``ports`` (a tuple of port names; None: every
        output), kept for the next time."""
        plan = []
        for fmi_type, signals in self._io[1].items():
            chosen = [s for s in signals if ports is None or s.port in ports]
            if chosen:
                index = [s.index for s in chosen]
                scale = [s.unit.scale for s in chosen]
                offset = [s.unit.offset for s in chosen]
                identity = all(k == 1 for k in scale) and all(o == 0 for o in offset)
                real = chosen[0].kind == REAL
                plan.append(_OutputRead(ValueChannel(self._fmu, self.fmi_version, "Get", fmi_type,
                                                     *channel_refs(chosen)),
                                        (as_slice(index) if identity and real else None) or index,
                                        None if identity else scale, offset, real))
        self._out_plans[ports] = plan
        return plan

    def _read_outputs(self, t, ports=None):
        """Outputs of ``ports`` (a tuple; None: all) into y, unless unchanged since read."""
        fresh = self._fresh_outputs
        if fresh and (ports in fresh or None in fresh):
            return
        plan = self._out_plans.get(ports) or self._output_plan(ports)
        y, finite = self.y, True
        for channel, index, scale, offset, real in plan:
            status = channel.call()
            if status:
                self._check(t, channel.function, status)
            if index.__class__ is slice:  # real values, no unit change: one copy
                y[index] = values = channel.values[:]
            elif scale is not None:
                values = [k * v + o for v, k, o in zip(channel.values, scale, offset)]
                for i, v in zip(index, values):
                    y[i] = v
            else:
                values = [float(v) for v in channel.values]
                for i, v in zip(index, values):
                    y[i] = v
            finite = finite and math.isfinite(sum(values))
        # A model-exchange FMU's outputs move with time and states; a non-finite value must be
        # read (and reported) again, never served from here.
        if self.kind == "cs" and finite:
            fresh.add(ports)

    def _check(self, t, call: str, status: int) -> None:
        """Report a Warning; raise the typed error of Discard, Error or Fatal."""
        if status == 0:
            return
        if status == _WARNING:
            self._sink.on_warning(call)
            return
        raise self._failure(call, status, t)

    def get_variable(self, vname: str) -> float:
        """Current value of any FMU variable by name, or of an array element ('x[2]',
        'A[1,2]'), in FMU units."""
        if vname in self._elements:
            var, k = self._elements[vname]
        elif vname in self.variables and not self.variables[vname].dimensions:
            var, k = self.variables[vname], 0
        else:
            raise PortError(f"{self.name}: no variable {vname!r} in {self.path.name}"
                            + (" (an array: name an element, e.g. "
                               f"{element_labels(self.variables[vname])[0]!r})"
                               if vname in self.variables else ""))
        getter, _, _ = self._accessors(var.type)
        args = (size(var),) if var.dimensions else ()
        return float(self._call(self.time, getter, [var.valueReference], *args)[k])

    @property
    def in_signals(self) -> tuple:
        """The FMU's input variables as Signals (value reference, FMI type, unit map, the
        element of ``u`` it feeds), in port order."""
        return tuple(self._in_signals)

    @property
    def out_signals(self) -> tuple:
        """The FMU's output variables as Signals (the element of ``y`` each fills)."""
        return tuple(self._out_signals)

    @property
    def start_values(self) -> dict[str, float]:
        """Parameter and start values set by ``set_parameters`` (variable name -> value),
        applied at every setup."""
        return dict(self._start_values)

    def input_variables(self) -> dict:
        """FMU input variable name -> (input reference 'port' or 'port[i]', its Signals): the
        names an input file's columns use (an array variable is its whole port)."""
        out = {}
        for sig in self._in_signals:
            entry = out.setdefault(sig.variable.name, [sig.port, []])
            entry[1].append(sig)
        for name, (port, sigs) in out.items():
            sl = self.input_slices[port]
            if len(sigs) != sl.stop - sl.start:  # one element of a vector port
                out[name][0] = f"{port}[{sigs[0].index - sl.start + 1}]"
        return {name: tuple(v) for name, v in out.items()}

    def probes(self):
        result = {}
        for i, n in enumerate(self.state_names):
            # before exitInitializationMode the states are only readable as variables
            result[n] = (lambda i=i, n=n: self.get_variable(n) if self._mode == "initialization"
                         else self._x[i])
        for vname, var in self.variables.items():
            if vname not in result and var.type in KINDS and not var.dimensions \
                    and var.causality in ("local", "parameter", "calculatedParameter"):
                result[vname] = lambda n=vname: self.get_variable(n)
        return result

    # -- life cycle ------------------------------------------------------------------------------
    def setup(self, start_time: float) -> None:
        f = self._fmu
        if self._mode == "fatal":
            raise FMUError(self.name, "setup", _FATAL, start_time, list(self.fmu_log),
                           "the FMU reported Fatal earlier; load it again")
        if self._mode != "instantiated":
            self._call(start_time, f.reset)
            self._mode = "instantiated"
        self._forget_written_inputs()
        self.fmu_log.clear()
        self.event_times = []
        self.time = float(start_time)
        self._apply_start_values(start_time)
        self.termination, self._ended_u = None, None
        self._close_cvode()
        # a co-simulation FMU's own solver gets the relative tolerance (model exchange: our
        # integrator's, not the FMU's)
        tolerance = self.tolerance if self.kind == "cs" else None
        if self.fmi_version == 2:
            self._call(start_time, f.setupExperiment, tolerance, start_time)
            self._call(start_time, f.enterInitializationMode)
        else:
            self._call(start_time, f.enterInitializationMode, tolerance, start_time)
        self._mode = "initialization"

    def _apply_start_values(self, t) -> None:
        """set_parameters' values to the FMU (an array variable in one call, its other
        elements at their start values)."""
        by_variable: dict[int, tuple] = {}
        for label, value in self._start_values.items():
            var, k, _ = self._targets[label]
            if id(var) not in by_variable:
                starts = [self._targets[lab][2] for lab in element_labels(var)] \
                    if var.dimensions else [None]
                by_variable[id(var)] = (var, starts)
            by_variable[id(var)][1][k] = value
        for var, values in by_variable.values():
            _, setter, conv = self._accessors(var.type)
            if any(v is None for v in values):
                raise ParameterError(f"{self.name}: array {var.name!r} has elements without a "
                                     f"start value; set all of them")
            self._call(t, setter, [var.valueReference],
                       [conv(round(v)) if conv is int else conv(v) for v in values])

    def _exit_initialization(self, t):
        self._write_inputs(t)
        self._call(t, self._fmu.exitInitializationMode)
        self._fresh_outputs.clear()
        if self.kind == "me":
            self._event_iteration(t, enter=False, initial=True)
            self._last_discrete = self._discrete_inputs()
        elif self.event_mode:  # eventModeUsed: the FMU leaves initialization in Event Mode
            self._cs_event_iteration(t, enter=False, event=False)
            self._last_discrete = self._discrete_inputs()
        self._mode = "running"

    def evaluate(self, t, outputs=None):
        if outputs is not None and outputs.__class__ is not tuple:
            outputs = tuple(outputs)  # hashable: the key of the output plans
        if self._mode == "ended":
            return self._evaluate_ended(t, outputs)
        if self.kind == "cs":
            if self.u != self._u_sent and not self.event_mode:
                self._write_inputs(t)
            elif self.u != self._u_sent:  # event mode: discrete inputs wait for do_step
                self._write_inputs(t, discrete=False)
            fresh = self._fresh_outputs
            if fresh and (outputs in fresh or None in fresh):
                return False  # unchanged since read (and checked)
            self._read_outputs(t, outputs)
            return True
        continuous = self._mode == "running"
        self._write_inputs(t, discrete=not continuous)
        if continuous:
            self._set_point(t, self._x)
        self._read_outputs(t, outputs)

    def _evaluate_ended(self, t, outputs):
        """Outputs at the end of the final step, after the FMU asked to terminate: no input
        may be set any more, so an output that depends directly on an input that changed since
        cannot be given."""
        ports = outputs if outputs is not None else tuple(self.outputs)
        fed = {i for o in ports for i in self.feedthrough.get(o, ())}
        changed = [i for i in sorted(fed) if self.u[self.input_slices[i]]
                   != self._ended_u[self.input_slices[i]]]
        if changed:
            end, call = self.termination
            raise FMUTerminatedError(self.name, call, end, list(self.fmu_log),
                                     f"outputs {', '.join(ports)} depend directly on the inputs "
                                     f"{', '.join(changed)}, which changed at t = {t:.9g} s "
                                     f"after the FMU ended")
        self._read_outputs(t, outputs)
        return True

    def _discrete_inputs(self):
        return [self.u[s.index] for s in self._in_signals if s.kind != REAL]

    def leave_initialization(self, t: float) -> None:
        """Exit initialization mode at ``t`` [s] if the FMU is in it (the first do_step does it
        otherwise): lets fmu.isolated tell a crash in exitInitializationMode from one in the
        first doStep."""
        if self._mode == "initialization":
            self._exit_initialization(t)

    def do_step(self, t, h):
        if self._mode == "initialization":
            self._exit_initialization(t)
        elif self._mode == "ended":
            end, call = self.termination
            raise FMUTerminatedError(self.name, call, end, list(self.fmu_log))
        elif self._mode != "running":
            raise FMUError(self.name, "do_step", _ERROR, t, list(self.fmu_log),
                           f"the FMU is {self._mode}, not running (call setup first)")
        try:
            if self.kind == "cs":
                if self.event_mode and self._discrete_inputs() != self._last_discrete:
                    self._cs_event_iteration(t, inputs=True, event=False)
                if self.u != self._u_sent:
                    self._write_inputs(t)
                self._fresh_outputs.clear()
                if self.max_discard_retries:
                    self._cs_retrying_advance(t, h)
                else:  # the hot path: straight to doStep
                    self._cs_step(t, h)
            else:
                if self._discrete_inputs() != self._last_discrete:
                    # a changed Integer/Boolean input is an event for a model-exchange FMU
                    self._call(t, self._fmu.enterEventMode)
                    self._write_inputs(t)
                    self._event_iteration(t, enter=False)
                    self._last_discrete = self._discrete_inputs()
                self._write_inputs(t, discrete=False)
                self._me_advance(t, h)
        except FMUTerminatedError as err:
            self._mode = "ended"
            self.termination = (err.time, err.call)
            if not self._reached(err.time, t, h):
                log.info("%s: %s requested termination at t = %.9g s, inside the step "
                         "[%.9g, %.9g] s", self.name, err.call, err.time, t, t + h)
                raise
            # the step is complete: its outputs at t + h are recorded, the next step ends
            self.termination = (t + h, err.call)
            self._ended_u = list(self.u)
            log.info("%s: %s requested termination at t = %.9g s", self.name, err.call, t + h)
        self.time = t + h

    @staticmethod
    def _reached(t_fmu, t, h) -> bool:
        """Whether the FMU's time ``t_fmu`` is the end t + h of the step (to rounding: the
        FMU may count its own internal steps)."""
        return t_fmu is not None and abs(t_fmu - (t + h)) <= 1e-9 * h

    def terminate(self) -> None:
        """Terminate the FMU's simulation (an error is logged, not raised: results are kept)."""
        self._close_cvode()
        if self._mode in ("initialization", "running", "ended"):
            try:
                self._fmu.terminate()
                self._mode = "terminated"
            except FMICallException as err:
                self._mode = "error"
                log.error("%s: %s returned %s during terminate%s", self.name, err.function,
                          status_name(err.status), self._log_text())

    def close(self) -> None:
        """Free the instance and delete the extracted files (also done when collected)."""
        self.terminate()
        self._mode = "closed"
        self._finalizer()

    # -- state -----------------------------------------------------------------------------------
    def get_state(self):
        """A restorable snapshot (needs canGetAndSetFMUstate)."""
        if not self.can_get_set_state:
            raise FMUError(self.name, "get_state", _ERROR, self.time, (),
                           "the FMU cannot get and set its state (canGetAndSetFMUstate=false)")
        get = self._fmu.getFMUstate if self.fmi_version == 2 else self._fmu.getFMUState
        return _Snapshot(self, self._call(self.time, get))

    def set_state(self, state) -> None:
        """Restore an FMU state saved by :meth:`get_state`."""
        setter = self._fmu.setFMUstate if self.fmi_version == 2 else self._fmu.setFMUState
        self._call(self.time, setter, state.pointer)
        self._forget_written_inputs()
        self.time, self._mode = state.time, state.mode
        self._x[:], self._next_event = state.x, state.next_event
        if self.kind == "me" and self._mode == "running":
            self._z[:] = self._indicators(self.time, self._x)

    # -- co-simulation ---------------------------------------------------------------------------
    def _cs_retrying_advance(self, t, h):
        """doStep over [t, t + h]; a Discard is retried from the state saved before the step
        with 2, 4, ... substeps, at most max_discard_retries times."""
        snapshot = self.get_state() if self.can_get_set_state else None
        try:
            n = 1
            for attempt in range(self.max_discard_retries + 1):
                try:
                    dt = h / n
                    for k in range(n):
                        self._cs_step(t + k * dt, dt if k < n - 1 else t + h - (t + k * dt))
                    return
                except FMUDiscardError as err:
                    if snapshot is None:
                        raise FMUDiscardError(self.name, err.call, _DISCARD, err.time, err.log,
                                              "the FMU cannot restore its state "
                                              "(canGetAndSetFMUstate=false), so the step "
                                              "cannot be retried") from None
                    if not self._interface.canHandleVariableCommunicationStepSize:
                        self.set_state(snapshot)
                        raise FMUDiscardError(self.name, err.call, _DISCARD, err.time, err.log,
                                              "the FMU does not accept other step sizes "
                                              "(canHandleVariableCommunicationStepSize=false), "
                                              "so the step cannot be retried with substeps; "
                                              f"state restored to t = {t:.9g} s") from None
                    self.set_state(snapshot)
                    if attempt == self.max_discard_retries:
                        raise FMUDiscardError(
                            self.name, err.call, _DISCARD, err.time, err.log,
                            f"still discarded with {n} substeps of {dt:.3g} s over the macro "
                            f"step [{t:.9g}, {t + h:.9g}] s after {attempt} retries "
                            f"(max_discard_retries={self.max_discard_retries}); state restored "
                            f"to t = {t:.9g} s") from None
                    log.info("%s: Discard in [%.9g, %.9g] s, retrying with %d substeps",
                             self.name, t, t + h, 2 * n)
                    n *= 2
        finally:
            if snapshot is not None:
                snapshot.free()

    def _cs_step(self, t, h):
        step, t_arg, h_arg, flags = self._step
        t_arg.value, h_arg.value = t, h
        status = step()
        if status or flags is not None:
            self._judge_step(t, h, status)

    def _judge_step(self, t, h, status):
        """A doStep that did not simply succeed: report or raise what it said."""
        call = "fmi2DoStep" if self.fmi_version == 2 else "fmi3DoStep"
        if status == _DISCARD and self.fmi_version == 2 and self._fmi2_terminated():
            raise FMUTerminatedError(self.name, call, self._fmi2_last_time(t), list(self.fmu_log))
        if status == _DISCARD and not self.max_discard_retries:
            raise FMUDiscardError(self.name, call, _DISCARD, t, list(self.fmu_log),
                                  f"step [{t:.9g}, {t + h:.9g}] s {_NOT_RETRIED}")
        if status not in (0, _WARNING):
            raise self._failure(call, status, t, f"step [{t:.9g}, {t + h:.9g}] s")
        if status == _WARNING:
            self._sink.on_warning(call)
        flags = self._step[3]
        if flags is not None:
            event, terminate, early, last = (f.value for f in flags)
            if early and last < t + h:
                raise FMUError(self.name, call, _ERROR, t, list(self.fmu_log),
                               f"returned early at t = {last:.9g} s, which was not allowed")
            if terminate:
                raise FMUTerminatedError(self.name, call, last, list(self.fmu_log))
            if event:
                if not self.event_mode:
                    raise FMUError(self.name, call, _ERROR, t, list(self.fmu_log),
                                   "asked for event handling, but it was instantiated "
                                   "without event mode (eventModeUsed=false)")
                self._cs_event_iteration(t + h)

    def _fmi2_terminated(self) -> bool:
        from fmpy.fmi2 import fmi2Terminated
        try:
            return bool(self._fmu.getBooleanStatus(fmi2Terminated))
        except Exception:
            return False

    def _fmi2_last_time(self, t) -> float:
        """fmi2LastSuccessfulTime after a Discard, else ``t`` (the step did not complete)."""
        from fmpy.fmi2 import fmi2LastSuccessfulTime
        try:
            return float(self._fmu.getRealStatus(fmi2LastSuccessfulTime))
        except Exception:
            return t

    def _cs_event_iteration(self, t, enter=True, inputs=False, event=True):
        """FMI 3.0 co-simulation in event mode: Event Mode at t (``inputs``: the changed
        Integer/Boolean inputs set there), the discrete states iterated (at most 100 times),
        then back to Step Mode. ``event``: an event of the FMU, listed in event_times."""
        f = self._fmu
        if enter:
            self._call(t, f.enterEventMode)
        if inputs:
            self._write_inputs(t)
            self._last_discrete = self._discrete_inputs()
        for _ in range(100):
            need, terminate, _, _, _, _ = self._call(t, f.updateDiscreteStates)
            if terminate:
                raise FMUTerminatedError(self.name, "fmi3UpdateDiscreteStates", t,
                                         list(self.fmu_log))
            if not need:
                break
        else:
            raise EventIterationError(self.name, "fmi3UpdateDiscreteStates", _ERROR, t,
                                      list(self.fmu_log), "discrete states still need an "
                                      "update after 100 iterations")
        self._call(t, f.enterStepMode)
        self._fresh_outputs.clear()
        if event:
            self.event_times.append(t)

    # -- model exchange --------------------------------------------------------------------------
    def _set_point(self, t, x):
        f = self._fmu
        self._call(t, f.setTime, t)
        if self.nx:
            self._xbuf[:] = x
            self._call(t, f.setContinuousStates, self._p_x, self.nx)

    def _derivatives(self, t, x):
        self._set_point(t, x)
        get = self._fmu.getDerivatives if self.fmi_version == 2 else \
            self._fmu.getContinuousStateDerivatives
        self._call(t, get, self._p_dx, self.nx)
        return self._dx.copy()

    def _indicators(self, t, x):
        """The event indicators at (t, x); the FMU is left at that point."""
        self._set_point(t, x)
        return self._read_indicators(t)

    def _read_indicators(self, t):
        """The event indicators at the point the FMU holds."""
        if self.nz:
            self._call(t, self._fmu.getEventIndicators, self._p_z, self.nz)
        return self._z.copy()

    def _rk4(self, t, x, h):
        if not self.nx:
            return x.copy()
        # the one RK4 (blocks.rk4) on the FMU's derivatives
        return np.array(rk4_step(lambda ts, xs: self._derivatives(ts, np.asarray(xs, float)),
                                 t, x, h), dtype=float)

    @staticmethod
    def _crossed(z0, z1) -> bool:
        return bool(np.any(((z0 > 0) & (z1 <= 0)) | ((z0 < 0) & (z1 >= 0))))

    def _event_iteration(self, t, enter=True, initial=False):
        """Event mode at t: iterate the discrete states, then back to continuous time."""
        f = self._fmu
        if enter:
            self._call(t, f.enterEventMode)
        for _ in range(100):
            if self.fmi_version == 2:
                need, terminate, _, _, defined, t_next = self._call(t, f.newDiscreteStates)
            else:
                need, terminate, _, _, defined, t_next = self._call(t, f.updateDiscreteStates)
            if terminate:
                raise FMUTerminatedError(self.name, "fmi2NewDiscreteStates" if self.fmi_version
                                         == 2 else "fmi3UpdateDiscreteStates", t,
                                         list(self.fmu_log))
            if not need:
                break
        else:
            raise EventIterationError(self.name, "newDiscreteStates", _ERROR, t, list(self.fmu_log),
                                      "discrete states still need an update after 100 iterations")
        if defined and not t_next > t:
            raise EventIterationError(self.name, "newDiscreteStates" if self.fmi_version == 2
                                      else "updateDiscreteStates", _ERROR, t, list(self.fmu_log),
                                      f"next time event {t_next!r} s is not after the current "
                                      f"time")
        self._next_event = float(t_next) if defined else None
        self._call(t, f.enterContinuousTimeMode)
        if self.nx:
            self._call(t, f.getContinuousStates, self._p_x, self.nx)
            self._x[:] = self._xbuf
        self._z[:] = self._indicators(t, self._x)
        if not initial:
            self.event_times.append(t)

    def _completed_step(self, t):
        enter, terminate = self._call(t, self._fmu.completedIntegratorStep)
        if terminate:
            raise FMUTerminatedError(self.name, "completedIntegratorStep", t, list(self.fmu_log))
        return enter

    def _locate(self, ta, x, z0, h):
        """Bisection for the first sign change of the indicators within (ta, ta + h]."""
        lo, hi = 0.0, h
        tol = self.event_tolerance
        while hi - lo > tol and (ta + lo + (hi - lo) / 2) not in (ta + lo, ta + hi):
            mid = lo + (hi - lo) / 2
            if self._crossed(z0, self._indicators(ta + mid, self._rk4(ta, x, mid))):
                hi = mid
            else:
                lo = mid
        xe = self._rk4(ta, x, hi)
        return ta + hi, xe

    def _me_advance(self, t, h):
        if self.solver == "cvode" and self.nx:
            self._cvode_integrate(t, h)  # CVode retries a Discard with smaller steps itself
            return
        retry = self.max_discard_retries > 0
        snapshot = self.get_state() if retry and self.can_get_set_state else None
        try:
            n = self.substeps
            for attempt in range(self.max_discard_retries + 1):
                try:
                    self._me_integrate(t, h, n)
                    return
                except FMUDiscardError as err:
                    if snapshot is None or attempt == self.max_discard_retries:
                        raise FMUDiscardError(
                            self.name, err.call, _DISCARD, err.time, err.log,
                            _NOT_RETRIED if not retry else
                            "cannot restore the state (canGetAndSetFMUstate=false)"
                            if snapshot is None else
                            f"still discarded with {n} RK4 steps over [{t:.9g}, {t + h:.9g}] s "
                            f"(max_discard_retries={self.max_discard_retries})") from None
                    self.set_state(snapshot)
                    n *= 2
        finally:
            if snapshot is not None:
                snapshot.free()

    def _check_finite(self, x, t0, t1) -> None:
        bad = first_non_finite(x)
        if bad is not None:
            raise NonFiniteError(f"{self.name}: state {self.state_names[bad]} is {x[bad]} "
                                 f"after the step [{t0:.9g}, {t1:.9g}] s", time=t0,
                                 component=self.name)

    def _count_events(self, before, t, h, te, max_events=1000) -> None:
        if len(self.event_times) - before > max_events:
            raise EventIterationError(self.name, "state event", _ERROR, te, list(self.fmu_log),
                                      f"more than {max_events} state events in "
                                      f"[{t:.9g}, {t + h:.9g}] s (chattering or Zeno behaviour)")

    def _me_integrate(self, t, h, n):
        """RK4 on n equal steps over [t, t + h], cut at time events and state events."""
        eps = 1e-13 * max(1.0, abs(t) + abs(h))
        ta, x, z = t, self._x.copy(), self._z.copy()
        events_before = len(self.event_times)
        for k in range(1, n + 1):
            tb = t + h if k == n else t + h * k / n
            while ta < tb - eps:
                t_end = tb
                if self._next_event is not None and self._next_event < tb - eps:
                    t_end = max(self._next_event, ta)
                x1 = self._rk4(ta, x, t_end - ta)
                self._check_finite(x1, ta, t_end)
                # the FMU at the step's end: RK4's last stage left it at (t_end, x + h k3),
                # and without states or indicators nothing else would set its time
                z1 = self._indicators(t_end, x1)
                if self.nz and self._crossed(z, z1):
                    te, xe = self._locate(ta, x, z, t_end - ta)
                    self._set_point(te, xe)
                    self._completed_step(te)
                    self._x[:] = xe
                    self._event_iteration(te)
                    ta, x, z = te, self._x.copy(), self._z.copy()
                    self._count_events(events_before, t, h, te)
                    continue
                ta, x, z = t_end, x1, z1
                enter = self._completed_step(ta)
                timed = self._next_event is not None and ta >= self._next_event - eps
                if enter or timed:
                    self._x[:] = x
                    self._event_iteration(ta)
                    x, z = self._x.copy(), self._z.copy()
            ta = tb
        self._x[:], self._z[:] = x, z
        self._set_point(t + h, x)

    # -- model exchange with CVode -----------------------------------------------------------
    def _cvode_rhs(self, t, x_ptr, dx_ptr) -> int:
        f = self._fmu
        try:
            f.setTime(t)
            f.setContinuousStates(x_ptr, self.nx)
            (f.getDerivatives if self.fmi_version == 2 else
             f.getContinuousStateDerivatives)(dx_ptr, self.nx)
        except FMICallException as err:
            if err.status == _DISCARD:
                return 1  # recoverable: CVode tries a smaller step
            raise self._failure(err.function, err.status, t) from None
        dx = [dx_ptr[i] for i in range(self.nx)]
        bad = first_non_finite(dx)
        if bad is not None:
            raise NonFiniteError(f"{self.name}: the derivative of state {self.state_names[bad]} "
                                 f"is {dx[bad]} at t = {t:.9g} s", time=t, component=self.name)
        return 0

    def _cvode_roots(self, t, x_ptr, g_ptr) -> int:
        f = self._fmu
        try:
            f.setTime(t)
            f.setContinuousStates(x_ptr, self.nx)
            f.getEventIndicators(g_ptr, self.nz)
        except FMICallException as err:
            raise self._failure(err.function, err.status, t) from None
        return 0

    def _cvode_at(self, t):
        """The CVode solver, (re)started at (t, x) unless it already stands there with the
        inputs it was built with (held inputs change the right-hand side at t)."""
        from .cvode import CVode
        solver = self._cvode
        if solver is None:
            nominals = np.ones(self.nx)
            try:
                self._fmu.getNominalsOfContinuousStates(
                    nominals.ctypes.data_as(POINTER(c_double)), self.nx)
            except FMICallException:
                nominals[:] = 1.0
            nominals[~(np.isfinite(nominals) & (nominals > 0))] = 1.0
            solver = self._cvode = CVode(self.nx, self.nz, self._cvode_rhs, self._cvode_roots,
                                         t, self._x, self.tolerance, self.tolerance * nominals)
        elif not (abs(self._cvode_t - t) <= 1e-13 * max(1.0, abs(t))
                  and self._cvode_u == self.u and np.array_equal(solver.y, self._x)):
            solver.reinit(t, self._x)
        self._cvode_u = list(self.u)
        return solver

    def _cvode_integrate(self, t, h):
        """CVode over [t, t + h]: one internal step at a time (completedIntegratorStep after
        each), stopping exactly at time events and at the state events its rootfinding finds
        (where the indicators have changed sign or reached zero)."""
        from .cvode import CVodeError
        t_end = t + h
        eps = 1e-13 * max(1.0, abs(t) + abs(h))
        solver = self._cvode_at(t)
        ta, x = t, self._x.copy()
        events_before, steps = len(self.event_times), 0
        try:
            while ta < t_end - eps:
                t_stop = t_end
                if self._next_event is not None and self._next_event < t_end - eps:
                    t_stop = self._next_event
                if t_stop > ta + eps:
                    t1, root = solver.step(t_stop)
                    steps += 1
                    if steps > MAX_SOLVER_STEPS:
                        raise SimulationError(
                            f"{self.name}: CVode took more than {MAX_SOLVER_STEPS} steps in "
                            f"[{t:.9g}, {t_end:.9g}] s (reached t = {t1:.9g} s)", time=t1,
                            component=self.name)
                    x1 = solver.y.copy()
                    self._check_finite(x1, ta, t1)
                    self._set_point(t1, x1)
                    ta, x = t1, x1
                    enter = self._completed_step(ta)
                else:  # a time event at the current time
                    root, enter = False, False
                timed = self._next_event is not None and ta >= self._next_event - eps
                if root or enter or timed:
                    self._x[:] = x
                    self._event_iteration(ta)
                    x = self._x.copy()
                    self._count_events(events_before, t, h, ta)
                    solver.reinit(ta, x)
        except CVodeError as err:
            raise SimulationError(f"{self.name}: CVode failed in the step [{t:.9g}, "
                                  f"{t_end:.9g}] s: {err}", time=ta,
                                  component=self.name) from None
        self._x[:] = x
        self._set_point(t_end, x)
        self._z[:] = self._read_indicators(t_end)
        self._cvode_t = t_end

    def _close_cvode(self) -> None:
        if self._cvode is not None:
            self._cvode.close()
            self._cvode = None

    # -- linearization ---------------------------------------------------------------------------
    def jacobians(self):
        """(A, B, C, D, method) at the current point, in port units.

        A = d der(x)/dx, B = d der(x)/du, C = dy/dx, D = dy/du; co-simulation FMUs give D only
        (A, B, C empty). method: 'directional' (fmiGetDirectionalDerivative) when the FMU
        provides it, else 'finite-differences' (central). Columns of Integer/Boolean inputs
        and rows of Integer/Boolean outputs are zero.
        """
        if self._mode in ("new", "instantiated", "terminated", "ended"):
            raise FMUError(self.name, "jacobians", _ERROR, self.time, (),
                           f"the FMU is {self._mode}; call setup() (or run a simulation) first")
        t = self.time
        if self._mode == "initialization":
            self._exit_initialization(t)
        ins = [s for s in self._in_signals if s.kind == REAL]
        outs = [s for s in self._out_signals if s.kind == REAL]
        nu, ny, nx = len(self.u), len(self.y), self.nx
        A, B = np.zeros((nx, nx)), np.zeros((nx, nu))
        C, D = np.zeros((ny, nx)), np.zeros((ny, nu))
        self._write_inputs(t)
        if self.kind == "me":
            self._set_point(t, self._x)
        if self.provides_directional:
            method = "directional"
            self._directional(t, ins, outs, A, B, C, D)
        else:
            method = "finite-differences"
            self._finite_differences(t, ins, outs, A, B, C, D)
        if self.kind == "cs":
            return np.zeros((0, 0)), np.zeros((0, nu)), np.zeros((ny, 0)), D, method
        return A, B, C, D, method

    def _directional(self, t, ins, outs, A, B, C, D):
        """One column per known (state or real input element) from fmiGetDirectionalDerivative:
        an FMI 3.0 array is passed whole with a unit seed at the element."""
        f = self._fmu
        ders = [d.variable for d in self.model_description.derivatives] \
            if self.kind == "me" else []
        n_der = sum(size(v) for v in ders)
        out_vrs, n_out = channel_refs(outs)
        unknowns = [v.valueReference for v in ders] + out_vrs
        n_unknown = n_der + n_out
        knowns = ([(var.valueReference, k, size(var), None) for var, k in self._states]
                  + [(s.vr, s.element, s.size, s) for s in ins])
        out_rows = [s.index for s in outs]
        scales = np.array([s.unit.scale for s in outs])
        for col, (vr, k, n, sig) in enumerate(knowns):
            if not unknowns:
                break
            seed = [0.0] * n
            seed[k] = 1.0
            args = (n_unknown,) if self.fmi_version == 3 else ()
            column = np.array(self._call(t, f.getDirectionalDerivative, unknowns, [vr], seed,
                                         *args))
            in_scale = sig.unit.scale if sig is not None else 1.0
            dder, dout = column[:n_der] / in_scale, column[n_der:] / in_scale
            if sig is None:
                A[:, col] = dder
                C[out_rows, col] = scales * dout
            else:
                B[:, sig.index] = dder
                D[out_rows, sig.index] = scales * dout
        # an output that is a state (the same value reference) is y = x exactly, whatever
        # the FMU's partial derivatives of outputs say (Reference FMUs give 0 there)
        state_col = {(var.valueReference, k): j for j, (var, k) in enumerate(self._states)}
        for s in outs:
            j = state_col.get((s.vr, s.element))
            if j is not None:
                C[s.index, :], D[s.index, :] = 0.0, 0.0
                C[s.index, j] = s.unit.scale

    def _finite_differences(self, t, ins, outs, A, B, C, D):
        rows = [s.index for s in outs]
        x0, u0 = self._x.copy(), np.array(self.u, dtype=float)

        def evaluate(x, u):
            self.u[:] = u.tolist()
            self._write_inputs(t)
            if self.kind == "me":
                dx = self._derivatives(t, x)
            else:
                dx = np.zeros(0)
            self._read_outputs(t)
            return dx, np.array([self.y[i] for i in rows])

        def central(vector, j):
            """(d der(x), d y) / d vector[j] by central differences."""
            step = 1e-6 * max(1.0, abs(vector[j]))
            hi, lo = vector.copy(), vector.copy()
            hi[j] += step
            lo[j] -= step
            (fp, gp), (fm, gm) = (evaluate(v, u0) if vector is x0 else evaluate(x0, v)
                                  for v in (hi, lo))
            return (fp - fm) / (2 * step), (gp - gm) / (2 * step)

        try:
            for i in range(self.nx):
                A[:, i], C[rows, i] = central(x0, i)
            for sig in ins:
                B[:, sig.index], D[rows, sig.index] = central(u0, sig.index)
        finally:
            self.u[:] = u0.tolist()
            self._write_inputs(t)
            if self.kind == "me":
                self._set_point(t, x0)
            self._read_outputs(t)

    def __repr__(self) -> str:
        kind = "co-simulation" if self.kind == "cs" else "model exchange"
        return f"FMUComponent({self.name!r}, {self.path.name}, FMI {self.fmi_version}, {kind})"


class _Snapshot:
    """An FMU state plus the component's own bookkeeping; freed with ``free()``."""

    def __init__(self, comp: FMUComponent, pointer):
        self._comp, self.pointer = comp, pointer
        self.time, self.mode = comp.time, comp._mode
        self.x, self.next_event = comp._x.copy(), comp._next_event

    def free(self):
        if self.pointer is not None and self._comp._mode not in ("fatal", "closed"):
            f = self._comp._fmu
            try:
                (f.freeFMUstate if self._comp.fmi_version == 2 else f.freeFMUState)(self.pointer)
            except FMICallException:
                pass
        self.pointer = None


def _release(fmu, unzipdir):
    try:
        if fmu.component:
            fmu.freeInstance()
        else:
            fmu.freeLibrary()
    except Exception:  # the instance may be unusable after Fatal; the files go regardless
        pass
    shutil.rmtree(unzipdir, ignore_errors=True)


__all__ = ["load", "FMUComponent", "read_description", "check_fmu_file", "declared_version"]
